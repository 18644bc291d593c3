"""Table III of the paper, and the trapped baselines, reproduced in float64 and float32."""

import jax.numpy as jnp
import numpy as np
import pytest

from iapf_jax import Status, load_paper_problems, paper

# Where x stops increasing for the I-APF without v (docs/reading.md: 419, 878, 460, 397, 150, 175).
NO_V_STALL = {"e1": 419, "e2": 878, "e3": 460, "e4": 397, "e5": 150, "e6": 175}
# Where the T-APF oscillates in place (docs/reading.md: E1 near x = 3.84, E2 near 7.82).
TAPF_STALL_X = {"e1": 3.84, "e2": 7.82}


@pytest.fixture
def runs64(paper_runs64):
    return paper_runs64


@pytest.fixture
def runs32(paper_runs32):
    return paper_runs32


@pytest.fixture(params=["float64", "float32"])
def paper_runs(request):
    problems, runs = request.getfixturevalue(f"paper_runs{request.param[-2:]}")
    return request.param, problems, runs


def test_table3_exact(paper_runs):
    """Reached, steps equal, E_rg to 4 decimals, D_trav to 2, in both precisions."""
    _, problems, runs = paper_runs
    for prob, run in zip(problems, runs):
        steps, e_rg, d_trav = paper.PAPER_TABLE3[prob.name]
        res = run["I-APF"]
        assert int(res.status) == Status.REACHED, prob.name
        assert int(res.steps) == steps, prob.name
        assert round(float(res.e_rg), 4) == e_rg, prob.name
        assert round(float(res.d_trav), 2) == d_trav, prob.name
        assert float(res.e_rg) < float(prob.params.tol)


def test_means_match_abstract(paper_runs):
    _, problems, runs = paper_runs
    d = np.mean([float(r["I-APF"].d_trav) for r in runs])
    e = np.mean([float(r["I-APF"].e_rg) for r in runs])
    assert round(d, 2) == 11.93 and round(e, 4) == 0.0077


def test_tapf_and_no_v_trapped_everywhere(paper_runs):
    _, problems, runs = paper_runs
    for prob, run in zip(problems, runs):
        for label in ("T-APF", "I-APF (no v)"):
            res = run[label]
            assert int(res.status) == Status.TRAPPED, (prob.name, label)
            assert float(res.e_rg) > 1.0, (prob.name, label)  # stuck far from the goal


def test_no_v_stalls_where_the_reading_says(paper_runs):
    _, problems, runs = paper_runs
    for prob, run in zip(problems, runs):
        res = run["I-APF (no v)"]
        x = np.asarray(res.trajectory)[: int(res.steps) + 1, 0]
        assert int(np.argmax(x)) == NO_V_STALL[prob.name], prob.name


def test_tapf_oscillates_in_front_of_obstacle(paper_runs):
    _, problems, runs = paper_runs
    for prob, run in zip(problems, runs):
        if prob.name in TAPF_STALL_X:
            res = run["T-APF"]
            tail = np.asarray(res.trajectory)[int(res.steps) - 50 : int(res.steps) + 1]
            np.testing.assert_allclose(tail[:, 0], TAPF_STALL_X[prob.name], atol=0.011)
            np.testing.assert_allclose(tail[:, 1], 5.0, atol=1e-9)


def test_no_path_touches_an_obstacle(paper_runs):
    """Closest approach over all six is 0.25 (E2), as docs/reading.md says."""
    _, problems, runs = paper_runs
    clear = [float(r["I-APF"].min_clearance) for r in runs]
    assert min(clear) > 0.2
    assert round(min(clear), 2) == 0.25 and int(np.argmin(clear)) == 1


def test_float32_close_to_float64(runs32, runs64):
    """Measured: same status and steps in all 18 runs; I-APF finals within 5.6e-5 (E2 is
    the worst); trapped runs within 7.1e-3 (E6's T-APF oscillation, the worst)."""
    worst = {}
    for r32, r64 in zip(runs32[1], runs64[1]):
        for label in r64:
            a, b = r32[label], r64[label]
            assert int(a.status) == int(b.status) and int(a.steps) == int(b.steps)
            diff = float(np.max(np.abs(np.asarray(a.final, np.float64) - np.asarray(b.final))))
            worst[label] = max(worst.get(label, 0.0), diff)
    assert worst["I-APF"] < 1e-4
    assert worst["T-APF"] < 2e-2 and worst["I-APF (no v)"] < 2e-2


def test_eq22_as_printed_does_not_reproduce():
    """docs/reading.md R2: with the printed closed form E4-E6 take about 100 extra steps."""
    import jax

    from iapf_jax import Options, plan

    problems = load_paper_problems(dtype=jnp.float64)
    jplan = jax.jit(plan, static_argnames="options")
    for prob in problems[3:]:
        res = jplan(prob.start, prob.params, prob.env, Options(force="eq22"))
        extra = int(res.steps) - paper.PAPER_TABLE3[prob.name][0]
        assert int(res.status) == Status.REACHED and 50 < extra < 150, (prob.name, extra)
