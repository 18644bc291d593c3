"""A first own map (issue 27): the clearance margin, paths out, configs without gains, defaults that reach
the goal, one-call set-up."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax.cli import main
from iapf_jax.collision import host_clearance, path_clearance
from iapf_jax.portfolio import PORTFOLIO_MARGIN, PortfolioOptions, plan_portfolio

CUP = """[env]
start = [0.0, 5.0]
goal = [10.0, 5.0]
obstacles = [[4.0, 4.0, 0.3], [4.6, 4.5, 0.3], [4.8, 5.0, 0.3], [4.6, 5.5, 0.3], [4.0, 6.0, 0.3], [7.0, 5.3, 0.4]]
"""


def _worlds(n: int, seed: int):
    ws = ia.generate(["clutter_mid", "u_trap", "points"], n, seed)
    starts = jnp.asarray(np.stack([w.start for w in ws]))
    return ws, starts, ia.stack_envs([ia.make_env(w.goal, w.obstacles, robot_radius=w.robot_radius) for w in ws])


def test_host_clearance_is_path_clearance():
    ws, _, env = _worlds(2, 3)
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, (len(ws), 9, 2))
    n = np.array([1, 2, 9, 5, 3, 9])
    got = host_clearance(pts, n, env)
    for i in range(len(ws)):
        world = jax.tree.map(lambda x, i=i: x[i], env)
        np.testing.assert_allclose(got[i], float(path_clearance(jnp.asarray(pts[i]), int(n[i]), world)), rtol=1e-12)
    assert np.isnan(host_clearance(pts[:1], [0], jax.tree.map(lambda x: x[0], env)))[0]
    # the slots past each path are never read (the chunk is cut at its longest path): garbage there, same bits
    wide = np.concatenate([pts, np.full((len(ws), 40, 2), np.nan)], axis=1)
    np.testing.assert_array_equal(host_clearance(wide, n, env), got)
    short = np.minimum(n, 3)
    np.testing.assert_array_equal(host_clearance(wide, short, env), host_clearance(pts[:, :3], short, env))


@pytest.mark.parametrize("margin", [0.0, PORTFOLIO_MARGIN, 0.25])
def test_every_segment_keeps_the_margin(margin):
    """The answer keeps more than the margin everywhere, measured exactly (host_clearance: float64, every
    segment)."""
    ws, starts, env = _worlds(2, 11)
    res = plan_portfolio(starts, env, settings=PortfolioOptions(margin=margin))
    ok = res.status == ia.Status.REACHED
    assert ok.sum() >= len(ws) - 1
    assert np.all(res.clearance[ok] > margin) and np.all(np.isnan(res.clearance[~ok]))
    np.testing.assert_array_equal(res.clearance, host_clearance(res.points, res.n_points, env))


def test_run_best_margin_json_and_paths_out(tmp_path, capsys):
    cfg = tmp_path / "cup.toml"
    cfg.write_text(CUP)  # no [params]: the portfolio needs no gains
    out_csv, out_json = tmp_path / "p.csv", tmp_path / "p.json"
    argv = ["run", str(cfg), "--planner", "best", "--margin", "0.2", "--json", "--no-cache"]
    assert main([*argv, "--path-out", str(out_csv)]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["status"] == "reached" and row["min_clearance"] > 0.2
    with open(out_csv) as f:
        rows = list(csv.DictReader(f))
    assert [int(r["point"]) for r in rows] == list(range(len(rows))) and rows[0]["name"] == "cup"
    pts = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    np.testing.assert_array_equal(pts[0], [0.0, 5.0])
    assert np.hypot(*(pts[-1] - [10.0, 5.0])) <= 0.01
    assert main([*argv, "--path-out", str(out_json)]) == 0
    (entry,) = json.loads(out_json.read_text())
    np.testing.assert_array_equal(np.asarray(entry["path"]), pts)
    assert entry["length"] == pytest.approx(row["length"], rel=1e-12)
    for bad, why in ((["--path-out", str(tmp_path / "p.txt")], ".csv or .json"), (["--margin", "-1"], ">= 0")):
        assert main([*argv, *bad]) == 2
        assert why in capsys.readouterr().err
    assert main(["run", str(cfg), "--margin", "0.2", "--no-cache"]) == 2  # the paper's planner keeps none
    assert "--planner best" in capsys.readouterr().err


def test_best_configs_need_no_gains_and_given_gains_are_named(tmp_path, capsys):
    cfg = tmp_path / "g.toml"
    cfg.write_text(CUP + "[params]\nxi = 0.3\ntol = 0.02\n")
    assert main(["run", str(cfg), "--planner", "best", "--json", "--no-cache"]) == 0
    captured = capsys.readouterr()
    assert "not used" in captured.err and json.loads(captured.out)["e_rg"] <= 0.02
    assert main(["run", str(cfg), "--no-cache"]) == 2  # the paper's planner needs every gain
    assert "params.eta: missing key" in capsys.readouterr().err


def test_default_params_reach_the_goal_on_a_simple_map():
    env = ia.make_env([10.0, 5.0], [[3.0, 5.2, 0.5], [5.0, 4.5, 0.6], [7.0, 5.5, 0.5]])
    res = ia.plan([0.0, 5.0], ia.Params(), env)  # a list start, the default gains
    assert int(res.status) == ia.Status.REACHED and float(res.min_clearance) > 0


def test_configure_refuses_other_flags_after_jax_started():
    with pytest.raises(RuntimeError, match="restart"):
        ia.configure("best", "float64", devices=3)  # this process started JAX with 2 devices
    with pytest.raises(ValueError, match="devices"):
        ia.configure(devices="some")


def test_configure_in_a_fresh_process_sets_devices_cache_and_tells(tmp_path):
    code = (
        "import iapf_jax as ia, jax\n"
        "ia.configure(cache=True, devices=3, profile='best')\n"
        "env = ia.make_env([10.0, 5.0], [[5.0, 5.2, 0.5]])\n"
        "print(len(jax.devices()), int(ia.plan([0.0, 5.0], ia.Params(), env).status))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "IAPF_NO_CACHE")}
    env["IAPF_CACHE_DIR"] = str(tmp_path / "cache")
    out = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True) for _ in range(2)]
    for o in out:
        assert o.returncode == 0, o.stderr
        assert o.stdout.split() == ["3", str(int(ia.Status.REACHED))]
    assert "compiling" in out[0].stderr and "compiling" not in out[1].stderr  # the second read it back
    assert list((tmp_path / "cache").glob("*/programs/*.xprog"))


def test_serve_answers_each_line_and_goes_on_after_bad_ones(tmp_path):
    cfg = tmp_path / "cup.toml"
    cfg.write_text(CUP)
    lines = [
        json.dumps({"id": "a", "config": str(cfg), "margin": 0.2}),
        "not json",
        json.dumps({"id": 2, "env": {"start": [0, 5], "goal": [10, 5], "obstacles": [[5, 5, 0.5]]}}),
        json.dumps({"id": 3, "env": {"start": [5, 5], "goal": [10, 5], "obstacles": [[5, 5, 0.5]]}}),
        json.dumps({"id": 4, "config": str(cfg), "bogus": 1}),
        "",
        json.dumps(
            {"id": 5, "env": {"start": [0, 5], "goal": [10, 5], "obstacles": [[5, 5.3, 0.5]]}, "planner": "paper"}
        ),
    ]
    env = {**os.environ, "IAPF_NO_CACHE": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "iapf_jax.cli", "serve"], input="\n".join(lines) + "\n", text=True,
        capture_output=True, env=env, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = [json.loads(x) for x in proc.stdout.splitlines()]
    assert [o["id"] for o in out] == ["a", None, 2, 3, 4, 5]
    a, bad, two, inside, bogus, paper = out
    assert a["status"] == "reached" and a["min_clearance"] > 0.2 and a["seconds"] > 0
    assert np.asarray(a["path"])[0].tolist() == [0.0, 5.0] and a["length"] >= 10.0
    assert "not JSON" in bad["error"] and "inside obstacle" in inside["error"] and "bogus" in bogus["error"]
    assert two["status"] == "reached" and two["min_clearance"] > 0.1  # the default margin
    assert paper["status"] == "reached" and len(paper["path"]) == paper["steps"] + 1
