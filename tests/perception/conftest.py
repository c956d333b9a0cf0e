"""Fixtures for the stereo tests: a synthetic pair with exact disparity, and Middlebury crops."""

from __future__ import annotations

import numpy as np
import pytest


def _texture(rng, h, w):
    """Random texture with structure at several scales, uint8."""
    import cv2

    img = np.zeros((h, w), np.float32)
    for sigma, amp in ((0.0, 40.0), (1.5, 60.0), (4.0, 60.0)):
        n = rng.normal(0.0, 1.0, (h, w)).astype(np.float32)
        if sigma:
            n = cv2.GaussianBlur(n, (0, 0), sigma)
            n /= n.std() + 1e-6
        img += amp * n
    return np.clip(128 + img, 0, 255)


@pytest.fixture(scope="session")
def planes_pair():
    """A rectified grey pair of two fronto-parallel planes (disparity 6 left part, 11 right part).

    Built by sampling one wide texture: left(u) = T(u + off), right(u) = T(u + off - d(u)) with
    the foreground occluding the background. Returns (left, right, gt) with gt NaN where occluded.
    """
    rng = np.random.default_rng(7)
    h, w = 60, 120
    tex = _texture(rng, h, w + 40)
    left = np.empty((h, w), np.float32)
    right = np.empty((h, w), np.float32)
    gt = np.where(np.arange(w) < 60, 6.0, 11.0).astype(np.float32)
    gt = np.tile(gt, (h, 1))
    # Left image: texture at columns u + 20; right image: the scene shifted by the disparity.
    left[:] = tex[:, 20:20 + w]
    # Right pixel x sees the surface point whose left column u satisfies u - d(u) = x (take the nearest, i.e.
    # the largest disparity when two surfaces compete).
    best = np.full(w, -1.0)
    for u in range(w):
        x = u - int(gt[0, u])
        if 0 <= x < w and gt[0, u] > best[x]:
            best[x] = gt[0, u]
            right[:, x] = left[:, u]
    for x in range(w):  # right columns no left pixel maps to: the background's texture continues
        if best[x] < 0:
            right[:, x] = tex[:, 20 + x + 6]
    occluded = np.zeros(w, bool)
    for u in range(w):
        x = u - int(gt[0, u])
        occluded[u] = not (0 <= x < w) or best[x] != gt[0, u]
    gt_valid = gt.copy()
    gt_valid[:, occluded] = np.nan
    return left.astype(np.uint8), right.astype(np.uint8), gt_valid


@pytest.fixture(scope="session")
def tsukuba(shared_data):
    from heteronav.perception.evaluate import load_scene_dir

    return load_scene_dir(shared_data / "stereo" / "tsukuba")
