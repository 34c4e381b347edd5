#!/usr/bin/env python3
"""Golden optima of the condensed MPC problem (eqs. 31, 32, 40), from numpy/scipy.

An independent implementation: the prediction is the bilinear model's rollout, rolled out
stage by stage (in the lifted space from z0, or, for the "relifted" cases, lifted again at
every stage from x0: y_{i+1} = C (A phi(y_i) + B w_i + sum_m w_{i,m} N_m phi(y_i)) with the
dictionary phi(x) = [X, Y, theta, cos 3 theta, cos 4 theta, ...]), and its first-order expansion
at the nominal inputs by complex-step differentiation (no condensing or linearization
formulas), and the optimum is found by
  * numpy.linalg.lstsq on the stacked least-squares form (no constraints),
  * scipy.optimize.lsq_linear with bounds (input box),
  * scipy.optimize.minimize(SLSQP) with the box and the terminal ball ||P^1/2 y_e(N)|| <= Gamma.

Cost (eq. 32): J = ||e0||^2_t1 + sum_{i=1}^{N-1} ||y_i - r_i||^2_t1 + ||y_N - r_N||^2_t3
                 + sum_{i=0}^{N-1} ||w_i - wr_i||^2_t2.
Writes qp_golden.json next to this script:

    python3 crates/apst_mpc/tests/golden/make_qp_golden.py
"""
import json
import pathlib

import numpy as np
import scipy
from scipy.optimize import lsq_linear, minimize


def lift(x, L):
    """The golden models' dictionary: the state, then cos(k theta) for k = 3 ... L - 1."""
    return np.concatenate([x, [np.cos(k * x[2]) for k in range(3, L)]])


def rollout_matrices(A, B, Ns, C, z0, nominal, n, x0=None):
    """Y = y_free + G W: the bilinear model's first-order expansion at the nominal inputs.

    G is the Jacobian of the model's own rollout W -> Y at W = nominal, by complex-step
    differentiation (exact to rounding for a polynomial map, to rounding again through the
    lift's cosines; no linearization formulas), and y_free = Y(nominal) - G nominal. For a
    linear model in the lifted space this is the rollout itself. With x0 the rollout is
    relifted: every stage starts from the lift of the previous stage's output.
    """
    L = A.shape[0]

    def simulate(W):
        z = z0.astype(W.dtype)
        y = None if x0 is None else np.asarray(x0).astype(W.dtype)
        ys = []
        for j in range(n):
            if y is not None:
                z = lift(y, L)
            w = W[2 * j:2 * j + 2]
            z_next = A @ z + B @ w
            for i, Ni in enumerate(Ns):
                z_next = z_next + w[i] * (Ni @ z)
            z = z_next
            ys.append(C @ z)
            if y is not None:
                y = C @ z
        return np.concatenate(ys)
    w_bar = np.asarray(nominal, dtype=float).reshape(-1)
    h = 1e-30
    G = np.zeros((3 * n, 2 * n))
    for c in range(2 * n):
        W = w_bar.astype(complex)
        W[c] += 1j * h
        G[:, c] = simulate(W).imag / h
    y_free = simulate(w_bar) - G @ w_bar
    return y_free, G


def make_case(name, rng, L, n, bilinear, v_max, delta_max, terminal_fraction, relifted=False):
    A = np.eye(L) * 0.98 + 0.05 * rng.uniform(-1, 1, (L, L))
    B = 0.1 * rng.uniform(-1, 1, (L, 2))
    Ns = [0.02 * rng.uniform(-1, 1, (L, L)) for _ in range(2)] if bilinear else []
    C = np.zeros((3, L))
    C[:, :3] = np.eye(3)
    C[:, 3:] = 0.1 * rng.uniform(-1, 1, (3, L - 3))
    z0 = rng.uniform(-1, 1, L)
    x0 = None
    if relifted:
        x0 = rng.uniform(-1, 1, 3)
        z0 = lift(x0, L)
    nominal = rng.uniform(-0.5, 0.5, (n, 2))
    y_ref = rng.uniform(-1, 1, 3 * n)
    w_ref = rng.uniform(-0.3, 0.3, 2 * n)
    e0 = rng.uniform(-0.2, 0.2, 3)
    t1, t2, t3 = np.array([0.6, 0.6, 1.0]), np.array([0.5, 0.5]), np.array([0.6, 0.6, 0.6])
    p_weight = np.array([1.0, 1.0, 1.0])
    y_free, G = rollout_matrices(A, B, Ns, C, z0, nominal, n, x0)
    q_diag = np.concatenate([t1] * (n - 1) + [t3])
    r_diag = np.tile(t2, n)
    c = y_free - y_ref
    const0 = float(np.sum(t1 * e0 ** 2))

    def cost(W):
        e = G @ W + c
        du = W - w_ref
        return const0 + float(np.sum(q_diag * e ** 2) + np.sum(r_diag * du ** 2))

    # stacked least squares: [sqrt(Q) G; sqrt(R)] W ~ [-sqrt(Q) c; sqrt(R) w_ref]
    Ms = np.vstack([np.sqrt(q_diag)[:, None] * G, np.diag(np.sqrt(r_diag))])
    rhs = np.concatenate([-np.sqrt(q_diag) * c, np.sqrt(r_diag) * w_ref])
    w_free = np.linalg.lstsq(Ms, rhs, rcond=None)[0]
    lo = np.tile([-v_max, -delta_max], n)
    hi = np.tile([v_max, delta_max], n)
    box = lsq_linear(Ms, rhs, bounds=(lo, hi), method="bvls", tol=1e-14, lsmr_tol=None)
    w_box = box.x

    # the terminal radius: between the smallest terminal error the box allows and the box
    # optimum's, so that it binds and stays feasible
    GN = G[3 * (n - 1):]
    cN = c[3 * (n - 1):]
    sp = np.sqrt(p_weight)
    e_box = float(np.linalg.norm(sp * (GN @ w_box + cN)))
    closest = lsq_linear(sp[:, None] * GN, -sp * cN, bounds=(lo, hi), method="bvls", tol=1e-14)
    e_min = float(np.linalg.norm(sp * (GN @ closest.x + cN)))
    terminal_radius = e_min + terminal_fraction * (e_box - e_min)

    def terminal_margin(W):
        e = GN @ W + cN
        return terminal_radius ** 2 - float(np.sum(p_weight * e ** 2))

    def terminal_jac(W):
        e = GN @ W + cN
        return -2.0 * GN.T @ (p_weight * e)

    def cost_jac(W):
        e = G @ W + c
        return 2.0 * G.T @ (q_diag * e) + 2.0 * r_diag * (W - w_ref)

    res = minimize(
        cost,
        w_box,
        jac=cost_jac,
        method="SLSQP",
        bounds=list(zip(lo, hi)),
        constraints=[{"type": "ineq", "fun": terminal_margin, "jac": terminal_jac}],
        options={"ftol": 1e-15, "maxiter": 5000},
    )
    assert res.success, res.message
    w_term = res.x
    return {
        "name": name,
        "n": n,
        "a": A.tolist(),
        "b": B.tolist(),
        "n_mats": [Ni.tolist() for Ni in Ns],
        "c": C.tolist(),
        "prediction": "relifted" if relifted else "lifted",
        "x0": None if x0 is None else x0.tolist(),
        "z0": z0.tolist(),
        "nominal": nominal.tolist(),
        "y_ref": y_ref.tolist(),
        "w_ref": w_ref.tolist(),
        "e0": e0.tolist(),
        "v_max": v_max,
        "delta_max": delta_max,
        "terminal_radius": terminal_radius,
        "unconstrained": {"w": w_free.tolist(), "cost": cost(w_free)},
        "box": {
            "w": w_box.tolist(),
            "cost": cost(w_box),
            "active": int(np.sum((np.abs(w_box - lo) < 1e-9) | (np.abs(w_box - hi) < 1e-9))),
        },
        "terminal": {
            "w": w_term.tolist(),
            "cost": cost(w_term),
            "margin": terminal_margin(w_term),
            "unconstrained_margin": terminal_margin(w_box),
        },
    }


def main():
    rng = np.random.default_rng(20261206)
    cases = [
        make_case("linear-L5-N8", rng, 5, 8, False, 0.6, 0.4, 0.5),
        make_case("bilinear-L7-N10", rng, 7, 10, True, 0.5, 0.3, 0.5),
        make_case("bilinear-L4-N6", rng, 4, 6, True, 0.4, 0.25, 0.3),
        make_case("relifted-bilinear-L7-N10", rng, 7, 10, True, 0.5, 0.3, 0.5, relifted=True),
        make_case("relifted-linear-L6-N8", rng, 6, 8, False, 0.6, 0.4, 0.4, relifted=True),
    ]
    for c in cases:
        print(c["name"], "active box bounds:", c["box"]["active"],
              "terminal margin without it:", round(c["terminal"]["unconstrained_margin"], 4),
              "with:", c["terminal"]["margin"])
    out = {"numpy": np.__version__, "scipy": scipy.__version__, "cases": cases}
    path = pathlib.Path(__file__).with_name("qp_golden.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
