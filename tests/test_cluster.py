"""The Dask backend on a 2-worker LocalCluster: the same rows as in process, streaming parts, faults survived."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from iapf_jax import cluster
from iapf_jax import sweep as sw
from iapf_jax.cli import main
from iapf_jax.io.config import load_config
from iapf_jax.sweep import runner

distributed = pytest.importorskip("distributed", reason="the cluster extra (dask[distributed]) is not installed")

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
E6 = str(CONFIGS / "e6.toml")
# 2 x 320 runs of E6 in float64: chunks of 64 (10 of them) and 100 (7, the last short)
SPEC = sw.SweepSpec(axes=(sw.Grid("xi", (0.1, 0.25)),), random=(sw.Random("start_x", 0.0, 1.0),), samples=320, seed=3)
SWEEP_ARGS = ["--set", "xi=0.1,0.25", "--random", "start_x=0:1", "--samples", "320", "--seed", "3"]
COLUMNS = ("config", "run", "xi", "start_x", *sw.METRICS)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("jax-cache")


# Workers start without the test process's XLA_FLAGS (tests/conftest.py sets them): the float64
# set-up (one device, no FMA) must come from iapf_jax.cluster.configure_worker itself.
BARE = {"env": {"XLA_FLAGS": ""}}


@pytest.fixture(scope="module")
def client(cache_dir):
    with cluster.local_client(2, **BARE) as c:
        yield c


@pytest.fixture(scope="module")
def problem():
    return load_config(E6, np.float64)


@pytest.fixture(scope="module")
def reference(problem):
    """The in-process table (chunk 128)."""
    return sw.run_sweep(problem, SPEC, chunk=128, dtype=np.float64)


def _same_rows(got: dict, want: dict) -> None:
    assert set(COLUMNS) <= set(got)
    for k in COLUMNS:
        assert got[k].dtype == want[k].dtype, k
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


def _table(parts) -> dict:
    parts = sorted(parts, key=lambda p: p[0].position)
    return {k: np.concatenate([cols[k] for _, cols in parts]) for k in parts[0][1]}


def test_cluster_rows_equal_in_process_rows_for_any_chunk(client, problem, reference, cache_dir):
    assert len(client.scheduler_info()["workers"]) == 2
    for chunk in (64, 100):
        executor = cluster.DaskExecutor(client, cache_dir=cache_dir)
        got = sw.run_sweep(problem, SPEC, chunk=chunk, dtype=np.float64, executor=executor)
        _same_rows(got, reference)
    assert set(np.unique(reference["status"])) >= {"reached", "trapped"}  # a table with something to differ in


def _first_calls(infos) -> dict:
    first: dict = {}
    for info in infos:
        first.setdefault(info.worker, info)
    return first


def test_fresh_workers_read_the_shared_compilation_cache(problem, reference, tmp_path):
    # two clusters of fresh workers, one after the other, on one cache folder: the first compiles
    # (and fills it), the second reads every program from it
    infos: dict[str, list] = {"cold": [], "warm": []}
    for kind in infos:
        with cluster.local_client(2, **BARE) as fresh:
            parts = list(
                sw.iter_chunks(
                    [problem],
                    SPEC,
                    chunk=64,
                    dtype=np.float64,
                    executor=cluster.DaskExecutor(fresh, cache_dir=tmp_path),
                    on_call=lambda ch, info, kind=kind: infos[kind].append(info),
                )
            )
        _same_rows(_table(parts), reference)
    cold, warm = _first_calls(infos["cold"]), _first_calls(infos["warm"])
    assert len(infos["warm"]) == 10 and len(warm) == 2
    assert all(i.cache_hits >= 1 for i in warm.values()), warm
    slowest_cold = max(i.compile_s for i in cold.values())
    assert all(i.compile_s < 0.5 * slowest_cold for i in warm.values()), (cold, warm)
    later = [i for i in infos["warm"] if i not in warm.values()]
    assert all(i.cache_hits == 0 and i.compile_s < 0.5 for i in later)  # compiled once per worker


def test_a_worker_killed_mid_sweep_has_its_chunks_run_elsewhere(client, problem, reference, cache_dir):
    killed: dict = {}
    seen = []

    def on_call(ch, info):
        seen.append((ch.position, info.worker, time.monotonic()))
        if not killed:
            # at the first result: wait until finished results sit on the workers, then SIGKILL
            # the worker holding the most chunks (finished, waiting for the driver, or running)
            time.sleep(1.0)
            held, busy = client.has_what(), client.processing()
            pids = client.run(os.getpid)
            addr = max(pids, key=lambda a: len(held.get(a, ())) + len(busy.get(a, ())))
            killed.update(pid=pids[addr], held=len(held.get(addr, ())), busy=len(busy.get(addr, ())))
            os.kill(pids[addr], signal.SIGKILL)
            killed["at"] = time.monotonic()

    executor = cluster.DaskExecutor(client, cache_dir=cache_dir)
    parts = list(sw.iter_chunks([problem], SPEC, chunk=64, dtype=np.float64, executor=executor, on_call=on_call))
    assert killed["held"] >= 1  # it died holding finished results the driver had not fetched
    positions = sorted(ch.position for ch, _ in parts)
    assert positions == list(range(10))  # every chunk back, none twice
    late = [s for s in seen if s[2] > killed["at"] and s[1].endswith(f":{killed['pid']}")]
    assert not late  # nothing came from the dead worker after its death
    _same_rows(_table(parts), reference)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it, for the tests after


def _cli(out, *extra):
    return [
        "sweep",
        E6,
        *SWEEP_ARGS,
        "--precision",
        "float64",
        "--chunk",
        "64",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


def test_a_chunk_that_fails_fails_the_sweep_in_one_line_after_the_others_are_saved(
    client, reference, tmp_path, capfd, monkeypatch
):
    real = runner.chunk_rows  # patched where iter_chunks looks it up

    def bad_at_128(problem, spec, ch, *rest):  # a local function: cloudpickle sends it by value
        if ch.lo == 128:
            raise ValueError("a value slipped past validation")
        return real(problem, spec, ch, *rest)

    monkeypatch.setattr(runner, "chunk_rows", bad_at_128)
    out = tmp_path / "t.parquet"
    address = client.scheduler.address
    assert main(_cli(out, "--scheduler", address)) == 1
    time.sleep(0.5)  # whatever the workers (children of this process, on its stderr) print
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("iapf: error: ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Compute Failed" not in err, err  # no worker log of it
    assert "chunk 2 (config 'e6', runs 128:192) failed: ValueError: a value slipped past validation" in lines[0]
    assert not out.exists()
    parts = sorted(p.name for p in Path(str(out) + ".parts").glob("chunk-*.parquet"))
    assert parts == [f"chunk-{i:06d}.parquet" for i in range(10) if i != 2]
    monkeypatch.setattr(runner, "chunk_rows", real)  # the cause fixed: --resume runs the one chunk left
    assert main(_cli(out, "--scheduler", address, "--resume")) == 0
    assert "resuming: 576 of 640 runs already done" in capfd.readouterr().err
    _same_table(out, reference)


def _same_table(path, reference) -> None:
    table = pq.read_table(path)
    got = {k: table.column(k).to_numpy(zero_copy_only=False) for k in COLUMNS}
    got["config"] = got["config"].astype(object)
    got["status"] = got["status"].astype(reference["status"].dtype)
    _same_rows(got, reference)


def test_a_killed_driver_finishes_with_resume(reference, tmp_path, cache_dir):
    out = tmp_path / "k.parquet"
    env = {**os.environ, "IAPF_CACHE_DIR": str(cache_dir)}
    env.pop("IAPF_NO_CACHE", None)
    argv = [sys.executable, "-m", "iapf_jax.cli", *_cli(out, "--local-cluster", "2")]
    # its own session: the driver, its nannies and workers die together, as a job killed by Slurm
    log = open(tmp_path / "driver.log", "w")  # a file, not a pipe nobody reads while it runs
    proc = subprocess.Popen(argv, env=env, start_new_session=True, stderr=log)
    parts = Path(str(out) + ".parts")
    deadline = time.monotonic() + 120
    while len(list(parts.glob("chunk-*.parquet"))) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    log.close()
    saved = len(list(parts.glob("chunk-*.parquet")))
    assert 3 <= saved < 10 and not out.exists(), saved
    done = subprocess.run([*argv, "--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "resuming:" in done.stderr and "workers: " in done.stderr
    _same_table(out, reference)


def test_without_dask_the_flags_say_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    assert main(_cli(tmp_path / "x.parquet", "--local-cluster", "2")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'iapf-jax[cluster]'" in err
    with pytest.raises(cluster.ClusterError, match="iapf-jax\\[cluster\\]"):
        cluster.require_dask()


def test_no_scheduler_is_one_line(tmp_path, capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(_cli(tmp_path / "x.parquet", "--scheduler", "tcp://127.0.0.1:9")) == 2
        err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no Dask scheduler answers at tcp://127.0.0.1:9" in err


def test_a_malformed_scheduler_address_is_one_line_at_once(tmp_path, capsys):
    for address in ("127.0.0.1:notaport", "tcp://", "foo://host:1"):
        t = time.monotonic()
        assert main(_cli(tmp_path / "x.parquet", "--scheduler", address)) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("is not a scheduler address" in err or "unknown scheme" in err), err
        assert time.monotonic() - t < 5
    assert not (tmp_path / "x.parquet.parts").exists()


def test_worker_threads_need_a_local_cluster(tmp_path, capsys):
    assert main(_cli(tmp_path / "x.parquet", "--worker-threads", "2")) == 2
    assert "--worker-threads goes with --local-cluster" in capsys.readouterr().err


def test_a_worker_of_another_version_refuses_the_call(client):
    calls = [(0, int, ("7",))]
    with pytest.raises(cluster.CallFailed, match="has iapf-jax .*, the driver 0.0.0: install the same"):
        list(cluster.submit_all(client, calls, cluster.WorkerConfig(version="0.0.0")))
    (out,) = list(cluster.submit_all(client, calls, cluster.WorkerConfig()))
    assert out[1] == 7


def test_ctrl_c_of_a_local_cluster_sweep_is_one_line_and_130(tmp_path, cache_dir):
    """Ctrl-C reaches the whole foreground group (driver, nanny, workers): one line, exit 130, parts kept."""
    out = tmp_path / "c.parquet"
    env = {**os.environ, "IAPF_CACHE_DIR": str(cache_dir)}
    env.pop("IAPF_NO_CACHE", None)
    argv = [sys.executable, "-m", "iapf_jax.cli", *_cli(out, "--local-cluster", "2")]
    proc = subprocess.Popen(argv, env=env, start_new_session=True, stderr=subprocess.PIPE, text=True)
    parts = Path(str(out) + ".parts")
    deadline = time.monotonic() + 120
    while not list(parts.glob("chunk-*.parquet")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.splitlines() if not ln.startswith(("iapf: compiling ", "workers: "))]
    assert proc.returncode == 130 and lines == ["iapf: interrupted"], (proc.returncode, err)
    assert list(parts.glob("chunk-*.parquet")) and not out.exists()
