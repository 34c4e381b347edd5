"""The project's binaries for the Python tests: this checkout's newest build of them, and
kmpcd started on a configuration.

`target/release` and `target/debug` (under `CARGO_TARGET_DIR` when set) may both hold a build;
the newer one is taken, so that a release build left from an older checkout never stands in for
the code under test. `KMPC_PROFILE` (`debug`, `release`) names the profile, `KMPC_BIN_DIR` the
directory outright; `KMPC` names the `kmpc` binary itself (scripts/table3.sh and
scripts/make-models.sh take it too).
"""
import os
import pathlib
import shutil
import signal
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def bin_dir(*names: str) -> pathlib.Path:
    """The build directory that holds every one of `names`; of two, the newer build."""
    if os.environ.get("KMPC_BIN_DIR"):
        return pathlib.Path(os.environ["KMPC_BIN_DIR"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    profiles = [os.environ["KMPC_PROFILE"]] if os.environ.get("KMPC_PROFILE") else ["release", "debug"]
    built = [target / p for p in profiles if all((target / p / n).exists() for n in names)]
    if not built:
        pytest.skip(f"{', '.join(names)} not built (cargo build {' '.join('-p ' + n for n in names)})")
    return max(built, key=lambda d: max((d / n).stat().st_mtime for n in names))


def binary(name: str) -> str:
    """The path of the binary `name` (`kmpc`, `kmpcd`, `kmpc-ros2`)."""
    if name == "kmpc" and os.environ.get("KMPC"):
        return os.environ["KMPC"]
    return str(bin_dir(name) / name)


def start_kmpcd(config) -> subprocess.Popen:
    """kmpcd on `config`, once it has said it is ready (its stderr stays a pipe)."""
    daemon = subprocess.Popen([binary("kmpcd"), "--config", str(config)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    for line in daemon.stderr:
        if "kmpcd: ready" in line:
            return daemon
        if time.time() > deadline:
            break
    daemon.kill()
    raise AssertionError("kmpcd did not start")


def run_lock_step(config, prefix: str) -> None:
    """kmpcd on `config` driven by `kmpc plant` (lock-step, to the end of `[plant] duration`),
    then stopped with SIGINT; the bus files of `prefix` are removed from /dev/shm."""
    daemon = start_kmpcd(config)
    try:
        subprocess.run([binary("kmpc"), "plant", "--config", str(config)], check=True, timeout=120)
        daemon.send_signal(signal.SIGINT)
        assert daemon.wait(timeout=30) == 0
    finally:
        if daemon.poll() is None:
            daemon.kill()
        for f in pathlib.Path("/dev/shm").glob(prefix + "*"):
            f.unlink()


def clean_up(processes, prefix: str, root=None) -> None:
    """Kills what still runs of `processes` (`None` entries are skipped), removes the bus files
    of `prefix` from /dev/shm and the iceoryx2 `root` directory."""
    for p in processes:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()
    for f in pathlib.Path("/dev/shm").glob(prefix + "*"):
        f.unlink()
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)
