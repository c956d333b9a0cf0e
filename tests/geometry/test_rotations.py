import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry import rot_x, rot_y, rot_z, rotation_from_rpy, rpy_from_rotation, wrap_angle

angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
pitch = st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3)


@given(angle, pitch, angle)
@settings(max_examples=200, deadline=None)
def test_rpy_round_trip(roll, p, yaw):
    R = rotation_from_rpy(roll, p, yaw)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    r2, p2, y2 = rpy_from_rotation(R)
    assert np.allclose(rotation_from_rpy(r2, p2, y2), R, atol=1e-9)
    assert np.isclose(wrap_angle(r2 - roll), 0, atol=1e-6)
    assert np.isclose(p2, p, atol=1e-6)
    assert np.isclose(wrap_angle(y2 - yaw), 0, atol=1e-6)


def test_zyx_order_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    for _ in range(20):
        r, p, y = rng.uniform(-1.5, 1.5, 3)
        ours = rotation_from_rpy(r, p, y)
        ref = Rotation.from_euler("ZYX", [y, p, r]).as_matrix()  # intrinsic Z-Y'-X''
        assert np.allclose(ours, ref, atol=1e-12)


def test_elementary_rotations_turn_axes_counterclockwise():
    assert np.allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0])


def test_gimbal_lock_still_round_trips():
    R = rotation_from_rpy(0.3, np.pi / 2, 0.2)
    assert np.allclose(rotation_from_rpy(*rpy_from_rotation(R)), R, atol=1e-9)


def test_rejects_non_rotation():
    with pytest.raises(InputError, match="R: expected a proper rotation"):
        rpy_from_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match=r"R: expected shape \(3, 3\)"):
        rpy_from_rotation(np.eye(2))


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(a > -np.pi) and np.all(a <= np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
