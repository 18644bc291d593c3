"""Reliability, third round: no bad margin or radius ever reaches, wrong-typed input is refused by name,
no silent precision change, outputs checked before the work, stale temporary folders removed.

Each test failed before its fix.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_reliability import _interrupted, _one_line, _sweep  # the first rounds' helpers (tests/ is on sys.path)

import iapf_jax as ia
from iapf_jax.cli import main
from iapf_jax.io.config import config_dir
from iapf_jax.io.suite import remove_stale_folders

E1 = str(config_dir() / "e1.toml")


@pytest.fixture(scope="module")
def e1():
    return ia.load_config(E1, jnp.float64)


@pytest.mark.parametrize("margin", [float("nan"), -1.0, float("-inf"), float("inf"), "0.1", True])
def test_a_bad_portfolio_margin_is_refused(margin):
    with pytest.raises(ValueError, match="margin must be a finite number >= 0"):
        ia.PortfolioOptions(margin=margin)


@pytest.mark.parametrize("field", ["top", "size", "passes"])
def test_portfolio_counts_must_be_integers(field):
    with pytest.raises(ValueError, match=f"{field} must be an integer"):
        ia.PortfolioOptions(**{field: 2.5})
    assert getattr(ia.PortfolioOptions(**{field: np.int64(4)}), field) == 4


@pytest.mark.parametrize("field", ["robot_radius", "obstacle_radius"])
def test_a_hand_built_env_with_a_bad_radius_never_reaches(e1, field):
    def env_with(value):
        return e1.env._replace(**{field: jnp.full(jnp.shape(getattr(e1.env, field)), value, jnp.float64)})

    opts = ia.Options(max_steps=e1.max_steps)
    # NaN: the collision test cannot be made, so the run stops INVALID (the contract for non-finite input)
    res = ia.plan(e1.start, e1.params, env_with(np.nan), opts)
    assert int(res.status) == ia.Status.INVALID
    batch = ia.plan_batch(jnp.tile(e1.start, (2, 1)), e1.params, env_with(np.nan), opts)
    assert batch.status.tolist() == [ia.Status.INVALID] * 2
    # negative: refused at the door (it would weaken the collision test)
    with pytest.raises(ValueError, match=f"env.{field} must be >= 0"):
        ia.plan(e1.start, e1.params, env_with(-0.1), opts)
    with pytest.raises(ValueError, match=f"env.{field} must be >= 0"):
        ia.plan_batch(jnp.tile(e1.start, (2, 1)), e1.params, env_with(-0.1), opts)


def test_a_nan_radius_inside_a_trace_stops_the_run_invalid(e1):
    # inside a user's jit the values cannot be checked at the door: the run must not report reached
    opts = ia.Options(max_steps=e1.max_steps)

    @jax.jit
    def run(robot):
        return ia.plan(e1.start, e1.params, e1.env._replace(robot_radius=robot), opts)

    assert int(run(jnp.float64(np.nan)).status) == ia.Status.INVALID
    assert int(run(jnp.float64(0.0)).status) == ia.Status.REACHED


def test_plan_takes_a_list_and_refuses_wrong_types_by_name(e1):
    opts = ia.Options(max_steps=e1.max_steps)
    listed = ia.plan([float(e1.start[0]), float(e1.start[1])], e1.params, e1.env, opts)
    same = ia.plan(e1.start, e1.params, e1.env, opts)
    assert int(listed.status) == int(same.status) and int(listed.steps) == int(same.steps)
    with pytest.raises(ValueError, match="options must be an iapf_jax.Options, got NoneType"):
        ia.plan(e1.start, e1.params, e1.env, None)
    with pytest.raises(ValueError, match="rules must be an iapf_jax.planner.Rules"):
        ia.plan(e1.start, e1.params, e1.env, opts, rules="v")
    with pytest.raises(ValueError, match="options must be an iapf_jax.Options"):
        ia.plan_batch(jnp.tile(e1.start, (2, 1)), e1.params, e1.env, {"max_steps": 10})
    with pytest.raises(ValueError, match="start must be numbers"):
        ia.plan(["a", "b"], e1.params, e1.env)


@pytest.mark.parametrize("valid", [-1, 5, 2.5])
def test_plan_batch_refuses_a_valid_count_out_of_range(e1, valid):
    with pytest.raises(ValueError, match="valid must be"):
        ia.plan_batch(jnp.tile(e1.start, (4, 1)), e1.params, e1.env, ia.Options(max_steps=50), valid=valid)


def test_portfolio_refuses_bad_starts_with_its_own_shape_and_advice():
    env = ia.make_env([10.0, 0.0], [[5.0, 0.0, 1.0]], dtype=jnp.float64)
    for starts in (np.zeros((0, 2)), np.zeros(3), np.zeros((2, 3))):
        with pytest.raises(
            ValueError, match=rf"plan_portfolio: starts must have shape \(2,\) or \(W, 2\).*{starts.shape}"
        ):
            ia.plan_portfolio(starts, env)
    with pytest.raises(ValueError, match="env holds 3 worlds for 2 starts"):
        ia.plan_portfolio(np.zeros((2, 2)), ia.stack_envs([env] * 3))
    with pytest.raises(ValueError, match="settings must be a PortfolioOptions"):
        ia.plan_portfolio(np.zeros(2), env, settings={"margin": 0.1})


@pytest.mark.parametrize("dtype", [np.float16, np.int32, "bfloat16"])
def test_a_sweep_refuses_a_dtype_it_does_not_run_in(e1, dtype):
    with pytest.raises(ia.sweep.SweepError, match="dtype must be float32 or float64"):
        ia.run_sweep(e1, ia.SweepSpec(axes=(ia.Grid("xi", (0.1,)),)), dtype=dtype)


def test_a_half_precision_start_says_so():
    p = ia.load_paper_problems(dtype=jnp.float32)[0]
    with pytest.warns(ia.planner.PrecisionWarning, match="float16.*cast it to float32 or float64"):
        ia.plan(jnp.asarray(p.start, jnp.float16), p.params, p.env, ia.Options(max_steps=50))


def test_float64_sweep_without_x64_is_refused(e1, tmp_path):
    import subprocess
    import sys

    code = (
        "import numpy as np, iapf_jax as ia\n"
        "p = ia.load_paper_problems()[0]\n"
        "try:\n"
        "    ia.run_sweep(p, ia.SweepSpec(axes=(ia.Grid('xi', (0.1,)),)), dtype=np.float64)\n"
        "except ia.sweep.SweepError as e:\n"
        "    print('refused:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, check=True)
    assert "refused: dtype float64 needs JAX's x64 mode" in out.stdout


def test_reproduce_checks_its_output_folder_before_planning(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    err = _one_line(capsys, ["reproduce", "--out", str(blocker / "out")])
    assert "cannot create a folder there" in err
    if os.geteuid() != 0:  # root writes into a read-only folder anyway
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            assert "is not a writable folder" in _one_line(capsys, ["reproduce", "--out", str(ro)])
        finally:
            ro.chmod(0o755)


@pytest.mark.parametrize("argv, what", [(["--seed", str(10**29)], "--seed"), (["--sides", "100000000"], "--sides")])
def test_suite_generate_refuses_huge_seeds_and_sides(tmp_path, capsys, argv, what):
    base = [
        "suite",
        "generate",
        "--family",
        "clutter_low",
        "--n",
        "1",
        "--seed",
        "0",
        "--out",
        str(tmp_path / "s"),
        "--no-shortest",
    ]
    err = _one_line(capsys, base + argv)
    assert what in err and "<=" in err
    with pytest.raises(ValueError, match="2\\^63"):
        ia.worlds.generate_world("clutter_low", 2**63, 0)


def test_a_killed_suite_generation_leaves_nothing_the_next_run_keeps(tmp_path, capsys):
    out = tmp_path / "suite"
    dead = tmp_path / ".suite.tmp-999999999"  # no such process
    (dead / "worlds").mkdir(parents=True)
    (dead / "worlds" / "w.toml").write_text("x")
    live = tmp_path / ".suite.tmp-1"  # init: alive, another run's
    live.mkdir()
    other = tmp_path / ".other.tmp-999999999"  # another suite's
    other.mkdir()
    assert (
        main(
            [
                "suite",
                "generate",
                "--family",
                "clutter_low",
                "--n",
                "2",
                "--seed",
                "0",
                "--out",
                str(out),
                "--no-shortest",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert not dead.exists() and live.exists() and other.exists()
    assert len(list((out / "worlds").iterdir())) == 2
    assert remove_stale_folders(tmp_path / "other") == [other] and not other.exists()


def test_best_without_a_path_reports_where_its_run_ended(tmp_path, capsys):
    # a goal sealed in a ring of discs: no gain set reaches it, and the runs go somewhere
    import json

    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = [[float(5 + 1.2 * np.cos(a)), float(5 + 1.2 * np.sin(a)), 0.35] for a in angles]
    lines = ["[env]", "start = [0.0, 5.0]", "goal = [5.0, 5.0]", f"obstacles = {ring}", "", "[params]"]
    lines += [
        "xi = 0.15",
        "eta = 2.0",
        "r = 4.0",
        "m = 0.1",
        "n_aux = 3.0",
        "c = 0.05",
        "tol = 0.01",
        "max_steps = 800",
    ]
    cfg = tmp_path / "sealed.toml"
    cfg.write_text("\n".join(lines) + "\n")
    assert main(["run", str(cfg), "--planner", "best", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["status"] != "reached" and row["steps"] > 0
    assert row["final"] != [0.0, 5.0]  # not the start: the run moved
    opts = dataclasses.replace(ia.portfolio.PORTFOLIO_OPTIONS, max_steps=800)  # as the CLI runs the config
    # one world of a batch, as the CLI lays it out, in best's default precision (float32)
    env = ia.stack_envs([ia.load_config(cfg, jnp.float32).env])
    res = ia.plan_portfolio(jnp.asarray([[0.0, 5.0]], jnp.float32), env, options=opts, tol=[0.01])
    assert res.final.shape == (1, 3, 2) and np.allclose(row["final"], res.final[0, 0])


def test_a_byte_flipped_inside_a_part_is_caught_on_resume(tmp_path, capsys, interrupt_sweep):
    import pyarrow as pa
    import pyarrow.parquet as pq

    ref, out, parts = _interrupted(tmp_path, interrupt_sweep)
    first = sorted(parts.glob("chunk-*.parquet"))[0]
    data = first.read_bytes()
    good = pq.read_table(first)

    def flipped(i):
        d = bytearray(data)
        d[i] ^= 0xFF
        return bytes(d)

    def silently_wrong(i):  # read without the checksums, the flip gives other rows, not an error
        try:
            return not pq.read_table(pa.BufferReader(flipped(i))).equals(good)
        except (OSError, pa.ArrowInvalid):
            return False

    at = next(i for i in range(4, len(data) // 2) if silently_wrong(i))  # a byte of the data, footer intact
    first.write_bytes(flipped(at))
    assert pq.read_metadata(first).num_rows == 2  # the footer alone does not show it
    capsys.readouterr()
    assert main(_sweep(out, "--resume")) == 0
    assert "1 damaged part(s)" in capsys.readouterr().err
    assert pq.read_table(out).equals(pq.read_table(ref))


def test_a_damaged_dataset_is_never_complete(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(_sweep(out, "--format", "dataset")) == 0
    parts = sorted(out.glob("*.parquet"))
    parts[1].unlink()  # a part deleted from the finished dataset
    capsys.readouterr()
    err = _one_line(capsys, _sweep(out, "--format", "dataset", "--resume"))
    assert "damaged" in err and "drop --resume" in err
    err = _one_line(capsys, ["plot", str(out), "--x", "xi", "--y", "start_y", "--out", str(tmp_path / "h.png")])
    assert "damaged results dataset: 1 part(s) missing" in err
    assert main(_sweep(out, "--format", "dataset")) == 0  # run again: whole
    capsys.readouterr()
    first = sorted(out.glob("*.parquet"))[0]
    first.write_bytes(first.read_bytes()[:60])  # truncated
    err = _one_line(capsys, _sweep(out, "--format", "dataset", "--resume"))
    assert "damaged" in err
    assert "unreadable" in _one_line(
        capsys, ["plot", str(out), "--x", "xi", "--y", "start_y", "--out", str(tmp_path / "h.png")]
    )


@pytest.mark.parametrize("reply", [None, b"SSH-2.0-OpenSSH_9.2\r\n", b"HTTP/1.1 200 OK\r\n\r\n", b""])
def test_a_scheduler_address_that_is_not_dask_fails_fast_with_one_line(tmp_path, capsys, monkeypatch, reply):
    # loopback only: a port this test opens itself, which never answers (None), answers another protocol,
    # or closes at once (b"")
    import socket
    import threading
    import time

    pytest.importorskip("distributed")
    from iapf_jax import cluster

    monkeypatch.setattr(cluster, "PROBE_S", 1.0)
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    held = []

    def serve():
        try:
            conn, _ = server.accept()
        except OSError:
            return
        held.append(conn)
        if reply is not None:
            conn.sendall(reply)
            if not reply:
                conn.close()

    threading.Thread(target=serve, daemon=True).start()
    t = time.monotonic()
    argv = [
        "sweep",
        E1,
        "--set",
        "xi=0.2",
        "--scheduler",
        f"tcp://127.0.0.1:{port}",
        "--out",
        str(tmp_path / "o.parquet"),
    ]
    err = _one_line(capsys, argv)
    assert time.monotonic() - t < 20
    assert f"no Dask scheduler answers at tcp://127.0.0.1:{port}" in err
    assert not (tmp_path / "o.parquet.parts").exists()
    server.close()
    for c in held:
        c.close()


@pytest.mark.parametrize("state", ["parts whole", "parts whole, old aside", "renamed, old left", "old aside only"])
def test_a_dataset_sweep_killed_in_its_last_renames_is_finished_by_the_next_command(tmp_path, capsys, state):
    """Each state a kill inside the dataset's final renames can leave (store._become_dataset): the next
    command finishes or restores it, never advising to delete everything, never hiding the old dataset."""
    import shutil

    from iapf_jax.io.tables import read_table

    out = tmp_path / "ds"
    assert main(_sweep(out, "--format", "dataset")) == 0
    want = read_table(out)[0]
    parts, old = tmp_path / "ds.parts", tmp_path / ".ds.old-999999999"  # a pid no process has
    if state.startswith("parts whole"):  # killed after step 1: the parts folder is the whole dataset
        shutil.copytree(out, parts)
        if state == "parts whole, old aside":  # ... and after step 2: the older dataset moved aside
            os.rename(out, old)
    elif state == "renamed, old left":  # killed after step 3: the older one not yet removed
        shutil.copytree(out, old)
    else:  # the older dataset moved aside, the new parts not whole: it comes back
        os.rename(out, old)
    capsys.readouterr()
    assert main(_sweep(out, "--format", "dataset", "--resume")) == 0
    err = capsys.readouterr().err
    assert ("finished" in err or "restored" in err) if state != "renamed, old left" else "delete" not in err
    assert not parts.exists() and not old.exists()
    assert read_table(out)[0].equals(want)


def test_a_full_disk_during_suite_generation_names_the_suite_and_keeps_nothing(tmp_path, capsys, monkeypatch):
    import errno
    from pathlib import Path

    real = Path.write_text
    calls = []

    def full(self, *a, **k):  # the second world's file finds the disk full; the OSError names no file, as write()'s
        calls.append(self)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", full)
    out = tmp_path / "suite"
    argv = ["suite", "generate", "--family", "clutter_low", "--n", "3", "--seed", "0", "--out", str(out)]
    err = _one_line(capsys, [*argv, "--no-shortest"])
    assert "No space left on device" in err and str(out) in err and "nothing kept" in err
    assert len(calls) == 2 and not out.exists() and list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- fuzz, third round: the new surfaces
# Whatever the input or the damage: exit 0 with the right result, or one line (exit 2, or 1 where a run
# failed); never a traceback, never a wrong result counted.

_ARG = st.one_of(
    st.integers(-3, 6).map(str),
    st.sampled_from(["0", "1000001", str(2**63 - 1), str(2**63), str(-(2**63)), str(10**29), "1e3", "", "nan", "x"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def _settings(examples: int):
    return settings(max_examples=examples, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _ends_well(capsys, argv, codes=(0, 2)) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    assert code in codes and "Traceback" not in err, (code, err)
    if code:
        assert err.startswith("iapf: error: ") and err.count("\n") == 1, err
    return code, out, err


@_settings(30)
@given(
    n=_ARG,
    seed=_ARG,
    sides=st.one_of(st.none(), _ARG),
    radius=st.one_of(st.none(), _ARG),
    families=st.lists(
        st.sampled_from(["clutter_low", "wall_gap", "cup", "all", "nope", "", "cup,wall_gap"]), min_size=1, max_size=2
    ),
)
def test_fuzz_suite_generation(tmp_path_factory, capsys, n, seed, sides, radius, families):
    from iapf_jax.io.suite import read_suite

    folder = tmp_path_factory.mktemp("suite")
    out = folder / "s"
    argv = ["suite", "generate", "--n", n, "--seed", seed, "--out", str(out), "--no-shortest", "--no-progress"]
    argv += [x for f in families for x in ("--family", f)]
    argv += ["--sides", sides] * (sides is not None) + ["--robot-radius", radius] * (radius is not None)
    code, _, _ = _ends_well(capsys, argv)
    assert [p.name for p in folder.iterdir()] == (["s"] if code == 0 else [])  # no temporary folder left
    if code == 0:
        worlds, cols = read_suite(out)
        assert len(worlds) == len(cols["file"]) >= int(n) >= 1


@pytest.fixture(scope="module")
def sweep_made(tmp_path_factory):
    """(a whole sweep's table, an interrupted sweep's parts folder, a finished dataset), made once."""
    import pyarrow.parquet as pq

    from iapf_jax import sweep as sw

    folder = tmp_path_factory.mktemp("made")
    ref = folder / "ref.parquet"
    assert main(_sweep(ref)) == 0
    real = sw.iter_chunks

    def killed(*a, **k):
        for i, item in enumerate(real(*a, **k)):
            if i == 2:
                raise KeyboardInterrupt
            yield item

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sw, "iter_chunks", killed)
        assert main(_sweep(folder / "out.parquet")) == 130
    assert main(_sweep(folder / "ds", "--format", "dataset")) == 0
    return pq.read_table(ref), folder / "out.parquet.parts", folder / "ds"


def _damage(path, op: str, at: float) -> None:
    data = path.read_bytes()
    k = min(int(at * len(data)), len(data) - 1)
    if op == "flip":
        path.write_bytes(data[:k] + bytes([data[k] ^ 0xFF]) + data[k + 1 :])
    elif op == "truncate":
        path.write_bytes(data[:k])
    elif op == "zero":
        path.write_bytes(b"")
    elif op == "append":
        path.write_bytes(data + b"\0garbage")
    else:
        path.unlink()


_DAMAGE = dict(
    op=st.sampled_from(["flip", "truncate", "zero", "append", "delete"]), at=st.floats(0, 1), which=st.integers(0, 10)
)


@_settings(20)
@given(**_DAMAGE, dataset=st.booleans())
def test_fuzz_damaged_parts_and_datasets(tmp_path_factory, capsys, sweep_made, op, at, which, dataset):
    import shutil

    from iapf_jax.io.tables import read_table

    ref, parts, ds = sweep_made
    folder = tmp_path_factory.mktemp("damaged")
    out = folder / ("ds" if dataset else "out.parquet")
    if dataset:
        shutil.copytree(ds, out)
        files = sorted(out.glob("*.parquet"))
    else:
        shutil.copytree(parts, folder / "out.parquet.parts")
        files = sorted((folder / "out.parquet.parts").glob("chunk-*.parquet"))
    _damage(files[which % len(files)], op, at)
    if dataset:
        plotted = ["plot", str(out), "--x", "xi", "--y", "start_y", "--out", str(folder / "h.png")]
        code, _, _ = _ends_well(capsys, plotted)
        if code == 0:  # drawn: then the dataset must be whole
            assert read_table(out)[0].equals(ref)
    code, _, _ = _ends_well(capsys, _sweep(out, "--resume", *(["--format", "dataset"] if dataset else [])))
    if code == 0:
        assert read_table(out)[0].equals(ref)


_JSON = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=False), st.text(max_size=4)),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=6,
)


@_settings(20)
@given(
    key=st.sampled_from(["precision", "configs", "options", "axes", "version", "nope"]),
    value=_JSON,
    paths=st.booleans(),
)
def test_fuzz_plot_metadata(tmp_path_factory, capsys, sweep_made, key, value, paths):
    import json as _json

    import pyarrow.parquet as pq

    from iapf_jax.io.tables import META_KEY

    table = sweep_made[0]
    meta = _json.loads(table.schema.metadata[META_KEY])
    meta[key] = value
    folder = tmp_path_factory.mktemp("meta")
    path = folder / "t.parquet"
    pq.write_table(table.replace_schema_metadata({**table.schema.metadata, META_KEY: _json.dumps(meta)}), path)
    if paths:
        argv = ["plot", str(path), "--kind", "paths", "--config", E1, "--rows", "0,3", "--out", str(folder / "p.png")]
    else:
        argv = ["plot", str(path), "--x", "xi", "--y", "start_y", "--out", str(folder / "h.png")]
    code, _, _ = _ends_well(capsys, argv)
    assert (code == 0) == any(p.suffix == ".png" for p in folder.iterdir())


@_settings(12)
@given(
    margin=st.one_of(st.none(), _ARG, st.floats(0, 0.5).map(repr)),
    radius=st.one_of(st.none(), st.sampled_from([0.0, 0.05, 0.3, -0.1, float("nan"), 1e9])),
    obstacles=st.lists(
        st.tuples(st.floats(1, 9), st.floats(3, 7), st.one_of(st.floats(0, 0.8), st.just(float("nan")))), max_size=5
    ),
)
def test_fuzz_best_inputs(tmp_path_factory, capsys, margin, radius, obstacles):
    import math

    from test_reliability import _strict_json

    lines = ["[env]", "start = [0.0, 5.0]", "goal = [10.0, 5.0]"]
    lines.append("obstacles = [" + ", ".join(f"[{x!r}, {y!r}, {r!r}]" for x, y, r in obstacles) + "]")
    if radius is not None:
        lines.append(f"robot_radius = {radius!r}")
    lines += ["[params]", "max_steps = 2000"]
    cfg = tmp_path_factory.mktemp("best") / "w.toml"
    cfg.write_text("\n".join(lines) + "\n")
    argv = ["run", str(cfg), "--planner", "best", "--json"] + ["--margin", margin] * (margin is not None)
    code, out, _ = _ends_well(capsys, argv)
    if code == 0:
        row = _strict_json(out.strip())
        if row["status"] == "reached":
            m = float(margin) if margin is not None else ia.PortfolioOptions().margin
            if row["min_clearance"] is None:  # inf, as strict JSON writes it: nothing to keep clear of
                assert not obstacles, row
            else:
                assert math.isfinite(row["min_clearance"]) and row["min_clearance"] >= m - 1e-9, row
            assert row["length"] is not None and math.isfinite(row["length"])


@_settings(5)
@given(**_DAMAGE)
def test_fuzz_the_cache(tmp_path_factory, op, at, which):
    """A damaged file anywhere in the cache folder (JAX's entries, the program store, the digests): the next
    fresh process gives the same answer."""
    import subprocess
    import sys

    folder = tmp_path_factory.mktemp("cache")
    env = {**os.environ, "IAPF_CACHE_DIR": str(folder), "XLA_FLAGS": ""}
    env.pop("IAPF_NO_CACHE", None)
    argv = [sys.executable, "-m", "iapf_jax.cli", "run", E1, "--json"]
    first = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.stat().st_size > 0)
    _damage(files[which % len(files)], op, at)
    again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "Traceback" not in again.stderr, again.stderr[-2000:]
    assert again.stdout == first.stdout
