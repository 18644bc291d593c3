"""Sweeps: axis parsing, batch == single run, chunk invariance, one compilation, CLI, resume, plots."""

import ast
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iapf_jax import Status
from iapf_jax import sweep as sw
from iapf_jax.cli import main
from iapf_jax.io.config import dump_config, load_config
from iapf_jax.io.tables import column, columns_to_table
from iapf_jax.planner import plan
from iapf_jax.types import Options

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
E1, E6 = str(CONFIGS / "e1.toml"), str(CONFIGS / "e6.toml")
MAX_STEPS = 1500


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("iapf: error: ") and err.endswith("\n") and err.count("\n") == 1, err
    return err


# ----------------------------------------------------------------------------- parsing


def test_parse_set_range_and_list():
    a = sw.parse_set("xi=0.1:0.5:5")
    assert a.name == "xi" and np.allclose(a.values, [0.1, 0.2, 0.3, 0.4, 0.5])
    assert sw.parse_set("m=1,2.5,6").values == (1.0, 2.5, 6.0)
    assert sw.parse_set("start_y=3:3:1").values == (3.0,)
    r = sw.parse_random("eta=1:3")
    assert (r.name, r.lo, r.hi) == ("eta", 1.0, 3.0)


@pytest.mark.parametrize(
    "text",
    [
        "bogus=1:2:3",
        "xi=0.5:0.1:3",
        "xi=0.2:0.2:4",
        "xi=0.1:0.5:0",
        "xi=0.1:0.5:-2",
        "xi=a:0.5:3",
        "xi=0.1:0.5:2.5",
        "xi=1,,2",
        "xi=",
        "xi",
        "r=0:1:3",
        "eta=-1,2",
        "xi=0.1:0.5",
        "xi=nan,1",
    ],
)
def test_parse_set_rejects(text):
    with pytest.raises(sw.SweepError):
        sw.parse_set(text)


@pytest.mark.parametrize("text", ["xi=0.5:0.1", "xi=0.2:0.2", "foo=1:2", "xi=1:2:3", "xi=a:b"])
def test_parse_random_rejects(text):
    with pytest.raises(sw.SweepError):
        sw.parse_random(text)


def test_spec_rows_product_order_and_seeded_random():
    spec = sw.SweepSpec(
        axes=(sw.parse_set("xi=1,2"), sw.parse_set("m=3,4,5")), random=(sw.parse_random("eta=1:2"),), samples=4, seed=7
    )
    assert spec.runs == 2 * 3 * 4 and spec.names == ("xi", "m", "eta")
    rows = spec.rows(0, spec.runs)
    # Last grid axis fastest, random samples innermost.
    assert rows["xi"].tolist() == [1.0] * 12 + [2.0] * 12
    assert rows["m"][:12].tolist() == [3.0] * 4 + [4.0] * 4 + [5.0] * 4
    assert np.all((rows["eta"] >= 1) & (rows["eta"] < 2))
    assert np.array_equal(rows["eta"][:4], rows["eta"][4:8])  # same draws for every grid point
    again = sw.SweepSpec(axes=spec.axes, random=spec.random, samples=4, seed=7).rows(5, 11)
    assert all(np.array_equal(again[k], rows[k][5:11]) for k in rows)
    other = sw.SweepSpec(axes=spec.axes, random=spec.random, samples=4, seed=8).rows(0, 4)
    assert not np.array_equal(other["eta"], rows["eta"][:4])
    with pytest.raises(sw.SweepError):
        sw.SweepSpec(axes=(sw.parse_set("xi=1,2"), sw.parse_set("xi=3")))
    with pytest.raises(sw.SweepError):
        sw.SweepSpec(random=(sw.parse_random("xi=1:2"),), samples=0)
    with pytest.raises(sw.SweepError):
        sw.SweepSpec()


# ----------------------------------------------------------------------------- numerics


def test_batch_equals_single_run_and_iapf_run(tmp_path, capsys):
    """Each sweep row is the run `plan` (and `iapf run`) gives for its parameters, in float64.

    status, steps, e_rg and the final position are bit-identical (E_rg is the
    goal distance the loop computes at the deciding step, and float64 code is
    generated without FMA: see iapf_jax.process).
    """
    prob = load_config(E1, jnp.float64)
    axes = ("xi=0.15,0.25", "start_y=4,5.5", "goal_x=9.5,10")
    spec = sw.SweepSpec(axes=tuple(sw.parse_set(a) for a in axes))
    opts = Options(max_steps=MAX_STEPS)
    cols = sw.run_sweep(prob, spec, options=opts, chunk=3, dtype=np.float64)  # chunks 3, 3, 2 (+1 pad)
    assert all(isinstance(v, np.ndarray) and len(v) == 8 for v in cols.values())
    assert cols["run"].tolist() == list(range(8))
    rows = columns_to_table(cols).to_pylist()
    for row in rows:
        start = jnp.asarray([0.0, row["start_y"]])
        res = plan(
            start,
            prob.params._replace(xi=jnp.asarray(row["xi"])),
            prob.env._replace(goal=jnp.asarray([row["goal_x"], 5.0])),
            opts,
        )
        assert (row["status"], row["steps"]) == (Status(int(res.status)).label, int(res.steps))
        assert (row["final_x"], row["final_y"]) == tuple(np.asarray(res.final).tolist())
        assert row["e_rg"] == float(res.e_rg)
    assert {r["status"] for r in rows} >= {"reached"}  # some runs reach the goal

    # The same rows through the CLI's `iapf run` (a config file per row).
    for row in (rows[0], rows[5]):
        p = dataclasses.replace(
            prob,
            start=jnp.asarray([0.0, row["start_y"]]),
            max_steps=MAX_STEPS,
            params=prob.params._replace(xi=jnp.asarray(row["xi"])),
            env=prob.env._replace(goal=jnp.asarray([row["goal_x"], 5.0])),
        )
        path = tmp_path / f"row{row['run']}.toml"
        path.write_text(dump_config(p))
        assert main(["run", str(path), "--json"]) == 0
        got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert got["status"] == row["status"]
        assert got["steps"] == row["steps"] and got["final"] == [row["final_x"], row["final_y"]]
        assert got["e_rg"] == row["e_rg"]


def test_chunk_size_does_not_change_results_and_compiles_once():
    prob = load_config(E1, jnp.float64)
    # Includes a start on the obstacle (5, 5): collided at step 0, not an error.
    spec = sw.SweepSpec(axes=(sw.parse_set("start_x=0,5"), sw.parse_set("start_y=3,5"), sw.parse_set("xi=0.15:0.35:3")))
    opts = Options(max_steps=MAX_STEPS)
    compiles = []

    def count(event, *args, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(event)

    seen = []
    jax.monitoring.register_event_duration_secs_listener(count)
    try:
        by5 = sw.run_sweep(
            prob, spec, options=opts, chunk=5, dtype=np.float64, progress=lambda d, t: seen.append((d, t))
        )
        assert seen == [(5, 12), (10, 12), (12, 12)]
        assert len(compiles) == 1  # three chunks (the last padded), one compilation
        by5_again = sw.run_sweep(prob, spec, options=opts, chunk=5, dtype=np.float64)
        assert len(compiles) == 1
    finally:
        jax.monitoring.unregister_event_duration_listener(count)

    def same(a, b):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)

    same(by5_again, by5)
    same(sw.run_sweep(prob, spec, options=opts, chunk=12, dtype=np.float64), by5)
    on_obstacle = (by5["start_x"] == 5) & (by5["start_y"] == 5)
    assert on_obstacle.sum() == 3
    assert np.all(by5["status"][on_obstacle] == "collided") and np.all(by5["steps"][on_obstacle] == 0)


# ----------------------------------------------------------------------------- CLI


def _sweep_argv(out, *extra):
    return [
        "sweep",
        E1,
        E6,
        "--set",
        "xi=0.15,0.3",
        "--set",
        "start_y=3:6:3",
        "--chunk",
        "4",
        "--max-steps",
        str(MAX_STEPS),
        "--no-progress",
        "--out",
        str(out),
        *extra,
    ]


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """The reference sweep (E1 and E6, 12 runs, chunks of 4) through the CLI: (path, table, stdout)."""
    path = tmp_path_factory.mktemp("ref") / "ref.parquet"
    assert main(_sweep_argv(path)) == 0
    return path, pq.read_table(path)


def test_cli_sweep_writes_the_table(ref):
    path, table = ref
    assert table.num_rows == 12
    assert table.column_names == ["config", "run", "xi", "start_y", *sw.METRICS]
    assert table.column("config").to_pylist() == ["e1"] * 6 + ["e6"] * 6
    assert table.schema.field("e_rg").type == "float"  # sweeps default to float32
    assert str(table.schema.field("status").type) == "dictionary<values=string, indices=int8, ordered=0>"
    assert set(column(table, "status")) <= set(Status.labels())
    assert not Path(str(path) + ".parts").exists()


def test_cli_sweep_prints_a_summary(tmp_path, capsys):
    assert main(_sweep_argv(tmp_path / "s.parquet")) == 0
    out = capsys.readouterr().out
    assert "runs: 12" in out and "success rate:" in out and "D_trav of reached runs" in out


def test_killed_sweep_leaves_parts_and_resumes_to_the_same_table(ref, tmp_path, capsys, interrupt_sweep):
    interrupt_sweep(2)
    out = tmp_path / "out.parquet"
    assert main(_sweep_argv(out)) == 130
    interrupt_sweep()
    parts = Path(str(out) + ".parts")
    assert not out.exists() and len(list(parts.glob("chunk-*.parquet"))) == 2
    capsys.readouterr()
    _one_line_error(capsys, _sweep_argv(out))  # parts exist, no --resume
    _one_line_error(capsys, _sweep_argv(out, "--resume", "--seed", "1"))  # a different spec
    assert main(_sweep_argv(out, "--resume")) == 0
    assert pq.read_table(out).equals(ref[1])
    assert not parts.exists()


def test_a_dataset_folder_has_the_same_rows_resumes_and_replaces_only_a_dataset(ref, tmp_path, capsys, interrupt_sweep):
    from iapf_jax.io.tables import DATASET_META, DATASET_PARTS, read_table

    out = tmp_path / "study"
    interrupt_sweep(2)
    assert main(_sweep_argv(out, "--format", "dataset")) == 130  # killed after 2 of its 4 parts
    interrupt_sweep()
    assert not out.exists()
    capsys.readouterr()
    assert main(_sweep_argv(out, "--format", "dataset", "--resume")) == 0
    summary = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted([DATASET_META, DATASET_PARTS]) + [
        f"chunk-{i:06d}.parquet" for i in range(4)
    ]
    table, meta = read_table(out)
    assert table.equals(ref[1].replace_schema_metadata(None))  # the rows of the one-file table, in order
    assert meta["runs"] == 12 and meta["chunk"] == 4
    assert not Path(str(out) + ".parts").exists()
    assert main(_sweep_argv(out, "--format", "dataset", "--resume")) == 0  # finished: only the summary
    assert capsys.readouterr().out == summary
    assert main(_sweep_argv(out, "--format", "dataset")) == 0  # a dataset is replaced whole
    assert read_table(out)[0].equals(table)
    capsys.readouterr()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    err = _one_line_error(capsys, _sweep_argv(other, "--format", "dataset"))
    assert "not a results dataset" in err and (other / "notes.txt").exists()


def test_csv_table_has_the_same_rows(ref, tmp_path):
    import pandas as pd

    csv = tmp_path / "out.csv"
    assert main(_sweep_argv(csv)) == 0
    df = pd.read_csv(csv)
    table = ref[1]
    assert list(df.columns) == table.column_names and len(df) == 12
    assert df["steps"].tolist() == table.column("steps").to_pylist()
    assert df["status"].tolist() == column(table, "status").tolist()


@pytest.mark.parametrize(
    "argv",
    [
        ["--x", "xi", "--y", "start_y", "--metric", "d_trav"],
        ["--kind", "starts", "--x", "xi", "--config", E6],
        ["--kind", "paths", "--config", E6, "--rows", "6,11"],  # re-run with record=True
    ],
    ids=["heatmap", "starts", "paths"],
)
def test_plot_kinds(ref, tmp_path, argv):
    png = tmp_path / "fig.png"
    assert main(["plot", str(ref[0]), *argv, "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 1000


@pytest.mark.parametrize(
    "argv",
    [
        ["--x", "nope", "--y", "xi"],
        ["--x", "xi", "--y", "start_y", "--metric", "bogus"],
        ["--kind", "paths", "--config", E6, "--rows", "0"],  # an e1 row
        ["--kind", "paths", "--config", E6, "--rows", "99"],
    ],
)
def test_plot_bad_input_is_one_line(ref, capsys, argv):
    _one_line_error(capsys, ["plot", str(ref[0]), *argv])


def test_plot_missing_table_is_one_line(tmp_path, capsys):
    _one_line_error(capsys, ["plot", str(tmp_path / "missing.parquet"), "--x", "xi", "--y", "m"])


@pytest.mark.parametrize(
    "extra",
    [
        ["--set", "bogus=1,2"],
        ["--set", "xi=0.5:0.1:3"],
        ["--set", "xi=0.2:0.2:3"],
        ["--set", "xi=0.1:0.2:0"],
        ["--set", "xi=x,y"],
        ["--random", "xi=0.1:0.2"],
        ["--samples", "3", "--set", "xi=1"],
        ["--chunk", "0", "--set", "xi=1"],
        ["--set", "xi=1", "--format", "csv"],
        [],
    ],
)
def test_cli_sweep_bad_input_exits_2_with_one_line(tmp_path, capsys, extra):
    _one_line_error(capsys, ["sweep", E1, "--out", str(tmp_path / "r.parquet"), *extra])
    assert not (tmp_path / "r.parquet").exists()


def test_plot_rejects_text_axes_and_csv_path_reruns(tmp_path, capsys):
    out = tmp_path / "t.csv"
    argv = ["sweep", E1, "--set", "start_y=4.5,5", "--method", "tapf", "--max-steps", "300", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    err = _one_line_error(capsys, ["plot", str(out), "--x", "config", "--y", "start_y"])
    assert "--x config: column" in err and "is not numeric" in err
    err = _one_line_error(capsys, ["plot", str(out), "--kind", "paths", "--config", E1, "--rows", "0,1"])
    assert "no sweep metadata" in err


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 3000),
    piece=st.integers(1, 500),
    seed=st.integers(0, 2**32 - 1),
    ties=st.booleans(),
    float32=st.booleans(),
)
def test_a_summary_read_in_pieces_equals_the_summary_in_memory(n, piece, seed, ties, float32):
    rng = np.random.default_rng(seed)
    status = rng.choice(np.array(Status.labels()), n)
    d = rng.normal(10.0, 3.0, n) * (rng.random(n) < 0.9)  # zeros and negatives too
    d = np.round(d, 1) if ties else d
    d = d.astype(np.float32 if float32 else np.float64)
    whole = sw.summarize(status, d)

    def pieces():
        return [(status[i : i + piece], d[i : i + piece]) for i in range(0, n, piece)]

    streamed = sw.summarize_pieces(pieces, in_memory=0)  # the exact radix selection of the median
    assert streamed["counts"] == whole["counts"] and streamed["runs"] == n
    if whole["d_trav"] is None:
        assert streamed["d_trav"] is None
        return
    ref = d[status == "reached"].astype(np.float64)
    assert streamed["d_trav"]["median"] == whole["d_trav"]["median"] == np.median(ref)
    assert streamed["d_trav"]["min"] == ref.min() and streamed["d_trav"]["max"] == ref.max()
    np.testing.assert_allclose(streamed["d_trav"]["mean"], ref.mean(), rtol=1e-12)
    np.testing.assert_allclose(streamed["d_trav"]["std"], ref.std(), rtol=1e-9, atol=1e-12)


# ----------------------------------------------------------------------------- structure


def test_batch_inputs_pads_on_the_host_as_before():
    """The world padded through layout.pad_env: NumPy fields, the dtypes, values and mask of the hand-made padding."""
    prob = load_config(E1, jnp.float64)
    values = {"xi": np.array([0.1, 0.2, 0.3]), "goal_y": np.array([4.0, 5.0, 6.0])}
    obstacles = np.asarray(prob.env.obstacles, np.float32)
    radius = np.asarray(prob.env.obstacle_radius, np.float32)
    n = len(obstacles)
    for n_obstacles in (None, n, n + 3):
        starts, params, env = sw.batch_inputs(prob, values, np.float32, n_obstacles)
        assert all(isinstance(x, np.ndarray) for x in (starts, *params, *(f for f in env if f is not None)))
        assert starts.dtype == np.float32 and starts.shape == (3, 2) and params.xi.dtype == np.float32
        assert env.goal.dtype == np.float32 and env.goal[:, 1].tolist() == [4.0, 5.0, 6.0]
        assert env.robot_radius.dtype == np.float32 and env.robot_radius.shape == ()
        extra = 0 if n_obstacles is None else n_obstacles - n
        want_obs = np.concatenate([obstacles, np.zeros((extra, 2), np.float32)])
        want_radius = np.concatenate([radius, np.zeros(extra, np.float32)])
        for got, want in ((env.obstacles, want_obs), (env.obstacle_radius, want_radius)):
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
        if n_obstacles is None:
            assert env.obstacle_mask is None  # the problem's (none), as it was
        else:  # a mask even when nothing is padded: one pytree shape
            assert env.obstacle_mask.dtype == bool
            assert env.obstacle_mask.tolist() == [True] * n + [False] * extra


class _Reversed:
    """An executor that runs the calls in this process, last first (as a cluster may return them)."""

    def __init__(self):
        self.precisions = []

    def run(self, calls, *, precision, describe):
        self.precisions.append(precision)
        done = [(key, fn(*args), describe(key)) for key, fn, args in calls]
        yield from reversed(done)


def test_an_executor_gives_the_in_process_table():
    prob = load_config(E1, jnp.float64)
    spec = sw.SweepSpec(axes=(sw.parse_set("xi=0.15,0.3"), sw.parse_set("start_y=3:6:3")))
    opts = Options(max_steps=300)
    here = sw.run_sweep(prob, spec, options=opts, chunk=4, dtype=np.float64)
    executor, seen = _Reversed(), []
    there = sw.run_sweep(prob, spec, options=opts, chunk=4, dtype=np.float64, executor=executor)
    assert executor.precisions == ["float64"]
    assert there.keys() == here.keys()
    for k in here:
        assert there[k].dtype == here[k].dtype, k
        np.testing.assert_array_equal(there[k], here[k], err_msg=k)
    parts = list(
        sw.iter_chunks(
            [prob],
            spec,
            options=opts,
            chunk=4,
            dtype=np.float64,
            executor=executor,
            on_call=lambda ch, info: seen.append(info),
        )
    )
    assert [ch.position for ch, _ in parts] == [1, 0]  # as they come back
    assert seen == ["chunk 1 (config 'e1', runs 4:6)", "chunk 0 (config 'e1', runs 0:4)"]


def test_the_sweep_does_not_import_the_cluster_module():
    """The runner takes an executor; only its callers (the CLI, a user with a client) import iapf_jax.cluster."""
    for path in sorted(Path(sw.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            assert not any(n == "cluster" or n.endswith(".cluster") for n in names), f"{path.name}:{node.lineno}"
