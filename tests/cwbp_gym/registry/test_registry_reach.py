"""Every sequence's targets are within the G1's reach: a coarse whole-body IK check.

Method: for each phase, the end-of-phase targets (contacts held, goals reached, held frames
where they were) are solved together by Levenberg-Marquardt on the MuJoCo model (free
base + 27 joints within their limits, the testbed's overrides applied), warm-started from
the previous phase's solution (the first from the standing posture at the nominal start),
with seeded restarts. Feet must sit flat on their surface (full orientation). Collisions
and balance are ignored: this checks kinematic reach only, as Stage 3's IK seed needs.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cwbp_gym.registry import ContactTarget, load_sequence, load_testbed
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_spec, standing_qpos

EE_TOL = 0.01  # [m] contacts and foot / palm goals
AUX_TOL = 0.04  # [m] knee and torso goals (soft: Stage 1 plans them in free regions)
ANGLE_TOL = 3.0  # [deg] foot orientation on its surface
W_AUX = 0.5  # weight of knee / torso residuals against foot / palm residuals


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _residual(model, data, q, targets, rots):
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    r, jac = [], []
    for site, (p, w) in targets.items():
        sid = model.site(site).id
        jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jp, jr, sid)
        r.append(w * (data.site_xpos[sid] - p))
        jac.append(w * jp)
        if site in rots:
            rc, rd = data.site_xmat[sid].reshape(3, 3), rots[site]
            r.append(0.5 * sum(np.cross(rd[:, i], rc[:, i]) for i in range(3)))
            jac.append(-0.5 * sum(_skew(rd[:, i]) @ _skew(rc[:, i]) for i in range(3)) @ jr)
    return np.concatenate(r), np.vstack(jac)


def _solve(model, targets, rots, q0, lo, hi, iters=200):
    data = mujoco.MjData(model)
    q, lam = q0.copy(), 1e-2
    r, jac = _residual(model, data, q, targets, rots)
    for _ in range(iters):
        h = jac.T @ jac
        dx = -np.linalg.solve(h + lam * (np.eye(model.nv) + np.diag(np.diag(h))), jac.T @ r)
        qn = q.copy()
        mujoco.mj_integratePos(model, qn, dx, 1.0)
        qn[7:] = np.clip(qn[7:], lo, hi)
        rn, jn = _residual(model, data, qn, targets, rots)
        if rn @ rn < r @ r:
            q, r, jac, lam = qn, rn, jn, max(lam / 3.0, 1e-7)
            if np.linalg.norm(dx) < 1e-7:
                break
        else:
            lam *= 4.0
            if lam > 1e6:
                break
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    err = {s: float(np.linalg.norm(p - data.site(s).xpos)) for s, (p, _) in targets.items()}
    ang = {s: _angle(data.site(s).xmat.reshape(3, 3), rd) for s, rd in rots.items()}
    return q, err, ang


def _angle(r1: np.ndarray, r2: np.ndarray) -> float:
    """Angle [deg] between two rotations (3, 3)."""
    return float(np.degrees(np.arccos(np.clip((np.trace(r1.T @ r2) - 1.0) / 2.0, -1.0, 1.0))))


def _flat_rotation(tb, frame, surface, position):
    s = tb.surfaces[surface]
    return ContactTarget(frame=frame, surface=surface, position=position, normal=s.normal,
                         friction=s.friction, yaw=0.0, from_start=False).rotation  # fmt: skip


CASES = [
    (name, style)
    for name in ("hole_step_over", "hole_step_on", "obstructed_left_step", "obstructed_right_step",
                 "tilted_stairs_opposing_hand_foot")
    for style in load_sequence(name).knee_styles
]  # fmt: skip


@pytest.fixture(scope="module")
def model():
    return build_mujoco_spec(floor=False).compile()


@pytest.mark.parametrize(("name", "style"), CASES)
def test_targets_within_reach(model, name, style):
    seq = load_sequence(name, knee_style=style)
    tb = load_testbed(seq.testbed)
    lo, hi = model.jnt_range[1:, 0].copy(), model.jnt_range[1:, 1].copy()
    for joint, (a, b) in tb.joint_limits.items():
        lo[model.joint(joint).id - 1], hi[model.joint(joint).id - 1] = a, b
    q = standing_qpos(model, base_xy=tb.start.base_xy, ground_z=tb.start.ground_z)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    where = {f: data.site(f).xpos.copy() for f in g1.PLANNING_FRAMES}
    rng = np.random.default_rng(0)
    for phase in seq.phases:
        targets = {c.frame: (c.position, 1.0) for c in phase.contacts}
        rots = {c.frame: c.rotation for c in phase.contacts if c.frame in g1.FOOT_FRAMES}
        for g in phase.goals:
            ee = g.frame in g1.FOOT_FRAMES or g.frame in g1.PALM_FRAMES
            targets[g.frame] = (g.position, 1.0 if ee else W_AUX)
            if g.surface is not None and g.frame in g1.FOOT_FRAMES:
                rots[g.frame] = _flat_rotation(tb, g.frame, g.surface, g.position)
        targets.update({h: (where[h], W_AUX) for h in phase.hold})
        hard = {f: t for f, t in targets.items() if t[1] == 1.0}
        best = None
        for k in range(4):
            qi = q.copy()
            if k:
                qi[7:] = np.clip(qi[7:] + rng.normal(0.0, 0.3, len(lo)), lo, hi)
                qi[:3] += rng.normal(0.0, 0.05, 3)
            qs, err, ang = _solve(
                model, targets, rots, _solve(model, hard, rots, qi, lo, hi)[0], lo, hi
            )
            ee_err = max(e for f, e in err.items() if targets[f][1] == 1.0)
            aux_err = max([e for f, e in err.items() if targets[f][1] != 1.0] + [0.0])
            score = ee_err + aux_err / 4.0
            if best is None or score < best[0]:
                best = (score, qs, ee_err, aux_err, max(ang.values()), err)
            if ee_err < 2e-3 and aux_err < 1e-2:  # good enough: skip the restarts
                break
        _, q, ee_err, aux_err, angle, err = best
        detail = f"{name}/{style} phase {phase.index} {phase.name}: {err}"
        assert ee_err <= EE_TOL and aux_err <= AUX_TOL and angle <= ANGLE_TOL, detail
        where.update({f: t[0] for f, t in targets.items()})
