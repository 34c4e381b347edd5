"""Follows docs/tutorial.md: runs every ```sh block in order in one shell, in a fresh directory,
after writing every ```toml block whose first line is `# NAME` to NAME.

The ```text blocks (building, the optional deep training) are not run: the binaries come from
this checkout's build (release if present, else debug).
"""
import os
import pathlib
import re
import subprocess


from binaries import bin_dir

ROOT = pathlib.Path(__file__).resolve().parents[2]
TUTORIAL = ROOT / "docs" / "tutorial.md"


def blocks(kind: str):
    text = TUTORIAL.read_text()
    return re.findall(rf"```{kind}\n(.*?)```", text, flags=re.S)


def test_tutorial_runs_as_written(tmp_path):
    assert blocks("sh"), "the tutorial has no shell blocks"
    # the bus of this test only: its own iceoryx2 prefix, removed from /dev/shm afterwards
    prefix = f"kmpctut{os.getpid()}_"
    for toml in blocks("toml"):
        first = toml.splitlines()[0]
        m = re.match(r"#\s*(\S+\.toml)", first)
        assert m, f"toml block without a file name comment: {first!r}"
        (tmp_path / m.group(1)).write_text(
            toml.replace("[bus]\n", f'[bus]\niceoryx_prefix = "{prefix}"\n', 1)
        )
    script = "set -euo pipefail\n" + "\n".join(blocks("sh"))
    env = dict(os.environ, PATH=f"{bin_dir('kmpc', 'kmpcd')}:{os.environ['PATH']}")
    env.pop("KMPC_MODEL_DIR", None)
    try:
        result = subprocess.run(
            ["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
        )
    finally:
        for leftover in pathlib.Path("/dev/shm").glob(prefix + "*"):
            leftover.unlink()
    assert result.returncode == 0, f"stdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    out = result.stdout
    # the steps did what the tutorial says they do
    assert "imported 4 runs" in out
    assert (tmp_path / "myrobot.safetensors").exists()
    assert "verify     PASSED" in out or "PASSED" in out
    assert "faults     none" in out
    assert (tmp_path / "run.mcap").stat().st_size > 0
