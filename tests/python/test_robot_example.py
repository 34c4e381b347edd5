"""The Python robot of docs/bus.md ("From Python"), crates/bus/examples/robot.py: the code the
doc shows is this file's, and the robot drives under kmpcd, then stops (v = 0, the steering
held) within the command timeout when kmpcd is SIGKILLed and never restarted.

Runs the real daemon (lock-step) on a bus of its own (own iceoryx2 prefix and root directory;
its shared memory is removed afterwards).
"""
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import time

import pytest

from binaries import clean_up, start_kmpcd

pytest.importorskip("iceoryx2")

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "crates/bus/examples/robot.py"


def test_the_doc_shows_the_example_file():
    doc = (ROOT / "docs/bus.md").read_text()
    section = doc[doc.index("## From Python"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    code = EXAMPLE.read_text()
    shown = code[code.index("# -- docs/bus.md: from here\n") + 28:code.index("# -- docs/bus.md: to here")]
    assert block == shown


def test_the_python_robot_follows_kmpcd_and_stops_when_it_is_killed(tmp_path):
    prefix = f"kpyrob{os.getpid()}_"
    # iceoryx2's event sockets live under the root: a short path (a socket path has 108 bytes)
    root = pathlib.Path(tempfile.mkdtemp(prefix="kpyrob", dir="/tmp"))
    config = tmp_path / "kmpcd.toml"
    config.write_text(
        f'[bus]\nrobot = "pyrobot"\niceoryx_prefix = "{prefix}"\nroot_path = "{root}"\n'
        '[reference.path]\nkind = "circle"\n[plant]\nmode = "lock-step"\n'
    )
    daemon = start_kmpcd(config)
    robot = None
    try:
        robot = subprocess.Popen(
            [sys.executable, str(EXAMPLE), "pyrobot", "5", prefix, str(root)],
            stdout=subprocess.PIPE, text=True,
        )
        lines = []
        for line in robot.stdout:
            lines.append(line.rstrip("\n"))
            if line.startswith("t = 2 s"):
                daemon.kill()
                killed = time.monotonic()
                daemon.wait(timeout=10)
            if line.startswith("no command for "):
                stopped_after = time.monotonic() - killed
        assert robot.wait(timeout=60) == 0, lines
    finally:
        clean_up((daemon, robot), prefix, root)
    stop = next(l for l in lines if l.startswith("no command for "))
    assert stop.startswith("no command for 0.65 s: stopping (v = 0, delta held at "), stop
    # the first state after the kill waits the timeout: the stop comes within timeout + 1 period
    assert stopped_after < 0.65 + 0.05 + 0.5, stopped_after  # slack for a loaded machine
    summary = lines[-1]
    m = re.fullmatch(r"101 states sent, (\d+) answered, (\d+) steps stopped for no command; "
                     r"final pose X = (\S+) m, Y = (\S+) m, theta = (\S+) rad, v = 0.0 m/s", summary)
    assert m, summary
    answered, stopped = int(m.group(1)), int(m.group(2))
    assert answered >= 41 and stopped >= 50 and answered + stopped == 101, summary
    # it drove under the daemon's commands before the kill: away from the origin
    assert float(m.group(3)) ** 2 + float(m.group(4)) ** 2 > 0.25, summary
