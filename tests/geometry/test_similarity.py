import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heteronav.errors import InputError
from heteronav.geometry.rotations import rotation_from_rpy
from heteronav.geometry.similarity import similarity_matrix, umeyama


def test_umeyama_recovers_a_3d_similarity():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(10, 3))
    R = rotation_from_rpy(0.3, -0.2, 1.1)
    s, R2, t2 = umeyama(A, 2.5 * A @ R.T + [1, -2, 3])
    assert s == pytest.approx(2.5) and np.allclose(R2, R) and np.allclose(t2, [1, -2, 3])


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(0.1, 10.0), st.integers(0, 10_000))
def test_2d_similarity_round_trip_and_no_reflection(angle, scale, seed):
    rng = np.random.default_rng(seed)
    src = rng.uniform(-5, 5, (6, 2))
    c, s_ = np.cos(angle), np.sin(angle)
    dst = scale * src @ np.array([[c, -s_], [s_, c]]).T + [3.0, -1.0]
    S = similarity_matrix(src, dst)
    assert np.allclose((np.c_[src, np.ones(6)] @ S.T)[:, :2], dst, atol=1e-8)
    # a mirrored target is fitted by a rotation, never a reflection
    s2, R2, _ = umeyama(src, dst * [1, -1])
    assert np.linalg.det(R2) == pytest.approx(1.0)


def test_bad_shapes_are_named():
    with pytest.raises(InputError, match="^src"):
        umeyama(np.zeros((3, 2)), np.zeros((3, 3)))
