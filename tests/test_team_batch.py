"""Batches of teams: a team to a lane of the one-robot lane pool; every team's result is plan_team's, bit
for bit, on one device and sharded over two; sweeps and `iapf sweep` of team configs."""

import jax
import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest

from iapf_jax import Options, Params, Status, cli, make_env, plan_batch
from iapf_jax import sweep as sw
from iapf_jax.batch import plan_team_batch
from iapf_jax.io.config import config_dir, load_team_or_config
from iapf_jax.layout import stack_envs
from iapf_jax.team import Team, TeamProblem, make_team, plan_team

F64 = jnp.float64
OPTS = Options(method="iapf_plus", max_steps=300, trap_window=25)
P = Params(c=0.1, tol=0.05)


def _swap(n=4, off=0.1, radius=4.0, r=0.2):
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + off
    starts = np.stack([5 + radius * np.cos(ang), 5 + radius * np.sin(ang)], axis=1)
    return make_team(starts, 10.0 - starts, r, dtype=F64)


def _stack(teams):
    return Team(*(jnp.stack(x) for x in zip(*teams)))


def _same(ref, batch, b):
    for a, c in zip(jax.tree.leaves(ref), jax.tree.leaves(jax.tree.map(lambda x: x[b], batch))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))


@pytest.mark.parametrize("devices", ["one", "every"])
def test_the_team_pool_gives_each_team_what_plan_team_gives_it(devices):
    """Per-team places and gains, 9 teams on 4 lanes (refills), one disc: pool == vmap == plan_team."""
    teams = [_swap(off=0.1 + 0.07 * i) for i in range(9)]
    etas = np.linspace(0.3, 2.0, 9)
    env = make_env([0.0, 0.0], [[5.0, 5.0]], [0.4], dtype=F64)
    devs = tuple(jax.devices()[:1]) if devices == "one" else tuple(jax.devices())
    pool = plan_batch(_stack(teams), P._replace(eta=jnp.asarray(etas)), env, OPTS, lanes=4, segment=16, devices=devs)
    vm = plan_team_batch(_stack(teams), P._replace(eta=jnp.asarray(etas)), env, OPTS, engine="vmap")
    statuses = set()
    for b, (t, e) in enumerate(zip(teams, etas)):
        ref = plan_team(t, P._replace(eta=e), env, OPTS)
        _same(ref, pool, b)
        _same(ref, vm, b)
        statuses.add(int(ref.status))
    assert int(jnp.sum(pool.steps)) > 9 * 16  # runs longer than a segment: the pool refilled lanes
    assert Status.REACHED in statuses


def test_a_shared_team_over_worlds_that_move_differently():
    """One team in three worlds (a disc crossing at three speeds; stack_envs), padding rows never run."""
    team = make_team([[1.0, 5.0], [9.0, 5.5]], [[9.0, 5.0], [1.0, 5.5]], 0.2, dtype=F64)
    envs = [
        make_env([0.0, 0.0], [[5.0, 1.0], [3.0, 8.0]], [0.4, 0.3], velocity=[[0.0, v], [0.0, 0.0]], dt=1.0, dtype=F64)
        for v in (0.02, 0.05, 0.08)
    ]
    world = stack_envs(envs + envs[-1:])
    res = plan_team_batch(team, P, world, OPTS, valid=3, lanes=2, segment=8)
    for b, e in enumerate(envs):
        _same(plan_team(team, P, e, OPTS), res, b)
    assert int(res.status[3]) == Status.RUNNING and int(res.steps[3]) == 0  # padding: not run


def test_team_batches_refuse_what_they_cannot_run():
    team = _swap()
    env = make_env([0.0, 0.0], np.zeros((0, 2)), dtype=F64)
    with pytest.raises(ValueError, match="nothing is batched"):
        plan_batch(team, P, env, OPTS)
    with pytest.raises(ValueError, match="disagree on the batch size"):
        plan_batch(_stack([team, team]), P._replace(eta=jnp.ones(3)), env, OPTS)
    with pytest.raises(ValueError, match="velocity-aware"):
        plan_batch(_stack([team, team]), P, env, Options(method="iapf_dynamic"))
    with pytest.raises(ValueError, match="valid must be in"):
        plan_batch(_stack([team, team]), P, env, OPTS, valid=3)


def test_a_team_sweep_is_one_team_run_per_row():
    prob = load_team_or_config(config_dir("dynamic") / "swap4.toml", F64)
    assert isinstance(prob, TeamProblem)
    spec = sw.SweepSpec(axes=(sw.parse_set("eta=0.5,2.0"), sw.parse_set("xi=0.5,1.0,1.5")))
    opts = Options(method="iapf_plus", max_steps=prob.max_steps)
    cols = sw.run_sweep(prob, spec, options=opts, chunk=4, dtype=np.float64)
    assert len(cols["run"]) == 6 and set(sw.METRICS + sw.TEAM_METRICS) <= set(cols)
    for i in range(6):
        params = prob.params._replace(eta=cols["eta"][i], xi=cols["xi"][i])
        ref = plan_team(prob.team, params, prob.env, opts)
        assert cols["status"][i] == Status.labels()[int(ref.status)]
        assert cols["steps"][i] == int(ref.steps)
        assert cols["robots_reached"][i] == int(np.sum(np.asarray(ref.robots.status) == Status.REACHED))
        assert cols["min_separation"][i] == float(ref.min_separation)
        assert cols["d_trav"][i] == pytest.approx(float(np.sum(np.asarray(ref.robots.d_trav))), rel=1e-12)
    one = load_team_or_config(config_dir("paper") / "e1.toml", F64)
    with pytest.raises(sw.SweepError, match="all teams or all one robot"):
        sw.run_sweep([prob, one], spec, options=opts)
    with pytest.raises(sw.SweepError, match="gains only"):
        sw.run_sweep(prob, sw.SweepSpec(axes=(sw.parse_set("start_x=1,2"),)), options=opts)


def test_iapf_sweep_of_a_team_config(tmp_path, capsys):
    cfg = str(config_dir("dynamic") / "swap4.toml")
    out = tmp_path / "t.parquet"
    args = ["sweep", cfg, "--set", "eta=0.5,2.0", "--method", "iapf_plus", "--out", str(out), "--no-progress"]
    assert cli.main(args) == 0
    table = pq.read_table(out).to_pydict()
    assert len(table["run"]) == 2 and "robots_reached" in table and "min_separation" in table
    assert "runs: 2" in capsys.readouterr().out
    for bad in (
        ["sweep", cfg, "--set", "start_x=1,2", "--out", str(tmp_path / "a.parquet")],
        ["sweep", cfg, "--method", "tapf", "--set", "eta=1,2", "--out", str(tmp_path / "b.parquet")],
        ["sweep", cfg, str(config_dir("paper") / "e1.toml"), "--set", "eta=1,2", "--out", str(tmp_path / "c.parquet")],
    ):
        assert cli.main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("iapf: error:")
        assert not any(tmp_path.glob("[abc].parquet*"))
