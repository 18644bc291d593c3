"""A broken run is never a success; bad input is refused at the door (each case failed before its fix)."""

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import iapf_jax as ia
from iapf_jax.cli import main
from iapf_jax.io.config import config_dir

CFG = config_dir()
E1 = str(CFG / "e1.toml")


def _strict_json(line: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(line, parse_constant=refuse)


def _one_line(capsys, argv, code=2) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err.startswith("iapf: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def _config(tmp_path, name="c.toml", **params) -> Path:
    base = {"xi": 0.15, "eta": 2.0, "r": 4.0, "m": 0.1, "n_aux": 3.0, "c": 0.01, "tol": 0.01, "max_steps": 300}
    base.update(params)
    lines = ["[env]", "start = [0.0, 5.0]", "goal = [10.0, 5.0]", "obstacles = [[5.0, 5.0]]", "", "[params]"]
    lines += [f"{k} = {v}" for k, v in base.items()]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------- 1. non-finite runs


@pytest.fixture(scope="module")
def e1():
    return ia.load_config(E1, jnp.float64)


@pytest.mark.parametrize("loop", ["while", "scan", "checkpointed"])
@pytest.mark.parametrize("field", ["eta", "xi", "c"])
def test_nan_gain_is_invalid_not_reached(e1, loop, field):
    opts = ia.Options(max_steps=300, loop=loop)
    res = ia.plan(e1.start, e1.params._replace(**{field: jnp.asarray(jnp.nan)}), e1.env, opts)
    assert int(res.status) == ia.Status.INVALID
    assert not np.isfinite(float(res.e_rg))


def test_non_finite_start_goal_and_overflow_are_invalid(e1):
    opts = ia.Options(max_steps=300)
    for start, env, params in (
        (jnp.asarray([jnp.inf, 5.0]), e1.env, e1.params),
        (e1.start, e1.env._replace(goal=jnp.asarray([jnp.nan, 5.0])), e1.params),
        (e1.start, e1.env, e1.params._replace(xi=jnp.asarray(1e308))),  # the attraction overflows
    ):
        assert int(ia.plan(start, params, env, opts).status) == ia.Status.INVALID


def test_nan_lane_of_a_batch_is_invalid_and_the_others_unchanged(e1):
    eta = jnp.asarray([2.0, jnp.nan, 2.0, 2.0])
    starts = jnp.tile(e1.start, (4, 1))
    opts = ia.Options(max_steps=e1.max_steps)
    for engine in ("pool", "vmap"):
        res = ia.plan_batch(starts, e1.params._replace(eta=eta), e1.env, opts, engine=engine)
        assert res.status.tolist() == [1, ia.Status.INVALID, 1, 1]
        assert np.asarray(res.steps)[[0, 2, 3]].tolist() == [1072] * 3


def test_cli_refuses_what_overflows_the_precision(tmp_path, capsys):
    cfg = _config(tmp_path, xi=1e39)
    err = _one_line(capsys, ["run", str(cfg), "--precision", "float32"])
    assert "params.xi" in err and "overflows float32" in err
    err = _one_line(capsys, ["sweep", E1, "--set", "xi=1e39,0.15", "--out", str(tmp_path / "s.parquet")])
    assert "overflows float32" in err and not (tmp_path / "s.parquet.parts").exists()
    _one_line(capsys, ["run", str(_config(tmp_path, "big.toml", xi="1" + "0" * 400))])  # a 400-digit integer


def test_huge_starts_never_reach_and_json_stays_strict(tmp_path, capsys):
    out = tmp_path / "s.parquet"
    argv = ["sweep", E1, "--set", "start_x=-1e308:1e308:3", "--precision", "float64", "--max-steps", "50"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    table = pq.read_table(out).to_pydict()
    extreme = [s for x, s in zip(table["start_x"], table["status"]) if abs(x) > 1e300]
    assert len(extreme) == 2 and "reached" not in extreme
    capsys.readouterr()
    cfg = _config(tmp_path, xi=1e308)
    assert main(["run", str(cfg), "--json"]) == 0
    row = _strict_json(capsys.readouterr().out.strip())
    assert row["status"] == "invalid" and row["e_rg"] is None


# ---------------------------------------------------------------- 2. shapes at the door


def test_make_env_reads_xyr_rows_and_refuses_bad_shapes():
    env = ia.make_env([10, 5], [[5, 5, 0.5], [3, 7, 0.3]])
    assert env.obstacles.shape == (2, 2) and np.allclose(env.obstacle_radius, [0.5, 0.3])
    for obstacles, words in (([[5, 5, -1.0]], "obstacle_radius must be >= 0"), ([[1, 2, 3, 4]], "shape (N, 2)")):
        with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
            ia.make_env([10, 5], obstacles)
    with pytest.raises(ValueError, match="goal must have shape"):
        ia.make_env([10, 5, 1], [])


@pytest.mark.parametrize("start", [[1.0], [0.0, 5.0, 1.0], [[0.0, 5.0]]])
def test_plan_refuses_a_start_that_is_not_one_point(e1, start):
    with pytest.raises(ValueError, match="start must have shape"):
        ia.plan(jnp.asarray(start), e1.params, e1.env)


def test_plan_refuses_batched_gains_and_names_plan_batch(e1):
    with pytest.raises(ValueError, match="params.xi.*plan_batch"):
        ia.plan(e1.start, e1.params._replace(xi=jnp.ones(3)), e1.env)
    with pytest.raises(ValueError, match="starts must have shape"):
        ia.plan_batch(e1.start, e1.params, e1.env)
    with pytest.raises(ValueError, match="obstacle_radius"):
        ia.path_metrics(e1.start, e1.params, e1.env._replace(obstacle_radius=jnp.zeros(3)))


# ---------------------------------------------------------------- 3. limits


@pytest.mark.parametrize(
    "kw", [{"max_steps": 2**31}, {"max_steps": 2.5}, {"max_steps": True}, {"trap_ratio": -1}, {"trap_window": 0}]
)
def test_options_refuse_out_of_range_settings(kw):
    with pytest.raises(ValueError):
        ia.Options(**kw)


def test_limits_are_refused_up_front(tmp_path, capsys):
    _one_line(capsys, ["run", str(_config(tmp_path, max_steps=2**31))])
    _one_line(capsys, ["run", str(_config(tmp_path, "b.toml", max_steps=10**30))])
    out = str(tmp_path / "s.parquet")
    huge = ["--set", "xi=0:1:1000000", "--set", "m=0:1:1000000", "--set", "eta=0:1:1000000"]
    err = _one_line(capsys, ["sweep", E1, *huge, "--out", out])
    assert "limit" in err and "--max-runs" in err
    err = _one_line(capsys, ["sweep", E1, "--random", "xi=0.1:0.2", "--samples", str(10**12), "--out", out])
    assert "limit" in err
    _one_line(capsys, ["sweep", E1, "--set", "xi=0.1", "--seed", "-1", "--out", out])
    _one_line(capsys, ["sweep", E1, "--random", "start_x=-1e308:1e308", "--samples", "2", "--out", out])
    assert not Path(out + ".parts").exists()


def test_plot_of_a_long_step_limit_records_only_the_run(tmp_path, capsys):
    png = tmp_path / "p.png"
    assert main(["run", str(_config(tmp_path, max_steps=10**9)), "--plot", str(png), "--json"]) == 0
    row = _strict_json(capsys.readouterr().out.strip())
    assert row["status"] == "reached" and row["steps"] == 1072 and png.stat().st_size > 1000
    res = ia.plan_path(*_problem_args(tmp_path))
    assert res.trajectory.shape == (1073, 2) and res.forces.shape == (1072, 4)


def _problem_args(tmp_path):
    p = ia.load_config(_config(tmp_path, "p.toml", max_steps=10**9), jnp.float64)
    return p.start, p.params, p.env, ia.Options(max_steps=p.max_steps)


# ---------------------------------------------------------------- 5. the sweep store


def _sweep(out, *extra):
    return ["sweep", E1, "--set", "xi=0.15,0.3", "--set", "start_y=4:6:3", "--chunk", "2", "--max-steps", "400",
            "--no-progress", "--out", str(out), *extra]  # fmt: skip


def _interrupted(tmp_path, interrupt_sweep) -> tuple[Path, Path, Path]:
    """(a whole sweep's table, the output of the same sweep killed after 2 chunks, its parts folder)."""
    ref = tmp_path / "ref.parquet"
    assert main(_sweep(ref)) == 0
    out = tmp_path / "out.parquet"
    interrupt_sweep(2)
    assert main(_sweep(out)) == 130
    interrupt_sweep()
    return ref, out, Path(str(out) + ".parts")


def test_damaged_parts_are_run_again_on_resume(tmp_path, capsys, interrupt_sweep):
    ref, out, parts = _interrupted(tmp_path, interrupt_sweep)
    first, second = sorted(parts.glob("chunk-*.parquet"))
    first.write_bytes(b"")  # 0 bytes
    second.write_bytes(second.read_bytes()[:100])  # truncated
    (parts / ".chunk-000004.tmp-999999999.parquet").write_bytes(b"half")  # a killed write
    capsys.readouterr()
    assert main(_sweep(out, "--resume")) == 0
    assert "2 damaged part(s)" in capsys.readouterr().err
    assert pq.read_table(out).equals(pq.read_table(ref))
    assert not parts.exists()


def test_a_folder_without_parts_does_not_block_the_corrected_command(tmp_path, capsys):
    out = tmp_path / "out.parquet"
    parts = Path(str(out) + ".parts")
    parts.mkdir()
    (parts / "manifest.json").write_text('{"version": 2, "spec": "something else"}')
    assert main(_sweep(out)) == 0
    assert not parts.exists() and out.exists()


def test_resume_of_a_finished_sweep_does_not_recompute(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out.parquet"
    assert main(_sweep(out)) == 0
    from iapf_jax import sweep as sw

    monkeypatch.setattr(sw, "iter_chunks", None)  # any run would fail
    capsys.readouterr()
    assert main(_sweep(out, "--resume")) == 0
    assert "already complete" in capsys.readouterr().err
    assert main(["sweep", E1, "--set", "xi=0.2", "--out", str(out), "--resume"]) == 2


def test_resume_accepts_the_same_path_spelled_differently(tmp_path, capsys, monkeypatch, interrupt_sweep):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "x.toml").write_text(Path(E1).read_text())

    argv = ["sweep", "--set", "xi=0.15,0.3", "--max-steps", "100", "--chunk", "1", "--out", "o.parquet"]
    interrupt_sweep(1)
    assert main([*argv[:1], "./cfg/x.toml", *argv[1:]]) == 130
    interrupt_sweep()
    assert main([*argv[:1], "cfg/x.toml", *argv[1:], "--resume"]) == 0


# ---------------------------------------------------------------- 6, 7. one line, exit 2


def test_plot_of_an_empty_table_and_malformed_metadata(tmp_path, capsys):
    out = tmp_path / "t.parquet"
    assert main(_sweep(out)) == 0
    capsys.readouterr()
    table = pq.read_table(out)
    empty = tmp_path / "empty.parquet"
    pq.write_table(table.slice(0, 0), empty)
    _one_line(capsys, ["plot", str(empty), "--x", "xi", "--y", "start_y"])
    bad = tmp_path / "bad.parquet"
    pq.write_table(table.replace_schema_metadata({b"iapf_sweep": b"{not json"}), bad)
    _one_line(capsys, ["plot", str(bad), "--x", "xi", "--y", "start_y"])
    odd = tmp_path / "odd.parquet"
    pq.write_table(table.replace_schema_metadata({b"iapf_sweep": b'{"configs": 3, "options": 4}'}), odd)
    _one_line(capsys, ["plot", str(odd), "--kind", "paths", "--config", E1, "--rows", "0"])


def test_paths_plot_refuses_a_different_config(tmp_path, capsys):
    out = tmp_path / "t.parquet"
    assert main(_sweep(out)) == 0
    capsys.readouterr()
    other = _config(tmp_path, "e1.toml", xi=0.2)  # same name, other bytes
    err = _one_line(capsys, ["plot", str(out), "--kind", "paths", "--config", str(other), "--rows", "0"])
    assert "sha256" in err


def test_goal_inside_an_obstacle_is_refused(tmp_path, capsys):
    path = tmp_path / "g.toml"
    path.write_text(_config(tmp_path).read_text().replace("[[5.0, 5.0]]", "[[10.0, 5.0, 0.5]]"))
    assert "env.goal" in _one_line(capsys, ["run", str(path)])


# ---------------------------------------------------------------- 8. fuzz

_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(min_value=-(10**40), max_value=10**40),
    st.sampled_from([0, 1e-300, 1e39, -1e39, 3.5e38, 1e308]),
)
_TOML_VALUE = st.one_of(_NUMBERS, st.text(max_size=5), st.booleans(), st.lists(_NUMBERS, max_size=3))


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return json.dumps(v)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    edits=st.dictionaries(
        st.sampled_from(
            [
                "env.start",
                "env.goal",
                "env.obstacles",
                "params.xi",
                "params.eta",
                "params.r",
                "params.m",
                "params.c",
                "params.tol",
                "params.max_steps",
                "params.n_aux",
            ]
        ),  # fmt: skip
        _TOML_VALUE,
        max_size=3,
    ),
    axis=st.one_of(st.none(), st.text(alphabet="xietam_=0123456789.:,e-+ ", max_size=20)),
    precision=st.sampled_from(["float32", "float64"]),
)
def test_fuzz_configs_and_set_strings(tmp_path_factory, capsys, edits, axis, precision):
    """Whatever the config and --set string: exit 0 or 2, one line on error, strict JSON, no non-finite success."""
    table = {
        "env.start": [0.0, 5.0], "env.goal": [1.0, 5.0], "env.obstacles": [[0.5, 5.3]], "params.xi": 0.15,
        "params.eta": 0.01, "params.r": 1.0, "params.m": 0.1, "params.n_aux": 3.0, "params.c": 0.05,
        "params.tol": 0.05, "params.max_steps": 40,
    }  # fmt: skip
    table.update(edits)
    lines = ["[env]"] + [f"{k[4:]} = {_toml(v)}" for k, v in table.items() if k.startswith("env.")]
    lines += ["[params]"] + [f"{k[7:]} = {_toml(v)}" for k, v in table.items() if k.startswith("params.")]
    folder = tmp_path_factory.mktemp("fuzz")
    cfg = folder / "f.toml"
    cfg.write_text("\n".join(lines) + "\n")
    if axis is None:
        argv = ["run", str(cfg), "--json", "--precision", precision]
    else:
        argv = ["sweep", str(cfg), "--set", axis, "--precision", precision, "--max-steps", "40",
                "--no-progress", "--out", str(folder / "s.parquet")]  # fmt: skip
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        assert err.startswith("iapf: error: ") and err.count("\n") == 1, err
        return
    if axis is None:
        row = _strict_json(out.strip())
        numbers = [row["e_rg"], row["d_trav"], *row["final"]]
        assert row["status"] != "reached" or all(x is not None and math.isfinite(x) for x in numbers)
    else:
        t = pq.read_table(folder / "s.parquet").to_pydict()
        for s, e, x, y in zip(t["status"], t["e_rg"], t["final_x"], t["final_y"]):
            assert s != "reached" or all(math.isfinite(v) for v in (e, x, y))


# ---------------------------------------------------------------- 4. Ctrl-C


@pytest.mark.parametrize("delay", [0.2, 3.0])  # while JAX loads, and while it compiles or runs
def test_sigint_ends_the_command_with_one_line_and_130(tmp_path, delay):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "s.parquet"
    argv = [sys.executable, "-m", "iapf_jax.cli", "sweep", str(CFG / "e6.toml"), "--set", "xi=0.1:0.3:3000",
            "--chunk", "256", "--no-progress", "--out", str(out)]  # fmt: skip
    # started with SIGINT ignored (inherited through exec), as a background job of a shell script is
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    err = "".join(ln for ln in err.splitlines(True) if not ln.startswith("iapf: compiling "))  # the compile note
    assert proc.returncode == 130 and err == "iapf: interrupted\n", (proc.returncode, err)
    assert not out.exists()


def test_a_second_sweep_into_the_same_parts_is_refused_while_the_first_lives(tmp_path, capsys):
    import fcntl

    out = tmp_path / "out.parquet"
    parts = Path(str(out) + ".parts")
    parts.mkdir()
    (parts / "manifest.json").write_text("{}")
    (parts / "lock").write_text("4242")
    with open(parts / "lock") as held:  # a live writer holds the lock
        fcntl.flock(held, fcntl.LOCK_EX)
        err = _one_line(capsys, _sweep(out, "--resume"))
        assert "another sweep (pid 4242)" in err
    # released (as the kernel does for a killed writer): the next sweep takes it over
    assert main(_sweep(out, "--resume")) == 0 and out.exists()


def test_a_closed_stdout_ends_quietly_with_0(tmp_path):
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "iapf_jax.cli", "run", E1, E1, E1, "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    proc.stdout.close()  # `| head` that has read enough
    with proc.stderr:
        err = proc.stderr.read().decode()
    err = "".join(ln for ln in err.splitlines(True) if not ln.startswith("iapf: compiling "))  # the compile note
    assert proc.wait(timeout=120) == 0 and err == "", err


def test_tune_record_has_no_infinity_without_obstacles():
    from iapf_jax.cli.common import dumps
    from iapf_jax.cli.tune import _side

    res = ia.Result(
        status=np.asarray([1, 1]), steps=np.asarray([10, 12]), e_rg=np.asarray([0.0, 0.0]),
        d_trav=np.asarray([0.1, 0.12]), min_clearance=np.asarray([np.inf, np.inf]), final=np.zeros((2, 2)),
    )  # fmt: skip
    for n in (1, 2):
        side = _side(jax.tree.map(lambda x, n=n: x[:n], res), ia.Params(), ("xi",), n)
        assert _strict_json(dumps(side))["min_clearance"] is None


# ---------------------------------------------------------------- found by a second read


def test_more_refusals_up_front(tmp_path, capsys):
    out = str(tmp_path / "s.parquet")
    assert "random axis" in _one_line(capsys, ["sweep", E1, "--set", "xi=0:1:10000000000000", "--out", out])
    assert "--chunk" in _one_line(capsys, ["sweep", E1, "--set", "xi=0:1:10", "--chunk", str(2**21), "--out", out])
    many = ["--set", "xi=0:1:1001", "--set", "m=0:1:1000", "--chunk", "1"]
    assert "chunks" in _one_line(capsys, ["sweep", E1, *many, "--out", out])
    err = _one_line(capsys, ["run", str(_config(tmp_path, c=1e-50)), "--precision", "float32"])
    assert "params.c" in err and "rounds to 0" in err
    missing = tmp_path / "m.toml"
    missing.write_text("[env]\nstart = [0.0, 5.0]\ngoal = [10.0, 5.0]\nobstacles = []\n")
    assert f"{missing}: params: missing key" in _one_line(capsys, ["run", str(missing)])
    assert not Path(out + ".parts").exists()


def test_a_force_too_large_to_square_is_invalid(tmp_path, capsys):
    cfg = tmp_path / "big.toml"
    cfg.write_text(_config(tmp_path, xi=1e25).read_text().replace("[[5.0, 5.0]]", "[]"))
    assert main(["run", str(cfg), "--json", "--precision", "float32"]) == 0
    row = _strict_json(capsys.readouterr().out.strip())
    assert row["status"] == "invalid" and row["steps"] == 0


def test_options_take_numpy_numbers_and_json_takes_numpy_scalars():
    from iapf_jax.cli.common import dumps

    opts = ia.Options(max_steps=np.int64(10), trap_window=np.int32(5), trap_ratio=np.float32(0.5))
    assert opts == ia.Options(max_steps=10, trap_window=5, trap_ratio=0.5) and hash(opts) == hash(
        ia.Options(max_steps=10, trap_window=5, trap_ratio=0.5)
    )
    assert _strict_json(dumps({"a": np.float32(1.5), "b": np.int64(3), "c": np.float64("nan"), "d": np.bool_(1)})) == {
        "a": 1.5, "b": 3, "c": None, "d": True,
    }  # fmt: skip


def test_resume_of_a_finished_csv_says_why_it_cannot(tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(_sweep(out)) == 0
    capsys.readouterr()
    assert "keeps no record" in _one_line(capsys, _sweep(out, "--resume"))


def test_resume_accepts_an_absolute_path_for_a_relative_one(tmp_path, capsys, monkeypatch, interrupt_sweep):
    monkeypatch.chdir(tmp_path)
    Path("x.toml").write_text(Path(E1).read_text())
    argv = ["--set", "xi=0.15,0.3", "--max-steps", "100", "--chunk", "1", "--out", "o.parquet", "--no-progress"]
    interrupt_sweep(1)
    assert main(["sweep", "x.toml", *argv]) == 130
    interrupt_sweep()
    assert main(["sweep", str(tmp_path / "x.toml"), *argv, "--resume"]) == 0


def test_plot_refuses_metadata_with_an_unknown_method(tmp_path, capsys):
    out = tmp_path / "t.parquet"
    assert main(_sweep(out)) == 0
    capsys.readouterr()
    table = pq.read_table(out)
    meta = json.loads(table.schema.metadata[b"iapf_sweep"])
    meta["options"][0]["method"] = "nope"
    bad = tmp_path / "bad.parquet"
    pq.write_table(table.replace_schema_metadata({b"iapf_sweep": json.dumps(meta).encode()}), bad)
    assert "malformed" in _one_line(capsys, ["plot", str(bad), "--kind", "paths", "--config", E1, "--rows", "0"])
