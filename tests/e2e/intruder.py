"""A foreign process on the bus, for the intrusion tests (tests/e2e/tests/intruder.rs).

It does what the attack in issue 14 did: it opens `<prefix>/<robot>/state` with the QoS of
docs/bus.md under a node of its own name, and publishes `RobotState` samples with the sequence
10^9 + k at x = 5, y = -5, every 50 ms. A publisher that iceoryx2 refuses (the slot is taken)
is tried again at the same period, holding the service open all the while. At the end it
prints one JSON line: how many attempts were refused, how many states went out, its pid.

    python3 intruder.py --prefix P --root DIR [--robot R] [--count 40] [--wait-for-publisher]
"""

import argparse
import ctypes
import json
import os
import sys
import time

import iceoryx2 as iox2

U64, F64 = ctypes.c_uint64, ctypes.c_double


class RobotState(ctypes.Structure):
    """docs/bus.md, `kmpc::RobotState` (72 bytes)."""

    _fields_ = [("stamp_ns", U64), ("sequence", U64), ("time", F64), ("x", F64), ("y", F64),
                ("theta", F64), ("v", F64), ("delta", F64), ("flags", U64)]

    @staticmethod
    def type_name() -> str:
        return "kmpc::RobotState"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prefix", required=True, help="iceoryx2 global prefix ([bus] iceoryx_prefix)")
    ap.add_argument("--root", required=True, help="iceoryx2 root path ([bus] root_path)")
    ap.add_argument("--robot", default="e2e")
    ap.add_argument("--node", default="intruder", help="the intruder's node name")
    ap.add_argument("--count", type=int, default=40, help="publish attempts (one per period)")
    ap.add_argument("--period", type=float, default=0.05)
    ap.add_argument("--wait-for-publisher", action="store_true",
                    help="first wait (up to 60 s) until somebody publishes states")
    ap.add_argument("--linger", type=float, default=0.0,
                    help="seconds to keep the node and service open after the last attempt")
    args = ap.parse_args()

    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(args.prefix)
    root = args.root if args.root.endswith("/") else args.root + "/"
    config.global_cfg.root_path = iox2.Path.new(root)
    node = (iox2.NodeBuilder.new().name(iox2.NodeName.new(args.node))
            .config(config).create(iox2.ServiceType.Ipc))
    name = iox2.ServiceName.new(f"kmpc/{args.robot}/state")
    service = (node.service_builder(name).publish_subscribe(RobotState)
               .subscriber_max_buffer_size(16).subscriber_max_borrowed_samples(2)
               .history_size(0).enable_safe_overflow(True)
               .max_publishers(1).max_subscribers(8).max_nodes(10).open_or_create())
    event = (node.service_builder(name).event()
             .max_notifiers(1).max_listeners(8).max_nodes(10).open_or_create())

    if args.wait_for_publisher:
        deadline = time.monotonic() + 60.0
        while service.dynamic_config.number_of_publishers == 0:
            if time.monotonic() > deadline:
                print(json.dumps({"error": "nobody published states within 60 s"}))
                return 2
            time.sleep(0.005)

    publisher = notifier = None
    refused, published, errors = 0, 0, []
    for k in range(args.count):
        if publisher is None:
            try:
                publisher = service.publisher_builder().create()
                notifier = event.notifier_builder().create()
            except Exception as e:  # iceoryx2 refuses: ExceedsMaxSupportedPublishers
                publisher = notifier = None
                refused += 1
                if len(errors) < 3:
                    errors.append(repr(e))
        if publisher is not None:
            sample = publisher.loan_uninit().write_payload(RobotState(
                stamp_ns=(10**9 + k) * 50_000_000, sequence=10**9 + k, time=(10**9 + k) * 0.05,
                x=5.0, y=-5.0, theta=0.0, v=0.0, delta=0.0, flags=0))
            sample.send()
            if notifier is not None:
                notifier.notify()
            published += 1
        if k == 0:
            print(json.dumps({"started": True, "pid": os.getpid(),
                              "publisher": publisher is not None}), flush=True)
        time.sleep(args.period)
    time.sleep(args.linger)
    print(json.dumps({"pid": os.getpid(), "attempts": args.count, "refused": refused,
                      "published": published, "errors": errors}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
