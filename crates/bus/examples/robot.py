"""A lock-step robot in Python that talks to kmpcd over iceoryx2 (docs/bus.md, "From Python"):
a kinematic bicycle (wheelbase 0.3 m, Ts = 0.05 s) that publishes its state, waits for the
daemon's answer and applies it. Without an answer for COMMAND_TIMEOUT it stops (v = 0, the
steering held), keeps publishing, and resumes on an answer to a state sent after the stop.

    pip install iceoryx2==0.10.0
    python3 crates/bus/examples/robot.py [ROBOT [SECONDS [IOX2_PREFIX [ROOT_PATH]]]]

ROBOT is `[bus] robot` (default "robot"), IOX2_PREFIX `[bus] iceoryx_prefix` (default "iox2_"),
ROOT_PATH `[bus] root_path` (iceoryx2's default when absent). tests/python/test_robot_example.py
runs it against kmpcd and checks that docs/bus.md shows this file's code.
"""
# -- docs/bus.md: from here
import ctypes
import math
import sys
import time
import iceoryx2 as iox2

F64, U64 = ctypes.c_double, ctypes.c_uint64

class RobotState(ctypes.Structure):
    _fields_ = [("stamp_ns", U64), ("sequence", U64), ("time", F64), ("x", F64), ("y", F64),
                ("theta", F64), ("v", F64), ("delta", F64), ("flags", U64)]
    @staticmethod
    def type_name() -> str:
        return "kmpc::RobotState"

class Command(ctypes.Structure):
    _fields_ = [("stamp_ns", U64), ("sequence", U64), ("state_sequence", U64), ("v", F64),
                ("delta", F64), ("mode", U64), ("flags", U64), ("session", U64)]
    @staticmethod
    def type_name() -> str:
        return "kmpc::Command"

ARGS = sys.argv[1:] + [None] * 4
ROBOT, PREFIX, ROOT = ARGS[0] or "robot", ARGS[2] or "iox2_", ARGS[3]   # the [bus] table
config = iox2.config.default()
config.global_cfg.prefix = iox2.FileName.new(PREFIX)
if ROOT:
    config.global_cfg.root_path = iox2.Path.new(ROOT if ROOT.endswith("/") else ROOT + "/")
node = (iox2.NodeBuilder.new().name(iox2.NodeName.new(f"kmpc-plant/{ROBOT}"))
        .config(config).create(iox2.ServiceType.Ipc))

def pubsub(topic, payload):       # the daemon's QoS, so that either side may create it
    return (node.service_builder(iox2.ServiceName.new(f"kmpc/{ROBOT}/{topic}"))
            .publish_subscribe(payload).subscriber_max_buffer_size(16)
            .subscriber_max_borrowed_samples(2).history_size(0).enable_safe_overflow(True)
            .max_publishers(1).max_subscribers(8).max_nodes(10).open_or_create())

def event(topic):
    return (node.service_builder(iox2.ServiceName.new(f"kmpc/{ROBOT}/{topic}")).event()
            .max_notifiers(1).max_listeners(8).max_nodes(10).open_or_create())

states = pubsub("state", RobotState).publisher_builder().create()
state_event = event("state").notifier_builder().create()
commands = pubsub("command", Command).subscriber_builder().buffer_size(16).create()
command_event = event("command").listener_builder().create()
waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
guard = waitset.attach_notification(command_event)

COMMAND_TIMEOUT = 0.5 + 3 * 0.05   # safety.command_timeout: stop_after + 3 Ts
last_delta, stopped_from = 0.0, None  # while stopped: the first state sent after the stop

def step(k, x, y, theta, v, delta, last=False):
    """Sends state k (pose and the actuators' v, delta); returns (v, delta, mode) to apply:
    the answer, or a stop (mode 2, the steering held) when none comes within COMMAND_TIMEOUT."""
    global last_delta, stopped_from
    sample = states.loan_uninit().write_payload(RobotState(
        stamp_ns=k * 50_000_000, sequence=k, time=k * 0.05, x=x, y=y, theta=theta, v=v,
        delta=delta, flags=1 if last else 0))
    sample.send()
    state_event.notify()
    wait = COMMAND_TIMEOUT if stopped_from is None else 0.05  # stopped: one period per state
    deadline = time.monotonic() + wait
    while (left := deadline - time.monotonic()) > 0:
        ready, _ = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs_f64(left))
        for attachment in ready:
            if attachment.has_event_from(guard):
                command_event.try_wait()
                while (c := commands.receive()) is not None:
                    cmd = c.payload().contents
                    if stopped_from is not None and cmd.state_sequence < stopped_from:
                        continue                   # an answer from before the stop
                    if cmd.state_sequence == k:
                        if stopped_from is not None:
                            print(f"commands again (state {k}): resuming", flush=True)
                        stopped_from, last_delta = None, cmd.delta
                        return cmd.v, cmd.delta, cmd.mode
    if stopped_from is None:
        print(f"no command for {COMMAND_TIMEOUT} s: stopping (v = 0, delta held at "
              f"{last_delta:.4f} rad)", flush=True)
        stopped_from = k + 1
    return 0.0, last_delta, 2                      # keep calling step: states keep going out
# -- docs/bus.md: to here


def main():
    """Drives the bicycle for SECONDS of robot time (default 10) and prints a summary."""
    seconds = float(ARGS[1] or 10.0)
    steps = round(seconds / 0.05)
    x = y = theta = v = delta = 0.0
    answered = stopped = 0
    for k in range(steps + 1):
        v, delta, mode = step(k, x, y, theta, v, delta, last=k == steps)
        if mode == 2 and stopped_from is not None:
            stopped += 1
        else:
            answered += 1
        if k % 20 == 0:
            print(f"t = {k * 0.05:.0f} s", flush=True)
        x += v * math.cos(theta) * 0.05    # one Euler step of the kinematic bicycle
        y += v * math.sin(theta) * 0.05
        theta += v * math.tan(delta) / 0.3 * 0.05
    print(f"{steps + 1} states sent, {answered} answered, {stopped} steps stopped for no "
          f"command; final pose X = {x:.3f} m, Y = {y:.3f} m, theta = {theta:.3f} rad, "
          f"v = {v} m/s", flush=True)


if __name__ == "__main__":
    main()
