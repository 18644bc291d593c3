"""The obstacle cull (``Options(obstacle_loop="culled")``): its error on the paper's planner and its step rate.

    python benchmarks/cull.py [--out benchmarks/cull.json] [--rounds 30]

1. Table III (E1-E6, the paper's I-APF and gains, float64) with the full sum and culled to
   ``cull_k`` = 4, 8 and 16 nearest obstacles (a list every 8 moves): steps, E_rg, D_trav and
   the largest distance between the culled and the exact path's points.
2. The step rate of I-APF+ (the portfolio's second gain set) on the 128 wall worlds of the
   evaluation suite (``wall_gap``, ``narrow``: 27-57 discs, padded to 64), 32 lanes, 64 moves
   from each start: the full sum, culled to 16 with a list every 8, 16 or 64 moves, and the
   worlds cut to their 16 discs nearest the start (what a free list would cost), interleaved,
   the best of ``--rounds``.
The suite's answers with the cull: ``benchmarks/portfolio_profile.py --suite DIR --cull 16``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from iapf_jax.process import configure

configure("best", "float64")  # before JAX starts: the flags of `iapf run --planner best`

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.io.config import load_paper_problems  # noqa: E402
from iapf_jax.layout import pad_env  # noqa: E402
from iapf_jax.planner import make_stepper, run_steps  # noqa: E402
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, default_gains  # noqa: E402

import harness  # noqa: E402  (beside this file)
from machine import cpu_model  # noqa: E402


def paper_error() -> list[dict]:
    rows = []
    for prob in load_paper_problems():
        n = int(np.shape(prob.env.obstacles)[0])
        opts = ia.Options(max_steps=prob.max_steps, record=True)
        exact = ia.plan(prob.start, prob.params, prob.env, opts)
        path = np.asarray(exact.trajectory)[: int(exact.steps) + 1]
        row = {"env": prob.name, "obstacles": n, "exact": _summary(exact)}
        for k in (4, 8, 16):
            if k >= n:
                continue
            cut = ia.plan(
                prob.start, prob.params, prob.env, dataclasses.replace(opts, obstacle_loop="culled", cull_k=k)
            )
            other = np.asarray(cut.trajectory)[: int(cut.steps) + 1]
            m = min(len(path), len(other))
            row[f"cull_{k}"] = {**_summary(cut), "max_point_gap": float(np.max(np.hypot(*(path[:m] - other[:m]).T)))}
        rows.append(row)
        print(row, flush=True)
    return rows


def _summary(r) -> dict:
    return {
        "status": ia.Status(int(r.status)).name,
        "steps": int(r.steps),
        "e_rg": float(r.e_rg),
        "d_trav": float(r.d_trav),
    }


def step_rates(rounds: int) -> dict:
    ws = ia.generate(["wall_gap", "narrow"], 64, seed=2026)
    p = ia.Params(*(x[1] for x in default_gains(jnp.float64)))
    starts = jnp.asarray(np.stack([w.start for w in ws]))

    def envs(keep=None):
        out = []
        for w in ws:
            obs = (
                w.obstacles
                if keep is None
                else w.obstacles[np.argsort(np.hypot(*(w.obstacles[:, :2] - w.start).T))[:keep]]
            )
            out.append(pad_env(ia.make_env(w.goal, obs, robot_radius=w.robot_radius, dtype=jnp.float64), keep or 64))
        return ia.stack_envs(out)

    base = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=600)
    culled = dataclasses.replace(base, obstacle_loop="culled", cull_k=16)
    cases = {
        "full sum, 64 slots": (envs(), base),
        "culled to 16, list every 8": (envs(), culled),
        "culled to 16, list every 16": (envs(), dataclasses.replace(culled, cull_every=16)),
        "culled to 16, list every 64": (envs(), dataclasses.replace(culled, cull_every=64)),
        "the 16 nearest the start only": (envs(16), base),
    }
    fns = {}
    for name, (env, o) in cases.items():
        st0 = jax.jit(jax.vmap(lambda s, e, o=o: make_stepper(p, e, o).init(s)))(starts, env)
        f = jax.jit(jax.vmap(lambda s, e, o=o: run_steps(make_stepper(p, e, o), s, 64)[0]))
        n = int(np.sum(jax.block_until_ready(f(st0, env)).steps))
        fns[name] = (f, st0, env, n)
    best = {k: float("inf") for k in fns}
    for _ in range(rounds):  # interleaved: each round times every case once
        for k, (f, st0, env, _n) in fns.items():
            t = time.perf_counter()
            jax.block_until_ready(f(st0, env))
            best[k] = min(best[k], time.perf_counter() - t)
    full = fns["full sum, 64 slots"][3] / best["full sum, 64 slots"]
    out = {}
    for k, (_f, _s, _e, n) in fns.items():
        out[k] = {"steps": n, "steps_per_s": n / best[k], "vs_full": n / best[k] / full}
        print(f"{k}: {n / best[k]:,.0f} steps/s, {n / best[k] / full:.2f}x the full sum", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/cull.json")
    ap.add_argument("--rounds", type=int, default=30)
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    meta = {
        "cpu_model": cpu_model(),
        "jax_devices": len(jax.devices()),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    harness.write_json(args.out, {"meta": meta, "paper": paper_error(), "step_rates": step_rates(args.rounds)})


if __name__ == "__main__":
    main()
