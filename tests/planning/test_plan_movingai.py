import json

import numpy as np
import pytest

from heteronav.planning.bench import bench_movingai, bench_movingai_map, find_movingai_maps
from heteronav.planning.mapio import parse_movingai_map, read_movingai_map, read_scenarios


def test_parse_map_text_and_crlf():
    text = "type octile\r\nheight 3\r\nwidth 4\r\nmap\r\n.@TG\r\nS.OW\r\n....\r\n"
    p = parse_movingai_map(text)
    assert p.shape == (3, 4)
    np.testing.assert_array_equal(p, [[1, 0, 0, 1], [1, 1, 0, 0], [1, 1, 1, 1]])


def test_parse_errors():
    with pytest.raises(ValueError, match="not a MovingAI map"):
        parse_movingai_map("hello\n")
    with pytest.raises(ValueError, match="expected 3 rows"):
        parse_movingai_map("type octile\nheight 3\nwidth 2\nmap\n..\n..\n")


def test_read_scenarios_and_errors(tmp_path):
    f = tmp_path / "x.map.scen"
    f.write_text("version 1\n0\tx.map\t4\t3\t1\t2\t3\t0\t2.82842712\n")
    (s,) = read_scenarios(f)
    assert s.start == (2, 1) and s.goal == (0, 3) and s.optimal_length == pytest.approx(2.82842712)
    f.write_text("version 1\n0\tx.map\t4\n")
    with pytest.raises(ValueError, match="line 2"):
        read_scenarios(f)
    with pytest.raises(ValueError, match="no such file"):
        read_movingai_map(tmp_path / "missing.map")


def test_real_maps_read(movingai_dir):
    m = read_movingai_map(movingai_dir / "arena.map")
    assert m.shape == (49, 49)
    boston = read_movingai_map(movingai_dir / "Boston_0_256.map")  # CRLF file
    assert boston.shape == (256, 256)


@pytest.mark.parametrize("planner", ["astar", "dijkstra"])
def test_exact_planners_reproduce_optimal_lengths(movingai_dir, planner):
    """The 5 longest scenarios of every shared map: 0 mismatches at 1e-4."""
    doc = bench_movingai([movingai_dir], planner, limit=5)
    assert len(doc["maps"]) == 7
    for e in doc["maps"]:
        assert e["queries"] == 5
        assert e["mismatches"] == 0, e
        assert e["invalid_paths"] == 0, e
        assert e["max_abs_error"] < 1e-3
    json.dumps(doc)


@pytest.mark.parametrize("planner", ["thetastar", "visibility"])
def test_any_angle_never_longer_than_octile(movingai_dir, planner):
    for name in ("arena.map", "den312d.map", "random512-40-5.map"):
        e = bench_movingai_map(movingai_dir / name, planner, limit=4)
        assert e["mismatches"] == 0 and e["invalid_paths"] == 0, e
        assert 0.85 < e["mean_length_ratio"] <= 1.0 + 1e-9


def test_find_maps_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        find_movingai_maps([tmp_path / "nothing"])
    with pytest.raises(ValueError, match="found no MovingAI"):
        find_movingai_maps([tmp_path])
    (tmp_path / "a.map").write_text("type octile\nheight 1\nwidth 1\nmap\n.\n")
    with pytest.raises(ValueError, match="no scenario file"):
        find_movingai_maps([tmp_path / "a.map"])
