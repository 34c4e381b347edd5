"""The deep Koopman trainer: config and input checks, a short real run, export parity with
Rust, resume, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from koopman_mpc import KoopmanModel  # noqa: E402
from koopman_mpc import data as data_mod  # noqa: E402
from koopman_mpc.train import ConfigError, TrainError, load_trained, resolve_config, train  # noqa: E402
from koopman_mpc.train.config import load as load_config  # noqa: E402
from koopman_mpc.train.export import parity  # noqa: E402
from koopman_mpc.model_file import read_model  # noqa: E402

from conftest import write_dir  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def fast(**changes):
    user = {"preset": "fast", "threads": 1}
    for section, values in changes.items():
        user[section] = values
    return resolve_config(user)


def quiet(*_a, **_k):
    pass


# -- config ------------------------------------------------------------------------------------
def test_paper_preset_is_table_2():
    cfg = resolve_config({"preset": "paper"})
    assert cfg["optim"]["lr"] == 1e-4 and cfg["optim"]["batch_size"] == 128
    assert cfg["model"]["lifted_dim"] == 13 and cfg["loss"]["horizon"] == 43
    assert all(cfg["loss"][k] == 1.0 for k in ("alpha", "beta", "gamma", "mu"))
    assert cfg["model"]["encoder_hidden"] == [64, 128, 64] and cfg["model"]["decoder_hidden"] == [128, 64, 64]
    assert cfg["model"]["encoder_input"] == "full-state" and cfg["model"]["decoder"] == "mlp"
    assert resolve_config({})["model"]["encoder_input"] == "heading"


@pytest.mark.parametrize(
    "user, words",
    [
        ({"lerning_rate": 1}, ["unknown key `lerning_rate`"]),
        ({"optim": {"lr": 0.0}}, ["`optim.lr`", "out of range", "(0.0, 1.0]"]),
        ({"optim": {"lr": "fast"}}, ["`optim.lr`", "must be a number"]),
        ({"optim": {"batch_size": 0}}, ["`optim.batch_size`", "[1, 1000000]"]),
        ({"model": {"structure": "cubic"}}, ["`model.structure`", "linear, bilinear"]),
        ({"model": {"lifted_dim": 2}}, ["`model.lifted_dim`"]),
        ({"modle": {"lifted_dim": 13}}, ["unknown section `[modle]`"]),
        ({"loss": {"horizon": 43, "gama": 1.0}}, ["unknown key `loss.gama`"]),
        ({"preset": "quick"}, ["`preset`", "paper, default, fast"]),
        ({"model": {"symmetric": True, "encoder_input": "full-state"}}, ["symmetric"]),
    ],
)
def test_bad_config_names_the_key(user, words):
    with pytest.raises(ConfigError) as e:
        resolve_config(user)
    for w in words:
        assert w in str(e.value)


def test_committed_configs_load():
    for name in ("paper", "default", "control", "fast"):
        cfg = load_config(os.path.join(ROOT, "configs", f"{name}.toml"))
        assert cfg[""]["preset"] in ("paper", "default", "fast")


def test_config_file_errors_name_the_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[optim]\nlr = -1\n")
    with pytest.raises(ConfigError, match=r"optim.lr.*c\.toml"):
        load_config(str(p))
    p.write_text("[optim\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(str(p))


# -- bad input before training -----------------------------------------------------------------
def test_bad_data_is_refused_before_training(tmp_path, small_splits):
    cfg = fast()
    out = tmp_path / "m.safetensors"
    with pytest.raises(data_mod.DataError, match="not found"):
        train(cfg, str(tmp_path / "nowhere"), str(out), progress=False, log=quiet)
    bad = {k: dict(v) for k, v in small_splits.items()}
    bad["val"]["u"] = bad["val"]["u"][:, :-1]
    d = write_dir(tmp_path / "shape", bad)
    with pytest.raises(data_mod.DataError, match=r"val\.npz.*field `u` must have shape"):
        train(cfg, d, str(out), progress=False, log=quiet)
    nan = {k: dict(v) for k, v in small_splits.items()}
    nan["train"]["x"] = nan["train"]["x"].copy()
    nan["train"]["x"][5, 7, 2] = np.nan
    d = write_dir(tmp_path / "nan", nan)
    with pytest.raises(data_mod.DataError, match=r"train\.npz.*non-finite value at \[5, 7, 2\]"):
        train(cfg, d, str(out), progress=False, log=quiet)
    short = write_dir(tmp_path / "short", small_splits)
    with pytest.raises(data_mod.DataError, match="fewer than the 100 needed"):
        train(fast(loss={"horizon": 100}), short, str(out), progress=False, log=quiet)
    missing = tmp_path / "missing"
    missing.mkdir()
    np.savez(missing / "train.npz", x=np.zeros((2, 3, 3)), dt=0.1)
    np.savez(missing / "val.npz", x=np.zeros((2, 3, 3)), dt=0.1)
    with pytest.raises(data_mod.DataError, match="missing array `u`"):
        train(cfg, str(missing), str(out), progress=False, log=quiet)
    assert not out.exists()


def test_unwritable_output_is_refused_before_reading_data(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(TrainError, match="cannot create directory"):
        train(fast(), str(tmp_path / "no-data"), str(blocker / "m.safetensors"), progress=False, log=quiet)
    (tmp_path / "dir.safetensors").mkdir()
    with pytest.raises(TrainError, match="is a directory"):
        train(fast(), str(tmp_path / "no-data"), str(tmp_path / "dir.safetensors"), progress=False, log=quiet)
    if os.geteuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(TrainError, match="cannot write"):
            train(fast(), str(tmp_path / "no-data"), str(ro / "m.safetensors"), progress=False, log=quiet)


# -- a real run --------------------------------------------------------------------------------
def test_short_training_lowers_the_loss_and_exports_a_model_rust_reads(tmp_path, small_dir):
    out = tmp_path / "m.safetensors"
    r = train(fast(optim={"max_epochs": 6}), small_dir, str(out), progress=False, log=quiet)
    losses = [h["train_loss"] for h in r.history]
    assert losses[-1] < 0.5 * losses[0], losses
    assert min(h["val_loss"] for h in r.history[1:]) < r.history[0]["val_loss"]
    m = KoopmanModel.load(out)
    assert (m.kind, m.structure, m.lifted_dim, m.dt) == ("deep-koopman", "linear", 7, 0.02)
    assert m.provenance["preset"] == "fast" and m.provenance["method"] == "deep-koopman"
    assert abs(m.spectral_radius - r.spectral_radius) < 1e-12
    run = r.run_dir
    for f in ("checkpoint.pt", "losses.csv", "losses.png", "config.toml"):
        assert os.path.isfile(os.path.join(run, f)), f
    with open(os.path.join(run, "losses.csv")) as f:
        lines = f.read().splitlines()
    assert len(lines) == 7 and lines[0].startswith("epoch,lr,train_loss")
    assert load_config(os.path.join(run, "config.toml")) == r_cfg_without_threads(run)
    # predictions are sane: better than standing still on the validation split
    val = data_mod.load_split(small_dir, "val")
    pred = m.rollout(val.x[:, 0], val.u)
    still = np.sqrt(np.mean((val.x[:, 1:, 2] - val.x[:, :1, 2]) ** 2))
    assert np.sqrt(np.mean((pred[:, 1:, 2] - val.x[:, 1:, 2]) ** 2)) < still


def r_cfg_without_threads(run):
    return load_config(os.path.join(run, "config.toml"))


@pytest.mark.parametrize(
    "model",
    [
        {},  # fast: heading encoder, no decoder, linear
        {"encoder_input": "full-state", "symmetric": False, "decoder": "mlp", "activation": "relu", "a_constraint": "none"},
        {"structure": "bilinear", "input_map": "speed-yaw-rate", "activation": "softplus"},
        {"structure": "bilinear", "encoder_input": "full-state", "symmetric": False, "decoder": "mlp", "activation": "silu"},
    ],
)
def test_rust_inference_matches_pytorch_in_float64(tmp_path, long_dir, model):
    """Parity (issue 4): lift, one step and the 200-step rollout on the test split to 1e-6."""
    out = tmp_path / "m.safetensors"
    cfg = fast(model=model, optim={"max_epochs": 1}, validation={"rollout_trajectories": 16})
    train(cfg, long_dir, str(out), progress=False, log=quiet)
    test = data_mod.load_split(long_dir, "test")
    assert test.steps == 200
    diffs = parity(load_trained(str(out) + ".run"), str(out), test.x, test.u)
    assert max(diffs.values()) < 1e-6, diffs
    tensors, meta = read_model(out)
    assert meta["kind"] == "deep-koopman"
    if model.get("decoder") == "mlp":
        assert "decoder.0.weight" in tensors
    else:
        assert meta["decoder"] == "null"


def test_resume_continues_to_the_same_result(tmp_path, small_dir):
    cfg = fast(optim={"max_epochs": 4})
    a = train(cfg, small_dir, str(tmp_path / "a.safetensors"), progress=False, log=quiet)
    half = fast(optim={"max_epochs": 2})
    train(half, small_dir, str(tmp_path / "b.safetensors"), progress=False, log=quiet)
    b = train(cfg, small_dir, str(tmp_path / "b.safetensors"), resume=True, progress=False, log=quiet)
    assert [h["train_loss"] for h in b.history] == [h["train_loss"] for h in a.history]
    ta, _ = read_model(tmp_path / "a.safetensors")
    tb, _ = read_model(tmp_path / "b.safetensors")
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    # a different config is refused on resume
    with pytest.raises(TrainError, match="optim.lr"):
        train(fast(optim={"max_epochs": 6, "lr": 1e-2}), small_dir, str(tmp_path / "b.safetensors"), resume=True, progress=False, log=quiet)
    with pytest.raises(TrainError, match="no checkpoint"):
        train(cfg, small_dir, str(tmp_path / "c.safetensors"), resume=True, progress=False, log=quiet)


def test_same_seed_same_bits_on_cpu(tmp_path, small_dir):
    cfg = fast(optim={"max_epochs": 2})
    a = train(cfg, small_dir, str(tmp_path / "a.safetensors"), progress=False, log=quiet)
    b = train(cfg, small_dir, str(tmp_path / "b.safetensors"), progress=False, log=quiet)
    assert [h["train_loss"] for h in a.history] == [h["train_loss"] for h in b.history]
    c = train(resolve_config({"preset": "fast", "threads": 1, "seed": 1, "optim": {"max_epochs": 2}}), small_dir, str(tmp_path / "c.safetensors"), progress=False, log=quiet)
    assert [h["train_loss"] for h in c.history] != [h["train_loss"] for h in a.history]


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "koopman_mpc.train", *args], capture_output=True, text=True, **kw)


def test_cli_reports_bad_input_with_exit_status_2(tmp_path, small_dir):
    p = tmp_path / "c.toml"
    p.write_text('preset = "fast"\n[optim]\nbatch = 3\n')
    r = cli("--config", str(p), "--data", small_dir, "--out", str(tmp_path / "m.safetensors"))
    assert r.returncode == 2 and "unknown key `optim.batch`" in r.stderr
    r = cli("--preset", "fast", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "m.safetensors"))
    assert r.returncode == 2 and "not found" in r.stderr
    assert not (tmp_path / "m.safetensors").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_leaves_a_checkpoint_and_no_model_then_resume_finishes(tmp_path, small_dir, sig):
    out = tmp_path / "m.safetensors"
    run = tmp_path / "m.safetensors.run"
    conf = tmp_path / "long.toml"
    conf.write_text('preset = "fast"\n[optim]\npatience = 100000\n')  # runs until interrupted
    args = ["--config", str(conf), "--data", small_dir, "--out", str(out), "--threads", "1", "--no-progress"]
    # SIGINT back to its default in the child: a runner started in the background (nohup … &)
    # ignores it, and Python keeps an inherited "ignore"
    p = subprocess.Popen(
        [sys.executable, "-m", "koopman_mpc.train", *args, "--max-epochs", "100000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while time.time() < deadline and not (run / "losses.csv").exists():
        time.sleep(0.2)
    assert (run / "losses.csv").exists(), "no epoch finished"
    time.sleep(0.5)
    p.send_signal(sig)
    text, _ = p.communicate(timeout=60)
    assert p.returncode == 130, text
    assert "interrupted" in text and "--resume" in text
    assert not out.exists()
    assert not [f for f in os.listdir(tmp_path) if ".tmp" in f]
    ck = torch.load(run / "checkpoint.pt", weights_only=False)
    done = ck["state"]["epoch"]
    assert done >= 1 and len(ck["state"]["history"]) == done
    r = cli(*args, "--resume", "--max-epochs", str(done + 1), "--json")
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stderr
    assert KoopmanModel.load(out).kind == "deep-koopman"
