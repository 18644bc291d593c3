"""The Dask backend against in-process sweeps, and a projection to a 10^9-run sweep on 100 machines.

Part 1, as a user runs it: ``iapf sweep`` of E6 (float32, random starts,
``--chunk`` runs a part) in a fresh process, in process and with
``--local-cluster 2``, for 10^5 and 10^6 runs: wall time, runs/s, the peak
RSS of the driver (sampled every 50 ms with psutil) and of the workers, and
compile seconds per worker (the command's closing line). Each command gets an
empty compilation cache, so it pays its compile, as a first run does.

Part 2, the costs a projection needs, measured in this process on a warm
2-worker LocalCluster: the busy time of the workers per chunk, the
overhead per chunk (worker-seconds not spent inside a chunk's call, per
chunk: scheduling, transfer, the driver's turn), the worker's time to encode
one part and the driver's to write it, and the scheduler's rate for empty tasks.

    python benchmarks/cluster.py [--sizes 100000,1000000] [--chunk 4096] [--out benchmarks/cluster.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from iapf_jax import cluster
from iapf_jax import sweep as sw
from iapf_jax.io.config import load_config
from iapf_jax.io.store import SweepStore, summarize_table

from harness import cpu_model  # beside this file; sets JAX up for the in-process part

HERE = Path(__file__).resolve().parent
E6 = HERE.parent / "configs" / "paper" / "e6.toml"


def _spec(runs: int) -> sw.SweepSpec:
    return sw.SweepSpec(random=(sw.Random("start_x", 0.0, 2.0), sw.Random("start_y", 0.0, 2.0)), samples=runs, seed=1)


def _sweep_argv(runs: int, chunk: int, out: Path, extra: list[str]) -> list[str]:
    return [
        sys.executable,
        "-m",
        "iapf_jax.cli",
        "sweep",
        str(E6),
        "--random",
        "start_x=0:2",
        "--random",
        "start_y=0:2",
        "--samples",
        str(runs),
        "--seed",
        "1",
        "--chunk",
        str(chunk),
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


def run_command(argv: list[str], env: dict) -> dict:
    """Runs ``argv``; wall time, the driver's and its descendants' peak RSS (MiB), stderr."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = {"driver": 0, "workers": 0}
    stop = threading.Event()

    def sample() -> None:
        me = psutil.Process(proc.pid)
        while not stop.is_set():
            try:
                peak["driver"] = max(peak["driver"], me.memory_info().rss)
                kids = me.children(recursive=True)
                rss = 0
                for k in kids:
                    try:
                        rss += k.memory_info().rss
                    except psutil.Error:
                        pass
                peak["workers"] = max(peak["workers"], rss)
            except psutil.Error:
                return
            stop.wait(0.05)

    t = threading.Thread(target=sample, daemon=True)
    t.start()
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    stop.set()
    t.join()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{err[-2000:]}")
    return {
        "wall_s": wall,
        "driver_peak_mib": peak["driver"] / 2**20,
        "workers_peak_mib": peak["workers"] / 2**20,
        "stderr": err,
    }


def _worker_compile(stderr: str) -> list[float]:
    return [float(c) for c in re.findall(r"compile ([0-9.]+) s", stderr)]


def part_one(sizes: list[int], chunk: int, work: Path) -> list[dict]:
    env = {k: v for k, v in os.environ.items() if k != "IAPF_NO_CACHE"}
    rows = []
    for runs in sizes:
        for mode, extra in (("in-process", []), ("local-cluster 2", ["--local-cluster", "2"])):
            env["IAPF_CACHE_DIR"] = tempfile.mkdtemp(dir=work, prefix="cache-")
            out = work / f"{mode.replace(' ', '-')}-{runs}.parquet"
            r = run_command(_sweep_argv(runs, chunk, out, extra), env)
            row = {
                "mode": mode,
                "runs": runs,
                "chunk": chunk,
                "wall_s": round(r["wall_s"], 2),
                "runs_per_s": round(runs / r["wall_s"]),
                "driver_peak_mib": round(r["driver_peak_mib"]),
                "workers_peak_mib": round(r["workers_peak_mib"]),
                "compile_s_per_worker": _worker_compile(r["stderr"]),
            }
            out.unlink()
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def part_two(chunk: int, runs: int, work: Path) -> dict:
    problem = load_config(E6, np.float32)
    spec = _spec(runs)
    n_chunks = -(-runs // chunk)
    with cluster.local_client(2) as client:
        threads = cluster.worker_threads(client)
        for _ in sw.iter_chunks([problem], _spec(chunk * threads), chunk=chunk, executor=cluster.DaskExecutor(client)):
            pass  # warm-up: each worker compiles
        infos: list[cluster.CallInfo] = []
        t0 = time.perf_counter()
        n = 0
        for _ch, cols in sw.iter_chunks(
            [problem],
            spec,
            chunk=chunk,
            executor=cluster.DaskExecutor(client),
            on_call=lambda ch, info: infos.append(info),
        ):
            n += len(cols["run"])
        wall = time.perf_counter() - t0
        busy = sum(i.wall_s for i in infos)
        # the scheduler's own rate: empty tasks, in one batch
        t1 = time.perf_counter()
        client.gather(client.map(int, range(2000), pure=False))
        empty_rate = 2000 / (time.perf_counter() - t1)
    overhead = (wall * threads - busy) / n_chunks
    # per chunk on a cluster: the worker encodes the part (Parquet), the driver writes its bytes
    # (atomically); medians of 20, at two part sizes
    cols = next(iter(sw.iter_chunks([problem], _spec(chunk), chunk=chunk)))[1]
    store = SweepStore(work / "w.parquet", {"bench": 1})
    store.open(False)
    encode, write_s, encode_s = store.encoder(), {}, {}
    for size in (chunk, 65536):
        big = {k: np.resize(v, size) for k, v in cols.items()}
        enc, wr = [], []
        for i in range(20):
            t = time.perf_counter()
            data = encode(big)
            enc.append(time.perf_counter() - t)
            t = time.perf_counter()
            store.write_part(sw.Chunk(i, 0, 0, size), data)
            wr.append(time.perf_counter() - t)
        encode_s[str(size)] = round(statistics.median(enc), 5)
        write_s[str(size)] = round(statistics.median(wr), 5)
    store.close()
    # the driver's final assembly, seconds per row: the parts rewritten into one file (and the
    # summary read back), or (--format dataset) the summary read back and the folder renamed
    finish_s_per_row = {}
    for fmt, name in (("parquet", "f.parquet"), ("dataset", "d")):
        parts = [sw.Chunk(i, 0, 0, 65536) for i in range(8)]
        big = {k: np.resize(v, 65536) for k, v in cols.items()}
        store = SweepStore(work / name, {"bench": fmt})
        store.open(False)
        for ch in parts:
            store.write(ch, big)
        t = time.perf_counter()
        store.finish(parts, fmt)
        finish_s_per_row[fmt] = round((time.perf_counter() - t) / (8 * 65536), 12)
    # beyond 4M reached runs the summary's median is a radix selection (4 more passes over the
    # parts): both ways of finishing pay it at 10^9 runs, the measured runs above did not
    t = time.perf_counter()
    summarize_table(work / "d", in_memory=0)
    radix = (time.perf_counter() - t) / (8 * 65536)
    finish_s_per_row = {k: round(v + radix, 12) for k, v in finish_s_per_row.items()}
    finish_s_per_row["of which radix median"] = round(radix, 12)
    return {
        "runs": runs,
        "chunk": chunk,
        "chunks": n_chunks,
        "worker_threads": threads,
        "wall_s": round(wall, 3),
        "runs_per_s": round(n / wall),
        "runs_per_s_per_worker_busy": round(n / busy),
        "busy_s_per_chunk": round(busy / n_chunks, 4),
        "overhead_s_per_chunk": round(overhead, 4),
        "worker_encode_s_per_part": encode_s,
        "driver_write_s_per_part": write_s,
        "driver_finish_s_per_row": finish_s_per_row,
        "scheduler_empty_tasks_per_s": round(empty_rate),
    }


def projection(
    costs: dict, runs: float = 1e9, machines: int = 100, cores: int = 16, chunk: int = 65536, fmt: str = "parquet"
) -> dict:
    """A 10^9-run sweep on ``machines`` x ``cores`` one-thread workers, from the measured costs."""
    workers = machines * cores
    per_worker = costs["runs_per_s_per_worker_busy"]
    chunks = runs / chunk
    compute = runs / (workers * per_worker)
    # per chunk, each of these is paid once, by one party; the slowest party bounds the sweep
    worker_side = chunks * (costs["overhead_s_per_chunk"] + costs["worker_encode_s_per_part"][str(chunk)]) / workers
    driver = chunks * costs["driver_write_s_per_part"][str(chunk)]
    scheduler = chunks / costs["scheduler_empty_tasks_per_s"]
    # after the last chunk: the driver assembles the table and reads its summary back, alone
    finish = runs * costs["driver_finish_s_per_row"][fmt]
    parts = {"compute": compute, "worker overhead": worker_side, "driver writes": driver, "scheduler": scheduler}
    return {
        "runs": runs,
        "machines": machines,
        "cores_each": cores,
        "chunk": chunk,
        "format": fmt,
        "chunks": chunks,
        "seconds": {**{k: round(v, 1) for k, v in parts.items()}, "final assembly": round(finish, 1)},
        "bound_s": round(max(compute + worker_side, driver, scheduler) + finish, 1),
        "dominated_by": max({**parts, "final assembly": finish}.items(), key=lambda kv: kv[1])[0],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000", help="runs of the timed sweeps (comma-separated)")
    ap.add_argument("--chunk", type=int, default=4096)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--reuse-sweeps", action="store_true", help="keep part one's rows from --out; rerun the rest")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    work = Path(tempfile.mkdtemp(prefix="iapf-cluster-"))
    machine = f"{cpu_model()}, {os.cpu_count()} cores"
    print(f"CPU: {machine}")
    if args.reuse_sweeps:  # only the costs and the projection again; part one's rows from --out
        rows = json.loads(args.out.read_text())["sweeps"]
    else:
        rows = part_one(sizes, args.chunk, work)
    costs = part_two(args.chunk, 100_000, work)
    print(json.dumps(costs))
    proj = [projection(costs, chunk=c, fmt=f) for c, f in ((4096, "parquet"), (65536, "parquet"), (65536, "dataset"))]
    for p in proj:
        print(json.dumps(p))
    if args.out:
        result = {"machine": machine, "sweeps": rows, "costs": costs, "projection": proj}
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
