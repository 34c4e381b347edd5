"""The live view end to end: a Foxglove WebSocket client (the `websockets` package, with the
subprotocol `foxglove.sdk.v1`: the Foxglove SDK 0.30 server negotiates `foxglove.sdk.v1` or
`foxglove.sdk.v1.1`, no longer the older name `foxglove.websocket.v1`) watches a lock-step kmpcd run and decodes what it receives with
`foxglove-schemas-protobuf`, Foxglove's own published schemas.

kmpcd runs with `[live] listen = "127.0.0.1:0"` (a free port, which it prints) and its log on
a bus of its own (own iceoryx2 prefix and root directory; its shared memory is removed
afterwards). The client checks the advertised channels and the server's capabilities (none:
read-only), subscribes to the pose, the plan and the controller step, then the plant runs; the
client must receive at least 90 % of the poses the log holds, and each pose it decodes must
equal the log's pose of the same stamp.
"""
import asyncio
import json
import os
import pathlib
import re
import signal
import struct
import subprocess
import time

import pytest

from binaries import binary

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove_schemas_protobuf")
mcap_reader = pytest.importorskip("mcap.reader")
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame  # noqa: E402
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]

ADVERTISED = {
    "/state": ("json", "kmpc.RobotState"),
    "/command": ("json", "kmpc.Command"),
    "/reference": ("json", "kmpc.ReferencePoint"),
    "/controller/step": ("json", "kmpc.ControllerStep"),
    "/eso/estimate": ("json", "kmpc.DisturbanceEstimate"),
    "/faults": ("json", "kmpc.Incident"),
    "/events": ("json", "kmpc.Incident"),
    "/pose": ("protobuf", "foxglove.PoseInFrame"),
    "/reference/pose": ("protobuf", "foxglove.PoseInFrame"),
    "/plan": ("protobuf", "foxglove.SceneUpdate"),
    "/reference/path": ("protobuf", "foxglove.SceneUpdate"),
    "/log/stats": ("json", "kmpc.LogStats"),
    "/reference/update": ("json", "kmpc.ReferenceUpdate"),
}


async def read_lines(stream, until: str, timeout: float) -> list:
    lines = []
    deadline = time.monotonic() + timeout
    while True:
        line = await asyncio.wait_for(stream.readline(), max(0.1, deadline - time.monotonic()))
        assert line, f"kmpcd ended before {until!r}: {lines}"
        lines.append(line.decode())
        if until in lines[-1]:
            return lines


async def watch(d: pathlib.Path, prefix: str) -> dict:
    """Runs kmpcd and the plant with a client attached; returns what the client saw."""
    config = d / "kmpcd.toml"
    config.write_text(
        f'[bus]\nrobot = "live"\niceoryx_prefix = "{prefix}"\nroot_path = "{d / "iceoryx2"}"\n'
        '[controller]\nschedule = "self-triggered"\n[controller.observer]\nmode = "compensation"\n'
        '[safety]\nhold_after_periods = 200.0\nstop_after = 20.0\n'
        f'[logging]\npath = "{d / "run.mcap"}"\n[live]\nlisten = "127.0.0.1:0"\n'
        '[plant]\nmode = "lock-step"\nduration = 4.0\n[plant.disturbance]\nscenario = "paper"\n'
    )
    daemon = await asyncio.create_subprocess_exec(
        binary("kmpcd"), "--config", str(config), stderr=asyncio.subprocess.PIPE
    )
    seen = {"poses": [], "plans": [], "steps": 0, "topics": {}, "capabilities": None}
    try:
        lines = await read_lines(daemon.stderr, "kmpcd: ready", 60)
        url = next(m.group(1) for m in map(re.compile(r"live view on (ws://\S+)").search, lines) if m)
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
            channels = {}
            deadline = time.monotonic() + 30
            while set(channels) != set(ADVERTISED):
                msg = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
                if msg["op"] == "serverInfo":
                    seen["capabilities"] = msg["capabilities"]
                elif msg["op"] == "advertise":
                    for c in msg["channels"]:
                        channels[c["topic"]] = c
            seen["topics"] = {t: (c["encoding"], c["schemaName"]) for t, c in channels.items()}
            subs = {1: "/pose", 2: "/plan", 3: "/controller/step", 4: "/reference/path"}
            await ws.send(json.dumps({
                "op": "subscribe",
                "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()],
            }))
            # the server (a background thread, slow on a loaded machine) has the subscriptions
            # once the reference path, published every second, arrives
            while True:
                frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
                if not isinstance(frame, str) and struct.unpack_from("<I", frame, 1)[0] == 4:
                    seen["path"] = frame[13:]
                    break
            plant = await asyncio.create_subprocess_exec(binary("kmpc"), "plant", "--config", str(config))
            plant_done = asyncio.ensure_future(plant.wait())
            quiet_since = None
            deadline = time.monotonic() + 180
            # until the plant is done and nothing came for 3 s (the server's thread runs at idle
            # priority and may lag on a loaded machine)
            while time.monotonic() < deadline:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except asyncio.TimeoutError:
                    if plant_done.done():
                        quiet_since = quiet_since or time.monotonic()
                        if time.monotonic() - quiet_since > 3:
                            break
                    continue
                if isinstance(frame, str):
                    continue
                assert frame[0] == 1, "message data"
                sub, _log_time = struct.unpack_from("<IQ", frame, 1)
                payload = frame[13:]
                if subs[sub] != "/reference/path":  # that one comes every second
                    quiet_since = None
                if subs[sub] == "/pose":
                    seen["poses"].append(payload)
                elif subs[sub] == "/plan":
                    seen["plans"].append(payload)
                elif subs[sub] == "/controller/step":
                    seen["steps"] += 1
            assert await plant_done == 0
    finally:
        if daemon.returncode is None:
            daemon.send_signal(signal.SIGINT)
            try:
                await asyncio.wait_for(daemon.wait(), 30)
            except asyncio.TimeoutError:
                daemon.kill()
                await daemon.wait()
        for f in pathlib.Path("/dev/shm").glob(prefix + "*"):
            f.unlink()
    assert daemon.returncode == 0
    return seen


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    seen = asyncio.run(watch(d, f"klive{os.getpid()}_"))
    with open(d / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        log_poses = [m.data for _, _, m in reader.iter_messages(topics=["/pose"])]
    with open(d / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f, validate_crcs=True)
        log_steps = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/controller/step"])]
    return seen, log_poses, log_steps, d / "run.mcap"


def test_the_log_channels_are_advertised_and_the_server_is_read_only(run):
    seen, _, _, _ = run
    assert seen["topics"] == ADVERTISED
    # no clientPublish, services, parameters or assets: a viewer cannot steer
    assert seen["capabilities"] == []


def test_at_least_90_percent_of_the_poses_arrive_and_equal_the_logs(run):
    seen, log_poses, _, _ = run
    assert len(log_poses) >= 70
    assert len(seen["poses"]) >= 0.9 * len(log_poses), (len(seen["poses"]), len(log_poses))
    logged = {}
    for data in log_poses:
        p = PoseInFrame()
        p.ParseFromString(data)
        logged[(p.timestamp.seconds, p.timestamp.nanos)] = p
    for data in seen["poses"]:
        p = PoseInFrame()
        p.ParseFromString(data)
        assert p.frame_id == "world"
        key = (p.timestamp.seconds, p.timestamp.nanos)
        assert key in logged, key
        assert p == logged[key]
        q = p.pose.orientation
        assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-12


def test_the_reference_path_arrives_as_a_line(run):
    seen, _, _, _ = run
    u = SceneUpdate()
    u.ParseFromString(seen["path"])
    (entity,) = u.entities
    assert entity.id == "reference"
    assert len(entity.lines[0].points) >= 80, "the whole reference: 4 s and a horizon at 20 Hz"


def test_a_plan_arrives_for_the_solves_and_is_a_line_from_the_robot(run):
    seen, _, log_steps, _ = run
    solves = sum(1 for s in log_steps if s["report"]["solved"])
    assert 0 < solves < len(log_steps), "self-triggered: solves on some steps only"
    assert len(seen["plans"]) >= 0.9 * solves, (len(seen["plans"]), solves)
    assert seen["steps"] >= 0.9 * len(log_steps)
    for data in seen["plans"]:
        s = SceneUpdate()
        s.ParseFromString(data)
        (entity,) = s.entities
        assert entity.id == "plan" and entity.frame_id == "world"
        (line,) = entity.lines
        # y*(k_j + i | k_j), i = 0 … N: N + 1 points with N between N_min and N0
        assert 21 <= len(line.points) <= 26, len(line.points)


async def play(log: pathlib.Path, speed: float) -> tuple:
    """`kmpc replay --serve` of `log`; returns the advertised topics and the poses received."""
    replay = await asyncio.create_subprocess_exec(
        binary("kmpc"), "replay", "--serve", "127.0.0.1:0", "--speed", str(speed), str(log),
        stderr=asyncio.subprocess.PIPE,
    )
    poses = []
    try:
        lines = await read_lines(replay.stderr, "playing from the first subscription", 60)
        url = re.search(r"on (ws://\S+);", lines[-1]).group(1)
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
            channels = {}
            deadline = time.monotonic() + 30
            while "/pose" not in channels or "/plan" not in channels and len(channels) < 10:
                msg = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            await ws.send(json.dumps({
                "op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/pose"]["id"]}],
            }))
            try:
                while True:
                    frame = await asyncio.wait_for(ws.recv(), 60)
                    if not isinstance(frame, str):
                        poses.append(frame[13:])
            except websockets.ConnectionClosed:
                pass  # the playback ended and the server stopped
        assert await asyncio.wait_for(replay.wait(), 60) == 0
    finally:
        if replay.returncode is None:
            replay.kill()
            await replay.wait()
    return {t: (c["encoding"], c["schemaName"]) for t, c in channels.items()}, poses


def test_replay_serve_plays_a_new_log_with_the_live_channels(run):
    seen, log_poses, _, log = run
    topics, poses = asyncio.run(play(log, 20.0))
    assert topics == ADVERTISED == seen["topics"]
    assert poses == log_poses, "every pose, in order, as logged"


def test_replay_serve_plays_an_old_log_with_its_json_poses():
    old = ROOT / "crates/kmpc/tests/fixtures/json-pose-log.mcap"
    topics, poses = asyncio.run(play(old, 20.0))
    assert topics["/pose"] == ("json", "foxglove.PoseInFrame")
    assert "/plan" not in topics
    assert len(poses) == 40
    assert json.loads(poses[-1])["frame_id"] == "world"


def test_replay_serve_plays_past_a_damaged_chunk(tmp_path):
    """A log with a damaged chunk in the middle plays the poses before and after the damage,
    exactly those `kmpc replay` reads: the damaged chunk's are lost, none is played from bytes
    that do not read back (the MCAP crate's stream would have played them)."""
    fixture = ROOT / "tests/fixtures/faults-2026-12-25.mcap"
    data = bytearray(fixture.read_bytes())
    with open(fixture, "rb") as f:
        log_summary = mcap_reader.make_reader(f).get_summary()
    pose = next(c.id for c in log_summary.channels.values() if c.topic == "/pose")
    with_poses = [c for c in log_summary.chunk_indexes if pose in c.message_index_offsets]
    assert len(with_poses) >= 3
    chunk = with_poses[len(with_poses) // 2]
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in range(mid, mid + 10):
        data[i] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    summary = json.loads(subprocess.run(
        [binary("kmpc"), "replay", "--json", str(damaged)],
        check=True, capture_output=True, text=True,
    ).stdout)
    assert summary["gaps"], "the damage is reported as a gap"
    readable = summary["messages"]["/pose"]
    with open(fixture, "rb") as f:
        poses_in_fixture = sum(
            1 for _, ch, _ in mcap_reader.make_reader(f).iter_messages() if ch.topic == "/pose"
        )
    assert 0 < readable < poses_in_fixture
    _, poses = asyncio.run(play(damaged, 50.0))
    assert len(poses) == readable, "every pose replay reads, also those after the damage"
