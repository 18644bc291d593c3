"""Config loading: the paper configs load; every bad input is one line naming the file and key."""

import math
import re
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import cli, paper
from iapf_jax.io.config import config_dir

GOOD = """
[env]
start = [0.0, 5.0]
goal = [10.0, 5.0]
obstacles = [[5.0, 5.0], [7.0, 3.0, 0.5]]
robot_radius = 0.1

[params]
xi = 0.15
eta = 2.0
r = 4.0
m = 0.1
n_aux = 3.0
c = 0.01
tol = 0.01
max_steps = 5000
"""


def _write(tmp_path, text, name="cfg.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_good_config_and_defaults(tmp_path):
    prob = ia.load_config(_write(tmp_path, GOOD), jnp.float64)
    assert prob.name == "cfg" and prob.max_steps == 5000
    assert float(prob.params.n_adapt) == 1.0  # optional key, default 1
    np.testing.assert_array_equal(prob.env.obstacle_radius, [0.0, 0.5])
    assert float(prob.env.robot_radius) == 0.1 and prob.env.obstacles.dtype == jnp.float64


def test_dump_config_round_trips(tmp_path):
    prob = ia.load_config(_write(tmp_path, GOOD), jnp.float64)
    again = ia.load_config(_write(tmp_path, ia.io.config.dump_config(prob), "cfg.toml"), jnp.float64)
    for a, b in zip([prob.start, *prob.params, *prob.env], [again.start, *again.params, *again.env]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", list(paper.PAPER_TABLE3))
def test_paper_configs(name):
    prob = ia.load_config(config_dir() / f"{name}.toml", jnp.float64)
    assert float(prob.params.r) == 4.0 and float(prob.params.n_adapt) == 1.0 and float(prob.params.eta) == 2.0
    np.testing.assert_array_equal(prob.start, [0.0, 5.0])
    np.testing.assert_array_equal(prob.env.goal, [10.0, 5.0])


BAD = [
    # (edit of GOOD, words the message must contain)
    (lambda t: "[env\nstart = 1", "malformed TOML"),
    (lambda t: t.replace("xi = 0.15", "xi = 0.15\nzeta = 1.0"), "params.zeta: unknown key"),
    (lambda t: t + "\n[extra]\na = 1\n", "cfg.toml: extra: unknown key"),
    (lambda t: t.replace("eta = 2.0\n", ""), "params.eta: missing key"),
    (lambda t: t.replace("goal = [10.0, 5.0]\n", ""), "env.goal: missing key"),
    (lambda t: t.replace("xi = 0.15", 'xi = "big"'), "params.xi: expected a number"),
    (lambda t: t.replace("xi = 0.15", "xi = true"), "params.xi: expected a number"),
    (lambda t: t.replace("start = [0.0, 5.0]", "start = [0.0, 5.0, 1.0]"), "env.start: expected a list of 2"),
    (
        lambda t: t.replace("obstacles = [[5.0, 5.0], [7.0, 3.0, 0.5]]", "obstacles = [[5.0]]"),
        "env.obstacles[0]: expected a list of 2 or 3",
    ),
    (
        lambda t: t.replace("obstacles = [[5.0, 5.0], [7.0, 3.0, 0.5]]", "obstacles = 5"),
        "env.obstacles: expected a list",
    ),
    (lambda t: t.replace("m = 0.1", "m = nan"), "params.m: must be finite"),
    (lambda t: t.replace("goal = [10.0, 5.0]", "goal = [inf, 5.0]"), "env.goal[0]: must be finite"),
    (lambda t: t.replace("c = 0.01", "c = 0.0"), "params.c: must be > 0"),
    (lambda t: t.replace("tol = 0.01", "tol = -0.01"), "params.tol: must be > 0"),
    (lambda t: t.replace("max_steps = 5000", "max_steps = 0"), "params.max_steps: must be in 1.."),
    (lambda t: t.replace("max_steps = 5000", "max_steps = 50.5"), "params.max_steps: expected an integer"),
    (lambda t: t.replace("eta = 2.0", "eta = -2.0"), "params.eta: must be >= 0"),
    (lambda t: t.replace("n_aux = 3.0", "n_aux = -1"), "params.n_aux: must be >= 0"),
    (lambda t: t.replace("r = 4.0", "r = 0"), "params.r: must be > 0"),
    (lambda t: t.replace("robot_radius = 0.1", "robot_radius = -0.1"), "env.robot_radius: must be >= 0"),
    (lambda t: t.replace("[7.0, 3.0, 0.5]", "[7.0, 3.0, -0.5]"), "env.obstacles[1]: radius must be >= 0"),
    (lambda t: t.replace("goal = [10.0, 5.0]", "goal = [0.0, 5.0]"), "env.start: equals env.goal"),
    (lambda t: t.replace("start = [0.0, 5.0]", "start = [7.2, 3.3]"), "env.start: [7.2, 3.3] is inside obstacle 1"),
    (lambda t: t.replace("start = [0.0, 5.0]", "start = [5.05, 5.0]"), "is inside obstacle 0"),  # robot radius
]


@pytest.mark.parametrize("edit,words", BAD)
def test_bad_config_is_one_clear_line(tmp_path, capsys, edit, words):
    path = _write(tmp_path, edit(GOOD))
    with pytest.raises(ia.ConfigError) as err:
        ia.load_config(path)
    assert str(path) in str(err.value) and words in str(err.value)
    # and through the CLI: exit status 2, one line on stderr, nothing on stdout
    assert cli.main(["run", str(path)]) == 2
    out, errtext = capsys.readouterr()
    assert out == "" and errtext.count("\n") == 1 and words in errtext and "Traceback" not in errtext


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "nope.toml"
    assert cli.main(["run", str(path), "--json"]) == 2
    assert capsys.readouterr().err == f"iapf: error: {path}: no such file\n"


def test_not_utf8(tmp_path, capsys):
    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfe\x00")
    assert cli.main(["run", str(path)]) == 2
    assert "malformed TOML" in capsys.readouterr().err


def test_non_finite_values_are_refused_naming_the_key():
    good = tomllib.loads(GOOD)
    assert ia.io.config.problem_from_dict(good, "x.toml").name == "x"  # the base config is valid: only the edit fails
    for table, key, value, where in (
        ("env", "goal", [math.inf, 1.0], "env.goal[0]"),
        ("env", "start", [0.0, math.nan], "env.start[1]"),
        ("params", "xi", math.inf, "params.xi"),
        ("params", "c", -math.inf, "params.c"),
    ):
        bad = {t: dict(v) for t, v in good.items()}
        bad[table][key] = value
        with pytest.raises(ia.ConfigError, match=re.escape(f"x.toml: {where}: must be finite")):
            ia.io.config.problem_from_dict(bad, "x.toml")
