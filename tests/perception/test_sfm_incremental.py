from pathlib import Path

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.perception.sfm import read_temple_par, rotation_error_deg
from heteronav.perception.sfm_incremental import (IncrementalConfig, build_tracks, evaluate_against, incremental_sfm,
                                                  reconstruct, triangulate_multiview, umeyama)

TEMPLE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "sfm" / "templeSparseRing"
needs_temple = pytest.mark.skipif(not TEMPLE.is_dir(), reason="../shared/data/sfm/templeSparseRing is not present")

K = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])


def _look_at(centre, target=np.zeros(3), up=np.array([0, 0, 1.0])):
    """camera_from_world (R, t) of a camera at ``centre`` looking at ``target`` (OpenCV frame)."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ centre


def _scene(rng, n_views=7, n_points=300, noise_px=0.2):
    """Cameras on an arc around a point cloud; every camera sees every point (shuffled keypoint order)."""
    X = rng.uniform(-1, 1, (n_points, 3))
    angles = np.deg2rad(np.linspace(0, 90, n_views))
    poses = [_look_at(6 * np.array([np.cos(a), np.sin(a), 0.3])) for a in angles]
    keypoints, index = [], []
    for R, t in poses:
        p = (X @ R.T + t) @ K.T
        uv = p[:, :2] / p[:, 2:] + rng.normal(0, noise_px, (n_points, 2))
        perm = rng.permutation(n_points)           # keypoint k of this view is point perm[k]
        keypoints.append(uv[perm])
        index.append(np.argsort(perm))              # point j is keypoint index[j]
    matches = {(i, j): np.c_[index[i], index[j]] for i in range(n_views) for j in range(i + 1, n_views)}
    return X, poses, keypoints, matches


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3))
    R, _ = _look_at(np.array([1.0, 2.0, 0.5]))
    s, R2, t2 = umeyama(A, 2.5 * A @ R.T + [1, -2, 3])
    assert abs(s - 2.5) < 1e-9 and rotation_error_deg(R2, R) < 1e-6 and np.allclose(t2, [1, -2, 3])


def test_multiview_triangulation_is_exact():
    X = np.array([0.2, -0.1, 0.4])
    Ps, uv = [], []
    for c in ([5, 0, 0], [0, 5, 0], [4, 4, 1]):
        R, t = _look_at(np.array(c, float))
        P = K @ np.c_[R, t]
        p = P @ np.r_[X, 1]
        Ps.append(P)
        uv.append(p[:2] / p[2])
    assert np.allclose(triangulate_multiview(np.array(Ps), np.array(uv)), X, atol=1e-9)


def test_tracks_join_chains_and_drop_conflicts():
    m = {(0, 1): np.array([[0, 0], [1, 1]]), (1, 2): np.array([[0, 5], [1, 6]]), (0, 2): np.array([[1, 7]])}
    tracks = build_tracks([2, 2, 8], m)
    assert {0: 0, 1: 0, 2: 5} in tracks          # chained across three views
    assert all(1 not in tr.values() or tr.get(0) != 1 for tr in tracks)  # kp 1 of view 0 reaches 6 and 7 in view 2


def test_synthetic_scene_recovers_all_cameras():
    rng = np.random.default_rng(1)
    X, poses, kps, matches = _scene(rng)
    r = reconstruct(kps, matches, np.repeat(K[None], len(kps), 0), rng=0)
    assert r.registered.all(), [s.reason for s in r.status]
    assert r.reproj_px < 0.35
    e = evaluate_against(r, np.array([p[0] for p in poses]), np.array([p[1] for p in poses]))
    assert e["registered"] == 7
    assert e["centre_err_max"] < 0.01     # camera distance 6: below 0.2 %
    assert e["rot_err_deg_max"] < 0.1
    assert r.points.shape[1] == 3 and r.obs_uv.shape == (len(r.obs_view), 2)


def test_view_without_overlap_is_reported_unregistered():
    rng = np.random.default_rng(2)
    X, poses, kps, matches = _scene(rng, n_views=6)
    kps.append(rng.uniform(0, 640, (300, 2)))            # a seventh view of something else
    matches.update({(i, 6): np.c_[np.arange(50), rng.permutation(300)[:50]] for i in range(6)})  # random matches
    r = reconstruct(kps, matches, np.repeat(K[None], 7, 0), rng=0)
    assert r.registered[:6].all()
    assert not r.status[6].registered
    assert "no verified matches" in r.status[6].reason
    assert np.isnan(r.R[6]).all() and np.isnan(r.centres()[6]).all()


def test_reconstruct_rejects_bad_input():
    with pytest.raises(InputError, match="keypoints"):
        reconstruct([np.zeros((3, 2))], {}, np.eye(3)[None])
    with pytest.raises(InputError, match="Ks"):
        reconstruct([np.zeros((3, 2))] * 2, {}, np.eye(3))
    with pytest.raises(InputError, match="no pair"):
        reconstruct([np.zeros((3, 2))] * 2, {}, np.repeat(np.eye(3)[None], 2, 0))


@needs_temple
def test_temple_consecutive_views_align_with_the_calibration():
    from heteronav.io.atomic import read_image

    par = read_temple_par(TEMPLE / "templeSR_par.txt")
    names = sorted(par)[5:10]                       # 0006-0010: one arc of the ring, 23 deg apart
    r = incremental_sfm([read_image(TEMPLE / n) for n in names], np.array([par[n][0] for n in names]), rng=0,
                        config=IncrementalConfig())
    e = evaluate_against(r, np.array([par[n][1] for n in names]), np.array([par[n][2] for n in names]))
    assert e["registered"] == 5, [s.reason for s in r.status]
    assert r.reproj_px < 0.5
    assert e["centre_err_max"] < 0.01                # metres; cameras are ~0.6 m from the temple
    assert e["rot_err_deg_max"] < 3.0


def test_view_with_too_few_3d_points_for_pnp_is_placed_by_relative_pose():
    rng = np.random.default_rng(3)
    poses = [_look_at(6 * np.array([np.cos(a), np.sin(a), 0.3])) for a in np.deg2rad([0, 30, 60])]
    A, B, C = rng.uniform(-1, 1, (200, 3)), rng.uniform(-1, 1, (200, 3)), rng.uniform(-1, 1, (8, 3))
    seen = [np.r_[A, C], np.r_[A, B, C], np.r_[B, C]]      # only the 8 points of C are in all three views
    kps = []
    for (R, t), X in zip(poses, seen):
        p = (X @ R.T + t) @ K.T
        kps.append(p[:, :2] / p[:, 2:] + rng.normal(0, 0.1, (len(X), 2)))
    c0, c1, c2 = np.arange(200, 208), np.arange(400, 408), np.arange(200, 208)
    matches = {(0, 1): np.r_[np.c_[np.arange(200), np.arange(200)], np.c_[c0, c1]],
               (1, 2): np.r_[np.c_[np.arange(200, 400), np.arange(200)], np.c_[c1, c2]],
               (0, 2): np.c_[c0, c2]}
    r = reconstruct(kps, matches, np.repeat(K[None], 3, 0), rng=0)
    assert r.registered.all(), [s.reason for s in r.status]
    assert sorted(s.reason for s in r.status) == ["initial pair", "initial pair", "relative pose + scale"]
    e = evaluate_against(r, np.array([p[0] for p in poses]), np.array([p[1] for p in poses]))
    # loose: the two halves are tied by only 8 tracks, and the trf/lsmr BA converges slowly along that
    # weak direction (about 2000 evaluations reach 2 mm / 0.08 deg; the default 200 stop near 8 cm / 1.5 deg)
    assert r.reproj_px < 0.2
    assert e["centre_err_max"] < 0.12 and e["rot_err_deg_max"] < 2.0   # 2 % of the 6 m camera distance
