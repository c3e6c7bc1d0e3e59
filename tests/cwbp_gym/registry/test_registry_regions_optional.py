"""Free regions are optional in a testbed file: without them it loads (the planner computes
them, `cwbp_planner.guides.iris`), and the obstacles-only example of ``registry/examples``
loads with its sequence. The registry itself stays free of drake."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

from cwbp_gym.registry import check_registry, load_sequence, load_testbed, registry_dir


def test_testbed_without_regions_loads(tmp_path: Path) -> None:
    root = tmp_path / "registry"
    shutil.copytree(registry_dir(), root)
    path = root / "testbeds" / "Hole.toml"
    kept, skipping = [], False
    for line in path.read_text().splitlines():
        if re.match(r"\[[A-Za-z]", line):  # a table header
            skipping = line.startswith("[regions.")
        if not skipping:
            kept.append(line)
    text = "\n".join(kept)
    assert "[regions." not in text and "[confinement]" in text
    path.write_text(text)
    tb = load_testbed("Hole", root)
    assert tb.regions == () and tb.regions_for("torso") == ()
    assert load_sequence("hole_step_over", registry=root).testbed == "Hole"
    assert not check_registry(root).broken


def test_obstacles_only_example_loads(tmp_path: Path) -> None:
    root = tmp_path / "registry"
    shutil.copytree(registry_dir(), root)
    shutil.copy(root / "examples" / "NarrowDoor.toml", root / "testbeds")
    shutil.copy(root / "examples" / "narrow_door_step_over.toml", root / "sequences")
    tb = load_testbed("NarrowDoor", root)
    assert tb.regions == () and {o.name for o in tb.obstacles} == {
        "sill",
        "wall_left",
        "wall_right",
        "header",
    }
    assert load_sequence("narrow_door_step_over", registry=root).testbed == "NarrowDoor"
    check = check_registry(root)
    assert not check.broken and not check.warnings


def test_the_registry_does_not_import_drake() -> None:
    code = (
        "import sys; from cwbp_gym.registry import load_testbed; load_testbed('Hole'); "
        "assert 'pydrake' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
