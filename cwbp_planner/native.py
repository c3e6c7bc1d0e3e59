"""The solver library compiled for this CPU: libmim-solvers rebuilt from its PyPI sdist.

The PyPI wheels of the optimisation stack are compiled for baseline x86-64 (SSE2, no FMA),
so the Eigen kernels of CSQP's Riccati passes and ADMM loop, where a Stage-3 plan spends
about two thirds of its time, run two doubles per instruction. `build_native` rebuilds
``libmim-solvers`` (the C++ library; the ``mim-solvers`` Python bindings stay the wheel's)
from its sdist with ``-march=native`` into the running environment. On this project's
2-core AMD EPYC machine a pass-1 CSQP iteration of hole_step_over (301 knots) takes 0.40 s
against the wheel's 0.80 s with the other core idle (its QP 0.27 s against 0.63 s), and
0.60-0.67x the wheel's time beside another planner process
(``benchmarks/bench_native_solvers.py``).

ABI. The rebuilt library shares Eigen objects with the wheels' crocoddyl and pinocchio,
which allocate them through glibc's malloc (16-byte aligned). Eigen compiled for AVX sizes
its heap alignment at 32 or 64 bytes and then allocates through its own aligned malloc,
whose free reads an offset stored before the block: a plain ``-march=native`` build frees
crocoddyl's vectors through that offset and crashes in ``SolverCSQP``'s constructor.
``EIGEN_MAX_ALIGN_BYTES=16`` and ``EIGEN_MALLOC_ALREADY_ALIGNED=1`` keep the wheels'
alignment and allocator (`CXXFLAGS`). A rebuild without ``-march=native`` gives the
wheel's iterates bit for bit, and `build_native` checks the rebuilt library against
crocoddyl's own solver before it keeps it (`smoke_check`).

Floating point. FMA and wider vectors round differently: after 8 pass-1 iterations the
iterates differ from the wheel's by 1e-9 to 1e-7, and a plan of a few hundred SQP
iterations can end elsewhere (as with another thread count, `cwbp_planner.threads`):
``make run``'s job, feasible in 271 s with the wheel, ended infeasible (dynamics defect
1.9e-3) in 611 s with the native build. So the build is opt-in (``make native-solvers``):
the wheel's plans are the same on every x86-64 machine, a native build's are its CPU's.
`solver_build` says which library a process runs, and the benchmarks print it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from cwbp_gym.errors import CwbpError

__all__ = [
    "CXXFLAGS",
    "PACKAGE",
    "SolverBuild",
    "build_env",
    "build_native",
    "describe_solver_build",
    "pip_build_command",
    "restore_wheel",
    "smoke_check",
    "solver_build",
    "wheel_library_dir",
]

#: The C++ library rebuilt (a dependency of ``mim-solvers``, at the version pip resolved).
PACKAGE = "libmim-solvers"

#: Compiler flags of the rebuild: this CPU's instruction set, with the wheels' Eigen heap
#: alignment and allocator (module docstring, ABI).
CXXFLAGS = "-march=native -DEIGEN_MAX_ALIGN_BYTES=16 -DEIGEN_MALLOC_ALREADY_ALIGNED=1"

#: CMake options of the rebuild beyond the sdist's own (``-DBUILD_WITH_PROXSUITE=ON``):
#: OpenMP over knots, as the wheel (`cwbp_planner.threads`).
CMAKE_ARGS = "-DBUILD_WITH_MULTITHREADS=ON"

_MARKER = "native-solvers.json"


@dataclass(frozen=True)
class SolverBuild:
    """Which ``libmim-solvers`` a process runs.

    ``native`` is True when the installed library is the one `build_native` compiled (its
    sha256 matches the marker written then); ``cxxflags`` and ``cpu`` are that build's.
    """

    version: str
    library: Path
    native: bool
    cxxflags: str = ""
    cpu: str = ""


def _library(version: str) -> Path:
    """The installed ``libmim_solvers.so.<version>`` (the real file, not its symlinks)."""
    dist = metadata.distribution(PACKAGE)
    for f in dist.files or ():
        if f.name == f"libmim_solvers.so.{version}":
            return Path(dist.locate_file(f)).resolve()
    raise CwbpError(f"{PACKAGE} {version} is installed without libmim_solvers.so.{version}")


def _state_dir(library: Path) -> Path:
    """``<cmeel prefix>/share/cwbp``: the marker, the build log and the wheel's library."""
    return library.parent.parent / "share" / "cwbp"


def wheel_library_dir(library: Path | None = None) -> Path:
    """The folder holding the wheel's library, kept by `build_native` for benchmarks
    (``LD_LIBRARY_PATH`` to it runs the wheel beside a native install)."""
    lib = library or _library(metadata.version(PACKAGE))
    return _state_dir(lib) / "wheel-lib"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _loaded_library() -> Path | None:
    """The ``libmim_solvers`` file this process has mapped (None before it loads one):
    ``LD_LIBRARY_PATH`` can load another than the installed one."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return None
    for line in maps.splitlines():
        path = line.split(maxsplit=5)[-1]
        if "/libmim_solvers.so" in path:
            return Path(path)
    return None


def solver_build() -> SolverBuild:
    """The ``libmim-solvers`` of this process (the one it loaded, else the installed one):
    its version, file and whether it is the native build."""
    version = metadata.version(PACKAGE)
    installed = _library(version)
    lib = _loaded_library() or installed
    marker = _state_dir(installed) / _MARKER
    try:
        rec = json.loads(marker.read_text())
    except (OSError, ValueError):
        return SolverBuild(version, lib, native=False)
    if rec.get("sha256") != _sha256(lib) or rec.get("version") != version:
        return SolverBuild(version, lib, native=False)
    return SolverBuild(
        version, lib, native=True, cxxflags=str(rec.get("cxxflags", "")), cpu=str(rec.get("cpu"))
    )


def describe_solver_build(build: SolverBuild | None = None) -> str:
    """One line for benchmark headers: ``libmim-solvers 0.3.0 native (-march=native, CPU)``
    or ``libmim-solvers 0.3.0 PyPI wheel``."""
    b = build or solver_build()
    if b.native:
        return f"{PACKAGE} {b.version} native (-march=native, {b.cpu})"
    return f"{PACKAGE} {b.version} PyPI wheel"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def pip_build_command(python: str, version: str) -> list[str]:
    """pip, rebuilding ``libmim-solvers==version`` from its sdist in this environment.

    No build isolation: the sdist compiles against the crocoddyl and pinocchio headers of
    the installed wheels, whose ABI the library must share (an isolated build env may take
    newer ones). No wheel cache: pip would otherwise reinstall a cached build whatever the
    flags.
    """
    return [
        python,
        "-m",
        "pip",
        "install",
        "--no-deps",
        "--force-reinstall",
        "--no-build-isolation",
        "--no-cache-dir",
        "--no-binary",
        PACKAGE,
        f"{PACKAGE}=={version}",
    ]


def build_env(base: dict[str, str], jobs: int) -> dict[str, str]:
    """The build's environment: `CXXFLAGS`, `CMAKE_ARGS` (cmeel's ``CMEEL_CMAKE_ARGS``),
    ``jobs`` compiler processes, no test build. CXXFLAGS replaces the caller's: the flags
    are the ABI contract, not a preference."""
    env = dict(base)
    env.update(
        CXXFLAGS=CXXFLAGS,
        CMEEL_CMAKE_ARGS=CMAKE_ARGS,
        CMEEL_JOBS=str(max(1, jobs)),
        CMEEL_RUN_TESTS="OFF",
    )
    return env


#: Solves one small problem with CSQP and with crocoddyl's FDDP (the wheel's), in a
#: subprocess (a broken ABI crashes it): 1 line ``ok <max |Δx|>`` or a traceback.
_SMOKE = """
import numpy as np, crocoddyl
import mim_solvers
m = crocoddyl.ActionModelUnicycle(); m.costWeights = np.array([10., 1.])
problem = crocoddyl.ShootingProblem(np.array([-1., 1., 0.3]), [m] * 40, m)
a = mim_solvers.SolverCSQP(problem); a.termination_tolerance = 1e-10
a.solve([problem.x0] * 41, [np.zeros(2)] * 40, 100, False)
b = crocoddyl.SolverFDDP(problem); b.th_stop = 1e-14
b.solve([problem.x0] * 41, [np.zeros(2)] * 40, 100, False)
print("ok", max(float(np.abs(x - y).max()) for x, y in zip(a.xs, b.xs)))
"""


def smoke_check(python: str = sys.executable, env: dict[str, str] | None = None) -> float:
    """Run CSQP on crocoddyl's unicycle in a subprocess and compare with FDDP's solution.

    Returns the largest state difference (an unconstrained problem: both reach the same
    optimum); raises `CwbpError` when the subprocess dies (a broken ABI segfaults) or the
    solutions differ by more than 1e-6.
    """
    r = subprocess.run([python, "-c", _SMOKE], capture_output=True, text=True, env=env, timeout=300)
    last = (r.stdout.strip().splitlines() or [""])[-1]
    if r.returncode != 0 or not last.startswith("ok "):
        code = r.returncode
        how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
        detail = (r.stderr.strip().splitlines() or [last])[-1]
        raise CwbpError(f"the solver smoke check failed ({how}){': ' + detail if detail else ''}")
    diff = float(last.split()[1])
    if not diff <= 1e-6:
        raise CwbpError(f"the solver smoke check: CSQP and FDDP differ by {diff:.3g} (> 1e-6)")
    return diff


def restore_wheel(python: str = sys.executable, version: str | None = None) -> None:
    """Reinstall the PyPI wheel of ``libmim-solvers`` (from the package index) and drop
    the marker. Raises `CwbpError` when pip cannot; the installed library is then pip's
    to say (it leaves the old one on a failed download)."""
    v = version or metadata.version(PACKAGE)
    r = subprocess.run(
        [
            python,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--force-reinstall",
            "--only-binary",
            ":all:",
            f"{PACKAGE}=={v}",
        ],
        check=False,
    )
    if r.returncode:
        raise CwbpError(
            f"reinstalling the PyPI wheel {PACKAGE}=={v} failed (pip exit code {r.returncode}): "
            "it needs the package index; `cwbp-planner native-solvers` says which library "
            "is installed"
        )
    (_state_dir(_library(v)) / _MARKER).unlink(missing_ok=True)


def build_native(python: str = sys.executable, jobs: int | None = None) -> SolverBuild:
    """Rebuild ``libmim-solvers`` for this CPU in this environment (about 2 min on 2 cores).

    Does nothing when the native build is already installed. Otherwise keeps a copy of the
    wheel's library (`wheel_library_dir`), builds with pip (log in
    ``<cmeel prefix>/share/cwbp/native-build.log``), checks the result (`smoke_check`) and
    records its sha256. On a failed build the wheel stays; on a failed check it is
    reinstalled. Raises `CwbpError` in both cases, naming the log.
    """
    current = solver_build()
    if current.native:
        return current
    missing = [t for t in ("cmake", "c++") if shutil.which(t) is None]
    if missing:
        raise CwbpError(f"cannot build {PACKAGE}: {', '.join(missing)} not on PATH")
    version = metadata.version(PACKAGE)
    lib = _library(version)
    state = _state_dir(lib)
    state.mkdir(parents=True, exist_ok=True)
    keep = wheel_library_dir(lib)
    keep.mkdir(exist_ok=True)
    shutil.copy2(lib, keep / lib.name)
    log = state / "native-build.log"
    env = build_env(dict(os.environ), jobs or os.cpu_count() or 1)
    with log.open("w") as fh:
        r = subprocess.run(
            pip_build_command(python, version), stdout=fh, stderr=subprocess.STDOUT, env=env
        )
    if r.returncode != 0:
        raise CwbpError(f"building {PACKAGE} {version} failed (exit code {r.returncode}): {log}")
    lib = _library(version)
    try:
        smoke_check(python)
    except CwbpError as exc:
        restore_wheel(python, version)
        raise CwbpError(f"{exc}; the PyPI wheel of {PACKAGE} is back (log: {log})") from None
    record = {
        "version": version,
        "sha256": _sha256(lib),
        "cxxflags": CXXFLAGS,
        "cmake_args": CMAKE_ARGS,
        "cpu": _cpu_model(),
    }
    (state / _MARKER).write_text(json.dumps(record, indent=1) + "\n")
    return solver_build()
