"""A user's testbed is data: it loads without a paper value, the CLI shows it, and a broken
file fails only what needs it (the others list it as broken)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from cwbp_gym import cli
from cwbp_gym.confinement import confinement
from cwbp_gym.errors import RegistryError
from cwbp_gym.registry import (
    ENV_VAR,
    RegistryWarning,
    check_registry,
    list_sequences,
    load_sequence,
    load_testbed,
)

_spec = importlib.util.spec_from_file_location(
    "user_registry_reg", Path(__file__).with_name("user_registry.py")
)
user = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(user)

SEQ_FILE = f"sequences/{user.SEQUENCE}.toml"
VALID = "['Hole', 'Narrow', 'ObstructedHole', 'TiltedStairs']"


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The user's registry, made the default one (``$CWBP_REGISTRY``)."""
    root = user.make_user_registry(tmp_path / "registry")
    monkeypatch.setenv(ENV_VAR, str(root))
    return root


def _row(out: str, name: str) -> list[str]:
    return next(line for line in out.splitlines() if line.startswith(name + " ")).split()


def test_new_testbed_needs_no_paper_value(root: Path) -> None:
    tb = load_testbed(user.TESTBED)
    assert tb.confinement.paper_value is None and confinement(tb).paper_value is None
    assert load_sequence(user.SEQUENCE).testbed == user.TESTBED
    assert list_sequences(user.TESTBED) == [user.SEQUENCE]
    check = check_registry()
    assert not check.broken and not check.warnings and check.report() == []


def test_cli_tables_show_the_new_testbed(root: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["testbeds"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split()[:3] == ["testbed", "C_r", "reference"]
    assert _row(out, "Narrow")[2] == "-" and _row(out, "Hole")[2] == "1.4"
    assert "narrow_step_over (12 s, 4 phases)" in out and "paper" not in out
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert _row(out, user.ENV_ID)[1:] == ["testbed", "Narrow", "sequences", user.SEQUENCE]
    assert f"G1ConfinedTrack-v0                   testbed=NAME, any of {VALID}" in out


def test_sequence_with_a_misspelt_testbed(root: Path, capsys: pytest.CaptureFixture) -> None:
    path = user.edit(root, SEQ_FILE, 'testbed = "Narrow"', 'testbed = "Narow"')
    fault = f"{path}: [testbed] unknown testbed 'Narow'; valid: {VALID} (did you mean 'Narrow'?)"
    with pytest.raises(RegistryError) as err:
        load_sequence(user.SEQUENCE)
    assert str(err.value) == fault
    with pytest.warns(RegistryWarning, match="Narow") as record:
        assert list_sequences(user.TESTBED) == []
    assert [str(w.message) for w in record] == [f"{fault} (skipped)"]
    assert cli.main(["testbeds"]) == 0
    out = capsys.readouterr().out
    assert f"broken: {fault}" in out.splitlines() and _row(out, "Narrow")[-1] == "-"
    args = ["render-testbed", user.TESTBED, "--out", str(root / "x.png")]
    assert cli.main([*args, "--sequence", user.SEQUENCE]) == 2
    assert fault in capsys.readouterr().err


def test_broken_sequence_file_leaves_the_others_usable(
    root: Path, capsys: pytest.CaptureFixture
) -> None:
    path = user.edit(root, SEQ_FILE, "[knee_styles.upright]", "[knee_styles.upright")
    with pytest.warns(RegistryWarning, match=rf"{path}: not valid TOML .* \(skipped\)"):
        assert list_sequences("Hole") == ["hole_step_on", "hole_step_over"]
    assert load_sequence("hole_step_over").testbed == "Hole"
    check = check_registry()
    assert list(check.broken) == [path] and len(check.sequences) == 5
    assert cli.main(["testbeds"]) == 0
    out = capsys.readouterr().out
    assert _row(out, "Hole")[1] == "1.47" and f"broken: {path}: not valid TOML" in out


def test_broken_testbed_breaks_only_itself_and_its_sequences(
    root: Path, capsys: pytest.CaptureFixture
) -> None:
    tb_path = user.edit(root, "testbeds/Narrow.toml", "default_friction", "default_frction")
    tb_fault = (
        f"{tb_path}: unknown key(s) ['default_frction'] (did you mean 'default_friction'?); "
        "allowed: ["
    )
    with pytest.raises(RegistryError) as err:
        load_sequence(user.SEQUENCE)
    assert str(err.value).startswith(
        f"{root / SEQ_FILE}: [testbed] testbed 'Narrow' does not load: {tb_fault}"
    )
    check = check_registry()
    assert set(check.broken) == {tb_path, root / SEQ_FILE}
    assert sorted(check.testbeds) == ["Hole", "ObstructedHole", "TiltedStairs"]
    assert cli.main(["testbeds"]) == 0
    out = capsys.readouterr().out
    assert _row(out, "Narrow")[1:] == ["-", "-", "-", "-", "broken", "(see", "below)"]
    assert _row(out, "TiltedStairs")[1] == "1.93" and f"broken: {tb_fault}" in out
    assert cli.main(["list"]) == 0
    assert "testbed Narrow          broken (see below)" in capsys.readouterr().out
