"""What XLA:CPU's runtime costs a small batch: per call, per batch step around 512-byte buffers, per device moved to.

    python benchmarks/small_batch_runtime.py [--out benchmarks/small_batch_runtime.json] [--lanes]

Three measurements behind docs/performance.md ("What XLA:CPU's runtime does
below 1,000 runs"), on the throughput workload (``harness.workload``), each
time the median of 7 samples of back-to-back calls filling about 0.2 s:

1. The fixed cost of a call: ``plan_batch`` on 64 E1 runs with ``max_steps``
   1 against a trivial ``jit`` of the same 14 arguments.
2. The cost of a step of the batch for one pool exactly as wide as the batch,
   across the width where the pool's largest buffer (the complex repulsion:
   8 bytes per lane in float32, 16 in float64) passes 512 bytes, XLA:CPU's
   threshold for running a loop body in the calling thread.
3. Moving data between host devices: a trivial two-device ``shard_map`` with
   its input in place, on device 0, and with 13 small replicated inputs; and
   ``plan_batch`` on 64 runs on one device against two.

``--lanes`` adds iapf_jax / numba_parallel with the default pool width and
with the pool capped at the 512-byte width, 48 to 512 runs (minutes).
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from pathlib import Path

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

from iapf_jax import Options, Result, plan_batch  # noqa: E402

import harness  # noqa: E402  (host devices and x64 before JAX starts)
from harness import write_json  # noqa: E402


def per_call_s(fn, fill_s: float = 0.2, repeats: int = 7) -> float:
    """Median seconds per call of ``fn`` over ``repeats`` samples of about ``fill_s`` each.

    Every call is blocked on, unlike ``harness.measure(calls=)`` (one block per
    sample), so that asynchronous dispatch cannot overlap one call's fixed
    cost with the next call's run: the fixed cost per call is what is measured.
    """
    jax.block_until_ready(fn())
    t = time.perf_counter()
    jax.block_until_ready(fn())
    calls = max(1, int(fill_s / max(time.perf_counter() - t, 1e-7)))
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            jax.block_until_ready(fn())
        samples.append((time.perf_counter() - t) / calls)
    return statistics.median(samples)


def inputs(env_name: str, dtype: str, b: int):
    w = harness.workload(env_name, dtype, b, 300)
    return (jnp.asarray(w.starts), w.prob.params._replace(xi=jnp.asarray(w.xi, w.starts.dtype)), w.env), w


def fixed_cost() -> dict:
    args, _ = inputs("E1", "float64", 64)

    @jax.jit
    def trivial(starts, params, env, valid):
        x = starts[:, 0] * params.xi + env.robot_radius + valid
        return Result(x.astype(jnp.int32), x.astype(jnp.int32), x, x, x, starts)

    one = (jax.devices()[0],)
    return {
        "plan_batch_64_runs_max_steps_1_us": 1e6 * per_call_s(lambda: plan_batch(*args, Options(max_steps=1))),
        "plan_batch_64_runs_max_steps_1_one_device_us": 1e6
        * per_call_s(lambda: plan_batch(*args, Options(max_steps=1), devices=one)),
        "trivial_jit_same_arguments_us": 1e6 * per_call_s(lambda: trivial(*args, np.int32(64))),
    }


def step_cost() -> list[dict]:
    rows = []
    one = (jax.devices()[0],)
    for dtype, widths in (("float32", (32, 48, 64, 80, 100, 128)), ("float64", (16, 24, 32, 40, 64))):
        for w in widths:
            args, _ = inputs("E1", dtype, w)
            opts = Options(max_steps=300)
            steps = int(np.asarray(plan_batch(*args, opts, devices=one, lanes=w).steps).max())
            s = per_call_s(functools.partial(plan_batch, *args, opts, devices=one, lanes=w))
            rows.append(
                {
                    "dtype": dtype,
                    "lanes": w,
                    "repulsion_buffer_bytes": w * 2 * np.dtype(dtype).itemsize,
                    "us_per_step_of_the_batch": 1e6 * s / steps,
                }
            )
            harness.log(rows[-1])
    return rows


def devices_cost() -> dict:
    out: dict = {}
    if len(jax.devices()) < 2:
        return {"skipped": "one device"}
    mesh = Mesh(np.array(jax.devices()[:2]), ("r",))
    sm = jax.jit(jax.shard_map(lambda x: x * 2.0, mesh=mesh, in_specs=P("r"), out_specs=P("r"), check_vma=False))
    placed = jax.device_put(jnp.ones((2, 32)), NamedSharding(mesh, P("r")))
    out["shard_map_input_in_place_us"] = 1e6 * per_call_s(lambda: sm(placed))
    on0 = jnp.ones((2, 32))
    out["shard_map_input_on_device_0_us"] = 1e6 * per_call_s(lambda: sm(on0))

    def total(*xs):
        return jnp.stack([x.sum() for x in xs]).sum()[None]

    sm13 = jax.jit(jax.shard_map(total, mesh=mesh, in_specs=(P(),) * 13, out_specs=P("r"), check_vma=False))
    leaves = [jnp.ones((64,)) for _ in range(13)]
    out["shard_map_13_replicated_inputs_on_device_0_us"] = 1e6 * per_call_s(lambda: sm13(*leaves))
    args, _ = inputs("E1", "float64", 64)
    for ms in (30, 300):
        opts = Options(max_steps=ms)
        for name, devs in (("one_device", jax.devices()[:1]), ("two_devices", jax.devices()[:2])):
            call = functools.partial(plan_batch, *args, opts, devices=devs)
            out[f"plan_batch_64_runs_max_steps_{ms}_{name}_us"] = 1e6 * per_call_s(call)
    return out


def lanes_cap() -> list[dict]:
    rows = []
    for env_name, dtype in (("E1", "float64"), ("E1", "float32"), ("E6", "float64"), ("E6", "float32")):
        cap = 512 // (2 * np.dtype(dtype).itemsize)
        for b in (48, 64, 100, 128, 200, 256, 512):
            args, w = inputs(env_name, dtype, b)
            opts = Options(max_steps=300)
            runners = {
                "default": harness.Runner(0.0, functools.partial(plan_batch, *args, opts)),
                "capped": harness.Runner(0.0, functools.partial(plan_batch, *args, opts, lanes=cap)),
                "numba_parallel": harness.RUNNERS["numba_parallel"](w),
            }
            t = harness.measure(runners, 7, fill_s=0.05)
            num = t["numba_parallel"].median_s
            rows.append(
                {
                    "env": env_name,
                    "dtype": dtype,
                    "batch": b,
                    "cap_lanes": cap,
                    "default_vs_numba": num / t["default"].median_s,
                    "capped_vs_numba": num / t["capped"].median_s,
                }
            )
            harness.log(rows[-1])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--lanes", action="store_true", help="also the default against the capped pool width (minutes)")
    args = ap.parse_args(argv)
    meta = harness.machine_info()
    data = {"meta": meta, "fixed_cost": fixed_cost()}
    harness.log(data["fixed_cost"])
    data["step_cost"] = step_cost()
    data["devices"] = devices_cost()
    harness.log(data["devices"])
    if args.lanes:
        data["lanes_cap"] = lanes_cap()
    for k, v in data["fixed_cost"].items():
        print(f"{k}: {v:.0f}")
    print("| dtype | lanes | repulsion buffer bytes | us per step of the batch |\n|---|---:|---:|---:|")
    for r in data["step_cost"]:
        print(f"| {r['dtype']} | {r['lanes']} | {r['repulsion_buffer_bytes']} | {r['us_per_step_of_the_batch']:.2f} |")
    for k, v in data["devices"].items():
        print(f"{k}: {v if isinstance(v, str) else f'{v:.0f}'}")
    for r in data.get("lanes_cap", []):
        print(r)
    if args.out:
        write_json(args.out, data)
    return 0


if __name__ == "__main__":
    main()
