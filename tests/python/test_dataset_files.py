"""The data set written by `kmpc dataset`, read with numpy alone (no project code).

The plant is re-implemented here independently (numpy, RK4 with the file's sub-steps) to check
that every state follows from the previous one and the input.
"""
import subprocess

import numpy as np
import pytest

from binaries import binary


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    subprocess.run(
        [binary("kmpc"), "dataset", "--out", str(out), "--trajectories", "60", "--steps", "50", "--seed", "3"],
        check=True,
    )
    return out


def derivative(x, u, wheelbase, rear, understeer):
    v, delta = u[..., 0], u[..., 1]
    beta = np.arctan(rear * np.tan(delta) / wheelbase)
    psi = x[..., 2] + beta
    yaw = v * np.cos(beta) * np.tan(delta) / (wheelbase * (1.0 + understeer * v * v))
    return np.stack([v * np.cos(psi), v * np.sin(psi), yaw], axis=-1)


def step(x, u, dt, substeps, params):
    h = dt / substeps
    for _ in range(substeps):
        k1 = derivative(x, u, *params)
        k2 = derivative(x + 0.5 * h * k1, u, *params)
        k3 = derivative(x + 0.5 * h * k2, u, *params)
        k4 = derivative(x + h * k3, u, *params)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("split,count", [("train", 48), ("val", 6), ("test", 6)])
def test_shapes_limits_and_dynamics(dataset, split, count):
    d = np.load(dataset / f"{split}.npz")
    x, u, dt = d["x"], d["u"], float(d["dt"])
    assert x.shape == (count, 51, 3) and u.shape == (count, 50, 2)
    assert x.dtype == np.float64 and u.dtype == np.float64
    assert np.isfinite(x).all() and np.isfinite(u).all()
    assert dt == pytest.approx(0.02)
    assert np.all(np.abs(u[..., 0]) <= float(d["v_max"]))
    assert np.all(np.abs(u[..., 1]) <= float(d["delta_max"]))
    assert np.all(x[:, 0] == 0.0)
    params = (float(d["wheelbase"]), float(d["rear_axle_distance"]), float(d["understeer_gain"]))
    predicted = step(x[:, :-1], u, dt, int(d["substeps"]), params)
    np.testing.assert_allclose(predicted, x[:, 1:], rtol=0, atol=1e-12)


def test_far_test_set_starts_far(dataset):
    d = np.load(dataset / "far_test.npz")
    starts = d["x"][:, 0]
    assert np.all(np.abs(starts[:, :2]) <= 50.0)
    assert np.abs(starts[:, :2]).max() > 20.0


def test_splits_are_disjoint(dataset):
    rows = [np.load(dataset / f"{s}.npz")["u"] for s in ("train", "val", "test")]
    allu = np.concatenate(rows)
    flat = {a.tobytes() for a in allu}
    assert len(flat) == 60
