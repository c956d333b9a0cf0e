"""Frame registration for stitching: where each image lies on the ground plane.

Every method returns, per frame, a ``ground_from_image`` homography (3, 3): image pixel
``(u, v, 1)`` -> world ground ``(x, y, 1)`` [m] on the plane ``z = ground_z_m`` (ENU).

- ``pose`` (thesis 3.2.1): the inverse of ``image_from_ground = K [r1 r2 t]`` from the telemetry
  pose. Scale (altitude), offset (x-y displacement through K, eq. 3.19), rotation (yaw) and the
  perspective correction (roll, pitch) are all in that one matrix.
- ``features``: detector + ratio test + RANSAC homography per overlapping pair, a spanning tree
  from the best-connected frame, then a joint least-squares refinement of every homography over
  all inlier matches. The relative mosaic is tied to the ground by one similarity fitted to the
  telemetry of the placed frames (it has no absolute information of its own).
- ``hybrid``: the telemetry homography is the prior. It picks the pairs to match (footprints that
  overlap), restricts each match to a search radius around the predicted position and to the
  predicted rotation and scale of the keypoints; only frames with a pose take part (a frame without
  one is not placed; ``features`` can place it). Each matched group's poses are then refined (6
  parameters a frame, priors weighted by the stated telemetry error, the group's mean tilt held at
  the telemetry's: :mod:`heteronav.mapping.pose_refine`), or with ``hybrid_model="homography"``
  free homographies, as in ``features``. Either way one similarity to the priors ties the group to
  the ground. A frame whose refinement fails, or moves more than ``gate_sigmas``
  stated sigmas from its prior, keeps its prior.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree
from scipy.sparse import coo_matrix

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry.homography import apply_homography, image_from_ground
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.graph import components, spanning_order
from heteronav.mapping.pose_refine import refine_poses
from heteronav.mapping.telemetry_check import TelemetryCheck, check_telemetry, corrected_pose
from heteronav.progress import ProgressHook

METHODS = ("pose", "features", "hybrid")
#: Joint refinements with at most this many parameters use a dense Jacobian (faster when small).
DENSE_REFINE_MAX_PARAMS = 800
DETECTORS = ("sift", "orb", "akaze")
#: Guided matching tests all keypoint pairs at once above this share (search disc / image j's extent).
DENSE_GUIDED_AREA_SHARE = 0.25
#: ... but only while the keypoint pairs number at most this (the all-pairs arrays stay ~100 MB).
DENSE_GUIDED_MAX_PAIRS = 9_000_000
HYBRID_MODELS = ("pose", "homography")


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of feature matching and placement.

    Parameters
    ----------
    detector : str
        ``"sift"`` (default), ``"orb"`` or ``"akaze"``.
    max_features : int
        Keypoints kept per image.
    feature_max_side_px : int
        Images are downscaled so their longer side is at most this for detection [px].
    ratio : float
        Lowe's ratio test threshold.
    min_matches : int
        Fewest ratio-test matches to try a pair's homography.
    min_inliers : int
        Fewest RANSAC inliers to accept a pair.
    min_inlier_ratio : float
        Smallest inlier share of the matches to accept a pair.
    ransac_px : float
        RANSAC reprojection threshold [px, full-resolution image].
    min_spread : float
        Smallest area of the inliers' convex hull, as a share of the image, to accept a pair.
    max_scale_change : float
        A pair's homography may scale lengths by at most this factor (areas by its square), and
        by at least its inverse.
    max_pairs_window : int
        ``features`` with more than 30 frames matches only frames this many apart in sequence.
    refine : bool
        Run the joint least-squares refinement.
    feature_sigma_px : float
        Assumed 1-sigma error of a matched keypoint [px], which weighs matches against the prior.
    gate_sigmas : float
        Hybrid: a frame may move this many stated sigmas from its prior (plus ``gate_floor_px``).
    search_sigmas : float
        Hybrid: search radius around the predicted match position, in stated sigmas.
    search_floor_px : float
        Hybrid: smallest search radius [px].
    gate_floor_px : float
        Hybrid: disagreement always tolerated [px of ground sampling], covering relief parallax.
    angle_tolerance_deg : float
        Hybrid: keypoint orientations must agree with the prior's rotation within this [deg].
    scale_tolerance : float
        Hybrid: keypoint size ratios must agree with the prior's scale within this factor.
    ground_z_m : float
        Height of the ground plane in the world frame [m].
    hybrid_model : str
        Hybrid's joint refinement: ``"pose"`` (default) refines each frame's camera pose, 6
        parameters (:func:`heteronav.mapping.pose_refine.refine_poses`); ``"homography"`` refines a
        free 8-parameter homography per frame, as ``features`` does. Either way the group is then
        tied to the ground by one similarity fitted to the telemetry priors.
    check_telemetry : bool
        ``features`` and ``hybrid``: compare each frame's feature placement with its telemetry and flag
        yaw, position and height disagreements (:mod:`heteronav.mapping.telemetry_check`). Hybrid
        then corrects the flagged frames' telemetry with the images' evidence (a 180 deg yaw flip
        when the features confirm it) and registers again; features leaves them out of the tie to
        the ground.
    """

    detector: str = "sift"
    max_features: int = 2000
    feature_max_side_px: int = 1000
    ratio: float = 0.75
    min_matches: int = 20
    min_inliers: int = 15
    min_inlier_ratio: float = 0.3
    ransac_px: float = 3.0
    min_spread: float = 0.08
    max_scale_change: float = 2.0
    max_pairs_window: int = 4
    refine: bool = True
    feature_sigma_px: float = 1.0
    gate_sigmas: float = 5.0
    search_sigmas: float = 3.0
    search_floor_px: float = 12.0
    gate_floor_px: float = 3.0
    angle_tolerance_deg: float = 20.0
    scale_tolerance: float = 1.6
    ground_z_m: float = 0.0
    hybrid_model: str = "pose"
    check_telemetry: bool = True

    def __post_init__(self) -> None:
        if self.hybrid_model not in HYBRID_MODELS:
            raise InputError(f"hybrid_model: expected one of {', '.join(HYBRID_MODELS)}, got {self.hybrid_model!r}")
        if self.detector not in DETECTORS:
            raise InputError(f"detector: expected one of {', '.join(DETECTORS)}, got {self.detector!r}")
        if not 0 < self.ratio < 1:
            raise InputError(f"ratio: expected a value in (0, 1), got {self.ratio}")
        for name in ("min_matches", "min_inliers", "max_features", "feature_max_side_px"):
            if int(getattr(self, name)) < 4:
                raise InputError(f"{name}: expected an integer >= 4, got {getattr(self, name)}")
        for name in ("ransac_px", "feature_sigma_px", "gate_sigmas", "search_sigmas", "angle_tolerance_deg"):
            positive(name, getattr(self, name))
        in_range("scale_tolerance", self.scale_tolerance, 1.0, low_open=True)
        in_range("max_scale_change", self.max_scale_change, 1.0, low_open=True)
        for name in ("min_inlier_ratio", "min_spread"):
            in_range(name, getattr(self, name), 0.0, 1.0)
        for name in ("search_floor_px", "gate_floor_px"):
            in_range(name, getattr(self, name), 0.0)


@dataclass(frozen=True)
class Placement:
    """Where one frame went, or why it did not.

    Attributes
    ----------
    name : str
    placed : bool
    ground_from_image : (3, 3) ndarray or None
        Image pixel (u, v, 1) -> world ground (x, y, 1) [m]; None when not placed.
    source : str
        ``"telemetry"`` (pose, or a hybrid frame that kept its prior), ``"features"``, ``"refined"``
        (hybrid: features and prior together) or ``"none"``.
    reason : str
        Empty when placed as the method intends; otherwise why not, or why the prior was kept.
    n_pairs : int
        Accepted feature pairs that involve this frame.
    n_inliers : int
        RANSAC inliers over those pairs.
    prior_shift_m : float
        Hybrid and features: largest distance between this placement and the telemetry prior at the
        image corners and centre [m]; NaN without a prior.
    flags : tuple of str
        Where the telemetry contradicts the images (a yaw flag contains ``yaw``, a position flag
        ``gps``, a height flag ``altitude``), and what was done about it.
    width, height : int
        Size [px] of the image that ``ground_from_image`` applies to.
    """

    name: str
    placed: bool
    ground_from_image: np.ndarray | None
    source: str
    reason: str = ""
    n_pairs: int = 0
    n_inliers: int = 0
    prior_shift_m: float = float("nan")
    flags: tuple = ()
    width: int = 0
    height: int = 0

    def to_dict(self) -> dict:
        return {"name": self.name, "placed": self.placed, "source": self.source, "reason": self.reason,
                "ground_from_image": None if self.ground_from_image is None else self.ground_from_image.tolist(),
                "width": self.width, "height": self.height, "flags": list(self.flags),
                "n_pairs": self.n_pairs, "n_inliers": self.n_inliers,
                "prior_shift_m": None if not np.isfinite(self.prior_shift_m) else self.prior_shift_m}


@dataclass(frozen=True)
class PairMatch:
    """An accepted pair: ``H_i_from_j`` maps frame j's pixels to frame i's; inlier pixels of each."""

    i: int
    j: int
    H_i_from_j: np.ndarray
    uv_i: np.ndarray
    uv_j: np.ndarray
    n_matches: int


@dataclass(frozen=True)
class Registration:
    """Result of :func:`register_frames`: per-frame placements, accepted pairs and timings."""

    method: str
    placements: tuple[Placement, ...]
    pairs: tuple[PairMatch, ...] = ()
    georeferenced: bool = True
    seconds: float = 0.0
    pair_failures: dict = field(default_factory=dict)
    check: TelemetryCheck | None = None

    def counts(self) -> dict:
        """Frames refined by features, placed on telemetry alone, unplaced, and flagged (by kind)."""
        pl = self.placements
        flagged = [p for p in pl if p.flags]
        return {"frames": len(pl), "placed": sum(p.placed for p in pl),
                "refined_by_features": sum(p.placed and p.source in ("refined", "features") for p in pl),
                "telemetry_only": sum(p.placed and p.source == "telemetry" for p in pl),
                "not_placed": sum(not p.placed for p in pl), "flagged": len(flagged),
                "flagged_yaw": sum(any("yaw" in f for f in p.flags) for p in pl),
                "flagged_gps": sum(any(f.startswith("gps") for f in p.flags) for p in pl),
                "flagged_altitude": sum(any(f.startswith("altitude") for f in p.flags) for p in pl)}


# ----------------------------------------------------------------------------------------------
# pose


def prior_ground_from_image(frame: Frame, ground_z_m: float = 0.0) -> np.ndarray | None:
    """Telemetry homography image pixel -> ground (x, y) [m]: inverse of ``K [r1 r2 t]`` (or None)."""
    if frame.world_from_camera is None:
        return None
    c = frame.world_from_camera.translation
    if c[2] <= ground_z_m or frame.world_from_camera.rotation[2, 2] >= 0:
        return None  # below the ground, or the optical axis points up: the plane is not in view
    H = np.linalg.inv(image_from_ground(frame.camera.K, frame.world_from_camera, ground_z_m))
    return H / H[2, 2]


def _control_points(frame: Frame) -> np.ndarray:
    w, h = frame.camera.width - 1.0, frame.camera.height - 1.0
    return np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)


def _frame_gsd_m(frame: Frame, G: np.ndarray) -> float:
    """Ground sampling distance [m/px] at the image centre of a placement."""
    c = np.array([[frame.camera.width / 2, frame.camera.height / 2]])
    p = apply_homography(G, np.r_[c, c + [1, 0], c + [0, 1]])
    a, b = p[1] - p[0], p[2] - p[0]
    return float(np.sqrt(abs(a[0] * b[1] - a[1] * b[0])))


def _stated_sigma_m(frame: Frame, sigma: TelemetrySigma, ground_z_m: float) -> float:
    """Stated 1-sigma ground error at the image corners [m] for a frame with telemetry."""
    h = float(frame.world_from_camera.translation[2] - ground_z_m)
    half_diag = 0.5 * np.hypot(frame.camera.width, frame.camera.height) * h / frame.camera.fx
    return sigma.ground_sigma_m(h, half_diag)


def shift_m(G_a: np.ndarray, G_b: np.ndarray, frame: Frame) -> float:
    """Largest ground distance [m] between two placements of a frame at its corners and centre."""
    p = _control_points(frame)
    return float(np.max(np.linalg.norm(apply_homography(G_a, p) - apply_homography(G_b, p), axis=1)))


# ----------------------------------------------------------------------------------------------
# features


@dataclass(frozen=True)
class _Features:
    uv: np.ndarray  # (N, 2) full-resolution pixels
    desc: np.ndarray | None
    angle_deg: np.ndarray
    size_px: np.ndarray
    binary: bool


def detect_features(image: np.ndarray, config: RegistrationConfig) -> _Features:
    """Keypoints (full-resolution (u, v) pixels), descriptors, orientations [deg] and sizes [px]."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    s = min(1.0, config.feature_max_side_px / max(grey.shape))
    small = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else grey
    if config.detector == "sift":
        det = cv2.SIFT_create(nfeatures=config.max_features)
    elif config.detector == "orb":
        det = cv2.ORB_create(nfeatures=config.max_features)
    else:
        det = cv2.AKAZE_create()
    kps, desc = det.detectAndCompute(small, None)
    if config.detector == "akaze" and len(kps) > config.max_features:
        order = np.argsort([-k.response for k in kps])[: config.max_features]
        kps, desc = [kps[i] for i in order], desc[order]
    uv = np.array([k.pt for k in kps], float).reshape(-1, 2)
    uv = (uv + 0.5) / s - 0.5
    return _Features(uv, desc, np.array([k.angle for k in kps], float), np.array([k.size for k in kps], float) / s,
                     config.detector != "sift")


def _descriptor_distance(da: np.ndarray, db: np.ndarray, binary: bool) -> np.ndarray:
    """Row-wise distance between two (M, D) descriptor arrays: Hamming for binary, L2 otherwise."""
    if binary:
        return np.unpackbits(np.bitwise_xor(da, db), axis=1).sum(1).astype(float)
    return np.linalg.norm(da.astype(np.float32) - db.astype(np.float32), axis=1)


def _ratio_matches(fi: _Features, fj: _Features, ratio: float) -> np.ndarray:
    """(M, 2) index pairs (into fi, fj) passing the ratio test over all of j's keypoints."""
    if fi.desc is None or fj.desc is None or len(fi.uv) < 2 or len(fj.uv) < 2:
        return np.zeros((0, 2), int)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if fi.binary else cv2.NORM_L2)
    out = [(m[0].queryIdx, m[0].trainIdx) for m in matcher.knnMatch(fi.desc, fj.desc, k=2)
           if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return np.array(out, int).reshape(-1, 2)


def _masked_ratio_matches(fi: _Features, fj: _Features, qi: np.ndarray, tj: np.ndarray, ratio: float) -> np.ndarray:
    """The ratio test among the allowed candidate pairs ``(qi, tj)``, by OpenCV's matcher with a mask."""
    mask = np.zeros((len(fi.uv), len(fj.uv)), np.uint8)
    mask[qi, tj] = 1
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING if fi.binary else cv2.NORM_L2)
    out = []
    for m in matcher.knnMatch(fi.desc, fj.desc, k=2, mask=mask):
        if len(m) == 1 or (len(m) == 2 and m[0].distance < ratio * m[1].distance):
            out.append((m[0].queryIdx, m[0].trainIdx))
    return np.array(out, int).reshape(-1, 2)


def _guided_matches(fi: _Features, fj: _Features, H_j_from_i: np.ndarray, radius_px: float,
                    config: RegistrationConfig, dense: bool | None = None) -> np.ndarray:
    """Ratio-test matches among candidates that agree with the prior.

    A candidate of i's keypoint lies within ``radius_px`` of its predicted position in j, with an
    orientation within ``angle_tolerance_deg`` of the prior's rotation and a size within
    ``scale_tolerance`` of the prior's scale. The ratio test compares the best and second-best
    candidate (a keypoint with one candidate passes if the radius holds one). Small radii gather
    candidates with a k-d tree; a radius whose disc covers more than ``DENSE_GUIDED_AREA_SHARE`` of
    j's keypoint extent (``dense``, decided automatically when None) tests all pairs at once and runs
    the ratio test in OpenCV's matcher under a mask of the allowed pairs: the same result, faster.
    """
    if fi.desc is None or fj.desc is None or len(fi.uv) == 0 or len(fj.uv) == 0:
        return np.zeros((0, 2), int)
    pred = apply_homography(H_j_from_i, fi.uv)
    if dense is None:
        # the radius reaches past most of image j (a GNSS-sized prior): test every pair at once,
        # unless the all-pairs arrays would be large (huge max_features)
        dense = (np.pi * radius_px ** 2 > DENSE_GUIDED_AREA_SHARE * float(np.prod(np.ptp(fj.uv, axis=0)))
                 and len(fi.uv) * len(fj.uv) <= DENSE_GUIDED_MAX_PAIRS)
    if dense:
        d2 = (pred[:, 0:1] - fj.uv[None, :, 0]) ** 2 + (pred[:, 1:2] - fj.uv[None, :, 1]) ** 2
        qi, tj = np.nonzero(d2 <= radius_px ** 2)
    else:
        lists = cKDTree(fj.uv).query_ball_point(pred, r=radius_px)
        counts = np.fromiter((len(x) for x in lists), int, len(lists))
        qi = np.repeat(np.arange(len(fi.uv)), counts)
        tj = np.fromiter((t for x in lists for t in x), int, int(counts.sum()))
    if len(qi) == 0:
        return np.zeros((0, 2), int)
    eps = 2.0
    step = apply_homography(H_j_from_i, fi.uv + [eps, 0.0]) - pred
    ang = np.rad2deg(np.arctan2(step[:, 1], step[:, 0]))
    scl = np.linalg.norm(step, axis=1) / eps
    # OpenCV keypoint angles grow clockwise on screen (y down), like atan2 in pixel coordinates
    dang = (fj.angle_deg[tj] - fi.angle_deg[qi] - ang[qi] + 180.0) % 360.0 - 180.0
    size_ratio = fj.size_px[tj] / np.maximum(fi.size_px[qi] * scl[qi], 1e-9)
    ok = (np.abs(dang) < config.angle_tolerance_deg) & (size_ratio < config.scale_tolerance) \
        & (size_ratio > 1.0 / config.scale_tolerance)
    qi, tj = qi[ok], tj[ok]
    if len(qi) == 0:
        return np.zeros((0, 2), int)
    if dense:
        return _masked_ratio_matches(fi, fj, qi, tj, config.ratio)
    dist = _descriptor_distance(fi.desc[qi], fj.desc[tj], fi.binary)
    order = np.lexsort((dist, qi))
    qi, tj, dist = qi[order], tj[order], dist[order]
    first = np.r_[True, qi[1:] != qi[:-1]]
    starts = np.flatnonzero(first)
    has_second = np.r_[starts[1:], len(qi)] - starts > 1
    best = dist[starts]
    second = np.where(has_second, dist[np.minimum(starts + 1, len(qi) - 1)], np.inf)
    keep = best < config.ratio * second
    return np.stack([qi[starts[keep]], tj[starts[keep]]], axis=1)


def _hull_share(uv: np.ndarray, frame: Frame) -> float:
    if len(uv) < 3:
        return 0.0
    hull = cv2.convexHull(uv.astype(np.float32))
    return float(cv2.contourArea(hull)) / (frame.camera.width * frame.camera.height)


def match_pair(fi: _Features, fj: _Features, frame_i: Frame, frame_j: Frame, config: RegistrationConfig,
               H_j_from_i_prior: np.ndarray | None = None, radius_px: float | None = None,
               rng=None) -> tuple[PairMatch | None, str]:
    """Match two frames; return the accepted pair (or None) and the reason for a rejection."""
    if H_j_from_i_prior is not None:
        m = _guided_matches(fi, fj, H_j_from_i_prior, radius_px, config)
    else:
        m = _ratio_matches(fi, fj, config.ratio)
    if len(m) < config.min_matches:
        return None, f"too few matches ({len(m)} < {config.min_matches})"
    src, dst = fj.uv[m[:, 1]], fi.uv[m[:, 0]]
    seed = int(np.random.default_rng(rng).integers(0, 2 ** 31 - 1))
    cv2.setRNGSeed(seed)
    H, inl = cv2.findHomography(src, dst, cv2.RANSAC, config.ransac_px, maxIters=4000, confidence=0.999)
    if H is None or inl is None:
        return None, "RANSAC found no homography"
    inl = inl.ravel().astype(bool)
    n_in = int(inl.sum())
    if n_in < config.min_inliers:
        return None, f"too few inliers ({n_in} < {config.min_inliers})"
    if n_in < config.min_inlier_ratio * len(m):
        return None, f"inlier share too low ({n_in}/{len(m)} < {config.min_inlier_ratio:g})"
    H = H / H[2, 2]
    det = float(np.linalg.det(H[:2, :2]))
    if not (1.0 / config.max_scale_change ** 2 < det < config.max_scale_change ** 2):
        return None, f"implausible homography (area scale {det:.3g})"
    spread = min(_hull_share(dst[inl], frame_i), _hull_share(src[inl], frame_j))
    if spread < config.min_spread:
        return None, f"inliers too clustered (hull {spread:.3f} of the image < {config.min_spread:g})"
    return PairMatch(-1, -1, H, dst[inl], src[inl], len(m)), ""


# ----------------------------------------------------------------------------------------------
# global placement


def _normaliser(frame: Frame) -> np.ndarray:
    s = 2.0 / max(frame.camera.width, frame.camera.height)
    return np.array([[s, 0, -s * frame.camera.width / 2], [0, s, -s * frame.camera.height / 2], [0, 0, 1.0]])


def _compose(G0: np.ndarray, T: np.ndarray, T_inv: np.ndarray, d: np.ndarray) -> np.ndarray:
    D = np.eye(3) + np.array([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], 0.0]])
    return G0 @ T_inv @ D @ T


_PARAM_INDEX = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 0), (2, 1))


def _homog(uv: np.ndarray) -> np.ndarray:
    return np.c_[uv, np.ones(len(uv))]


def refine_placements(frames: list[Frame], G_init: dict[int, np.ndarray], pairs: list[PairMatch],
                      fixed: set[int], scale: dict[int, float], priors: dict[int, np.ndarray] | None = None,
                      prior_sigma: dict[int, float] | None = None, max_per_pair: int = 80, rng=None) -> dict[int, np.ndarray]:
    """Joint least squares over every frame's homography.

    Residuals: for each inlier match ``(uv_i, uv_j)``, ``(G_i uv_i - G_j uv_j) / scale`` (in the
    output frame's units, divided by the 1-sigma match error ``scale``), and, for frames with a
    prior, ``(G_i p - G_prior p) / prior_sigma`` at the image corners and centre. The Jacobian
    is analytic and sparse (trust-region reflective, LSMR), with a Huber loss at 3 sigma.
    """
    free = [k for k in sorted(G_init) if k not in fixed]
    if not free:
        return dict(G_init)
    col = {k: 8 * n for n, k in enumerate(free)}
    gen = np.random.default_rng(rng)
    T = {k: _normaliser(frames[k]) for k in G_init}
    Ti = {k: np.linalg.inv(v) for k, v in T.items()}
    blocks = []
    for p in pairs:
        if p.i not in G_init or p.j not in G_init or (p.i in fixed and p.j in fixed):
            continue
        idx = np.arange(len(p.uv_i))
        if len(idx) > max_per_pair:
            idx = gen.choice(idx, max_per_pair, replace=False)
        w = 1.0 / np.sqrt(0.5 * (scale[p.i] ** 2 + scale[p.j] ** 2))
        blocks.append(("pair", p.i, p.j, p.uv_i[idx], p.uv_j[idx], w))
    if priors:
        for k in free:
            if k in priors:
                blocks.append(("prior", k, -1, _control_points(frames[k]), apply_homography(priors[k], _control_points(frames[k])),
                               1.0 / prior_sigma[k]))
    n_res = sum(2 * len(b[3]) for b in blocks)
    if n_res == 0:
        return dict(G_init)
    A = {k: G_init[k] @ Ti[k] for k in G_init}
    Y = [(_homog(b[3]) @ T[b[1]].T, None if b[0] == "prior" else _homog(b[4]) @ T[b[2]].T) for b in blocks]

    def project(x, k, y):
        """Projected points (n, 2), and (n, 8, 2) derivatives w.r.t. frame k's 8 parameters (or None)."""
        D = np.eye(3)
        if k in col:
            d = x[col[k]:col[k] + 8]
            D = D + np.array([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], 0.0]])
        z = y @ D.T
        w = z @ A[k].T
        p = w[:, :2] / w[:, 2:3]
        if k not in col:
            return p, None
        J = np.empty((len(y), 8, 2))
        for n_, (a, b) in enumerate(_PARAM_INDEX):
            dw = A[k][:, a][None, :] * y[:, b:b + 1]
            J[:, n_, :] = (dw[:, :2] - p * dw[:, 2:3]) / w[:, 2:3]
        return p, J

    def residuals(x):
        out = []
        for (kind, i, j, a, b, w), (yi, yj) in zip(blocks, Y):
            pi, _ = project(x, i, yi)
            if kind == "pair":
                pj, _ = project(x, j, yj)
                out.append(((pi - pj) * w).ravel())
            else:
                out.append(((pi - b) * w).ravel())
        return np.concatenate(out)

    def jacobian(x):
        rows, cols, vals = [], [], []
        r0 = 0
        for (kind, i, j, a, b, w), (yi, yj) in zip(blocks, Y):
            n = len(a)
            ridx = r0 + np.arange(2 * n).reshape(n, 2)
            for k, y, sgn in ((i, yi, 1.0), (j, yj, -1.0)):
                if k < 0 or y is None or k not in col:
                    continue
                _, J = project(x, k, y)
                rr = np.broadcast_to(ridx[:, None, :], (n, 8, 2))
                cc = np.broadcast_to((col[k] + np.arange(8))[None, :, None], (n, 8, 2))
                rows.append(rr.ravel())
                cols.append(cc.ravel())
                vals.append((sgn * w * J).ravel())
            r0 += 2 * n
        J = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n_res, 8 * len(free))).tocsr()
        return J.toarray() if dense else J

    dense = 8 * len(free) <= DENSE_REFINE_MAX_PARAMS

    def current(x, k):
        if k in col:
            return _compose(G_init[k], T[k], Ti[k], x[col[k]:col[k] + 8])
        return G_init[k]

    res = least_squares(residuals, np.zeros(8 * len(free)), jac=jacobian, method="trf", loss="huber",
                        f_scale=3.0, x_scale="jac", max_nfev=50,
                        tr_solver="exact" if dense else "lsmr")
    out = dict(G_init)
    for k in free:
        G = current(res.x, k)
        out[k] = G / G[2, 2]
    return out


def _spanning_init(n: int, root: int, pairs: list[PairMatch], G_root: np.ndarray) -> dict[int, np.ndarray]:
    """Homographies of the root's connected component, composed along the strongest pairs (Prim)."""
    G: dict[int, np.ndarray] = {}
    edges = [(len(p.uv_i), p.i, p.j, p.H_i_from_j) for p in pairs]
    for r, a, b, H_a_from_b, rev in spanning_order(range(n), edges, root=root):
        if r != root:
            break
        if a is None:
            G[b] = G_root
            continue
        Gb = G[a] @ (np.linalg.inv(H_a_from_b) if rev else H_a_from_b)
        G[b] = Gb / Gb[2, 2]
    return G


def _similarity_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(3, 3) similarity minimising |S src - dst|^2 (Umeyama, no reflection) for (N, 2) points."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, s, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    c = float(np.trace(np.diag(s) @ D) / max((a ** 2).sum() / len(src), 1e-300))
    S = np.eye(3)
    S[:2, :2] = c * R
    S[:2, 2] = md - c * R @ ms
    return S


# ----------------------------------------------------------------------------------------------
# the three methods


def _register_pose(frames: list[Frame], config: RegistrationConfig) -> list[Placement]:
    out = []
    for f in frames:
        G = prior_ground_from_image(f, config.ground_z_m)
        if G is None:
            reason = "no telemetry" if f.world_from_camera is None else "telemetry pose does not see the ground plane"
            out.append(Placement(f.name, False, None, "none", reason))
        else:
            out.append(Placement(f.name, True, G, "telemetry", prior_shift_m=0.0))
    return out


def _candidate_pairs(frames: list[Frame], priors: dict[int, np.ndarray], method: str,
                     config: RegistrationConfig, inflate_m: dict[int, float]) -> list[tuple[int, int]]:
    n = len(frames)
    if method == "features":
        if n <= 30:
            return [(i, j) for i in range(n) for j in range(i + 1, n)]
        return [(i, j) for i in range(n) for j in range(i + 1, min(n, i + 1 + config.max_pairs_window))]
    polys = {}
    for k, G in priors.items():
        c = apply_homography(G, _control_points(frames[k])[:4]).astype(np.float32)
        centre = c.mean(0)
        d = c - centre
        c = centre + d * (1.0 + inflate_m[k] / max(np.linalg.norm(d, axis=1).min(), 1e-9))
        polys[k] = c
    out = []
    for i in sorted(polys):
        for j in sorted(polys):
            if j <= i:
                continue
            area, _ = cv2.intersectConvexConvex(polys[i], polys[j])
            if area > 0.05 * min(cv2.contourArea(polys[i]), cv2.contourArea(polys[j])):
                out.append((i, j))
    return out


def register_frames(frames: list[Frame], method: str = "hybrid", *, config: RegistrationConfig | None = None,
                    sigma: TelemetrySigma | None = None, rng=None,
                    progress: ProgressHook | None = None) -> Registration:
    """Place every frame on the ground plane.

    Parameters
    ----------
    frames : list of Frame
        Undistorted images with their camera and (optionally) telemetry pose.
    method : {"pose", "features", "hybrid"}
    config : RegistrationConfig, optional
    sigma : TelemetrySigma, optional
        The telemetry's stated error (hybrid's prior weight and gate); default :class:`TelemetrySigma`.
    rng : Generator or int, optional
        Seeds RANSAC and the subsampling of matches.
    progress : ProgressHook, optional

    Returns
    -------
    Registration
        One :class:`Placement` per frame, in order. Frames that cannot be placed say why.

    Raises
    ------
    InputError
        For an unknown method or an empty frame list.
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if not frames:
        raise InputError("frames: no frames to stitch")
    config = config or RegistrationConfig()
    sigma = sigma or TelemetrySigma()
    gen = np.random.default_rng(rng)
    if method == "pose":
        pl = _register_pose(frames, config)
        return Registration(method, _sized(frames, pl), (), True, time.perf_counter() - t0)
    feats = []
    for k, f in enumerate(frames):
        feats.append(detect_features(f.image, config))
        if progress:
            progress(k + 1, len(frames), "detecting features")
    reg = _register_matched(frames, method, feats, config, sigma, gen, progress)
    if not config.check_telemetry or reg.check is None or not reg.check.flagged:
        return replace(reg, seconds=time.perf_counter() - t0)
    chk = reg.check
    notes = {k: list(v) for k, v in chk.flags.items() if v}
    if method == "features":
        # the flagged frames' telemetry stays out of the tie to the ground (their images still place them)
        reg = _register_matched(frames, method, feats, replace(config, check_telemetry=False), sigma, gen, None,
                                exclude_from_tie=set(notes))
        for k in notes:
            notes[k].append("left out of the tie to the ground")
    else:
        # correct the flagged frames' telemetry with the images' evidence and register again
        fixed = list(frames)
        for k in notes:
            f = frames[k]
            # the flipped-yaw hypothesis, when the features confirm it, turns the yaw by exactly 180 deg
            yaw = np.pi if k in chk.flipped else (chk.yaw_rad[k] if any("yaw" in x for x in notes[k]) else 0.0)
            shift = chk.shift_m[k] if any(x.startswith("gps") for x in notes[k]) else (0.0, 0.0)
            ls = chk.log_scale[k] if any(x.startswith("altitude") for x in notes[k]) else 0.0
            fixed[k] = replace(f, world_from_camera=corrected_pose(f.world_from_camera, yaw_rad=yaw, shift_xy_m=shift,
                                                                   log_scale=ls, ground_z_m=config.ground_z_m))
            notes[k].append("telemetry corrected from the images"
                            + (" (yaw turned by 180 deg)" if k in chk.flipped else ""))
        reg = _register_matched(fixed, method, feats, replace(config, check_telemetry=False), sigma, gen, None)
    pl = tuple(replace(p, flags=tuple(notes.get(k, ()))) for k, p in enumerate(reg.placements))
    return replace(reg, placements=pl, check=chk, seconds=time.perf_counter() - t0)


def _sized(frames: list[Frame], placements) -> tuple[Placement, ...]:
    return tuple(replace(p, width=f.camera.width, height=f.camera.height) for f, p in zip(frames, placements))


def _register_matched(frames, method, feats, config, sigma, gen, progress, exclude_from_tie=frozenset()) -> Registration:
    """Pair matching and placement of ``features`` / ``hybrid`` (features already detected)."""
    n = len(frames)
    priors = {k: G for k, f in enumerate(frames) if (G := prior_ground_from_image(f, config.ground_z_m)) is not None}
    stated = {k: _stated_sigma_m(frames[k], sigma, config.ground_z_m) for k in priors}
    gsd = {k: _frame_gsd_m(frames[k], priors[k]) for k in priors}
    inflate = {k: config.search_sigmas * stated[k] for k in priors}
    cand = _candidate_pairs(frames, priors, method, config, inflate)
    pairs: list[PairMatch] = []
    evidence = []  # (i, j, H_i_from_j, weight) fitted to features alone: the telemetry check's input
    failures: dict[str, str] = {}
    for c, (i, j) in enumerate(cand):
        Hp, rad = None, None
        if method == "hybrid":
            Hp = np.linalg.inv(priors[j]) @ priors[i]
            rad_m = config.search_sigmas * np.hypot(stated[i], stated[j])
            rad = max(rad_m / gsd[j], config.search_floor_px)
        pm, why = match_pair(feats[i], feats[j], frames[i], frames[j], config, Hp, rad, rng=gen)
        if pm is None and method == "hybrid" and config.check_telemetry:
            # the prior found nothing: do the images, matched without it, contradict the telemetry?
            free, _ = match_pair(feats[i], feats[j], frames[i], frames[j], config, rng=gen)
            if free is not None:
                evidence.append((i, j, free.H_i_from_j, len(free.uv_i)))
        if pm is None:
            failures[f"{frames[i].name}|{frames[j].name}"] = why
        else:
            evidence.append((i, j, pm.H_i_from_j, len(pm.uv_i)))
            if method == "hybrid":
                # the pair must agree with the two priors to within their stated errors
                Gj_via_i = priors[i] @ pm.H_i_from_j
                gate = config.gate_sigmas * np.hypot(stated[i], stated[j]) + config.gate_floor_px * gsd[j]
                dis = shift_m(Gj_via_i, priors[j], frames[j])
                if dis > gate:
                    failures[f"{frames[i].name}|{frames[j].name}"] = (
                        f"pair disagrees with telemetry by {dis:.3g} m > {gate:.3g} m")
                    continue
            pairs.append(PairMatch(i, j, pm.H_i_from_j, pm.uv_i, pm.uv_j, pm.n_matches))
        if progress:
            progress(c + 1, len(cand), "matching pairs")
    chk = None
    if config.check_telemetry and evidence:
        chk = check_telemetry(frames, priors, evidence, stated, gsd, sigma, gate_sigmas=config.gate_sigmas,
                              gate_floor_px=config.gate_floor_px, feature_sigma_px=config.feature_sigma_px,
                              ground_z_m=config.ground_z_m)
    n_pairs = np.zeros(n, int)
    n_inl = np.zeros(n, int)
    for p in pairs:
        for k in (p.i, p.j):
            n_pairs[k] += 1
            n_inl[k] += len(p.uv_i)

    def _why_alone(k: int) -> str:
        mine = [v for key, v in failures.items() if frames[k].name in key.split("|")]
        return mine[0] if mine else "no overlapping frame to match"

    if method == "features":
        tie = {k: G for k, G in priors.items() if k not in exclude_from_tie}
        pl = _place_features(frames, pairs, priors, tie, n_pairs, n_inl, config, gen, _why_alone)
        georef = bool(tie) and any(p.placed for p in pl)
        return Registration(method, _sized(frames, pl), tuple(pairs), georef, 0.0, failures, chk)
    pl = _place_hybrid(frames, pairs, priors, stated, gsd, sigma, n_pairs, n_inl, config, gen, _why_alone)
    return Registration(method, _sized(frames, pl), tuple(pairs), True, 0.0, failures, chk)


def _components(n: int, pairs: list[PairMatch]) -> list[list[int]]:
    """Connected groups of frames in the pair graph (singletons included), largest first."""
    return components(n, [(p.i, p.j) for p in pairs])


def _place_group(frames, group: list[int], pairs, priors, n_inl, config, gen,
                 tie=None) -> tuple[dict[int, np.ndarray], bool]:
    """Relative placement of one connected group, tied to the ground by a similarity to its priors.

    The group's best-connected frame is the anchor (identity); the others are composed along the
    strongest pairs and refined jointly in anchor pixels (the anchor fixed, so no scale collapse).
    Then ``ground = S @ prior_anchor @ relative``, with the similarity ``S`` (scale, rotation,
    shift) fitted over the corners and centres of every frame of the group that has a prior.
    ``tie`` (default ``priors``) holds the priors the similarity is fitted to.
    Returns the placements and whether they are georeferenced.
    """
    tie = priors if tie is None else tie
    members = set(group)
    sub = [p for p in pairs if p.i in members and p.j in members]
    root = max(group, key=lambda k: n_inl[k])
    G = _spanning_init(len(frames), root, sub, np.eye(3))
    if config.refine and len(G) > 1:
        G = refine_placements(frames, G, sub, {root}, {k: config.feature_sigma_px for k in G}, rng=gen)
    georef = [k for k in G if k in tie]
    if not georef or root not in priors:
        return G, False
    base = priors[root]
    return _tied_to_priors(frames, {k: base @ Gk for k, Gk in G.items()}, georef, tie), True


def _tied_to_priors(frames, G: dict[int, np.ndarray], georef: list[int], priors) -> dict[int, np.ndarray]:
    """``S @ G[k]`` for every k, with the similarity ``S`` fitted from the placements of the frames
    ``georef`` to their priors at the image corners and centres."""
    src = np.concatenate([apply_homography(G[k], _control_points(frames[k])) for k in georef])
    dst = np.concatenate([apply_homography(priors[k], _control_points(frames[k])) for k in georef])
    S = _similarity_fit(src, dst)
    out = {}
    for k, Gk in G.items():
        Gk = S @ Gk
        out[k] = Gk / Gk[2, 2]
    return out


def _place_features(frames, pairs, priors, tie, n_pairs, n_inl, config, gen, why_alone) -> list[Placement]:
    if not pairs:
        return [Placement(f.name, False, None, "none", f"not matched: {why_alone(k)}") for k, f in enumerate(frames)]
    main = _components(len(frames), pairs)[0]
    G, _ = _place_group(frames, main, pairs, priors, n_inl, config, gen, tie)
    out = []
    for k, f in enumerate(frames):
        if k in G:
            shift = shift_m(G[k], priors[k], f) if k in priors else float("nan")
            out.append(Placement(f.name, True, G[k], "features", "", int(n_pairs[k]), int(n_inl[k]), shift))
        elif n_pairs[k]:
            out.append(Placement(f.name, False, None, "none", "not connected to the main group of matched frames",
                                 int(n_pairs[k]), int(n_inl[k])))
        else:
            out.append(Placement(f.name, False, None, "none", f"not matched: {why_alone(k)}"))
    return out


def _place_hybrid(frames, pairs, priors, stated, gsd, sigma, n_pairs, n_inl, config, gen,
                  why_alone) -> list[Placement]:
    """Each connected group refined (poses, or free homographies), tied to its priors, gated per frame."""
    G: dict[int, np.ndarray] = {}
    src: dict[int, str] = {}
    reason: dict[int, str] = {}
    for group in _components(len(frames), pairs):
        if len(group) == 1:
            k = group[0]
            if k in priors:
                G[k], src[k], reason[k] = priors[k], "telemetry", f"kept telemetry prior: {why_alone(k)}"
            continue
        # hybrid pairs only frames with a pose, so every frame of a group has a prior
        if config.refine and config.hybrid_model == "pose":
            members = set(group)
            Gg = refine_poses({k: frames[k].camera.K for k in group},
                              {k: frames[k].world_from_camera for k in group},
                              [p for p in pairs if p.i in members and p.j in members], sigma,
                              config.feature_sigma_px, config.ground_z_m, rng=gen)
            Gg = _tied_to_priors(frames, Gg, group, priors)
        else:
            Gg, _ = _place_group(frames, group, pairs, priors, n_inl, config, gen)
        for k in group:
            gate = config.gate_sigmas * stated[k] + config.gate_floor_px * gsd[k]
            d = shift_m(Gg[k], priors[k], frames[k])
            if d > gate:
                G[k], src[k] = priors[k], "telemetry"
                reason[k] = f"kept telemetry prior: refinement moved it {d:.3g} m > gate {gate:.3g} m"
            else:
                G[k], src[k] = Gg[k], "refined"
    out = []
    for k, f in enumerate(frames):
        if k not in G:
            out.append(Placement(f.name, False, None, "none",
                                 "no telemetry: hybrid matches only frames with a pose (features can place it)"))
            continue
        shift = shift_m(G[k], priors[k], f) if k in priors else float("nan")
        out.append(Placement(f.name, True, G[k], src[k], reason.get(k, ""), int(n_pairs[k]), int(n_inl[k]), shift))
    return out


__all__ = ["DETECTORS", "METHODS", "PairMatch", "Placement", "Registration", "RegistrationConfig", "detect_features",
           "match_pair", "prior_ground_from_image", "refine_placements", "register_frames", "shift_m"]
