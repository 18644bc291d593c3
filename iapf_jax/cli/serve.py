"""``iapf serve``: a long-lived planner, JSON lines on stdin -> JSON lines on stdout, one answer per request.

A request is one JSON object per line::

    {"id": 1, "config": "world.toml"}
    {"id": 2, "env": {"start": [0, 5], "goal": [10, 5], "obstacles": [[5, 5, 0.5]]}, "margin": 0.2}
    {"id": 3, "env": {...}, "planner": "paper", "params": {"xi": 0.21, "m": 6}}

``env`` has the keys of a config's ``[env]`` table (``robot_radius`` optional); ``params`` the keys of its
``[params]`` table, all optional (``tol`` and ``max_steps`` for ``best``; the paper's planner takes the
gains too, else ``Params()``'s). ``planner`` (``best`` | ``paper``) and ``margin`` default to the
command's options. The answer echoes ``id``::

    {"id": 1, "status": "reached", "path": [[x, y], ...], "length": ..., "min_clearance": ..., "steps": ...,
     "seconds": ...}

``min_clearance`` is the path's least clearance, every segment measured exactly; ``seconds`` the wall
time of the request. A bad line gets ``{"id": ..., "error": "..."}`` and the server goes on. End of input
ends it with status 0, Ctrl-C with 130. Worlds are padded to an obstacle bucket (8, 16, 32, ...), so after
the first request of a bucket (or the first ever, with the program store) each answer takes tens of ms.
"""

from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from ..collision import host_clearance
from ..io.config import ConfigError, load_config, problem_from_dict
from ..layout import pad_env
from ..planner import plan_path
from ..portfolio import PORTFOLIO_MARGIN, PortfolioBatch
from ..programs import compile_note
from ..types import Options, Status
from .common import add_cache, add_precision, dtype_of, dumps, finite_or_none, parent, planner_precision, set_precision
from .run import plan_best

_KEYS = {"id", "config", "env", "params", "planner", "margin"}


def add_parser(sub) -> None:
    """Registers ``serve`` on the ``iapf`` subparsers ``sub``."""
    p = sub.add_parser(
        "serve",
        help="a long-lived planner: JSON lines on stdin -> JSON lines on stdout",
        parents=[parent(add_cache, lambda p: add_precision(p, None))],
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--planner", choices=["best", "paper"], default="best", help="default: %(default)s")
    p.add_argument(
        "--margin",
        type=float,
        default=PORTFOLIO_MARGIN,
        metavar="M",
        help="best's least clearance, unless a request gives one (default: %(default)s)",
    )
    p.set_defaults(func=main)


class RequestError(Exception):
    """A request that cannot be planned: answered with an error line."""


def main(args) -> int:
    set_precision(args.precision or "float64")  # x64 on unless every request is float32
    for line in sys.stdin:
        if not line.strip():
            continue
        out = answer(line, args)
        sys.stdout.write(dumps(out) + "\n")
        sys.stdout.flush()
    return 0


def answer(line: str, args) -> dict:
    """The answer to one request line (an error answer for a bad one; never raises for bad input)."""
    t0 = time.perf_counter()
    rid = None
    try:
        try:
            req = json.loads(line)
        except json.JSONDecodeError as err:
            raise RequestError(f"not JSON: {err.msg} (column {err.colno})") from None
        if not isinstance(req, dict):
            raise RequestError(f"a request is a JSON object, got {type(req).__name__}")
        rid = req.get("id")
        out = _plan(req, args)
    except (RequestError, ConfigError, ValueError, TypeError) as err:
        return {"id": rid, "error": str(err)}
    return {"id": rid, **out, "seconds": time.perf_counter() - t0}


def _plan(req: dict, args) -> dict:
    unknown = sorted(set(req) - _KEYS)
    if unknown:
        raise RequestError(f"unknown key(s) {', '.join(map(repr, unknown))} (keys: {', '.join(sorted(_KEYS))})")
    planner = req.get("planner", args.planner)
    if planner not in ("best", "paper"):
        raise RequestError(f"planner must be 'best' or 'paper', got {planner!r}")
    margin = req.get("margin", args.margin)
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) or margin < 0:
        raise RequestError(f"margin must be a finite number >= 0, got {margin!r}")
    if planner == "paper" and "margin" in req:
        raise RequestError("margin goes with planner 'best' (the paper's planner keeps no margin)")
    precision = planner_precision(planner, args.precision)
    dtype = dtype_of(precision)
    if ("config" in req) == ("env" in req):
        raise RequestError("a request needs one of 'config' (a TOML file) or 'env' (a config's [env] table)")
    if "config" in req:
        if "params" in req:
            raise RequestError("'params' goes with 'env' (a config has its own)")
        prob = load_config(str(req["config"]), dtype, gains=False)
    else:
        table = {"env": req["env"], **({"params": req["params"]} if "params" in req else {})}
        prob = problem_from_dict(table, f"request {req.get('id')!r}", dtype, gains=False)
    n = PortfolioBatch().bucket(int(np.shape(prob.env.obstacles)[0]))
    with compile_note(f"the {planner} planner for {n} obstacles ({precision})", f"{planner}/{precision}/{n}"):
        return _answer(prob, planner, float(margin), n, precision)


def _answer(prob, planner: str, margin: float, n: int, precision: str) -> dict:
    if planner == "best":
        res, _, _ = plan_best([prob], precision, margin)
        path = res.path(0)
        status = int(res.status[0])
        length, clear = float(res.length[0]), float(res.clearance[0])
        steps = int(res.steps[0, res.winner[0]]) if res.winner[0] >= 0 else int(res.steps[0, 0])
    else:
        env = pad_env(prob.env, n)  # one compile per bucket (padding changes no result)
        res = plan_path(prob.start, prob.params, env, Options(max_steps=prob.max_steps))
        status, steps = int(res.status), int(res.steps)
        path = np.asarray(res.trajectory, np.float64)[: steps + 1]
        length = float(np.hypot(*np.diff(path, axis=0).T).sum())
        clear = float(host_clearance(path[None], [len(path)], prob.env)[0])
    found = status == Status.REACHED and len(path) > 0
    return {
        "status": Status(status).label,
        "path": np.asarray(path, float).tolist() if found or planner == "paper" else [],
        "length": finite_or_none(length) if found else None,
        "min_clearance": finite_or_none(clear) if len(path) else None,
        "steps": steps,
    }
