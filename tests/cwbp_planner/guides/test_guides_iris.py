"""IRIS free regions (`cwbp_planner.guides.iris`): they contain their seeds, keep every
padded obstacle out, overlap along the planned region chain and are cached; a testbed
written with obstacles only plans; drake shares a process with the optimisation stack."""

from __future__ import annotations

import itertools
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pydrake")

from cwbp_gym.errors import CwbpError
from cwbp_gym.registry import (
    ENV_VAR,
    FRAME_GROUPS,
    list_sequences,
    load_sequence,
    load_testbed,
    registry_dir,
)
from cwbp_planner.guides import iris
from cwbp_planner.guides.regions import FRAME_PADDING, chebyshev_centre
from cwbp_planner.guides.solve import GuideConfig, check_guide, plan_guide
from cwbp_planner.guides.stage1 import FRAMES, REGIONS_ENV

SAMPLES = 400  # points sampled in each region (rejection from its bounding box)
STACK_GUARD = Path(__file__).parents[1] / "test_optimisation_stack.py"


def _surfaces(sequence) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {f: set() for f in FRAMES}
    for p in sequence.phases:
        for c in p.contacts:
            out[c.frame].add(c.surface)
        for g in p.goals:
            if g.surface:
                out[g.frame].add(g.surface)
    return {f: sorted(s) for f, s in out.items()}


def _regions(name: str):
    seq = load_sequence(name)
    tb = load_testbed(seq.testbed)
    surfaces = _surfaces(seq)
    return tb, seq, surfaces, iris.computed_regions(tb, seq, tb.start.base_xy, FRAMES, surfaces)


def _inside_samples(A: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Points (n, 3) [m] of ``A x ≤ b`` drawn uniformly from its bounding box."""
    from cwbp_gym.registry.geometry import boxed_vertices

    verts, bounded = boxed_vertices(A, b)
    assert bounded
    x = rng.uniform(verts.min(0), verts.max(0), size=(20 * SAMPLES, 3))
    x = x[np.all(x @ A.T <= b, axis=1)]
    assert len(x) >= 50, "region too thin to sample"
    return x[:SAMPLES]


def _padded_obstacles(tb, group: str, surfaces: list[str]):
    """Each obstacle moved out by the group's padding, except faces carrying a surface of
    ``surfaces`` (written here from the testbed, independently of `iris.group_space`)."""
    r = FRAME_PADDING[FRAME_GROUPS[group][0]]
    out = []
    for o in tb.obstacles:
        pad = np.full(len(o.b), r)
        for s in (tb.surfaces[n] for n in surfaces):
            if s.obstacle == o.name:
                pad[np.linalg.norm(o.A - s.normal, axis=1) < 1e-6] = 0.0
        out.append((o.name, o.A, o.b + pad))
    return out


@pytest.mark.parametrize("name", list_sequences())
def test_regions_contain_their_seeds_and_keep_padded_obstacles_out(name: str) -> None:
    tb, _, surfaces, computed = _regions(name)
    rng = np.random.default_rng(0)
    lo, hi = (np.asarray(v, float) for v in tb.domain)
    for group, (space, regions) in computed.items():
        members = [s for f in FRAME_GROUPS[group] for s in surfaces[f]]
        obstacles = _padded_obstacles(tb, group, members)
        floor_contact = any(tb.surfaces[s].obstacle == "floor" for s in members)
        assert 1 <= len(regions) <= iris.MAX_REGIONS, group
        for k, reg in enumerate(regions):
            assert np.all(reg.A @ reg.seed <= reg.b + 1e-9), (group, k, "seed")
            x = _inside_samples(reg.A, reg.b, rng)
            for oname, A, b in obstacles:
                assert np.all((x @ A.T - b).max(axis=1) > -1e-9), (group, k, oname)
            r = space.radius
            assert np.all(x[:, :2] >= lo[:2] + r - 1e-9), (group, k, "domain")
            assert np.all(x <= hi - r + 1e-9), (group, k, "domain")
            ground = max(lo[2], 0.0) + (0.0 if floor_contact else r)
            assert np.all(x[:, 2] >= ground - 1e-9), (group, k, "ground")


def test_regions_overlap_along_the_planned_chain() -> None:
    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    xy = tuple(tb.start.base_xy)
    guide = plan_guide(tb, seq, xy, GuideConfig(regions="computed"))
    report = check_guide(tb, seq, xy, guide, regions="computed")
    assert report.region < 1e-6 and report.reach < 1e-6 and report.contact < 1e-6
    polys = iris.computed_polytopes(tb, seq, xy, FRAMES, _surfaces(seq))
    crossings = 0
    for f, names in guide.regions.items():
        by_name = {p.name: p for p in polys[f]}
        assert set(names) - {""} <= set(by_name), f
        for a, b in itertools.pairwise(names):
            if a and b and a != b:
                A = np.vstack([by_name[a].A, by_name[b].A])
                c = chebyshev_centre(A, np.concatenate([by_name[a].b, by_name[b].b]))
                assert c is not None and c[1] > iris.OVERLAP_RADIUS, (f, a, b)
                crossings += 1
    assert crossings >= 2  # at least the feet go from the front region to the back one


def test_regions_are_cached_in_process_and_on_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tb = load_testbed("Hole")
    space = iris.group_space(tb, "torso", [])
    seed = np.array([-0.5, 0.0, 0.9])
    monkeypatch.setenv(iris.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(iris, "_REGIONS", {})
    A, b = iris.iris_region(space, seed)
    assert len(list(tmp_path.glob("iris-*.npz"))) == 1
    monkeypatch.setattr(iris, "_REGIONS", {})  # a new process: the disk copy is read
    calls = len(iris.TIMINGS[""].seconds)
    A2, b2 = iris.iris_region(space, seed)
    assert np.array_equal(A, A2) and np.array_equal(b, b2)
    assert len(iris.TIMINGS[""].seconds) == calls  # no IRIS call
    iris.iris_region(space, seed)
    assert len(iris.TIMINGS[""].seconds) == calls  # from the in-process cache
    # Another padding is another key (the key holds the definition hash and the radius).
    assert iris.group_space(tb, "hands", []).key != space.key


@pytest.fixture
def narrow_registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The shipped registry plus the obstacles-only example ``registry/examples``."""
    root = tmp_path / "registry"
    shutil.copytree(registry_dir(), root)
    examples = root / "examples"
    shutil.copy(examples / "NarrowDoor.toml", root / "testbeds")
    shutil.copy(examples / "narrow_door_step_over.toml", root / "sequences")
    monkeypatch.setenv(ENV_VAR, str(root))
    return root


def test_a_testbed_without_regions_loads_and_plans(narrow_registry: Path) -> None:
    tb = load_testbed("NarrowDoor")
    seq = load_sequence("narrow_door_step_over")
    assert tb.regions == ()
    xy = tuple(tb.start.base_xy)
    guide = plan_guide(tb, seq, xy, GuideConfig(regions="auto"))
    assert all(n.startswith("iris_") for names in guide.regions.values() for n in names if n)
    report = check_guide(tb, seq, xy, guide, regions="auto")
    assert report.region < 1e-6 and report.reach < 1e-6 and report.contact < 1e-6
    with pytest.raises(CwbpError, match=r"NarrowDoor.toml: \[regions\] no hand-written region"):
        plan_guide(tb, seq, xy, GuideConfig(regions="registry"))


def test_region_source_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(CwbpError, match=r"unknown region source 'iris'; valid: \('auto'"):
        GuideConfig(regions="iris")  # type: ignore[arg-type]
    monkeypatch.setenv(REGIONS_ENV, "computed")
    assert GuideConfig().regions == "computed"
    monkeypatch.setenv(REGIONS_ENV, "hand")
    with pytest.raises(CwbpError, match=r"\$CWBP_REGIONS='hand' is not a region source"):
        GuideConfig()


_STACK_CHECK = """
import importlib, importlib.util, sys
for name in sys.argv[1].split(","):
    importlib.import_module(name)
import numpy as np
import casadi as ca
import coal
from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions

spec = importlib.util.spec_from_file_location("stack_guard", sys.argv[2])
guard = importlib.util.module_from_spec(spec)
spec.loader.exec_module(guard)
guard._csqp_solves_multi_knot_contact_problem_with_wrench_cones()
res = coal.DistanceResult()
d = coal.distance(coal.Sphere(0.1), coal.Transform3s(), coal.Sphere(0.1),
                  coal.Transform3s(np.eye(3), np.array([1.0, 0.0, 0.0])),
                  coal.DistanceRequest(True), res)
assert abs(d - 0.8) < 1e-9, d
x = ca.SX.sym("x")
s = ca.nlpsol("s", "ipopt", {"x": x, "f": (x - 2) ** 2}, {"print_time": 0, "ipopt.print_level": 0})
assert abs(float(s(x0=0)["x"]) - 2) < 1e-6
box = HPolyhedron.MakeBox([-1.0] * 3, [1.0] * 3)
r = Iris([HPolyhedron.MakeBox([0.4, -1, -1], [0.6, 1, 1])], np.zeros(3), box, IrisOptions())
assert r.PointInSet(np.zeros(3)) and not r.PointInSet(np.array([0.5, 0.0, 0.0]))
"""


@pytest.mark.parametrize(
    "order",
    [
        "pydrake.geometry.optimization,pinocchio,crocoddyl,mim_solvers,coal,casadi",
        pytest.param(
            "pinocchio,crocoddyl,mim_solvers,coal,casadi,pydrake.geometry.optimization",
            marks=pytest.mark.slow,  # the same CSQP solve again: CI runs the riskier order
        ),
    ],
    ids=["drake-first", "drake-last"],
)
def test_drake_coexists_with_the_optimisation_stack(order: str) -> None:
    """In a fresh process (as the stack guard): drake imported before or after pin,
    crocoddyl, mim-solvers, coal and casadi, and each of them then works, the CSQP
    wrench-cone problem of the stack guard included. Drake first is the riskier order (its
    bundled libraries resolve first). (mim_solvers after pinocchio: REFERENCE.md's
    libboost_atomic pitfall.)"""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_STACK_CHECK), order, str(STACK_GUARD)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_roadmap_path_goes_around_an_obstacle() -> None:
    from cwbp_planner.guides.roadmap import build_roadmap, segments_free

    wall = (np.vstack([np.eye(3), -np.eye(3)]), np.array([0.55, 1.0, 0.6, -0.45, 1.0, 0.0]))
    p, q = np.array([[0.0, 0.0, 0.3]]), np.array([[1.0, 0.0, 0.3]])
    assert not segments_free(p, q, [wall])[0]  # straight through the wall
    up = np.array([0.0, 0.0, 0.5])
    assert segments_free(p + up, q + up, [wall])[0]  # above it
    lo, hi = np.zeros(3), np.ones(3)

    def free(x: np.ndarray) -> np.ndarray:
        return (x @ wall[0].T - wall[1]).max(axis=1) > 0

    path = build_roadmap(lo, hi, [wall], free).path(p[0], q[0])
    assert path is not None and np.allclose(path[[0, -1]], [p[0], q[0]])
    assert segments_free(path[:-1], path[1:], [wall]).all()
    assert path[:, 2].max() > 0.6  # over the wall's top z = 0.6


def test_auto_takes_hand_written_regions_where_given_and_computes_the_rest() -> None:
    import dataclasses

    from cwbp_planner.guides.regions import guide_polytopes

    seq = load_sequence("hole_step_over")
    tb = load_testbed(seq.testbed)
    torso_only = dataclasses.replace(
        tb, regions=tuple(dataclasses.replace(r, groups=("torso",)) for r in tb.regions)
    )
    xy = tuple(tb.start.base_xy)
    polys = guide_polytopes(torso_only, seq, xy, FRAMES, _surfaces(seq), "auto")
    assert [p.name for p in polys["torso"]] == ["before", "door", "after"]
    assert all(p.name.startswith("iris_feet_") for p in polys["left_foot"])
    assert all(p.name.startswith("iris_hands_") for p in polys["right_palm"])
    computed = guide_polytopes(tb, seq, xy, FRAMES, _surfaces(seq), "computed")
    assert all(p.name.startswith("iris_torso_") for p in computed["torso"])
