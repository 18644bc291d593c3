"""``iapf run CONFIG...``: plan the path of each config; a table, JSON lines and/or a figure.

``--planner paper`` (the default) is the paper's planner with each config's
gains; ``--planner best`` is the mode for arbitrary maps (I-APF+ with the
default gain portfolio and shortcutting, :mod:`iapf_jax.portfolio`). Configs
of different obstacle counts are padded to the largest, so a list of configs
compiles once per step limit.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import plotting
from ..collision import polyline_length
from ..io.atomic import atomic_write_bytes
from ..io.config import given_gains, load_team_or_config
from ..layout import pad_env, stack_envs
from ..planner import plan, plan_path
from ..portfolio import (
    PORTFOLIO_MARGIN,
    PORTFOLIO_OPTIONS,
    PortfolioBatch,
    PortfolioOptions,
    default_gains,
    default_mirror,
    plan_portfolio,
)
from ..programs import compile_note
from ..team import TeamProblem, plan_team
from ..types import Options, Status
from .common import (
    UsageError,
    add_cache,
    add_json,
    add_method,
    add_precision,
    check_figure_path,
    check_output_path,
    dtype_of,
    dumps,
    finite_or_none,
    format_table,
    parent,
    planner_precision,
    result_record,
    set_precision,
)

_COLUMNS = ["name", "method", "status", "steps", "e_rg", "d_trav", "min_clearance", "final"]
_BEST_COLUMNS = ["name", "planner", "status", "steps", "e_rg", "d_trav", "length", "min_clearance", "final"]


def add_parser(sub) -> None:
    """Registers ``run`` on the ``iapf`` subparsers ``sub``."""
    parents = [
        parent(
            add_cache,
            add_method,
            lambda p: add_precision(p, None),
            lambda p: add_json(p, "one JSON object per line per config"),
        )
    ]
    p = sub.add_parser("run", help="plan the path of each config", parents=parents)
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s)")
    p.add_argument(
        "--planner",
        choices=["paper", "best"],
        default="paper",
        help="paper: the paper's planner with the config's gains (default); best: for arbitrary maps "
        "(I-APF+, a gain portfolio, shortcutting; the config's tol and max_steps, the portfolio's gains)",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=None,
        metavar="M",
        help=f"with --planner best: the least clearance of the path, every segment M or more from every disc "
        f"plus the robot radius (default {PORTFOLIO_MARGIN}: 1%% of the paper's 10 x 10 field)",
    )
    p.add_argument(
        "--no-guide",
        dest="guide",
        action="store_false",
        help="with --planner best: no coarse guide where the portfolio fails or its path is long "
        "(docs/any-map.md, 'The coarse guide')",
    )
    p.add_argument("--path", action="store_true", help="with --json: add the path ([[x, y], ...]) and its length")
    p.add_argument(
        "--plot",
        metavar="PATH",
        help="draw the path(s) to PATH (.png, .pdf or .svg), or animate one config's run (.gif, or .mp4 "
        "with ffmpeg): its robots and moving discs step by step",
    )
    p.add_argument(
        "--path-out",
        metavar="FILE",
        help="write each config's path to FILE: .csv (columns config, name, point, x, y; point 0 is the "
        "start) or .json (a list of {config, name, status, length, path: [[x, y], ...]})",
    )
    p.set_defaults(func=main)


def main(args) -> int:
    args.precision = planner_precision(args.planner, args.precision)
    set_precision(args.precision)
    if args.path and not args.json:
        raise UsageError("--path: needs --json (the path is a field of each JSON line)")
    if args.planner == "best" and (args.method != "iapf" or args.no_aux):
        raise UsageError("--planner best: picks its own method; drop --method and --no-aux")
    best = args.planner == "best"
    if not args.guide and not best:
        raise UsageError("--no-guide: goes with --planner best (the paper's planner has no guide)")
    if args.margin is not None and not best:
        raise UsageError("--margin: goes with --planner best (the paper's planner keeps no margin)")
    if args.margin is not None and not (math.isfinite(args.margin) and args.margin >= 0):
        raise UsageError(f"--margin must be a finite number >= 0, got {args.margin}")
    problems = [load_team_or_config(p, dtype_of(args.precision), gains=not best) for p in args.configs]
    teams = [str(path) for path, prob in zip(args.configs, problems) if isinstance(prob, TeamProblem)]
    if best and teams:
        raise UsageError(f"--planner best: plans one robot; {teams[0]} is a team ([[robots]]; docs/dynamic.md)")
    moving = [str(path) for path, prob in zip(args.configs, problems) if prob.env.moving]
    if best and moving:
        raise UsageError(f"--planner best: plans static worlds only; {moving[0]} has moving discs (docs/dynamic.md)")
    if teams and args.method not in ("iapf", "iapf_plus"):
        raise UsageError(f"--method {args.method}: a team plans with iapf or iapf_plus ({teams[0]} is a team)")
    with_gains = [p for p in args.configs if best and given_gains(p)]
    if with_gains:  # never silently ignored
        which = with_gains[0] if len(with_gains) == 1 else f"{len(with_gains)} of the configs"
        print(
            f"iapf: note: --planner best plans with its own gain portfolio; the gains of {which} are not used "
            "(a config for it needs only [env], and tol and max_steps in [params])",
            file=sys.stderr,
        )
    animate = bool(args.plot) and Path(args.plot).suffix.lower() in plotting.ANIMATION_SUFFIXES
    if animate:
        if best or len(problems) != 1:
            raise UsageError(f"--plot {args.plot}: animates one config with the paper's planner")
        try:
            plotting.animation_writer(args.plot)
        except ValueError as err:
            raise UsageError(f"--plot {err}") from None
        check_output_path(args.plot, "--plot")
    elif args.plot:
        check_figure_path(args.plot, "--plot")
    if args.plot and len(problems) > 1 and (teams or moving):
        raise UsageError(f"--plot {args.plot}: draws one config with moving discs or a team; got {len(problems)}")
    if args.path_out:
        if Path(args.path_out).suffix.lower() not in (".csv", ".json"):
            raise UsageError(f"--path-out {args.path_out}: the name must end in .csv or .json")
        check_output_path(args.path_out, "--path-out")
    n_obs = max(int(np.shape(p.env.obstacles)[0]) for p in problems)
    if args.planner == "best":
        few = len(problems) <= PortfolioBatch().few
        n = PortfolioBatch().bucket(n_obs) if few else n_obs
        kind = f"best/{args.precision}/{n}/{'few' if few else 'batch'}"  # other programs, other compile times
        with compile_note(f"the best planner for {n} obstacles ({args.precision})", kind):
            rows, paths = _run_best(args, problems)
    else:
        what = f"{args.method}{'' if args.no_aux else '+v'}/{args.precision}/{n_obs}"
        with compile_note(f"the {args.method.upper()} planner for {n_obs} obstacles ({args.precision})", f"run/{what}"):
            rows, paths = _run_paper(args, problems)
    if not args.json:
        cols = _BEST_COLUMNS if args.planner == "best" else _COLUMNS
        if teams:  # a team's row: its status and steps, the least clearance of its robots, how many reached
            cols = [*cols, "robots_reached", "min_separation"]
        print(format_table(rows, cols))
    if args.path_out:
        write_paths(args.path_out, rows, paths)
        print(f"wrote {args.path_out}", file=sys.stderr)
    if args.plot:
        _plot(args, problems, rows, paths, animate)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _plot(args, problems, rows, paths, animate: bool) -> None:
    """The figure (or animation) of ``--plot``; a team's or a moving world's in one panel of its own."""
    if animate or any(isinstance(p, TeamProblem) or p.env.moving for p in problems):
        prob, row = problems[0], rows[0]
        robot_paths = row.get("_robot_paths", [paths[0]])
        if isinstance(prob, TeamProblem):
            starts, goals, radii = (np.asarray(x) for x in prob.team)
        else:
            starts, goals = np.asarray(prob.start)[None], np.asarray(prob.env.goal)[None]
            radii = np.atleast_1d(np.asarray(prob.env.robot_radius))
        dt = 1.0 if prob.env.dt is None else float(prob.env.dt)
        title = f"{prob.name}: {row['status']}"
        if animate:
            plotting.save_animation(prob.env, robot_paths, np.asarray(radii), starts, goals, args.plot, dt, title)
        else:
            fig = plotting.motion_figure(prob.env, robot_paths, np.asarray(radii), starts, goals, dt, title)
            plotting.save(fig, args.plot)
        return
    if args.planner == "best":
        label = "best"
    else:
        label = args.method.upper() + ("" if args.method == "tapf" or not args.no_aux else " (no v)")
    plotting.save(plotting.paths_figure(problems, [{label: t} for t in paths]), args.plot)


def write_paths(path, rows: list[dict], paths: list[np.ndarray]) -> None:
    """Each row's path ((P, 2) points; point 0 the start) to ``path``, .csv or .json, written whole or not at all.

    A team's row gives one path per robot, named ``<name>/robot<i>``."""
    path = Path(path)
    flat_rows, flat_paths = [], []
    for r, p in zip(rows, paths):
        for i, rp in enumerate(r.get("_robot_paths", [])):
            status = r["robots"][i]["status"]
            flat_rows.append({"config": r["config"], "name": f"{r['name']}/robot{i}", "status": status})
            flat_paths.append(rp)
        if "_robot_paths" not in r:
            flat_rows.append(r)
            flat_paths.append(p)
    rows, paths = flat_rows, flat_paths
    if path.suffix.lower() == ".json":
        out = [
            {
                "config": r["config"],
                "name": r["name"],
                "status": r["status"],
                "length": finite_or_none(polyline_length(jnp.asarray(p), len(p))) if len(p) > 1 else 0.0,
                "path": np.asarray(p, float).tolist(),
            }
            for r, p in zip(rows, paths)
        ]
        atomic_write_bytes(path, (dumps(out, indent=1) + "\n").encode())
        return
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["config", "name", "point", "x", "y"])
    for r, p in zip(rows, paths):
        for i, (x, y) in enumerate(np.asarray(p, float).tolist()):
            w.writerow([r["config"], r["name"], i, repr(x), repr(y)])
    atomic_write_bytes(path, buf.getvalue().encode())


def _run_paper(args, problems):
    n_obs = max(int(np.shape(p.env.obstacles)[0]) for p in problems)
    rows, paths = [], []
    for path, prob in zip(args.configs, problems):
        if isinstance(prob, TeamProblem):
            row, robot_paths = _run_team(args, path, prob)
            rows.append(row)
            paths.append(robot_paths[0])
            if args.json:
                print(dumps({k: v for k, v in row.items() if not k.startswith("_")}), flush=True)
            continue
        opts = Options(method=args.method, aux=not args.no_aux, max_steps=prob.max_steps)
        env = pad_env(prob.env, n_obs)  # one compile for all the configs (padding changes no result)
        if args.plot or args.path or args.path_out:  # buffers sized to the run, not to max_steps
            try:
                res = plan_path(prob.start, prob.params, env, opts)
            except ValueError as err:
                raise UsageError(f"{path}: {err}") from None
        else:
            res = plan(prob.start, prob.params, env, opts)
        row = {**_row_head(args, path, prob.name, opts), **result_record(res)}
        if res.trajectory is not None:
            traj = np.asarray(res.trajectory[: int(res.steps) + 1])
            paths.append(traj)
            if args.path:
                row["path"] = traj.tolist()
                row["length"] = finite_or_none(polyline_length(jnp.asarray(traj), len(traj)))
                if prob.env.moving:  # the time of each point, in the unit of the discs' velocities and times
                    row["t"] = _times(len(traj), prob.env)
        rows.append(row)
        if args.json:
            print(dumps(row), flush=True)
    return rows, paths


def _row_head(args, path, name: str, opts: Options) -> dict:
    """The first keys of a paper-planner row: config, name, method, aux, precision."""
    return {
        "config": str(path),
        "name": name,
        "method": args.method,
        "aux": opts.aux and args.method == "iapf",
        "precision": args.precision,
    }


def _times(n: int, env) -> list[float]:
    dt = 1.0 if env.dt is None else float(env.dt)
    return [i * dt for i in range(n)]


def _run_team(args, path, prob: TeamProblem) -> tuple[dict, list[np.ndarray]]:
    """One team config: its JSON row (team status, steps, least robot-robot separation, per robot its
    status, steps, least clearance, final point, and with ``--path`` its path and times) and the robots'
    paths (each up to its own last step; ``_robot_paths`` in the row, for the figure and ``--path-out``)."""
    record = bool(args.plot or args.path or args.path_out)
    opts = Options(method=args.method, aux=not args.no_aux, max_steps=prob.max_steps)
    try:
        res = plan_team(prob.team, prob.params, prob.env, opts)
        if record:  # again, recording, with buffers sized to the run (the same run: it is deterministic)
            k = max(int(res.steps), 1)
            res = plan_team(prob.team, prob.params, prob.env, dataclasses.replace(opts, max_steps=k, record=True))
    except ValueError as err:
        raise UsageError(f"{path}: {err}") from None
    robots, robot_paths = [], []
    for i in range(prob.team.starts.shape[0]):
        rec = result_record(res.robots, i)
        if res.trajectory is not None:
            # by team step (a robot's own steps leave out its waits), up to its last move
            own = np.asarray(res.trajectory[: int(res.steps) + 1, i])
            moved = np.nonzero(np.any(own[1:] != own[:-1], axis=1))[0]
            own = own[: (int(moved[-1]) + 2 if len(moved) else 1)]
            robot_paths.append(own)
            if args.path:
                rec["path"] = own.tolist()
                rec["t"] = _times(len(own), prob.env)
                rec["length"] = finite_or_none(polyline_length(jnp.asarray(own), len(own)))
        robots.append(rec)
    clear = [r["min_clearance"] for r in robots if r["min_clearance"] is not None]
    row = {
        **_row_head(args, path, prob.name, opts),
        "status": Status(int(res.status)).label,
        "steps": int(res.steps),
        "robots_reached": sum(r["status"] == "reached" for r in robots),
        "min_separation": finite_or_none(res.min_separation),
        "min_clearance": min(clear) if clear else None,
        "robots": robots,
    }
    if robot_paths:
        row["_robot_paths"] = robot_paths
    return row, robot_paths or [np.asarray(prob.team.starts[:1])]


def plan_best(problems, precision: str, margin: float | None = None, guide: bool = True):
    """``plan_portfolio`` of the configs ``problems`` (each its own world, tol and start; the longest step
    limit of them), with the coarse guide's pass unless ``guide`` is False: (PortfolioResult, gains, mirror
    flags) -- what ``--planner best`` and ``iapf serve`` run."""
    dtype = dtype_of(precision)
    env = stack_envs([p.env for p in problems])
    starts = np.stack([np.asarray(p.start, dtype) for p in problems])
    tol = np.stack([np.asarray(p.params.tol, dtype) for p in problems])
    opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=max(p.max_steps for p in problems))
    gains, mirror = default_gains(dtype), default_mirror()
    settings = PortfolioOptions(margin=PORTFOLIO_MARGIN if margin is None else margin, guide=guide)
    return plan_portfolio(starts, env, gains, opts, settings, tol=tol, mirror=mirror), gains, mirror


def _run_best(args, problems):
    res, gains, mirror = plan_best(problems, args.precision, args.margin, args.guide)
    rows, paths = [], []
    for i, (path, prob) in enumerate(zip(args.configs, problems)):
        poly = res.path(i)
        row = {
            "config": str(path),
            "name": prob.name,
            "planner": "best",
            "method": "iapf_plus",
            "precision": args.precision,
            **res.record(i, prob.env.goal, gains, mirror),
        }
        if args.path:
            row["path"] = poly.tolist()
        rows.append(row)
        paths.append(poly if len(poly) else np.asarray(prob.start)[None])
        if args.json:
            print(dumps(row), flush=True)
    return rows, paths
