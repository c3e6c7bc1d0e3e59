"""The batched interior-point SOCP solver and its Newton refinement, against Clarabel."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from cwbp_planner.collision import CollisionError
from cwbp_planner.collision.conic import conic_rows, socp_proximity
from cwbp_planner.collision.newton import newton_refine
from cwbp_planner.collision.socp import _Cone, solve_socp

N_LP, N_SOC, N_VAR = 4, 3, 5


def _interior(rng: np.random.Generator, nb: int) -> np.ndarray:
    lp = rng.uniform(0.1, 1.0, size=(nb, N_LP))
    q = rng.normal(size=(nb, N_SOC, 4))
    q[..., 0] = np.linalg.norm(q[..., 1:], axis=-1) + rng.uniform(0.1, 1.0, size=(nb, N_SOC))
    return np.concatenate([lp, q.reshape(nb, -1)], axis=1)


def _random_problems(nb: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strictly primal- and dual-feasible problems sharing ``c``: bounded, solvable."""
    rng = np.random.default_rng(seed)
    m = N_LP + 4 * N_SOC
    g = rng.normal(size=(nb, m, N_VAR))
    lam = _interior(rng, 1)[0]
    # One shared c = -Gᵀλ needs Gᵀλ shared: G_k = G_0 + (a perturbation with Δᵀλ = 0).
    g0 = g[0]
    proj = np.eye(m) - np.outer(lam, lam) / (lam @ lam)
    g = g0 + np.einsum("ij,njk->nik", proj, 0.3 * (g - g0))
    h = np.einsum("nmi,ni->nm", g, rng.normal(size=(nb, N_VAR))) + _interior(rng, nb)
    return -g0.T @ lam, g, h


def _clarabel(c, g, h) -> tuple[float, np.ndarray]:
    cones = [clarabel.NonnegativeConeT(N_LP)] + [clarabel.SecondOrderConeT(4)] * N_SOC
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    n = g.shape[1]
    sol = clarabel.DefaultSolver(
        sp.csc_matrix((n, n)), c, sp.csc_matrix(g), h, cones, settings
    ).solve()
    assert str(sol.status) in ("Solved", "AlmostSolved")
    return sol.obj_val, np.array(sol.x)


def test_interior_point_matches_clarabel() -> None:
    c, g, h = _random_problems(40, seed=1)
    sol = solve_socp(c, g, h, N_LP, N_SOC, tol=1e-10)
    assert sol.iterations.max() < 40
    for k in range(g.shape[0]):
        obj, x = _clarabel(c, g[k], h[k])
        assert c @ sol.z[k] == pytest.approx(obj, rel=1e-8, abs=1e-8)
        np.testing.assert_allclose(sol.z[k], x, atol=1e-4)  # primal to ~√gap before the refinement
    refined, good = newton_refine(c, g, h, N_LP, N_SOC, sol)
    assert good.mean() > 0.9
    rd = np.einsum("nmi,nm->ni", g, refined.lam) + c
    assert np.abs(rd[good]).max() < 1e-11
    gap = np.sum(refined.s * refined.lam, axis=1)
    assert np.abs(gap[good]).max() < 1e-11


def test_nesterov_todd_scaling_identities() -> None:
    rng = np.random.default_rng(2)
    cone = _Cone(N_LP, N_SOC)
    s, lam = _interior(rng, 5), _interior(rng, 5)
    d, w, winv = cone.scaling(s, lam)
    np.testing.assert_allclose(cone.apply(d, winv, s, True), cone.apply(d, w, lam, False))
    x = rng.normal(size=s.shape)
    np.testing.assert_allclose(cone.apply(d, winv, cone.apply(d, w, x, False), True), x)
    lt = cone.apply(d, w, lam, False)
    np.testing.assert_allclose(cone.div(lt, cone.prod(lt, x)), x, atol=1e-12)
    # The step to the boundary lands on it.
    step = cone.max_step(lt, -x)
    edge = lt - step[:, None] * x
    assert np.all(cone.outside(edge) == pytest.approx(0.0, abs=1e-9))


def test_failure_is_an_error() -> None:
    c, g, h = _random_problems(3, seed=3)
    with pytest.raises(CollisionError, match="not converged"):
        solve_socp(c, g, h, N_LP, N_SOC, max_iter=2)


def test_proximity_socp_matches_clarabel(shapes, poses) -> None:
    """eq. 6 as built by `conic_rows`, solved by Clarabel, for capsule-box poses."""
    cap, box = shapes["capsule"], shapes["box"]
    pa, ra, pb, rb = poses(np.random.default_rng(4), 20, cap.size + box.size)
    ours = socp_proximity(cap, box, pa, ra, pb, rb).alpha
    for k in range(pa.shape[0]):
        rows_a = conic_rows(cap, pa[k : k + 1], ra[k : k + 1], 5, 4)
        rows_b = conic_rows(box, pb[k : k + 1], rb[k : k + 1], 5, 4)
        g = np.concatenate([rows_a[0], rows_b[0], rows_a[2]], axis=1)[0]
        h = np.concatenate([rows_a[1], rows_b[1], rows_a[3]], axis=1)[0]
        cones = [clarabel.NonnegativeConeT(8), clarabel.SecondOrderConeT(4)]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        sol = clarabel.DefaultSolver(
            sp.csc_matrix((5, 5)), np.eye(5)[3], sp.csc_matrix(g), h, cones, settings
        ).solve()
        assert sol.x[3] == pytest.approx(ours[k], rel=1e-7)
