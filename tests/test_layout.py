"""The architecture, read from the source: imports go one way, and the package works installed from a wheel."""

import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "iapf_jax"
ROOT = PKG.parent

# Layers, lowest first: a module may import its own layer and the layers below.
CORE = {"_version", "types", "potentials", "loops", "planner", "batch", "metrics", "sweep", "paper"}
CORE |= {"worlds", "shortest", "collision", "shortcut", "portfolio", "cache", "cluster", "layout", "util"}
CORE |= {"tuning", "process", "programs", "team", "motion_worlds", "guide"}
LAYER = {"core": 0, "io": 1, "plotting": 1, "cli": 2}


def _layer(module: str) -> str:
    top = module.split(".")[1] if "." in module else ""
    if top in CORE:
        return "core"
    if top in ("io", "plotting", "cli"):
        return top
    if top == "configs":
        return "core"
    raise AssertionError(f"module {module} is in no layer: add it to tests/test_layout.py")


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        yield ".".join(parts), is_pkg, path


def _imports(name: str, is_pkg: bool, path: Path):
    """(imported iapf_jax module, line, at module level) for every import of the package in ``path``."""
    tree = ast.parse(path.read_text())
    top_level = {id(n) for n in tree.body}
    package = name if is_pkg else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            if t == "iapf_jax" or t.startswith("iapf_jax."):
                yield t, node.lineno, id(node) in top_level


def test_imports_go_one_way_and_nothing_imports_cli():
    bad = []
    for name, is_pkg, path in _modules():
        if name == "iapf_jax":  # the public surface re-exports core, io and plotting, never cli
            for target, line, _ in _imports(name, is_pkg, path):
                if _layer(target) == "cli":
                    bad.append(f"{path.name}:{line} imports {target}")
            continue
        mine = _layer(name)
        for target, line, top in _imports(name, is_pkg, path):
            if target == "iapf_jax":
                bad.append(f"{name}:{line} imports the package facade (import the module itself)")
                continue
            theirs = _layer(target)
            if theirs == "cli" and mine != "cli":
                bad.append(f"{name}:{line} imports {target}: nothing outside cli imports cli")
            elif LAYER[theirs] > LAYER[mine] or (mine != theirs and LAYER[mine] == LAYER[theirs] == 1 and mine == "io"):
                bad.append(f"{name}:{line} ({mine}) imports {target} ({theirs}): against the layers")
            if not top and (name, target) != ("iapf_jax.cli", "iapf_jax.cli.app"):  # the entry loads JAX late
                bad.append(f"{name}:{line} imports {target} inside a function: imports belong at the top")
    assert not bad, "\n".join(bad)


def test_the_lazy_public_surface_never_points_at_cli():
    import iapf_jax

    assert not [m for m in iapf_jax._EXPORTS.values() if m.startswith(".cli")]
    assert set(iapf_jax.__all__) == set(iapf_jax._EXPORTS)


def test_the_checker_sees_a_wrong_import(tmp_path):
    # the test above must be able to fail: a core module that imports cli is caught
    fake = tmp_path / "iapf_jax"
    fake.mkdir()
    (fake / "planner.py").write_text("from .cli import main\n\ndef f():\n    from . import types\n")
    found = list(_imports("iapf_jax.planner", False, fake / "planner.py"))
    assert ("iapf_jax.cli", 1, True) in found and ("iapf_jax.types", 4, False) in found
    assert _layer("iapf_jax.cli") == "cli" and _layer("iapf_jax.planner") == "core"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    # build from a copy: setuptools writes build/ and *.egg-info beside the sources
    src = tmp_path_factory.mktemp("src")
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in ("iapf_jax", "configs"):
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.fail(f"pip wheel failed:\n{proc.stderr[-2000:]}")
    (path,) = out.glob("iapf_jax-*.whl")
    return path


def test_wheel_ships_configs_and_type_marker(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for env in range(1, 7):
        assert f"iapf_jax/configs/paper/e{env}.toml" in names
    assert "iapf_jax/py.typed" in names
    assert not any(n.startswith(("tests/", "benchmarks/")) for n in names)


def test_installed_without_editable_reproduces(wheel, tmp_path):
    """`pip install .` (a wheel, not -e): `iapf reproduce` finds its configs and matches Table III."""
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)], check=True
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    check = subprocess.run(
        [sys.executable, "-c", "import iapf_jax, sys; print(iapf_jax.__file__)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert check.stdout.strip().startswith(str(site))  # the wheel's copy, not the checkout
    proc = subprocess.run(
        [sys.executable, "-m", "iapf_jax.cli", "reproduce", "--out", str(work / "out"), "--json"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (work / "out" / "paths.png").stat().st_size > 1000


def test_mypy_is_clean_on_the_package():
    api = pytest.importorskip("mypy.api", reason="mypy is in the test extra")
    out, err, status = api.run(["--config-file", str(ROOT / "pyproject.toml"), str(PKG)])
    assert status == 0, out + err
