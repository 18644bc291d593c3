"""``iapf suite generate|families``: seeded random worlds on disk (see :mod:`iapf_jax.io.suite`)."""

from __future__ import annotations

import sys

from ..io.motion_suite import write_motion_suite
from ..io.suite import write_suite
from ..motion_worlds import MOTION_FAMILIES, generate_motion
from ..shortest import DEFAULT_SIDES, MAX_SIDES, GeometryUnavailable, require_geometry
from ..worlds import FAMILIES, MAX_SEED, generate
from .common import UsageError, add_cache, check_output_path, parent
from .progress import add_progress, bar, wanted

# At most this many worlds per family in one call (the folder holds one file per world).
MAX_WORLDS = 10**6


def add_parser(sub) -> None:
    """Registers ``suite`` on the ``iapf`` subparsers ``sub``."""
    p = sub.add_parser("suite", help="generate seeded random worlds (a benchmark suite)")
    verbs = p.add_subparsers(dest="suite_command", required=True, parser_class=type(p))
    g = verbs.add_parser(
        "generate",
        help="write N worlds per family: one TOML config per world and an index table",
        parents=[parent(add_cache)],
    )
    g.add_argument(
        "--family",
        dest="families",
        action="append",
        required=True,
        metavar="NAME[,NAME...]",
        help=f"a family (repeatable, or comma-separated; 'all' for every static one): {', '.join(FAMILIES)}; "
        f"worlds that move ('moving' for every one; a suite of their own): {', '.join(MOTION_FAMILIES)}",
    )
    g.add_argument("--n", type=int, required=True, help="worlds per family")
    g.add_argument("--seed", type=int, required=True, help="seed (world i of a family is the same for any --n)")
    g.add_argument("--out", required=True, metavar="DIR", help="the suite folder to create (new or empty)")
    g.add_argument("--robot-radius", type=float, default=None, help="overrides each family's robot radius")
    g.add_argument(
        "--robots", type=int, default=None, help="robots per team world (4-32; default: each team family's own)"
    )
    g.add_argument(
        "--sides", type=int, default=DEFAULT_SIDES, help="polygon sides of the shortest-path bounds (%(default)s)"
    )
    g.add_argument("--no-shortest", action="store_true", help="skip the shortest paths (no geometry extra needed)")
    g.add_argument("--format", choices=["parquet", "csv"], default="parquet", help="index table format")
    add_progress(g)
    g.add_argument(
        "--quiet", dest="progress", action="store_false", default=None, help="no progress bar (as --no-progress)"
    )
    g.set_defaults(func=main_generate)
    f = verbs.add_parser("families", help="list the families", parents=[parent(add_cache)])
    f.set_defaults(func=main_families)


def parse_families(values: list[str]) -> list[str]:
    """The family names of ``--family`` values (comma lists, ``all``), in order, each once."""
    names: list[str] = []
    for v in values:
        for name in filter(None, (s.strip() for s in v.split(","))):
            if name in ("all", "moving"):
                names += [n for n in (FAMILIES if name == "all" else MOTION_FAMILIES) if n not in names]
            elif name not in FAMILIES and name not in MOTION_FAMILIES:
                known = ", ".join([*FAMILIES, "all", *MOTION_FAMILIES, "moving"])
                raise UsageError(f"--family {name}: unknown family (families: {known})")
            elif name not in names:
                names.append(name)
    if not names:
        raise UsageError("--family: no family named")
    moving = [n for n in names if n in MOTION_FAMILIES]
    if moving and len(moving) != len(names):
        static = next(n for n in names if n in FAMILIES)
        raise UsageError(f"--family: {static} (static) and {moving[0]} (moving) go in suites of their own")
    return names


def main_generate(args) -> int:
    families = parse_families(args.families)
    if not 1 <= args.n <= MAX_WORLDS:
        raise UsageError(f"--n {args.n}: must be in 1..{MAX_WORLDS:,}")
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed {args.seed}: must be >= 0 and <= {MAX_SEED} (2^63 - 1)")
    if args.robot_radius is not None and not (0 <= args.robot_radius < 5):
        raise UsageError(f"--robot-radius {args.robot_radius}: must be in [0, 5)")
    if not 8 <= args.sides <= MAX_SIDES:
        raise UsageError(f"--sides {args.sides}: must be >= 8 and <= {MAX_SIDES}")
    check_output_path(args.out, "--out", folder=True)
    if families[0] in MOTION_FAMILIES:
        return _generate_moving(args, families)
    if args.robots is not None:
        raise UsageError("--robots: goes with the team families (" + ", ".join(_teams()) + ")")
    if not args.no_shortest:
        try:
            require_geometry()
        except GeometryUnavailable as err:
            raise UsageError(f"{err} (or pass --no-shortest)") from None
    total = len(families) * args.n
    worlds = generate(families, args.n, args.seed, args.robot_radius)
    with bar(total, wanted(args), "world") as pb:

        def progress(done: int, seconds: float) -> None:
            pb.update(done - pb.n)

        try:
            index = write_suite(worlds, args.out, not args.no_shortest, args.sides, args.format, progress)
        except FileExistsError as err:
            raise UsageError(f"--out {err}") from None
    print(f"wrote {total:,} worlds ({', '.join(families)}) and {index}", file=sys.stderr)
    return 0


def _teams() -> list[str]:
    return [n for n, f in MOTION_FAMILIES.items() if f.team]


def _generate_moving(args, families: list[str]) -> int:
    """``suite generate`` of moving and team families (:mod:`iapf_jax.io.motion_suite`)."""
    if args.robot_radius is not None:
        raise UsageError("--robot-radius: the moving families draw their robots' radii")
    teams = [f for f in families if MOTION_FAMILIES[f].team]
    if args.robots is not None:
        if not teams:
            raise UsageError("--robots: goes with the team families (" + ", ".join(_teams()) + ")")
        if not 4 <= args.robots <= 32:
            raise UsageError(f"--robots {args.robots}: teams of 4-32 robots")
    total = len(families) * args.n
    worlds = generate_motion(families, args.n, args.seed, args.robots)
    with bar(total, wanted(args), "world") as pb:
        try:
            index = write_motion_suite(worlds, args.out, args.format, lambda done, _s: pb.update(done - pb.n))
        except FileExistsError as err:
            raise UsageError(f"--out {err}") from None
    print(f"wrote {total:,} worlds ({', '.join(families)}) and {index}", file=sys.stderr)
    return 0


def main_families(args) -> int:
    width = max(map(len, [*FAMILIES, *MOTION_FAMILIES]))
    for f in FAMILIES.values():
        robot = f" (robot radius {f.robot_radius})" if f.robot_radius else ""
        print(f"{f.name:<{width}}  {f.doc}{robot}")
    print("moving (a suite of their own; 'moving' names them all):")
    for m in MOTION_FAMILIES.values():
        team = f" (team, {m.robots} robots by default; --robots 4-32)" if m.team else " (one robot)"
        print(f"{m.name:<{width}}  {m.doc}{team}")
    return 0
