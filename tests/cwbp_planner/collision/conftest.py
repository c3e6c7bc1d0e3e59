"""Shared fixtures of the DCOL tests: one primitive of each kind and a pose sampler."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from cwbp_planner.collision import Box, Capsule, Ellipsoid, Polytope, Shape, Sphere
from cwbp_planner.collision.rotations import random_rotations

SHAPE_NAMES = ("sphere", "capsule", "ellipsoid", "box", "polytope")


def make_shapes() -> dict[str, Shape]:
    """One of each primitive, torso-to-hand sized [m]; the polytope is a random hull."""
    pts = np.random.default_rng(7).normal(size=(14, 3)) * np.array([0.09, 0.12, 0.07])
    return {
        "sphere": Sphere(0.08),
        "capsule": Capsule(0.07, 0.4),
        "ellipsoid": Ellipsoid.from_semi_axes(
            [0.06, 0.12, 0.2], random_rotations(np.random.default_rng(3), 1)[0]
        ),
        "box": Box([0.05, 0.1, 0.15]),
        "polytope": Polytope.from_vertices(pts - pts.mean(axis=0)),
    }


def sample_poses(
    rng: np.random.Generator, n: int, reach: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(p_a, R_a, p_b, R_b)``: uniform rotations, ``|p_b - p_a|`` uniform in [0, 1.5 reach]."""
    ra, rb = random_rotations(rng, n), random_rotations(rng, n)
    pa = rng.normal(scale=0.05, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pb = pa + u * rng.uniform(0.0, 1.5 * reach, size=(n, 1))
    return pa, ra, pb, rb


@pytest.fixture(scope="session")
def shapes() -> dict[str, Shape]:
    return make_shapes()


@pytest.fixture(scope="session")
def poses() -> Callable[..., tuple[np.ndarray, ...]]:
    return sample_poses
