"""Seeded moving and team worlds: bit-identical draws, the guarantees at every step time, the bounds."""

import jax.numpy as jnp
import numpy as np
import pytest

from iapf_jax.motion_worlds import (
    DT,
    HORIZON,
    MOTION_FAMILIES,
    SPEED,
    generate_motion,
    generate_motion_world,
)
from iapf_jax.potentials import positions_at
from iapf_jax.team import TeamProblem
from iapf_jax.types import Params, Problem
from iapf_jax.worlds import CLEARANCE

F64 = jnp.float64


@pytest.mark.parametrize("family", list(MOTION_FAMILIES))
def test_a_world_is_the_same_whatever_is_drawn_beside_it(family):
    alone = generate_motion_world(family, 7, 3)
    batch = generate_motion([family], 5, 7)
    w = batch[3]
    assert w.name == alone.name
    for field in ("starts", "goals", "radii", "obstacles", "velocity", "times", "waypoints"):
        a, b = getattr(w, field), getattr(alone, field)
        assert (a is None and b is None) or np.array_equal(a, b)
    assert not np.array_equal(batch[0].starts, batch[1].starts)  # other indices, other worlds


@pytest.mark.parametrize("family", list(MOTION_FAMILIES))
def test_the_guarantees_hold_at_every_step_time(family):
    """Checked with the planner's own disc motion (``potentials.positions_at``), not the generator's."""
    for w in generate_motion([family], 4, 2026, 16 if MOTION_FAMILIES[family].team else None):
        env = w.env(F64)
        t = np.arange(0, HORIZON + 1, 5) * DT
        places = np.stack([np.asarray(positions_at(env, F64(x))) for x in t])  # (T, N, 2)
        rad = w.obstacles[:, 2]
        if len(rad):
            start_gap = np.linalg.norm(places[0][None] - w.starts[:, None], axis=-1) - rad - w.radii[:, None]
            assert start_gap.min() >= CLEARANCE - 1e-12
            goal_gap = np.linalg.norm(places[:, None] - w.goals[None, :, None], axis=-1) - rad - w.radii[:, None]
            late = t[:, None] >= np.floor(w.time_lower)[None]  # (T, R): from each robot's earliest arrival on
            assert np.all(goal_gap.min(axis=-1)[late] >= CLEARANCE - 1e-12)
        for pts in (w.starts, w.goals):
            gap = np.linalg.norm(pts[:, None] - pts[None], axis=-1) - w.radii[:, None] - w.radii[None]
            np.fill_diagonal(gap, np.inf)
            assert gap.min() >= 0.1 - 1e-12
        np.testing.assert_allclose(w.straight, np.linalg.norm(w.goals - w.starts, axis=1))
        np.testing.assert_allclose(w.time_lower, w.straight / SPEED)


def test_team_sizes_and_problems():
    for n in (4, 9, 32):
        for family in ("swap_circle", "corridor_pass", "team_clutter"):
            w = generate_motion_world(family, 2026, 0, n)
            assert w.starts.shape == w.goals.shape == (n, 2) and w.radii.shape == (n,)
            prob = w.problem(Params(c=0.1, tol=0.05), 500, F64)
            assert isinstance(prob, TeamProblem) and prob.team.starts.shape == (n, 2)
    one = generate_motion_world("crossing", 2026, 0).problem(Params(c=0.1, tol=0.05), 500, F64)
    assert isinstance(one, Problem) and one.env.moving and float(one.env.dt) == DT
    for bad in (
        lambda: generate_motion_world("swap_circle", 1, 0, 3),
        lambda: generate_motion_world("swap_circle", 1, 0, 33),
        lambda: generate_motion_world("crossing", 1, 0, 4),
        lambda: generate_motion_world("nope", 1, 0),
        lambda: generate_motion_world("gate", -1, 0),
    ):
        with pytest.raises(ValueError):
            bad()


def test_stacked_moving_worlds_of_a_family():
    from iapf_jax.layout import pad_env, stack_envs

    ws = generate_motion(["gate"], 3, 11)
    n = max(len(w.obstacles) for w in ws)
    env = stack_envs([pad_env(w.env(F64), n) for w in ws])
    assert env.obstacles.shape == (3, n, 2) and env.waypoints.shape[:2] == (3, n)


def test_suite_generate_writes_configs_that_are_the_worlds(tmp_path, capsys):
    from iapf_jax import cli
    from iapf_jax.io.motion_suite import read_motion_suite

    out = tmp_path / "moving"
    assert cli.main(["suite", "generate", "--family", "moving", "--n", "2", "--seed", "9", "--robots", "6",
                     "--out", str(out), "--no-progress"]) == 0  # fmt: skip
    problems, index = read_motion_suite(out, F64)
    worlds = generate_motion(list(MOTION_FAMILIES), 2, 9, 6)
    assert list(index["name"]) == [w.name for w in worlds] and len(problems) == 12
    for w, prob, straight, lower in zip(worlds, problems, index["straight"], index["time_lower"]):
        assert isinstance(prob, TeamProblem) == w.team
        np.testing.assert_array_equal(straight, w.straight)
        assert lower == w.time_lower.max()
        if w.team:
            for got, want in zip(prob.team, (w.starts, w.goals, w.radii)):
                np.testing.assert_array_equal(np.asarray(got), want)
        else:
            np.testing.assert_array_equal(np.asarray(prob.start), w.starts[0])
        for t in (0.0, 37.5, 400.0):  # the discs are where the generator put them (the config lists static first)
            got = np.asarray(positions_at(prob.env, F64(t)))
            want = np.asarray(positions_at(w.env(F64), F64(t)))
            np.testing.assert_allclose(np.sort(got, axis=0), np.sort(want, axis=0), rtol=0, atol=1e-12)
    assert cli.main(["run", str(out / index["file"][0]), "--method", "iapf_dynamic", "--json"]) == 0
    assert '"status"' in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, says",
    [
        (["--family", "crossing,u_trap"], "suites of their own"),
        (["--family", "u_trap", "--robots", "8"], "--robots"),
        (["--family", "swap_circle", "--robots", "3"], "4-32"),
        (["--family", "crossing", "--robots", "8"], "--robots"),
        (["--family", "gate", "--robot-radius", "0.3"], "--robot-radius"),
        (["--family", "nope"], "unknown family"),
    ],
)
def test_suite_generate_refuses_bad_moving_requests(tmp_path, capsys, args, says):
    from iapf_jax import cli

    out = tmp_path / "s"
    assert cli.main(["suite", "generate", *args, "--n", "1", "--seed", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and not out.exists()


def test_moving_discs_keep_their_stated_speeds():
    """crossing <= 0.61 (0.6 across, 0.1 along), oncoming <= 0.5, gate <= 1 times the robot's speed."""
    t = np.arange(0, HORIZON + 1) * DT
    for family, most in (("crossing", 0.61), ("oncoming", 0.5), ("gate", 1.0)):
        for w in generate_motion([family], 20, 2026):
            env = w.env(F64)
            places = np.stack([np.asarray(positions_at(env, F64(x))) for x in t[::10]])
            speed = np.linalg.norm(np.diff(places, axis=0), axis=-1) / (10 * DT)
            assert speed.max() <= most * SPEED * (1 + 1e-9), (w.name, speed.max())
