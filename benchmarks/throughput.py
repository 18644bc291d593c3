"""Planner-steps per second of iapf_jax and of the peers a user would pick instead; runs every study.

One step is one force evaluation and move of one run. Every (env, dtype, batch)
point runs the same batch of runs in every implementation (``harness.RUNNERS``);
the peers' results (status, step count, final position) are checked against
iapf_jax's in the same run. Timing: ``harness.measure`` (compile apart, one
warm-up, interleaved repeats, median; a point shorter than 50 ms is timed as
several back-to-back calls per sample, ``FILL_S``).

    python benchmarks/throughput.py --quick --out benchmarks/results-quick.json [--roofline PATH]

runs throughput against batch size (E6, E1; float32, float64; this file), then
the C roofline (``roofline.py``; skipped without ``--roofline PATH`` or
``$IAPF_ROOFLINE``), lane utilisation (``utilisation.py``), cost against
obstacle count (``obstacles.py``) and the single-run check (``single_run.py``),
writes the JSON rows and regenerates benchmarks/README.md (tables) and the plots
beside it. ``--from-json FILE`` regenerates the report from saved rows only;
``--smoke`` (tiny sizes, 1 repeat, output in a temporary folder) only checks
that everything runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np  # (harness, below, sets JAX up before its first computation)
import obstacles
import roofline
import single_run
import utilisation

import harness
from harness import IMPLS, RUNNERS, add_mode_flags, agreement, log, machine_info, measure, mode_of, workload

HERE = harness.HERE
GROUPS = (("E6", "float32"), ("E6", "float64"), ("E1", "float32"), ("E1", "float64"))
_FULL = [1, 10, 64, 100, 1_000, 10_000, 100_000, 1_000_000]
# mode -> ((env, dtype) -> batches, repeats, budget seconds, min rounds, max_steps(batch))
SIZES = {
    "full": ({g: _FULL for g in GROUPS}, 5, 60.0, 10, lambda b: 300 if b <= 10_000 else 100),
    "quick": (
        {("E6", "float32"): [1, 10_000, 100_000], **{g: [10_000] for g in GROUPS[1:]}},
        3,
        12.0,
        10,
        lambda b: 300 if b <= 10_000 else 60,
    ),
    "smoke": ({("E6", "float32"): [1, 128], ("E1", "float64"): [16]}, 1, 12.0, 1, lambda b: 50),
}
# each timed sample of a short point is as many back-to-back calls as fill this long (its warm-up call
# says how many), so that a 2 ms call is not timed alone between calls of five other implementations
FILL_S = 0.05


# ---------------------------------------------------------------- throughput against batch size


def measure_point(env_name, dtype, batch, steps, impls, repeats, budget_s, rounds, skip):
    """Runs every impl on one batch; returns rows. ``skip`` (impl -> steps/s seen) predicts slow ones away."""
    w = workload(env_name, dtype, batch, steps)
    runners = {}
    for impl in impls:
        seen = skip.get(impl)  # only numpy_loop's time is predictable (linear in the batch); it is skipped
        if impl == "numpy_loop" and (batch > 100 or (seen is not None and batch * steps / seen > budget_s)):
            log(f"  skip {impl}: too slow at batch {batch:,} (a Python loop per run; run only up to 100)")
            continue
        runners[impl] = RUNNERS[impl](w)
    timings = measure(runners, repeats, rounds=rounds, budget_s=budget_s, fill_s=FILL_S)
    ref = timings["iapf_jax"].result if "iapf_jax" in timings else None
    rows = []
    for impl, t in timings.items():
        useful = int(np.asarray(t.result["steps"], np.int64).sum())
        med = t.median_s
        agree, maxdiff = agreement(ref, t.result) if ref is not None else (float("nan"), float("nan"))
        sps = useful / med
        skip[impl] = sps
        rows.append(
            {
                "impl": impl,
                "env": env_name,
                "batch": batch,
                "dtype": dtype,
                "steps_per_s": sps,
                "compile_s": t.compile_s,
                "lower_s": t.lower_s,
                "max_steps": steps,
                "useful_steps": useful,
                "median_s": med,
                "repeats": len(t.times),
                "calls_per_sample": t.calls,
                "agree_with_iapf_jax": agree,
                "max_final_diff": maxdiff,
            }
        )
        log(
            f"  {impl:17s} {sps / 1e6:8.3f} M steps/s  compile {t.compile_s:5.2f}s  agree {agree:.4f}"
            f"  max|dq| {maxdiff:.1e}  ({len(t.times)} x {med:.3f}s)"
        )
    return rows


def study(mode: str, impls) -> list[dict]:
    plan_, repeats, budget, rounds, steps_of = SIZES[mode]
    rows = []
    points = [(group, b) for group, batches in plan_.items() for b in batches]
    skips: dict = {}
    for (env_name, dtype), b in harness.progress(points, desc="throughput", unit="point"):
        skip = skips.setdefault((env_name, dtype), {})  # per group, as before
        steps = steps_of(b)
        log(f"{env_name} {dtype} batch {b:,} max_steps {steps}")
        point_impls = [i for i in impls if i != "iapf_jax_vectorized" or (env_name, dtype) == ("E6", "float32")]
        rows += measure_point(env_name, dtype, b, steps, point_impls, repeats, budget, rounds, skip)
    return rows


# ---------------------------------------------------------------- report


def _fmt(x):
    return f"{x / 1e6:.3f}" if x >= 1e4 else f"{x / 1e6:.4f}"


def _machine(meta: dict) -> str:
    cpu = f"{meta['cpu_model']}, " if meta.get("cpu_model") else ""
    return (
        f"Machine: {cpu}{meta['device_kind']} ({meta['platform']}), {meta['cores']} cores, "
        f"{meta['jax_devices']} JAX host devices, JAX {meta['jax']}, numba {meta['numba']}, NumPy {meta['numpy']}; "
        f"{meta['date']}. The machine was shared with other jobs (load average at start "
        f"{meta['loadavg_start']}, at end {meta['loadavg_end']}): absolute numbers are noisy, ratios within one "
        "point (interleaved repeats) are the figures to quote."
    )


def report(rows: list[dict]) -> tuple[list[str], list[str]]:
    """The throughput tables and the ratios (two README sections)."""
    lines = ["## Throughput (million planner-steps/s; compile seconds in brackets)", ""]
    impls = [i for i in IMPLS if any(r["impl"] == i for r in rows)]
    for env_name, dtype in GROUPS:
        sel = [r for r in rows if r["env"] == env_name and r["dtype"] == dtype]
        if not sel:
            continue
        lines += [
            f"### {env_name}, {dtype}",
            "",
            "| batch | max_steps | " + " | ".join(impls) + " |",
            "|---:|---:|" + "---:|" * len(impls),
        ]
        for b in sorted({r["batch"] for r in sel}):
            cells = []
            for i in impls:
                r = next((r for r in sel if r["batch"] == b and r["impl"] == i), None)
                cells.append(
                    "-"
                    if r is None
                    else (_fmt(r["steps_per_s"]) + (f" ({r['compile_s']:.1f})" if r["compile_s"] >= 0.05 else ""))
                )
            ms = next(r["max_steps"] for r in sel if r["batch"] == b)
            lines.append(f"| {b:,} | {ms} | " + " | ".join(cells) + " |")
        lines.append("")
    ratios = [
        "## Ratios at the largest batch (same run)",
        "",
        "| env | dtype | batch | iapf_jax / numba_parallel | "
        "iapf_jax / numpy_vectorized | iapf_jax / jax_naive | iapf_jax / iapf_jax_vectorized | agreement of peers |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for env_name, dtype in GROUPS:
        sel = [r for r in rows if r["env"] == env_name and r["dtype"] == dtype]
        if not sel:
            continue
        b = max(r["batch"] for r in sel)
        at = {r["impl"]: r for r in sel if r["batch"] == b}
        ref = at["iapf_jax"]["steps_per_s"]
        ratio = lambda k, at=at, ref=ref: f"{ref / at[k]['steps_per_s']:.1f}x" if k in at else "-"  # noqa: E731
        agree = ", ".join(f"{k} {at[k]['agree_with_iapf_jax']:.4f}" for k in at if k != "iapf_jax")
        ratios.append(
            f"| {env_name} | {dtype} | {b:,} | {ratio('numba_parallel')} | {ratio('numpy_vectorized')} | "
            f"{ratio('jax_naive')} | {ratio('iapf_jax_vectorized')} | {agree} |"
        )
    return lines, ratios + [""]


def plot(rows: list[dict], rf: dict | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    impls = [i for i in IMPLS if any(r["impl"] == i for r in rows)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (env_name, dtype) in zip(axes, (("E6", "float32"), ("E6", "float64"))):
        for impl in impls:
            sel = sorted(
                (r for r in rows if r["env"] == env_name and r["dtype"] == dtype and r["impl"] == impl),
                key=lambda r: r["batch"],
            )
            if sel:
                ax.plot(
                    [r["batch"] for r in sel],
                    [r["steps_per_s"] for r in sel],
                    "o-",
                    label=impl,
                    color=f"C{IMPLS.index(impl)}",
                )
        if rf and dtype == "float32":
            ax.axhline(rf["steps_per_s"], color="k", ls="--", lw=1, label="roofline (C)")
        ax.set(
            xscale="log", yscale="log", xlabel="batch (runs)", ylabel="planner-steps/s", title=f"{env_name}, {dtype}"
        )
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(data: dict, readme: Path, command: str) -> None:
    """benchmarks/README.md from the rows of every study, and throughput.png / obstacles.png beside it."""
    rows, meta = data["rows"], data["meta"]
    lines = [
        "# Benchmarks",
        "",
        "Generated by `benchmarks/throughput.py`; do not edit by hand. Regenerate with:",
        "",
        f"    {command}",
        "",
        _machine(meta),
        "",
        "One step = one force evaluation and move of one run. Every implementation runs the same batch "
        "(starts (0, y), y in [3, 7); xi in [0.1, 0.6); the config's other gains; `max_steps` as listed) "
        "and its status, step count and final position are checked against iapf_jax's.",
        "",
        "Implementations: **iapf_jax** = `plan_batch` (default engine: refilled lane pool, sharded over the "
        'host devices) with `Options()` (`obstacle_loop="auto"`, the default: a Python loop over obstacles up '
        "to 32, one op on the (N, 2) array above); **iapf_jax_vectorized** = the same with "
        '`obstacle_loop="vectorized"` (always the (N, 2) op); **jax_naive** = '
        "`jax.vmap(plan)` with the (N, 2) obstacle op; **numba_parallel** = `@njit(parallel=True)`, prange "
        "over runs; **numpy_vectorized** = NumPy over the batch, Python loop over steps; **numpy_loop** = "
        "Python loop per run (the paper's style).",
        "",
    ]
    tables, ratios = report(rows)
    lines += tables + ratios
    lines += roofline.report(data.get("roofline"), rows)
    lines += utilisation.report(data.get("utilisation"))
    lines += obstacles.report(data.get("obstacles"))
    lines += single_run.report(data.get("single_run"))
    lines += ["## Scaling plot", "", "![steps/s against batch](throughput.png)", ""]
    readme.parent.mkdir(parents=True, exist_ok=True)
    plot(rows, data.get("roofline"), readme.parent / "throughput.png")
    obstacles.plot(data.get("obstacles"), readme.parent / "obstacles.png")
    readme.write_text("\n".join(lines))


# ---------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_mode_flags(ap)
    ap.add_argument(
        "--out", type=Path, default=None, help="JSON output (default benchmarks/results[-quick].json; smoke: a tmp dir)"
    )
    ap.add_argument(
        "--readme", type=Path, default=None, help="markdown report (default benchmarks/README.md; smoke: a tmp dir)"
    )
    ap.add_argument("--impls", default=",".join(IMPLS), help="comma-separated subset of " + ",".join(IMPLS))
    ap.add_argument("--roofline", default=None, help=f"C roofline script (default ${roofline.ENV_VAR}; none: skip)")
    ap.add_argument("--from-json", type=Path, default=None, help="only regenerate the report from this results file")
    args = ap.parse_args(argv)
    mode = mode_of(args)
    tmp = Path(tempfile.gettempdir()) / "iapf-bench-smoke"
    readme = args.readme or (tmp / "README.md" if mode == "smoke" else HERE / "README.md")

    if args.from_json:
        data = json.loads(args.from_json.read_text())
        quick = " --quick" if data["meta"].get("quick") else ""
        cmd = data["meta"].get("command") or f"python benchmarks/throughput.py{quick} --out {args.from_json}"
        write_report(data, readme, cmd)
        print(f"wrote {readme} from {args.from_json}", flush=True)
        return 0

    out = args.out or (
        tmp / "results.json" if mode == "smoke" else HERE / ("results-quick.json" if args.quick else "results.json")
    )
    impls = [i for i in args.impls.split(",") if i]
    cmd = (
        "python benchmarks/throughput.py"
        + {"full": "", "quick": " --quick", "smoke": " --smoke"}[mode]
        + (f" --out {args.out}" if args.out else "")
        + (f" --roofline {args.roofline}" if args.roofline else "")
    )
    meta = machine_info(quick=args.quick, mode=mode, command=cmd)
    t_start = time.perf_counter()
    data = {"meta": meta, "rows": study(mode, impls)}
    log("roofline")
    data["roofline"] = roofline.run(roofline.script_path(args.roofline), *roofline.SIZES[mode])
    log("lane utilisation")
    data["utilisation"] = utilisation.study(*utilisation.SIZES[mode])
    log("obstacle count")
    data["obstacles"] = obstacles.study(*obstacles.SIZES[mode])
    log("single run")
    data["single_run"] = single_run.study(single_run.SIZES[mode])
    meta["loadavg_end"] = harness.loadavg()
    meta["wall_s"] = time.perf_counter() - t_start
    harness.write_json(out, data)
    write_report(data, readme, cmd)
    print(f"wrote {out} and {readme} in {meta['wall_s']:.0f}s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
