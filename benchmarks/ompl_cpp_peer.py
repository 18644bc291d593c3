"""The compiled OMPL peer (``ompl_cpp/peer.cpp``): built here with the system compiler against Debian's
``libompl-dev``, fed the worlds through a pipe, its paths read back.

    sudo apt-get install libompl-dev    # OMPL 1.5 headers and library, with Boost and Eigen

:func:`build` compiles ``peer.cpp`` once per source digest into ``benchmarks/out/ompl_cpp/`` (``-O3
-DNDEBUG``, what a CMake Release build gives an OMPL user); :func:`unavailable` says why not where it
cannot (no compiler, no OMPL headers), and the benchmark then goes on without the rows.
"""

from __future__ import annotations

import glob
import hashlib
import os
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
from ompl_peer import OmplResult  # the Python peer's result type: the same rows downstream

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "ompl_cpp" / "peer.cpp"
BUILD = HERE / "out" / "ompl_cpp"
FLAGS = ["-O3", "-DNDEBUG", "-std=c++17"]
TERMINATION = "timedPlannerTerminationCondition"  # what the compiled rows' solve() gets


def _cxx() -> list[str]:
    """The compiler command: ``$CXX`` (which may carry arguments, e.g. ``ccache g++``), else ``c++``."""
    return shlex.split(os.environ.get("CXX", "")) or ["c++"]


def _headers() -> str | None:
    found = sorted(glob.glob("/usr/include/ompl-*/ompl/geometric/SimpleSetup.h"))
    return str(Path(found[-1]).parents[2]) if found else None


def unavailable() -> str | None:
    """Why the compiled peer cannot be built here (None: it can)."""
    if shutil.which(_cxx()[0]) is None:
        return "no C++ compiler (c++ or $CXX)"
    if _headers() is None:
        return "OMPL's headers are missing (sudo apt-get install libompl-dev)"
    return None


def version() -> str:
    """The OMPL version of the headers (e.g. ``1.5.2``), from the MAJOR/MINOR/PATCH macros of its config.h
    (Debian's OMPL_VERSION string is empty)."""
    inc = _headers()
    text = Path(inc, "ompl", "config.h").read_text() if inc else ""
    parts = {}
    for line in text.splitlines():
        f = line.split()
        if (
            len(f) == 3
            and f[0] == "#define"
            and f[1] in ("OMPL_MAJOR_VERSION", "OMPL_MINOR_VERSION", "OMPL_PATCH_VERSION")
        ):
            parts[f[1]] = f[2]
    names = ("OMPL_MAJOR_VERSION", "OMPL_MINOR_VERSION", "OMPL_PATCH_VERSION")
    return ".".join(parts[n] for n in names) if len(parts) == 3 else "unknown"


def build() -> Path:
    """The peer's executable, compiled if its source (or the flags) changed since the last build."""
    why = unavailable()
    if why:
        raise RuntimeError(why)
    cxx = _cxx()
    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join([*cxx, *FLAGS]).encode()).hexdigest()[:16]
    exe = BUILD / f"peer-{digest}"
    if exe.exists():
        return exe
    BUILD.mkdir(parents=True, exist_ok=True)
    tmp = exe.with_name(exe.name + f".tmp-{os.getpid()}")
    cmd = [*cxx, *FLAGS, str(SOURCE), f"-I{_headers()}", "-I/usr/include/eigen3", "-lompl", "-o", str(tmp)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"building the OMPL peer failed: {done.stderr.strip().splitlines()[-1:]}")
    os.replace(tmp, exe)
    return exe


def plan_all(exe: Path, worlds, planner: str, budget_s: float, tol: float, seed: int) -> list[OmplResult]:
    """Every world of ``worlds`` (``iapf_jax.worlds.World``) planned one after another by the compiled peer
    (one process, one core); each result's ``seconds`` is its solve + simplify, timed inside the peer."""
    lines = [f"{planner} {budget_s!r} {tol!r} {seed} {len(worlds)}"]
    for w in worlds:
        obs = np.asarray(w.obstacles, float).reshape(-1, 3)
        head = [*np.asarray(w.start, float).tolist(), *np.asarray(w.goal, float).tolist(), float(w.robot_radius)]
        lines.append(" ".join(map(repr, head)) + f" {len(obs)}")  # repr of a float: every bit, read back exactly
        lines += [f"{x!r} {y!r} {r!r}" for x, y, r in obs.tolist()]
    done = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the OMPL peer failed (exit {done.returncode}): {done.stderr.strip()[-300:]}")
    out = []
    for line in done.stdout.splitlines():
        f = line.split()
        solved, seconds, k = f[0] == "1", float(f[1]), int(f[2])
        path = np.asarray([float(x) for x in f[3 : 3 + 2 * k]], float).reshape(k, 2)
        out.append(OmplResult(solved, path, seconds))
    if len(out) != len(worlds):
        raise RuntimeError(f"the OMPL peer answered {len(out)} of {len(worlds)} worlds")
    return out
