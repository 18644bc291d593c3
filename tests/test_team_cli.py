"""Teams and moving worlds on the command line: [[robots]] configs, JSON with per-robot paths and times,
figures and animations, and bad input refused in one line naming the key."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import cli
from iapf_jax.io.config import ConfigError, config_dir, load_config, load_team_or_config
from iapf_jax.team import TeamProblem, plan_team

F64 = jnp.float64
DYN = config_dir("dynamic")
PARAMS = "[params]\nxi = 0.15\neta = 2.0\nr = 4.0\nm = 0.1\nn_aux = 3.0\nc = 0.1\ntol = 0.1\nmax_steps = 400\n"


def _team_config(tmp_path, robots: str, env: str = "[env]\nobstacles = [[5.0, 5.0, 0.5]]\n", params: str = PARAMS):
    path = tmp_path / "team.toml"
    top = robots.startswith("robots =")  # a plain key goes before the first table
    path.write_text(f"{robots}\n{env}\n{params}" if top else f"{env}\n{params}\n{robots}")
    return path


TWO = (
    "[[robots]]\nstart = [1.0, 5.0]\ngoal = [9.0, 5.0]\nradius = 0.2\n\n"
    "[[robots]]\nstart = [9.0, 5.3]\ngoal = [1.0, 5.3]\nradius = 0.2\n"
)


def test_a_team_config_is_the_team_the_library_plans(tmp_path, capsys):
    path = _team_config(tmp_path, TWO)
    prob = load_team_or_config(path, F64)
    assert isinstance(prob, TeamProblem) and prob.team.starts.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(prob.team.goals), [[9.0, 5.0], [1.0, 5.3]])
    assert cli.main(["run", str(path), "--json", "--path", "--method", "iapf_plus"]) == 0
    row = json.loads(capsys.readouterr().out)
    res = plan_team(prob.team, prob.params, prob.env, ia.Options(method="iapf_plus", max_steps=400, record=True))
    assert row["status"] == Status_label(res.status) == "reached" and row["steps"] == int(res.steps)
    assert row["robots_reached"] == 2 and row["min_separation"] == pytest.approx(float(res.min_separation))
    for i, robot in enumerate(row["robots"]):
        steps = int(res.robots.steps[i])
        assert robot["status"] == "reached" and robot["steps"] == steps
        n = len(robot["path"])  # by team step, up to the robot's last move
        assert steps + 1 <= n <= int(res.steps) + 1
        np.testing.assert_array_equal(np.asarray(robot["path"]), np.asarray(res.trajectory[:n, i]))
        assert robot["t"] == [float(k) for k in range(n)]  # dt = 1 without moving discs
        goal = np.asarray(prob.team.goals[i])
        assert np.hypot(*(np.asarray(robot["path"][-1]) - goal)) < 0.1
    # without --path: the same row, no paths
    assert cli.main(["run", str(path), "--json", "--method", "iapf_plus"]) == 0
    short = json.loads(capsys.readouterr().out)
    assert "path" not in short["robots"][0] and short["status"] == "reached"


def Status_label(code) -> str:
    return ia.Status(int(code)).label


def test_team_table_figure_animation_and_path_file(tmp_path, capsys):
    path = _team_config(tmp_path, TWO)
    png, gif, csv = tmp_path / "t.png", tmp_path / "t.gif", tmp_path / "t.csv"
    args = ["run", str(path), "--method", "iapf_plus"]
    assert cli.main([*args, "--plot", str(png), "--path-out", str(csv)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert "robots_reached" in table[0] and table[2].split()[2] == "reached"
    assert png.read_bytes()[:4] == b"\x89PNG"
    lines = csv.read_text().splitlines()
    names = {ln.split(",")[1] for ln in lines[1:]}
    assert lines[0] == "config,name,point,x,y" and names == {"team/robot0", "team/robot1"}
    assert cli.main([*args, "--plot", str(gif)]) == 0
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert not list(tmp_path.glob(".*tmp*"))  # written whole, no temporary left


def test_a_moving_world_gives_times_beside_its_path(capsys):
    path = DYN / "crossing.toml"
    prob = load_config(path, F64)
    assert cli.main(["run", str(path), "--method", "iapf_dynamic", "--json", "--path"]) == 0
    row = json.loads(capsys.readouterr().out)
    dt = float(prob.env.dt)
    assert row["status"] == "reached" and len(row["t"]) == len(row["path"]) == row["steps"] + 1
    assert row["t"][:3] == [0.0, dt, 2 * dt]


def test_shipped_dynamic_configs_reach_with_iapf_plus(tmp_path, capsys):
    for name in ("crossing", "swap4"):
        assert cli.main(["run", str(DYN / f"{name}.toml"), "--method", "iapf_plus", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["status"] == "reached"


@pytest.mark.parametrize(
    "robots, env, key",
    [
        ("robots = []\n", None, "robots: a team needs at least one robot"),
        ("[[robots]]\nstart = [1.0, 5.0]\ngoal = [9.0, 5.0]\nradius = -0.1\n", None, r"robots\[0\].radius"),
        ("[[robots]]\nstart = [1.0, 5.0]\ngoal = [9.0, nan]\n", None, r"robots\[0\].goal\[1\]"),
        ("[[robots]]\nstart = [1.0, 5.0]\ngoal = [9.0, 5.0]\nspeed = 1\n", None, r"robots\[0\].speed: unknown key"),
        ("[[robots]]\nstart = [1.0, 5.0]\n", None, r"robots\[0\].goal: missing key"),
        ("[[robots]]\nstart = [5.2, 5.0]\ngoal = [9.0, 5.0]\nradius = 0.2\n", None, r"robots\[0\].start: .* inside"),
        ("[[robots]]\nstart = [1.0, 5.0]\ngoal = [5.0, 5.6]\nradius = 0.2\n", None, r"robots\[0\].goal: .* inside"),
        (TWO.replace("[9.0, 5.3]", "[1.2, 5.1]"), None, r"robots\[1\].start: robot 1 and robot 0 overlap"),
        (TWO.replace("[1.0, 5.3]", "[9.0, 5.2]"), None, r"robots\[1\].goal: robot 1 and robot 0 overlap"),
        (TWO, "[env]\nstart = [0.0, 5.0]\nobstacles = []\n", r"env.start: a team config gives"),
        ("[[robots]]\nstart = [1.0, 5.0]\ngoal = [1.0, 5.0]\n", None, r"robots\[0\].start: equals its goal"),
        (
            TWO,
            "[env]\nobstacles = []\n[[env.moving]]\nposition = [5.0, 0.0]\ntimes = [2.0, 2.0]\n"
            "waypoints = [[1, 1], [2, 2]]\n",
            r"env.moving\[0\].times\[1\]",
        ),
    ],
)
def test_bad_team_configs_exit_2_in_one_line_naming_the_key(tmp_path, capsys, robots, env, key):
    kw = {} if env is None else {"env": env}
    path = _team_config(tmp_path, robots, **kw)
    with pytest.raises(ConfigError, match=key):
        load_team_or_config(path, F64)
    assert cli.main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("iapf: error:") and str(path) in err[0]


def test_team_configs_are_refused_where_one_robot_is_planned(tmp_path, capsys):
    path = _team_config(tmp_path, TWO)
    with pytest.raises(ConfigError, match="robots: a team of robots"):
        load_config(path, F64)
    for args in (
        ["run", str(path), "--planner", "best"],
        ["run", str(path), "--method", "tapf"],
        ["run", str(path), "--method", "iapf_dynamic"],
    ):
        assert cli.main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0]
    mp4 = tmp_path / "a.mp4"
    for args in (
        ["run", str(path), str(path), "--plot", str(tmp_path / "two.png")],  # one team per figure
        ["run", str(path), str(path), "--plot", str(tmp_path / "two.gif")],
        ["run", str(path), "--plot", str(tmp_path / "a.avi")],
    ):
        assert cli.main(args) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    code = cli.main(["run", str(path), "--plot", str(mp4)])
    if code == 2:  # no ffmpeg here: said before planning
        assert "ffmpeg" in capsys.readouterr().err and not mp4.exists()
    else:
        assert code == 0 and mp4.stat().st_size > 0


def test_robots_that_wait_are_drawn_to_their_goals(tmp_path, capsys):
    """A robot's own steps leave out its waits: its path is cut by team step (16 robots swapping)."""
    from iapf_jax.io.config import dump_config
    from iapf_jax.io.motion_suite import host_problem
    from iapf_jax.motion_worlds import generate_motion_world

    w = generate_motion_world("swap_circle", 2026, 6, 16)
    cfg = tmp_path / "swap16.toml"
    cfg.write_text(dump_config(host_problem(w, ia.Params(c=0.1, tol=0.05), 1200)))
    assert cli.main(["run", str(cfg), "--method", "iapf_plus", "--json", "--path"]) == 0
    row = json.loads(capsys.readouterr().out)
    waited = 0
    for i, robot in enumerate(row["robots"]):
        waited += len(robot["path"]) > robot["steps"] + 1
        if robot["status"] == "reached":
            assert np.hypot(*(np.asarray(robot["path"][-1]) - w.goals[i])) <= 0.05
    assert waited > 0  # some robot waited on its way
