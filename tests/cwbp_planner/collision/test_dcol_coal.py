"""α* against coal's signed distance over 10 000 random pose pairs per shape pair.

The closed-form (sphere/capsule) pairs run 10 000 poses in CI; the SOCP pairs run 2 000 in
CI and 10 000 in the ``slow``-marked variant (``pytest -m slow``).

For every unordered pair of {sphere, capsule, ellipsoid, box, polytope} (15 pairs):
``α* > 1`` exactly when coal's signed distance is > 0 (outside a ±1e-6 m band), and the
shapes scaled by α* about their origins touch (|coal distance| <= 1e-6 m). A third of the
poses are moved to ``α* = 1 ± δ`` (``δ`` in [1e-5, 1e-2]) to probe the sign near contact.

coal's own absolute tolerances make it unreliable for sub-millimetre shapes (capsule-capsule
is off by 1e-5 m at α* ≈ 5e-4 and exact at 10x that size), so where α* < 0.05 the touch is
checked on the similar configuration instead: scaling the scene by 1/α* about ``p_a`` maps
the scaled shapes to the original ones with ``p_b' = p_a + (p_b - p_a)/α*``, and the scaled
shapes' distance is exactly ``α*`` times coal's distance there.
"""

from __future__ import annotations

import coal
import numpy as np
import pytest

from cwbp_planner.collision import proximity_batch
from cwbp_planner.collision.capsules import capsule_proximity
from cwbp_planner.collision.coal_bridge import to_coal

N_POSES = 10_000
N_POSES_SOCP_CI = 2_000  # the SOCP pairs in CI; 10 000 in the slow-marked test
BAND = 1e-6  # [m]
SMALL_ALPHA = 0.05  # below: touch checked on the similar configuration (see docstring)


NAMES = ("sphere", "capsule", "ellipsoid", "box", "polytope")
PAIRS = [(a, b) for i, a in enumerate(NAMES) for b in NAMES[i:]]
CLOSED_FORM = {"sphere", "capsule"}


def _request() -> coal.DistanceRequest:
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-10
    req.epa_tolerance = 1e-10
    req.gjk_max_iterations = 1000
    req.epa_max_iterations = 1000
    return req


def _near_contact(rng, pa, pb, alpha) -> np.ndarray:
    """Move a third of ``pb`` along ``d`` so that α* = 1 ± δ (α* is linear in ``d``)."""
    pb = pb.copy()
    k = np.arange(0, pa.shape[0], 3)
    delta = 10.0 ** rng.uniform(-5, -2, size=k.size) * rng.choice([-1.0, 1.0], size=k.size)
    pb[k] = pa[k] + (pb[k] - pa[k]) * ((1.0 + delta) / alpha[k])[:, None]
    return pb


def _coal_distances(shape_a, shape_b, pa, ra, pb, rb, scales=None) -> np.ndarray:
    """coal signed distances (N,) [m]; with ``scales`` (N,), of the shapes scaled by them.

    Where coal's EPA fails on exactly touching curved shapes (it returns -DBL_MAX), the
    distance is bracketed instead by the shapes scaled by ``scale (1 ± 1e-7)``.
    """
    req, out = _request(), np.empty(pa.shape[0])

    def query(i: int, scale: float) -> float:
        ga, la = geoms if scale == 1.0 else to_coal(shape_a, scale)
        gb, lb = geoms_b if scale == 1.0 else to_coal(shape_b, scale)
        ta = coal.Transform3s(ra[i] @ la, pa[i])
        tb = coal.Transform3s(rb[i] @ lb, pb[i])
        return coal.distance(ga, ta, gb, tb, req, coal.DistanceResult())

    geoms, geoms_b = to_coal(shape_a), to_coal(shape_b)
    for i in range(pa.shape[0]):
        scale = 1.0 if scales is None else float(scales[i])
        out[i] = query(i, scale)
        if scales is not None and abs(out[i]) > 1.0:
            out[i] = max(abs(query(i, scale * (1 + 1e-7))), abs(query(i, scale * (1 - 1e-7))))
    return out


def _check(shape_a, shape_b, pa, ra, pb, rb, alpha) -> None:
    dist = _coal_distances(shape_a, shape_b, pa, ra, pb, rb)
    wrong = ((dist > BAND) & (alpha <= 1.0)) | ((dist < -BAND) & (alpha > 1.0))
    assert not wrong.any(), (
        f"{wrong.sum()} sign mismatches, e.g. dist {dist[wrong][:3]} alpha {alpha[wrong][:3]}"
    )
    assert (alpha > 1).any() and (alpha < 1).any()
    big = alpha >= SMALL_ALPHA
    touch = _coal_distances(shape_a, shape_b, pa[big], ra[big], pb[big], rb[big], scales=alpha[big])
    small = ~big & (alpha > 0.0)
    moved = pa[small] + (pb[small] - pa[small]) / alpha[small, None]
    touch_small = alpha[small] * _coal_distances(
        shape_a, shape_b, pa[small], ra[small], moved, rb[small]
    )
    worst = np.abs(np.concatenate([touch, touch_small])).max()
    assert worst <= BAND, f"scaled shapes {worst:.2e} m from touching"


def _run_pair(shapes, poses, name_a: str, name_b: str, n: int) -> None:
    rng = np.random.default_rng(100 + PAIRS.index((name_a, name_b)))
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    pa, ra, pb, rb = poses(rng, n, shape_a.size + shape_b.size)
    alpha = proximity_batch(shape_a, shape_b, pa, ra, pb, rb, gradient=False).alpha
    pb = _near_contact(rng, pa, pb, alpha)
    alpha = proximity_batch(shape_a, shape_b, pa, ra, pb, rb, gradient=False).alpha
    _check(shape_a, shape_b, pa, ra, pb, rb, alpha)


@pytest.mark.parametrize(("name_a", "name_b"), PAIRS)
def test_alpha_matches_coal(name_a: str, name_b: str, shapes, poses) -> None:
    """10 000 poses for the closed-form pairs, 2 000 for the SOCP pairs (CI time)."""
    n = N_POSES if {name_a, name_b} <= CLOSED_FORM else N_POSES_SOCP_CI
    _run_pair(shapes, poses, name_a, name_b, n)


@pytest.mark.slow
@pytest.mark.parametrize(("name_a", "name_b"), [p for p in PAIRS if not set(p) <= CLOSED_FORM])
def test_alpha_matches_coal_10k_socp(name_a: str, name_b: str, shapes, poses) -> None:
    """The SOCP pairs over the full 10 000 poses."""
    _run_pair(shapes, poses, name_a, name_b, N_POSES)


def test_capsule_kernel_random_sizes_matches_coal(poses) -> None:
    """The closed form with per-pair radii and lengths (0 = sphere), 10 000 pairs."""
    rng = np.random.default_rng(11)
    n = N_POSES
    r = rng.uniform(0.02, 0.2, size=(2, n))
    length = rng.uniform(0.0, 0.6, size=(2, n)) * (rng.random((2, n)) > 0.25)
    pa, ra, pb, rb = poses(rng, n, 0.5)
    res = capsule_proximity(pa, ra[:, :, 2], r[0], length[0], pb, rb[:, :, 2], r[1], length[1])
    req = _request()
    dist, touch = np.empty(n), np.empty(n)
    for i in range(n):
        ta, tb = coal.Transform3s(ra[i], pa[i]), coal.Transform3s(rb[i], pb[i])
        s = res.alpha[i]
        dist[i] = coal.distance(
            coal.Capsule(r[0, i], length[0, i]),
            ta,
            coal.Capsule(r[1, i], length[1, i]),
            tb,
            req,
            coal.DistanceResult(),
        )
        touch[i] = coal.distance(
            coal.Capsule(s * r[0, i], s * length[0, i]),
            ta,
            coal.Capsule(s * r[1, i], s * length[1, i]),
            tb,
            req,
            coal.DistanceResult(),
        )
    alpha = res.alpha
    assert not (((dist > BAND) & (alpha <= 1)) | ((dist < -BAND) & (alpha > 1))).any()
    big = alpha >= SMALL_ALPHA
    assert np.abs(touch[big]).max() <= BAND
