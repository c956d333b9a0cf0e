"""Every planner on a simulator scene, validated against the scene's true hazards."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from heteronav.cli import app
from heteronav.io.atomic import _json_default

sim = pytest.importorskip("heteronav.sim", reason="the simulator (heteronav.sim) is not on this branch yet")


@pytest.fixture(scope="module")
def scene1_doc():
    from heteronav.planning.bench import bench_planners

    return bench_planners(sim.load_scene("scene1"), anchors=False)


def by(doc, planner, inp):
    (e,) = [e for e in doc["planners"] if e["planner"] == planner and e["input"] == inp]
    return e


def test_json_shape(scene1_doc):
    doc = scene1_doc
    assert doc["scene"] == "scene1" and len(doc["planners"]) >= 10
    for e in doc["planners"]:
        assert {"planner", "input", "time_s", "length_m", "valid", "hazard_cells_crossed"} <= set(e)
        assert e["input"] in ("occupancy", "terrain")
    json.dumps(doc, default=_json_default)


def test_depth_aware_planners_are_valid_against_the_truth(scene1_doc):
    for planner in ("astar", "dijkstra", "thetastar", "visibility", "prm", "rrtstar", "dp"):
        e = by(scene1_doc, planner, "terrain")
        assert e["found"] and e["valid"] and e["hazard_cells_crossed"] == 0, e


def test_depth_blind_planners_cross_hills_and_pits(scene1_doc):
    """The thesis's claim: the occupancy grid cannot see hills and pits."""
    e = by(scene1_doc, "astar", "occupancy")
    assert e["found"] and not e["valid"] and e["hazard_cells_crossed"] > 0


def test_lengths_are_consistent(scene1_doc):
    a, d = by(scene1_doc, "astar", "terrain"), by(scene1_doc, "dijkstra", "terrain")
    assert a["cost"] == pytest.approx(d["cost"], rel=1e-9)
    th, vis = by(scene1_doc, "thetastar", "terrain"), by(scene1_doc, "visibility", "terrain")
    assert vis["length_m"] <= th["length_m"] * 1.01
    start = np.array(scene1_doc["start_cell"], float)
    goal = np.array(scene1_doc["goal_cell"], float)
    straight_m = np.hypot(*(goal - start)) * scene1_doc["grid"]["resolution_m"]
    for e in scene1_doc["planners"]:
        if e["found"]:
            assert e["length_m"] >= straight_m - 1e-9


def test_image_planner_sees_hazards_in_the_disparity(scene1_doc):
    """From the top view and its disparity alone, the image planner's path crosses no true hazard
    cell (it may still pass closer than the robot radius: its borders are only image lines)."""
    e = by(scene1_doc, "image", "terrain")
    assert e["source"] == "top-view image + disparity"
    assert e["found"] and e["hazard_cells_crossed"] == 0, e


def test_bench_planners_cli_rejects_unknown_scene(tmp_path):
    r = CliRunner().invoke(app, ["bench", "planners", "--scene", "nowhere", "--json", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "scene" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x.json").exists()
