"""The ``iapf`` command line: run and reproduce, output formats, exit codes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from iapf_jax import cli, paper
from iapf_jax.io.config import config_dir

CFG = config_dir()


def _lines(capsys):
    out, err = capsys.readouterr()
    return [json.loads(x) for x in out.splitlines()], err


def test_run_json_one_line_per_config_in_order(capsys):
    assert cli.main(["run", str(CFG / "e2.toml"), str(CFG / "e1.toml"), "--json"]) == 0
    rows, _ = _lines(capsys)
    assert [r["name"] for r in rows] == ["e2", "e1"]
    assert {"status", "steps", "e_rg", "d_trav", "min_clearance", "final"} <= set(rows[0])
    assert rows[0]["status"] == "reached" and rows[0]["steps"] == 1020 and rows[1]["steps"] == 1072
    assert round(rows[1]["e_rg"], 4) == 0.0016 and rows[0]["precision"] == "float64"


def test_run_tapf_and_no_aux_are_trapped(capsys):
    assert cli.main(["run", str(CFG / "e1.toml"), "--method", "tapf", "--json"]) == 0
    assert cli.main(["run", str(CFG / "e1.toml"), "--no-aux", "--json", "--precision", "float32"]) == 0
    (tapf, no_v), _ = _lines(capsys)
    assert tapf["status"] == no_v["status"] == "trapped"
    assert tapf["aux"] is False and no_v["aux"] is False and no_v["precision"] == "float32"
    assert round(tapf["final"][0], 2) == 3.84


def test_run_table_and_plot(tmp_path, capsys):
    png = tmp_path / "sub" / "e4.png"
    assert cli.main(["run", str(CFG / "e4.toml"), "--plot", str(png)]) == 0
    out, err = capsys.readouterr()
    header, rule, row = out.splitlines()
    assert header.split()[:4] == ["name", "method", "status", "steps"] and "reached" in row and "1197" in row
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in png.parent.iterdir() if p.name.startswith(".")]  # no temporary left


@pytest.mark.parametrize(
    "argv,words",
    [
        (["run"], "the following arguments are required"),
        (["run", str(CFG / "e1.toml"), "--method", "bogus"], "invalid choice"),
        (["run", str(CFG / "e1.toml"), "--precision", "float16"], "invalid choice"),
        (["run", str(CFG / "e1.toml"), "--plot", "out.jpg"], "must end in .png, .pdf or .svg"),
        (["frobnicate"], "invalid choice"),
        ([], "required"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(capsys, argv, words):
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and words in err


@pytest.fixture
def cached_runs(paper_runs64, monkeypatch):
    """``paper.run_all`` answered from the session's float64 runs (the numbers are test_paper's concern)."""
    problems, runs = paper_runs64
    runs = [dict(r) for r in runs]  # a test may replace a result without touching the session's

    def run_all(given, on_done=None):
        assert [p.name for p in given] == [p.name for p in problems]
        return runs

    monkeypatch.setattr(paper, "run_all", run_all)
    return runs


def test_reproduce_writes_table_and_figures(tmp_path, capsys, cached_runs):
    assert cli.main(["reproduce", "--out", str(tmp_path), "--json"]) == 0
    rows, _ = _lines(capsys)
    assert [r["env"] for r in rows] == list(paper.PAPER_TABLE3) and all(r["match"] for r in rows)
    assert all(r["tapf_status"] == "trapped" and r["no_v_status"] == "trapped" for r in rows)
    saved = json.loads((tmp_path / "table3.json").read_text())
    assert saved == rows
    for name in ("paths.png", "forces.png", "forces_no_v.png", "surfaces.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert "| E6 | 6 | 1422 | 1422 |" in (tmp_path / "table3.md").read_text()


def test_reproduce_exits_1_when_a_row_does_not_match(tmp_path, capsys, cached_runs):
    cached_runs[3]["I-APF"] = cached_runs[3]["I-APF"]._replace(steps=np.asarray(1198, np.int32))
    assert cli.main(["reproduce", "--out", str(tmp_path), "--json"]) == 1
    rows, _ = _lines(capsys)
    assert [r["match"] for r in rows] == [True, True, True, False, True, True]


def test_reproduce_bad_config_dir(tmp_path, capsys):
    assert cli.main(["reproduce", "--configs", str(tmp_path / "none"), "--out", str(tmp_path)]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_console_script_runs_without_traceback(tmp_path):
    """The installed ``iapf`` entry point (beside this Python), as a user calls it, on a bad file."""
    script = Path(sys.executable).with_name("iapf")
    assert script.exists(), "the project is not installed in this environment (pip install -e .)"
    proc = subprocess.run([str(script), "run", str(tmp_path / "x.toml")], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_json_has_no_infinity_without_obstacles(tmp_path, capsys):
    cfg = tmp_path / "empty.toml"
    cfg.write_text((CFG / "e1.toml").read_text().replace("obstacles = [[5.0, 5.0]]", "obstacles = []"))
    assert cli.main(["run", str(cfg), "--json"]) == 0
    out = capsys.readouterr().out
    assert "Infinity" not in out and json.loads(out)["min_clearance"] is None


@pytest.mark.parametrize(
    "argv,words",
    [
        (["reproduce", "--out", "__FILE__"], "exists and is not a folder"),
        (["run", str(CFG / "e1.toml"), "--plot", "__DIR__"], "must end in"),
        (["run", str(CFG / "e1.toml"), "--plot", "__FILE__/x.png"], "not a writable folder"),
        (
            ["sweep", str(CFG / "e1.toml"), "--set", "xi=0.1,0.2", "--out", "__DIR__/t.txt"],
            "name it with one of .parquet",
        ),
        (["sweep", str(CFG / "e1.toml"), "--set", "xi=0.1,0.2", "--out", "__DIR__/d.parquet"], "is a folder"),
        (["tune", str(CFG / "e1.toml"), "--params", "xi", "--start", "10,5"], "equals env.goal"),
        (["tune", str(CFG / "e1.toml"), "--params", "xi", "--start", "5,5"], "is inside obstacle 0"),
    ],
)
def test_bad_output_paths_and_starts_fail_before_any_work(tmp_path, capsys, argv, words):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    (tmp_path / "d.parquet").mkdir()
    argv = [a.replace("__FILE__", str(a_file)).replace("__DIR__", str(tmp_path)) for a in argv]
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and words in err, err
    assert not list(tmp_path.glob("*.parts"))


def test_compilation_cache_is_written_and_can_be_switched_off(tmp_path):
    """`iapf` keeps compiled programs in $IAPF_CACHE_DIR (one folder per JAX/jaxlib/iapf version); --no-cache not."""
    env = {k: v for k, v in os.environ.items() if k != "IAPF_NO_CACHE"}
    env["IAPF_CACHE_DIR"] = str(tmp_path / "cache")
    argv = [sys.executable, "-m", "iapf_jax.cli", "run", str(CFG / "e1.toml"), "--json"]
    off = subprocess.run([*argv, "--no-cache"], env=env, capture_output=True, text=True)
    assert off.returncode == 0 and not (tmp_path / "cache").exists()
    first = subprocess.run(argv, env=env, capture_output=True, text=True)
    (folder,) = (tmp_path / "cache").iterdir()
    assert first.returncode == 0 and folder.name.startswith("jax-") and "-iapf-" in folder.name
    entries = sorted(p.name for p in folder.iterdir())
    assert entries, "nothing cached"
    second = subprocess.run(argv, env=env, capture_output=True, text=True)
    assert second.returncode == 0 and second.stdout == first.stdout == off.stdout
    assert sorted(p.name for p in folder.iterdir()) == entries  # the same programs: read, not written again


def test_best_hoists_small_loops_and_keeps_the_users_backend_options(monkeypatch, tmp_path, capsys):
    from iapf_jax.process import SMALL_LOOP_BYTES, SMALL_LOOP_OPTION, hoist_small_loops

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX")
    hoist_small_loops()
    assert os.environ["XLA_FLAGS"].split() == [
        "--xla_cpu_max_isa=AVX",
        f"--xla_backend_extra_options={SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}",
    ]
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=a=1 --x=2")
    hoist_small_loops(5)
    assert os.environ["XLA_FLAGS"] == f"--xla_backend_extra_options=a=1,{SMALL_LOOP_OPTION}=5 --x=2"
    monkeypatch.setenv("XLA_FLAGS", f"--xla_backend_extra_options={SMALL_LOOP_OPTION}=7")
    hoist_small_loops()  # the user's own threshold stays
    assert os.environ["XLA_FLAGS"] == f"--xla_backend_extra_options={SMALL_LOOP_OPTION}=7"
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=")
    hoist_small_loops(3)
    assert os.environ["XLA_FLAGS"] == f"--xla_backend_extra_options={SMALL_LOOP_OPTION}=3"
    # only --planner best hoists them; the paper planner (float64 by default) drops FMA, best (float32) keeps it
    for planner, best in (("paper", False), ("best", True)):
        monkeypatch.setenv("XLA_FLAGS", "")
        assert cli.main(["run", str(tmp_path / "missing.toml"), "--planner", planner]) == 2  # flags set first
        assert (SMALL_LOOP_OPTION in os.environ["XLA_FLAGS"]) == best
        assert ("--xla_cpu_max_isa=AVX" in os.environ["XLA_FLAGS"]) == (not best)
    for planner in ("paper", "best"):
        monkeypatch.setenv("XLA_FLAGS", "")
        assert cli.main(["run", str(tmp_path / "missing.toml"), "--planner", planner, "--precision", "float32"]) == 2
        assert "--xla_cpu_max_isa" not in os.environ["XLA_FLAGS"]  # float32 keeps FMA in either mode
