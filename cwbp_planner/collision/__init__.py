"""Differentiable collision detection for convex primitives (DCOL; paper §IV-B, eq. 6-8).

**Formulation.** For two convex primitives ``S_a``, ``S_b`` (sphere, capsule, ellipsoid,
box, polytope), each scaled by ``α`` about its own body origin,

    α* = min_{x, α}  α   s.t.  x ∈ S_a(α),  x ∈ S_b(α),  α ≥ 0          (eq. 6)

``α* > 1``: separated; ``α* <= 1``: touching or overlapping; ``α* = 0``: coincident
origins. Equivalently ``α*`` is the gauge of the Minkowski difference ``S_a ⊕ (-S_b)`` at
``p_b - p_a``. Capsule axis: body **z** (paper's ``b̂_z = Q e_z``, coal's ``Capsule``).

**Solvers.** Sphere/capsule pairs (the Stage-2 torso/palm/knee/ankle pairs): exact closed
form (`capsule_proximity`, no iteration, rounding-level accuracy). Every other pair: the
SOCP of eq. 6 solved by our batched NumPy primal-dual interior-point method (Mehrotra,
Nesterov-Todd scaling) to a duality gap of 1e-9 on a problem scaled to ``α = O(1)``,
then refined by Newton steps on the identified active set to a KKT residual of 1e-12
(α* to ~1e-13 relative; 1e-9 where a degenerate pose rejects the refinement).

**Gradients.** ``∂α*/∂(p_a, ω_a, p_b, ω_b)`` by the envelope theorem on the Lagrangian at
the primal-dual solution, a wrench of the dual force ``f = ∂α/∂p_b`` about the contact
point (`Proximity`). ``ω`` is a left (world-frame) rotation vector: ``R ← exp([ω]×) R``.

**Cost** (2-core CI machine, ``benchmarks/bench_dcol.py``, per pair with gradients, batches
of 1000): closed form 0.13-0.2 µs for pairs with a sphere and ~0.4 µs capsule-capsule
(coal's own distance query: ~0.2 µs), 50-200 µs for a single call; SOCP pairs 40-220 µs
batched and 4-10 ms single (NumPy per-iteration overhead; use batches).

Public API: `proximity`, `proximity_and_gradient`, `proximity_batch`,
`capsule_proximity` (batched sphere/capsule kernel), `PairSet` and `ProximityCallback`
(CasADi ``Function`` α(β) with an exact sparse Jacobian). Needs the `planner` extra.
"""

from __future__ import annotations

from cwbp_planner.collision.capsules import capsule_proximity
from cwbp_planner.collision.errors import CollisionError
from cwbp_planner.collision.gradients import Proximity
from cwbp_planner.collision.pairs import PairSet
from cwbp_planner.collision.primitives import (
    Box,
    Capsule,
    Ellipsoid,
    Polytope,
    Pose,
    Shape,
    Sphere,
)
from cwbp_planner.collision.proximity import proximity, proximity_and_gradient, proximity_batch

__all__ = [
    "Box",
    "Capsule",
    "CollisionError",
    "Ellipsoid",
    "PairSet",
    "Polytope",
    "Pose",
    "Proximity",
    "ProximityCallback",
    "Shape",
    "Sphere",
    "capsule_proximity",
    "proximity",
    "proximity_and_gradient",
    "proximity_batch",
]


def __getattr__(name: str) -> object:
    # The CasADi callback is imported lazily: casadi is heavy and not needed otherwise.
    if name == "ProximityCallback":
        from cwbp_planner.collision.casadi_callback import ProximityCallback

        return ProximityCallback
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
