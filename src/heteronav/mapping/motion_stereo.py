"""Depth from one moving camera: motion stereo on ordinary survey shots -> terrain map.

The default path, per pair of shots (and why):

1. **Pairs from the telemetry footprints** (:func:`select_pairs`): two shots pair when their
   ground footprints (at ``ground_z_m``) overlap by at least ``min_overlap`` of a footprint and
   their baseline-to-height ratio lies in ``[min_b_over_h, max_b_over_h]``; each shot keeps its
   ``max_partners`` best partners (ratio nearest ``target_b_over_h``). A short baseline makes
   depth noisy (``sigma_Z = Z^2 sigma_d / (f B)``), a long one leaves little overlap and strong
   perspective change. Every candidate with some overlap that fails says why.
2. **Relative pose from features** (:func:`relative_pose`): SIFT matches (ratio test), pixels
   undistorted with the real lens model, five-point essential matrix in RANSAC
   (``cv2.findEssentialMat``), ``cv2.recoverPose``. The telemetry is the prior and the check: the
   rotation and the baseline direction must agree with it within 5 stated sigmas, or the pair is
   dropped with its reason. Features fix the relative rotation to a few hundredths of a degree,
   which rectification needs (1 deg of telemetry attitude error is about 15 px of epipolar error).
3. **All shots at once** (:func:`_refine_poses`): rotations averaged over the pairs
   (:func:`average_rotations`), then the centres block-adjusted on the pairs' feature tracks with
   the telemetry as priors (:mod:`heteronav.mapping.shot_adjust`), and, with a marker of known
   size seen in two or more shots, the block's scale from it. Each pair takes both poses from the
   block, so its baseline (the depth scale) and its place on the ground agree with its neighbours'
   instead of carrying its own shots' GPS errors. (``MotionStereoConfig(adjust=False)``: each
   pair's scale is its telemetry baseline projected on the features' direction, as before.)
4. **Rectify with the lens model** (:mod:`heteronav.perception.rectify`: ``cv2.stereoRectify``,
   ``initUndistortRectifyMap``), disparity with the stereo module's ``survey`` preset over the
   range the triangulated features span, reproject to 3-D in the reference camera, move to the
   world by its telemetry pose.
5. **Fusion** (:mod:`heteronav.mapping.terrain_build`): each pair's points get the height variance
   ``(Z^2 sigma_d / (f B))^2``; pairs are tied to each other by a least-squares height offset and
   tilt on their overlaps (:func:`~heteronav.mapping.terrain_build.tie_pairs`), then fused with
   inverse-variance weights and an outlier gate into a map with a variance layer.

The block adjustment uses only the pairs whose two-view pose passed the telemetry check, so one
bad pair stays out of it with its reason.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.grid import GridSpec
from heteronav.geometry.pose import Pose
from heteronav.mapping.frames import TelemetrySigma
from heteronav.mapping.terrain import HazardRules, TerrainMap
from heteronav.perception.postprocess import PostProcess
from heteronav.mapping.terrain_build import TerrainBuildConfig, disparity_variance, tie_pairs
from heteronav.progress import ProgressHook

#: Post-processing of motion-stereo disparities: the survey preset's sub-pixel refinement and
#: left-right check, but no hole filling (a filled hole is a guess, and other pairs see the ground).
MATCH_POST = PostProcess(subpixel_window_px=7, fill=False)

def point_stride(pixels: int, max_points: int) -> int:
    """Stride (in each direction) at which a disparity map of ``pixels`` pixels gives at most about
    ``max_points`` points (the terrain's point budget per pair)."""
    return max(int(np.ceil(np.sqrt(int(pixels) / max(int(max_points), 1)))), 1)


def match_post(shape: tuple[int, int], max_points: int) -> PostProcess:
    """:data:`MATCH_POST` with the median and the sub-pixel refinement only on the pixels the points
    keep (:func:`point_stride` for an (H, W) ``shape``): the same values there, a quarter of the cost
    at stride 2. Used by motion stereo and by the terrain stage's rig pairs."""
    return dataclasses.replace(MATCH_POST, stride_px=point_stride(int(shape[0]) * int(shape[1]), max_points))


#: Robust estimator of the essential matrix: OpenCV's USAC with local optimisation
#: (``USAC_ACCURATE``); plain RANSAC returns the best minimal-sample model, 0.28 deg off on a
#: synthetic near-planar pair where this is within 0.1 deg.
ESSENTIAL_METHOD = cv2.USAC_ACCURATE

#: Descriptor matching: FLANN k-d trees from this many keypoints in the second image (brute force
#: below), with this many trees and leaf checks. Brute force took 0.5 s of a pair's 2.4 s at 4000
#: SIFT keypoints a shot; FLANN(4, 32) takes 0.1 s and keeps 99.5 % of the same ratio-test matches
#: (lab layout 0, three pairs).
FLANN_MIN_KEYPOINTS = 500
FLANN_TREES = 4
FLANN_CHECKS = 32

#: Reasons a candidate pair is not used (the per-pair report's ``reason`` field).
REASONS = ("too_little_overlap", "baseline_too_short", "baseline_too_long", "too_few_matches",
           "pose_disagrees_with_telemetry", "no_disparity", "tie_outlier")


@dataclass(frozen=True)
class MotionStereoConfig:
    """Settings of motion stereo.

    Parameters
    ----------
    min_overlap : float
        Least shared share of a footprint for a pair (default 0.5).
    min_b_over_h, max_b_over_h, target_b_over_h : float
        Allowed and preferred baseline-to-height ratios (defaults 0.08, 0.7, 0.25). The upper
        limit lets in the along-track neighbours of the usual 60 % forward overlap (B/H about 0.56
        with a 70 deg camera; at ``min_overlap`` 0.5 a 70 deg camera cannot exceed 0.7): at 0.45
        they were all refused on a field crop, the pairs left shared no tracks, and each pair's
        scale came from its own GNSS baseline alone (flat RMSE 3.79 m; 8.1 cm with them).
    max_partners : int
        Most pairs a shot takes part in (default 3).
    max_features : int
        SIFT keypoints per image (default 4000).
    ratio : float
        Lowe's ratio test (default 0.75).
    ransac_px : float
        Essential-matrix RANSAC threshold [px] (default 1.0).
    min_inliers : int
        Fewest essential-matrix inliers for a pair (default 40).
    gate_sigma : float
        Telemetry check: largest disagreement in stated sigmas (default 5), plus ``gate_floor_deg``.
    gate_floor_deg : float
        Added to the telemetry check's angle gates [deg] (default 1).
    disparity_margin : float
        The disparity search spans the features' depth range (``depth_percentiles`` of those
        within 0.5-2 times their median depth) widened by this fraction (default 0.08).
    depth_percentiles : (float, float)
        Near and far percentiles of the features' depths that bound the disparity search (default
        0.2 and 98). The near one is low because the tops of boxes and walls cover a percent or two
        of a shot: at the 2nd percentile their disparity fell outside the search and the tops of the
        tallest boxes came out unknown.
    adjust : bool
        Bundle-adjust all shots on the pairs' feature tracks with the telemetry as priors
        (:mod:`heteronav.mapping.shot_adjust`) and take every pair's poses from it (default True);
        off, each pair keeps its reference shot's telemetry position and its telemetry baseline, and
        only the rotations are averaged (:func:`average_rotations`).
    adjust_sigma_px, adjust_max_tracks : float, int
        The adjustment's feature error [px] and most tracks (defaults 0.5, 4000).
    level_ground : bool
        The team states that the ground of the area is level on the whole (a lab floor): after the
        block adjustment, fit the ground plane to the adjusted tracks and rotate the whole block
        about the cameras' GPS centroid so that it is level
        (:func:`heteronav.mapping.shot_adjust.level_block`), before any pair is rectified. This
        removes the block's common tilt, the telemetry's mean attitude error, which no image sees
        and which shifts the whole map by flying height x that error. Wrong on a hillside: default
        False (``team.json``'s ``ground_level`` sets it for the terrain stage and the mission).
    level_gate_sigma, level_floor_deg : float
        A fitted tilt beyond ``level_gate_sigma x attitude sigma / sqrt(shots) + level_floor_deg``
        [deg] is not removed (the ground is then not level as stated; defaults 4 and 0.25).
    gcp_sigma_px : float
        Stated error of a ground control point's image position [px] (default 0.5: a detected
        target; use 1-2 for hand-clicked points).
    gcp_gate_px : float
        A GCP observation whose residual exceeds this after the control fit is flagged [px] (default 3).
    min_texture : float
        Least standard deviation of the reference view's grey levels (0-255) over a
        ``texture_window_px`` square around a pixel for its disparity to count (default 1; 0: off).
        Semi-global matching fills a textureless region (a lake, snow, the dark beyond the edge of
        a simulated scene) with disparities propagated from its rims, which are wrong: on the whole
        field the shots at the western line ends, half beyond the scene, put a fake ground 0.75 m
        low there, and the step from it to the real ground made false hazards along the whole
        western edge (hazard precision 0.59). 1 grey level is below any textured ground's (the
        field's grass: 2.5 at the 0.1th percentile) and any camera's noise.
    texture_window_px : int
        Side of that square [px] (default 7, odd).
    tie_gate_sigma : float
        A pair whose height correction from the tie exceeds this many of its prior sigmas (the
        stated altitude error, and the baseline's where the block is not one) is left out of the
        fusion with the reason ``tie_outlier`` (default 5). On the whole field 7 of 457 pairs needed
        1.2-2.2 m against a 0.2 m prior: pairs of shots the block adjustment placed up to 1 m off,
        which the tie can lift but not move sideways.
    rim_percentile : float, optional
        The terrain map's rim rule for motion stereo's maps (it sets the build config's
        ``rim_percentile``: :func:`heteronav.mapping.terrain_build.rim_mask`): a known cell beside a
        hazard whose step exceeds this percentile of the open ground's is a hazard too (default
        99.9; None: off). On twelve fresh lab layouts flown beyond the area (before the whole
        disparity band was kept) it raised hazard recall by 0.019 and lowered precision by 0.032 on
        average; both hazard targets on 9 of 12 layouts with it, 5 without (issue 12; ``benchmarks/results/mapping_single_camera_rim_ablation.md``).
    """

    min_overlap: float = 0.5
    min_b_over_h: float = 0.08
    max_b_over_h: float = 0.7
    target_b_over_h: float = 0.25
    max_partners: int = 3
    max_features: int = 4000
    ratio: float = 0.75
    ransac_px: float = 1.0
    min_inliers: int = 40
    gate_sigma: float = 5.0
    gate_floor_deg: float = 1.0
    disparity_margin: float = 0.08
    depth_percentiles: tuple[float, float] = (0.2, 98.0)
    adjust: bool = True
    adjust_sigma_px: float = 0.5
    adjust_max_tracks: int = 4000
    level_ground: bool = False
    level_gate_sigma: float = 4.0
    level_floor_deg: float = 0.25
    gcp_sigma_px: float = 0.5
    gcp_gate_px: float = 3.0
    min_texture: float = 1.0
    texture_window_px: int = 7
    tie_gate_sigma: float = 5.0
    rim_percentile: float | None = 99.9

    def __post_init__(self) -> None:
        if not self.min_texture >= 0:
            raise InputError(f"min_texture: expected >= 0 grey levels, got {self.min_texture}")
        if int(self.texture_window_px) < 3 or int(self.texture_window_px) % 2 == 0:
            raise InputError(f"texture_window_px: expected an odd size >= 3, got {self.texture_window_px}")
        if not self.tie_gate_sigma > 0:
            raise InputError(f"tie_gate_sigma: expected > 0 prior sigmas, got {self.tie_gate_sigma}")
        if self.rim_percentile is not None:
            in_range("rim_percentile", self.rim_percentile, 0.0, 100.0)
        in_range("min_overlap", self.min_overlap, 0.0, 1.0)
        positive("min_b_over_h", self.min_b_over_h)
        if not self.min_b_over_h < self.max_b_over_h:
            raise InputError(f"max_b_over_h: expected more than min_b_over_h {self.min_b_over_h}, "
                             f"got {self.max_b_over_h}")
        if int(self.max_partners) < 1:
            raise InputError(f"max_partners: expected >= 1, got {self.max_partners}")
        in_range("ratio", self.ratio, 0.0, 1.0, low_open=True, high_open=True)
        positive("ransac_px", self.ransac_px)


@dataclass(frozen=True)
class PairCandidate:
    """A candidate pair of shots ``i < j``: footprint overlap (share of a footprint), baseline [m],
    height above ground [m], and why it is not used (None = selected)."""

    i: int
    j: int
    overlap: float
    baseline_m: float
    height_m: float
    reason: str | None = None
    detail: str = ""

    @property
    def b_over_h(self) -> float:
        return self.baseline_m / max(self.height_m, 1e-9)

    def to_dict(self, names=None) -> dict:
        d = {"i": self.i, "j": self.j, "overlap": round(self.overlap, 4), "baseline_m": round(self.baseline_m, 5),
             "b_over_h": round(self.b_over_h, 4), "reason": self.reason, "detail": self.detail}
        if names is not None:
            d["shots"] = [names[self.i], names[self.j]]
        return d


def footprint(camera: Camera, world_from_camera: Pose, ground_z_m: float = 0.0) -> np.ndarray:
    """(4, 2) ground polygon [m] of the image corners on the plane ``z = ground_z_m`` (ENU)."""
    w, h = camera.width - 1, camera.height - 1
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    from heteronav.geometry.camera import normalized_rays

    rays = world_from_camera.rotation @ normalized_rays(camera.K, camera.dist, corners).T
    c = world_from_camera.translation
    s = (ground_z_m - c[2]) / np.where(np.abs(rays[2]) > 1e-9, rays[2], -1e-9)
    s = np.where(s > 0, s, np.nan)
    return (c[:2, None] + rays[:2] * s).T


def _overlap_share(a: np.ndarray, b: np.ndarray) -> float:
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return 0.0
    ha, hb = cv2.convexHull(a.astype(np.float32)), cv2.convexHull(b.astype(np.float32))
    area = min(cv2.contourArea(ha), cv2.contourArea(hb))
    if area <= 0:
        return 0.0
    # OpenCV's clipping can return 0 for (nearly) coincident polygons, and in one argument order only:
    # take both orders, and count hulls whose vertices all lie on or in the other as overlapping whole
    inter = max(cv2.intersectConvexConvex(ha, hb)[0], cv2.intersectConvexConvex(hb, ha)[0])
    if inter <= 0:
        tol = 1e-4 * np.sqrt(area)
        inside = lambda h, g: all(cv2.pointPolygonTest(g, (float(x), float(y)), True) >= -tol  # noqa: E731
                                  for x, y in h.reshape(-1, 2))
        if inside(ha, hb) or inside(hb, ha):
            inter = area
    return float(inter / area)


#: Stated GPS sigmas by which a pair's telemetry baseline may be wrong when the pair gates are applied
#: (:func:`select_pairs`'s ``position_sigma_m``): two, per shot, so ``2 sqrt(2) sigma`` on a baseline.
GATE_POSITION_SIGMAS = 2.0


def select_pairs(camera: Camera, poses: list[Pose], ground_z_m: float = 0.0,
                 config: MotionStereoConfig | None = None, position_sigma_m: float = 0.0) -> list[PairCandidate]:
    """Candidate pairs from the telemetry footprints; selected ones have ``reason=None``.

    With ``position_sigma_m`` (the telemetry's stated horizontal error [m]) the gates allow for it:
    the footprint overlap is taken with the two shots moved toward each other by up to
    ``GATE_POSITION_SIGMAS sqrt(2) sigma`` together (at most half the baseline), the upper baseline/height
    limit on the baseline shortened by that much (the lower limit stays on the telemetry's baseline:
    a baseline that looks short may be short). Why: at the
    field (0.5 m GNSS, 5.6 m along-track baselines at 60 % forward overlap) the telemetry put a
    pair of true overlap 0.6 at 0.498 and B/H 0.703 (true 0.56); it was refused, and the pit only
    those two shots saw got no depth. A pair let in this way is still checked against its images
    (five-point pose, inliers), and its depth scale comes from the block adjustment, not from the
    telemetry baseline. The reported ``overlap`` and ``baseline_m`` stay the telemetry's.

    Parameters
    ----------
    camera : Camera
    poses : list of Pose
        Telemetry ``world_from_camera`` of each shot.
    ground_z_m : float
        Height of the ground plane the footprints are taken on [m].
    config : MotionStereoConfig, optional

    Returns
    -------
    list of PairCandidate
        Every pair ``i < j`` whose footprints overlap at all: selected (``reason=None``), or with
        the reason it is not (``too_little_overlap``, ``baseline_too_short``,
        ``baseline_too_long``; a pair that passes but is not among either shot's
        ``max_partners`` best is left out of the list).
    """
    cfg = config or MotionStereoConfig()
    if not (np.isfinite(position_sigma_m) and position_sigma_m >= 0):
        raise InputError(f"position_sigma_m: expected a finite value >= 0, got {position_sigma_m}")
    allow = GATE_POSITION_SIGMAS * np.sqrt(2.0) * float(position_sigma_m)
    fps = [footprint(camera, p, ground_z_m) for p in poses]
    ok, bad = [], []
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            ov = _overlap_share(fps[i], fps[j])
            if ov <= 0:
                continue
            ci, cj = poses[i].translation, poses[j].translation
            b = float(np.linalg.norm(cj - ci))
            h = float(0.5 * (ci[2] + cj[2]) - ground_z_m)
            c = PairCandidate(i, j, ov, b, h)
            slack = min(allow, 0.5 * b)
            ov_best = ov
            if slack > 0 and ov < cfg.min_overlap:  # the overlap with the baseline as short as the error allows
                u = 0.5 * slack * (cj - ci) / max(b, 1e-12)  # both shots moved toward each other: order-free
                mi, mj = (Pose(p.rotation, p.translation + d, p.to_frame, p.from_frame)
                          for p, d in ((poses[i], u), (poses[j], -u)))
                ov_best = max(ov, _overlap_share(footprint(camera, mi, ground_z_m), footprint(camera, mj, ground_z_m)))
            why = f" (allowing {slack:.2f} m of baseline error)" if slack > 0 else ""
            hh = max(h, 1e-9)
            if ov_best < cfg.min_overlap:
                bad.append(_with(c, "too_little_overlap", f"footprint overlap {ov:.2f} < {cfg.min_overlap:g}" + why))
            elif c.b_over_h < cfg.min_b_over_h:  # no allowance here: a short baseline may truly be short
                bad.append(_with(c, "baseline_too_short",
                                 f"baseline/height {c.b_over_h:.3f} < {cfg.min_b_over_h:g} ({b:.3f} m at {h:.2f} m)"))
            elif (b - slack) / hh > cfg.max_b_over_h:
                bad.append(_with(c, "baseline_too_long", f"baseline/height {c.b_over_h:.3f} > {cfg.max_b_over_h:g}"
                                 + why))
            else:
                ok.append(c)
    ok.sort(key=lambda c: (abs(c.b_over_h - cfg.target_b_over_h) - 0.1 * c.overlap, c.i, c.j))
    degree = np.zeros(len(poses), int)
    chosen = []
    for c in ok:
        if degree[c.i] < cfg.max_partners and degree[c.j] < cfg.max_partners:
            chosen.append(c)
            degree[c.i] += 1
            degree[c.j] += 1
    return sorted(chosen + bad, key=lambda c: (c.i, c.j))


def _with(c: PairCandidate, reason: str, detail: str) -> PairCandidate:
    return PairCandidate(c.i, c.j, c.overlap, c.baseline_m, c.height_m, reason, detail)


@dataclass(frozen=True)
class Features:
    """Keypoints (N, 2) [px, (u, v)] and their descriptors (N, D) of one image."""

    uv: np.ndarray
    descriptors: np.ndarray


def detect_features(image: np.ndarray, max_features: int = 4000) -> Features:
    """SIFT keypoints of an RGB or grey uint8 image (the one place this module detects features)."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    sift = cv2.SIFT_create(nfeatures=int(max_features))
    kp, desc = sift.detectAndCompute(grey, None)
    if desc is None:
        return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    return Features(np.array([k.pt for k in kp], float), desc)


def match_features(a: Features, b: Features, ratio: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """Matches by Lowe's ratio test (mutual best): ``(uv_a, uv_b)`` each (M, 2) [px]."""
    ia, ib = match_indices(a, b, ratio)
    return a.uv[ia].reshape(-1, 2), b.uv[ib].reshape(-1, 2)


def match_indices(a: Features, b: Features, ratio: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    """:func:`match_features` as keypoint indices ``(idx_a, idx_b)``, each (M,) int.

    Nearest neighbours by FLANN's randomised k-d trees (:data:`FLANN_TREES`, :data:`FLANN_CHECKS`)
    when ``b`` has at least :data:`FLANN_MIN_KEYPOINTS` keypoints, else brute force; the trees draw
    from OpenCV's RNG (``cv2.setRNGSeed``, set by :func:`pair_relative_pose` from its ``rng``).
    """
    none = np.zeros(0, int), np.zeros(0, int)
    if len(a.uv) < 2 or len(b.uv) < 2:
        return none
    if len(b.uv) >= FLANN_MIN_KEYPOINTS:
        # approximate nearest neighbours (randomised k-d trees; OpenCV's RNG, seeded by the caller):
        # on 4000 SIFT keypoints of lab shots 5x faster than brute force, 99.5 % the same matches
        m = cv2.FlannBasedMatcher({"algorithm": 1, "trees": FLANN_TREES}, {"checks": FLANN_CHECKS})
    else:
        m = cv2.BFMatcher(cv2.NORM_L2)
    knn = m.knnMatch(np.ascontiguousarray(a.descriptors, np.float32), np.ascontiguousarray(b.descriptors, np.float32),
                     k=2)
    good = [p[0] for p in knn if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    if not good:
        return none
    ia = np.array([g.queryIdx for g in good])
    ib = np.array([g.trainIdx for g in good])
    # mutual: keep one match per keypoint of b (the closest)
    order = np.argsort([g.distance for g in good])
    _, first = np.unique(ib[order], return_index=True)
    keep = np.sort(order[first])
    return ia[keep], ib[keep]


def _rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12))
    return float(np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0))))


@dataclass(frozen=True)
class RelativePose:
    """A pair's relative pose from features, checked against the telemetry.

    ``second_from_first`` is None when the pair failed; ``reason`` says why. ``points_first`` are
    the inliers triangulated in the first camera [m] (scaled by the telemetry baseline);
    ``inlier_index`` the inliers' positions in the matches given to :func:`relative_pose`;
    ``keypoints`` (K, 2) their keypoint indices in the two shots (:func:`pair_relative_pose` only).
    """

    second_from_first: Pose | None
    reason: str | None
    detail: str
    matches: int
    inliers: int
    rotation_diff_deg: float = float("nan")
    direction_diff_deg: float = float("nan")
    points_first: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    inlier_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    keypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))


def relative_pose(uv1: np.ndarray, uv2: np.ndarray, camera: Camera, prior: Pose,
                  sigma: TelemetrySigma, config: MotionStereoConfig | None = None, rng=None) -> RelativePose:
    """Five-point relative pose of two shots of ``camera``, with the telemetry as prior and check.

    Parameters
    ----------
    uv1, uv2 : (M, 2) ndarray
        Matched pixels (distorted, as captured) in the first and second image.
    camera : Camera
        Intrinsics and distortion of both shots.
    prior : Pose
        ``camera2_from_camera1`` from the telemetry; its translation's length is the scale.
    sigma : TelemetrySigma
        The telemetry's stated error, for the check's gates.
    config : MotionStereoConfig, optional
    rng : Generator or int, optional
        Seeds OpenCV's RANSAC (``cv2.setRNGSeed``).

    Returns
    -------
    RelativePose
    """
    cfg = config or MotionStereoConfig()
    n = len(uv1)
    if n < max(cfg.min_inliers, 5):
        return RelativePose(None, "too_few_matches", f"{n} matches < {cfg.min_inliers}", n, 0)
    gen = np.random.default_rng(rng)
    cv2.setRNGSeed(int(gen.integers(0, 2 ** 31 - 1)))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    n1 = cv2.undistortPoints(uv1.reshape(-1, 1, 2).astype(np.float64), camera.K, camera.dist, None, None, None, crit).reshape(-1, 2)
    n2 = cv2.undistortPoints(uv2.reshape(-1, 1, 2).astype(np.float64), camera.K, camera.dist, None, None, None, crit).reshape(-1, 2)
    f = 0.5 * (camera.fx + camera.fy)
    E, mask = cv2.findEssentialMat(n1, n2, np.eye(3), method=ESSENTIAL_METHOD, prob=0.9999, threshold=cfg.ransac_px / f)
    if E is None or E.shape != (3, 3):
        return RelativePose(None, "too_few_matches", "no essential matrix", n, 0)
    inl, R, t, mask2 = cv2.recoverPose(E, n1, n2, np.eye(3), mask=mask.copy())
    inl = int(inl)
    if inl < cfg.min_inliers:
        return RelativePose(None, "too_few_matches", f"{inl} essential-matrix inliers < {cfg.min_inliers}", n, inl)
    t = t.ravel()
    baseline = float(np.linalg.norm(prior.translation))
    d_rot = _rotation_angle_deg(R @ prior.rotation.T)
    d_dir = _angle_deg(t, prior.translation)
    gate_rot = cfg.gate_sigma * np.sqrt(2) * sigma.attitude_sigma_deg + cfg.gate_floor_deg
    b_sig = np.hypot(np.sqrt(2) * sigma.gps_sigma_m, np.sqrt(2) * sigma.altitude_sigma_m)
    gate_dir = (np.rad2deg(np.arctan2(cfg.gate_sigma * b_sig, max(baseline, 1e-9)))
                + cfg.gate_sigma * np.sqrt(2) * sigma.attitude_sigma_deg + cfg.gate_floor_deg)
    if d_rot > gate_rot or d_dir > gate_dir:
        return RelativePose(None, "pose_disagrees_with_telemetry",
                            f"rotation {d_rot:.2f} deg (gate {gate_rot:.2f}), baseline direction {d_dir:.2f} deg "
                            f"(gate {gate_dir:.2f}) from the telemetry's", n, inl, d_rot, d_dir)
    scale = float(t @ prior.translation)  # the telemetry baseline along the features' direction
    if scale <= 0:
        return RelativePose(None, "pose_disagrees_with_telemetry", "baseline points against the telemetry's",
                            n, inl, d_rot, d_dir)
    pose = Pose(R, t * scale, "camera2", "camera1")
    good = mask2.ravel() > 0
    P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P2 = np.hstack([R, (t * scale).reshape(3, 1)])
    X = cv2.triangulatePoints(P1, P2, n1[good].T, n2[good].T)
    X = (X[:3] / X[3]).T
    X = X[X[:, 2] > 0]
    return RelativePose(pose, None, "", n, inl, d_rot, d_dir, X, np.flatnonzero(good))


@dataclass(frozen=True)
class PairDepth:
    """World points of one motion-stereo pair, their height variances, and the pair's diagnostics."""

    points: np.ndarray
    variances: np.ndarray
    pivot_xy: np.ndarray
    report: dict
    seconds: float
    centre_m: np.ndarray = field(default_factory=lambda: np.zeros(3))


def pair_relative_pose(image1, image2, camera: Camera, pose1: Pose, pose2: Pose, sigma: TelemetrySigma, *,
                       features=None, config: MotionStereoConfig | None = None, rng=None) -> RelativePose:
    """Features, matches and :func:`relative_pose` of two shots, the telemetry poses as prior."""
    cfg = config or MotionStereoConfig()
    f1, f2 = features if features is not None else (detect_features(image1, cfg.max_features),
                                                     detect_features(image2, cfg.max_features))
    gen = np.random.default_rng(rng)
    cv2.setRNGSeed(int(gen.integers(0, 2 ** 31 - 1)))  # FLANN's trees
    ia, ib = match_indices(f1, f2, cfg.ratio)
    prior = pose2.inverse() @ pose1
    prior = Pose(prior.rotation, prior.translation, "camera2", "camera1")
    rel = relative_pose(f1.uv[ia].reshape(-1, 2), f2.uv[ib].reshape(-1, 2), camera, prior, sigma, cfg, gen)
    if rel.second_from_first is None:
        return rel
    return dataclasses.replace(rel, keypoints=np.stack([ia[rel.inlier_index], ib[rel.inlier_index]], 1))


def average_rotations(rotations: list[np.ndarray], pairs: list[tuple[int, int, np.ndarray]], prior_sigma_rad: float,
                      relative_sigma_rad: float = np.deg2rad(0.1)) -> list[np.ndarray]:
    """World rotations of the cameras from their telemetry and the pairs' relative rotations.

    Small-angle least squares: each camera gets a world-frame correction ``d_i``
    (``R_i' = exp([d_i]) R_i``) with the prior ``d_i ~ N(0, prior_sigma^2)``; each pair
    ``(i, j, R_ji)`` (``R_ji`` = camera j from camera i, from the features) adds
    ``d_j - d_i = -log(R_j R_ji R_i^T)`` with ``relative_sigma``. The features fix the cameras'
    rotations relative to each other; their common rotation stays the telemetry's mean.

    Parameters
    ----------
    rotations : list of (3, 3) ndarray
        Telemetry ``R_world_camera`` of each camera.
    pairs : list of (int, int, (3, 3) ndarray)
    prior_sigma_rad, relative_sigma_rad : float

    Returns
    -------
    list of (3, 3) ndarray
    """
    from scipy.spatial.transform import Rotation

    n = len(rotations)
    if not pairs or n == 0:
        return [np.asarray(r, float) for r in rotations]
    A = np.zeros((3 * len(pairs) + 3 * n, 3 * n))
    b = np.zeros(3 * len(pairs) + 3 * n)
    for k, (i, j, R_ji) in enumerate(pairs):
        M = rotations[j] @ R_ji @ rotations[i].T
        rv = Rotation.from_matrix(M).as_rotvec()
        rows = slice(3 * k, 3 * k + 3)
        A[rows, 3 * j:3 * j + 3] = np.eye(3) / relative_sigma_rad
        A[rows, 3 * i:3 * i + 3] = -np.eye(3) / relative_sigma_rad
        b[rows] = -rv / relative_sigma_rad
    A[3 * len(pairs):, :] = np.eye(3 * n) / prior_sigma_rad
    d = np.linalg.lstsq(A, b, rcond=None)[0].reshape(n, 3)
    return [Rotation.from_rotvec(d[i]).as_matrix() @ rotations[i] for i in range(n)]


def pair_depth(image1: np.ndarray, image2: np.ndarray, camera: Camera, pose1: Pose, pose2: Pose,
               sigma: TelemetrySigma, *, features=None, config: MotionStereoConfig | None = None,
               build: TerrainBuildConfig | None = None, rng=None,
               relative: RelativePose | None = None) -> PairDepth | RelativePose:
    """Motion stereo of two shots: relative pose, rectification, disparity, world points.

    Parameters
    ----------
    image1, image2 : (H, W, 3) uint8 ndarray
        The shots as captured (with lens distortion).
    camera : Camera
    pose1, pose2 : Pose
        Telemetry ``world_from_camera`` of the two shots.
    sigma : TelemetrySigma
    features : (Features, Features), optional
        Precomputed :func:`detect_features` of the two images.
    config : MotionStereoConfig, optional
    build : TerrainBuildConfig, optional
        For ``sigma_d_px``, ``min_disparity_px`` and the point budget.
    rng : Generator or int, optional
    relative : RelativePose, optional
        The pair's relative pose when already computed (:func:`pair_relative_pose`).

    Returns
    -------
    PairDepth
        On success; or the failed :class:`RelativePose` (its ``reason`` names the failure).
    """
    from heteronav.perception.rectify import rectify_pair
    from heteronav.perception.stereo import disparity

    cfg = config or MotionStereoConfig()
    bcfg = build or TerrainBuildConfig()
    t0 = time.perf_counter()
    if relative is None:
        rel = pair_relative_pose(image1, image2, camera, pose1, pose2, sigma, features=features, config=cfg, rng=rng)
    else:
        rel = relative
    if rel.second_from_first is None:
        return rel
    rect = rectify_pair(camera, camera, rel.second_from_first)
    ref_img, other_img = (image1, image2) if rect.reference == 0 else (image2, image1)
    ref_pose = pose1 if rect.reference == 0 else pose2
    left, right = rect.remap(ref_img, other_img)
    # disparity range from the features' depths (in the first camera; close enough for the range)
    z = rel.points_first[:, 2]
    z = z[np.isfinite(z)]
    if len(z) < 10:
        return RelativePose(None, "too_few_matches", "too few triangulated features", rel.matches, rel.inliers)
    zm = float(np.median(z))
    z = z[(z > 0.5 * zm) & (z < 2.0 * zm)]  # a few mistriangulated features must not set the range
    z_lo, z_hi = np.percentile(z, list(cfg.depth_percentiles))
    width = left.shape[1]
    band = disparity_band(rect.focal_px * rect.baseline_m, float(z_lo), float(z_hi), cfg.disparity_margin, width)
    if isinstance(band, str):
        return RelativePose(None, "baseline_too_long", band, rel.matches, rel.inliers)
    d_lo, d_hi = band
    # the points keep every stride-th pixel (the point budget): the median and the sub-pixel refinement
    # run on those only (the same values there; the LR check still sees every pixel)
    post = match_post(left.shape[:2], bcfg.max_points_per_pair)
    stride = post.stride_px
    d = disparity(left, right, preset="survey", min_disp=d_lo, max_disp=d_hi, focal_px=rect.focal_px,
                  baseline_m=rect.baseline_m, post=post).disparity_px
    d = _mask_unmatchable(d, rect, stride)
    if cfg.min_texture > 0:  # no depth where the reference view has no texture to match
        d[textureless(left, cfg.min_texture, cfg.texture_window_px)] = np.nan
    d = rect.untranspose(d)
    if not np.isfinite(d).any():
        return RelativePose(None, "no_disparity", "the stereo module found no disparity", rel.matches, rel.inliers)
    cam_pts, dd = rect.points_from_disparity(d, bcfg.min_disparity_px, stride)
    pts = ref_pose.apply(cam_pts)
    depth = rect.focal_px * rect.baseline_m / dd
    var = disparity_variance(depth, rect.focal_px, rect.baseline_m, bcfg.sigma_d_px)
    rep = {"reason": None, "matches": rel.matches, "inliers": rel.inliers,
           "rotation_vs_telemetry_deg": round(rel.rotation_diff_deg, 4),
           "direction_vs_telemetry_deg": round(rel.direction_diff_deg, 4),
           "baseline_m": round(rect.baseline_m, 5), "vertical": rect.vertical, "disparity_range_px": [d_lo, d_hi],
           "disparity_found_px": [round(float(v), 2) for v in np.percentile(dd, [0.1, 99.9])] if len(dd) else None,
           "valid_share": float(np.isfinite(d[::stride, ::stride]).mean()), "points": int(len(pts))}
    return PairDepth(pts, var, ref_pose.translation[:2].copy(), rep, time.perf_counter() - t0,
                     ref_pose.translation.copy())


def disparity_band(fb_px_m: float, z_lo_m: float, z_hi_m: float, margin: float, width_px: int) -> tuple[int, int] | str:
    """The disparity band ``(d_lo, d_hi)`` [px] a rectified pair is searched over, or the reason
    (a string) it cannot be.

    The depths ``z_lo_m`` .. ``z_hi_m`` [m] (the features' percentiles) widened by ``margin`` (a
    fraction) give ``f B / z`` (``fb_px_m`` = focal [px] x baseline [m]); at least 16 px. SGBM (the
    survey preset) searches whole steps of 16 disparities, so the band is rounded up to them and
    kept whole instead of dropping what lies beyond the bound (no matching time: a box top in an
    image corner has almost no features, and on lab layout 23 its disparity lay 1-2 px beyond
    every pair's bound). ``d_hi`` stays below ``width_px - 16``; a pair whose bound reaches it has
    too long a baseline for the image.
    """
    d_lo = max(int(np.floor(fb_px_m / (z_hi_m * (1 + margin)))), 0)
    d_hi = int(np.ceil(fb_px_m / max(z_lo_m * (1 - margin), 1e-6))) + 1
    if d_hi >= width_px - 16:
        return f"disparity up to {d_hi} px for an image {width_px} px wide"
    d_lo = min(d_lo, d_hi - 16)
    d_hi = min(d_lo + 16 * int(np.ceil((d_hi - d_lo + 1) / 16)) - 1, width_px - 17)
    return d_lo, d_hi


def _refine_poses(chosen, rels, shot, camera: Camera, poses: list[Pose], sigma: TelemetrySigma,
                  cfg: MotionStereoConfig, gen):
    """Rotations averaged over the passed pairs, then (``cfg.adjust``) the centres block-adjusted."""
    good = [(c.i, c.j, r.second_from_first.rotation) for c, r in zip(chosen, rels) if r.second_from_first is not None]
    rot = average_rotations([p.rotation for p in poses], good, np.deg2rad(max(sigma.attitude_sigma_deg, 0.01)))
    refined = [Pose(R, p.translation, p.to_frame, p.from_frame) for R, p in zip(rot, poses)]
    adjustment = _adjust(chosen, rels, shot, camera, refined, sigma, cfg, gen) if cfg.adjust else None
    return (adjustment.poses if adjustment is not None else refined), adjustment


def refine_poses_from_images(images, camera: Camera, poses: list[Pose], sigma: TelemetrySigma | None = None, *,
                             ground_z_m: float = 0.0, config: MotionStereoConfig | None = None, rng=None,
                             progress: ProgressHook | None = None) -> tuple[list[Pose], dict]:
    """The shots' poses made to agree with their images (the pose steps of :func:`terrain_from_shots`).

    Pairs from the telemetry footprints (:func:`select_pairs`), each pair's five-point pose checked
    against the telemetry (:func:`pair_relative_pose`), rotations averaged
    (:func:`average_rotations`), centres block-adjusted on the tracks
    (:mod:`heteronav.mapping.shot_adjust`). Used for the rig's left shots, whose pairs otherwise
    each keep their own telemetry error.

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8 ndarray, or callable ``i -> image``
    camera : Camera
    poses : list of Pose
        Telemetry ``world_from_camera`` of each shot.
    sigma : TelemetrySigma, optional
    ground_z_m : float
    config : MotionStereoConfig, optional
    rng : Generator or int, optional
    progress : ProgressHook, optional

    Returns
    -------
    poses : list of Pose
        Refined ``world_from_camera`` (the telemetry's where no pair passed).
    report : dict
        ``pairs_used`` (poses that passed), ``pairs_rejected`` (by reason) and ``adjustment``.
    """
    cfg = config or MotionStereoConfig()
    sigma = sigma or TelemetrySigma()
    get = images if callable(images) else (lambda i: images[i])
    gen = np.random.default_rng(rng)
    chosen = [c for c in select_pairs(camera, poses, ground_z_m, cfg, sigma.gps_sigma_m) if c.reason is None]
    cache: dict[int, tuple[np.ndarray, Features]] = {}

    def shot(i):
        if i not in cache:
            img = get(i)
            cache[i] = (None, detect_features(img, cfg.max_features))
        return cache[i]

    rels = []
    for k, c in enumerate(chosen):
        (_, f1), (_, f2) = shot(c.i), shot(c.j)
        rels.append(pair_relative_pose(None, None, camera, poses[c.i], poses[c.j], sigma, features=(f1, f2),
                                       config=cfg, rng=gen))
        if progress:
            progress(k + 1, len(chosen), "poses from the images")
    refined, adjustment = _refine_poses(chosen, rels, shot, camera, poses, sigma, cfg, gen)
    counts: dict[str, int] = {}
    for r in rels:
        if r.reason is not None:
            counts[r.reason] = counts.get(r.reason, 0) + 1
    return refined, {"pairs_used": sum(r.second_from_first is not None for r in rels), "pairs_rejected": counts,
                     "adjustment": adjustment.to_dict() if adjustment is not None else None}


def _marker_scale(poses, shots, shot, camera: Camera, marker: dict):
    """The marker's corners in every shot that shows it -> :func:`shot_adjust.marker_scale`.

    Corners by OpenCV's ArUco detector with the AprilTag corner refinement: with the true poses of
    lab layouts 0 and 2 it gives the 16 cm marker's side to 0.03 %, where the sub-pixel refinement
    (the start detector's, :func:`heteronav.perception.markers.detect_marker`) found it 0.5-0.7 %
    short (corners about 0.2 px inside the square) and no refinement 1.4-2 % short.
    """
    from heteronav.mapping.shot_adjust import marker_scale

    name = marker.get("marker_dictionary", "DICT_4X4_50")
    dictionary = getattr(cv2.aruco, str(name), None)
    if not isinstance(dictionary, int):
        raise InputError(f"marker_dictionary: unknown ArUco dictionary {name!r}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)
    want = marker.get("marker_id")
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    corners = {}
    for i in shots:
        img = shot(i)[0]
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        found, ids, _ = det.detectMarkers(grey)
        if ids is None:
            continue
        hits = [c for c, k in zip(found, ids.ravel()) if want is None or int(k) == int(want)]
        if len(hits) != 1:  # absent or ambiguous in this shot
            continue
        uv = hits[0].reshape(-1, 1, 2).astype(np.float64)
        corners[i] = cv2.undistortPoints(uv, camera.K, camera.dist, None, None, None, crit).reshape(-1, 2)
    return marker_scale(poses, corners, float(marker["marker_size_m"]))


def _level(chosen, rels, poses, refined, adjustment, sigma: TelemetrySigma, cfg: MotionStereoConfig):
    """The ground plane of the adjusted block's tracks and the tilt to remove (:func:`shot_adjust.level_block`),
    pivoting on the GPS centroid of the shots in passed pairs; gate from the stated attitude sigma.
    Returns the (levelled, or unchanged) poses and the :class:`~heteronav.mapping.shot_adjust.GroundLevelling`."""
    from heteronav.mapping.shot_adjust import GroundLevelling, level_block

    used = sorted({c.i for c, r in zip(chosen, rels) if r.second_from_first is not None}
                  | {c.j for c, r in zip(chosen, rels) if r.second_from_first is not None})
    pivot = np.mean([poses[k].translation for k in used], 0) if used else np.zeros(3)
    if adjustment is None or len(adjustment.points) == 0:
        nan2 = np.full(2, np.nan)
        return refined, GroundLevelling(False, "no block adjustment (its tracks are what the ground plane is fitted to)",
                                        nan2, nan2, float("nan"), 0, 0, float("nan"), pivot, np.eye(3))
    gate = cfg.level_gate_sigma * max(sigma.attitude_sigma_deg, 0.01) / np.sqrt(len(used)) + cfg.level_floor_deg
    out, _, levelling = level_block(refined, adjustment.points, pivot, max_tilt_deg=gate)
    return out, levelling


def _control(chosen, rels, poses, refined, camera: Camera, names, gcp, sigma: TelemetrySigma,
             cfg: MotionStereoConfig, marker_used: bool):
    """The block's datum from ground control (:func:`shot_adjust.control_block`): the GCP observations in
    the shots undistorted, the block's common error as the priors (GPS and attitude sigma over sqrt(shots),
    the scale error of the GPS spread or, when the marker scaled the block, 0.1 %)."""
    from heteronav.mapping.shot_adjust import control_block

    index = {n: k for k, n in enumerate(names)}
    used = sorted({c.i for c, r in zip(chosen, rels) if r.second_from_first is not None}
                  | {c.j for c, r in zip(chosen, rels) if r.second_from_first is not None}) or list(range(len(poses)))
    sh, gi, uv = [], [], []
    for o in gcp.observations:
        k = index.get(o.image)
        if k is None:
            continue
        sh.append(k)
        gi.append(gcp.index(o.gcp))
        uv.append(o.uv_px)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    xy = (cv2.undistortPoints(np.asarray(uv, np.float64).reshape(-1, 1, 2), camera.K, camera.dist, None, None, None,
                              crit).reshape(-1, 2) if uv else np.zeros((0, 2)))
    c_tel = np.array([poses[k].translation for k in used])
    n = len(used)
    spread = float(np.sqrt(np.sum((c_tel - c_tel.mean(0)) ** 2)))
    prior_scale = 0.001 if marker_used else max(sigma.gps_sigma_m, 1e-4) / max(spread, 1e-3)
    pivot = np.mean([refined[k].translation for k in used], 0)
    return control_block(refined, np.asarray(sh, int), np.asarray(gi, int), xy, gcp.xyz_m, 0.5 * (camera.fx + camera.fy),
                         pivot_m=pivot,
                         prior_shift_m=np.array([sigma.gps_sigma_m, sigma.gps_sigma_m, sigma.altitude_sigma_m]) / np.sqrt(n),
                         prior_rotation_rad=np.deg2rad(max(sigma.attitude_sigma_deg, 0.01)) / np.sqrt(n),
                         prior_scale=prior_scale, sigma_px=cfg.gcp_sigma_px, sigma_m=gcp.sigma_m,
                         gate_px=cfg.gcp_gate_px, names=gcp.names, images=names)


def _spread_gcps(gcp, names) -> bool:
    """Whether the GCPs seen in the survey's images are well spread (they then fix the block's tilt)."""
    from heteronav.mapping.shot_adjust import well_spread

    shots = set(names)
    seen = sorted({gcp.index(o.gcp) for o in gcp.observations if o.image in shots})
    return well_spread(gcp.xyz_m[seen]) if seen else False


def _scale_block(poses, scale):
    from heteronav.mapping.shot_adjust import scale_block

    return scale_block(poses, scale)


def _adjust(chosen, rels, shot, camera: Camera, poses: list[Pose], sigma: TelemetrySigma, cfg: MotionStereoConfig,
            gen):
    """Bundle adjustment of all shots on the tracks of the pairs whose pose passed (None if too few)."""
    from heteronav.mapping.shot_adjust import adjust_shots, build_tracks

    t0 = time.perf_counter()
    ok = [(c, r) for c, r in zip(chosen, rels) if r.second_from_first is not None and len(r.keypoints)]
    if len(ok) < 2:
        return None
    used = sorted({c.i for c, _ in ok} | {c.j for c, _ in ok})
    feats = {i: shot(i)[1] for i in used}
    n_kp = [len(feats[i].uv) if i in feats else 0 for i in range(len(poses))]
    track, shots, kp = build_tracks(n_kp, [(c.i, c.j, r.keypoints[:, 0], r.keypoints[:, 1]) for c, r in ok])
    if len(track) == 0:
        return None
    xy = np.zeros((len(track), 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    for i in np.unique(shots):
        m = shots == i
        uv = feats[int(i)].uv[kp[m]].reshape(-1, 1, 2).astype(np.float64)
        xy[m] = cv2.undistortPoints(uv, camera.K, camera.dist, None, None, None, crit).reshape(-1, 2)
    res = adjust_shots(poses, track, shots, xy, 0.5 * (camera.fx + camera.fy), sigma, sigma_px=cfg.adjust_sigma_px,
                       max_tracks=cfg.adjust_max_tracks, rng=gen)
    return dataclasses.replace(res, seconds=time.perf_counter() - t0) if res.tracks > 0 else None


def _relative_from_poses(rel: RelativePose, pose1: Pose, pose2: Pose) -> RelativePose:
    """A passed pair's relative pose replaced by the one of two (adjusted) world poses; its
    triangulated features rescaled to the new baseline."""
    if rel.second_from_first is None:
        return rel
    p = pose2.inverse() @ pose1
    p = Pose(p.rotation, p.translation, "camera2", "camera1")
    old = float(np.linalg.norm(rel.second_from_first.translation))
    s = float(np.linalg.norm(p.translation)) / max(old, 1e-12)
    return dataclasses.replace(rel, second_from_first=p, points_first=rel.points_first * s)


def textureless(image: np.ndarray, min_std: float, window_px: int = 7) -> np.ndarray:
    """(H, W) bool: pixels whose grey level's standard deviation over a ``window_px`` square is below
    ``min_std`` (grey levels of 0-255) in ``image`` ((H, W) or (H, W, 3) uint8)."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    g = g.astype(np.float32)
    k = (int(window_px), int(window_px))
    m = cv2.blur(g, k, borderType=cv2.BORDER_REFLECT)
    m2 = cv2.blur(g * g, k, borderType=cv2.BORDER_REFLECT)
    # var < min_std^2, with float32 cancellation allowed for (a uniform patch gives var ~ 0)
    return (m2 - m * m) < float(min_std) ** 2


def _mask_unmatchable(d: np.ndarray, rect, stride: int = 1) -> np.ndarray:
    """NaN where a disparity (matching layout) points outside either view's valid rectified area.

    Only the pixels ``[::stride, ::stride]`` are checked and kept (the ones the points use; the
    set is the same in the transposed layout); every other pixel comes back NaN.
    """
    x1, y1, x2, y2 = rect.maps
    w, h = rect.size
    d = np.asarray(d, np.float32)
    out = np.full(d.shape, np.nan, np.float32)
    sub = d[::stride, ::stride]
    rr, cc = np.nonzero(np.isfinite(sub))
    rows, cols = rr * stride, cc * stride
    val = sub[rr, cc]
    uc = np.round(cols - val).astype(np.int64)
    inside = (uc >= 0) & (uc < d.shape[1])
    uc = np.clip(uc, 0, d.shape[1] - 1)

    def ok(xm, ym, r, c):  # the source pixel of rectified pixel (r, c) of the matching layout lies in the image
        i, j = (c, r) if rect.vertical else (r, c)
        x, y = xm[i, j], ym[i, j]
        return (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)

    good = inside & ok(x1, y1, rows, cols) & ok(x2, y2, rows, uc)
    keep = sub.copy()
    keep[rr[~good], cc[~good]] = np.nan
    out[::stride, ::stride] = keep
    return out


def terrain_from_shots(images, camera: Camera, poses: list[Pose], grid: GridSpec,
                       hazard_rules: HazardRules | None = None, *, sigma: TelemetrySigma | None = None,
                       names: list[str] | None = None, ground_z_m: float = 0.0,
                       config: MotionStereoConfig | None = None, build: TerrainBuildConfig | None = None,
                       rng=None, progress: ProgressHook | None = None,
                       marker: dict | None = None, gcp=None, work_dir=None) -> tuple[TerrainMap, dict]:
    """A terrain map from the ordinary shots of one moving camera (the single-camera path).

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8 ndarray
        The shots as captured (with lens distortion), or a callable ``i -> image`` (loaded lazily).
    camera : Camera
        Their intrinsics and distortion.
    poses : list of Pose
        Telemetry ``world_from_camera`` of each shot (ENU, OpenCV camera axes).
    grid : GridSpec
        Output grid.
    hazard_rules : HazardRules, optional
    sigma : TelemetrySigma, optional
        The telemetry's stated error (gates of the pose check; the tie's priors).
    names : list of str, optional
        Shot names for the report.
    ground_z_m : float
        Ground height for the footprints of the pair selection [m].
    config : MotionStereoConfig, optional
    build : TerrainBuildConfig, optional
        Its ``rim_percentile`` is replaced by ``config.rim_percentile`` (the rim rule is the
        single camera's setting).
    rng : Generator or int, optional
    progress : ProgressHook, optional
    marker : dict, optional
        A square marker of known size in the survey (the UGV's: ``marker_size_m``, ``marker_id``,
        ``marker_dictionary``, as in ``team.json``'s ``ugv``). When the block adjustment ran and at
        least two shots see it, its triangulated size sets the block's scale
        (:func:`heteronav.mapping.shot_adjust.marker_scale`) instead of the GPS spread.
    gcp : heteronav.io.gcp.GroundControl, optional
        Ground control points (surveyed positions in the poses' frame, their image positions by
        image name). After the block adjustment (and the marker scale) they fix the block's common
        shift, rotation and scale (:func:`heteronav.mapping.shot_adjust.control_block`), which the
        telemetry's mean error otherwise sets. With at least 3 well-spread GCPs
        (:func:`~heteronav.mapping.shot_adjust.well_spread`) the level-ground prior is not applied
        (the control fixes the tilt: ``level_ground`` says so); with fewer, the block is levelled
        first and the GCPs fix the rest. ``report["ground_control"]``: per GCP its residual in px and
        on the ground, and the flags.
    work_dir : path-like, optional
        Where each pair's points go between its depth and the fusion (about 13 MB a pair at the
        default 400,000 points; default a temporary folder, removed afterwards). Memory holds one
        pair's points, every shot's features, one fusion tile's points and the map grid
        (:func:`heteronav.mapping.terrain_stream.fuse_point_files`): the map is
        :func:`~heteronav.mapping.terrain_build.build_terrain_from_points` of the tied points, cell
        for cell.

    Returns
    -------
    terrain : TerrainMap
        With ``variance_m2``.
    report : dict
        ``pairs`` (every candidate: shots, overlap, baseline, ``reason`` = None when used, else one
        of :data:`REASONS`, and the pose check's figures), ``pairs_used``, ``pairs_rejected`` (counts by
        reason), ``tie`` (RMS disagreement of overlapping pairs before / after), ``seconds_per_pair``
        (features, matching, five-point pose and depth of the pairs that gave depth, averaged) and
        ``timing_s``: wall seconds of the whole run by step (``features``: each shot read and its
        SIFT detected, once;
        ``match_pose``: matching and five-point pose of every candidate pair; ``adjust``: rotations
        and the block adjustment; ``depth``: rectification, disparity and points of the pairs that
        gave depth; ``tie_fuse``: the tie, its corrections applied and the fusion with the layers),
        with the numbers of ``pairs`` and ``shots``; ``poses``: each shot's
        ``world_from_camera`` (4x4) as used for depth (adjusted, scaled), or its telemetry pose.

    Raises
    ------
    InputError
        If the lists differ in length, or no pair gives depth (the report's reasons say why).
    """
    cfg = config or MotionStereoConfig()
    # the rim rule of motion stereo's maps is this config's (the build's own field is replaced)
    bcfg = dataclasses.replace(build or TerrainBuildConfig(), rim_percentile=cfg.rim_percentile)
    sigma = sigma or TelemetrySigma()
    n = len(poses)
    get = images if callable(images) else (lambda i: images[i])
    if not callable(images) and len(images) != n:
        raise InputError(f"images: expected one image per pose ({n}), got {len(images)}")
    if names is not None and len(names) != n:
        raise InputError(f"names: expected one name per pose ({n}), got {len(names)}")
    names = names or [f"shot_{i}" for i in range(n)]
    gen = np.random.default_rng(rng)
    cands = select_pairs(camera, poses, ground_z_m, cfg, sigma.gps_sigma_m)
    chosen = [c for c in cands if c.reason is None]
    report_pairs = [c.to_dict(names) for c in cands if c.reason is not None]
    cache: dict[int, Features] = {}

    clock = {"features": 0.0, "match_pose": 0.0, "adjust": 0.0, "depth": 0.0}

    def shot(i):  # each shot's features detected once, for every pair and the adjustment
        if i not in cache:
            t = time.perf_counter()
            img = get(i)
            cache[i] = detect_features(img, cfg.max_features)
            clock["features"] += time.perf_counter() - t
            return img, cache[i]
        # images given lazily are decoded again when needed (at the field, 300+ shots held decoded
        # were 2 MB each on top of their features); a sequence's are at hand
        return get(i), cache[i]

    def features(i):
        return shot(i)[1] if i not in cache else cache[i]

    pivots, secs, heights, centres, files = [], [], [], [], []
    if progress:
        progress(0, 2 * len(chosen), "motion stereo pairs")
    rels = []
    for k, c in enumerate(chosen):  # 1. relative poses from features, checked against the telemetry
        t0 = time.perf_counter()
        f1, f2 = features(c.i), features(c.j)
        rels.append(pair_relative_pose(None, None, camera, poses[c.i], poses[c.j], sigma, features=(f1, f2),
                                       config=cfg, rng=gen))
        secs.append(time.perf_counter() - t0)
        if progress:
            progress(k + 1, 2 * len(chosen), "motion stereo pairs")
    # 2. the shots' poses: rotations from the telemetry attitude + the pairs' relative rotations, then
    # (default) the centres adjusted to the pairs' feature tracks with the telemetry as priors
    clock["match_pose"] = sum(secs) - clock["features"]
    t_adj = time.perf_counter()
    # the adjustment needs the features only: no shot decoded again for it
    refined, adjustment = _refine_poses(chosen, rels, lambda i: (None, features(i)), camera, poses, sigma, cfg, gen)
    clock["adjust"] = time.perf_counter() - t_adj
    levelling = None
    gcp_fixes_tilt = gcp is not None and adjustment is not None and _spread_gcps(gcp, names)
    if cfg.level_ground and gcp_fixes_tilt:  # ground control fixes the tilt better than a level floor does
        from heteronav.mapping.shot_adjust import GroundLevelling

        nan2 = np.full(2, np.nan)
        levelling = GroundLevelling(False, f"not applied: {len(gcp)} well-spread ground control points fix the tilt",
                                    nan2, nan2, float("nan"), 0, 0, float("nan"), np.full(3, np.nan), np.eye(3))
    elif cfg.level_ground:  # the stated level ground: the block's common tilt removed (never its yaw, never per shot)
        refined, levelling = _level(chosen, rels, poses, refined, adjustment, sigma, cfg)
    scale = None
    if adjustment is not None and marker is not None:  # the block's scale from the marker's known size
        scale = _marker_scale(refined, sorted({c.i for c in chosen} | {c.j for c in chosen}), shot, camera, marker)
        if scale.reason == "used":
            refined = _scale_block(refined, scale.scale)
    control = None
    if gcp is not None and adjustment is not None:  # the block's datum from ground control
        refined, control = _control(chosen, rels, poses, refined, camera, names, gcp, sigma, cfg,
                                    scale is not None and scale.reason == "used")
    if adjustment is not None:
        rels = [_relative_from_poses(r, refined[c.i], refined[c.j]) for c, r in zip(chosen, rels)]
    from heteronav.mapping.parallel_tasks import work_folder
    from heteronav.mapping.terrain_stream import tie_grid

    with work_folder(work_dir, "heteronav-motion-stereo-") as wd:
        tg = tie_grid(grid)
        for k, (c, rel) in enumerate(zip(chosen, rels)):  # 3. rectified depth of each pair
            t0 = time.perf_counter()
            if rel.second_from_first is None:  # refused by the pose check: no image needed
                res = rel
            else:
                res = pair_depth(get(c.i), get(c.j), camera, refined[c.i], refined[c.j], sigma, config=cfg,
                                 build=bcfg, rng=gen, relative=rel)
            entry = c.to_dict(names)
            if isinstance(res, PairDepth):
                entry.update(res.report)
                # each pair's points to disk with a small tie summary (a field survey's 400+ pairs held
                # 13 MB each; terrain_stream does the same for the rig)
                files.append(_write_pair_points(Path(wd) / f"pair_{k:05d}.npz", res.points, res.variances, tg))
                files[-1]["entry"] = entry
                pivots.append(res.pivot_xy)
                centres.append(res.centre_m)
                heights.append(c.height_m)
                secs[k] += time.perf_counter() - t0
                clock["depth"] += time.perf_counter() - t0
                del res
            else:
                entry.update({"reason": res.reason, "detail": res.detail, "matches": res.matches,
                              "inliers": res.inliers})
                secs[k] = None
            report_pairs.append(entry)
            if progress:
                progress(len(chosen) + k + 1, 2 * len(chosen), "motion stereo pairs")
        clock = dict(clock, pairs=len(chosen), shots=len(cache))
        cache.clear()  # the features: not held through the tie and the fusion
        tm, report = _fuse_pairs(files, pivots, centres, heights, report_pairs, secs, clock, adjustment, scale,
                                 levelling, control, gcp, refined, names, grid, hazard_rules, sigma, bcfg, wd,
                                 progress, cfg)
    return tm, report


def _write_pair_points(path: Path, points: np.ndarray, variances: np.ndarray, tg: GridSpec) -> dict:
    """One pair's points and height variances to ``path`` (``points``, ``var``), and what the tie and
    the tiles need of them: the tie summary (median height per tie cell), the bounding box."""
    from heteronav.io.atomic import atomic_path
    from heteronav.mapping.terrain_stream import tie_summary

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, points=points, var=variances)
    cells, z = tie_summary(points, tg)
    return {"points": str(path), "tie_cells": cells, "tie_z": z, "n": int(len(points))}


def _fuse_pairs(files, pivots, centres, heights, report_pairs, secs, clock, adjustment, scale, levelling, control,
                gcp, refined, names, grid, hazard_rules, sigma, bcfg, wd, progress, cfg):
    """The pairs' written points tied (:func:`tie_pairs` on their summaries, applied as a depth scale:
    :meth:`PairTie.apply_scaled`) and fused per tile (:func:`terrain_stream.fuse_point_files`);
    the report of :func:`terrain_from_shots`."""
    from heteronav.mapping.terrain_stream import fuse_point_files, release_freed_memory, tie_grid
    n = len(refined)
    secs = [v for v in secs if v is not None]
    report_pairs.sort(key=lambda e: (e["i"], e["j"]))
    counts: dict[str, int] = {}
    for e in report_pairs:
        if e["reason"] is not None:
            counts[e["reason"]] = counts.get(e["reason"], 0) + 1
    report = {"pairs": report_pairs, "pairs_used": len(files), "pairs_rejected": counts,
              "seconds_per_pair": float(np.mean(secs)) if secs else None, "tie": None,
              "timing_s": clock,
              "adjustment": adjustment.to_dict() if adjustment is not None else None,
              "marker_scale": scale.to_dict() if scale is not None else None,
              "level_ground": levelling.to_dict() if levelling is not None else None,
              "ground_control": (dict(gcp.to_dict(), **control.to_dict()) if control is not None else
                                 None if gcp is None else dict(gcp.to_dict(), applied=False,
                                                               reason="no block adjustment to fix")),
              "poses": [{"shot": names[k], "world_from_camera": np.round(refined[k].matrix(), 7).tolist()}
                        for k in range(n)]}
    if not files:
        why = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "no two shots overlap"
        raise InputError(f"images: no pair of shots gave depth ({why})")
    t_fuse = time.perf_counter()
    tg = tie_grid(grid)
    entries = []
    if bcfg.tie and len(files) > 1:
        # prior height error of a pair: altitude error plus the depth-scale error (baseline error / baseline)
        b = np.array([f["entry"]["baseline_m"] for f in files])
        h = np.array(heights)
        # after the adjustment the pairs share one block (its scale error is common to all and the
        # tie cannot see it); without it, or when the block falls into parts that share no track (each
        # part scaled by its own shots' telemetry), each pair has its own telemetry baseline's error
        one_block = adjustment is not None and adjustment.parts <= 1
        b_sig = 0.0 if one_block else np.sqrt(2) * sigma.gps_sigma_m
        off = np.sqrt(sigma.altitude_sigma_m ** 2 + (h * b_sig / b) ** 2) + 1e-3
        slope = np.tan(np.deg2rad(max(sigma.attitude_sigma_deg, 0.01)))
        summary = []
        for f in files:  # one point per tie cell at the pair's median height there (min_points=1 below)
            c = np.asarray(f["tie_cells"], np.int64)
            xy = tg.cell_to_world(np.stack([c // tg.cols, c % tg.cols], 1).astype(float))
            summary.append(np.c_[xy, np.asarray(f["tie_z"], float)])
        tie = tie_pairs(summary, np.array(pivots), grid, off, slope, min_points=1)
        del summary
        report["tie"] = {"rms_before_m": tie.residual_before_m, "rms_after_m": tie.residual_after_m,
                         "links": tie.links, "offsets_m": [round(float(v), 5) for v in tie.offset_m]}
        outlier = np.abs(tie.offset_m) > cfg.tie_gate_sigma * off
        for k, f in enumerate(files):  # each pair's correction applied in its file, one pair in memory
            if outlier[k]:  # a gross error the tie can only lift: left out, with its reason
                f["entry"].update(reason="tie_outlier", detail=f"the tie moved it {tie.offset_m[k]:+.3f} m "
                                  f"against a prior of {off[k]:.3f} m (gate {cfg.tie_gate_sigma:g} sigma)")
                counts["tie_outlier"] = counts.get("tie_outlier", 0) + 1
                Path(f["points"]).unlink()
                continue
            with np.load(f["points"], allow_pickle=False) as z:
                q, v = tie.apply_scaled(k, z["points"], centres[k]), z["var"]
            _write_pair_points(Path(f["points"]), q, v, tg)
            entries.append((f["points"], _bbox(q), 0.0, (0.0, 0.0), (0.0, 0.0), None))
            del q, v
    else:
        for f in files:
            with np.load(f["points"], allow_pickle=False) as z:
                entries.append((f["points"], _bbox(z["points"]), 0.0, (0.0, 0.0), (0.0, 0.0), None))
    report["pairs_used"] = len(entries)
    release_freed_memory()
    tm = fuse_point_files(entries, grid, hazard_rules, bcfg, work_dir=wd, progress=progress)
    report["timing_s"]["tie_fuse"] = time.perf_counter() - t_fuse
    return tm, report


def _bbox(points: np.ndarray):
    """(x0, x1, y0, y1) of (N, 3) points [m], or None without a point."""
    if len(points) == 0:
        return None
    return (float(points[:, 0].min()), float(points[:, 0].max()), float(points[:, 1].min()),
            float(points[:, 1].max()))


__all__ = ["Features", "MotionStereoConfig", "PairCandidate", "PairDepth", "REASONS", "RelativePose",
           "average_rotations", "detect_features", "match_post", "point_stride", "refine_poses_from_images", "footprint", "match_features", "pair_depth", "pair_relative_pose", "relative_pose", "select_pairs",
           "terrain_from_shots", "textureless"]
