"""Strict test settings (the diffrax/optimistix habit): x64 on, strict dtype promotion.

Warnings are errors (``filterwarnings = error`` in pyproject.toml). Tests that
want float32 pass the dtype explicitly.
"""

import os

from iapf_jax.process import configure  # noqa: E402  (no JAX import: the flags go first)

# Two host devices (this machine has two cores), and float64 code without FMA: the
# CLI's "paper" profile (iapf_jax.process), set before JAX starts its backend.
if "XLA_FLAGS" not in os.environ:
    configure("paper", "float64", host_devices=2)
os.environ.setdefault("MPLBACKEND", "Agg")
# The CLI caches compiled programs on disk by default; tests must not write to the home folder.
os.environ["IAPF_NO_CACHE"] = "1"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

from iapf_jax import load_paper_problems, paper  # noqa: E402


def _paper_runs(dtype):
    problems = load_paper_problems(dtype=dtype)
    return problems, paper.run_all(problems)


@pytest.fixture(autouse=True)
def _keep_xla_flags(monkeypatch):
    """XLA_FLAGS as it was after each test: an in-process ``iapf run --planner best`` adds to it (the backend
    has started, so it no longer acts here), and tests that start a process must not inherit that."""
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))


@pytest.fixture(scope="session")
def paper_runs64():
    """E1-E6 in float64: (problems, paper.run_all(problems)); shared by the Table III and the CLI tests."""
    return _paper_runs(jnp.float64)


@pytest.fixture(scope="session")
def paper_runs32():
    """E1-E6 in float32, as :func:`paper_runs64`."""
    return _paper_runs(jnp.float32)


@pytest.fixture
def interrupt_sweep(monkeypatch):
    """``interrupt_sweep(n)``: the next sweeps raise KeyboardInterrupt after their n-th chunk; ``()`` undoes it."""
    from iapf_jax import sweep as sw

    real = sw.iter_chunks

    def arm(n=None):
        if n is None:
            monkeypatch.setattr(sw, "iter_chunks", real)
            return

        def killed(*a, **k):
            for i, item in enumerate(real(*a, **k)):
                if i == n:
                    raise KeyboardInterrupt
                yield item

        monkeypatch.setattr(sw, "iter_chunks", killed)

    return arm


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """After each test module, JAX's in-memory caches are cleared: every compiled program maps its code
    pages, and the whole suite in one process came to a segmentation fault inside XLA's compile near its
    end (the map count is limited: vm.max_map_count 65530 here). The persistent caches stay."""
    yield
    jax.clear_caches()
