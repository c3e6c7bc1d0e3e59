"""Constraint screening (cwbp_planner.guides.nlp) and the ``cwbp-planner guide`` subcommand."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import scipy.sparse as sp

from cwbp_planner.cli import main
from cwbp_planner.guides import nlp
from cwbp_planner.guides.stage1 import GuideConfig
from cwbp_planner.guides.types import KinematicGuide


def _toy(seed: int = 0) -> tuple[nlp.NLP, np.ndarray, np.ndarray]:
    """min |z − target|² in a random polytope of many faces (most of them inactive)."""
    rng = np.random.default_rng(seed)
    n, m = 6, 400
    G = rng.normal(size=(m, n))
    G /= np.linalg.norm(G, axis=1)[:, None]
    h = rng.uniform(0.5, 3.0, m)
    target = rng.normal(size=n) * 3
    z = ca.SX.sym("z", n)
    problem = nlp.NLP(
        z,
        ca.sumsqr(z - target),
        ca.SX(0, 1),
        np.zeros(0),
        np.zeros(0),
        np.full(n, -np.inf),
        [nlp.linear_family("faces", sp.csr_matrix(G), h)],
    )
    return problem, G, h


def test_screened_solve_satisfies_every_row_and_matches_the_full_solve() -> None:
    cfg = GuideConfig()
    problem, G, h = _toy()
    sol = nlp.solve(
        problem,
        np.zeros(6),
        options=cfg.ipopt(),
        warm_options=cfg.ipopt_warm(),
        margin=0.05,
        max_rounds=10,
    )
    assert sol.stats.success
    assert (G @ sol.z - h).max() <= 1e-7
    assert sol.stats.extra["rows_faces"] < 400  # screened: a fraction of the rows imposed
    full, _, _ = _toy()
    ref = nlp.solve(
        full,
        np.zeros(6),
        options=cfg.ipopt(),
        warm_options=cfg.ipopt_warm(),
        margin=1e9,
        max_rounds=1,
    )
    assert ref.stats.extra["rows_faces"] == 400
    assert np.allclose(sol.z, ref.z, atol=1e-5)


def test_guide_cli_writes_guide_and_picture(tmp_path: Path, capsys) -> None:
    out, png = tmp_path / "guide.npz", tmp_path / "guide.png"
    rc = main(
        [
            "guide",
            "--testbed",
            "ObstructedHole",
            "--sequence",
            "left-step",
            "--base-xy",
            "0.02,-0.03",
            "--out",
            str(out),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "stage1: Solve_Succeeded" in text and "stage2: Solve_Succeeded" in text
    guide = KinematicGuide.from_npz(out)
    assert set(guide.stats) == {"stage1", "stage2"} and guide.degree == 7
    assert guide.regions["torso"] and np.isclose(guide.duration, 15.0)
    assert png.stat().st_size > 10_000


def test_guide_cli_rejects_unknown_sequence(capsys) -> None:
    rc = main(["guide", "--testbed", "Hole", "--sequence", "left-step", "--no-stage2"])
    assert rc == 2
    assert "valid:" in capsys.readouterr().err
