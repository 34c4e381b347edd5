"""`kmpc reference send` against a running kmpcd: a real-time `kmpc plant` drives the circle,
the CLI sends a path from a CSV mid-run, and the daemon switches to it at a step boundary. The
switch is in the log at the step the CLI reported, the reference from there on is the path's,
and `kmpc replay --verify` reproduces the run with the path fed back where it came.

Runs on a bus of its own (own iceoryx2 prefix and root directory; its shared memory is removed
afterwards).
"""
import json
import os
import pathlib
import signal
import subprocess
import tempfile
import time

import pytest

from binaries import binary, clean_up, start_kmpcd

mcap_reader = pytest.importorskip("mcap.reader")

# a straight line at 0.5 m/s, 4 s long, from where the circle starts
PATH = [(0.0, 0.0, 1.0), (4.0, 2.0, 1.0)]


def log_messages(path: pathlib.Path, topics):
    out = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _, channel, message in mcap_reader.make_reader(f).iter_messages(topics=list(topics)):
            out[channel.topic].append(json.loads(message.data))
    return out


def test_a_path_sent_from_the_cli_mid_run_switches_the_reference(tmp_path):
    prefix = f"krs{os.getpid()}_"
    # iceoryx2's sockets live under the root: a short path (a socket path has 108 bytes)
    root = pathlib.Path(tempfile.mkdtemp(prefix="krs"))
    config = tmp_path / "kmpcd.toml"
    config.write_text(
        f"""[bus]
robot = "send"
iceoryx_prefix = "{prefix}"
root_path = "{root}"
[controller.solver]
time_limit = 10.0
[logging]
path = "{tmp_path / 'run.mcap'}"
[plant]
mode = "real-time"
duration = 5.0
"""
    )
    path_csv = tmp_path / "path.csv"
    path_csv.write_text("t,X,Y\n" + "".join(f"{t},{x},{y}\n" for t, x, y in PATH))
    daemon = plant = None
    try:
        daemon = start_kmpcd(config)
        plant = subprocess.Popen([binary("kmpc"), "plant", "--config", str(config)], stderr=subprocess.PIPE, text=True)
        time.sleep(1.5)
        sent = subprocess.run(
            [binary("kmpc"), "reference", "send", str(path_csv), "--config", str(config), "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert sent.returncode == 0, sent.stderr
        outcome = json.loads(sent.stdout)
        assert outcome["points"] == 2 and outcome["service"] == "kmpc/send/reference_path", outcome
        assert outcome["switched_at_step"] is not None, outcome
        assert plant.wait(timeout=60) == 0, plant.stderr.read()
        daemon.send_signal(signal.SIGINT)
        assert daemon.wait(timeout=30) == 0
    finally:
        clean_up((plant, daemon), prefix, root)

    log = tmp_path / "run.mcap"
    m = log_messages(log, ["/reference/update", "/events", "/reference"])
    (update,) = m["/reference/update"]
    assert update["refused"] is None and update["sequence"] == outcome["sequence"], update
    switches = [e for e in m["/events"] if e["kind"] == "reference-switched"]
    step = outcome["switched_at_step"]
    assert [e["state_sequence"] for e in switches] == [step], switches
    reference = {r["sequence"]: r for r in m["/reference"]}
    # the path's first point at the switch, then along the line at 0.5 m/s (t counts from the
    # switch: the CSV's first time is the switch's)
    for k in range(step, max(reference) + 1):
        t = (k - step) * 0.05
        want = (t / 4.0 * 2.0, 1.0) if t <= 4.0 else (2.0, 1.0)
        r = reference[k]
        assert abs(r["x"] - want[0]) < 1e-9 and abs(r["y"] - want[1]) < 1e-9, (k, r, want)
    verify = subprocess.run([binary("kmpc"), "replay", str(log), "--verify", "--json"], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout[-3000:] + verify.stderr[-3000:]
    v = json.loads(verify.stdout)["verification"]
    assert v["passed"] and v["reference_switches"] == 1, v
