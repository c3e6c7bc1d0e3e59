"""Stage-3 settings: one frozen dataclass with units and the reason for each weight."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from cwbp_planner.stage3.tolerances import PENETRATION_TOL


@dataclass(frozen=True, kw_only=True)
class Stage3Config:
    """Time grid, cost weights (paper eq. 10), constraints and CSQP settings of Stage 3."""

    #: Knot spacing [s]. 40 ms keeps a 15 s plan at 375 knots (the REFERENCE probe: 500
    #: knots at 30 ms cost ~1.3 s per CSQP iteration on one core).
    dt: float = 0.04

    # --- costs (eq. 10); positions in m, angles in rad -------------------------------
    #: Frame tracking of the Stage-2 guides, w_goal (per knot).
    w_goal: float = 1e3
    #: Frame tracking in pass 2: lower, so the guides (frame points that know nothing of
    #: shins and forearms) yield to the hard collision constraints instead of fighting
    #: them (with w_goal pass 2 ended far from dynamically consistent).
    w_goal_pass2: float = 1e2
    #: Terminal frame tracking, w_goal_N: the plan must end where the guides end.
    w_goal_terminal: float = 1e4
    #: Relative weight of the torso in frame tracking (its guide is coarse).
    torso_weight: float = 0.3
    #: Orientation tracking of feet towards their next contact surface (rad^-2).
    w_foot_orientation: float = 1e2
    #: A palm's normal along its contact surface's (rad^-2), while it holds the contact
    #: and before it: the hand box is then flush with the surface (a tilt of 10° pushes
    #: the box's heel or fingertips 1.2 cm into it, half the penetration tolerance).
    w_palm_orientation: float = 1e2
    #: A held palm's tilt bound [rad] (hard, every knot that holds it, both passes): the
    #: tilt components of ``log3(R_ref^T R)`` each within ±this. The hand box's palm face
    #: is 14.3 × 10.7 cm, so at the bound on both axes its far edge is 0.75 cm into the
    #: surface (7.17 + 5.37 cm times sin 0.06): with the palm point on the surface, the
    #: hand stays within the 1 cm a MuJoCo hand may reach into a wall. With the cost
    #: alone (``w_palm_orientation``) a palm tipped 17° at a foot's touchdown and its box
    #: went 2.1 cm into the jamb (obstructed_left_step, cwbp-g1-v3).
    palm_tilt_max: float = 0.06
    #: State regularisation to the IK reference, w_xReg: keeps posture near the seed.
    w_xreg: float = 1.0
    w_xreg_terminal: float = 1e2
    #: Per-component weights of W_x: base position, base orientation, joints, base
    #: linear velocity, base angular velocity, joint velocities.
    wx_base_position: float = 0.0
    wx_base_orientation: float = 10.0
    wx_joint: float = 1.0
    wx_base_velocity: float = 1.0
    wx_joint_velocity: float = 1.0
    #: Torque regularisation, w_uReg [1/(N m)^2].
    w_ureg: float = 1e-3

    # --- contacts ---------------------------------------------------------------------
    #: "barrier": friction cones as a quadratic-barrier cost (the paper); "hard": as
    #: CSQP inequality constraints.
    friction: Literal["barrier", "hard"] = "barrier"
    w_friction_barrier: float = 1.0
    #: Barrier weight in pass 2, which starts near feasible: stiffer, to close the small
    #: cone violations a soft barrier leaves.
    w_friction_barrier_pass2: float = 10.0
    #: Facets of the linearised palm/knee friction cone (inner approximation).
    friction_facets: int = 4
    #: Baumgarte gains of the contact models (position [1/s²], velocity [1/s]) against
    #: each contact's target. The velocity gain is 1/dt: with explicit Euler a contact's
    #: velocity error then dies in one knot; at 2/dt it flips sign every knot without
    #: decaying, and pass 1 stalled with gaps ~60 at the palms' wrists (hole_step_on).
    #: The position gain is 1/dt² (a position error dies in one knot too): Euler steps
    #: move a held frame by −dt² J̇v each knot, and without it a flat-ground stance foot
    #: slid 2.9 cm in 0.4 s (1.6 cm at 0.25/dt², 0.56 cm at 1/dt²).
    contact_gains: tuple[float, float] = (625.0, 25.0)
    #: A contact frame within this of its target [m, per axis] at the knot it lands on
    #: (hard): the position gain holds a contact where it lands, not where it should. At
    #: 4 mm feet landed 4-8 mm off, and the knot that corrects that jolted the held palms
    #: 1.2 cm along their jambs (hole_step_over, obstructed_left_step).
    landing_tolerance: float = 0.002
    #: Exempt a released contact frame against the obstacle it held at the release knot
    #: too (`problem.exempt_pairs`), in pass 2, pass 1's collision rows and the IK
    #: reference. The Euler step leaves the frame on that surface for the knot (it is at
    #: rest at the last held knot), so the margin bound there is unsatisfiable: on
    #: hole_step_on from (0.026, -0.030) the left hand box stays -1.8 mm from its wall at
    #: 12.0 s against a 5 mm bound. From one pass-1 plan, 40 pass-2 iterations ended on a
    #: dynamics defect of 3.7e-3 alone with it and on six violated criteria without it
    #: (`benchmarks/bench_pass2.py`); but of four full plans with it, 1 was feasible
    #: against 2 of the same jobs in cwbp-g1-v5, so it is off until a larger spot check
    #: decides (docs/benchmark/stage3_speed.md).
    release_exempt: bool = False

    # --- collisions (eq. 9) -------------------------------------------------------------
    #: Signed-distance lower bound of every collision pair [m].
    collision_margin: float = 0.005
    #: A pair enters pass 2 at a knot when its pass-1 distance there is below this [m]
    #: (an active-set heuristic; the feasibility check still measures every pair).
    collision_activation: float = 0.08
    #: A pair active at a knot is also constrained this many knots before and after it
    #: (pass 2 moves the trajectory in time as well as in space).
    collision_window: int = 5
    #: Pass-2 retry as a continuation when the first pass 2 ends with gaps or constraint
    #: violation above ``pass2_retry_gap``: in round r of R the bound of a pair that pass 1
    #: left at d₁ < bound is d₁ + r/R (bound − d₁), ``collision_round_iters`` CSQP
    #: iterations per early round and ``max_iter_pass2`` in the last. Each of the two
    #: solved plans the other lost (hole_step_on at two spawns). 1 = no retry.
    collision_rounds: int = 3
    collision_round_iters: int = 8
    pass2_retry_gap: float = 1e-2
    #: Whether pass 2 first tries the one-round pull-out (every bound at once,
    #: ``max_iter_pass2`` iterations) before the continuation; False: the continuation
    #: only (``collision_rounds`` > 1), or the pull-out only when ``collision_rounds`` is 1.
    #: Off: the pull-out never ended consistent in `cwbp-g1-v8` (the continuation ran in all
    #: 47 plans), and both start from pass 1, so without it a plan whose continuation was
    #: kept is the same plan, 40 SQP iterations sooner. Trials 0-1 of the four hole and
    #: obstructed sequences, both ways side by side: 8 of 8 feasible both ways, 5 plans
    #: bit-identical, median 0.83x the time (0.66-1.03x); the two v8 plans that kept their
    #: pull-out (hole_step_over trial 4, obstructed_left_step trial 5) are feasible from the
    #: continuation alone (`docs/benchmark/stage3_speed.md`).
    pass2_pull_out: bool = False
    #: Active-set rounds of pass 2 (`collision_pass.active_set_round`): 1 = once, when a pair
    #: pass 2 did not constrain ends deeper than the accepted penetration, solve pass 2
    #: again with the pairs near its plan too; 0 = never.
    active_set_rounds: int = 1
    #: A re-solved pass 2 (active-set round) replaces the kept one only when its gaps
    #: stay within this factor of the kept one's (or ``pass2_retry_gap``): CSQP's gap
    #: norm sums over knots, so deeper-pair gains bought with 10x the gaps are refused.
    active_set_gap_ratio: float = 10.0
    #: Pass 2 falls back to pass 1 when its gaps exceed ``max(fallback_gap_ratio × pass-1
    #: gaps, fallback_gap_floor)`` and it is not collision-free (the collision constraints
    #: fought the guides and lost both); a collision-free pass 2 is kept whatever its gaps,
    #: since the polish closes gaps but not penetrations.
    fallback_gap_ratio: float = 100.0
    fallback_gap_floor: float = 1.0
    #: ADMM iterations per QP in pass 2 (its QPs carry the collision rows).
    max_qp_iters_pass2: int = 50
    #: Keep the IK reference postures (the seed and x_reg target) collision-free too:
    #: reference postures from the guides alone crossed the legs by 14 cm (hole_step_on).
    ik_collisions: bool = True
    #: IK reference shape (`reference.schedule_reference`): C¹ through the keys if
    #: ``reference_smooth`` (else piecewise geodesic, constant velocity per segment),
    #: ``reference_refine_rounds`` rounds of extra keys where the curve between keys cuts a
    #: collision bound, and the CoM weight while a palm or knee is held. Shipped: piecewise
    #: geodesic without refinement and CoM weight 10 — with the smooth, refined reference
    #: (CoM weight 1) pass 1 converges more often, but pass 2 planned fewer of the
    #: registry sequences from it (hole_step_over) and its successes were slower.
    reference_smooth: bool = False
    reference_refine_rounds: int = 0
    ik_com_weight_braced: float = 10.0
    #: Pull of the reference IK's joints towards the standing posture [1/rad²], below
    #: the guides' 1/m² (a 10 cm guide error weighs as 1 rad): the IK, warm-started key
    #: to key, otherwise drifts along the redundancy (hole_step_on: a hip yaw at its
    #: -2.76 rad limit, the pelvis tilted 88°, and pass 1 ending with gaps 1e3 instead
    #: of 2e-4).
    ik_nominal_weight: float = 0.01
    #: Pull of the reference IK's pelvis towards upright at the held feet's heading
    #: [1/rad²] (`reference.IKTask.pelvis_rotation`), a key solved without it only when
    #: it cannot hold its contacts and bounds with it (`reference.key_posture`). Without
    #: it the keys leaned the pelvis 37-84° and turned it 36-114° off the feet's heading
    #: (the hip yaw joints reach ±157°); at 30 (a 0.1 rad lean weighs as a 1.7 cm guide
    #: error), 16-28° and 12-23° on the four Hole sequences
    #: (`benchmarks/bench_ik_reference.py`).
    ik_pelvis_weight: float = 30.0
    #: That pull's weight on the pelvis's forward lean (pitch about the heading's lateral
    #: axis) [1/rad²] (None: ``ik_pelvis_weight``).
    ik_pelvis_pitch_weight: float | None = None
    #: The reference keys' pull of the free frames (swinging feet, knees, palms) to their
    #: guides [1/m²], and how a key chooses among its starts (`reference.key_posture`):
    #: "first" — the chained start unless it breaks a held contact or a bound; "best" —
    #: the least IK residual of all. Weight 10 with ``ik_method="trf"`` on trials 0-3 of
    #: every sequence: 10 of 20 plans feasible ("dls", weight 1: 4), but
    #: obstructed_left_step 0 of 4 ("dls": 3; "trf" at weight 1: 3). "best" makes the
    #: reference jump between branches (a foot at up to 20 m/s between knots).
    #: docs/benchmark/ik_reference.md.
    ik_free_weight: float = 1.0
    ik_key_starts: Literal["first", "best"] = "first"
    #: The reference IK's solver (`reference.solve_ik`): "trf", bounded nonlinear least
    #: squares (scipy's trust-region reflective, `reference.solve_ik_trf`), or "dls", a
    #: damped Gauss-Newton loop with joints clamped to their limits. From standing under
    #: the torso guide the tilted stairs' 9 s and 12 s keys (four contacts each) end
    #: 3.5-20.8 cm off their contacts with "dls", which stalls, and within 1.5 cm with
    #: "trf" (0.1-0.3 s a key). Full plans (docs/benchmark/ik_reference.md): with "trf"
    #: 6 of 7 jobs of the `cwbp-g1-v6` build feasible, 3 of them with "dls".
    ik_method: Literal["dls", "trf"] = "trf"
    self_collision: bool = True
    environment_collision: bool = True
    #: Rows of the joint-limit constraint: "state" — joint position and velocity limits
    #: on the full state difference (66 rows, 12 of them unbounded); "joints" — joint
    #: position limits alone (27 rows, `limit_residual`; the velocity limits are left to
    #: the independent check, which still measures them).
    limit_rows: Literal["state", "joints"] = "state"

    #: Seed torques: "quasi-static" — crocoddyl's minimum-norm ``quasiStatic`` (no cones,
    #: no limits: 2-3.6x the wrists' limits at palm contacts; shipped, with the filter line
    #: search below); "balanced" — per knot, contact forces inside their cones that best
    #: balance the reference motion and the torques they leave, weighted by the torque
    #: limits (`seed.balanced_controls`).
    seed: Literal["balanced", "quasi-static"] = "quasi-static"

    # --- solver (mim_solvers.SolverCSQP) ----------------------------------------------
    #: Pass 1 (dynamics, guides, limits; no collisions). False = the "w/o dyn pass"
    #: ablation: the collision pass starts from the seed.
    dynamic_pass: bool = True
    #: Pass 1 also constrains, hard, the collision pairs within ``collision_activation``
    #: of the IK reference (which is collision-free, `ik_collisions`), and stops at the
    #: first plan the independent check accepts (pass 2 then does not run). Off: on
    #: hole_step_on from (0, 0), with the palm-contact model of branch
    #: issue-29-palm-contacts, pass 1 without it ends 14.6 cm deep (thigh through shin)
    #: but consistent (gaps 5e-3 after 60 iterations); with it, 1.7 cm deep after pass 2
    #: but with gaps 0.3-0.5 after 60 iterations, and neither plan was feasible.
    pass1_collisions: bool = False
    #: Pass 1's solver: "csqp" — CSQP with the limits as hard constraints; "fddp" —
    #: crocoddyl's SolverFDDP (no QP) on the pass-1 costs plus a quadratic barrier of
    #: weight ``w_limit_barrier`` on every pass-1 constraint (FDDP takes none). FDDP's iteration
    #: costs 0.21 s against CSQP's ~0.9 s and it closes the gaps (hole_step_over from
    #: (0, 0): 1e-13 in 60 iterations, 12.6 s), but it leaves the limits 0.28 rad and the
    #: torques 15 N m off, and pass 2 then ended infeasible after 96 iterations (150 s);
    #: with the barrier at 1e4 and 100 iterations, pass 2's gaps ended at 6. CSQP ships.
    #: "fddp-csqp": ``fddp_iters`` FDDP iterations on that barrier problem (0.2 s each,
    #: no QP), then CSQP with the constraints hard from there (hole_step_on, the same
    #: palm-contact model: FDDP 30
    #: iterations in 12 s, gaps 5.0; CSQP's 60 after it ended at gaps 6.7e-3, CSQP's 60
    #: from the reference at 5.4e-3).
    pass1_solver: Literal["csqp", "fddp", "fddp-csqp"] = "csqp"
    w_limit_barrier: float = 1e3
    fddp_iters: int = 30
    #: SQP iterations. Pass 1 closes its gaps to ~1e-6 in 40-60 iterations on the
    #: registry sequences (25 left gaps of 1-40); pass 2 needs ~40 from 8-11 cm deep.
    max_iter_pass1: int = 60
    max_iter_pass2: int = 40
    termination_tolerance: float = 1e-3
    #: CSQP's line search (both passes): "merit" (an l1 merit on cost, gaps and
    #: constraint violation, weights mu_dynamic / mu_constraint = 10) or "filter"
    #: (mim-solvers' default: a step passes if it lowers the cost *or* the gaps). With the
    #: filter, pass 1 stalled with gaps 60-3000 on hole_step_on and the tilted stairs,
    #: taking full steps that traded one against the other; with the merit both converge
    #: in ~20 iterations (and the flat-ground test's stalls at KKT 0.1 under the filter).
    #: Yet pass 2 solved hole_step_over from the filter's pass 1 and not from the
    #: merit's, and Table I's 41/50 was planned with the filter: it ships. The polish
    #: always uses the merit.
    line_search: Literal["merit", "filter"] = "filter"
    #: Iterates the filter remembers: a step is rejected only if one of them has lower
    #: cost, gaps and constraint violation all three. mim-solvers' 1 (the last iterate)
    #: ships: 5 and 20 gave the same first 10 pass-2 iterations on hole_step_on from
    #: (0.026, -0.030) and no lower gaps after 30 (pass-2 traces from one pass-1 plan,
    #: as `benchmarks/bench_pass2.py` runs them).
    filter_size: int = 1
    #: A pass 1 under the filter whose cost climbs above this multiple of its first
    #: iterate's has run away: it is stopped there and solved again from its start under
    #: the merit line search (0 = never). With the contacts held on their targets
    #: (``contact_gains``), hole_step_on's pass 1 under the filter took full steps that
    #: raised cost and gaps together (cost 5.5e5 → 6.7e6 at iteration 1, 6e8 at 40, gaps
    #: 6.6e3 → 5e4), and both trials planned so diverged (defect 1.8e4 and 4.9e3); under
    #: the merit the same pass 1 closed to gaps 2.2 and constraints 0.33 in 32 iterations.
    pass1_divergence: float = 10.0
    #: Early stop (pass 1 and the last pass-2 round): every ``early_stop_every`` SQP
    #: iterations, stop when gaps and constraint violation (CSQP's norms) are below
    #: ``early_stop_gap`` and the cost moved by less than ``early_stop_cost_rtol``
    #: (relative) since the last check. 0 = run the iteration budget (or CSQP's own KKT
    #: test). Shipped 0: on hole_step_over from (0, 0) the early stop ended pass 1 at 50
    #: iterations instead of 60, and pass 2 from there needed its continuation and a
    #: polish: 264 s against 181 s (`benchmarks/bench_stage3_speed.py`). The polish stops
    #: early by its own ``polish_early_stop_every``.
    early_stop_every: int = 0
    #: Pass 2 and the polish run the independent feasibility check (`feasibility`, ~1 s)
    #: every ``feasibility_check_every`` CSQP iterations and stop at the first feasible
    #: plan: what the pipeline accepts is that check, not CSQP's KKT (pass 2 of
    #: hole_step_over was feasible at iteration 25 of its 40). 0 = never.
    feasibility_check_every: int = 5
    #: The check runs only when CSQP's largest gap is within this factor of the accepted
    #: dynamics defect (the check recomputes those gaps, so it would fail otherwise): on
    #: hole_step_over unguarded checks cost 14 s of 180 (~1 s each).
    feasibility_gap_gate: float = 10.0
    #: The stop test also rolls the iterate out in closed loop (`rollout`: its own
    #: dynamics from x0, CSQP's feedback gains, no gaps) once CSQP's largest gap is below
    #: this (the check's defect measure, ‖·‖∞ of the state difference) and checks that
    #: rollout; with a rollout only the iterate's gaps within ``DEFECT_TOL`` are checked
    #: as they are. 0 = never roll out (the iterate is checked within
    #: ``feasibility_gap_gate``).
    rollout_gap: float = 5e-2
    #: The stop test first closes the iterate's gaps (`gap_closure`: two Gauss-Newton
    #: steps, joints and contact forces pulled inside their limits and cones) once CSQP's
    #: largest gap is below this (the same ‖·‖∞ measure) and checks the closed plan;
    #: 0 = never. On hole_step_over
    #: from (0.0452, -0.0324) of the cwbp-g1-v10 row, pass-2 iterates with gaps 0.15-0.46
    #: closed to 1e-9 (states moved by at most 0.14), and one with gaps 0.15 passed the
    #: check at 205 s where the plan as shipped took 636 s of Stage 3 (its polish 240
    #: iterations); a closure and its check cost 1.0-2.3 s here, against ~5 s for the
    #: 5 CSQP iterations between tests.
    closure_gap: float = 0.5
    #: Wall-clock cap [s] of one CSQP solve call (a pass, or one pass-2 round): a safety
    #: net for runaway passes (a pass 2 of hole_step_on took 10 min with the merit line
    #: search); normal passes take 20-130 s here. It makes a capped plan depend on the
    #: machine's speed; plans that finish under it do not.
    max_solve_time: float = 240.0
    #: A chunked run (the polish) ends after this many solve calls in a row that accepted
    #: no step (`csqp.run_csqp`; 0 = until ``max_solve_time``). Each such call costs about
    #: an iteration (2.4-2.9 s here, mostly its QP). Re-polishing `cwbp-g1-v8`'s 13
    #: polishable failures from their stored ends without a limit
    #: (`benchmarks/bench_polish.py`), 6 polishes spent 71-241 s of their 240 s in such
    #: calls; 3 accepted nothing in 81-86 calls, and one of them (obstructed_left_step
    #: 6e5614d4) got one step at its 85th call in one run and none in 81 in another: what
    #: spinning finds depends on how many calls fit under the cap. Runs of up to 4 idle
    #: calls were followed by steps (obstructed_right_step e4b0710d); with 5, the same
    #: verdicts as without a limit on 5 of those 6 jobs (not 6e5614d4), in 17-235 s instead
    #: of 249-493 s. With 500 ADMM iterations a QP, 6e5614d4 and 7eb604f1 still took none.
    max_idle_calls: int = 5
    early_stop_gap: float = 1e-3
    early_stop_cost_rtol: float = 1e-3
    #: Polish (`polish.polish_stage3`): a plan that fails the independent check by a
    #: little (worst violation at most ``polish_below`` times its tolerance,
    #: `polish.violation`) gets up to ``polish_iters`` more CSQP iterations from where
    #: it ended, under the merit line search with tighter QPs (``polish_max_qp_iters``,
    #: ``polish_eps_abs``); the collision pairs near its own trajectory are hard, each no
    #: closer than it is and no deeper than the accepted penetration less the margin.
    #: hole_step_on from (0.031, 0.041) ended pass 2 with defect 1.75e-3 and a joint
    #: 1.87e-3 rad past its limit; polished: feasible in 20 iterations (58 s). With the
    #: pairs hard at their margins, or with merit weights 100 or 1000 on gaps and
    #: constraints (mim-solvers: 10), the first step was already rejected.
    #: A plan whose largest penetration is within ``polish_gate_penetration`` [m] is
    #: polished too, however large its gaps: hole_step_on from (-0.046, -0.048) ended
    #: pass 2 (filter line search, from a pass 1 stalled at gaps 56) collision-free with
    #: gaps 17 and defect 0.97; polished (60 iterations, 118 s): feasible. Unpolished,
    #: it ended 10 cm deep (919 s in all). The polish stops early (`early_stop_gap` /
    #: `early_stop_cost_rtol`); 100 iterations because hole_step_on from (0.036, -0.047)
    #: went from gaps 9.9 to defect 3.6e-2 in 60 and 1.5e-3 in 88 (the 240 s cap).
    #: `polish.polish_plan` runs another polish, up to ``polish_rounds`` in all, while the
    #: last one helped and the plan is still worth one, or ran into pairs. Three: the
    #: tilted stairs 08f47726, stored by `cwbp-g1-v8` after two polishes with defect
    #: 3.0e-3, was feasible after one more (30 iterations, 221-231 s).
    #: ``polish_gate_penetration`` [m] is twice the accepted penetration (the polish holds
    #: each pair to the accepted one): with the gate at the accepted penetration, the
    #: tilted stairs from (0.023, -0.013) ended its collision pass 4.0 cm deep with gaps
    #: 29 unpolished; polished from there: feasible. ``polish_penetration`` [m]: a polish
    #: that ends deeper than this (and than its start) is retried with the pairs it ran
    #: into.
    polish_iters: int = 100
    polish_rounds: int = 3
    polish_early_stop_every: int = 10
    polish_below: float = 10.0
    polish_penetration: float = PENETRATION_TOL
    polish_gate_penetration: float = 2.0 * PENETRATION_TOL
    polish_max_qp_iters: int = 100
    polish_eps_abs: float = 1e-4
    #: ADMM iterations per QP: the QP dominates an SQP iteration (~10 ms per 100 QP
    #: iterations per 100 knots); 50 with eps_abs 1e-3 keeps the SQP steps useful.
    max_qp_iters: int = 50
    #: ADMM iterations between updates of the QP's penalty rho; each update refactorises
    #: the Riccati recursion (a full backward pass, 19 % of an iteration's time).
    rho_update_interval: int = 25
    #: The ADMM penalty rho is rescaled (OSQP's rule, from the primal and dual residuals)
    #: only when the estimate differs from it by more than this factor. mim-solvers' 5
    #: ships; at 1 (rescale at every update), with ``release_exempt``, pass 2 of
    #: hole_step_on from (0.026, -0.030) (`benchmarks/bench_pass2.py`'s plan) closed its
    #: gaps faster (1.3e-2 by iteration 10 against 1.1), but its primal
    #: residual fell as its dual one rose (7 against 0.02) and it ended on the same
    #: dynamics defect (3.9e-3 against 3.7e-3 after 40 iterations) with a cone and a
    #: joint limit violated.
    adaptive_rho_tolerance: int = 5
    #: Start each QP's ADMM from the equality-constrained QP's solution (one more
    #: unconstrained backward pass per SQP iteration, 6.5 %), else from the last QP's
    #: duals. With ``limit_rows="joints"``, interval 50 and no such guess an iteration
    #: costs 0.70-0.72x the shipped one (`benchmarks/bench_csqp_iteration.py`); the shipped
    #: values stay until a Table I run judges the plans they give (each change of the
    #: QP changes the iterates, and so the plan).
    equality_qp_initial_guess: bool = True
    eps_abs: float = 1e-3
    eps_rel: float = 0.0
    #: CSQP's proximal regularisation of each step (mim-solvers' ``reginit``, added to the
    #: Riccati recursion's Vxx and Quu diagonals; cost units per squared tangent or
    #: torque unit). None: mim-solvers' reg_min, 1e-9. At 1e-2 in pass 1 alone, pass 1
    #: ended with its largest gap 8-480x lower on 4 of 5 cwbp-g1-v5 plans and 4x higher
    #: on the fifth (hole_step_on from (0.026, -0.030): the check's defect 2.4e-3 against
    #: 1.0, `bench_pass1.py`), but neither full plan it was tried on became feasible:
    #: pass 2 undid it (without ``release_exempt``).
    csqp_reg: float | None = None
    #: The same in pass 2 and the polish (`csqp.pass2_config`).
    csqp_reg_pass2: float | None = None
    #: How pass 1 controls its CSQP steps (``step_control_pass2``: pass 2 and the
    #: polish). "mim": mim-solvers' own loop, with
    #: ``line_search`` and ``csqp_reg`` (the polish on the merit). Its filter accepts a
    #: step that lowers any one of cost, gaps or constraint violation, and its
    #: regularisation never rises (mim-solvers 0.3.0 reads a step length its line search
    #: never sets): from a pass-1 plan with gaps 1e-4 and 14.6 (l1) of constraint
    #: violation, pass 2's first full step cut the violation to 11.4 and raised the gaps
    #: to 858 (hole_step_on from (0.026, -0.030), `benchmarks/bench_pass2.py`).
    #: "levenberg-marquardt": one CSQP iteration per call under the l1 merit (``lm_mu``),
    #: the proximal regularisation (``reginit``) divided by ``lm_reg_factor`` after a
    #: full step and multiplied by it after a step of 1/4 or less (or none), from
    #: ``lm_reg_init``: a trust region on the SQP step, whose linearised contact dynamics
    #: hold for small steps only. Off in both: in pass 2 with ``release_exempt``,
    #: ``pass1_collisions`` and ``csqp_reg`` 1e-2, 4 of 14 cwbp-g1-v5 jobs were feasible
    #: (v5: 3), in 172-606 s of Stage 3 (v5: 397-753 s), but four failures left a
    #: held contact 1.6-6.3 cm off its surface (docs/benchmark/stage3_speed.md). In
    #: both passes (without ``pass1_collisions``), hole_step_on's pass 1 from
    #: (0.026, -0.030) ended at gaps 0.26 (l1) against the shipped loop's 210, but that
    #: plan and obstructed_right_step's from (-0.024, -0.046) ended 10 and 14 cm deep.
    step_control: Literal["mim", "levenberg-marquardt"] = "mim"
    step_control_pass2: Literal["mim", "levenberg-marquardt"] = "mim"
    #: The merit's weight on the gaps' and the constraint violation's l1 norms (cost
    #: units per unit of either; mim-solvers' default is 10). At 1e3 a step that trades
    #: feasibility for cost is refused: the costs here are 1e2-1e4, a gap of 1e-2 at
    #: one knot is not worth one unit of tracking. 1e4 left obstructed_right_step from
    #: (-0.027, 0.013) with the same landing foot 5.6 cm off its surface (6.3 at 1e3).
    lm_mu: float = 1e3
    #: Regularisation of the first step [cost per squared tangent or torque unit], and
    #: its bounds. The schedule sizes it within a few calls: from a pass-1 plan 12 cm
    #: deep (hole_step_on), 1e-2 gave steps of 1/32, 1/8 and 1/4, then 1/2 at 10.
    lm_reg_init: float = 1e-2
    lm_reg_min: float = 1e-9
    lm_reg_max: float = 1e6
    lm_reg_factor: float = 10.0
