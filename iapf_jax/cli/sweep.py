"""``iapf sweep``: a batched parameter sweep to a results table, resumable (see :mod:`iapf_jax.io.store`)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from .. import sweep as sw
from ..cache import cache_disabled, default_cache_dir
from ..cluster import DASK_HINT, CallFailed, CallInfo, ClusterError, DaskExecutor, connect, local_client
from ..io.config import load_team_or_config
from ..io.manifest import Finished, finished_table, sweep_manifest
from ..io.store import SweepStore, summarize_table
from ..io.tables import DATASET, FORMATS, TableError, format_for, is_dataset
from ..programs import compile_note
from ..team import TeamProblem
from ..types import MAX_STEPS_LIMIT, Options, Status
from .common import UsageError, add_cache, add_method, add_precision, check_output_path, dtype_of, parent, set_precision
from .progress import add_progress, bar, wanted

# A chunk is one compiled batch: beyond this many rows memory, not speed, grows.
MAX_CHUNK = 2**20
# The chunk list (and the parts folder) stays this small: raise --chunk for a bigger sweep.
MAX_CHUNKS = 10**6


def add_parser(sub) -> None:
    """Registers ``sweep`` on the ``iapf`` subparsers ``sub``."""
    parents = [parent(add_cache, add_method, lambda p: add_precision(p, "float32"))]
    p = sub.add_parser("sweep", help="run a batched parameter sweep to a parquet/CSV table", parents=parents)
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s); each is swept")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="NAME=START:STOP:NUM|v1,v2,...",
        help="a grid axis (repeatable; axes are crossed)",
    )
    p.add_argument(
        "--random",
        dest="randoms",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="a uniformly sampled axis (repeatable; drawn jointly --samples times)",
    )
    p.add_argument("--samples", type=int, default=0, metavar="N", help="number of random draws")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random draws (default 0)")
    p.add_argument("--chunk", type=int, default=4096, metavar="N", help="runs per compiled batch (default 4096)")
    p.add_argument("--max-steps", type=int, default=None, metavar="N", help="step limit (default: each config's)")
    p.add_argument(
        "--max-runs",
        type=int,
        default=sw.MAX_RUNS,
        metavar="N",
        help="refuse a sweep of more runs than this (default %(default)s)",
    )
    p.add_argument("--out", required=True, metavar="PATH", help="the results table")
    p.add_argument(
        "--format",
        choices=[*FORMATS, DATASET],
        default=None,
        help="default: from the suffix of --out; dataset: --out is a folder of Parquet parts (for huge sweeps: "
        "no final rewrite of every row)",
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep from PATH.parts/")
    add_progress(p)
    where = p.add_argument_group("on a Dask cluster (the cluster extra: " + DASK_HINT + ")")
    run_on = where.add_mutually_exclusive_group()
    run_on.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="send the chunks to the workers of this running Dask scheduler"
    )
    run_on.add_argument(
        "--local-cluster", type=int, metavar="N", help="start N local worker processes and send the chunks to them"
    )
    where.add_argument(
        "--worker-threads", type=int, default=1, metavar="T", help="threads per --local-cluster worker (default 1)"
    )
    p.set_defaults(func=main)


def _spec(args) -> sw.SweepSpec:
    return sw.SweepSpec(
        axes=tuple(sw.parse_set(s) for s in args.sets),
        random=tuple(sw.parse_random(s) for s in args.randoms),
        samples=args.samples,
        seed=args.seed,
    )


def _names(paths: list[str], problems) -> list[str]:
    names = [p.name for p in problems]
    return names if len(set(names)) == len(names) else [str(p) for p in paths]


def summary(s: dict) -> str:
    """The text of a :func:`iapf_jax.sweep.summarize` dict: counts per status, success rate, D_trav statistics."""
    n = s["runs"]
    lines = [f"runs: {n}"]
    for label, k in s["counts"].items():
        if k or label != Status.RUNNING.label:
            lines.append(f"  {label:>9}: {k:>10}  ({100 * k / max(n, 1):.2f}%)")
    lines.append(f"success rate: {100 * s['success_rate']:.2f}%")
    d = s["d_trav"]
    if d:
        lines.append(
            f"D_trav of reached runs: mean {d['mean']:.4f}  std {d['std']:.4f}  min {d['min']:.4f}  "
            f"median {d['median']:.4f}  max {d['max']:.4f}"
        )
    else:
        lines.append("D_trav of reached runs: (none reached)")
    return "\n".join(lines)


def _already_done(out: Path, store: SweepStore) -> int:
    """``--resume`` of a sweep whose table is written: 0 and its summary if it is this sweep's, else UsageError."""
    found = finished_table(out, store.manifest)  # the manifest only: the rows are not read
    if found is Finished.UNRECORDED:
        raise UsageError(
            f"--resume: {out} is written, and a {format_for(out).name} table keeps no record of the sweep that "
            f"wrote it, so it cannot be checked (no {store.parts} to resume); drop --resume to run it again"
        )
    if found is Finished.DAMAGED:
        raise UsageError(
            f"--resume: {out} is this sweep's dataset, damaged (a part missing or cut short; its parts are gone, "
            "so there is nothing to resume); drop --resume to run the sweep again"
        )
    if found is not Finished.SAME:
        raise UsageError(
            f"--resume: {out} exists and is not this sweep's finished table (no {store.parts} to resume); "
            "drop --resume to overwrite it"
        )
    try:
        summarized = summarize_table(out)
    except TableError as err:
        raise UsageError(
            f"--resume: {out} is this sweep's table, damaged ({err}; there are no parts to resume); "
            "drop --resume to run the sweep again"
        ) from None
    print(f"{out} is already complete (nothing to resume)", file=sys.stderr)
    print(summary(summarized))
    return 0


def main(args) -> int:
    set_precision(args.precision)
    out = Path(args.out)
    if args.format == DATASET:
        fmt = DATASET
        check_output_path(out, "--out", folder=True)
        if out.is_dir() and any(out.iterdir()) and not is_dataset(out):
            raise UsageError(f"--out {out}: a folder that is not a results dataset; name a new or empty one")
    else:
        try:
            fmt = format_for(out, args.format).name
        except TableError as err:
            raise UsageError(f"--out: {err}") from None
        check_output_path(out, "--out")
    if args.chunk < 1:
        raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
    if args.max_steps is not None and not 1 <= args.max_steps <= MAX_STEPS_LIMIT:
        raise UsageError(f"--max-steps must be in 1..{MAX_STEPS_LIMIT}, got {args.max_steps}")
    if args.chunk > MAX_CHUNK:
        raise UsageError(f"--chunk must be at most {MAX_CHUNK}, got {args.chunk}")
    if args.max_runs < 1:
        raise UsageError(f"--max-runs must be >= 1, got {args.max_runs}")
    if args.local_cluster is not None and args.local_cluster < 1:
        raise UsageError(f"--local-cluster must be >= 1, got {args.local_cluster}")
    if args.worker_threads < 1:
        raise UsageError(f"--worker-threads must be >= 1, got {args.worker_threads}")
    if args.worker_threads != 1 and args.local_cluster is None:
        raise UsageError("--worker-threads goes with --local-cluster (a running cluster's workers have their own)")
    on_cluster = args.scheduler is not None or args.local_cluster is not None
    spec = _spec(args)
    try:
        sw.check_sweep(spec, len(args.configs), dtype_of(args.precision), args.max_runs)
    except sw.SweepTooLarge as err:
        raise UsageError(f"{err} (--max-runs)") from None
    except sw.SweepError as err:
        raise UsageError(str(err)) from None
    chunk = min(args.chunk, max(spec.runs, 1))  # a chunk larger than one problem's runs would only run padding
    n_chunks = -(-spec.runs // chunk) * len(args.configs)
    if n_chunks > MAX_CHUNKS:
        raise UsageError(f"--chunk {chunk} cuts the sweep into {n_chunks:,} chunks (at most {MAX_CHUNKS:,}): raise it")
    dtype = dtype_of(args.precision)
    loaded = [load_team_or_config(p, dtype) for p in args.configs]
    names = _names(args.configs, loaded)
    problems = [dataclasses.replace(p, name=n) for p, n in zip(loaded, names)]
    try:  # teams: gains only, and not mixed with one-robot configs
        sw.check_team_sweep(problems, spec)
    except sw.SweepError as err:
        raise UsageError(str(err)) from None
    teams = [str(path) for path, prob in zip(args.configs, problems) if isinstance(prob, TeamProblem)]
    if teams and args.method not in ("iapf", "iapf_plus"):
        raise UsageError(f"--method {args.method}: a team plans with iapf or iapf_plus ({teams[0]} is a team)")
    options = [
        Options(method=args.method, aux=not args.no_aux, max_steps=args.max_steps or p.max_steps) for p in problems
    ]
    store = SweepStore(out, sweep_manifest(spec, args.configs, names, args.precision, chunk, options))
    recovered = store.recover_dataset()
    if recovered:
        print(f"iapf sweep: {recovered}", file=sys.stderr)
    if args.resume and out.exists() and not store.parts.exists():
        return _already_done(out, store)
    if not on_cluster:
        return _stored(args, spec, problems, options, chunk, dtype, store, out, fmt, None)
    cache = None if args.no_cache or cache_disabled() else str(default_cache_dir())
    try:
        with _client(args) as client:  # connected before the parts folder is made
            executor = DaskExecutor(client, cache_dir=cache)
            return _stored(args, spec, problems, options, chunk, dtype, store, out, fmt, executor)
    except CallFailed as err:
        saved = f"the other chunks are saved in {store.parts} (--resume runs only what is missing)"
        print(f"iapf: error: {err}; {saved}", file=sys.stderr)
        return 1
    except ClusterError as err:
        raise UsageError(str(err)) from None


def _stored(args, spec, problems, options, chunk, dtype, store: SweepStore, out: Path, fmt: str, executor) -> int:
    store.open(args.resume)
    n_obs = max(int(np.shape(p.env.obstacles)[0]) for p in problems)
    what = f"the sweep's planner for {n_obs} obstacles ({args.precision})"
    try:
        with compile_note(what, f"sweep/{args.method}/{args.precision}/{n_obs}/{chunk}"):
            return _run(args, spec, problems, options, chunk, dtype, store, out, fmt, executor)
    finally:
        store.close()


def _client(args):
    if args.scheduler is not None:
        return connect(args.scheduler)
    return local_client(args.local_cluster, args.worker_threads)


class WorkerCosts:
    """Chunks, busy and compile seconds per worker, for the closing line of a cluster sweep."""

    def __init__(self) -> None:
        self.workers: dict[str, dict[str, float]] = {}

    def __call__(self, ch: sw.Chunk, info: CallInfo) -> None:
        w = self.workers.setdefault(info.worker, {"chunks": 0, "busy": 0.0, "compile": 0.0, "hits": 0})
        w["chunks"] += 1
        w["busy"] += info.wall_s
        w["compile"] += info.compile_s
        w["hits"] += info.cache_hits

    def line(self) -> str:
        parts = [
            f"{name} {int(w['chunks'])} chunks, busy {w['busy']:.1f} s, compile {w['compile']:.1f} s"
            + (f" ({int(w['hits'])} from cache)" if w["hits"] else "")
            for name, w in sorted(self.workers.items())
        ]
        return f"workers: {len(parts)}: " + "; ".join(parts)


def _run(args, spec, problems, options, chunk, dtype, store: SweepStore, out: Path, fmt: str, executor) -> int:
    all_chunks = sw.chunks(spec, len(problems), chunk)
    total = store.manifest["runs"]
    damaged = store.damaged(all_chunks)
    if damaged:
        print(f"resuming: {damaged} damaged part(s) removed, to run again", file=sys.stderr)
    done = store.runs_done(all_chunks)
    if done:
        print(f"resuming: {done} of {total} runs already done", file=sys.stderr)
    costs = WorkerCosts()
    # Each chunk comes back as its part's Parquet bytes, made where it ran (on a cluster: on the
    # worker, as chunks finish), and is written as it comes: workers need no shared file system, the
    # parts keep one writer (its lock, its checks), and the driver's turn per chunk is one file write.
    with bar(total, wanted(args), "run", initial=done) as pb:
        for ch, part in sw.iter_chunks(
            problems,
            spec,
            options=options,
            chunk=chunk,
            dtype=np.dtype(dtype),
            skip=store.has,
            max_runs=args.max_runs,
            executor=executor,
            on_call=costs,
            encode=store.encoder(),
        ):
            store.write_part(ch, part)
            pb.update(ch.hi - ch.lo)
    if executor is not None and costs.workers:
        print(costs.line(), file=sys.stderr)
    result = store.finish(all_chunks, fmt)
    print(f"wrote {out} ({result['runs']} rows, {fmt})", file=sys.stderr)
    print(summary(result))
    return 0
