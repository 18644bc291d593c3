"""``iapf tune CONFIG --params xi,m[,...]``: gradient-based tuning of the gains (see :mod:`iapf_jax.tuning`)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ..io.config import check_start, load_config
from ..tuning import DEFAULT_LEARNING_RATE, tune
from ..types import GAINS, Status
from .common import (
    UsageError,
    add_cache,
    add_json,
    add_precision,
    dtype_of,
    dumps,
    finite_or_none,
    format_table,
    parent,
    set_precision,
)


def _names(text: str) -> tuple[str, ...]:
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [k for k in names if k not in GAINS]
    if not names or bad:
        raise UsageError(f"--params {text!r}: expected a comma-separated list of {', '.join(GAINS)}")
    if len(set(names)) != len(names):
        raise UsageError(f"--params {text!r}: a gain is named twice")
    return names


def _start(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--start {text!r}: expected X,Y (two numbers)") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UsageError(f"--start {text!r}: must be finite")
    return x, y


def _side(res, params, names, n_starts: int) -> dict:
    """JSON-ready summary of one side (before or after): scalars for one start, lists for many."""
    status = [Status(int(s)).label for s in np.asarray(res.status)]
    d_trav = [float(d) for d in np.asarray(res.d_trav)]
    clear = [finite_or_none(c) for c in np.asarray(res.min_clearance)]
    gains = {k: float(getattr(params, k)) for k in GAINS}
    one = n_starts == 1
    return {
        "status": status[0] if one else status,
        "d_trav": d_trav[0] if one else d_trav,
        "min_clearance": clear[0] if one else finite_or_none(min(np.asarray(res.min_clearance))),
        "d_trav_mean": float(np.mean(d_trav)),
        "gains": gains,
        "tuned": list(names),
    }


def main(args) -> int:
    names = _names(args.params)
    if not (math.isfinite(args.clearance) and args.clearance >= 0):
        raise UsageError(f"--clearance {args.clearance}: must be a finite number >= 0")
    for flag, value in (("--iters", args.iters), ("--seeds", args.seeds)):
        if value < 1:
            raise UsageError(f"{flag} {value}: must be >= 1")
    if args.grid is not None and args.grid < 2:
        raise UsageError(f"--grid {args.grid}: must be >= 2")
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise UsageError(f"--lr {args.lr}: must be > 0")
    starts = [_start(s) for s in args.start] if args.start else None
    set_precision(args.precision)
    dtype = dtype_of(args.precision)
    prob = load_config(args.config, dtype)
    bad = [k for k in names if float(getattr(prob.params, k)) <= 0]
    if bad:
        raise UsageError(f"--params: {', '.join(bad)} must be > 0 in {args.config} to be tuned (log-space search)")
    for s in starts or ():  # the config's own rules: not the goal, not inside an obstacle
        check_start(s, prob.env, str(args.config), key=f"--start {s[0]:g},{s[1]:g}")
    starts_arr = jnp.asarray(starts, dtype) if starts else prob.start.reshape(1, 2)
    out = tune(
        starts_arr,
        prob.params,
        prob.env,
        names,
        clearance=args.clearance,
        max_steps=prob.max_steps,
        grid_points=args.grid,
        n_seeds=args.seeds,
        iters=args.iters,
        learning_rate=args.lr,
    )
    n = starts_arr.shape[0]
    before = _side(out.before, out.before_params, names, n)
    after = _side(out.after, out.after_params, names, n)
    gain = 1.0 - after["d_trav_mean"] / before["d_trav_mean"] if before["d_trav_mean"] > 0 else None
    record = {
        "config": str(args.config),
        "name": prob.name,
        "params": list(names),
        "clearance": args.clearance,
        "starts": [[float(x) for x in s] for s in starts_arr.tolist()],
        "feasible": out.feasible,
        "grid_size": out.grid_size,
        "seed_d_trav": None if math.isnan(out.seed_d_trav) else out.seed_d_trav,
        "candidates": out.candidates,
        "shorter_by": gain,
        "before": before,
        "after": after,
    }
    if args.json:
        print(dumps(record))
        return 0
    rows = []
    for label, side in (("before", before), ("after", after)):
        st = side["status"] if isinstance(side["status"], str) else ",".join(side["status"])
        rows.append(
            {
                "": label,
                "status": st,
                "d_trav": side["d_trav_mean"],
                "min_clearance": side["min_clearance"],
                **{k: side["gains"][k] for k in GAINS},
            }
        )
    print(format_table(rows, ["", "status", "d_trav", "min_clearance", *GAINS]))
    shorter = "-" if gain is None else f"{100 * gain:.1f}%"
    print(
        f"{prob.name}: mean D_trav {shorter} shorter (grid {out.grid_size} points, "
        f"{out.candidates} iterates verified){'' if out.feasible else '; no feasible point found'}"
    )
    return 0


def add_parser(sub) -> None:
    """Registers ``tune`` on the ``iapf`` subparsers ``sub``."""
    parents = [parent(add_cache, add_precision, lambda p: add_json(p, "print one JSON object with before and after"))]
    p = sub.add_parser("tune", help="tune gains by gradient descent for shorter safe paths", parents=parents)
    p.add_argument("config", metavar="CONFIG", help="TOML config file")
    p.add_argument(
        "--params", required=True, metavar="LIST", help=f"gains to tune, comma-separated ({','.join(GAINS)})"
    )
    p.add_argument("--clearance", type=float, default=0.25, help="least min clearance to keep (default: %(default)s)")
    p.add_argument(
        "--start", action="append", metavar="X,Y", help="a start point (repeat for many; default: the config's)"
    )
    p.add_argument(
        "--grid",
        type=int,
        default=None,
        metavar="N",
        help="grid values per gain (default: <= 16384 points, 5 per gain for all six)",
    )
    p.add_argument(
        "--seeds", type=int, default=4, metavar="N", help="grid points that seed Adam (default: %(default)s)"
    )
    p.add_argument("--iters", type=int, default=60, metavar="N", help="Adam iterations (default: %(default)s)")
    p.add_argument(
        "--lr", type=float, default=DEFAULT_LEARNING_RATE, help="Adam step size in log(gain) (default: %(default)s)"
    )
    p.set_defaults(func=main)
