"""The random-world suite: seeded worlds, bit-identical from the seed; the suite folder; ``iapf suite``."""

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from iapf_jax import cli
from iapf_jax.io.config import ConfigError, load_config, problem_from_dict
from iapf_jax.io.suite import INDEX_COLUMNS, load_world, read_suite, write_suite
from iapf_jax.io.tables import read_table
from iapf_jax.motion_worlds import MOTION_FAMILIES
from iapf_jax.worlds import ANY_MAP, CLASSIC, CLEARANCE, FAMILIES, World, generate, generate_world

HAS_GEOMETRY = all(__import__("importlib").util.find_spec(m) for m in ("shapely", "networkx"))


def _digest(worlds) -> str:
    h = hashlib.sha256()
    for w in worlds:
        for a in (w.start, w.goal, w.obstacles, np.float64(w.robot_radius)):
            h.update(np.ascontiguousarray(a, np.float64).tobytes())
    return h.hexdigest()


def test_a_world_is_bit_identical_from_its_seed_in_another_process():
    here = _digest(generate(list(FAMILIES), 3, 7))
    code = (
        "import hashlib, numpy as np\n"
        "from iapf_jax.worlds import FAMILIES, generate\n"
        "h = hashlib.sha256()\n"
        "for w in generate(list(FAMILIES), 3, 7):\n"
        "    for a in (w.start, w.goal, w.obstacles, np.float64(w.robot_radius)):\n"
        "        h.update(np.ascontiguousarray(a, np.float64).tobytes())\n"
        "print(h.hexdigest())\n"
    )
    there = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert here == there


def test_world_i_does_not_depend_on_how_many_are_drawn_and_seeds_differ():
    few, many = generate("u_trap", 2, 3), generate("u_trap", 5, 3)
    assert few == many[:2]
    assert generate_world("u_trap", 3, 1) == many[1]
    other = generate_world("u_trap", 4, 1)
    assert not np.array_equal(other.obstacles, many[1].obstacles)
    assert len({w.name for w in many}) == 5


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_family_keeps_start_and_goal_clear(family):
    for w in generate(family, 20, 11):
        assert len(w.obstacles) > 0
        if family in CLASSIC:
            assert w.start[0] == 0.0 and w.goal[0] == 10.0 and w.field == 10.0
        else:  # anywhere in the field
            assert np.all((w.start > 0) & (w.start < w.field) & (w.goal > 0) & (w.goal < w.field))
        for p in (w.start, w.goal):
            gap = np.hypot(*(w.obstacles[:, :2] - p).T) - w.obstacles[:, 2] - w.robot_radius
            assert gap.min() >= CLEARANCE
        assert np.all(w.obstacles[:, 2] >= 0) and np.all(np.isfinite(w.obstacles))


@pytest.mark.parametrize("family", ANY_MAP)
def test_any_map_layouts_keep_their_structures_whole(family):
    """The generator drops a disc that comes within CLEARANCE of the start or goal; an any-map layout places
    its walls and cups clear of both, so none is holed that way (20 worlds each)."""
    import zlib

    for i in range(20):
        rng = np.random.default_rng(np.random.SeedSequence([2026, zlib.crc32(family.encode()), i]))
        fam = FAMILIES[family]
        assert fam.layout is not None
        _, _, discs, _ = fam.layout(rng, fam.robot_radius)
        assert len(generate_world(family, 2026, i).obstacles) == len(discs)


@pytest.mark.parametrize("family", ANY_MAP)
def test_any_map_families_have_a_way_and_vary_their_ends(family):
    """Every drawn world has a collision-free way (the shortest path's upper bound is finite; the walls of
    rooms and mazes have doors); starts and goals point every way; fields of 5-40 in `scaled`."""
    pytest.importorskip("shapely")
    from iapf_jax.shortest import shortest_path

    ws = generate(family, 24, 2026)
    for w in ws[:3]:
        sp = shortest_path(w.start, w.goal, w.obstacles, w.robot_radius, sides=12)
        assert np.isfinite(sp.upper) and sp.lower <= sp.upper
    heading = np.array([np.arctan2(*(w.goal - w.start)[::-1]) for w in ws])
    assert np.ptp(heading) > np.pi  # not all to the right
    fields = np.array([w.field for w in ws])
    if family == "scaled":
        assert fields.min() >= 5.0 and fields.max() <= 40.0 and fields.max() / fields.min() > 3
    else:
        assert np.all(fields == 10.0)
    assert set(ANY_MAP) | set(CLASSIC) == set(FAMILIES)


def test_point_family_and_robot_radius_override():
    w = generate_world("points", 0, 0)
    assert np.all(w.obstacles[:, 2] == 0) and w.robot_radius == FAMILIES["points"].robot_radius > 0
    assert generate_world("clutter_low", 0, 0, robot_radius=0.1).robot_radius == 0.1
    with pytest.raises(ValueError, match="unknown family 'nope'"):
        generate_world("nope", 0, 0)
    with pytest.raises(ValueError, match="robot_radius"):
        generate_world("points", 0, 0, robot_radius=-1)


def test_config_accepts_a_world_table_and_checks_it_is_a_table():
    data = {"env": {"start": [0.0, 5.0], "goal": [10.0, 5.0], "obstacles": [[5.0, 6.0, 0.5]]}}
    data["params"] = {"xi": 0.2, "eta": 2.0, "r": 4.0, "m": 6.0, "n_aux": 3.0, "c": 0.01, "tol": 0.01}
    data["params"]["max_steps"] = 100
    problem_from_dict({**data, "world": {"family": "x"}}, "w.toml")
    with pytest.raises(ConfigError, match="w.toml: world: expected a table"):
        problem_from_dict({**data, "world": 3}, "w.toml")


def test_suite_folder_round_trips_without_geometry(tmp_path):
    worlds = generate(["clutter_low", "points"], 2, 5)
    index_file = write_suite(worlds, tmp_path / "s", shortest=False)
    back, cols = read_suite(tmp_path / "s")
    assert back == worlds  # every float of every world, bit for bit (repr round-trips float64)
    assert list(cols) == list(INDEX_COLUMNS) and len(cols["name"]) == 4
    assert set(cols["feasible"]) == {"not computed"}
    table, _ = read_table(index_file)
    assert table.num_rows == 4
    for f in cols["file"]:  # each world is a config `iapf run` reads
        prob = load_config(tmp_path / "s" / f)
        assert prob.max_steps == 5000 and float(prob.params.xi) == 0.21  # the paper's E6 gains
    with pytest.raises(FileExistsError, match="not an empty folder"):
        write_suite(worlds, tmp_path / "s", shortest=False)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_load_world_needs_a_world_table(tmp_path):
    src = Path(__file__).resolve().parents[1] / "configs" / "paper" / "e1.toml"
    with pytest.raises(ConfigError, match="world.family: missing key"):
        load_world(src)


@pytest.mark.skipif(not HAS_GEOMETRY, reason="needs the geometry extra (shapely, networkx)")
def test_cli_generate_writes_configs_index_and_shortest_paths(tmp_path, capsys):
    out = tmp_path / "suite"
    args = ["suite", "generate", "--family", "u_trap,narrow", "--family", "points", "--n", "2", "--seed", "9"]
    assert cli.main([*args, "--out", str(out), "--quiet"]) == 0
    worlds, cols = read_suite(out)
    assert [w.family for w in worlds] == ["u_trap"] * 2 + ["narrow"] * 2 + ["points"] * 2
    assert worlds == generate(["u_trap", "narrow", "points"], 2, 9)
    assert set(cols["feasible"]) == {"feasible"}
    assert np.all(cols["shortest_lower"] <= cols["shortest_upper"])
    assert np.all(cols["shortest_lower"] >= cols["straight"])
    _, meta = load_world(out / cols["file"][0])
    assert meta["shortest_lower"] == cols["shortest_lower"][0] and meta["polygon_sides"] == 32
    # the folder exists now: one line, exit 2, nothing touched
    capsys.readouterr()
    assert cli.main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an empty folder" in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--family", "nope", "--n", "2"], "--family nope: unknown family"),
        (["--family", "u_trap", "--n", "0"], "--n 0: must be in 1.."),
        (["--family", "u_trap", "--n", "2", "--sides", "4"], "--sides 4: must be >= 8"),
        (["--family", "u_trap", "--n", "2", "--robot-radius", "-1"], "--robot-radius -1.0"),
    ],
)
def test_cli_generate_rejects_bad_input_in_one_line(tmp_path, capsys, argv, message):
    assert cli.main(["suite", "generate", *argv, "--seed", "1", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "s").exists()


def test_cli_families_lists_every_family(capsys):
    assert cli.main(["suite", "families"]) == 0
    lines = capsys.readouterr().out.splitlines()
    cut = next(i for i, line in enumerate(lines) if line.startswith("moving"))
    assert [line.split()[0] for line in lines[:cut]] == list(FAMILIES)
    assert [line.split()[0] for line in lines[cut + 1 :]] == list(MOTION_FAMILIES)


def test_world_equality_is_by_value():
    a = generate_world("clutter_low", 1, 1)
    b = World(**{**a.__dict__, "obstacles": a.obstacles.copy()})
    assert a == b
    assert a != World(**{**a.__dict__, "robot_radius": 0.5})
