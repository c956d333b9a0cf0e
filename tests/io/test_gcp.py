"""gcp_list.txt (OpenDroneMap's ground control format): reading, writing, and the named per-line errors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.io.gcp import format_gcp_list, parse_gcp_list, read_gcp_list, stated_gcp_sigma

TEXT = """LOCAL_ENU
# a comment
0.5 0.5 0.01 100.5 200.25 shot_0000.png gcp_a
0.5 0.5 0.01 300.0 210.0 shot_0001.png gcp_a

2.0 1.5 -0.02 50 60 shot_0001.png gcp_b extra columns ignored
"""


def test_reads_positions_observations_and_names():
    gc = parse_gcp_list(TEXT, sigma_m=0.003, images=["shot_0000.png", "shot_0001.png"])
    assert gc.names == ("gcp_a", "gcp_b")
    np.testing.assert_allclose(gc.xyz_m, [[0.5, 0.5, 0.01], [2.0, 1.5, -0.02]])
    assert [(o.gcp, o.image, o.line) for o in gc.observations] == [
        ("gcp_a", "shot_0000.png", 3), ("gcp_a", "shot_0001.png", 4), ("gcp_b", "shot_0001.png", 6)]
    np.testing.assert_allclose(gc.observations[0].uv_px, [100.5, 200.25])
    assert gc.sigma_m == 0.003 and gc.index("gcp_b") == 1


def test_unnamed_points_are_grouped_by_their_coordinates_as_odm_does():
    gc = parse_gcp_list("enu\n1 2 3 10 10 a.png\n1 2 3 20 20 b.png\n4 5 6 30 30 a.png\n")
    assert len(gc) == 2 and [o.gcp for o in gc.observations] == ["gcp_0", "gcp_0", "gcp_1"]


@pytest.mark.parametrize("text, message", [
    ("", "empty"),
    ("EPSG:32632\n1 2 3 4 5 a.png\n", "line 1: coordinate system 'EPSG:32632' is not supported"),
    ("+proj=utm +zone=32 +datum=WGS84\n1 2 3 4 5 a.png\n", "line 1: coordinate system"),
    ("LOCAL_ENU\n1 2 3 4 5\n", "line 2: expected 'geo_x geo_y geo_z im_x im_y image_name"),
    ("LOCAL_ENU\n\n1 2 x 4 5 a.png\n", "line 3: 'x' is not a number"),
    ("LOCAL_ENU\n1 2 nan 4 5 a.png\n", "line 2: coordinates must be finite"),
    ("LOCAL_ENU\n1 2 3 4 5 a.png g\n1 2 3.5 4 5 b.png g\n", "line 3: GCP 'g' given at another position on line 2"),
    ("LOCAL_ENU\n1 2 3 4 5 zzz.png g\n", "line 2: image 'zzz.png' is not in the survey"),
    ("LOCAL_ENU\n# only a comment\n", "no GCP observation"),
    ("EPSG:4326\n10 50 100 4 5 a.png\n", "needs the survey's geodetic home"),
])
def test_bad_input_is_one_line_naming_the_file_and_line(text, message):
    with pytest.raises(InputError) as e:
        parse_gcp_list(text, name="gcp_list.txt", images=["a.png", "b.png"])
    assert str(e.value).startswith("gcp_list.txt") and message in str(e.value) and "\n" not in str(e.value)


def test_wgs84_points_are_converted_to_the_surveys_local_frame():
    home = (47.0, 8.0, 400.0)
    # 1e-5 deg of latitude north and of longitude east of the home, 0.5 m above it
    dlat, dlon = 1e-5, 1e-5
    gc = parse_gcp_list(f"EPSG:4326\n{8.0 + dlon} {47.0 + dlat} 400.5 10 10 a.png p\n", home_llh=home)
    # independent check: a local spherical approximation (R = WGS84's radii of curvature at 47 deg)
    a, e2 = 6378137.0, 6.69437999014e-3
    s = np.sin(np.deg2rad(47.0))
    n_r = a / np.sqrt(1 - e2 * s * s)
    m_r = a * (1 - e2) / (1 - e2 * s * s) ** 1.5
    east, north = np.deg2rad(dlon) * n_r * np.cos(np.deg2rad(47.0)), np.deg2rad(dlat) * m_r
    np.testing.assert_allclose(gc.xyz_m[0], [east, north, 0.5], atol=2e-3)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-50, 50)), min_size=1, max_size=6),
       st.integers(0, 1000))
def test_written_lists_read_back(points, seed):
    rng = np.random.default_rng(seed)
    P = np.round(np.array(points, float), 4)
    names = [f"g{k}" for k in range(len(P))]
    obs = [(g, f"shot_{int(rng.integers(0, 9))}.png", *np.round(rng.uniform(0, 900, 2), 3)) for g in range(len(P))
           for _ in range(int(rng.integers(1, 4)))]
    gc = parse_gcp_list(format_gcp_list(names, P, obs))
    assert gc.names == tuple(names)
    np.testing.assert_allclose(gc.xyz_m, P, atol=1e-4)
    assert [(gc.names.index(o.gcp), o.image) for o in gc.observations] == [(g, im) for g, im, _, _ in obs]
    np.testing.assert_allclose([o.uv_px for o in gc.observations], [(u, v) for _, _, u, v in obs], atol=1e-3)


def test_read_from_a_file_and_the_stated_sigma(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text(TEXT)
    gc = read_gcp_list(f, sigma_m=stated_gcp_sigma({"gcp_sigma_m": 0.005}))
    assert len(gc) == 2 and gc.sigma_m == 0.005 and gc.source == str(f)
    assert stated_gcp_sigma({}) == 0.01
    with pytest.raises(InputError, match="^team.json: gcp_sigma_m"):
        stated_gcp_sigma({"gcp_sigma_m": -1})
    with pytest.raises(InputError, match="^--gcp x: no such file"):
        read_gcp_list(tmp_path / "none.txt", name="--gcp x")


def test_the_mission_accepts_the_team_files_gcp_sigma():
    from heteronav.mission.config import team_overrides

    assert team_overrides({"gcp_sigma_m": 0.003, "ground_level": True, "sensors": {"gps_sigma_m": 0.02}}) == {
        "sensors": {"gps_sigma_m": 0.02}}
    with pytest.raises(InputError, match="^team.json: unknown section 'gcp_sigma'"):
        team_overrides({"gcp_sigma": 0.003})
