"""MPC bindings: a closed loop on the plant with an EDMD model fitted here, one controller step,
errors."""

from __future__ import annotations

import numpy as np
import pytest

import koopman_mpc as km
from koopman_mpc import mpc, sim


@pytest.fixture(scope="module")
def control_model():
    """Bilinear EDMD with the input map at Ts = 0.05 s (the built-in default's recipe)."""
    data = sim.generate_dataset({"trajectories": 300, "steps": 100, "dt": 0.05, "seed": 2})
    return km.fit_edmd(data, {"structure": "bilinear", "input_map": {"type": "speed-yaw-rate", "wheelbase": 0.5}})


def test_closed_loop_tracks_a_circle(control_model):
    r = mpc.run_closed_loop(control_model, "circle", "mpc", run={"steps": 200, "initial_state": [0.0, 0.0, 0.0], "settle_time": 5.0})
    m = r["metrics"]
    assert r["state"].shape == (200, 3) and r["u"].shape == (200, 2)
    assert m["solves"] == 200 and m["fallbacks"] == 0
    assert m["rmse_position_settled"] < 0.1, m
    # the inputs respect the limits, and the recorded error is state − reference
    assert np.all(np.abs(r["u"][:, 0]) <= 1.5 + 1e-9) and np.all(np.abs(r["u"][:, 1]) <= 0.6 + 1e-9)
    np.testing.assert_allclose(r["error"][:, :2], r["state"][:, :2] - r["reference"][:, :2], atol=1e-12)
    apst = mpc.run_closed_loop(control_model, "circle", "apst:0.6", run={"steps": 200})
    assert apst["metrics"]["solves"] < m["solves"]


def test_controller_step_gives_an_admissible_input(control_model):
    c = mpc.Controller(control_model, "mpc")
    assert c.horizon == 25 and c.config["ts"] == 0.05
    ref = sim.reference("circle", 0.05, 5.0)
    rep = c.step(0, [0.0, 0.0, 0.0], ref["x_r"][:26], ref["u_r"][:26])
    assert rep["solved"] and rep["k"] == 0
    u = np.array(rep["u"])
    assert np.all(np.isfinite(u)) and abs(u[0]) <= 1.5 and abs(u[1]) <= 0.6
    # a fresh controller gives the same bits; after a reset (solver caches kept) the same input
    fresh = mpc.Controller(control_model, "mpc")
    assert fresh.step(0, [0.0, 0.0, 0.0], ref["x_r"][:26], ref["u_r"][:26])["u"] == rep["u"]
    c.reset()
    np.testing.assert_allclose(c.step(0, [0.0, 0.0, 0.0], ref["x_r"][:26], ref["u_r"][:26])["u"], rep["u"], rtol=1e-9)


def test_mpc_errors(control_model):
    with pytest.raises(mpc.MpcError, match="sample time is 0.02 s"):
        mpc.Controller(km.fit_edmd(sim.generate_dataset({"trajectories": 5, "steps": 5})), "mpc")
    with pytest.raises(ValueError, match="unknown preset `fast`"):
        mpc.Controller(control_model, "fast")
    with pytest.raises(km.KmpcError, match="unknown field `horizn`"):
        mpc.Controller(control_model, {"horizn": 3})
    with pytest.raises(mpc.MpcError, match="horizon"):
        mpc.Controller(control_model, {"horizon": 0})
    c = mpc.Controller(control_model)
    with pytest.raises(ValueError, match="argument `u_r`"):
        c.step(0, np.zeros(3), np.zeros((5, 3)), np.zeros((4, 2)))
