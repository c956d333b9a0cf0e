"""The ``heteronav plan`` and ``heteronav bench`` commands, run in-process."""

import csv
import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.geometry.grid import GridSpec
from heteronav.mapping.terrain import terrain_map_from_elevation

runner = CliRunner()


def run(args):
    return runner.invoke(app, args, catch_exceptions=False)


@pytest.fixture()
def occupancy_png(tmp_path):
    img = np.full((40, 60), 255, np.uint8)
    img[5:35, 30] = 0
    f = tmp_path / "occ.png"
    cv2.imwrite(str(f), img)
    return f


def test_plan_occupancy_writes_three_files(tmp_path, occupancy_png):
    out = tmp_path / "o"
    r = run(["plan", "--map", str(occupancy_png), "--occupancy", "--start", "20,5", "--goal", "20,55",
             "--planner", "thetastar", "--out", str(out), "--resolution", "0.05", "--robot-radius", "0.1"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "path.json").read_text())
    assert doc["found"] and doc["planner"] == "thetastar" and doc["validation"]["valid"]
    assert doc["robot_radius_m"] == pytest.approx(0.1)
    assert len(doc["waypoints_cells"]) == len(doc["waypoints_xy_m"]) >= 3
    rows = list(csv.DictReader((out / "path.csv").open()))
    assert len(rows) == len(doc["waypoints_cells"]) and set(rows[0]) == {"row", "col", "x_m", "y_m"}
    img = cv2.imread(str(out / "overlay.png"))
    assert img.shape == (40, 60, 3)


def test_plan_terrain_with_metres(tmp_path):
    g = GridSpec((50, 50), 0.02)
    z = np.zeros((50, 50))
    z[10:40, 24:27] = 0.3
    tm = terrain_map_from_elevation(z, g)
    f = tmp_path / "t.npz"
    tm.save_npz(f)
    start = g.cell_to_world([[25, 5]])[0]
    goal = g.cell_to_world([[25, 45]])[0]
    out = tmp_path / "o"
    r = run(["plan", "--map", str(f), "--terrain", "--start-m", f"{start[0]},{start[1]}",
             "--goal-m", f"{goal[0]},{goal[1]}", "--planner", "astar", "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "path.json").read_text())
    assert doc["waypoints_cells"][0] == [25.0, 5.0] and doc["validation"]["hazard_cells_crossed"] == 0


def test_plan_movingai_and_option(tmp_path):
    f = tmp_path / "m.map"
    f.write_text("type octile\nheight 4\nwidth 5\nmap\n.....\n.@@@.\n.....\n.....\n")
    r = run(["plan", "--map", str(f), "--movingai", "--start", "0,0", "--goal", "3,4", "--planner", "prm",
             "--option", "rng=3", "--option", "n_samples=30", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "o" / "path.json").read_text())["parameters"]["n_samples"] == 30


@pytest.mark.parametrize("args,needle", [
    (["--start", "1,x", "--goal", "2,2"], "--start: expected two integers"),
    (["--start", "1,1"], "--goal: give exactly one"),
    (["--start", "1,1", "--goal", "2,2", "--planner", "nope"], "planner: expected one of"),
    (["--start", "1,1", "--goal", "2,2", "--option", "bogus=1"], "bogus: not an option"),
    (["--start", "1,1", "--goal", "2,2", "--option", "novalue"], "--option: expected KEY=VALUE"),
])
def test_plan_bad_input_is_one_line_and_writes_nothing(tmp_path, occupancy_png, args, needle):
    out = tmp_path / "o"
    r = runner.invoke(app, ["plan", "--map", str(occupancy_png), "--occupancy", "--out", str(out)] + args)
    assert r.exit_code == 2
    assert needle in r.output and "Traceback" not in r.output
    assert not out.exists() or not any(out.iterdir())


def test_plan_missing_map_and_two_kinds(tmp_path, occupancy_png):
    r = runner.invoke(app, ["plan", "--map", str(tmp_path / "none.png"), "--occupancy", "--start", "1,1",
                            "--goal", "2,2", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "no such file" in r.output
    r = runner.invoke(app, ["plan", "--map", str(occupancy_png), "--occupancy", "--movingai", "--start", "1,1",
                            "--goal", "2,2", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "exactly one map kind" in r.output


def test_plan_no_path_exits_1_with_reason(tmp_path, occupancy_png):
    out = tmp_path / "o"
    r = run(["plan", "--map", str(occupancy_png), "--occupancy", "--start", "20,30", "--goal", "20,55",
             "--out", str(out)])
    assert r.exit_code == 1
    doc = json.loads((out / "path.json").read_text())
    assert doc["found"] is False and doc["reason"] == "start_in_obstacle"
    assert not (out / "path.csv").exists()


def test_bench_movingai_cli(tmp_path, movingai_dir):
    js, md = tmp_path / "b.json", tmp_path / "b.md"
    r = run(["bench", "movingai", str(movingai_dir / "arena.map"), str(movingai_dir / "den312d.map"),
             "--planner", "astar", "--limit", "3", "--json", str(js), "--md", str(md)])
    assert r.exit_code == 0, r.output
    doc = json.loads(js.read_text())
    assert [e["map"] for e in doc["maps"]] == ["arena.map", "den312d.map"]
    for e in doc["maps"]:
        assert {"map", "queries", "mismatches", "max_abs_error", "mean_time_s"} <= set(e)
        assert e["queries"] == 3 and e["mismatches"] == 0
    assert "arena.map" in md.read_text()


def test_bench_movingai_bad_input(tmp_path):
    r = runner.invoke(app, ["bench", "movingai", str(tmp_path / "nothing"), "--json", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "no such file" in r.output
    assert not (tmp_path / "x.json").exists()
    r = runner.invoke(app, ["bench", "movingai", str(tmp_path), "--limit", "0", "--json", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "--limit" in r.output


def test_bench_checks_both_outputs_before_running(tmp_path, movingai_dir):
    """An unwritable --md is refused up front, and no --json is left behind."""
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    js = tmp_path / "b.json"
    r = run(["bench", "movingai", str(movingai_dir / "arena.map"), "--limit", "1", "--json", str(js),
             "--md", str(blocker / "b.md")])
    assert r.exit_code == 2 and "--md" in r.output and "Traceback" not in r.output
    assert not js.exists()
    r = run(["bench", "planners", "--scene", "lab", "--json", str(blocker / "p.json")])
    assert r.exit_code == 2 and "--json" in r.output


def test_plan_option_flags_accept_words_and_reject_nonsense(tmp_path, movingai_dir):
    base = ["plan", "--map", str(movingai_dir / "arena.map"), "--movingai", "--start", "3,3", "--goal", "10,10"]
    r = run(base + ["--option", "cut_corners=no", "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "a" / "path.json").read_text())["parameters"]["cut_corners"] is False
    r = run(base + ["--option", "cut_corners=maybe", "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "cut_corners" in r.output and not (tmp_path / "b").exists()
