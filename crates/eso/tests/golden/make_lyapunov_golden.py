#!/usr/bin/env python3
"""Golden values for eso::solve_discrete_lyapunov, from scipy (an independent implementation).

Solves  Phi^T S Phi - S = -D  with scipy.linalg.solve_discrete_lyapunov(Phi^T, D), which solves
A X A^H - X + Q = 0. Writes lyapunov_golden.json next to this script:

    python3 crates/eso/tests/golden/make_lyapunov_golden.py
"""
import json
import pathlib

import numpy as np
import scipy
from scipy.linalg import solve_discrete_lyapunov


def eso_phi(e1, e2, coupling):
    """The ESO error matrix [[-E1, I], [-E2, c I]] (crates/eso/src/observer.rs)."""
    n = len(e1)
    phi = np.zeros((2 * n, 2 * n))
    for i in range(n):
        phi[i, i] = -e1[i]
        phi[i, n + i] = 1.0
        phi[n + i, i] = -e2[i]
        phi[n + i, n + i] = coupling
    return phi


def bandwidth_integrating(omega):
    w = np.asarray(omega)
    return eso_phi(1 - 2 * w, (1 - w) ** 2, 1.0)


def bandwidth_paper(omega):
    w = np.asarray(omega)
    return eso_phi(-2 * w, w**2, 0.0)


def scaled_random(rng, n, radius):
    a = rng.standard_normal((n, n))
    return a * (radius / max(abs(np.linalg.eigvals(a))))


def random_spd(rng, n):
    m = rng.standard_normal((n, n))
    return m @ m.T + n * np.eye(n)


def main():
    rng = np.random.default_rng(20261212)
    cases = [
        ("eso_integrating_omega_0.8_0.6_0.9", bandwidth_integrating([0.8, 0.6, 0.9]), np.eye(6)),
        ("eso_paper_omega_0.5", bandwidth_paper([0.5, 0.5, 0.5]), np.eye(6)),
        ("eso_integrating_omega_0.95_spd_d", bandwidth_integrating([0.95, 0.95, 0.95]), random_spd(rng, 6)),
        ("random_5x5_radius_0.95", scaled_random(rng, 5, 0.95), random_spd(rng, 5)),
        ("jordan_4x4_radius_0.9", np.diag([0.9] * 4) + np.diag([2.0] * 3, 1), np.eye(4)),
        ("random_3x3_nonsymmetric_d", scaled_random(rng, 3, 0.7), rng.standard_normal((3, 3))),
    ]
    out = {
        "generator": "scipy.linalg.solve_discrete_lyapunov(phi.T, d)",
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "cases": [],
    }
    for name, phi, d in cases:
        s = solve_discrete_lyapunov(phi.T, d)
        residual = np.max(np.abs(phi.T @ s @ phi - s + d))
        assert residual < 1e-9 * max(1.0, np.max(np.abs(s))), (name, residual)
        out["cases"].append(
            {"name": name, "phi": phi.tolist(), "d": d.tolist(), "s": s.tolist()}
        )
    path = pathlib.Path(__file__).with_name("lyapunov_golden.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {len(cases)} cases to {path}")


if __name__ == "__main__":
    main()
