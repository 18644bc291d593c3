"""The program store (iapf_jax.programs): stored programs give jax.jit's bits, damaged files are compiled again,
keys that cannot be stable are never stored, and the small-call layout of the portfolio changes no result."""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import programs
from iapf_jax.io.config import config_dir
from iapf_jax.portfolio import PortfolioBatch, plan_portfolio

ENV = ia.make_env([10.0, 5.0], [[3.0, 4.6, 0.5], [5.5, 5.3, 0.6], [7.5, 4.2, 0.4]])
START = jnp.asarray([0.0, 5.0])


@pytest.fixture
def store(tmp_path):
    previous = programs.program_store()
    s = programs.enable_program_store(tmp_path / "programs")
    yield s
    programs.use_program_store(previous)


def _same(a, b) -> None:
    for f, x, y in zip(type(a)._fields, a, b):
        if x is None:
            assert y is None, f
            continue
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=f)
        assert np.asarray(x).dtype == np.asarray(y).dtype, f


def _files(s) -> list:
    return sorted(s.folder.glob("*.xprog"))


def test_stored_programs_give_the_traced_bits(store):
    programs.use_program_store(None)
    want_best = plan_portfolio(START, ENV)
    want = ia.plan(START, ia.Params(), ENV)
    programs.use_program_store(store)
    _same(plan_portfolio(START, ENV), want_best)  # compiled here, kept
    _same(ia.plan(START, ia.Params(), ENV), want)
    assert store.compiled >= 5 and store.loaded == 0
    kept = _files(store)
    assert len(kept) == store.compiled
    store.clear_memory()  # as a fresh process: every program read back from its file
    _same(plan_portfolio(START, ENV), want_best)
    _same(ia.plan(START, ia.Params(), ENV), want)
    assert store.loaded == len(kept) and _files(store) == kept


def test_damaged_files_are_compiled_again(store):
    want = ia.plan(START, ia.Params(), ENV)
    (path,) = _files(store)
    good = path.read_bytes()
    for damage in (b"", good[: len(good) // 2], good[:-1] + bytes([good[-1] ^ 1]), b"not a program"):
        path.write_bytes(damage)
        store.clear_memory()
        with pytest.warns(programs.ProgramStoreWarning, match="damaged program file"):
            _same(ia.plan(START, ia.Params(), ENV), want)
        assert _files(store) == [path] and path.read_bytes().startswith(good[:19])  # written again
        store.clear_memory()
        _same(ia.plan(START, ia.Params(), ENV), want)  # and read back without a warning


def test_a_file_of_another_key_is_not_run(store):
    ia.plan(START, ia.Params(), ENV)
    (path,) = _files(store)
    other = ia.make_env([10.0, 5.0], [[3.0, 4.6, 0.5], [5.5, 5.3, 0.6]])  # another shape: another key
    want = ia.plan(START, ia.Params(), other)
    second = [p for p in _files(store) if p != path][0]
    second.write_bytes(path.read_bytes())  # a file under the wrong name
    store.clear_memory()
    with pytest.warns(programs.ProgramStoreWarning, match="another key"):
        _same(ia.plan(START, ia.Params(), other), want)


def test_keys_follow_shapes_dtypes_and_statics(store):
    ia.plan(START, ia.Params(), ENV)
    ia.plan(START, ia.Params(), ENV, ia.Options(max_steps=300))
    ia.plan(START.astype(jnp.float32), ia.Params(), ENV)
    assert len(_files(store)) == store.compiled == 3


def test_unstable_statics_and_traced_calls_use_plain_jit(store):
    @functools.partial(programs.stored_jit, static_argnames="fn")
    def apply(x, fn):
        return fn(x) + 1.0

    assert float(apply(jnp.float32(2.0), fn=lambda v: v * 3)) == 7.0  # a lambda: no stable name, not stored
    assert float(apply(jnp.float32(2.0), fn=jnp.sin)) == pytest.approx(np.sin(2.0) + 1)
    assert store.compiled == 0 and _files(store) == []
    starts = jnp.asarray([[0.0, 5.0], [0.0, 4.0]])
    res = jax.vmap(lambda s: ia.plan(s, ia.Params(), ENV))(starts)  # inside a trace: plain jax.jit
    assert store.compiled == 0 and res.status.shape == (2,)


def test_a_store_without_folder_only_tells(tmp_path):
    told = []
    previous = programs.program_store()
    s = programs.enable_program_store(None, on_compile=lambda note, est: told.append((note, est)))
    try:
        with programs.compile_note("the planner", "test/kind"):
            want = ia.plan(START, ia.Params(), ENV)
            ia.plan(START, ia.Params(), ENV, ia.Options(max_steps=200))
    finally:
        programs.use_program_store(previous)
    assert told == [("the planner", None)] and s.compiled == 0  # told once, before the first new program
    _same(want, ia.plan(START, ia.Params(), ENV))


def test_compile_times_give_the_next_estimate(tmp_path):
    told = []
    previous = programs.program_store()
    try:
        programs.enable_program_store(tmp_path / "v1" / "programs", on_compile=lambda n, e: told.append(e))
        with programs.compile_note("the planner", "test/plan"):
            ia.plan(START, ia.Params(), ENV, ia.Options(max_steps=123))
        programs._remember(tmp_path / "v1" / "programs", "test/plan", 4.5)  # as a compile of > 1 s leaves it
        programs.enable_program_store(tmp_path / "v1" / "programs2", on_compile=lambda n, e: told.append(e))
        with programs.compile_note("the planner", "test/plan"):
            ia.plan(START, ia.Params(), ENV, ia.Options(max_steps=124))
    finally:
        programs.use_program_store(previous)
    assert told == [None, 4.5]  # nothing known the first time; then what the last compile took


def test_the_small_call_layout_changes_no_result():
    """Few worlds: obstacles padded to their bucket, one chunk per stage; the same bits as without (in one
    obstacle loop). Its own loop (few_loop, vectorized) sums in another order: the same paths to rounding."""
    env5 = ia.make_env(
        [10.0, 5.0], [[2.5, 4.8, 0.4], [4.0, 5.6, 0.5], [5.5, 4.4, 0.5], [7.0, 5.2, 0.4], [8.5, 4.6, 0.3]]
    )
    unrolled = PortfolioBatch(few_loop="unrolled")
    for env in (ENV, env5):
        plain = plan_portfolio(START, env, batch=PortfolioBatch(few=0))
        _same(plan_portfolio(START, env, batch=unrolled), plain)
        few = plan_portfolio(START, env)
        np.testing.assert_array_equal(few.status, plain.status)
        np.testing.assert_array_equal(few.winner, plain.winner)
        np.testing.assert_allclose(few.length, plain.length, rtol=1e-9)
    with pytest.raises(ValueError, match="few_loop"):
        PortfolioBatch(few_loop="fast")


def test_empty_entries_of_jax_cache_are_removed(tmp_path):
    from iapf_jax.cache import remove_empty_entries

    (tmp_path / "jit_f-abc-cache").write_bytes(b"")
    (tmp_path / "jit_g-def-cache").write_bytes(b"x")
    (tmp_path / "other").write_bytes(b"")
    assert remove_empty_entries(tmp_path) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jit_g-def-cache", "other"]


def test_a_program_split_over_host_devices_is_stored_and_read_back(store):
    """A sweep chunk large enough to be split over the 2 host devices (shard_map): the same bits, stored and read."""
    assert len(jax.devices()) == 2
    prob = ia.load_paper_problems(dtype=jnp.float64)[0]
    spec = ia.SweepSpec(axes=(ia.Grid("xi", tuple(np.linspace(0.1, 0.4, 600))),))
    programs.use_program_store(None)
    want = ia.run_sweep(prob, spec)
    programs.use_program_store(store)
    got = ia.run_sweep(prob, spec)
    store.clear_memory()
    again = ia.run_sweep(prob, spec)
    assert store.compiled >= 1 and store.loaded == store.compiled
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
        np.testing.assert_array_equal(again[k], want[k], err_msg=k)


def test_jax_cache_entries_changed_since_written_are_removed(tmp_path):
    import time

    from iapf_jax.cache import DIGESTS, check_entries

    entry = tmp_path / "jit_f-abc-cache"

    def write(data: bytes, age: float = 60.0) -> None:  # written `age` seconds ago
        entry.write_bytes(data)
        t = time.time() - age
        os.utime(entry, (t, t))

    write(b"native code")
    assert check_entries(tmp_path) == 0 and entry.exists() and DIGESTS in {p.name for p in tmp_path.iterdir()}
    assert check_entries(tmp_path) == 0 and entry.exists()  # unchanged: kept (size and time match, no hash)
    write(b"native cod3", age=0.0)  # one byte changed just now: maybe being written, left for the next check
    assert check_entries(tmp_path) == 0 and entry.exists()
    assert check_entries(tmp_path, record_only=True) == 0 and entry.exists()  # an exit records no new digest
    write(b"native cod3", age=30.0)
    assert check_entries(tmp_path) == 1 and not entry.exists()
    write(b"")  # an old empty entry (a full disk) goes
    assert check_entries(tmp_path) == 1 and not entry.exists()
    (tmp_path / DIGESTS).write_text("{not json")  # a damaged record is started afresh, nothing removed
    write(b"other code")
    assert check_entries(tmp_path) == 0 and entry.exists()


def test_a_damaged_jax_cache_entry_in_a_valid_stream_is_compiled_again(tmp_path):
    """A byte changed inside the machine code of an entry's zlib stream (it decompresses and parses fine, so
    JAX would load it and run it: an LLVM ERROR abort, or wrong code): the next process removes the entry
    and compiles it again."""
    import subprocess
    import sys
    import zlib

    env = {**os.environ, "IAPF_CACHE_DIR": str(tmp_path), "XLA_FLAGS": ""}
    env.pop("IAPF_NO_CACHE", None)
    argv = [sys.executable, "-m", "iapf_jax.cli", "run", str(config_dir() / "e1.toml"), "--json"]
    first = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    damaged = {}
    for p in tmp_path.rglob("*-cache"):
        raw = bytearray(zlib.decompress(p.read_bytes()))
        at = raw.find(b"\x7fELF")
        if at < 0:
            continue
        raw[at + 200] ^= 0xFF  # inside the object code, the protobuf around it intact
        damaged[p] = zlib.compress(bytes(raw))
        p.write_bytes(damaged[p])
        os.utime(p, (p.stat().st_mtime - 60, p.stat().st_mtime - 60))  # damaged a minute ago, not being written
    assert damaged
    again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout == first.stdout
    assert all(not p.exists() or p.read_bytes() != bad for p, bad in damaged.items())  # none left to run
