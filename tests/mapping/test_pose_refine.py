"""Hybrid stitching's pose refinement, on synthetic planar scenes with exact truth."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scipy.spatial.transform import Rotation

from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import world_from_nadir_camera
from heteronav.mapping.frames import TelemetrySigma
from heteronav.mapping.pose_refine import ground_from_pose, refine_poses
from heteronav.mapping.register import PairMatch, RegistrationConfig, shift_m

CAM = Camera.from_fov(480, 360, 60.0)


def _apply(G, uv):
    p = np.c_[uv, np.ones(len(uv))] @ G.T
    return p[:, :2] / p[:, 2:3]


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-5, 5), y=st.floats(-5, 5), h=st.floats(1.0, 30.0), roll=st.floats(-0.2, 0.2),
       pitch=st.floats(-0.2, 0.2), yaw=st.floats(-3.1, 3.1), z=st.floats(-0.5, 0.5))
def test_ground_from_pose_inverts_the_camera_projection(x, y, h, roll, pitch, yaw, z):
    """Pixels of ground points projected by the camera model come back to those points."""
    pose = world_from_nadir_camera([x, y, z + h], roll, pitch, yaw)
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [CAM.width - 1, CAM.height - 1], (20, 2))
    # independent: back-project each pixel's ray to the plane z with the camera's own unproject
    rays = CAM.unproject(pose, uv, np.ones(len(uv))) - pose.translation
    lam = (z - pose.translation[2]) / rays[:, 2]
    truth = pose.translation[:2] + lam[:, None] * rays[:, :2]
    G = ground_from_pose(CAM.K, pose.rotation, pose.translation, z)
    np.testing.assert_allclose(_apply(G, uv), truth, atol=1e-6 * h)


def _survey(rng, n_rows=2, n_cols=4, h=10.0, spacing=3.0):
    poses = []
    for r in range(n_rows):
        for c in range(n_cols):
            poses.append(world_from_nadir_camera([c * spacing, r * spacing, h], *rng.normal(0, 0.01, 2), 0.1))
    return poses


def _matches(poses, rng, noise_px):
    """Exact plane-induced matches between every overlapping pair (plus pixel noise)."""
    pairs = []
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            Gi = ground_from_pose(CAM.K, poses[i].rotation, poses[i].translation, 0.0)
            Gj = ground_from_pose(CAM.K, poses[j].rotation, poses[j].translation, 0.0)
            uv_i = rng.uniform([0, 0], [CAM.width - 1, CAM.height - 1], (400, 2))
            uv_j = _apply(np.linalg.inv(Gj) @ Gi, uv_i)
            ok = (uv_j[:, 0] >= 0) & (uv_j[:, 0] < CAM.width) & (uv_j[:, 1] >= 0) & (uv_j[:, 1] < CAM.height)
            if ok.sum() < 40:
                continue
            pairs.append(PairMatch(i, j, np.eye(3), uv_i[ok] + rng.normal(0, noise_px, (ok.sum(), 2)),
                                   uv_j[ok] + rng.normal(0, noise_px, (ok.sum(), 2)), int(ok.sum())))
    return pairs


def _tilted(poses, rng, sigma_deg, zero_mean_tilt):
    """Telemetry attitudes: the truth turned by a random world-frame rotation vector per frame."""
    w = rng.normal(0, np.deg2rad(sigma_deg), (len(poses), 3))
    if zero_mean_tilt:
        w[:, :2] -= w[:, :2].mean(0)
    return [type(p)(Rotation.from_rotvec(wk).as_matrix() @ p.rotation, p.translation.copy(), p.to_frame,
                    p.from_frame) for p, wk in zip(poses, w)], w


class _F:  # shift_m needs only the frame's camera
    camera = CAM


def _refine_survey(seed, zero_mean_tilt):
    rng = np.random.default_rng(seed)
    truth = _survey(rng)
    noisy, w = _tilted(truth, rng, 2.0, zero_mean_tilt)
    pairs = _matches(truth, rng, 0.3)
    G = refine_poses({k: CAM.K for k in range(len(truth))}, dict(enumerate(noisy)), pairs,
                     TelemetrySigma(0.0, 0.0, 2.0), feature_sigma_px=0.3, rng=seed)

    def err(k, Gk):
        return shift_m(Gk, ground_from_pose(CAM.K, truth[k].rotation, truth[k].translation, 0.0), _F)

    before = [err(k, ground_from_pose(CAM.K, p.rotation, p.translation, 0.0)) for k, p in enumerate(noisy)]
    return np.array(before), np.array([err(k, G[k]) for k in range(len(truth))]), w


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_matches_recover_each_frames_tilt_relative_to_the_group(seed):
    """Flat scene, exact centres, 2 deg attitude errors whose mean tilt is zero: the matches fix
    every frame (tilts relative to the group, and every yaw)."""
    before, after, _ = _refine_survey(seed, zero_mean_tilt=True)
    assert np.median(before) > 0.2  # 2 deg at 10 m: tens of centimetres
    assert after.max() < 0.05 * np.median(before)


def test_the_group_mean_tilt_stays_with_the_telemetry():
    """The mean tilt error is not corrected (relief makes it unreliable): what is left after the
    refinement is about the common tilt's ground shift, H tan(mean tilt)."""
    before, after, w = _refine_survey(4, zero_mean_tilt=False)
    common = 10.0 * np.tan(np.linalg.norm(w[:, :2].mean(0)))
    assert common > 0.05
    assert after.max() < np.median(before)
    assert np.median(after) == pytest.approx(common, rel=0.5)


def test_pose_model_is_an_option_with_a_clear_error():
    assert RegistrationConfig().hybrid_model == "pose"
    assert RegistrationConfig(hybrid_model="homography").hybrid_model == "homography"
    with pytest.raises(Exception, match="hybrid_model"):
        RegistrationConfig(hybrid_model="affine")


def test_analytic_jacobian_reaches_the_finite_difference_solution():
    """The chain-rule Jacobian and scipy's finite differences converge to the same poses."""
    rng = np.random.default_rng(5)
    truth = _survey(rng, n_rows=2, n_cols=2)
    noisy, _ = _tilted(truth, rng, 1.0, zero_mean_tilt=False)
    pairs = _matches(truth, rng, 0.5)
    args = ({k: CAM.K for k in range(len(truth))}, dict(enumerate(noisy)), pairs, TelemetrySigma(0.05, 0.02, 1.0))
    a = refine_poses(*args, feature_sigma_px=0.5, rng=0)
    b = refine_poses(*args, feature_sigma_px=0.5, rng=0, jacobian="numeric")
    for k in a:
        assert shift_m(a[k], b[k], _F) < 1e-4  # metres at 10 m altitude
    with pytest.raises(Exception, match="jacobian"):
        refine_poses(*args, jacobian="magic")


@pytest.mark.parametrize("sparse", [False, True])
def test_gross_outlier_matches_are_trimmed(monkeypatch, sparse):
    """20 % of matches swapped for random pixels: the trimmed rounds still recover every frame
    (on the dense exact solver, and on the sparse Levenberg-Marquardt path used for large surveys)."""
    import heteronav.mapping.pose_refine as pr

    monkeypatch.setattr(pr, "DENSE_MAX_PARAMS", 0 if sparse else 10**6)
    rng = np.random.default_rng(11)
    truth = _survey(rng, n_rows=3, n_cols=5)
    noisy, _ = _tilted(truth, rng, 1.0, zero_mean_tilt=True)
    pairs = []
    for p in _matches(truth, rng, 0.3):
        bad = rng.random(len(p.uv_j)) < 0.2
        uv_j = p.uv_j.copy()
        uv_j[bad] = rng.uniform([0, 0], [CAM.width - 1, CAM.height - 1], (int(bad.sum()), 2))
        pairs.append(PairMatch(p.i, p.j, p.H_i_from_j, p.uv_i, uv_j, p.n_matches))
    G = refine_poses({k: CAM.K for k in range(len(truth))}, dict(enumerate(noisy)), pairs,
                     TelemetrySigma(0.0, 0.0, 1.0), feature_sigma_px=0.3, rng=0)
    err = [shift_m(G[k], ground_from_pose(CAM.K, t.rotation, t.translation, 0.0), _F) for k, t in enumerate(truth)]
    assert max(err) < 0.05  # metres at 10 m; 1 deg untreated is ~17 cm


def test_sparse_levenberg_marquardt_reaches_the_dense_exact_solution(monkeypatch):
    """Large groups' sparse normal-equation steps land where the dense exact trust-region solve does."""
    import heteronav.mapping.pose_refine as pr

    rng = np.random.default_rng(8)
    truth = _survey(rng, n_rows=2, n_cols=4)
    noisy, _ = _tilted(truth, rng, 1.5, zero_mean_tilt=False)
    pairs = _matches(truth, rng, 0.4)
    args = ({k: CAM.K for k in range(len(truth))}, dict(enumerate(noisy)), pairs, TelemetrySigma(0.05, 0.02, 1.5))
    dense = refine_poses(*args, feature_sigma_px=0.4, rng=0)
    monkeypatch.setattr(pr, "DENSE_MAX_PARAMS", 0)
    sparse = refine_poses(*args, feature_sigma_px=0.4, rng=0)
    for k in dense:
        assert shift_m(dense[k], sparse[k], _F) < 1e-4  # metres at 10 m altitude


def test_sparse_levenberg_marquardt_solves_a_linear_least_squares_problem():
    """On a linear problem the answer is the normal equations' (an independent dense solve)."""
    from scipy import sparse

    from heteronav.mapping.pose_refine import sparse_levenberg_marquardt

    rng = np.random.default_rng(2)
    A = sparse.random(200, 30, density=0.1, random_state=3, format="csr") + sparse.eye(200, 30)
    b = rng.normal(size=200)
    x = sparse_levenberg_marquardt(lambda x: A @ x - b, lambda x: A, np.zeros(30), 50)
    ref = np.linalg.lstsq(A.toarray(), b, rcond=None)[0]
    np.testing.assert_allclose(x, ref, atol=1e-6)


def test_normal_equations_equal_the_jacobians_products():
    """The sparse path's normal equations, assembled pair by pair without the Jacobian, are J^T J
    and J^T r of the explicit Jacobian; that Jacobian matches central differences of the residuals."""
    from heteronav.mapping.pose_refine import _Problem

    rng = np.random.default_rng(4)
    truth = _survey(rng, n_rows=2, n_cols=3)
    noisy, _ = _tilted(truth, rng, 1.0, zero_mean_tilt=False)
    pairs = _matches(truth, rng, 0.3)[:5]
    F = len(noisy)
    pf = np.array([(p.i, p.j) for p in pairs])
    blk = np.concatenate([np.full(20, b) for b in range(len(pairs))])
    ui = np.concatenate([p.uv_i[:20] for p in pairs])
    uj = np.concatenate([p.uv_j[:20] for p in pairs])
    prob = _Problem(np.stack([CAM.K] * F), np.stack([p.rotation for p in noisy]),
                    np.stack([p.translation for p in noisy]), 0.0, pf, np.array([50.0, 50, 50, 10, 10, 20]), 900.0)
    prob.set_matches(blk, ui, uj, np.full(len(blk), 2.0))
    x = rng.normal(0, 1e-3, 6 * F)
    J = prob.jacobian(x).toarray()
    r = prob.residuals(x)
    S, U, g = prob.normal(x)
    np.testing.assert_allclose(S.toarray() + U @ U.T, J.T @ J, rtol=1e-9, atol=1e-9 * np.abs(J.T @ J).max())
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-9, atol=1e-9 * np.abs(J.T @ r).max())
    h = 1e-6
    num = np.stack([(prob.residuals(x + h * e) - prob.residuals(x - h * e)) / (2 * h) for e in np.eye(6 * F)], 1)
    np.testing.assert_allclose(J, num, rtol=1e-4, atol=1e-4 * np.abs(num).max())
