"""Gradients ∂α/∂(p_a, ω_a, p_b, ω_b) against central finite differences, every shape pair.

Rotations are perturbed on the left, ``R ← exp([h e_k]×) R``, matching the package's
convention. α* is C¹ except on a measure-zero set of poses where a polytope's contact
feature changes (face / edge / vertex) or two flat features are parallel; there the
gradient of the solver's solution is one element of the subdifferential. A sample counts
as lying within a step of such a set when its central differences at ``h`` and ``h/4``
disagree (relative 1e-6, independent of the analytic gradient); those are excluded, and at
most 5 % of samples may be. The rest must match to relative error < 1e-4.
"""

from __future__ import annotations

import numpy as np
import pytest

from cwbp_planner.collision import proximity_batch
from cwbp_planner.collision.conic import socp_proximity
from cwbp_planner.collision.rotations import exp_so3

NAMES = ("sphere", "capsule", "ellipsoid", "box", "polytope")
PAIRS = [(a, b) for i, a in enumerate(NAMES) for b in NAMES[i:]]
N_SAMPLES = 60
H = 1e-5  # [m] and [rad]


def _perturbed(pa, ra, pb, rb, h: float) -> tuple[np.ndarray, ...]:
    """Batches (N*12*2, ...) with coordinate k of [p_a, ω_a, p_b, ω_b] moved by ±h."""
    n = pa.shape[0]
    out = [np.repeat(x[:, None, None], 12, 1).repeat(2, 2).copy() for x in (pa, ra, pb, rb)]
    sign = np.array([1.0, -1.0])
    eye = np.eye(3)
    for k in range(3):
        out[0][:, k, :, :] += h * sign[:, None] * eye[k]
        out[2][:, 6 + k, :, :] += h * sign[:, None] * eye[k]
        rot = exp_so3(h * sign[:, None] * eye[k])  # (2, 3, 3)
        out[1][:, 3 + k] = np.einsum("sij,njk->nsik", rot, ra)
        out[3][:, 9 + k] = np.einsum("sij,njk->nsik", rot, rb)
    return tuple(x.reshape(n * 24, *x.shape[3:]) for x in out)


def _central_difference(fn, pa, ra, pb, rb, h: float) -> np.ndarray:
    alpha = fn(*_perturbed(pa, ra, pb, rb, h)).reshape(-1, 12, 2)
    return (alpha[..., 0] - alpha[..., 1]) / (2.0 * h)


def _check_gradients(fn_grad, fn_value, pa, ra, pb, rb) -> None:
    grad = fn_grad(pa, ra, pb, rb)
    fd1 = _central_difference(fn_value, pa, ra, pb, rb, H)
    fd2 = _central_difference(fn_value, pa, ra, pb, rb, H / 4)
    scale = np.linalg.norm(fd2, axis=1)
    smooth = np.linalg.norm(fd1 - fd2, axis=1) <= 1e-6 * scale
    assert smooth.mean() >= 0.95, f"{(~smooth).sum()} of {smooth.size} samples near a kink"
    err = np.linalg.norm(grad - fd2, axis=1) / scale
    assert err[smooth].max() < 1e-4, f"max relative error {err[smooth].max():.2e}"


def _samples(poses, shape_a, shape_b, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    pa, ra, pb, rb = poses(rng, 4 * N_SAMPLES, shape_a.size + shape_b.size)
    alpha = proximity_batch(shape_a, shape_b, pa, ra, pb, rb, gradient=False).alpha
    keep = np.flatnonzero((alpha > 0.2) & (alpha < 3.0))[:N_SAMPLES]  # away from α = 0
    return pa[keep], ra[keep], pb[keep], rb[keep]


@pytest.mark.parametrize(("name_a", "name_b"), PAIRS)
def test_gradient_matches_finite_differences(name_a, name_b, shapes, poses) -> None:
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    samples = _samples(poses, shape_a, shape_b, 200 + PAIRS.index((name_a, name_b)))

    def value(pa, ra, pb, rb):
        return proximity_batch(shape_a, shape_b, pa, ra, pb, rb, gradient=False).alpha

    def gradient(pa, ra, pb, rb):
        return proximity_batch(shape_a, shape_b, pa, ra, pb, rb).gradient

    _check_gradients(gradient, value, *samples)


@pytest.mark.parametrize(("name_a", "name_b"), [("sphere", "capsule"), ("capsule", "capsule")])
def test_socp_gradient_of_closed_form_pairs(name_a, name_b, shapes, poses) -> None:
    """The SOCP path's duals give the same gradients on the closed-form pairs."""
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    samples = _samples(poses, shape_a, shape_b, 300)

    def value(pa, ra, pb, rb):
        return socp_proximity(shape_a, shape_b, pa, ra, pb, rb).alpha

    def gradient(pa, ra, pb, rb):
        return socp_proximity(shape_a, shape_b, pa, ra, pb, rb).gradient

    _check_gradients(gradient, value, *samples)


@pytest.mark.parametrize(("name_a", "name_b"), PAIRS)
def test_euler_relation_and_zero_net_wrench(name_a, name_b, shapes, poses) -> None:
    """α* = f · (p_b - p_a) (degree-1 homogeneity) and the four blocks sum to no wrench."""
    shape_a, shape_b = shapes[name_a], shapes[name_b]
    pa, ra, pb, rb = poses(np.random.default_rng(5), 200, shape_a.size + shape_b.size)
    res = proximity_batch(shape_a, shape_b, pa, ra, pb, rb)
    euler = np.einsum("ij,ij->i", res.grad_pos_b, pb - pa)
    np.testing.assert_allclose(euler, res.alpha, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(res.grad_pos_a + res.grad_pos_b, 0.0, atol=1e-12)
    # A common rotation about the world origin: Σ (p_i × ∂α/∂p_i + ∂α/∂ω_i) = 0.
    net = (
        np.cross(pa, res.grad_pos_a)
        + np.cross(pb, res.grad_pos_b)
        + res.grad_rot_a
        + res.grad_rot_b
    )
    np.testing.assert_allclose(net, 0.0, atol=1e-10)
