"""A kmpcd log with `[logging] ros2_schemas = true`, read by ROS 2 tools' code: its `/odom`,
`/cmd_vel` and `/kmpc/predicted_path` channels have the `ros2msg` schemas that the `rosbags`
package's rosbag2 writer generates, their CDR messages deserialize with `rosbags`' ROS 2
(Humble) typestore and with the types parsed from the log's own schema text, and the values are
those of the log's own channels (`/state`, `/command`, `/plan`). `kmpc import --rosbag` of the
log gives the data set of a CSV of the same states and commands, and `kmpc replay --verify`
still verifies it.

Runs the real daemon and a lock-step plant for 4 s on a bus of its own (own iceoryx2 prefix and
root directory; its shared memory is removed afterwards).
"""
import json
import math
import os
import pathlib
import subprocess

import numpy as np
import pytest

from binaries import binary, run_lock_step

mcap_reader = pytest.importorskip("mcap.reader")
pytest.importorskip("rosbags")
pytest.importorskip("foxglove_schemas_protobuf")
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

TS = 0.05
WHEELBASE = 0.3
ROS2 = {
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/kmpc/predicted_path": "nav_msgs/msg/Path",
}


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("kmpcd_ros2")
    prefix = f"kr2l{os.getpid()}_"
    path = d / "run.mcap"
    config = d / "kmpcd.toml"
    config.write_text(
        f'[bus]\nrobot = "py"\niceoryx_prefix = "{prefix}"\nroot_path = "{d / "iceoryx2"}"\n'
        '[controller]\nschedule = "self-triggered"\n'
        '[safety]\nhold_after_periods = 200.0\nstop_after = 20.0\n'
        f'[logging]\npath = "{path}"\nros2_schemas = true\n'
        '[plant]\nmode = "lock-step"\nduration = 4.0\n'
        f'[ros2]\nwheelbase = {WHEELBASE}\nbase_frame = "base_footprint"\n'
    )
    run_lock_step(config, prefix)
    return path


def messages(path, topic):
    """The messages of `topic`: (schema, channel, message) in log order."""
    with open(path, "rb") as f:
        return list(mcap_reader.make_reader(f, validate_crcs=True).iter_messages(topics=[topic]))


def json_of(path, topic):
    return [json.loads(m.data) for _, _, m in messages(path, topic)]


def test_the_channels_have_the_schemas_rosbag2_writes(log):
    store = get_typestore(Stores.ROS2_HUMBLE)
    with open(log, "rb") as f:
        summary = mcap_reader.make_reader(f, validate_crcs=True).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for topic, msgtype in ROS2.items():
        c = channels[topic]
        schema = summary.schemas[c.schema_id]
        assert (c.message_encoding, schema.encoding, schema.name) == ("cdr", "ros2msg", msgtype)
        assert schema.data.decode() == store.generate_msgdef(msgtype, ros_version=2)[0], topic
    # the log's own channels are all still there
    assert {"/state", "/command", "/plan", "/pose"} <= set(channels)


def deserializers(log):
    """Deserialize with rosbags' Humble typestore and with the types of the log's own schemas."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    own = get_typestore(Stores.EMPTY)
    with open(log, "rb") as f:
        summary = mcap_reader.make_reader(f, validate_crcs=True).get_summary()
    for schema in summary.schemas.values():
        if schema.encoding == "ros2msg":
            own.register(get_types_from_msg(schema.data.decode(), schema.name))
    return store, own


def test_odometry_is_the_accepted_states(log):
    store, own = deserializers(log)
    states = [s for s in json_of(log, "/state") if s["accepted"]]
    odom = messages(log, "/odom")
    assert len(odom) == len(states) >= 80
    for (_, _, m), s in zip(odom, states):
        o = store.deserialize_cdr(m.data, "nav_msgs/msg/Odometry")
        mine = own.deserialize_cdr(m.data, "nav_msgs/msg/Odometry")
        assert mine.pose.pose.position.x == o.pose.pose.position.x
        assert mine.twist.twist.angular.z == o.twist.twist.angular.z
        stamp = o.header.stamp.sec * 10**9 + o.header.stamp.nanosec
        assert stamp == s["stamp_ns"] == m.publish_time
        assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_footprint")
        p, q = o.pose.pose.position, o.pose.pose.orientation
        assert (p.x, p.y, p.z) == (s["x"], s["y"], 0.0)
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
        assert abs(math.remainder(yaw - s["theta"], math.tau)) < 1e-12
        t = o.twist.twist
        assert t.linear.x == s["v"]
        assert abs(t.angular.z - s["v"] * math.tan(s["delta"]) / WHEELBASE) < 1e-12
        assert not o.pose.covariance.any() and not o.twist.covariance.any()


def test_cmd_vel_is_the_commands(log):
    store, own = deserializers(log)
    commands = json_of(log, "/command")
    twists = messages(log, "/cmd_vel")
    assert len(twists) == len(commands) >= 80
    for (_, _, m), c in zip(twists, commands):
        t = store.deserialize_cdr(m.data, "geometry_msgs/msg/Twist")
        assert own.deserialize_cdr(m.data, "geometry_msgs/msg/Twist").angular.z == t.angular.z
        assert (t.linear.x, t.linear.y, t.angular.x, t.angular.y) == (c["v"], 0.0, 0.0, 0.0)
        assert abs(t.angular.z - c["v"] * math.tan(c["delta"]) / WHEELBASE) < 1e-12
        # the publish time is the stamp of the state it answers
        assert m.publish_time == c["stamp_ns"]


def test_predicted_path_is_the_plans(log):
    store, own = deserializers(log)
    plans = messages(log, "/plan")
    paths = messages(log, "/kmpc/predicted_path")
    states = {s["stamp_ns"]: s for s in json_of(log, "/state")}
    assert len(paths) == len(plans) > 0
    for (_, _, plan), (_, _, m) in zip(plans, paths):
        path = store.deserialize_cdr(m.data, "nav_msgs/msg/Path")
        assert len(own.deserialize_cdr(m.data, "nav_msgs/msg/Path").poses) == len(path.poses)
        u = SceneUpdate()
        u.ParseFromString(plan.data)
        line = u.entities[0].lines[0]
        stamp = path.header.stamp.sec * 10**9 + path.header.stamp.nanosec
        assert path.header.frame_id == "odom" and stamp == m.publish_time
        assert len(path.poses) == len(line.points) >= 2
        for i, (pose, point) in enumerate(zip(path.poses, line.points)):
            s = pose.header.stamp
            assert s.sec * 10**9 + s.nanosec == stamp + i * round(TS * 1e9)
            assert pose.header.frame_id == "odom"
            assert (pose.pose.position.x, pose.pose.position.y) == (point.x, point.y)
            q = pose.pose.orientation
            assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-12
        # pose 0 is the measured state, its heading the state's
        s = states[stamp]
        first = path.poses[0].pose
        assert (first.position.x, first.position.y) == (s["x"], s["y"])
        q = first.orientation
        assert abs(math.remainder(2 * math.atan2(q.z, q.w) - s["theta"], math.tau)) < 1e-12


def load(directory: pathlib.Path):
    parts = [np.load(directory / f"{s}.npz") for s in ("train", "val", "test")]
    return {k: [p[k] for p in parts] for k in ("x", "u", "dt")}


def test_import_rosbag_of_the_log_is_the_csv_of_its_states_and_commands(log, tmp_path):
    states = [s for s in json_of(log, "/state") if s["accepted"]]
    logged = json_of(log, "/command")
    # the input of state k is the last command that answers it, the one in effect mid-step
    commands = {c["state_sequence"]: c for c in logged}
    lines = ["t,X,Y,theta,v,delta"]
    for s in states:
        # the input of state k is the command that answers it (the last one's repeated)
        c = commands.get(s["sequence"]) or commands[max(commands)]
        values = [s["stamp_ns"] / 1e9, s["x"], s["y"], s["theta"], c["v"], c["delta"]]
        lines.append(",".join(repr(float(v)) for v in values))
    (tmp_path / "run.csv").write_text("\n".join(lines) + "\n")
    kmpc = binary("kmpc")
    common = ["--steps", "20", "--seed", "5"]
    subprocess.run([kmpc, "import", str(tmp_path / "run.csv"), "--out", str(tmp_path / "csv"), *common],
                   check=True, capture_output=True)
    out = subprocess.run(
        [kmpc, "import", "--rosbag", str(log), "--odom", "/odom", "--cmd", "/cmd_vel",
         "--wheelbase", str(WHEELBASE), "--ts", str(TS), "--out", str(tmp_path / "bag"), *common,
         "--json"],
        check=True, capture_output=True, text=True,
    )
    bag = json.loads(out.stdout)["rosbags"][0]
    assert (bag["odometry"], bag["commands"], bag["runs"]) == (len(states), len(logged), 1), bag
    assert bag["command_type"] == "geometry_msgs/msg/Twist"
    a, b = load(tmp_path / "csv"), load(tmp_path / "bag")
    assert sum(len(p) for p in a["x"]) == len(states) // 21 >= 3
    for key in ("x", "u", "dt"):
        for pa, pb in zip(a[key], b[key]):
            assert pa.shape == pb.shape, key
            # δ comes back through atan(ω ℓ / v) of ω = v tan δ / ℓ
            np.testing.assert_allclose(pa, pb, rtol=0, atol=1e-12, err_msg=key)


def test_replay_verifies_the_log(log):
    verify = subprocess.run(
        [binary("kmpc"), "replay", str(log), "--verify", "--json"], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stdout[-3000:] + verify.stderr[-3000:]
    assert json.loads(verify.stdout)["verification"]["passed"]
