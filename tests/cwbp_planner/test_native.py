"""The native libmim-solvers build: how it is built, how an install tells which library it
runs, the check that guards its ABI, and what a failed build or check leaves behind."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cwbp_gym.errors import CwbpError
from cwbp_planner import native


def test_the_build_compiles_the_sdist_against_the_installed_headers():
    cmd = native.pip_build_command("/py", "0.3.0")
    assert cmd[:3] == ["/py", "-m", "pip"]
    for flag in ("--no-build-isolation", "--no-cache-dir", "--no-deps", "--force-reinstall"):
        assert flag in cmd
    assert cmd[cmd.index("--no-binary") + 1] == native.PACKAGE
    assert cmd[-1] == f"{native.PACKAGE}==0.3.0"
    env = native.build_env({"CXXFLAGS": "-O0", "PATH": "/bin"}, jobs=0)
    assert env["PATH"] == "/bin"
    flags = env["CXXFLAGS"].split()
    assert flags[0] == "-march=native" and "-O0" not in flags
    assert "-DEIGEN_MAX_ALIGN_BYTES=16" in flags and "-DEIGEN_MALLOC_ALREADY_ALIGNED=1" in flags
    assert env["CMEEL_JOBS"] == "1" and env["CMEEL_RUN_TESTS"] == "OFF"
    assert "-DBUILD_WITH_MULTITHREADS=ON" in env["CMEEL_CMAKE_ARGS"].split()


@pytest.fixture
def fake_install(tmp_path, monkeypatch):
    """A cmeel prefix with one library file, standing in for the installed one."""
    lib = tmp_path / "cmeel.prefix" / "lib" / "libmim_solvers.so.0.3.0"
    lib.parent.mkdir(parents=True)
    lib.write_bytes(b"wheel library")
    monkeypatch.setattr(native, "_library", lambda version: lib)
    monkeypatch.setattr(native, "_loaded_library", lambda: None)
    monkeypatch.setattr(native.metadata, "version", lambda name: "0.3.0")
    return lib


def _marker(lib: Path) -> Path:
    return lib.parent.parent / "share" / "cwbp" / "native-solvers.json"


def test_an_install_is_native_only_while_its_library_is_the_one_built(fake_install):
    lib = fake_install
    assert not native.solver_build().native
    assert native.describe_solver_build() == f"{native.PACKAGE} 0.3.0 PyPI wheel"
    m = _marker(lib)
    m.parent.mkdir(parents=True)
    m.write_text(json.dumps({"version": "0.3.0", "sha256": native._sha256(lib), "cpu": "Test CPU"}))
    b = native.solver_build()
    assert b.native and b.cpu == "Test CPU" and b.library == lib
    assert native.describe_solver_build() == (
        f"{native.PACKAGE} 0.3.0 native (-march=native, Test CPU)"
    )
    lib.write_bytes(b"reinstalled wheel")  # pip put another library there
    assert not native.solver_build().native
    m.write_text("{not json")
    assert not native.solver_build().native


def test_solver_build_names_the_library_the_process_loaded(tmp_path):
    installed = native.solver_build()
    copy = tmp_path / installed.library.name
    copy.write_bytes(installed.library.read_bytes())
    code = (
        "import crocoddyl, mim_solvers; from cwbp_planner import native; "
        "b = native.solver_build(); print(b.library, b.native)"
    )
    env = dict(os.environ, LD_LIBRARY_PATH=str(tmp_path))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    ).stdout.split()
    assert out[0] == str(copy)
    assert out[1] == str(installed.native)  # the same bytes: the same build


def test_the_smoke_check_passes_the_installed_library_and_catches_a_crash(tmp_path):
    assert native.smoke_check() <= 1e-6  # CSQP against FDDP on the unicycle
    crash = tmp_path / "python"
    crash.write_text("#!/bin/sh\nkill -SEGV $$\n")
    crash.chmod(0o755)
    with pytest.raises(CwbpError, match="killed by signal 11"):
        native.smoke_check(str(crash))
    wrong = tmp_path / "python2"
    wrong.write_text("#!/bin/sh\necho ok 0.5\n")
    wrong.chmod(0o755)
    with pytest.raises(CwbpError, match=r"differ by 0\.5"):
        native.smoke_check(str(wrong))


def _fake_pip(returncode: int, calls: list, new_bytes: bytes | None, lib: Path):
    def run(cmd, **kw):
        calls.append(cmd)
        if new_bytes is not None:
            lib.write_bytes(new_bytes)
        return subprocess.CompletedProcess(cmd, returncode)

    return run


def test_a_failed_build_keeps_the_wheel_and_names_its_log(fake_install, monkeypatch):
    lib = fake_install
    calls: list = []
    monkeypatch.setattr(native.subprocess, "run", _fake_pip(1, calls, None, lib))
    with pytest.raises(CwbpError, match=r"native-build\.log"):
        native.build_native(python="/py", jobs=2)
    assert calls == [native.pip_build_command("/py", "0.3.0")]
    assert lib.read_bytes() == b"wheel library"
    assert (native.wheel_library_dir(lib) / lib.name).read_bytes() == b"wheel library"
    assert not _marker(lib).exists()


def test_a_build_that_fails_its_check_reinstalls_the_wheel(fake_install, monkeypatch):
    lib = fake_install
    calls: list = []
    restored: list = []
    monkeypatch.setattr(native.subprocess, "run", _fake_pip(0, calls, b"broken build", lib))

    def failing_check(python):
        raise CwbpError("the solver smoke check failed (killed by signal 11)")

    monkeypatch.setattr(native, "smoke_check", failing_check)
    monkeypatch.setattr(native, "restore_wheel", lambda python, version: restored.append(version))
    with pytest.raises(CwbpError, match=r"signal 11.*wheel of libmim-solvers is back"):
        native.build_native(python="/py")
    assert restored == ["0.3.0"] and not _marker(lib).exists()


def test_a_checked_build_is_recorded_and_not_rebuilt(fake_install, monkeypatch):
    lib = fake_install
    calls: list = []
    monkeypatch.setattr(native.subprocess, "run", _fake_pip(0, calls, b"native build", lib))
    monkeypatch.setattr(native, "smoke_check", lambda python: 0.0)
    b = native.build_native(python="/py")
    assert b.native and b.cxxflags == native.CXXFLAGS
    rec = json.loads(_marker(lib).read_text())
    assert rec["sha256"] == native._sha256(lib) and rec["version"] == "0.3.0"
    assert (native.wheel_library_dir(lib) / lib.name).read_bytes() == b"wheel library"
    native.build_native(python="/py")  # already native: no second build
    assert len(calls) == 1


def test_restore_wheel_names_a_failed_pip_call():
    """A pip that fails (no package index) is a `CwbpError` naming the package and pip's
    exit code, not a traceback."""
    with pytest.raises(CwbpError, match=r"libmim-solvers==0\.3\.0 failed \(pip exit code 1\)"):
        native.restore_wheel(python="/bin/false", version="0.3.0")
