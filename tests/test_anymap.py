"""The any-map planner: I-APF+ (goal equilibrium, converging steps, escape), shortcuts, portfolio, --planner best."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import cli
from iapf_jax import potentials as pot
from iapf_jax.collision import path_clearance, polyline_length
from iapf_jax.io.config import config_dir
from iapf_jax.layout import broadcast_per_run
from iapf_jax.planner import force_terms
from iapf_jax.portfolio import PortfolioBatch, PortfolioOptions, Stages, plan_portfolio, score_gains
from iapf_jax.shortcut import DEFAULT_MARGIN, refine, shortcut
from iapf_jax.worlds import generate, generate_world

CFG = config_dir()


def _tol_off(p):
    return p.params._replace(tol=jnp.asarray(1e-12, jnp.float64))


@pytest.fixture(scope="module")
def problems():
    return ia.load_paper_problems(dtype=jnp.float64)


def test_the_goal_is_an_equilibrium_of_iapf_plus_only(problems):
    p = problems[5]  # E6: three obstacles around the goal
    fx, fy, v, fynew, _, _ = force_terms(p.env.goal, p.params, p.env, ia.Options(method="iapf_plus"))
    assert float(fx) == 0.0 and float(fynew) == 0.0
    fx, fy, v, fynew, _, _ = force_terms(p.env.goal, p.params, p.env, ia.Options(method="iapf"))
    assert abs(float(fx)) + abs(float(fynew)) > 1e-3  # the paper's field pushes the robot off its goal


def test_with_the_tolerance_stop_off_iapf_plus_converges_on_e1_to_e6(problems):
    opts = ia.Options(method="iapf_plus", max_steps=3000)
    for p in problems:
        r = ia.plan(p.start, _tol_off(p), p.env, opts)
        assert ia.Status(int(r.status)) == ia.Status.REACHED, p.name
        assert float(jnp.hypot(*(r.final - p.env.goal))) < 1e-9, p.name
    # the paper's reading circles the goal instead: never within 1e-9 of it
    paper = [ia.plan(p.start, _tol_off(p), p.env, ia.Options(max_steps=3000)) for p in problems]
    assert all(ia.Status(int(r.status)) != ia.Status.REACHED for r in paper)


def test_iapf_plus_converges_from_random_e6_starts(problems):
    p = problems[5]
    rng = np.random.default_rng(0)
    starts = jnp.asarray(np.stack([np.zeros(40), rng.uniform(0.5, 9.5, 40)], axis=1))
    res = ia.plan_batch(starts, _tol_off(p), p.env, ia.Options(method="iapf_plus", max_steps=3000))
    dist = np.hypot(*(np.asarray(res.final) - np.asarray(p.env.goal)).T)
    reached = np.asarray(res.status) == ia.Status.REACHED
    assert reached.all() and dist.max() < 1e-9
    paper = ia.plan_batch(starts, p.params, p.env, ia.Options(max_steps=5000))
    assert np.mean(np.asarray(paper.status) == ia.Status.REACHED) < 0.9  # the failure that motivated it


def test_iapf_plus_in_the_pool_is_plan_bit_for_bit(problems):
    p = problems[5]
    rng = np.random.default_rng(1)
    starts = jnp.asarray(np.stack([rng.uniform(0, 2, 24), rng.uniform(0.5, 9.5, 24)], axis=1))
    opts = ia.Options(method="iapf_plus", max_steps=5000)
    pool = ia.plan_batch(starts, p.params, p.env, opts)
    for i in range(0, 24, 5):
        one = ia.plan(starts[i], p.params, p.env, opts)
        for f in ("status", "steps", "e_rg", "d_trav", "final"):
            np.testing.assert_array_equal(np.asarray(getattr(pool, f))[i], np.asarray(getattr(one, f)), err_msg=f)


def test_a_trap_places_virtual_obstacles_before_it_stops(problems):
    # u_trap world 3 of seed 5: the paper's planner and I-APF+ without its escape are TRAPPED in the cup
    w = generate_world("u_trap", 5, 3)
    env, start, params = w.env(jnp.float64), jnp.asarray(w.start), problems[5].params
    no_escape = dataclasses.replace(pot.METHODS["iapf_plus"], name="iapf_plus_no_escape_test", escape=0)
    pot.METHODS.setdefault(no_escape.name, no_escape)
    opts = {m: ia.Options(method=m, max_steps=5000) for m in ("iapf", "iapf_plus", no_escape.name)}
    res = {m: ia.plan(start, params, env, o) for m, o in opts.items() if m != "iapf_plus"}
    res["iapf_plus"] = ia.plan_path(start, params, env, opts["iapf_plus"])
    assert ia.Status(int(res["iapf"].status)) == ia.Status.TRAPPED
    assert ia.Status(int(res[no_escape.name].status)) == ia.Status.TRAPPED
    assert ia.Status(int(res["iapf_plus"].status)) == ia.Status.REACHED
    assert int(res["iapf_plus"].steps) > int(res[no_escape.name].steps)  # it went on where the other stopped
    path = res["iapf_plus"].trajectory
    assert float(path_clearance(path, path.shape[0], env)) > 0  # virtual obstacles are no collisions, real ones stay


def _around_disc_path(n=400):
    # a polyline hugging a disc at (5, 0) of radius 1 from above, clear of it
    t = np.linspace(0, np.pi, n)
    arc = np.stack([5 - 1.3 * np.cos(t), 1.3 * np.sin(t)], axis=1)
    return np.concatenate([[[0.0, 0.0]], arc, [[10.0, 0.0]]])


def test_shortcut_is_collision_free_shorter_and_keeps_the_ends():
    env = ia.make_env([10.0, 0.0], [[5.0, 0.0, 1.0]], dtype=jnp.float64)
    path = jnp.asarray(_around_disc_path())
    sc = jax.jit(shortcut)(path, path.shape[0], env)
    pts = np.asarray(sc.points[: int(sc.n_points)])
    assert bool(sc.ok)
    assert pts[0].tolist() == [0.0, 0.0] and pts[-1].tolist() == [10.0, 0.0]
    assert float(path_clearance(sc.points, sc.n_points, env)) > DEFAULT_MARGIN * 0.999
    exact = 2 * np.sqrt(24) + (np.pi - 2 * np.arccos(0.2))  # the shortest path around the disc
    assert exact <= float(sc.length) <= exact * 1.01
    assert float(sc.length) == pytest.approx(float(polyline_length(sc.points, sc.n_points)), rel=1e-12)
    assert float(sc.length) < float(polyline_length(path, path.shape[0]))


def test_shortcut_and_clearance_keep_float32():
    env = ia.make_env([10.0, 0.0], [[5.0, 0.0, 1.0]], dtype=jnp.float32)
    path = jnp.asarray(_around_disc_path(), jnp.float32)
    sc = shortcut(path, path.shape[0], env)
    assert sc.points.dtype == sc.length.dtype == path_clearance(path, 3, env).dtype == jnp.float32
    assert bool(sc.ok) and float(path_clearance(sc.points, sc.n_points, env)) > 0


def test_shortcut_of_a_colliding_path_says_so_and_vmap_equals_one_by_one():
    env = ia.make_env([10.0, 0.0], [[5.0, 0.0, 1.0]], dtype=jnp.float64)
    straight = jnp.stack([jnp.linspace(0.0, 10.0, 50), jnp.zeros(50)], axis=1)  # through the disc
    assert not bool(shortcut(straight, 50, env).ok)
    paths = jnp.asarray(np.stack([_around_disc_path(300), _around_disc_path(300) * [1, -1]]))
    many = jax.vmap(shortcut, in_axes=(0, None, None))(paths, 302, env)
    for i in range(2):
        one = shortcut(paths[i], 302, env)
        np.testing.assert_array_equal(np.asarray(many.points[i]), np.asarray(one.points))
        assert float(many.length[i]) == float(one.length)


def test_portfolio_options_refuse_passes_size_and_top_out_of_range():
    for bad in (dict(passes=0), dict(size=1), dict(top=0)):
        with pytest.raises(ValueError, match="PortfolioOptions"):
            PortfolioOptions(**bad)


def test_more_passes_are_a_refinement_of_the_first():
    env = ia.make_env([10.0, 0.0], [[5.0, 0.0, 1.0]], dtype=jnp.float64)
    path = jnp.asarray(_around_disc_path(60))  # fewer points than a pass's: the first pass's corners are coarse
    whole = shortcut(path, path.shape[0], env, passes=3)
    one = shortcut(path, path.shape[0], env, passes=1)
    more = refine(one, env, passes=2)
    for a, b in zip(whole, more):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(whole.length) < float(one.length)  # the test needs passes that change something
    assert refine(one, env, passes=0).length == one.length


def _greedy_all_pairs(p, env, margin):
    """The greedy pass as first written: every pair's clearance, then the jumps (NumPy)."""
    from iapf_jax.collision import _clearances

    m = len(p)
    a, b = np.repeat(p, m, axis=0), np.tile(p, (m, 1))
    clear = np.asarray(_clearances(jnp.asarray(a), jnp.asarray(b), env)).min(axis=1).reshape(m, m)
    visible = (np.arange(m)[None, :] > np.arange(m)[:, None]) & (clear > margin)
    reach = np.where(visible, np.arange(m)[None, :], -1).max(axis=1)
    i, out, ok = 0, [0], True
    while i < m - 1 and len(out) < m:
        j = reach[i]
        ok &= j > i
        i = j if j > i else m - 1
        out.append(i)
    return out, ok


def _resample_reference(points, count, size):
    """NumPy resampling with a sort: every vertex (count <= size) and fill points evenly spread by arc length."""
    p = np.asarray(points)[:count]
    at = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))]) if count > 1 else np.zeros(1)
    if count > size:
        pos = at[np.round(np.linspace(0.0, 1.0, size) * (count - 1)).astype(int)]
    else:
        n_fill = size - count
        pos = np.sort(np.concatenate([at, at[-1] * np.arange(1, n_fill + 1) / (n_fill + 1)]))
    k = np.clip(np.searchsorted(at, pos, side="right") - 1, 0, max(count - 2, 0))
    seg = np.diff(at)[k] if count > 1 else np.zeros(size)
    t = np.where(seg > 0, (pos - at[k]) / np.where(seg > 0, seg, 1.0), 0.0)
    out = p[k] + np.clip(t, 0, 1)[:, None] * (p[np.minimum(k + 1, count - 1)] - p[k])
    out[-1] = p[count - 1]
    return out


def _resample_by_sort(points, count: int, size: int):
    """The merge of _resample written with a sort: (size,) arc positions of the resampled points."""
    n, dt = points.shape[0], points.dtype
    seg = jnp.sqrt(jnp.sum((points[1:] - points[:-1]) ** 2, axis=1))
    seg = jnp.where(np.arange(n - 1) < count - 1, seg, jnp.zeros((), dt))
    at = jnp.concatenate([jnp.zeros(1, dt), jnp.cumsum(seg)])
    i = np.arange(size)
    verts = jnp.where(i < count, jnp.concatenate([at, jnp.full(max(size - n, 0), jnp.inf, dt)])[i], jnp.inf)
    n_fill = size - min(count, size)
    fill = jnp.where(i < n_fill, at[-1] * jnp.asarray(i + 1, dt) / jnp.asarray(n_fill + 1, dt), jnp.inf)
    return jnp.sort(jnp.concatenate([verts, fill]))[:size]


def test_resample_merge_is_the_sorted_merge_with_ties():
    """Vertices on a line at whole arc positions, fill points landing on them, a repeated vertex: the merge
    by rank puts every point where a sort of both sequences does (positions compared bit for bit)."""
    from iapf_jax.shortcut import resample as _resample

    line = np.c_[np.array([0.0, 1.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0]), np.zeros(8)]  # a repeated vertex, a padded end
    ours = jax.jit(_resample, static_argnums=2)
    by_sort = jax.jit(_resample_by_sort, static_argnums=(1, 2))
    for count, size in [(6, 8), (5, 9), (6, 16), (1, 4), (2, 5), (8, 8)]:
        pts = jnp.asarray(line)
        got = np.asarray(ours(pts, jnp.int32(count), size))
        want = np.asarray(by_sort(pts, count, size))  # the x of each point is its arc position
        np.testing.assert_array_equal(got[:, 0], want, err_msg=f"count {count}, size {size}")
        assert np.all(got[:, 1] == 0.0)


@pytest.mark.parametrize("length", [1, 2, 5, 64, 128, 300])
def test_resample_keeps_every_vertex_and_spreads_the_rest(length):
    from iapf_jax.shortcut import resample as _resample

    rng = np.random.default_rng(length)
    pts = np.cumsum(rng.normal(size=(length, 2)), axis=0)
    ours = jax.jit(_resample, static_argnums=2)
    for count in sorted({1, min(2, length), min(3, length), length // 2 or 1, length}):
        for size in (16, 128):
            got = np.asarray(ours(jnp.asarray(pts), jnp.int32(count), size))
            want = _resample_reference(pts, count, size)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"count {count}, size {size}")
            if count <= size:  # every vertex kept exactly, in order
                assert all(any(np.array_equal(v, g) for g in got) for v in pts[:count])


def test_shortcut_greedy_tests_only_the_kept_vertices_and_equals_every_pair():
    from iapf_jax.shortcut import _greedy
    from iapf_jax.shortcut import resample as _resample

    for w in generate(["clutter_high", "wall_gap", "u_trap"], 2, 11):
        env = w.env(jnp.float64)
        r = ia.plan(
            jnp.asarray(w.start),
            ia.Params(xi=0.4, eta=2.0, r=4.0, m=6.0, n_aux=3.0),
            env,
            ia.Options(method="iapf_plus", max_steps=3000, record=True),
        )
        p = _resample(r.trajectory, r.steps + 1, 64)
        idx, k, ok = _greedy(p, env, DEFAULT_MARGIN)
        ref, ref_ok = _greedy_all_pairs(np.asarray(p), env, DEFAULT_MARGIN)
        assert [0] + np.asarray(idx)[1 : int(k)].tolist() == ref and bool(ok) == ref_ok
        assert len(ref) > 2  # the worlds need corners: a test of more than one jump


@pytest.fixture(scope="module")
def worlds():
    ws = generate(["clutter_mid", "goal_cluster", "points"], 3, 5)  # 9-16 obstacles: one bucket, one compile
    dt = jnp.float64
    return ws, jnp.asarray(np.stack([w.start for w in ws]), dt), ia.stack_envs([w.env(dt) for w in ws])


def test_portfolio_keeps_the_shortest_collision_free_path(worlds):
    ws, starts, env = worlds
    gains = ia.Params(
        xi=jnp.array([0.21, 0.4]), eta=2.0, r=4.0, m=jnp.array([6.0, 1.0]), n_aux=3.0, n_adapt=1.0, c=0.01, tol=0.01
    )
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in gains))
    tight = 1e-3  # a margin that lets the further passes slide corners (at 0.1 none shortened a winner here)
    res = plan_portfolio(starts, env, gains, settings=PortfolioOptions(top=2, margin=tight))
    every = score_gains(starts, env, gains, settings=PortfolioOptions(margin=tight))  # all passes
    first = score_gains(starts, env, gains, settings=PortfolioOptions(passes=1, margin=tight))
    assert every.shape == first.shape == (len(ws), 2)
    assert np.all(every <= first)
    reached = res.status == ia.Status.REACHED
    # the further passes shortened some winner (so they ran for it)
    assert np.any(res.length[reached] < first[reached, res.winner[reached]])
    for i, w in enumerate(ws):
        e = jax.tree.map(lambda x, i=i: x[i], env)
        if res.status[i] != ia.Status.REACHED:
            assert np.all(np.isinf(every[i]))
            continue
        # the shortest after the first pass wins, and only it gets the further passes
        assert res.winner[i] == int(np.argmin(first[i]))
        assert res.length[i] == pytest.approx(every[i, res.winner[i]], rel=1e-12)
        pts = res.points[i][: res.n_points[i]]
        assert pts[0].tolist() == w.start.tolist()
        assert np.hypot(*(pts[-1] - w.goal)) < 0.01
        assert float(path_clearance(jnp.asarray(pts), len(pts), e)) > 0
        assert res.length[i] <= res.d_trav[i]


def test_portfolio_split_over_two_devices_equals_one_device(worlds):
    import iapf_jax.portfolio as pf

    assert len(jax.devices()) == 2  # conftest: two host devices
    ws, starts, env = worlds
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in ia.Params(xi=jnp.array([0.21, 0.4]), m=6.0, c=0.05)))
    alone, split = PortfolioBatch(runs_per_device=10**9), PortfolioBatch(runs_per_device=1)
    assert alone.devices(2 * len(ws)) is None
    one = plan_portfolio(starts, env, gains, batch=alone)
    assert split.devices(2 * len(ws)) == tuple(jax.devices())
    two = plan_portfolio(starts, env, gains, batch=split)
    assert np.any(one.status == ia.Status.REACHED)
    for f in pf.PortfolioResult._fields:  # float64 without FMA: the same runs, bit for bit
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f), err_msg=f)


def test_portfolio_records_again_the_runs_whose_trace_did_not_fit(worlds):
    """A trace too small for the batch: the runs whose blocks were dropped are recorded again, and the
    result is the same, bit for bit (float64 without FMA: the same runs)."""
    import iapf_jax.portfolio as pf

    ws, starts, env = worlds
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in ia.Params(xi=jnp.array([0.21, 0.4]), m=6.0, c=0.05)))
    recorded = []
    real = Stages().record
    counting = Stages(record=lambda *a: recorded.append(a[0].shape[0]) or real(*a))
    traced = plan_portfolio(starts, env, gains, stages=counting)
    assert recorded == []  # every path from the trace
    small = PortfolioBatch(trace_blocks_per_run=1)  # room for about one block per run
    again = plan_portfolio(starts, env, gains, batch=small, stages=counting)
    assert sum(recorded) > 0
    assert np.any(traced.status == ia.Status.REACHED)
    for f in pf.PortfolioResult._fields:
        np.testing.assert_array_equal(getattr(traced, f), getattr(again, f), err_msg=f)


def test_portfolio_of_many_worlds_runs_in_pieces_with_the_same_result(worlds):
    import iapf_jax.portfolio as pf

    ws, starts, env = worlds
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in ia.Params(xi=jnp.array([0.21, 0.4]), m=6.0, c=0.05)))
    whole = plan_portfolio(starts, env, gains)
    assert [len(rows) for rows, _ in PortfolioBatch(max_worlds=4).split(env, len(ws))] == [4, 4, 1]
    pieces = plan_portfolio(starts, env, gains, batch=PortfolioBatch(max_worlds=4))  # 9 worlds: calls of 4, 4, 1
    for f in pf.PortfolioResult._fields:
        np.testing.assert_array_equal(getattr(whole, f), getattr(pieces, f), err_msg=f)


def test_a_mirrored_set_is_the_reflection_of_the_set_in_the_reflected_world():
    # coordinates on a 1/64 grid: the reflection y -> 2 y_start - y is exact, so the runs are the same runs
    w = generate_world("wall_gap", 5, 0)
    q = lambda a: np.round(np.asarray(a) * 64) / 64  # noqa: E731
    start, goal, obs = q(w.start), q(w.goal), q(w.obstacles)
    flip = lambda a: np.stack([a[..., 0], 2 * start[1] - a[..., 1]], -1)  # noqa: E731
    env = ia.make_env(goal, obs, dtype=jnp.float64)
    env_r = ia.make_env(flip(goal), np.concatenate([flip(obs[:, :2]), obs[:, 2:]], 1), dtype=jnp.float64)
    gains = ia.Params(*(jnp.asarray([x], jnp.float64) for x in (0.4, 2.0, 4.0, 1.0, 3.0, 1.0, 0.02, 0.01)))
    st = jnp.asarray(start)
    # margin 0: the margin's push-outs along disc normals are not reflections bit for bit
    exact = PortfolioOptions(margin=0.0)
    mirrored = plan_portfolio(st, env, gains, mirror=[True], settings=exact)
    plain = plan_portfolio(st, env_r, gains, mirror=[False], settings=exact)
    assert mirrored.status[0] == plain.status[0] == ia.Status.REACHED
    assert mirrored.n_points[0] == plain.n_points[0]
    np.testing.assert_array_equal(mirrored.points[0], flip(plain.points[0]))
    # the points are reflections bit for bit; off the 1/64 grid, 2 y_start - y rounds, so a length summed
    # from the reflected differences may differ from the plain one in the last bit
    np.testing.assert_allclose(mirrored.length[0], plain.length[0], rtol=1e-14)
    np.testing.assert_allclose(mirrored.d_trav[0], plain.d_trav[0], rtol=1e-14)
    with pytest.raises(ValueError, match="one flag per gain set"):
        plan_portfolio(st, env, gains, mirror=[True, False])


def test_recording_makes_one_step_call_more_than_the_steps():
    from iapf_jax.batch.record import RECORD_SEGMENT as _RECORD_SEGMENT
    from iapf_jax.batch.record import record_segments as _record_segments

    steps = np.array([0, 1, 30, 31, 32, 63, 64, 254, 255, 256, 511, 512, 700, 1023, 1024, 5000])
    for max_steps in (1024, 5000):
        s = np.minimum(steps, max_steps)
        n_seg = _record_segments(s, max_steps)
        assert np.all(n_seg * _RECORD_SEGMENT >= s + 1)  # a run that reaches the goal at max_steps included
        cap = -(-(max_steps + 1) // _RECORD_SEGMENT)
        assert np.all((((n_seg & (n_seg - 1)) == 0) | (n_seg == cap)) & (n_seg <= cap))
    assert 1024 % _RECORD_SEGMENT == 0  # then a run of 1,024 steps needs one segment more than 1,024 steps fill
    assert _record_segments(np.array([1024]), 1024).tolist() == [1024 // _RECORD_SEGMENT + 1]


def test_portfolio_buckets_worlds_by_obstacle_count():
    envs = [ia.make_env([10.0, 5.0], np.full((n, 3), [5.0, 5.0, 0.1]), dtype=jnp.float64) for n in (3, 20, 9, 40)]
    groups = PortfolioBatch().group(ia.stack_envs(envs), 4)
    assert [(rows.tolist(), n) for rows, n in groups] == [([0], 8), ([2], 16), ([1], 32), ([3], 40)]
    assert [(r.tolist(), n) for r, n in PortfolioBatch().group(envs[0], 4)] == [([0, 1, 2, 3], 3)]  # one shared world


def test_portfolio_of_one_start(problems):
    p = problems[0]
    res = plan_portfolio(p.start, p.env)
    assert res.status.shape == (1,) and res.status[0] == ia.Status.REACHED and res.winner[0] >= 0


def test_cli_best_writes_the_path_and_its_length(capsys):
    assert cli.main(["run", str(CFG / "e6.toml"), "--planner", "best", "--json", "--path"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    probs = [ia.load_config(CFG / "e6.toml", jnp.float64)]
    for row, p in zip(rows, probs):
        path = np.asarray(row["path"])
        assert row["status"] == "reached" and row["planner"] == "best"
        assert path[0].tolist() == np.asarray(p.start).tolist()
        assert np.hypot(*(path[-1] - np.asarray(p.env.goal))) < float(p.params.tol)
        # best plans in float32 by default: its length is the float32 sum of the same segments
        assert row["precision"] == "float32"
        assert row["length"] == pytest.approx(float(np.sum(np.hypot(*np.diff(path, axis=0).T))), rel=1e-6)
        assert row["length"] <= row["d_trav"]


def test_cli_paper_path_is_the_trajectory_and_configs_of_different_counts_agree(capsys):
    assert cli.main(["run", str(CFG / "e1.toml"), str(CFG / "e6.toml"), "--json", "--path"]) == 0
    both = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    for row, name in zip(both, ("e1", "e6")):
        assert cli.main(["run", str(CFG / f"{name}.toml"), "--json"]) == 0
        alone = json.loads(capsys.readouterr().out)
        # padded to the larger obstacle count, the run is the same run
        assert {k: row[k] for k in alone} == alone
        assert len(row["path"]) == row["steps"] + 1 and row["length"] == pytest.approx(row["d_trav"], rel=1e-12)


def test_cli_path_needs_json_and_best_picks_its_method(capsys):
    assert cli.main(["run", str(CFG / "e1.toml"), "--path"]) == 2
    assert "--path: needs --json" in capsys.readouterr().err
    assert cli.main(["run", str(CFG / "e1.toml"), "--planner", "best", "--method", "tapf"]) == 2
    assert "--planner best" in capsys.readouterr().err


def test_portfolio_keeps_a_short_own_path_whole(problems):
    # a short run: its own path fits in `size` points and is kept (no shortcut); its polyline ends at the goal
    p = problems[5]
    start = jnp.array([9.1, 5.6])
    res = plan_portfolio(start, p.env, settings=PortfolioOptions(shortcut=False))
    assert res.status[0] == ia.Status.REACHED
    pts = res.points[0][: res.n_points[0]]
    assert np.hypot(*(pts[-1] - np.asarray(p.env.goal))) < 0.01
    assert float(polyline_length(jnp.asarray(pts), len(pts))) == pytest.approx(res.length[0], rel=1e-9)


def test_portfolio_without_a_shortcut_falls_back_to_the_checked_own_path(worlds):
    """Where every shortcut fails, the answer is each run's own path, checked segment by segment only then:
    the same as no shortcut at all (which checks every path)."""
    import iapf_jax.portfolio as pf

    real = Stages()
    ws, starts, env = worlds
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in ia.Params(xi=jnp.array([0.21, 0.4]), m=6.0, c=0.2)))
    checks = []
    counting = real._replace(check=lambda *a, **k: checks.append(a[-1]) or real.check(*a, **k))
    plan_portfolio(starts, env, gains, stages=counting)
    assert checks and not any(checks)  # shortcuts worked: no path checked segment by segment

    def failed(paths, env, settings, devs):
        pts, n, length, ok = real.shortcut(paths, env, settings, devs)
        return pts, n, length, jnp.zeros_like(ok)

    checks.clear()
    fallback = plan_portfolio(starts, env, gains, stages=counting._replace(shortcut=failed))
    assert any(checks)
    own = plan_portfolio(starts, env, gains, settings=PortfolioOptions(shortcut=False))
    assert np.any(own.status == ia.Status.REACHED)
    for f in pf.PortfolioResult._fields:
        np.testing.assert_array_equal(getattr(fallback, f), getattr(own, f), err_msg=f)
    # the own paths are kept only as checked: every check refusing, no world has a path

    def refusing(traj, steps, world, size, check, margin=0.0):
        pts, clear = real.check(traj, steps, world, size, check, margin=margin)
        return pts, clear & (not check)

    refused = plan_portfolio(starts, env, gains, stages=real._replace(shortcut=failed, check=refusing))
    assert not np.any(refused.status == ia.Status.REACHED) and np.all(np.isinf(refused.length))
    assert np.all(refused.status[refused.reached.any(axis=1)] == ia.Status.COLLIDED)
    assert np.all(refused.n_points == 0) and not np.any(refused.points)
    # every own path refused (as if each clipped a disc between two steps), the shortcuts working: a world
    # whose answer was a shortcut keeps it, bit for bit (a shortcut does not rest on its run's own path)
    normal = plan_portfolio(starts, env, gains)
    rescued = plan_portfolio(starts, env, gains, stages=real._replace(check=refusing))
    size = PortfolioOptions().size
    was_shortcut = (normal.status == ia.Status.REACHED) & (normal.n_points < size)  # an own path keeps `size`
    assert was_shortcut.any() and np.all(rescued.status[was_shortcut] == ia.Status.REACHED)
    for f in pf.PortfolioResult._fields:
        np.testing.assert_array_equal(getattr(rescued, f)[was_shortcut], getattr(normal, f)[was_shortcut], err_msg=f)


def test_shortcuts_leave_out_only_obstacles_that_cannot_touch_them(worlds):
    """The shortcut of each path sees only the discs near its bounding box: the same result, bit for bit, as
    with every obstacle of its world (float64), in fewer obstacle slots."""
    import iapf_jax.portfolio as pf

    ws, starts, env = worlds
    gains = ia.Params(*(jnp.asarray(x, jnp.float64) for x in ia.Params(xi=jnp.array([0.21, 0.4]), m=6.0, c=0.05)))
    counts = []
    real = Stages()

    def spy(paths, env, margin):
        near, n = real.near(paths, env, margin)
        counts.append((n, np.asarray(env.obstacle_mask).sum(axis=1)))
        return near, n

    slots = []

    def counted(paths, env, *a):
        slots.append(env.obstacles.shape[1])
        return real.shortcut(paths, env, *a)

    spying = real._replace(near=spy, shortcut=counted)
    chunked = pf.PortfolioBatch(few=0)  # the layout of large batches (a small call uses every slot)
    pruned = plan_portfolio(starts, env, gains, stages=spying, batch=chunked)
    n_near, n_real = (np.concatenate(x) for x in zip(*counts))
    assert np.all(n_near <= n_real) and n_near.sum() < n_real.sum()
    assert min(slots) < env.obstacles.shape[1]  # some chunks compiled for fewer obstacle slots

    def every(paths, env, margin):  # each path's whole world as it is: every obstacle, in its order
        per = broadcast_per_run(env, paths.shape[0])
        return per, np.full(paths.shape[0], per.obstacles.shape[1])

    whole = plan_portfolio(starts, env, gains, stages=real._replace(near=every), batch=chunked)
    assert np.any(whole.status == ia.Status.REACHED)
    for f in pf.PortfolioResult._fields:
        np.testing.assert_array_equal(getattr(pruned, f), getattr(whole, f), err_msg=f)
