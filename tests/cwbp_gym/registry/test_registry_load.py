"""Every registry file loads; listing, hashing, location and the facts of paper Table I."""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
import pytest

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry import (
    ENV_VAR,
    definition_hash,
    definition_path,
    list_sequences,
    list_testbeds,
    load_sequence,
    load_testbed,
    registry_dir,
)
from cwbp_gym.robot import g1
from cwbp_gym.robot.mujoco_model import build_mujoco_spec, standing_qpos

#: Paper Table I: sequences per testbed and their durations [s]; every phase 3 s (§V).
TABLE_I = {
    "hole_step_over": ("Hole", 12.0),
    "hole_step_on": ("Hole", 15.0),
    "obstructed_left_step": ("ObstructedHole", 15.0),
    "obstructed_right_step": ("ObstructedHole", 15.0),
    "tilted_stairs_opposing_hand_foot": ("TiltedStairs", 18.0),
}


def test_lists_match_the_paper():
    assert list_testbeds() == ["Hole", "ObstructedHole", "TiltedStairs"]
    assert list_sequences() == sorted(TABLE_I)
    assert list_sequences("Hole") == ["hole_step_on", "hole_step_over"]
    assert list_sequences("TiltedStairs") == ["tilted_stairs_opposing_hand_foot"]


@pytest.mark.parametrize("name", ["Hole", "ObstructedHole", "TiltedStairs"])
def test_every_testbed_loads(name):
    tb = load_testbed(name)
    assert tb.name == name and tb.obstacles and tb.surfaces and tb.regions
    assert tb.definition_hash == hashlib.sha256(tb.path.read_bytes()).hexdigest()
    assert tb.spawn.contains(tb.start.base_xy)
    for region in tb.regions:
        assert set(region.frames()) <= set(g1.PLANNING_FRAMES)


@pytest.mark.parametrize("name", sorted(TABLE_I))
def test_every_sequence_loads_with_every_knee_style(name):
    seq = load_sequence(name)
    testbed, duration = TABLE_I[name]
    assert seq.testbed == testbed and seq.duration == duration
    assert [p.duration for p in seq.phases] == [3.0] * int(duration / 3.0)
    assert [p.t_start for p in seq.phases] == [3.0 * i for i in range(len(seq.phases))]
    for style in seq.knee_styles:
        styled = load_sequence(name, knee_style=style)
        knee_goals = [g for p in styled.phases for g in p.goals if g.from_knee_style]
        assert knee_goals and styled.knee_style == style
        for p in styled.phases:
            assert len({*p.fixed, *(g.frame for g in p.goals)}) == len(p.fixed) + len(p.goals)


@pytest.mark.parametrize("name", sorted(TABLE_I))
def test_contact_targets_lie_on_their_surfaces(name):
    seq = load_sequence(name)
    tb = load_testbed(seq.testbed)
    for phase in seq.phases:
        for c in phase.contacts:
            surface = tb.surfaces[c.surface]
            assert surface.distance(c.position) <= 1e-3, (phase.name, c.frame)
            assert np.allclose(c.normal, surface.normal) and c.friction == surface.friction
            r = c.rotation
            assert np.allclose(r.T @ r, np.eye(3)) and np.allclose(r[:, 2], c.normal)
        for g in phase.goals:
            if g.surface is not None:
                assert tb.surfaces[g.surface].distance(g.position) <= 1e-3


@pytest.mark.parametrize("name", sorted(TABLE_I))
def test_start_contacts_are_the_standing_robots_feet(name):
    """Phase 1's foot contacts are where the standing G1 at the nominal start puts them."""
    seq = load_sequence(name)
    tb = load_testbed(seq.testbed)
    model = build_mujoco_spec(floor=False).compile()
    data = mujoco.MjData(model)
    data.qpos[:] = standing_qpos(model, base_xy=tb.start.base_xy, ground_z=tb.start.ground_z)
    mujoco.mj_kinematics(model, data)
    first = seq.phases[0]
    for foot in g1.FOOT_FRAMES:
        contact = first.contact(foot)
        assert contact is not None and contact.from_start
        assert np.linalg.norm(contact.position - data.site(foot).xpos) < 5e-3


@pytest.mark.parametrize("name", sorted(TABLE_I))
def test_every_target_lies_in_a_free_region_of_its_frame(name):
    """Stage 1 can place each frame's targets: each lies in a region its group may use, and
    each frame's regions overlap into one connected set."""
    seq = load_sequence(name)
    tb = load_testbed(seq.testbed)
    for frame in g1.PLANNING_FRAMES:
        regions = tb.regions_for(frame)
        assert regions, frame
        reached, todo = {regions[0].name}, [regions[0]]
        while todo:
            r = todo.pop()
            for other in regions:
                if other.name not in reached and _overlap(r, other):
                    reached.add(other.name)
                    todo.append(other)
        assert reached == {r.name for r in regions}, (frame, reached)
    for style in seq.knee_styles:
        for phase in seq.with_knee_style(style).phases:
            points = [(c.frame, c.position) for c in phase.contacts]
            points += [(g.frame, g.position) for g in phase.goals]
            for frame, p in points:
                assert any(r.contains(p, tol=1e-6) for r in tb.regions_for(frame)), (
                    style, phase.name, frame, p,
                )  # fmt: skip


def _overlap(a, b) -> bool:
    from cwbp_gym.registry.geometry import interiors_intersect

    return interiors_intersect(a.A, a.b, b.A, b.b, depth=1e-3)


def test_definition_hash_is_the_file_digest(registry_copy, mutate):
    original = definition_hash("testbed", "Hole", registry_copy)
    assert original == load_testbed("Hole", registry_copy).definition_hash
    assert (
        definition_hash("sequence", "hole_step_over")
        == load_sequence("hole_step_over").definition_hash
    )
    mutate("testbeds/Hole.toml", 'description = "', 'description = "Edited: ')
    assert definition_hash("testbed", "Hole", registry_copy) != original


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(RegistryError, match=r"unknown testbed 'Hol'; valid: \['Hole', 'Obstru"):
        load_testbed("Hol")
    with pytest.raises(
        RegistryError, match=r"unknown sequence 'step_over'; valid: .*hole_step_over"
    ):
        load_sequence("step_over")
    with pytest.raises(RegistryError, match="unknown knee style 'sideways'"):
        load_sequence("hole_step_over", knee_style="sideways")
    with pytest.raises(RegistryError, match="unknown definition kind"):
        definition_path("plan", "Hole")  # type: ignore[arg-type]


def test_registry_location_env_override(registry_copy, mutate, monkeypatch, tmp_path):
    mutate("testbeds/Hole.toml", 'description = "', 'description = "From the copy: ')
    monkeypatch.setenv(ENV_VAR, str(registry_copy))
    assert registry_dir() == registry_copy
    assert load_testbed("Hole").description.startswith("From the copy")
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(RegistryError, match=r"no registry here.*\$CWBP_REGISTRY"):
        list_testbeds()
