"""docs/foxglove/kmpc-layout.json: valid JSON with the panels the docs promise, a layout tree
that places exactly the configured panels, and every topic and field it plots or shows present
in a kmpcd log (the fixture log's JSON Schemas; the Foxglove channels of the new logs) or made
by its user script, whose inputs are channels of the log.
"""
import json
import pathlib
import re

import pytest

mcap_reader = pytest.importorskip("mcap.reader")

ROOT = pathlib.Path(__file__).resolve().parents[2]
LAYOUT = json.loads((ROOT / "docs/foxglove/kmpc-layout.json").read_text())
FOXGLOVE = {"/pose", "/reference/pose", "/plan", "/reference/path"}


def json_schemas() -> dict:
    with open(ROOT / "crates/kmpc/tests/fixtures/json-pose-log.mcap", "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
    out = {}
    for c in summary.channels.values():
        s = summary.schemas[c.schema_id]
        if s.encoding == "jsonschema" and not s.name.startswith("foxglove."):
            out[c.topic] = json.loads(s.data)
    return out


def leaves(node) -> list:
    if isinstance(node, str):
        return [node]
    return leaves(node["first"]) + leaves(node["second"])


def test_the_tree_places_every_configured_panel():
    assert sorted(leaves(LAYOUT["layout"])) == sorted(LAYOUT["configById"])
    kinds = {k.split("!")[0] for k in LAYOUT["configById"]}
    assert kinds == {"3D", "Plot", "Table"}


def test_the_3d_panel_shows_the_robot_the_reference_and_the_plan():
    (three_d,) = [v for k, v in LAYOUT["configById"].items() if k.startswith("3D!")]
    assert set(three_d["topics"]) == FOXGLOVE
    assert all(t["visible"] for t in three_d["topics"].values())


def test_every_plotted_field_exists():
    schemas = json_schemas()
    script = next(iter(LAYOUT["userNodes"].values()))["sourceCode"]
    (script_out,) = re.findall(r'export const output = "([^"]+)"', script)
    (inputs,) = re.findall(r"export const inputs = \[([^\]]+)\]", script)
    for topic in re.findall(r'"([^"]+)"', inputs):
        assert topic in schemas, topic
    script_fields = set(re.findall(r"^\s+(\w+): ", script.split("return {")[-1], re.M))
    plotted = []
    for key, config in LAYOUT["configById"].items():
        if key.startswith("Plot!"):
            plotted += [p["value"] for p in config["paths"]]
    assert len(plotted) >= 15
    for path in plotted:
        topic, *fields = path.split(".")
        if topic == script_out:
            assert fields[0] in script_fields, path
            continue
        node = schemas[topic]
        for f in fields:
            node = node["properties"][f]
        assert node.get("type") in ("integer", ["number", "null"]), path
    wanted = {"/command.v", "/reference.v", "/command.delta", "/reference.delta",
              "/controller/step.report.horizon", "/controller/step.report.interval"}
    assert wanted <= set(plotted)


def test_the_table_shows_the_faults():
    (table,) = [v for k, v in LAYOUT["configById"].items() if k.startswith("Table!")]
    assert table["topicPath"] == "/faults"
