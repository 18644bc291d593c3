"""Prose that is code: the README's test command and library example, and examples/.

``.ci/run`` runs the README's test command (the first line of the fenced block
after ``<!-- test-command -->``), then every ``examples/*.py`` and the README's
library example (the fenced block after ``<!-- library-example -->``). These
tests extract both blocks by the same rule, so a moved or broken marker fails
here, in seconds, and not only in CI; they check that every ``iapf_jax`` name
the example and the examples import exists, and run the README's example.
"""

from __future__ import annotations

import ast
import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import iapf_jax

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
CI = ROOT / ".ci" / "run"
TEST_MARKER = "<!-- test-command -->"
EXAMPLE_MARKER = "<!-- library-example -->"


def fenced(text: str, marker: str) -> list[str]:
    """The lines of the first fenced block after the first line holding ``marker`` (``.ci/run``'s awk rule)."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if marker in line), None)
    if start is None:
        return []
    block: list[str] = []
    opened = False
    for line in lines[start + 1 :]:
        if line.startswith("```"):
            if opened:
                break
            opened = True
        elif opened:
            block.append(line)
    return block


def readme_example() -> str:
    return "\n".join(fenced(README.read_text(), EXAMPLE_MARKER)) + "\n"


def missing_names(source: str, where: str) -> list[str]:
    """The ``iapf_jax`` names ``source`` imports or reads (``ia.X``, ``from iapf_jax.m import X``) that do not exist."""
    tree = ast.parse(source, where)
    aliases = {"iapf_jax"}
    missing = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "iapf_jax" or a.name.startswith("iapf_jax."):
                    try:
                        importlib.import_module(a.name)
                    except ImportError:
                        missing.append(a.name)
                    if a.name == "iapf_jax" and a.asname:
                        aliases.add(a.asname)
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "iapf_jax":
            try:
                module = importlib.import_module(node.module)
            except ImportError:
                missing.append(node.module)
                continue
            missing += [f"{node.module}.{a.name}" for a in node.names if not _has(module, a.name)]
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            if not _has(iapf_jax, node.attr):
                missing.append(f"iapf_jax.{node.attr}")
    return missing


def _has(module, name: str) -> bool:
    """Whether ``module.name`` resolves (a lazily exported name whose module fails to import does not)."""
    try:
        getattr(module, name)
    except (AttributeError, ImportError):
        return False
    return True


def test_readme_test_command_is_found():
    block = fenced(README.read_text(), TEST_MARKER)
    assert block, f"README.md: no fenced block after {TEST_MARKER}"
    cmd = block[0]  # .ci/run runs the first line
    assert cmd.startswith("python3 -m venv .venv") and "-m pytest" in cmd, cmd


def test_readme_library_example_is_found_and_compiles():
    source = readme_example()
    assert source.strip(), f"README.md: no fenced block after {EXAMPLE_MARKER}"
    compile(source, "README.md library example", "exec")
    assert "import iapf_jax" in source


def test_readme_library_example_names_exist():
    assert missing_names(readme_example(), "README.md") == []


@pytest.mark.parametrize("path", sorted((ROOT / "examples").glob("*.py")), ids=lambda p: p.name)
def test_example_names_exist(path):
    assert missing_names(path.read_text(), str(path)) == []


@pytest.mark.skipif(shutil.which("awk") is None, reason="no awk")
@pytest.mark.parametrize("marker", [TEST_MARKER, EXAMPLE_MARKER])
def test_ci_extracts_the_same_blocks(marker):
    """The awk program of ``.ci/run`` for each marker gives what :func:`fenced` gives."""
    programs = [m.group(1) for m in re.finditer(r"awk '([^']*)' README\.md", CI.read_text()) if marker in m.group(1)]
    assert len(programs) == 1, f".ci/run: expected one awk extraction for {marker}"
    got = subprocess.run(["awk", programs[0], str(README)], capture_output=True, text=True, check=True).stdout
    want = fenced(README.read_text(), marker)
    assert got.splitlines() == (want[:1] if marker == TEST_MARKER else want)


def test_readme_library_example_runs(tmp_path):
    """The README's example as CI runs it: a fresh process in a scratch folder (about 15 s on 2 cores)."""
    script = tmp_path / "readme_example.py"
    script.write_text(readme_example())
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "reached" in proc.stdout
