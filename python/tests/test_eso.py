"""ESO bindings: a constant disturbance is estimated, the certificate, the compensator."""

from __future__ import annotations

import numpy as np
import pytest

import koopman_mpc as km
from koopman_mpc.eso import Compensator, Eso, EsoError


def test_constant_disturbance_is_estimated_with_a_model():
    model = km.KoopmanModel.from_matrices(np.eye(3), np.array([[0.05, 0.0], [0.0, 0.0], [0.0, 0.05]]), np.eye(3), 0.05)
    d = np.array([0.01, -0.02, 0.005])
    obs = Eso({"gains": {"type": "bandwidth", "omega": [0.7, 0.7, 0.7]}})
    y = np.zeros(3)
    obs.reset(y)
    u = np.array([1.0, 0.2])
    for _ in range(200):
        y_nominal = model.output(model.step(model.lift(y), u))
        assert obs.update(y, y_nominal)
        y = y_nominal + d  # the plant adds d to the model's prediction
    np.testing.assert_allclose(obs.disturbance, d, atol=1e-12)
    e1, e2 = obs.gains
    np.testing.assert_allclose(e1, 1 - 2 * 0.7)
    np.testing.assert_allclose(e2, (1 - 0.7) ** 2)
    assert not obs.update([np.nan, 0, 0], y)
    assert obs.rejected_count == 1


def test_certificate_solves_the_lyapunov_equation():
    obs = Eso()
    c = obs.certificate(1e-3)
    phi, s, dmat = c["phi"], c["S"], c["D"]
    np.testing.assert_allclose(phi.T @ s @ phi - s, -dmat, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(s) > 0) and c["spectral_radius"] < 1
    np.testing.assert_allclose(obs.error_matrix(), phi)
    assert obs.spectral_radius == pytest.approx(max(abs(np.linalg.eigvals(phi))), rel=1e-9)
    assert Eso.paper().config["form"] == "paper"


def test_compensator_is_the_pseudo_inverse():
    rng = np.random.default_rng(0)
    cb = rng.standard_normal((3, 2))
    comp = Compensator(cb)
    d = rng.standard_normal(3)
    np.testing.assert_allclose(comp.compensation(d), np.linalg.pinv(cb) @ d, atol=1e-12)
    np.testing.assert_allclose(comp.cancelled(d), cb @ np.linalg.pinv(cb) @ d, atol=1e-12)
    assert comp.rank == 2
    comp.update(np.zeros((3, 2)))
    assert comp.rank == 0


def test_eso_errors():
    with pytest.raises(EsoError, match=r"gains.omega\[1\]"):
        Eso({"gains": {"type": "bandwidth", "omega": [0.5, 1.5, 0.5]}})
    with pytest.raises(km.KmpcError, match="unknown field"):
        Eso({"gain": {}})
    with pytest.raises(ValueError, match="argument `cb`"):
        Compensator(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="y_nominal_next"):
        Eso().update(np.zeros(3), np.zeros(2))
