"""Each malformed definition raises a `RegistryError` naming the file, the entry and the fault."""

# ruff: noqa: E501  (the cases quote whole TOML lines)

from __future__ import annotations

import re
import warnings

import pytest

from cwbp_gym.errors import RegistryError
from cwbp_gym.registry import RegistryWarning, load_sequence, load_testbed

HOLE, OBST, STAIRS = (
    "testbeds/Hole.toml",
    "testbeds/ObstructedHole.toml",
    "testbeds/TiltedStairs.toml",
)
OVER = "sequences/hole_step_over.toml"

# (file, old text, new text, expected message (regex), what to load)
TESTBED_CASES = {
    "overlapping obstacles": (
        HOLE,
        "size = [0.08, 0.765, 0.40]",
        "size = [0.08, 0.9, 0.40]",
        r"\[obstacles\] obstacles 'sill' and 'wall_left' overlap",
        "Hole",
    ),
    "non-convex prism profile": (
        OBST,
        "profile = [[0.0, 0.40], [0.20, 0.40], [0.10, 0.60]]",
        "profile = [[0.0, 0.40], [0.20, 0.40], [0.10, 0.45], [0.10, 0.60]]",
        r"\[obstacles.obstruction_low.profile\] profile polygon is not convex",
        "ObstructedHole",
    ),
    "non-convex surface polygon": (
        HOLE,
        "vertices = [[0.31, 0.3825, 0.40], [0.39, 0.3825, 0.40], [0.39, 0.3825, 1.40], [0.31, 0.3825, 1.40]]",
        "vertices = [[0.31, 0.3825, 0.40], [0.39, 0.3825, 1.40], [0.39, 0.3825, 0.40], [0.31, 0.3825, 1.40]]",
        r"\[surfaces.jamb_left.vertices\] polygon is not convex",
        "Hole",
    ),
    "surface off its obstacle": (  # the jamb polygon moved 1 cm into the opening
        HOLE,
        "vertices = [[0.31, 0.3825, 0.40], [0.39, 0.3825, 0.40], [0.39, 0.3825, 1.40], [0.31, 0.3825, 1.40]]",
        "vertices = [[0.31, 0.3725, 0.40], [0.39, 0.3725, 0.40], [0.39, 0.3725, 1.40], [0.31, 0.3725, 1.40]]",
        r"\[surfaces.jamb_left\] polygon does not lie on a face of obstacle 'wall_left'",
        "Hole",
    ),
    "tilted surface normal": (
        HOLE,
        "normal = [0.0, -1.0, 0.0]",
        "normal = [0.0, -1.0, 0.1]",
        r"\[surfaces.jamb_left.normal\] normal .* is not perpendicular to the polygon",
        "Hole",
    ),
    "surface on an unknown obstacle": (
        HOLE,
        'obstacle = "sill"',
        'obstacle = "threshold"',
        r"\[surfaces.sill_top.obstacle\] unknown obstacle 'threshold'; valid: \['floor', 'header'"
        r".*\]$",
        "Hole",
    ),
    "face the obstacle lacks": (
        HOLE,
        "face = [0.0, 0.0, 1.0]",
        "face = [1.0, 1.0, 0.0]",
        r"\[surfaces.sill_top.face\] obstacle 'sill' has no face",
        "Hole",
    ),
    "empty region": (
        HOLE,
        "lo = [-1.6, -0.8, 0.0]\nhi = [0.31, 0.8, 2.4]",
        "lo = [0.5, -0.8, 0.0]\nhi = [0.31, 0.8, 2.4]",
        r"\[regions.before\] region is empty",
        "Hole",
    ),
    "region through an obstacle": (
        HOLE,
        "lo = [-1.6, -0.3825, 0.40]",
        "lo = [-1.6, -0.3825, 0.30]",
        r"\[regions.door\] region is not free: it intersects obstacle 'sill'",
        "Hole",
    ),
    "unbounded region": (
        STAIRS,
        "b = [0.50, 1.6, 0.35, 0.0, 2.4, -0.25]",
        "b = [0.50, 1.6, 0.35, 0.0, 2.4, -0.25]\n# (A loses its last row below)",
        None,
        "TiltedStairs",
    ),
    "region halfspace rows that are not 3-vectors": (
        STAIRS,
        "A = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0.7142857, -1]]",
        "A = [[1, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0.7142857, -1]]",
        r"\[regions.over_left_step.A\] must be (finite )?numbers of shape \(None, 3\)",
        "TiltedStairs",
    ),
    "region offsets b not one per halfspace": (
        STAIRS,
        "b = [0.50, 1.6, 0.35, 0.0, 2.4, -0.25]",
        "b = [0.50, 1.6, 0.35, 0.0, 2.4]",
        r"\[regions.over_left_step.b\] must be finite numbers of shape \(6,\)",
        "TiltedStairs",
    ),
    "flat region": (  # lo = hi in z: no volume
        HOLE,
        "lo = [-1.6, -0.3825, 0.40]\nhi = [1.6, 0.3825, 1.40]",
        "lo = [-1.6, -0.3825, 0.40]\nhi = [1.6, 0.3825, 0.40]",
        r"\[regions.door\] region is empty \(or flat\)",
        "Hole",
    ),
    "unknown frame group": (
        HOLE,
        'groups = ["torso", "hands", "knees", "feet"]',
        'groups = ["torso", "elbows"]',
        r"\[regions.before.groups\] unknown frame group\(s\) \['elbows'\]",
        "Hole",
    ),
    "start outside the spawn domain": (
        HOLE,
        "base_xy = [0.0, 0.0]",
        "base_xy = [0.3, 0.0]",
        r"\[spawn\] nominal start \(0.3, 0.0\) lies outside the spawn domain",
        "Hole",
    ),
    "unknown stance joint": (
        HOLE,
        "[confinement.stance]  #",
        "[confinement.stance]\nleft_elbow_pitch_joint = 0.1  #",
        r"\[confinement.stance\] unknown joint 'left_elbow_pitch_joint'",
        "Hole",
    ),
    "misspelt key": (  # reported as itself, with the key it misses
        HOLE,
        "default_friction = 0.8",
        "default_frction = 0.8",
        r"Hole.toml: unknown key\(s\) \['default_frction'\] \(did you mean 'default_friction'\?\)",
        "Hole",
    ),
    "missing key": (
        HOLE,
        "default_friction = 0.8",
        "",
        r"Hole.toml: missing key\(s\) \['default_friction'\]",
        "Hole",
    ),
    "misspelt key in an entry": (
        HOLE,
        "size = [0.08, 0.765, 0.40]",
        "sise = [0.08, 0.765, 0.40]",
        r"\[obstacles.sill\] unknown key\(s\) \['sise'\] \(did you mean 'size'\?\)",
        "Hole",
    ),
    "extra key": (
        HOLE,
        'kind = "box"\npos = [0.35, 0.0, 0.20]',
        'kind = "box"\ncolour = 1\npos = [0.35, 0.0, 0.20]',
        r"\[obstacles.sill\] unknown key\(s\) \['colour'\]",
        "Hole",
    ),
    "not TOML": (HOLE, "[domain]", "[domain", r"Hole.toml: not valid TOML", "Hole"),
    "name differs from file": (
        HOLE,
        'name = "Hole"',
        'name = "Door"',
        r"\[name\] 'Door' differs from the file name 'Hole'",
        "Hole",
    ),
}


@pytest.mark.parametrize("case", sorted(TESTBED_CASES))
def test_malformed_testbed(case, mutate):
    relpath, old, new, message, name = TESTBED_CASES[case]
    root = mutate(relpath, old, new)
    if case == "unbounded region":  # drop the halfspace that bounds the region from below
        path = root / relpath
        path.write_text(path.read_text().replace(
            "[0, 0, 1], [0, 0.7142857, -1]]\nb = [0.50, 1.6, 0.35, 0.0, 2.4, -0.25]",
            "[0, 0, 1]]\nb = [0.50, 1.6, 0.35, 0.0, 2.4]", 1))  # fmt: skip
        message = r"\[regions.over_left_step\] region is unbounded"
    with pytest.raises(RegistryError, match=message) as err:
        load_testbed(name, root)
    assert str(root / relpath) in str(err.value)


SEQUENCE_CASES = {
    "unknown surface": (
        '{ frame = "left_palm", surface = "jamb_left"',
        '{ frame = "left_palm", surface = "jamb_lft"',
        r"\[phases\[0\].goals\[0\].surface\] unknown surface 'jamb_lft' of testbed 'Hole'; valid: \[.*\] "
        r"\(did you mean 'jamb_left'\?\)",
    ),
    "durations do not add up": (
        "duration = 12.0",
        "duration = 13.0",
        r"\[duration\] phase durations add up to 12 s, not the declared 13 s",
    ),
    "unknown frame": (
        '{ frame = "left_palm", surface',
        '{ frame = "left_hand", surface',
        r"\[phases\[0\].goals\[0\].frame\] unknown planning frame 'left_hand'; valid: \[",
    ),
    "unknown testbed": (
        'testbed = "Hole"',
        'testbed = "Hol"',
        r"hole_step_over.toml: \[testbed\] unknown testbed 'Hol'; valid: \['Hole', 'ObstructedHole', "
        r"'TiltedStairs'\] \(did you mean 'Hole'\?\)",
    ),
    "misspelt key": (
        "duration = 12.0",
        "durration = 12.0",
        r"hole_step_over.toml: unknown key\(s\) \['durration'\] \(did you mean 'duration'\?\)",
    ),
    "testbed that does not load": (
        'testbed = "Hole"',
        'testbed = "TiltedStairs"',
        None,
    ),
    "target off its surface": (
        'surface = "jamb_left", position = [0.35, 0.3825, 0.95]',
        'surface = "jamb_left", position = [0.45, 0.3825, 0.95]',
        r"\[phases\[0\].goals\[0\].position\] .* 60.0 mm off surface 'jamb_left'",
    ),
    "contact without a goal": (  # phase 2 moves the torso instead of the right foot
        '{ frame = "right_foot", surface = "floor_after", position = [0.55, -0.119, 0.0] },',
        '{ frame = "torso", surface = "floor_after", position = [0.55, -0.119, 0.0] },',
        r"\[phases\[3\]\] right_foot comes into contact without a goal on 'floor_after' in phase 2",
    ),
    "contact slides while held": (
        'contacts = [\n  { frame = "right_foot", surface = "floor_before", position = [0.039, -0.119, 0.0] },',
        'contacts = [\n  { frame = "right_foot", surface = "floor_before", position = [0.045, -0.119, 0.0] },',
        r"\[phases\[1\]\] right_foot is held in contact but moves from phase 0",
    ),
    "unknown default knee style": (
        'default_knee_style = "upright"',
        'default_knee_style = "kneeling"',
        r"\[default_knee_style\] unknown knee style 'kneeling'; valid: \['outward', 'trailing', 'upright'\]",
    ),
    "no supporting foot": (
        'hold = ["left_knee", "right_knee"]\ncontacts = [\n  { frame = "left_foot", surface = "floor_before", position = [0.039, 0.119, 0.0] },\n'
        '  { frame = "right_foot", surface = "floor_before", position = [0.039, -0.119, 0.0] },\n]',
        'hold = ["left_knee", "right_knee", "left_foot", "right_foot"]\ncontacts = []',
        r"\[phases\[0\]\] no foot in contact",
    ),
    "frame both held and moving": (
        'hold = ["left_knee", "right_knee"]',
        'hold = ["left_knee", "right_knee", "left_palm"]',
        r"\[phases\[0\]\] frame\(s\) \['left_palm'\] listed more than once",
    ),
}


@pytest.mark.parametrize("case", sorted(SEQUENCE_CASES))
def test_malformed_sequence(case, mutate, registry_copy):
    old, new, message = SEQUENCE_CASES[case]
    mutate(OVER, old, new)
    if case == "testbed that does not load":  # a broken testbed: both files are named
        mutate(STAIRS, "default_friction", "default_frction")
        message = (
            r"hole_step_over.toml: \[testbed\] testbed 'TiltedStairs' does not load: .*"
            r"TiltedStairs.toml: unknown key\(s\) \['default_frction'\]"
        )
    with pytest.raises(RegistryError, match=message) as err:
        load_sequence("hole_step_over", registry_copy)
    assert str(err.value).startswith(str(registry_copy / OVER) + ":")


# (file, TOML appended, expected warning (regex)): the file loads, with a warning
WARNING_CASES = {
    "obstacle below the ground": (
        HOLE,
        '[obstacles.pit_edge]\nkind = "box"\npos = [2.0, 0.0, 0.0]\nsize = [0.2, 0.2, 0.2]\n',
        r"Hole.toml: \[obstacles.pit_edge\] reaches z = -0.100 m, below the ground \(z = 0\)",
    ),
    "obstacle floating free": (
        HOLE,
        '[obstacles.lamp]\nkind = "box"\npos = [2.0, 0.0, 2.0]\nsize = [0.1, 0.1, 0.1]\n',
        r"Hole.toml: \[obstacles.lamp\] floats free of any support: its lowest point is at "
        r"z = 1.950 m and it touches neither the ground nor an obstacle standing on it",
    ),
}


@pytest.mark.parametrize("case", sorted(WARNING_CASES))
def test_doubtful_testbed_warns(case, registry_copy):
    relpath, extra, message = WARNING_CASES[case]
    path = registry_copy / relpath
    path.write_text(path.read_text() + "\n" + extra)
    with pytest.warns(RegistryWarning) as record:
        tb = load_testbed(path.stem, registry_copy)
    assert len(record) == 1 and re.search(message, str(record[0].message))
    assert str(record[0].message).startswith(str(path) + ":") and len(tb.obstacles) == 5


def test_testbed_name_must_fit_an_env_id(registry_copy):
    text = (registry_copy / HOLE).read_text().replace('name = "Hole"', 'name = "Door-2"')
    (registry_copy / "testbeds" / "Door-2.toml").write_text(text)
    with pytest.raises(RegistryError, match=r"Door-2.toml: \[name\] 'Door-2' is not a testbed"):
        load_testbed("Door-2", registry_copy)


def test_shipped_testbeds_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", RegistryWarning)
        for name in ("Hole", "ObstructedHole", "TiltedStairs"):
            load_testbed(name)
