"""`validate` rechecks the friction cones with μ from the registry's contact sequence."""

from __future__ import annotations

import dataclasses

import numpy as np

from cwbp_gym.dataset import load_dataset
from cwbp_planner.build.tools import recompute


def test_cones_are_recomputed_from_the_registry_and_catch_a_sliding_foot():
    ds = load_dataset("cwbp-g1-v2", feasible=True)
    plan = ds.plans[0]
    stored = plan.feasibility.friction_cone_violation
    got = recompute(plan, ds.meta)["friction_cone_violation"]
    assert abs(got - stored) <= max(1e-6, 1e-3 * abs(stored))
    # A tangential force of twice the normal force on the left foot: outside any cone
    # of μ < 2 by about (2 - μ) f_n.
    forces = {k: v.copy() for k, v in plan.contact_forces.items()}
    k = int(np.flatnonzero(forces["left_foot"][:, 2] > 50.0)[0])
    forces["left_foot"][k, 0] = 2.0 * forces["left_foot"][k, 2]
    sliding = dataclasses.replace(plan, contact_forces=forces)
    assert recompute(sliding, ds.meta)["friction_cone_violation"] > 0.5 * forces["left_foot"][k, 2]


def test_a_plan_of_another_sequence_definition_is_not_rechecked():
    ds = load_dataset("cwbp-g1-v2", feasible=True)
    plan = ds.plans[0]
    spec = plan.job_spec.replace(plan.job_spec.split('"sequence_hash":"')[1][:8], "00000000")
    other = dataclasses.replace(plan, job_spec=spec)
    assert "friction_cone_violation" not in recompute(other, ds.meta)
