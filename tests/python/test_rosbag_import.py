"""`kmpc import --rosbag`: a rosbag2 recording written by the `rosbags` package (the format of
`ros2 bag record -s mcap`, no ROS 2 install) imports to the same data set as the CSV of the
same run.

The run is a kinematic bicycle driven by varying inputs, its heading crossing ±π. The bag has
the odometry (`nav_msgs/msg/Odometry`, the yaw as a quaternion, timed by header stamps) and
the commands (`geometry_msgs/msg/Twist`, `angular.z = v tan δ / ℓ`, recorded 2 ms after the
odometry they answer), plus a topic the import ignores.

Run as a script (`python3 tests/python/test_rosbag_import.py --bench N DIR`) it writes a bag
of N messages for the import-speed benchmark (docs/benchmarks.md).
"""
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from binaries import binary

pytest.importorskip("rosbags")
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

TS = 0.05
TS_NS = 50_000_000
WHEELBASE = 0.3
EPOCH = 1_700_000_000  # header stamps start here (s), as a robot's wall clock does

ACKERMANN_MSGS = {
    "ackermann_msgs/msg/AckermannDrive": (
        "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\n"
        "float32 acceleration\nfloat32 jerk\n"
    ),
    "ackermann_msgs/msg/AckermannDriveStamped": (
        "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n"
    ),
}



def typestore():
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for name, text in ACKERMANN_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def simulate(steps: int):
    """A bicycle run: states x (steps + 1, 3), inputs u (steps, 2); θ starts at 2.6 rad and
    turns past π."""
    x = np.zeros((steps + 1, 3))
    x[0] = [0.5, -1.0, 2.6]
    k = np.arange(steps)
    u = np.stack([0.8 + 0.3 * np.sin(0.05 * k), 0.35 * np.sin(0.021 * k + 0.4)], axis=1)
    for i in range(steps):
        v, d = u[i]
        x[i + 1] = x[i] + TS * np.array(
            [v * math.cos(x[i, 2]), v * math.sin(x[i, 2]), v * math.tan(d) / WHEELBASE]
        )
    return x, u


def write_csv(path: pathlib.Path, x, u):
    # the input of the last state: repeated (the import drops it with the window's end)
    uu = np.vstack([u, u[-1:]])
    lines = ["t,X,Y,theta,v,delta"]
    for i in range(len(x)):
        values = [i * TS_NS / 1e9, *x[i], *uu[i]]
        lines.append(",".join(repr(float(v)) for v in values))
    path.write_text("\n".join(lines) + "\n")


def stamp(store, t_ns: int):
    Time = store.types["builtin_interfaces/msg/Time"]
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def header(store, t_ns: int, frame: str):
    return store.types["std_msgs/msg/Header"](stamp=stamp(store, t_ns), frame_id=frame)


def odometry(store, t_ns: int, pose):
    T = store.types
    q = T["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(pose[2] / 2), w=math.cos(pose[2] / 2)
    )
    p = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0),
        orientation=q,
    )
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return T["nav_msgs/msg/Odometry"](
        header=header(store, t_ns, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36),
        ),
    )


def twist(store, v: float, delta: float):
    V3 = store.types["geometry_msgs/msg/Vector3"]
    return store.types["geometry_msgs/msg/Twist"](
        linear=V3(x=float(v), y=0.0, z=0.0),
        angular=V3(x=0.0, y=0.0, z=float(v * math.tan(delta) / WHEELBASE)),
    )


def ackermann(store, t_ns: int, v: float, delta: float):
    T = store.types
    drive = T["ackermann_msgs/msg/AckermannDrive"](
        steering_angle=float(delta),
        steering_angle_velocity=0.0,
        speed=float(v),
        acceleration=0.0,
        jerk=0.0,
    )
    return T["ackermann_msgs/msg/AckermannDriveStamped"](
        header=header(store, t_ns, "base_link"), drive=drive
    )


def write_bag(path: pathlib.Path, x, u, command="twist", compress=False, odom_stamps=None):
    """The run as a rosbag2 (MCAP): odometry of state k at EPOCH + k Ts, its command recorded
    2 ms later; `odom_stamps` overrides the odometry's header stamps (ns)."""
    store = typestore()
    writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        kind = {
            "twist": "geometry_msgs/msg/Twist",
            "ackermann": "ackermann_msgs/msg/AckermannDriveStamped",
        }[command]
        topic = "/cmd_vel" if command == "twist" else "/drive"
        cmd = writer.add_connection(topic, kind, typestore=store)
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        String = store.types["std_msgs/msg/String"]
        for k in range(len(x)):
            t = EPOCH * 1_000_000_000 + k * TS_NS
            s = t if odom_stamps is None else odom_stamps[k]
            writer.write(odom, t, store.serialize_cdr(odometry(store, s, x[k]), odom.msgtype))
            if k < len(u):
                v, d = u[k]
                msg = twist(store, v, d) if command == "twist" else ackermann(store, t + 2_000_000, v, d)
                writer.write(cmd, t + 2_000_000, store.serialize_cdr(msg, cmd.msgtype))
            if k % 10 == 0:
                writer.write(chatter, t + 1, store.serialize_cdr(String(data="hello"), chatter.msgtype))
    return path


def run_import(*args, check=True):
    return subprocess.run([binary("kmpc"), "import", *args], capture_output=True, text=True, check=check)


def load(directory: pathlib.Path):
    parts = [np.load(directory / f"{s}.npz") for s in ("train", "val", "test")]
    return {k: [p[k] for p in parts] for k in ("x", "u", "dt")}


BAG_ARGS = ["--odom", "/odom", "--cmd", "/cmd_vel", "--wheelbase", str(WHEELBASE), "--ts", str(TS)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rosbag")
    x, u = simulate(400)
    write_csv(d / "run.csv", x, u)
    write_bag(d / "bag", x, u)
    return d, x, u


def assert_same(a, b, tol):
    for key in ("x", "u", "dt"):
        assert len(a[key]) == len(b[key])
        for pa, pb in zip(a[key], b[key]):
            assert pa.shape == pb.shape, key
            np.testing.assert_allclose(pa, pb, rtol=0, atol=tol, err_msg=key)


def test_the_bag_imports_to_the_csv_data_set(recorded):
    d, _, _ = recorded
    run_import(str(d / "run.csv"), "--out", str(d / "from_csv"), "--steps", "40", "--seed", "3")
    # the directory (bag.mcap and metadata.yaml), as `ros2 bag record` leaves it
    out = run_import(
        "--rosbag", str(d / "bag"), *BAG_ARGS, "--out", str(d / "from_bag"), "--steps", "40",
        "--seed", "3", "--json",
    )
    summary = json.loads(out.stdout)
    bag = summary["rosbags"][0]
    assert (bag["odometry"], bag["commands"], bag["runs"], bag["samples"]) == (401, 400, 1, 401)
    assert bag["command_type"] == "geometry_msgs/msg/Twist"
    a, b = load(d / "from_csv"), load(d / "from_bag")
    assert sum(len(p) for p in a["x"]) == 10
    assert_same(a, b, 1e-12)
    # the heading crossed π and stayed continuous
    assert max(p[..., 2].max() for p in b["x"]) > math.pi
    # a model fitted from the bag is the CSV-fitted one: its matrices and its accuracy
    models = {}
    for name in ("from_csv", "from_bag"):
        models[name] = d / f"{name}.safetensors"
        subprocess.run(
            [binary("kmpc"), "model", "fit", "--method", "bilinear-edmd", "--data", str(d / name), "--out", str(models[name])],
            capture_output=True, text=True, check=True,
        )
    fitted = {name: safetensors_matrices(path) for name, path in models.items()}
    assert fitted["from_csv"].keys() == fitted["from_bag"].keys() >= {"a", "b", "n0", "n1"}
    for key, matrix in fitted["from_csv"].items():
        np.testing.assert_allclose(fitted["from_bag"][key], matrix, rtol=1e-8, atol=1e-9, err_msg=key)
    evaluated = subprocess.run(
        [binary("kmpc"), "model", "eval", "--model", str(models["from_csv"]), "--model", str(models["from_bag"]),
         "--data", str(d / "from_csv"), "--json"],
        capture_output=True, text=True, check=True,
    )
    csv_row, bag_row = json.loads(evaluated.stdout)
    np.testing.assert_allclose(bag_row["rmse"], csv_row["rmse"], rtol=1e-8)


def safetensors_matrices(path: pathlib.Path) -> dict:
    """The float64 tensors of a safetensors file (an 8-byte header length, a JSON header, the
    data), read without the `safetensors` package."""
    raw = path.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for key, t in header.items():
        if key == "__metadata__":
            continue
        assert t["dtype"] == "F64", (key, t)
        lo, hi = t["data_offsets"]
        out[key] = np.frombuffer(raw[8 + n + lo : 8 + n + hi], dtype="<f8").reshape(t["shape"])
    return out


def test_a_zstd_bag_and_ackermann_commands(tmp_path):
    x, u = simulate(120)
    write_csv(tmp_path / "run.csv", x, u)
    write_bag(tmp_path / "bag", x, u, command="ackermann", compress=True)
    run_import(str(tmp_path / "run.csv"), "--out", str(tmp_path / "a"), "--steps", "30")
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    run_import(
        "--rosbag", str(mcap), "--ackermann", "/drive", "--ts", "0.05", "--out",
        str(tmp_path / "b"), "--steps", "30",
    )
    a, b = load(tmp_path / "a"), load(tmp_path / "b")
    assert len(a["x"]) == len(b["x"]) and sum(len(p) for p in b["x"]) == 4
    for key, tol in (("x", 1e-12), ("dt", 1e-12), ("u", 1e-6)):
        # the speed and steering angle are float32 in AckermannDrive
        for pa, pb in zip(a[key], b[key]):
            np.testing.assert_allclose(pa, pb, rtol=0, atol=tol, err_msg=key)


def test_bad_bags_get_clear_errors(recorded, tmp_path):
    d, x, u = recorded
    out = tmp_path / "o"
    e = run_import("--rosbag", str(d / "bag"), *BAG_ARGS[:2], "--cmd", "/nope", "--wheelbase",
                   "0.3", "--ts", "0.05", "--out", str(out), check=False)
    assert e.returncode != 0 and "no command message on `/nope`" in e.stderr, e.stderr
    assert "/chatter (std_msgs/msg/String)" in e.stderr, e.stderr
    e = run_import("--rosbag", str(d / "bag"), "--odom", "/chatter", "--cmd", "/cmd_vel",
                   "--wheelbase", "0.3", "--ts", "0.05", "--out", str(out), check=False)
    assert "topic `/chatter` has type `std_msgs/msg/String`, expected nav_msgs/msg/Odometry" in e.stderr, e.stderr
    e = run_import("--rosbag", str(d / "bag"), "--ackermann", "/cmd_vel", "--ts", "0.05",
                   "--out", str(out), check=False)
    assert "has type `geometry_msgs/msg/Twist`, expected ackermann_msgs" in e.stderr, e.stderr
    e = run_import("--rosbag", str(d / "bag"), "--cmd", "/cmd_vel", "--ts", "0.05", "--out",
                   str(out), check=False)
    assert "needs --wheelbase" in e.stderr, e.stderr
    # odometry stamps that go backwards at message 31
    stamps = [EPOCH * 1_000_000_000 + k * TS_NS for k in range(len(x))]
    stamps[30] = stamps[28]
    write_bag(tmp_path / "back", x, u, odom_stamps=stamps)
    e = run_import("--rosbag", str(tmp_path / "back"), *BAG_ARGS, "--out", str(out), check=False)
    assert "message 31 of `/odom`" in e.stderr and "must increase" in e.stderr, e.stderr
    # timed by the recorder instead, the same bag imports
    run_import("--rosbag", str(tmp_path / "back"), *BAG_ARGS, "--stamps", "log", "--out", str(out))
    (tmp_path / "not.mcap").write_bytes(b"SQLite format 3\0" + bytes(100))
    e = run_import("--rosbag", str(tmp_path / "not.mcap"), *BAG_ARGS, "--out", str(out), check=False)
    assert "SQLite storage" in e.stderr, e.stderr


def bench(n: int, directory: pathlib.Path):
    """A bag of n messages, half odometry and half Twist, at 100 Hz each: the messages are
    serialized once and only their stamps patched, so writing it takes seconds."""
    store = typestore()
    x, u = simulate(1)
    writer = Writer(directory, version=8, storage_plugin=StoragePlugin.MCAP)
    with writer:
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        cmd = writer.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=store)
        template = bytearray(store.serialize_cdr(odometry(store, 0, x[0]), odom.msgtype))
        command = bytes(store.serialize_cdr(twist(store, *u[0]), cmd.msgtype))
        for k in range(n // 2):
            t = EPOCH * 1_000_000_000 + k * 10_000_000
            template[4:8] = (t // 1_000_000_000).to_bytes(4, "little")
            template[8:12] = (t % 1_000_000_000).to_bytes(4, "little")
            writer.write(odom, t, bytes(template))
            writer.write(cmd, t + 2_000_000, command)


if __name__ == "__main__":
    if len(sys.argv) != 4 or sys.argv[1] != "--bench":
        sys.exit("usage: test_rosbag_import.py --bench N DIR")
    bench(int(sys.argv[2]), pathlib.Path(sys.argv[3]))
