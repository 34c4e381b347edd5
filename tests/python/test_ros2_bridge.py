"""kmpcd + kmpc-ros2 against an independent ROS 2 peer: the Python `cyclonedds` package
(Eclipse Cyclone DDS, the DDS under `rmw_cyclonedds_cpp`) plays the robot.

The robot is our bicycle on its own, in Python (the simulator's plant: RK4 with its true
parameters and input limits). It publishes `rt/odom` as `nav_msgs::msg::dds_::Odometry_`
(best effort), subscribes `rt/cmd_vel` as `geometry_msgs::msg::dds_::TwistStamped_`
(reliable), and advances one step when the command whose stamp is its odometry's arrives
(lock-step, so that a loaded machine changes nothing). The yardstick is the same daemon with
`kmpc plant` in lock-step on the iceoryx2 bus: the circle must track to its settled error
×1.05, with 400 of 400 states answered.

Each test has its own DDS domain, bus prefix and root directory, and cleans /dev/shm.
"""
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass

import pytest

pytest.importorskip("cyclonedds")
from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float64, int32, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
TS = 0.05
TS_NS = 50_000_000
STEPS = 400
WHEELBASE = 0.5  # [ros2] wheelbase: the Twist's conversion, not the plant's
# the simulated plant (crates/sim: BicycleParams::plant, InputLimits::default, 4 RK4 sub-steps)
L, LR, K = 0.55, 0.30, 0.05
V_MAX, DELTA_MAX, SUBSTEPS = 1.5, 0.6, 4


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


def binary(name: str) -> str:
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    for profile in ("release", "debug"):
        candidate = target / profile / name
        if candidate.exists():
            return str(candidate)
    pytest.skip(f"{name} is not built (cargo build -p kmpc -p kmpcd -p kmpc-ros2)")


def derivative(x, v, d):
    beta = math.atan(LR * math.tan(d) / L)
    psi = x[2] + beta
    yaw = v * math.cos(beta) * math.tan(d) / (L * (1.0 + K * v * v))
    return [v * math.cos(psi), v * math.sin(psi), yaw]


def step(x, v, d):
    v = min(max(v, -V_MAX), V_MAX)
    d = min(max(d, -DELTA_MAX), DELTA_MAX)
    h = TS / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = derivative(x, v, d)
        k2 = derivative([x[i] + 0.5 * h * k1[i] for i in range(3)], v, d)
        k3 = derivative([x[i] + 0.5 * h * k2[i] for i in range(3)], v, d)
        k4 = derivative([x[i] + h * k3[i] for i in range(3)], v, d)
        x = [x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(3)]
    return x


def odometry(t_ns: int, x, v: float) -> Odometry:
    zero = Vector3(0.0, 0.0, 0.0)
    return Odometry(
        header=Header(Time(t_ns // 1_000_000_000, t_ns % 1_000_000_000), "odom"),
        child_frame_id="base_link",
        pose=PoseWithCovariance(
            Pose(Point(x[0], x[1], 0.0), Quaternion(0.0, 0.0, math.sin(x[2] / 2), math.cos(x[2] / 2))),
            [0.0] * 36,
        ),
        twist=TwistWithCovariance(Twist(Vector3(v, 0.0, 0.0), zero), [0.0] * 36),
    )


class Sandbox:
    def __init__(self, tmp: pathlib.Path, name: str):
        self.tmp = tmp
        self.prefix = f"kr{name}{os.getpid()}_"
        self.domain = 100 + os.getpid() % 100
        self.procs = []
        # iceoryx2's sockets live under the root: a short path (a socket path has 108 bytes)
        self.root = pathlib.Path(tempfile.mkdtemp(prefix="kr"))

    def config(self, name: str, log: str) -> pathlib.Path:
        path = self.tmp / name
        path.write_text(
            f"""[bus]
robot = "ros"
iceoryx_prefix = "{self.prefix}"
root_path = "{self.root}"
[controller.solver]
time_limit = 60.0
[safety]
hold_after_periods = 200.0
stop_after = 20.0
[logging]
path = "{self.tmp / log}"
[plant]
mode = "lock-step"
duration = 20.0
[ros2]
domain_id = {self.domain}
command = "twist-stamped"
wheelbase = {WHEELBASE}
"""
        )
        return path

    def start(self, args, ready=None):
        p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(p)
        if ready:
            deadline = time.monotonic() + 60
            lines = []
            while time.monotonic() < deadline:
                line = p.stderr.readline()
                lines.append(line)
                if ready in line:
                    return p
                if p.poll() is not None:
                    break
            raise AssertionError(f"{args[0]} did not get ready: {''.join(lines)}")
        return p

    def stop(self, p, timeout=30):
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=timeout)
        assert p.returncode == 0, f"{p.args[0]} exited with {p.returncode}: {err[-3000:]}"
        return out, err

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for leftover in pathlib.Path("/dev/shm").glob(self.prefix + "*"):
            leftover.unlink()
        shutil.rmtree(self.root, ignore_errors=True)


@pytest.fixture
def sandbox(tmp_path, request):
    sb = Sandbox(tmp_path, "".join(c for c in request.node.name if c.isalnum())[:6])
    yield sb
    sb.close()


def replay_metrics(log: pathlib.Path):
    out = subprocess.run(
        [binary("kmpc"), "replay", str(log), "--json"], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)["metrics"]


def ros_robot(domain: int):
    """The robot over DDS: returns the states it went through and how many of its odometry
    messages were answered."""
    dp = DomainParticipant(domain)
    odom_topic = Topic(dp, "rt/odom", Odometry)
    cmd_topic = Topic(dp, "rt/cmd_vel", TwistStamped)
    writer = DataWriter(dp, odom_topic, qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5)))
    reader = DataReader(
        dp, cmd_topic, qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10))
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if (
            writer.get_publication_matched_status().current_count > 0
            and reader.get_subscription_matched_status().current_count > 0
        ):
            break
        time.sleep(0.05)
    else:
        raise AssertionError("the bridge was not discovered within 30 s")
    time.sleep(0.5)  # both sides' discovery settles
    x, v_applied = [0.0, 0.0, 0.0], 0.0
    base = 1_700_000_000 * 1_000_000_000
    answered, delta = 0, 0.0
    for k in range(STEPS):
        t = base + k * TS_NS
        writer.write(odometry(t, x, v_applied))
        command = None
        wait_until = time.monotonic() + 10.0
        while command is None and time.monotonic() < wait_until:
            for c in reader.take(N=16):
                if c.header.stamp.sec * 1_000_000_000 + c.header.stamp.nanosec == t:
                    command = c
            if command is None:
                time.sleep(0.0002)
        assert command is not None, f"no command answered odometry {k} within 10 s"
        answered += 1
        v, omega = command.twist.linear.x, command.twist.angular.z
        if abs(v) >= 1e-3:
            delta = math.atan(omega * WHEELBASE / v)
        x, v_applied = step(x, v, delta), v
    return answered


def test_cyclone_dds_robot_tracks_the_circle_like_the_iceoryx2_plant(sandbox):
    kmpcd, kmpc, bridge = binary("kmpcd"), binary("kmpc"), binary("kmpc-ros2")
    # the yardstick: kmpc plant on the iceoryx2 bus, lock-step
    first = sandbox.config("plant.toml", "plant.mcap")
    daemon = sandbox.start([kmpcd, "--config", str(first)], ready="kmpcd: ready")
    plant = subprocess.run(
        [kmpc, "plant", "--config", str(first), "--json"], capture_output=True, text=True, timeout=600
    )
    assert plant.returncode == 0, plant.stderr
    sandbox.stop(daemon)
    yardstick = replay_metrics(sandbox.tmp / "plant.mcap")

    # the same daemon with the bridge and the Cyclone DDS robot
    second = sandbox.config("ros.toml", "ros.mcap")
    daemon = sandbox.start([kmpcd, "--config", str(second)], ready="kmpcd: ready")
    bridge_p = sandbox.start([bridge, "--config", str(second), "--json"], ready="kmpc-ros2: ready")
    answered = ros_robot(sandbox.domain)
    out, err = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)
    metrics = replay_metrics(sandbox.tmp / "ros.mcap")

    assert answered == STEPS
    assert summary["states"] == STEPS and summary["odometry_rejected"] == 0, summary
    assert metrics["steps"] == STEPS, metrics
    for key in ("rmse_position_settled", "max_position_error_settled"):
        assert metrics[key] <= 1.05 * yardstick[key] + 1e-9, (key, metrics[key], yardstick[key])
    print(
        f"settled RMSE {metrics['rmse_position_settled']:.5f} m (iceoryx2 plant "
        f"{yardstick['rmse_position_settled']:.5f} m); bridge {summary}"
    )
