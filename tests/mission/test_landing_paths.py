"""UGV paths for the landing evaluation."""

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.mission.landing.world import (
    WEAVE_AMPLITUDE_RAD, hazard_clearance_m, path_poses, random_ugv_motion,
)
from heteronav.sim.scene import LABELS


def test_straight_path_is_straight_at_constant_speed(lab_scene):
    m = random_ugv_motion(lab_scene, "straight", 0.3, 5.0, 1)
    d = np.diff(m.pose[:, :2], axis=0)
    speed = np.linalg.norm(d, axis=1) / np.diff(m.t_s)
    assert np.allclose(speed, 0.3, rtol=1e-6)
    assert np.ptp(np.arctan2(d[:, 1], d[:, 0])) < 1e-9
    assert np.allclose(m.pose[:, 2], m.pose[0, 2])


def test_curved_path_swings_its_heading_and_keeps_the_tangent():
    p = path_poses("curved", [0, 0], 0.0, 4.0, 0.01)
    assert np.ptp(p[:, 2]) == pytest.approx(2 * WEAVE_AMPLITUDE_RAD, rel=0.01)
    d = np.diff(p[:, :2], axis=0)
    tangent = np.arctan2(d[:, 1], d[:, 0])
    assert np.allclose(tangent, 0.5 * (p[1:, 2] + p[:-1, 2]), atol=1e-9)


@pytest.mark.parametrize("kind", ["straight", "curved"])
def test_paths_keep_clear_of_true_obstacles(lab_scene, kind):
    spec = lab_scene.truth.ugv.spec
    labels = lab_scene.truth.labels
    for seed in range(5):
        m = random_ugv_motion(lab_scene, kind, 0.4, 10.0, seed)
        x0, x1, y0, y1 = lab_scene.grid.extent_xy
        inside = m.pose[(m.pose[:, 0] > x0) & (m.pose[:, 0] < x1) & (m.pose[:, 1] > y0) & (m.pose[:, 1] < y1)]
        # Independent check: no box or wall cell under the UGV's footprint circle.
        rr, cc = np.nonzero(np.isin(labels, [LABELS["box"], LABELS["wall"]]))
        obstacles = lab_scene.grid.cell_to_world(np.column_stack([rr, cc])[::25])
        radius = 0.5 * np.hypot(spec.length_m, spec.width_m)
        for p in inside[::10]:
            assert np.min(np.hypot(*(obstacles - p[:2]).T)) > radius


def test_parked_ugv_and_errors(lab_scene):
    m = random_ugv_motion(lab_scene, "straight", 0.0, 3.0, 2)
    assert np.allclose(m.pose[0], m.pose[-1]) and np.allclose(m.velocity_at(1.0), 0)
    assert hazard_clearance_m(lab_scene).shape == lab_scene.grid.shape
    with pytest.raises(InputError, match="path: expected one of"):
        random_ugv_motion(lab_scene, "zigzag", 0.3, 3.0, 0)
    with pytest.raises(InputError, match="speed_m_s"):
        random_ugv_motion(lab_scene, "straight", -0.1, 3.0, 0)
