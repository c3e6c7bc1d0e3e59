"""C_r = E_ca / A_ca is computed from the geometry and the robot model, and matches §V."""

from __future__ import annotations

import pytest

from cwbp_gym.confinement import GRID, confinement, free_cross_section, silhouette
from cwbp_gym.registry import Station, load_testbed

PAPER = {"Hole": 1.4, "ObstructedHole": 1.5, "TiltedStairs": 2.0}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_confinement_ratio_matches_the_paper(name):
    c = confinement(load_testbed(name))
    assert c.paper_value == PAPER[name]
    assert abs(c.ratio - PAPER[name]) <= 0.15, (name, c.ratio)


def test_neutral_silhouette_matches_the_reference_figures():
    """REFERENCE.md: neutral pose 0.363 m wide, 1.323 m tall, bounding rectangle 0.480 m^2."""
    sil = silhouette({})
    assert sil.width == pytest.approx(0.363, abs=2e-3)
    assert sil.height == pytest.approx(1.323, abs=2e-3)
    assert sil.area == pytest.approx(0.480, abs=3e-3)
    arms_out = silhouette({"left_shoulder_roll_joint": 0.3, "right_shoulder_roll_joint": -0.3})
    assert arms_out.width > sil.width + 0.05 and arms_out.height == pytest.approx(sil.height)


def test_void_cross_sections_match_their_closed_forms():
    h = silhouette({}).height
    tol = 4 * GRID * 2.0  # a grid cell along the window's perimeter
    hole = load_testbed("Hole")
    e_hole = free_cross_section(hole, Station(x=0.35, ground_z=0.0), h)
    assert e_hole == pytest.approx(0.765 * (h - 0.40), abs=tol)  # opening below head height
    obstructed = free_cross_section(
        load_testbed("ObstructedHole"), Station(x=0.35, ground_z=0.0), h
    )
    assert e_hole - obstructed == pytest.approx(0.20 * 0.20 / 2 + 0.20 * 0.15 / 2, abs=tol)
    stairs = free_cross_section(load_testbed("TiltedStairs"), Station(x=0.0, ground_z=0.0), h)
    assert stairs == pytest.approx(0.70 * h, abs=tol)  # the corridor
    assert free_cross_section(hole, Station(x=0.0, ground_z=0.0), h) == pytest.approx(
        1.6 * h, abs=tol
    )


def test_ratio_follows_the_geometry(registry_copy):
    """Not a stored number: moving the left side wall 0.10 m out opens a 0.10 m slot from the
    floor up beside the sill and the header, so E_ca grows by 0.10 H."""
    before = confinement(load_testbed("Hole")).ratio
    path = registry_copy / "testbeds/Hole.toml"
    text = path.read_text()
    for old, new in (
        ("pos = [0.35, 0.64125, 1.2]\nsize = [0.08, 0.5175, 2.4]",
         "pos = [0.35, 0.69125, 1.2]\nsize = [0.08, 0.4175, 2.4]"),  # the wall
        ("0.3825, 0.40], [0.39, 0.3825, 0.40], [0.39, 0.3825, 1.40], [0.31, 0.3825,",
         "0.4825, 0.40], [0.39, 0.4825, 0.40], [0.39, 0.4825, 1.40], [0.31, 0.4825,"),  # jamb
        ("hi = [1.6, 0.3825, 1.40]", "hi = [1.6, 0.4825, 1.40]"),  # door region
    ):  # fmt: skip
        assert old in text
        text = text.replace(old, new, 1)
    path.write_text(text)
    after = confinement(load_testbed("Hole", registry_copy)).ratio
    sil = silhouette({})
    assert after - before == pytest.approx(0.10 * sil.height / sil.area, abs=0.01)
