"""A kmpcd log read with the `mcap` Python package alone (CRCs checked): every channel, schema,
attachment and metadata record is there, every JSON message has its schema's fields, and the
Foxglove messages (protobuf, the Foxglove SDK's schemas) decode with `foxglove-schemas-protobuf`,
Foxglove's own published schemas.

Runs the real daemon and a lock-step plant for 2 s on a bus of its own (own iceoryx2 prefix and
root directory; its shared memory is removed afterwards).
"""
import json
import os
import pathlib
import subprocess

import pytest

from binaries import binary, run_lock_step

mcap_reader = pytest.importorskip("mcap.reader")
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap.records import Attachment, Chunk, DataEnd, Footer, Metadata, Schema  # noqa: E402

pytest.importorskip("foxglove_schemas_protobuf")
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame  # noqa: E402
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402


CHANNELS = {
    "/state": "kmpc.RobotState",
    "/command": "kmpc.Command",
    "/reference": "kmpc.ReferencePoint",
    "/controller/step": "kmpc.ControllerStep",
    "/eso/estimate": "kmpc.DisturbanceEstimate",
    "/faults": "kmpc.Incident",
    "/events": "kmpc.Incident",
    "/pose": "foxglove.PoseInFrame",
    "/reference/pose": "foxglove.PoseInFrame",
    "/plan": "foxglove.SceneUpdate",
    "/reference/path": "foxglove.SceneUpdate",
    "/log/stats": "kmpc.LogStats",
    "/reference/update": "kmpc.ReferenceUpdate",
}

PROTOBUF = {"/pose", "/reference/pose", "/plan", "/reference/path"}


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("kmpcd")
    prefix = f"kpy{os.getpid()}_"
    path = d / "run.mcap"
    config = d / "kmpcd.toml"
    config.write_text(
        f'[bus]\nrobot = "py"\niceoryx_prefix = "{prefix}"\nroot_path = "{d / "iceoryx2"}"\n'
        '[controller]\nschedule = "self-triggered"\n[controller.observer]\nmode = "compensation"\n'
        '[safety]\nhold_after_periods = 200.0\nstop_after = 20.0\n'
        f'[logging]\npath = "{path}"\n[plant]\nmode = "lock-step"\nduration = 2.0\n'
        '[plant.disturbance]\nscenario = "paper"\n'
    )
    run_lock_step(config, prefix)
    return path


def test_every_record_reads_with_crcs_checked(log):
    kinds = set()
    with open(log, "rb") as f:
        for record in StreamReader(f, validate_crcs=True, emit_chunks=False).records:
            kinds.add(type(record))
    assert {Schema, Attachment, Metadata, DataEnd, Footer} <= kinds


def test_chunks_are_lz4_and_checked(log):
    with open(log, "rb") as f:
        chunks = [r for r in StreamReader(f, validate_crcs=True, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and all(c.compression == "lz4" and c.uncompressed_crc != 0 for c in chunks)


def test_every_channel_and_schema(log):
    with open(log, "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert set(topics) == set(CHANNELS)
        for topic, schema in topics.items():
            assert schema.name == CHANNELS[topic], topic
            if topic in PROTOBUF:
                assert schema.encoding == "protobuf", topic
            else:
                assert schema.encoding == "jsonschema", topic
                json.loads(schema.data)
        for c in summary.channels.values():
            assert c.message_encoding == ("protobuf" if c.topic in PROTOBUF else "json"), c.topic

        counts = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic in PROTOBUF:
                continue
            body = json.loads(message.data)
            spec = json.loads(schema.data)
            missing = set(spec["required"]) - set(body)
            assert not missing, (channel.topic, missing)
            if spec.get("additionalProperties") is False:
                assert set(body) <= set(spec["properties"]), channel.topic
        assert summary.statistics.message_count == sum(counts.values())
        for topic in ["/state", "/command", "/reference", "/controller/step", "/pose", "/reference/pose", "/eso/estimate"]:
            assert counts.get(topic, 0) >= 40, (topic, counts)
        assert counts["/reference/path"] == 1
        assert 0 < counts["/plan"] < counts["/controller/step"], "self-triggered: a plan per solve"


def test_pose_is_foxglove_pose_in_frame(log):
    with open(log, "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        poses = [m.data for _, _, m in reader.iter_messages(topics=["/pose"])]
        states = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/state"])]
    assert len(poses) == len(states)
    for data, s in zip(poses, states):
        p = PoseInFrame()
        p.ParseFromString(data)
        assert p.frame_id == "world"
        assert p.timestamp.seconds * 10**9 + p.timestamp.nanos == s["stamp_ns"]
        q = p.pose.orientation
        assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-12
        assert p.pose.position.x == s["x"] and p.pose.position.y == s["y"]


def test_plan_and_reference_path_are_foxglove_scene_updates(log):
    with open(log, "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        plans = [m.data for _, _, m in reader.iter_messages(topics=["/plan"])]
        paths = [m.data for _, _, m in reader.iter_messages(topics=["/reference/path"])]
        states = {json.loads(m.data)["stamp_ns"]: json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/state"])}
    for data in plans:
        u = SceneUpdate()
        u.ParseFromString(data)
        (entity,) = u.entities
        assert entity.id == "plan"
        (line,) = entity.lines
        # the plan starts at the measured state of the step that solved
        s = states[entity.timestamp.seconds * 10**9 + entity.timestamp.nanos]
        assert (line.points[0].x, line.points[0].y) == (s["x"], s["y"])
    (path,) = paths
    u = SceneUpdate()
    u.ParseFromString(path)
    assert u.entities[0].id == "reference" and len(u.entities[0].lines[0].points) > 40


def test_model_and_config_attached(log):
    with open(log, "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        attachments = {a.name: a for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert b"[logging]" in attachments["kmpcd.toml"].data
    assert attachments["model.safetensors"].data[8:9] == b"{"  # safetensors: u64 length + JSON header
    assert metadata["kmpcd"]["robot"] == "py"
    assert metadata["kmpc.log_stats"]["dropped"] == "0"
