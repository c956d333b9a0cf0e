"""The mission end to end, as a user runs it: ``make demo``, then the report in a real browser."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo"
    res = subprocess.run(["make", "-s", "demo", f"DEMO_OUT={out}"], cwd=REPO, capture_output=True, text=True,
                         timeout=1200)
    assert res.returncode == 0, res.stdout + res.stderr
    assert str((out / "report.html").resolve()) in res.stdout.replace("\n", "")
    return out


def test_demo_mission_succeeds_against_the_truth(demo_dir):
    m = json.loads((demo_dir / "metrics.json").read_text())
    assert all(s["status"] == "ok" for s in m["stage_status"]), m["stage_status"]
    assert set(m["stages"]) == {"survey", "stitch", "terrain", "detect", "plan", "drive", "land", "score"}
    assert m["scored"] and (demo_dir / "survey" / "truth" / "scene.json").is_file()
    # the driven path is valid against the simulator's true hazards
    assert m["path"]["planner"] == "visibility" and m["path"]["valid"] and m["path"]["hazard_cells_crossed"] == 0
    assert m["detection"]["start_error_m"] < 0.03 and m["detection"]["goal_error_m"] < 0.03
    assert m["terrain"]["rmse_flat_m"] < 0.02 and m["terrain"]["hazard_recall"] > 0.6
    # the UGV drives on its estimated pose; the error is measured on its true track
    assert m["ugv"]["reached_goal"] and m["ugv"]["rms_cross_track_m"] < 0.03
    assert m["ugv"]["estimated"]["reached_goal"] and m["ugv"]["marker_fixes_accepted"] > 0
    assert m["landing"]["success"] and m["landing"]["error_m"] < 0.05
    by_name = {p["planner"]: p for p in m["planners"]}
    assert {"astar", "dijkstra", "thetastar", "visibility", "prm", "rrtstar", "dp", "image"} <= set(by_name)
    # an any-angle shortest path is no longer than the 8-connected grid path
    assert by_name["visibility"]["length_m"] <= by_name["astar"]["length_m"] + 1e-6


def test_demo_exports_read_back(demo_dir):
    gj = json.loads((demo_dir / "path.geojson").read_text())
    assert gj["features"][0]["geometry"]["type"] == "LineString"
    plan = json.loads((demo_dir / "path.plan").read_text())
    assert plan["fileType"] == "Plan" and all(it["command"] == 16 for it in plan["mission"]["items"])
    csv = (demo_dir / "path.csv").read_text().splitlines()
    assert csv[0].startswith("index,x_m,y_m") and len(csv) == len(plan["mission"]["items"]) + 1
    from heteronav.mapping.terrain import TerrainMap

    tm = TerrainMap.load_npz(demo_dir / "terrain.npz")
    assert np.isfinite(tm.elevation).mean() > 0.9


def test_report_loads_in_a_real_browser_and_shows_its_figures(demo_dir, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("Chromium is not installed (apt-get install chromium); .ci/run installs it")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]
    url = (demo_dir / "report.html").resolve().as_uri()
    res = subprocess.run([browser, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    dom = res.stdout
    assert "<title>heteronav mission report</title>" in dom
    # the page's own script counts the figures that decoded
    assert "data-figures-loaded" in dom
    loaded = int(dom.split('data-figures-loaded="')[1].split('"')[0])
    total = int(dom.split('data-figures-total="')[1].split('"')[0])
    assert total >= 7 and loaded == total
    shot = tmp_path / "report.png"
    subprocess.run([browser, *flags, "--window-size=1200,3000", f"--screenshot={shot}", url], capture_output=True,
                   timeout=120)
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.std() > 20, "the screenshot is blank"
