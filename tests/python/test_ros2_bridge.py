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
import queue
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass

import pytest

from binaries import binary

pytest.importorskip("cyclonedds")
from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

TS = 0.05
TS_NS = 50_000_000
BASE_NS = 1_700_000_000 * 1_000_000_000
STEPS = 400
WHEELBASE = 0.5  # [ros2] wheelbase: the Twist's conversion, not the plant's
# the simulated plant (crates/sim: BicycleParams::plant, InputLimits::default, 4 RK4 sub-steps)
L, LR, K = 0.55, 0.30, 0.05
V_MAX, DELTA_MAX, SUBSTEPS = 1.5, 0.6, 4
# the daemon's watchdog far beyond what a slow debug solve takes, for the tracking tests
LENIENT_SAFETY = "hold_after_periods = 200.0\nstop_after = 20.0\n"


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
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Path(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    header: Header
    poses: sequence[PoseStamped]


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


@dataclass
class AckermannDrive(IdlStruct, typename="ackermann_msgs::msg::dds_::AckermannDrive_"):
    steering_angle: float32
    steering_angle_velocity: float32
    speed: float32
    acceleration: float32
    jerk: float32


@dataclass
class AckermannDriveStamped(IdlStruct, typename="ackermann_msgs::msg::dds_::AckermannDriveStamped_"):
    header: Header
    drive: AckermannDrive


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


@dataclass
class TruncatedOdometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    """A publisher with the wrong idea of `nav_msgs/Odometry`: the header and nothing else."""

    header: Header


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

    def config(
        self, name: str, log: str, extra: str = "", duration: float = 20.0, bench=False, safety=LENIENT_SAFETY
    ) -> pathlib.Path:
        """The run's configuration; the tests' lets a solve take up to 60 s (a debug build on a
        loaded machine still gives the answer the yardstick got), a benchmark's keeps the
        solver's defaults. `safety` is the `[safety]` table's body."""
        path = self.tmp / name
        solver = "" if bench else "[controller.solver]\ntime_limit = 60.0\n"
        path.write_text(
            f"""[bus]
robot = "ros"
iceoryx_prefix = "{self.prefix}"
root_path = "{self.root}"
{solver}[safety]
{safety}[logging]
path = "{self.tmp / log}"
[plant]
mode = "lock-step"
duration = {duration}
[ros2]
domain_id = {self.domain}
command = "twist-stamped"
wheelbase = {WHEELBASE}
{extra}"""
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

    def follow(self, p) -> "queue.Queue[str]":
        """From now on `p`'s stderr lines go to the queue returned (and to `stop`'s result)."""
        lines = queue.Queue()
        p.followed = []

        def read():
            for line in p.stderr:
                p.followed.append(line)
                lines.put(line)

        p.follower = threading.Thread(target=read, daemon=True)
        p.follower.start()
        return lines

    def stop(self, p, timeout=30):
        p.send_signal(signal.SIGTERM)
        if hasattr(p, "follower"):
            p.wait(timeout=timeout)
            p.follower.join(timeout=timeout)
            out, err = p.stdout.read(), "".join(p.followed)
        else:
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


def replay_summary(log: pathlib.Path) -> dict:
    """`kmpc replay --json` of the log: its metrics, faults and events."""
    out = subprocess.run(
        [binary("kmpc"), "replay", str(log), "--json"], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def replay_metrics(log: pathlib.Path):
    return replay_summary(log)["metrics"]


def replay_verify(log: pathlib.Path) -> dict:
    """`kmpc replay --verify --json` of the log, which must pass: its verification."""
    verify = subprocess.run(
        [binary("kmpc"), "replay", str(log), "--verify", "--json"], capture_output=True, text=True
    )
    assert verify.returncode == 0, verify.stdout[-3000:] + verify.stderr[-3000:]
    return json.loads(verify.stdout)["verification"]


class RosRobot:
    """The robot over DDS: publishes odometry, applies the command that answers it; can send a
    `nav_msgs/Path` (reliable) between two steps."""

    def __init__(self, domain: int, command: str = "twist-stamped"):
        """`command` is the bridge's `[ros2] command`: a `TwistStamped` or a `Twist` on
        `rt/cmd_vel`, or an `AckermannDriveStamped` on `rt/drive`."""
        dp = DomainParticipant(domain)
        self.ackermann, self.stamped = command == "ackermann", command != "twist"
        self.writer = DataWriter(
            dp, Topic(dp, "rt/odom", Odometry), qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        )
        reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10))
        command_topic = {
            "ackermann": lambda: Topic(dp, "rt/drive", AckermannDriveStamped),
            "twist-stamped": lambda: Topic(dp, "rt/cmd_vel", TwistStamped),
            "twist": lambda: Topic(dp, "rt/cmd_vel", Twist),
        }[command]()
        self.reader = DataReader(dp, command_topic, qos=reliable)
        # woken by a command's arrival (no polling)
        self.waitset = WaitSet(dp)
        self.waitset.attach(ReadCondition(self.reader, SampleState.Any | ViewState.Any | InstanceState.Any))
        self.path_writer = DataWriter(dp, Topic(dp, "rt/plan", Path), qos=reliable)
        self.plan_reader = DataReader(dp, Topic(dp, "rt/kmpc/predicted_path", Path), qos=reliable)
        self.plans = []  # the predicted paths received
        self.dp = dp
        self.x, self.v_applied, self.delta = [0.0, 0.0, 0.0], 0.0, 0.0
        self.states = []  # the state at each odometry message sent
        self.round_trips_ns = []  # odometry written -> its command taken, per step

    def wait_for_bridge(self, *endpoints):
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if all(e() > 0 for e in endpoints):
                time.sleep(0.5)  # both sides' discovery settles
                return
            time.sleep(0.05)
        raise AssertionError("the bridge was not discovered within 30 s")

    def discovered(self):
        self.wait_for_bridge(
            lambda: self.writer.get_publication_matched_status().current_count,
            lambda: self.reader.get_subscription_matched_status().current_count,
            lambda: self.path_writer.get_publication_matched_status().current_count,
            lambda: self.plan_reader.get_subscription_matched_status().current_count,
        )

    def step(self, k: int) -> None:
        """Odometry `k`, then the command whose stamp is its stamp (a `Twist` has none: the
        next command), applied for one period."""
        t = BASE_NS + k * TS_NS
        self.states.append(list(self.x))
        message = odometry(t, self.x, self.v_applied)
        sent = time.perf_counter_ns()
        self.writer.write(message)
        command = None
        wait_until = sent + 10_000_000_000
        while command is None and time.perf_counter_ns() < wait_until:
            for c in self.reader.take(N=16):
                if not self.stamped or stamp_ns(c.header.stamp) == t:
                    command = c
            if command is None:
                self.waitset.wait(duration(milliseconds=100))
        self.round_trips_ns.append(time.perf_counter_ns() - sent)
        assert command is not None, f"no command answered odometry {k} within 10 s"
        self.plans.extend(self.plan_reader.take(N=16))
        if self.ackermann:
            v, self.delta = command.drive.speed, command.drive.steering_angle
        else:
            twist = command.twist if self.stamped else command
            v, omega = twist.linear.x, twist.angular.z
            if abs(v) >= 1e-3:
                self.delta = math.atan(omega * WHEELBASE / v)
        self.x, self.v_applied = step(self.x, v, self.delta), v

    def listen(self, seconds: float) -> list:
        """The commands that arrive in the next `seconds` while no odometry is sent, with the
        time (s) since the call at which each was taken."""
        start, got = time.monotonic(), []
        while (left := seconds - (time.monotonic() - start)) > 0:
            self.waitset.wait(duration(milliseconds=max(1, min(100, int(left * 1000)))))
            got.extend((time.monotonic() - start, c) for c in self.reader.take(N=16))
        return got

    def speed_of(self, command) -> float:
        if self.ackermann:
            return command.drive.speed
        return (command.twist if self.stamped else command).linear.x

    def send_path(self, points, stamps_ns=None) -> None:
        """A `nav_msgs/Path` of `(X, Y)` poses with zero stamps, as planners publish them, or
        stamped with `stamps_ns`."""
        now = BASE_NS + len(self.states) * TS_NS
        stamps_ns = stamps_ns or [0] * len(points)
        poses = [
            PoseStamped(
                Header(Time(t // 1_000_000_000, t % 1_000_000_000), "odom"),
                Pose(Point(x, y, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0)),
            )
            for (x, y), t in zip(points, stamps_ns)
        ]
        self.path_writer.write(Path(Header(Time(now // 1_000_000_000, now % 1_000_000_000), "odom"), poses))


def ros_robot(domain: int, command: str) -> RosRobot:
    """The circle, every odometry message answered."""
    robot = RosRobot(domain, command)
    robot.discovered()
    for k in range(STEPS):
        robot.step(k)
    # the last plans: until none came for 0.5 s (a loaded machine delays them)
    quiet_since, deadline = time.monotonic(), time.monotonic() + 10
    while time.monotonic() - quiet_since < 0.5 and time.monotonic() < deadline:
        time.sleep(0.05)
        late = robot.plan_reader.take(N=16)
        if late:
            robot.plans.extend(late)
            quiet_since = time.monotonic()
    return robot


def stamp_ns(t: Time) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def check_predicted_paths(robot: RosRobot, steps, published: int) -> None:
    """One `nav_msgs/Path` on /kmpc/predicted_path per solve of the log's steps (`published`,
    the bridge's count, is exact; the peer may miss one now and then on a loaded machine: a
    reliable keep-last-10 writer drops a sample it could not repair before ten newer ones):
    each stamped with the odometry it was solved at, starting at that state, poses one period
    apart over the horizon, on the circle."""
    solves = {s["state_sequence"]: s for s in steps if s["report"]["solved"]}
    assert published == len(solves) > 0, (published, len(solves))
    missed = sorted(set(solves) - {(stamp_ns(p.header.stamp) - BASE_NS) // TS_NS for p in robot.plans})
    assert len(robot.plans) + len(missed) == len(solves) and len(missed) <= 2, (len(robot.plans), missed)
    for plan in robot.plans:
        k = (stamp_ns(plan.header.stamp) - BASE_NS) // TS_NS
        step = solves[k]
        assert stamp_ns(plan.header.stamp) == BASE_NS + k * TS_NS, (k, plan.header)
        assert plan.header.frame_id == "odom"
        assert len(plan.poses) == step["report"]["horizon"] + 1
        first = plan.poses[0].pose
        assert math.dist((first.position.x, first.position.y), robot.states[k][:2]) < 1e-12
        q = first.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        assert abs(math.remainder(yaw - robot.states[k][2], 2 * math.pi)) < 1e-9
        for i, pose in enumerate(plan.poses):
            assert stamp_ns(pose.header.stamp) == BASE_NS + (k + i) * TS_NS
            if k >= 100:  # settled: the plan is on the circle
                radial = math.dist((pose.pose.position.x, pose.pose.position.y), (0.0, 3.0)) - 2.0
                assert abs(radial) < 0.01, (k, i, radial)


@pytest.mark.parametrize("command", ["twist-stamped", "twist"])
def test_cyclone_dds_robot_tracks_the_circle_like_the_iceoryx2_plant(sandbox, command):
    """The circle over DDS beside the iceoryx2 plant, with the command as a `TwistStamped`
    (matched to its odometry by the stamp) and as a plain `Twist` (the default kind, Nav2's)."""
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
    second.write_text(second.read_text().replace('command = "twist-stamped"', f'command = "{command}"'))
    daemon = sandbox.start([kmpcd, "--config", str(second)], ready="kmpcd: ready")
    bridge_p = sandbox.start([bridge, "--config", str(second), "--json"], ready="kmpc-ros2: ready")
    robot = ros_robot(sandbox.domain, command)
    out, err = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)
    metrics = replay_metrics(sandbox.tmp / "ros.mcap")

    assert len(robot.states) == STEPS
    steps = log_messages(sandbox.tmp / "ros.mcap", ["/controller/step"])["/controller/step"]
    check_predicted_paths(robot, steps, summary["predicted_paths"])
    assert summary["states"] == STEPS and summary["odometry_rejected"] == 0, summary
    assert metrics["steps"] == STEPS, metrics
    for key in ("rmse_position_settled", "max_position_error_settled"):
        assert metrics[key] <= 1.05 * yardstick[key] + 1e-9, (key, metrics[key], yardstick[key])
    print(
        f"settled RMSE {metrics['rmse_position_settled']:.5f} m (iceoryx2 plant "
        f"{yardstick['rmse_position_settled']:.5f} m); bridge {summary}"
    )


SWITCH = 200  # the step at which the robot sends the new path
ARC_RADIUS, PATH_SPEED, POSE_SPACING = 2.5, 1.0, 0.1
SETTLE = 60  # steps after the switch before the new path's error counts (3 s)
# the bound on the new path's settled error (m): the circle before the switch settles to
# 0.3 mm, the new path measured 0.44 mm RMSE and 0.67 mm at most (docs/ros2.md)
RMSE_NEW_PATH, MAX_NEW_PATH = 0.002, 0.005


def arc(start, heading, s: float):
    """The point `s` metres along the clockwise circle of radius ARC_RADIUS tangent to the
    heading at `start` (the old circle turns counter-clockwise: this one turns the other way)."""
    cx = start[0] + ARC_RADIUS * math.sin(heading)
    cy = start[1] - ARC_RADIUS * math.cos(heading)
    a = heading + math.pi / 2 - s / ARC_RADIUS
    return cx + ARC_RADIUS * math.cos(a), cy + ARC_RADIUS * math.sin(a)


def log_messages(path: pathlib.Path, topics):
    """The JSON messages of `topics` in the kmpcd log, by topic, read with the `mcap` package."""
    reader = pytest.importorskip("mcap.reader")
    out = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _, channel, message in reader.make_reader(f).iter_messages(topics=list(topics)):
            out[channel.topic].append(json.loads(message.data))
    return out


def wait_for_line(lines: "queue.Queue[str]", text: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} within {timeout} s")


def test_a_path_sent_over_dds_mid_run_switches_the_reference_and_the_robot_follows_it(sandbox):
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    config = sandbox.config("ros.toml", "ros.mcap", f"path_speed = {PATH_SPEED}\n")
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    daemon_lines = sandbox.follow(daemon)
    bridge_p = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    bridge_lines = sandbox.follow(bridge_p)
    robot = RosRobot(sandbox.domain)
    robot.discovered()
    for k in range(SWITCH):
        robot.step(k)
    # a planner's path from where the robot is now: 13 m of a circle turning the other way,
    # poses 0.1 m apart without stamps (timed by the bridge at path_speed)
    start, heading = robot.x[:2], robot.x[2]
    n = int(13.0 / POSE_SPACING) + 1
    robot.send_path([arc(start, heading, i * POSE_SPACING) for i in range(n)])
    wait_for_line(bridge_lines, "sent to kmpcd as reference path 0", 10.0)
    wait_for_line(daemon_lines, "reference path 0 taken", 10.0)
    for k in range(SWITCH, STEPS):
        robot.step(k)
    out, _ = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)
    assert summary["paths"] == 1 and summary["paths_refused"] == 0, summary
    assert summary["states"] == STEPS, summary

    # the robot follows the new path: its error to the path's point at the time since the
    # switch, from 3 s after it to the end
    errors = [
        math.dist(robot.states[k][:2], arc(start, heading, (k - SWITCH) * TS * PATH_SPEED))
        for k in range(SWITCH + SETTLE, STEPS)
    ]
    rmse = math.sqrt(sum(e * e for e in errors) / len(errors))
    # the circle's settled error before the switch, from the same run
    circle = [
        abs(math.dist(robot.states[k][:2], (0.0, 3.0)) - 2.0) for k in range(SWITCH - 100, SWITCH)
    ]
    # ... and how far the robot is from the old circle at the end: it left it
    away = abs(math.dist(robot.states[-1][:2], (0.0, 3.0)) - 2.0)
    print(
        f"new path: settled RMSE {rmse:.5f} m, max {max(errors):.5f} m; the circle before the "
        f"switch: max radial error {max(circle):.5f} m; off the old circle at the end {away:.3f} m"
    )
    assert rmse <= RMSE_NEW_PATH and max(errors) <= MAX_NEW_PATH, (rmse, max(errors))
    assert away > 1.0, away

    # the log has the path, its verdict and the switch at the step where it was sent, and the
    # reference points from there on are the new path's
    log = sandbox.tmp / "ros.mcap"
    m = log_messages(log, ["/reference/update", "/events", "/reference"])
    (update,) = m["/reference/update"]
    assert update["refused"] is None and update["sequence"] == 0, update
    assert len(update["points"]) == n
    switches = [e for e in m["/events"] if e["kind"] == "reference-switched"]
    assert [e["state_sequence"] for e in switches] == [SWITCH], switches
    reference = {r["sequence"]: r for r in m["/reference"]}
    for k in range(SWITCH, STEPS, 20):
        r = reference[k]
        want = arc(start, heading, (k - SWITCH) * TS * PATH_SPEED)
        assert math.dist((r["x"], r["y"]), want) < 2e-3, (k, r, want)
    # and replay --verify re-runs the daemon's core with the path fed back where it came
    v = replay_verify(log)
    assert v["passed"] and v["reference_switches"] == 1, v


def test_ackermann_commands_refused_paths_and_a_stamped_path_over_dds(sandbox):
    """The bridge with `command = "ackermann"`: the robot takes speed and steering angle from
    `rt/drive` and tracks the circle as with the Twist. Mid-run, three paths the reference must
    not take (one pose, a NaN coordinate: the bridge refuses them; one at 50 m/s: the daemon
    refuses it) leave the circle in place, and a path timed by its poses' stamps then switches
    the reference, and the robot follows it."""
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    extra = 'command_topic = "/drive"\n'
    config = sandbox.config("ros.toml", "ros.mcap", extra)
    config.write_text(config.read_text().replace('command = "twist-stamped"', 'command = "ackermann"'))
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    daemon_lines = sandbox.follow(daemon)
    bridge_p = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    bridge_lines = sandbox.follow(bridge_p)
    robot = RosRobot(sandbox.domain, "ackermann")
    robot.discovered()
    for k in range(SWITCH):
        robot.step(k)
        if k == 120:
            robot.send_path([(0.0, 0.0)])
            wait_for_line(bridge_lines, "Path refused", 10.0)
        if k == 140:
            robot.send_path([(0.0, 0.0), (float("nan"), 1.0), (2.0, 2.0)])
            wait_for_line(bridge_lines, "Path refused", 10.0)
        if k == 160:
            # 50 m/s along a straight line: beyond the input box's speed
            robot.send_path([(0.0, 0.0), (50.0, 0.0)], [BASE_NS, BASE_NS + 1_000_000_000])
            wait_for_line(daemon_lines, "reference path 0 refused", 10.0)
    # the circle before the paths: the refused ones left it in place
    circle = [abs(math.dist(robot.states[k][:2], (0.0, 3.0)) - 2.0) for k in range(100, SWITCH)]
    # a path timed by its stamps: 13 m of the clockwise arc at 1 m/s, poses 0.1 s apart
    start, heading = robot.x[:2], robot.x[2]
    n = int(13.0 / POSE_SPACING) + 1
    stamps = [BASE_NS + SWITCH * TS_NS + i * 100_000_000 for i in range(n)]
    robot.send_path([arc(start, heading, i * POSE_SPACING) for i in range(n)], stamps)
    # the bridge sent two of the four paths: the daemon's sequences 0 (refused) and 1
    wait_for_line(daemon_lines, "reference path 1 taken", 10.0)
    for k in range(SWITCH, STEPS):
        robot.step(k)
    out, _ = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)
    assert summary["states"] == STEPS, summary
    assert summary["paths"] == 4 and summary["paths_refused"] == 2, summary

    errors = [
        math.dist(robot.states[k][:2], arc(start, heading, (k - SWITCH) * TS * 1.0))
        for k in range(SWITCH + SETTLE, STEPS)
    ]
    rmse = math.sqrt(sum(e * e for e in errors) / len(errors))
    print(
        f"ackermann: the circle's max radial error {max(circle):.5f} m before the switch; the "
        f"stamped path's settled RMSE {rmse:.5f} m, max {max(errors):.5f} m"
    )
    # the commands are float32: the circle still settles to the Twist run's millimetre
    assert max(circle) < 0.005, max(circle)
    assert rmse <= RMSE_NEW_PATH and max(errors) <= MAX_NEW_PATH, (rmse, max(errors))

    log = sandbox.tmp / "ros.mcap"
    m = log_messages(log, ["/reference/update", "/events"])
    updates = m["/reference/update"]
    assert [u["sequence"] for u in updates] == [0, 1], updates
    assert updates[0]["refused"] and updates[1]["refused"] is None, updates
    switches = [e for e in m["/events"] if e["kind"] == "reference-switched"]
    assert [e["state_sequence"] for e in switches] == [SWITCH], switches
    assert replay_verify(log)["passed"]


QUIET_AT = 100  # the step after which the robot's odometry goes quiet, or its bridge dies
# the daemon's watchdog for the stale-odometry test: a hold after 10 periods (0.5 s) without
# odometry, a stop after 2 s; the bridge's own stop comes 3 periods after that (2.15 s) since
# the last command
WATCHDOG_SAFETY = "hold_after_periods = 10.0\nstop_after = 2.0\n"


def radial_errors(robot: RosRobot, steps) -> list:
    """The distance of the robot to the circle (centre (0, 3), radius 2) at `steps`."""
    return [abs(math.dist(robot.states[k][:2], (0.0, 3.0)) - 2.0) for k in steps]


def test_stale_odometry_over_dds_gets_the_daemons_hold_then_its_stop_and_control_resumes(sandbox):
    """The robot's odometry stops for 3 s (a driver that hangs) while it keeps listening: the
    daemon's watchdog holds the last safe command after 0.5 s, then stops the robot (v = 0)
    at 2 s, and the bridge hands both on over DDS, stamped with the last odometry's stamp.
    When odometry comes back, the daemon answers it again and the robot goes on tracking."""
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    config = sandbox.config("ros.toml", "ros.mcap", safety=WATCHDOG_SAFETY)
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    bridge_p = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    robot = RosRobot(sandbox.domain)
    robot.discovered()
    for k in range(QUIET_AT):
        robot.step(k)
    last_speed = robot.v_applied
    quiet = robot.listen(3.0)
    for k in range(QUIET_AT, STEPS):
        robot.step(k)
    out, _ = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)

    print(f"while quiet: {[(round(t, 3), robot.speed_of(c)) for t, c in quiet]}; bridge {summary}")
    last_stamp = BASE_NS + (QUIET_AT - 1) * TS_NS
    assert [stamp_ns(c.header.stamp) for _, c in quiet] == [last_stamp] * len(quiet), quiet
    speeds = [robot.speed_of(c) for _, c in quiet]
    # first the hold (the last safe command: the robot's speed), then the stop, and nothing
    # else: the bridge's own stop would come at 2.15 s after the daemon's
    assert len(speeds) == 2, quiet
    assert speeds[0] == pytest.approx(last_speed, abs=0.05) and speeds[0] > 0.5, speeds
    assert speeds[1] == 0.0, speeds
    assert quiet[0][0] < quiet[1][0], quiet
    assert summary["states"] == STEPS and summary["command_timeouts"] == 0, summary
    report = replay_summary(sandbox.tmp / "ros.mcap")
    assert report["faults"].get("stale-hold") == 1 and report["faults"].get("stale-stop") == 1, report
    # control resumed: the robot is back on the circle at the end
    settled = radial_errors(robot, range(STEPS - 100, STEPS))
    assert max(settled) < 0.005, max(settled)


def test_a_killed_bridge_is_a_dead_plant_to_the_daemon_and_a_new_bridge_is_served(sandbox):
    """The bridge is SIGKILLed mid-run: the daemon's dead-node rule (the plant's node, which
    the bridge holds, found dead) stops the session and commands a stop; a bridge started
    again starts a new session, and the robot, which kept its DDS endpoints, is served again
    and tracks the circle."""
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    config = sandbox.config("ros.toml", "ros.mcap")
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    daemon_lines = sandbox.follow(daemon)
    first = sandbox.start([bridge, "--config", str(config)], ready="kmpc-ros2: ready")
    robot = RosRobot(sandbox.domain)
    robot.discovered()
    for k in range(QUIET_AT):
        robot.step(k)
    first.kill()
    first.wait(timeout=10)
    wait_for_line(daemon_lines, "plant-died", 10.0)
    matched = robot.reader.get_subscription_matched_status().total_count
    second = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    robot.wait_for_bridge(lambda: robot.reader.get_subscription_matched_status().total_count - matched)
    for k in range(QUIET_AT, STEPS):
        robot.step(k)
    out, _ = sandbox.stop(second)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)

    assert summary["states"] == STEPS - QUIET_AT, summary
    report = replay_summary(sandbox.tmp / "ros.mcap")
    assert report["faults"].get("plant-died") == 1, report
    assert report["events"].get("session-start") == 2, report
    m = log_messages(sandbox.tmp / "ros.mcap", ["/faults", "/command"])
    died = next(f for f in m["/faults"] if f["kind"] == "plant-died")
    stops = [c for c in m["/command"] if c["mode"] == 2 and c["state_sequence"] == died["state_sequence"]]
    assert stops, died
    settled = radial_errors(robot, range(STEPS - 100, STEPS))
    print(f"dead bridge: {died}; the second session's last 5 s off the circle by {max(settled):.5f} m at most")
    assert max(settled) < 0.005, max(settled)


def diagnostics_reader(robot: RosRobot) -> DataReader:
    """The peer's reader of `rt/diagnostics` (reliable, keep last 10)."""
    return DataReader(
        robot.dp,
        Topic(robot.dp, "rt/diagnostics", DiagnosticArray),
        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10)),
    )


def test_bad_odometry_over_dds_is_rejected_and_said_and_the_bridge_keeps_running(sandbox):
    """Between the circle's odometry messages, three bad ones: a message from a publisher
    whose `nav_msgs/Odometry` has only a header (it cannot be read), a NaN position, and a
    stamp that goes back 5 periods. The bridge says each on stderr, answers none of them, and
    every good message is still answered; its `/diagnostics` (read by the peer) count the
    three rejections, with the controller's status beside them."""
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    config = sandbox.config("ros.toml", "ros.mcap")
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    bridge_p = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    bridge_lines = sandbox.follow(bridge_p)
    robot = RosRobot(sandbox.domain)
    diagnostics = diagnostics_reader(robot)
    # the wrong type comes from a participant of its own (one participant, one type per name)
    wrong_dp = DomainParticipant(sandbox.domain)
    wrong = DataWriter(
        wrong_dp,
        Topic(wrong_dp, "rt/odom", TruncatedOdometry),
        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5)),
    )
    robot.wait_for_bridge(lambda: wrong.get_publication_matched_status().current_count)
    robot.discovered()
    received = []
    for k in range(STEPS):
        if k == 50:
            t = BASE_NS + k * TS_NS
            wrong.write(TruncatedOdometry(Header(Time(t // 1_000_000_000, t % 1_000_000_000), "odom")))
            wait_for_line(bridge_lines, "cannot be read", 10.0)
        if k == 60:
            robot.writer.write(odometry(BASE_NS + k * TS_NS, [float("nan"), 0.0, 0.0], 1.0))
            wait_for_line(bridge_lines, "odometry rejected", 10.0)
        if k == 70:
            robot.writer.write(odometry(BASE_NS + (k - 5) * TS_NS, robot.x, robot.v_applied))
            wait_for_line(bridge_lines, "odometry rejected", 10.0)
        if k == 80:
            time.sleep(1.1)  # the next diagnostics (at most 1 Hz, with the daemon's status) are due
        robot.step(k)
        received.extend(diagnostics.take(N=16))
    time.sleep(0.2)
    received.extend(diagnostics.take(N=16))
    out, _ = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])
    sandbox.stop(daemon)

    assert summary["odometry_rejected"] == 3 and summary["states"] == STEPS, summary
    assert summary["odometry"] == STEPS + 2, summary  # the unreadable one is not received
    statuses = [status for array_ in received for status in array_.status]
    bridge_status = [st for st in statuses if st.name == "kmpc: ros2 bridge"]
    controller = [st for st in statuses if st.name == "kmpc: controller"]
    assert bridge_status and controller, [st.name for st in statuses]
    counts = [{kv.key: int(kv.value) for kv in st.values} for st in bridge_status]
    print(f"diagnostics: {len(received)} arrays; the bridge's: {counts}")
    assert all(st.level == 0 for st in bridge_status), [(st.level, st.message) for st in bridge_status]
    rejected = [c["odometry rejected"] for c in counts]
    assert rejected == sorted(rejected) and rejected[-1] == 3, counts
    assert all(c["states"] + c["odometry rejected"] <= c["odometry"] + 1 for c in counts), counts
    # STALE (3) only before the daemon's first status, OK from then on
    levels = [st.level for st in controller]
    first_ok = levels.index(0)
    assert set(levels[:first_ok]) <= {3} and set(levels[first_ok:]) == {0}, [(st.level, st.message) for st in controller]
    settled = radial_errors(robot, range(STEPS - 100, STEPS))
    assert max(settled) < 0.005, max(settled)


def test_a_killed_kmpcd_stops_the_robot_through_the_bridge_and_its_diagnostics_say_so(sandbox):
    """kmpcd is SIGKILLed mid-run while the robot keeps publishing odometry at 20 Hz: after
    `safety.command_timeout` (stop_after + 3 Ts = 2.15 s) without a command the bridge stops the
    robot (v = 0) and repeats the stop with every odometry message; its diagnostics turn the
    controller STALE (no status for 2 s) and itself ERROR ("stopped: no command from kmpcd")."""
    kmpcd, bridge = binary("kmpcd"), binary("kmpc-ros2")
    config = sandbox.config("ros.toml", "ros.mcap", safety=WATCHDOG_SAFETY)
    daemon = sandbox.start([kmpcd, "--config", str(config)], ready="kmpcd: ready")
    bridge_p = sandbox.start([bridge, "--config", str(config), "--json"], ready="kmpc-ros2: ready")
    robot = RosRobot(sandbox.domain)
    diagnostics = diagnostics_reader(robot)
    robot.discovered()
    for k in range(QUIET_AT):
        robot.step(k)
    diagnostics.take(N=64)
    daemon.kill()
    killed = time.monotonic()
    commands, arrays = [], []
    for k in range(QUIET_AT, QUIET_AT + 80):  # 4 s of odometry, no answer
        robot.writer.write(odometry(BASE_NS + k * TS_NS, robot.x, robot.v_applied))
        time.sleep(TS)
        commands.extend((time.monotonic() - killed, c) for c in robot.reader.take(N=16))
        arrays.extend(diagnostics.take(N=16))
    out, _ = sandbox.stop(bridge_p)
    summary = json.loads(out.strip().splitlines()[-1])

    stops = [(t, c) for t, c in commands if robot.speed_of(c) == 0.0]
    print(f"after the kill: {len(commands)} commands, the first stop at {stops[0][0] if stops else None} s; {summary}")
    assert summary["command_timeouts"] == 1, summary
    # nothing but stops after the kill (the daemon answered every odometry before it), the
    # first one 2.15 s after the last command, then one per odometry message
    assert stops and len(stops) == len(commands), [(t, robot.speed_of(c)) for t, c in commands]
    assert 1.5 < stops[0][0] < 3.5, stops[0][0]
    assert len(stops) >= 20, len(stops)
    statuses = {}
    for a in arrays:
        for st in a.status:
            statuses.setdefault(st.name, []).append((st.level, st.message))
    print(f"diagnostics after the kill: {statuses}")
    stale = [m for level, m in statuses["kmpc: controller"] if level == 3]
    assert stale and all(m.startswith("no status from kmpcd for ") for m in stale), statuses
    assert (2, "stopped: no command from kmpcd") in statuses["kmpc: ros2 bridge"], statuses


def percentiles_us(ns):
    """p50, p99 and max (µs) as kmpc's latency summaries compute them (nearest rank)."""
    v = sorted(ns)
    at = lambda q: v[min(len(v), max(1, math.ceil(q * len(v)))) - 1] / 1000.0  # noqa: E731
    return {"n": len(v), "p50_us": at(0.5), "p99_us": at(0.99), "max_us": v[-1] / 1000.0}


def bench(steps: int) -> dict:
    """Odometry -> command through DDS on loopback: the Cyclone DDS peer's round trip (its
    odometry written -> the command answering it taken) and the bridge's part of it (odometry
    received -> command published: the iceoryx2 bus both ways and the daemon's step), kmpcd on
    the circle with a solve every step (periodic MPC, N = 25, logging on) for `steps` steps;
    beside it `kmpc bench-bus`, the iceoryx2 path's benchmark (APST-MPC: steps with and without
    a solve), in the same session."""
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="krbench"))
    sb = Sandbox(tmp, "bench")
    try:
        seconds = steps * TS
        extra = f"[controller]\nschedule = \"periodic\"\n[reference]\nduration = {seconds}\n"
        kmpcd, kmpc, bridge = binary("kmpcd"), binary("kmpc"), binary("kmpc-ros2")
        iceoryx2 = subprocess.run(
            [kmpc, "bench-bus", "--json", "--runs", "5", "--log-seconds", "0"],
            capture_output=True,
            text=True,
            check=True,
        )
        second = sb.config("ros.toml", "ros.mcap", extra, seconds, bench=True)
        daemon = sb.start([kmpcd, "--config", str(second)], ready="kmpcd: ready")
        bridge_p = sb.start([bridge, "--config", str(second), "--json"], ready="kmpc-ros2: ready")
        robot = RosRobot(sb.domain)
        robot.discovered()
        for k in range(steps):
            robot.step(k)
        out, _ = sb.stop(bridge_p)
        sb.stop(daemon)
        summary = json.loads(out.strip().splitlines()[-1])
        steps_logged = log_messages(tmp / "ros.mcap", ["/controller/step"])["/controller/step"]
        p50, p99, top, n = summary["latency_us"]
        return {
            "steps": steps,
            "solves": sum(1 for s in steps_logged if s["report"]["solved"]),
            "binaries": kmpcd,
            "load_average": os.getloadavg(),
            "dds_round_trip": percentiles_us(robot.round_trips_ns),
            "bridge_odometry_to_command": {"n": int(n), "p50_us": p50, "p99_us": p99, "max_us": top},
            "iceoryx2_bench_bus": {k: v for k, v in json.loads(iceoryx2.stdout).items() if k in ("solve", "no_solve")},
        }
    finally:
        sb.close()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(
        description="Benchmark: odometry -> command through Cyclone DDS and kmpc-ros2 on loopback, "
        "beside kmpc plant on the iceoryx2 bus, the same kmpcd (a solve every step). Prints JSON. "
        "KMPC_PROFILE=release for the release binaries."
    )
    parser.add_argument("--bench", type=int, default=10_000, metavar="STEPS")
    print(json.dumps(bench(parser.parse_args().bench), indent=2))
