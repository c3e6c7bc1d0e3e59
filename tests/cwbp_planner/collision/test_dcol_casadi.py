"""The CasADi callback: same values and Jacobians as the direct call, caching, and IPOPT."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cwbp_planner.collision import (
    Box,
    Capsule,
    Ellipsoid,
    ProximityCallback,
    Sphere,
    proximity_batch,
)
from cwbp_planner.collision.rotations import random_rotations, rotation_matrix_gradient

SHAPES = [
    Capsule(0.15, 0.5),  # torso
    Sphere(0.05),  # palm
    Sphere(0.06),  # knee
    Box([0.1, 0.05, 0.08]),
    Ellipsoid.from_semi_axes([0.05, 0.08, 0.12]),
]
PAIRS = [(0, 1), (0, 2), (1, 2), (0, 3), (3, 4), (2, 4), (1, 4)]
IPOPT = {
    "ipopt.hessian_approximation": "limited-memory",  # the callback has no Hessian
    "ipopt.print_level": 0,
    "ipopt.tol": 1e-10,
    "print_time": False,
}


def _vec_rotations(rot: np.ndarray) -> np.ndarray:
    """Stack of ``vec(R)`` (column-major), the callback's rotation input."""
    return np.concatenate([r.reshape(-1, order="F") for r in rot])


def _direct(pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """α (P,) and dense Jacobians (P, 3B), (P, 9B) assembled from `proximity_batch`."""
    nb = len(SHAPES)
    alpha = np.zeros(len(PAIRS))
    jp, jr = np.zeros((len(PAIRS), 3 * nb)), np.zeros((len(PAIRS), 9 * nb))
    for k, (i, j) in enumerate(PAIRS):
        res = proximity_batch(SHAPES[i], SHAPES[j], pos[[i]], rot[[i]], pos[[j]], rot[[j]])
        alpha[k] = res.alpha[0]
        jp[k, 3 * i : 3 * i + 3], jp[k, 3 * j : 3 * j + 3] = res.grad_pos_a[0], res.grad_pos_b[0]
        for body, g in ((i, res.grad_rot_a[0]), (j, res.grad_rot_b[0])):
            if not isinstance(SHAPES[body], Sphere):
                dr = rotation_matrix_gradient(g, rot[body])
                jr[k, 9 * body : 9 * body + 9] = dr.reshape(-1, order="F")
    return alpha, jp, jr


@pytest.fixture
def pose_sample() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    return rng.normal(scale=0.25, size=(len(SHAPES), 3)), random_rotations(rng, len(SHAPES))


def test_callback_equals_direct_call(pose_sample) -> None:
    pos, rot = pose_sample
    cb = ProximityCallback("dcol", SHAPES, PAIRS)
    p, r = ca.MX.sym("p", 3 * len(SHAPES)), ca.MX.sym("r", 9 * len(SHAPES))
    jac = ca.Function("J", [p, r], [cb(p, r), ca.jacobian(cb(p, r), p), ca.jacobian(cb(p, r), r)])
    alpha, jp, jr = (np.array(v) for v in jac(pos.ravel(), _vec_rotations(rot)))
    ref_alpha, ref_jp, ref_jr = _direct(pos, rot)
    np.testing.assert_allclose(alpha.ravel(), ref_alpha, rtol=1e-12)
    np.testing.assert_allclose(jp, ref_jp, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(jr, ref_jr, rtol=1e-10, atol=1e-12)
    # Sparse: 6 position entries per pair and 9 per non-sphere body of the pair.
    sp = ca.jacobian(cb(p, r), r).sparsity()
    assert ca.jacobian(cb(p, r), p).sparsity().nnz() == 6 * len(PAIRS)
    assert sp.nnz() == 9 * sum(not isinstance(SHAPES[b], Sphere) for pr in PAIRS for b in pr)
    assert cb.n_solves == 1  # value and both Jacobians from one cached solve


def test_jacobian_chains_through_rotation_parameters(pose_sample) -> None:
    """∂α/∂θ for rotations R_k(θ_k) = Rz(θ_k) R_k⁰ built in CasADi, against differences."""
    pos, rot0 = pose_sample
    cb = ProximityCallback("dcol_theta", SHAPES, PAIRS)
    theta = ca.SX.sym("theta", len(SHAPES))
    mats = []
    for k in range(len(SHAPES)):
        c, s = ca.cos(theta[k]), ca.sin(theta[k])
        rz = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
        mats.append(ca.reshape(rz @ ca.DM(rot0[k]), 9, 1))
    rvec = ca.Function("rvec", [theta], [ca.vertcat(*mats)])
    th = ca.MX.sym("th", len(SHAPES))
    f = ca.Function("f", [th], [cb(ca.DM(pos.ravel()), rvec(th))])
    df = ca.Function("df", [th], [ca.jacobian(f(th), th)])
    t0 = np.random.default_rng(1).uniform(-1, 1, len(SHAPES))
    h = 1e-6
    fd = np.stack(
        [(np.array(f(t0 + h * e)) - np.array(f(t0 - h * e))).ravel() / (2 * h) for e in np.eye(5)],
        axis=1,
    )
    np.testing.assert_allclose(np.array(df(t0)), fd, rtol=1e-5, atol=1e-7)


def test_ipopt_pushes_sphere_out_of_capsule() -> None:
    """min ‖p - p0‖² s.t. α(p) ≥ 1 from a sphere inside the torso: ends touching, α = 1."""
    cb = ProximityCallback("push", [Capsule(0.15, 0.5), Sphere(0.05)], [(0, 1)])
    p = ca.MX.sym("p", 3)
    rot = ca.DM(_vec_rotations(np.stack([np.eye(3)] * 2)))
    p0 = np.array([0.05, 0.02, 0.1])
    nlp = {"x": p, "f": ca.sumsqr(p - p0), "g": cb(ca.vertcat(ca.DM.zeros(3), p), rot)}
    solver = ca.nlpsol("push", "ipopt", nlp, IPOPT)
    sol = solver(x0=p0, lbg=1.0, ubg=np.inf)
    assert solver.stats()["success"]
    ps = np.array(sol["x"]).ravel()
    assert float(sol["g"]) == pytest.approx(1.0, abs=1e-8)
    assert np.hypot(ps[0], ps[1]) == pytest.approx(0.2, abs=1e-8)  # radii 0.15 + 0.05
    np.testing.assert_allclose(ps[:2] / np.hypot(*ps[:2]), p0[:2] / np.hypot(*p0[:2]))
    direct = proximity_batch(
        Capsule(0.15, 0.5), Sphere(0.05), np.zeros((1, 3)), np.eye(3)[None], ps[None],
        np.eye(3)[None],
    )  # fmt: skip
    assert direct.alpha[0] == pytest.approx(float(sol["g"]), rel=1e-12)


def test_ipopt_pushes_box_from_ellipsoid_and_rotates_torso() -> None:
    """An SOCP pair (box-ellipsoid, positions) and a rotation variable (torso vs knee)."""
    box, ell = Box([0.1, 0.05, 0.08]), Ellipsoid.from_semi_axes([0.05, 0.08, 0.12])
    torso, knee = Capsule(0.1, 0.6), Sphere(0.06)
    cb = ProximityCallback("mixed", [box, ell, torso, knee], [(0, 1), (2, 3)])
    x = ca.MX.sym("x", 4)  # box position (3) and torso pitch (1)
    c, s = ca.cos(x[3]), ca.sin(x[3])
    r_torso = ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    eye = ca.reshape(ca.DM.eye(3), 9, 1)
    rot = ca.vertcat(eye, eye, ca.reshape(r_torso, 9, 1), eye)
    knee_pos = ca.DM([0.12, 0.0, 0.25])  # inside the upright torso capsule's reach
    pos = ca.vertcat(x[:3], ca.DM.zeros(3), ca.DM.zeros(3), knee_pos)
    x0 = np.array([0.05, 0.03, -0.02, 0.0])
    nlp = {"x": x, "f": ca.sumsqr(x - x0), "g": cb(pos, rot)}
    solver = ca.nlpsol("mixed", "ipopt", nlp, IPOPT)
    sol = solver(x0=x0, lbg=1.0, ubg=np.inf)
    assert solver.stats()["success"]
    np.testing.assert_allclose(np.array(sol["g"]).ravel(), 1.0, atol=1e-8)
    xs = np.array(sol["x"]).ravel()
    assert abs(xs[3]) > 0.05  # the torso had to pitch away from the knee
    direct = proximity_batch(
        box, ell, xs[None, :3], np.eye(3)[None], np.zeros((1, 3)), np.eye(3)[None]
    )
    assert direct.alpha[0] == pytest.approx(1.0, abs=1e-8)
