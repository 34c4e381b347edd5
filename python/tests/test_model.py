"""KoopmanModel bindings: file round trips, predictions against numpy, EDMD, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import koopman_mpc as km
from koopman_mpc import KoopmanModel, sim
from koopman_mpc.model_file import FORMAT_NAME, read_model, write_model

HEADING = [
    {"type": "state", "index": 0},
    {"type": "state", "index": 1},
    {"type": "state", "index": 2},
    {"type": "sin-heading", "harmonic": 1},
    {"type": "cos-heading", "harmonic": 1},
]


def phi(x):
    return np.array([x[0], x[1], x[2], np.sin(x[2]), np.cos(x[2])])


def random_bilinear(rng, map_=None):
    a = np.eye(5) + 0.01 * rng.standard_normal((5, 5))
    b = 0.05 * rng.standard_normal((5, 2))
    n = [0.02 * rng.standard_normal((5, 5)) for _ in range(2)]
    c = np.hstack([np.eye(3), np.zeros((3, 2))])
    return a, b, n, c, KoopmanModel.from_matrices(a, b, c, 0.05, n=n, features=HEADING, input_map=map_)


def test_matrices_round_trip_through_bytes_and_files(tmp_path):
    rng = np.random.default_rng(1)
    a, b, n, c, m = random_bilinear(rng, {"type": "speed-yaw-rate", "wheelbase": 0.5})
    np.testing.assert_array_equal(m.A, a)
    np.testing.assert_array_equal(m.B, b)
    np.testing.assert_array_equal(m.C, c)
    np.testing.assert_array_equal(m.N[1], n[1])
    assert (m.kind, m.structure, m.lifted_dim, m.dt, m.has_decoder) == ("edmd", "bilinear", 5, 0.05, False)
    assert m.input_map == {"type": "speed-yaw-rate", "wheelbase": 0.5}
    assert KoopmanModel.from_bytes(m.to_bytes()) == m
    path = tmp_path / "sub" / "m.safetensors"
    m.save(path)
    back = KoopmanModel.load(path)
    assert back == m
    np.testing.assert_array_equal(back.CA, c @ a)
    np.testing.assert_array_equal(back.CB, c @ b)
    meta = back.metadata
    assert meta["format"] == FORMAT_NAME and meta["observables"]["type"] == "dictionary"
    # the numpy reader sees the same tensors
    tensors, raw_meta = read_model(path)
    np.testing.assert_array_equal(tensors["n0"], n[0])
    assert raw_meta["structure"] == "bilinear"


def test_bilinear_predictions_match_numpy():
    rng = np.random.default_rng(2)
    a, b, n, c, m = random_bilinear(rng, {"type": "speed-yaw-rate", "wheelbase": 0.5})
    x0 = np.array([0.3, -0.2, 0.7])
    u = rng.uniform([0.2, -0.5], [1.5, 0.5], size=(30, 2))
    z = phi(x0)
    np.testing.assert_allclose(m.lift(x0), z, atol=1e-15)
    want = [c @ z]
    for uk in u:
        w = np.array([uk[0], uk[0] * np.tan(uk[1]) / 0.5])
        np.testing.assert_allclose(m.model_input(uk), w, atol=1e-15)
        np.testing.assert_allclose(m.step(z, uk), a @ z + b @ w + w[0] * n[0] @ z + w[1] * n[1] @ z, atol=1e-14)
        z = a @ z + b @ w + w[0] * n[0] @ z + w[1] * n[1] @ z
        want.append(c @ z)
    np.testing.assert_allclose(m.rollout(x0, u), np.array(want), atol=1e-12)
    np.testing.assert_allclose(m.rollout_lifted(x0, u)[-1], z, atol=1e-12)
    # batches give the same as single calls
    xs = rng.uniform(-2, 2, size=(4, 3))
    us = rng.uniform(-0.5, 0.5, size=(4, 30, 2))
    batch = m.rollout(xs, us)
    for i in range(4):
        np.testing.assert_allclose(batch[i], m.rollout(xs[i], us[i]), atol=0)
    np.testing.assert_allclose(m.lift(xs)[2], m.lift(xs[2]))
    np.testing.assert_allclose(m.step(m.lift(xs), us[:, 0])[1], m.step(m.lift(xs[1]), us[1, 0]))
    # B(z) = B + [N₁ z, N₂ z]
    np.testing.assert_allclose(m.input_matrix_at(phi(x0)), b + np.stack([n[0] @ phi(x0), n[1] @ phi(x0)], 1))
    # the inverse input map
    u_back = m.physical_input(m.model_input([1.0, 0.3]))
    np.testing.assert_allclose(u_back, [1.0, 0.3], atol=1e-14)


def mlp_np(ws, bs, act, x):
    f = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0)}[act]
    for i, (w, b) in enumerate(zip(ws, bs)):
        x = w @ x + b
        if i < len(ws) - 1:
            x = f(x)
    return x


@pytest.mark.parametrize("enc_input, act", [("full-state", "relu"), ("heading", "tanh")])
def test_a_numpy_written_deep_model_predicts_like_numpy(tmp_path, enc_input, act):
    """docs/model-format.md's recipe, read by Rust, against an independent numpy forward pass."""
    rng = np.random.default_rng(7)
    L = 8
    w_in = 3 if enc_input == "full-state" else 2
    enc_widths = [w_in, 16, 12, L - 3]
    dec_widths = [L, 10, 3]
    ew = [rng.standard_normal((o, i)) / np.sqrt(i) for i, o in zip(enc_widths[:-1], enc_widths[1:])]
    eb = [0.1 * rng.standard_normal(o) for o in enc_widths[1:]]
    dw = [rng.standard_normal((o, i)) / np.sqrt(i) for i, o in zip(dec_widths[:-1], dec_widths[1:])]
    db = [0.1 * rng.standard_normal(o) for o in dec_widths[1:]]
    mean, std = rng.standard_normal(w_in), rng.uniform(0.5, 2, w_in)
    a = np.eye(L) + 0.01 * rng.standard_normal((L, L))
    b = 0.1 * rng.standard_normal((L, 2))
    c = np.hstack([np.eye(3), np.zeros((3, L - 3))])
    tensors = {"a": a, "b": b, "c": c, "encoder.input_mean": mean, "encoder.input_std": std}
    for i, (w, bb) in enumerate(zip(ew, eb)):
        tensors[f"encoder.{i}.weight"], tensors[f"encoder.{i}.bias"] = w, bb
    for i, (w, bb) in enumerate(zip(dw, db)):
        tensors[f"decoder.{i}.weight"], tensors[f"decoder.{i}.bias"] = w, bb
    meta = {
        "format": "koopman-mpc-model", "format_version": "1", "kind": "deep-koopman", "structure": "linear",
        "state_dim": "3", "input_dim": "2", "lifted_dim": str(L), "dt": repr(0.02),
        "input_map": json.dumps({"type": "identity"}),
        "observables": json.dumps({"type": "encoder", "input": enc_input, "activation": act, "layers": enc_widths}),
        "decoder": json.dumps({"activation": act, "layers": dec_widths}),
        "provenance": json.dumps({"method": "test"}),
    }
    path = tmp_path / "deep.safetensors"
    write_model(path, tensors, meta)
    m = KoopmanModel.load(path)
    assert (m.kind, m.has_decoder, m.lifted_dim) == ("deep-koopman", True, L)

    def lift(x):
        g = x if enc_input == "full-state" else np.array([np.sin(x[2]), np.cos(x[2])])
        return np.concatenate([x, mlp_np(ew, eb, act, (g - mean) / std)])

    x0 = np.array([1.0, -2.0, 0.4])
    u = rng.uniform(-0.5, 0.5, size=(50, 2))
    np.testing.assert_allclose(m.lift(x0), lift(x0), atol=1e-13)
    z = lift(x0)
    want = [mlp_np(dw, db, act, z)]
    for uk in u:
        z = a @ z + b @ uk
        want.append(mlp_np(dw, db, act, z))
    np.testing.assert_allclose(m.rollout(x0, u), np.array(want), atol=1e-11)
    np.testing.assert_allclose(m.decode(z), want[-1], atol=1e-11)
    np.testing.assert_allclose(m.output(z), z[:3], atol=0)
    assert m.tensors()["encoder.1.weight"].shape == (12, 16)


def test_edmd_recovers_a_linear_system_exactly():
    """Data from a known linear system z⁺ = A z + B u in X, Y, θ: EDMD (eq. 7) returns A and B."""
    rng = np.random.default_rng(4)
    a = np.eye(3) + 0.05 * rng.standard_normal((3, 3))
    b = 0.1 * rng.standard_normal((3, 2))
    n, s = 30, 40
    x = np.zeros((n, s + 1, 3))
    u = rng.uniform(-1, 1, size=(n, s, 2))
    x[:, 0] = rng.uniform(-1, 1, size=(n, 3))
    for k in range(s):
        x[:, k + 1] = x[:, k] @ a.T + u[:, k] @ b.T
    data = {"x": x, "u": u, "dt": 0.05}
    m = km.fit_edmd(data, {"dictionary": {"harmonics": 0}, "regressors": "all"})
    np.testing.assert_allclose(m.A, a, atol=1e-9)
    np.testing.assert_allclose(m.B, b, atol=1e-9)
    assert m.dt == 0.05 and m.kind == "edmd"
    # and the open-loop RMSE of a perfect model is zero (koopman::eval)
    r = km.evaluate(m, data, short_horizon=5)
    assert max(r["rmse"]) < 1e-8 and r["horizon"] == s and r["short_horizon"] == 5


def test_evaluate_matches_numpy_rollouts(small_splits):
    train, test = small_splits["train"], small_splits["test"]
    m = km.fit_edmd(train)
    assert m.lifted_dim == 7 and m.structure == "linear"
    r = km.evaluate(m, test, horizon=40, short_horizon=10)
    pred = m.rollout(test["x"][:, 0], test["u"][:, :40])
    err = pred[:, 1:] - test["x"][:, 1:41]
    np.testing.assert_allclose(r["rmse"], np.sqrt((err**2).mean(axis=(0, 1))), rtol=1e-10)
    np.testing.assert_allclose(r["rmse_short"], np.sqrt((err[:, :10] ** 2).mean(axis=(0, 1))), rtol=1e-10)
    lin = km.linearize(dt=test["dt"])
    assert lin.kind == "linearized" and lin.lifted_dim == 4
    bil = km.fit_edmd(train, 'structure = "bilinear"\n[dictionary]\nharmonics = 1\n')
    assert bil.structure == "bilinear" and bil.lifted_dim == 5


def test_model_errors(tmp_path):
    with pytest.raises(OSError, match="missing.safetensors"):
        KoopmanModel.load(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}      ")
    with pytest.raises(km.ModelError, match="bad.safetensors"):
        KoopmanModel.load(bad)
    m = KoopmanModel.from_matrices(np.eye(3), np.zeros((3, 2)), np.eye(3), 0.1)
    with pytest.raises(ValueError, match=r"argument `z`: expected shape \(3,\), got \(4,\)"):
        m.step(np.zeros(4), [0.0, 0.0])
    with pytest.raises(ValueError, match="argument `u`"):
        m.rollout(np.zeros((2, 3)), np.zeros((3, 5, 2)))
    with pytest.raises(ValueError, match="argument `b`"):
        KoopmanModel.from_matrices(np.eye(3), np.zeros((3, 3)), np.eye(3), 0.1)
    with pytest.raises(km.ModelError, match="dt"):
        KoopmanModel.from_matrices(np.eye(3), np.zeros((3, 2)), np.eye(3), -1.0)
    with pytest.raises(km.KmpcError, match="unknown field `ridg`"):
        km.fit_edmd(sim.generate_dataset({"trajectories": 3, "steps": 4}), {"ridg": 1.0})
    with pytest.raises(km.ModelError, match="ridge"):
        km.fit_edmd(sim.generate_dataset({"trajectories": 3, "steps": 4}), {"ridge": -1.0})
    with pytest.raises(km.ModelError, match="dt"):
        km.evaluate(m, sim.generate_dataset({"trajectories": 3, "steps": 4}))


def test_builtin_models_are_the_files_of_the_repository():
    """One registry: ``KoopmanModel.builtin`` gives what ``kmpc run --model`` and kmpcd run."""
    import pathlib

    models = pathlib.Path(__file__).resolve().parents[2] / "models"
    for name in ("default", "paper-linear", "deep-koopman"):
        m = km.KoopmanModel.builtin(name)
        assert m.dt == 0.05
        f = models / f"{name}.safetensors"
        if f.exists():
            assert m.to_bytes() == km.KoopmanModel.load(f).to_bytes(), name
    analytic = km.KoopmanModel.builtin("analytic", ts=0.05, harmonics=5)
    assert analytic.lifted_dim == 13 and analytic.structure == "bilinear"
    with pytest.raises(ValueError, match="paper-linear"):
        km.KoopmanModel.builtin("magic")
    with pytest.raises(ValueError, match="harmonics"):
        km.KoopmanModel.builtin("analytic", harmonics=0)
