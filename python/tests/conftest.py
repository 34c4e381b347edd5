"""Shared fixtures: small data sets generated in memory by the Rust extension."""

from __future__ import annotations

import os

import numpy as np
import pytest

from koopman_mpc import sim


@pytest.fixture(scope="session")
def small_splits():
    """80/10/10 splits of 300 trajectories of 60 steps at 0.02 s."""
    return sim.generate_splits({"trajectories": 300, "steps": 60, "seed": 3})


@pytest.fixture(scope="session")
def long_splits():
    """Splits of 200 trajectories of 200 steps (the paper's length), for the parity checks."""
    return sim.generate_splits({"trajectories": 200, "steps": 200, "seed": 5})


def write_dir(path, splits) -> str:
    os.makedirs(path, exist_ok=True)
    for name, data in splits.items():
        sim.save_dataset(os.path.join(path, f"{name}.npz"), data)
    return str(path)


@pytest.fixture(scope="session")
def small_dir(tmp_path_factory, small_splits):
    """The small splits written like `kmpc dataset --out DIR`."""
    return write_dir(tmp_path_factory.mktemp("small"), small_splits)


@pytest.fixture(scope="session")
def long_dir(tmp_path_factory, long_splits):
    """The long splits written like `kmpc dataset --out DIR`."""
    return write_dir(tmp_path_factory.mktemp("long"), long_splits)


def bicycle_rk4(params, x, u, dt, substeps=4):
    """An independent numpy implementation of the plant of docs/design.md#plant (RK4, ZOH)."""
    l, lr, k = params["wheelbase"], params["rear_axle_distance"], params["understeer_gain"]
    v, d = u
    beta = np.arctan(lr * np.tan(d) / l)
    yaw = v * np.cos(beta) * np.tan(d) / (l * (1 + k * v * v))

    def f(s):
        return np.array([v * np.cos(s[2] + beta), v * np.sin(s[2] + beta), yaw])

    h = dt / substeps
    s = np.array(x, dtype=float)
    for _ in range(substeps):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s
