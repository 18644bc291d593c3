"""Why ``Params()`` has its defaults: I-APF (and I-APF+) success with candidate gains on simple random worlds.

180 worlds (60 each of clutter_low, clutter_mid, goal_cluster; seed 11), 5000 steps, float64:

    python benchmarks/defaults.py
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np

import iapf_jax as ia

from harness import cpu_model  # beside this file (it also sets JAX up)

FAMILIES = ("clutter_low", "clutter_mid", "goal_cluster")
N = 60


def main() -> None:
    ws = ia.generate(FAMILIES, N, seed=11)
    env = ia.stack_envs([ia.make_env(w.goal, w.obstacles, robot_radius=w.robot_radius) for w in ws])
    starts = jnp.asarray(np.stack([w.start for w in ws]))
    cands = {"Params()": ia.Params(), "former (xi .15 eta 2 r 4 m .1)": ia.Params(xi=0.15, eta=2.0, m=0.1)}
    for xi, eta, r, m in itertools.product([0.15, 0.5], [0.5, 2.0], [1.5, 4.0], [0.1, 6.0]):
        cands[f"xi {xi} eta {eta} r {r} m {m}"] = ia.Params(xi=xi, eta=eta, r=r, m=m)
    print(f"cpu: {cpu_model()}; {len(ws)} worlds ({', '.join(FAMILIES)}, {N} each, seed 11)")
    for method in ("iapf", "iapf_plus"):
        for name, p in cands.items():
            res = ia.plan_batch(starts, p, env, ia.Options(method=method, max_steps=5000))
            ok = np.asarray(res.status) == ia.Status.REACHED
            fams = " ".join(f"{ok[i * N : (i + 1) * N].mean():.2f}" for i in range(len(FAMILIES)))
            print(f"{method:9s} {name:32s} reached {ok.mean():.2f}  per family {fams}", flush=True)


if __name__ == "__main__":
    main()
