import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry import Pose, rotation_from_rpy, world_from_nadir_camera

floats = st.floats(-10, 10)
angles = st.floats(-3.1, 3.1)


@given(st.tuples(floats, floats, floats), angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=100, deadline=None)
def test_inverse_composes_to_identity(t, r, p, y):
    a = Pose(rotation_from_rpy(r, p, y), np.array(t), "world", "camera")
    ident = a @ a.inverse()
    assert ident.name == "world_from_world"
    assert np.allclose(ident.matrix(), np.eye(4), atol=1e-9)
    pts = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 2.0]])
    assert np.allclose(a.inverse().apply(a.apply(pts)), pts, atol=1e-9)


def test_composition_checks_frames():
    a = Pose(np.eye(3), np.zeros(3), "world", "body")
    b = Pose(np.eye(3), np.zeros(3), "body", "camera")
    assert (a @ b).name == "world_from_camera"
    with pytest.raises(InputError, match="do not chain"):
        b @ a


def test_composition_matches_matrices():
    rng = np.random.default_rng(1)
    a = Pose(rotation_from_rpy(*rng.uniform(-1, 1, 3)), rng.normal(size=3), "world", "body")
    b = Pose(rotation_from_rpy(*rng.uniform(-1, 1, 3)), rng.normal(size=3), "body", "camera")
    assert np.allclose((a @ b).matrix(), a.matrix() @ b.matrix())


def test_rejects_bad_rotation():
    with pytest.raises(InputError, match="rotation"):
        Pose(np.ones((3, 3)), np.zeros(3))
    with pytest.raises(InputError, match=r"translation: expected shape \(3,\)"):
        Pose(np.eye(3), np.zeros(2))


def test_nadir_camera_axes():
    # heading north (yaw 90 deg): image right is east, image down is south, optical axis is down
    pose = world_from_nadir_camera([1.0, 2.0, 5.0], 0.0, 0.0, np.pi / 2)
    R = pose.rotation
    assert np.allclose(R[:, 0], [1, 0, 0], atol=1e-12)
    assert np.allclose(R[:, 1], [0, -1, 0], atol=1e-12)
    assert np.allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    assert pose.name == "world_from_camera"
    # a positive roll in FLU (right wing down) turns the belly, and the optical axis, to body left (west)
    tilted = world_from_nadir_camera([0, 0, 5], 0.1, 0.0, np.pi / 2)
    assert tilted.rotation[0, 2] < 0
