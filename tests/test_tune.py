"""Gradient-based tuning (``iapf_jax.tuning``) and the ``iapf tune`` command."""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from iapf_jax import Options, Status, load_config, plan
from iapf_jax.cli import main
from iapf_jax.tuning import tune

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
E1 = str(CONFIGS / "e1.toml")


@pytest.fixture(scope="module")
def e1():
    return load_config(E1)


@pytest.fixture(scope="module")
def tuned(e1):
    # E1 (one obstacle) keeps the compiles small; a 3 x 3 grid and a few Adam steps.
    return tune(
        e1.start,
        e1.params,
        e1.env,
        ("xi", "m"),
        clearance=0.25,
        max_steps=e1.max_steps,
        grid_points=3,
        n_seeds=2,
        iters=4,
    )


def test_tune_after_is_the_exact_planner_and_no_worse(e1, tuned):
    assert tuned.feasible
    assert tuned.grid_size == 3 * 3 + 1 and tuned.candidates == 2 + 2 * 4
    assert tuned.objective.shape == (4, 2) and np.all(np.isfinite(tuned.objective))
    after = jax.jit(plan, static_argnames="options")(
        e1.start, tuned.after_params, e1.env, Options(max_steps=e1.max_steps)
    )
    assert int(after.status) == Status.REACHED
    assert int(after.steps) == int(tuned.after.steps[0])
    np.testing.assert_allclose(after.d_trav, tuned.after.d_trav[0], rtol=1e-12)
    assert float(after.min_clearance) >= 0.25
    # the paper's gains are a grid point, so tuning never returns a longer feasible path
    assert int(tuned.before.status[0]) == Status.REACHED and int(tuned.before.steps[0]) == 1072
    assert float(tuned.after.d_trav[0]) <= float(tuned.before.d_trav[0])
    # untuned gains are left alone
    for k in ("eta", "r", "n_aux", "n_adapt", "c", "tol"):
        assert float(getattr(tuned.after_params, k)) == float(getattr(e1.params, k))


def test_tune_rejects_unknown_gains(e1):
    with pytest.raises(ValueError, match="gains"):
        tune(e1.start, e1.params, e1.env, ("xi", "c"))


def test_cli_tune_json(capsys):
    rc = main(["tune", E1, "--params", "xi", "--grid", "3", "--seeds", "1", "--iters", "2", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for side in ("before", "after"):
        assert set(out[side]) >= {"status", "d_trav", "min_clearance", "gains"}
        assert set(out[side]["gains"]) == {"xi", "eta", "r", "m", "n_aux", "n_adapt"}
    assert out["before"]["status"] == "reached" and out["before"]["d_trav"] == pytest.approx(10.72)
    assert out["before"]["gains"]["xi"] == pytest.approx(0.15)
    assert out["after"]["status"] == "reached" and out["after"]["min_clearance"] >= 0.25
    assert out["after"]["d_trav"] <= out["before"]["d_trav"]
    # only xi may change
    for k in ("eta", "r", "m", "n_aux", "n_adapt"):
        assert out["after"]["gains"][k] == out["before"]["gains"][k]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--params", "xi,bogus"], "--params"),
        (["--params", "xi,xi"], "twice"),
        (["--params", "xi", "--clearance", "-1"], "--clearance"),
        (["--params", "xi", "--start", "1;2"], "--start"),
        (["--params", "xi", "--iters", "0"], "--iters"),
    ],
)
def test_cli_tune_bad_input_is_one_line_exit_2(argv, message, capsys):
    assert main(["tune", E1, *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_cli_tune_missing_config_exit_2(tmp_path, capsys):
    assert main(["tune", str(tmp_path / "none.toml"), "--params", "xi"]) == 2
    assert "no such file" in capsys.readouterr().err
