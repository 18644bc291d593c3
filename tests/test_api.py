"""The public surface: one export list, about thirty names, namespaces for the rest, no name that is both a
function and a submodule, and no module that reaches into another's private names."""

import ast
import importlib
import pkgutil
import subprocess
import sys
import types
from pathlib import Path

import iapf_jax

PKG = Path(iapf_jax.__file__).resolve().parent


def _all_modules() -> list[str]:
    names = ["iapf_jax"]
    for info in pkgutil.walk_packages([str(PKG)], prefix="iapf_jax."):
        if not info.name.startswith("iapf_jax.cli.__main__"):
            names.append(info.name)
    return names


def test_the_export_list_is_the_one_source_and_curated():
    assert iapf_jax.__all__ == sorted(iapf_jax._EXPORTS)
    assert 25 <= len(iapf_jax.__all__) <= 40
    # the TYPE_CHECKING block (for static tools) names exactly the exports and the namespaces
    tree = ast.parse((PKG / "__init__.py").read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    typed = {a.asname: (n.module or "", n.level) for n in block.body for a in n.names}
    names = {k for k, (mod, _) in typed.items() if mod}
    spaces = {k for k, (mod, _) in typed.items() if not mod}
    assert names == set(iapf_jax._EXPORTS)
    assert spaces == set(iapf_jax.NAMESPACES)
    for name, (mod, level) in typed.items():
        if mod:
            assert "." * level + mod == iapf_jax._EXPORTS[name], name
    assert not set(iapf_jax._EXPORTS) & set(iapf_jax.NAMESPACES)


def test_every_export_is_still_itself_after_every_submodule_is_imported():
    # a fresh process: the trap shows only when a submodule is imported after the name was read
    code = """
import importlib, inspect, pkgutil, iapf_jax as ia
before = {n: getattr(ia, n) for n in ia.__all__}
mods = [i.name for i in pkgutil.walk_packages(ia.__path__, prefix='iapf_jax.') if not i.name.endswith('__main__')]
for m in mods:
    importlib.import_module(m)
bad = [n for n in ia.__all__ if getattr(ia, n) is not before[n] or inspect.ismodule(getattr(ia, n))]
for m in ['iapf_jax'] + mods:
    mod = importlib.import_module(m)
    for n in getattr(mod, '__all__', ()):
        v = getattr(mod, n)
        if inspect.ismodule(v) or (n in vars(mod) and f'{m}.{n}' in mods and not inspect.ismodule(v)):
            bad.append(f'{m}.{n}')
print(bad)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_shortcut_is_a_namespace_and_tune_a_function():
    code = (
        "import iapf_jax as ia, iapf_jax.shortcut, iapf_jax.tuning, inspect; "
        "print(inspect.ismodule(ia.shortcut), callable(ia.shortcut.shortcut), inspect.isfunction(ia.tune))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "True", "True"]


def test_namespaces_load_on_first_use():
    for name in iapf_jax.NAMESPACES:
        assert isinstance(getattr(iapf_jax, name), types.ModuleType), name
    assert iapf_jax.io.config.load_config is iapf_jax.load_config


def _private_imports(path: Path, module: str):
    """(line, what) for every ``from <package module> import _name`` in ``path``."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package.split(".")
            target = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        if target != "iapf_jax" and not target.startswith("iapf_jax."):
            continue
        for a in node.names:
            if a.name.startswith("_") and not a.name.startswith("__"):
                yield node.lineno, f"{target}.{a.name}"


def test_no_module_imports_another_modules_private_names():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts[:-1]) if rel.parts[-1] == "__init__" else list(rel.parts)
        bad += [
            f"{path.relative_to(PKG.parent)}:{line} imports {what}"
            for line, what in _private_imports(path, ".".join(parts))
        ]
    assert not bad, "\n".join(bad)


def test_the_private_import_check_can_fail(tmp_path):
    fake = tmp_path / "mod.py"
    fake.write_text("from .shortcut import _resample\nfrom ._version import __version__\nfrom numpy import _x\n")
    assert list(_private_imports(fake, "iapf_jax.mod")) == [(1, "iapf_jax.shortcut._resample")]


def test_every_module_imports():
    for name in _all_modules():
        importlib.import_module(name)


def test_every_implementation_module_says_what_it_exports():
    # the core, io and plotting: an __all__ of names the module has (the command line is the application)
    missing, wrong = [], []
    for name in _all_modules():
        if name == "iapf_jax" or ".cli" in name or name.endswith(("._version", ".io")):
            continue
        mod = importlib.import_module(name)
        names = getattr(mod, "__all__", None)
        if names is None:
            missing.append(name)
            continue
        wrong += [f"{name}.{n}" for n in names if n.startswith("_") or not hasattr(mod, n)]
    assert not missing and not wrong, (missing, wrong)
