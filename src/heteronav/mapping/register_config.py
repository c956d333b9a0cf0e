"""Settings of stitching's registration (:func:`heteronav.mapping.register.register_frames`)."""

from __future__ import annotations

from dataclasses import dataclass

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.perception.features import DETECTORS

METHODS = ("pose", "features", "hybrid")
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
    min_overlap : float
        Hybrid: two frames are a candidate pair when their telemetry footprints overlap by at least
        this share of the smaller one (:func:`heteronav.mapping.priors.candidate_pairs`).
    neighbours_per_side : int
        Hybrid: each frame keeps its this many best-overlapping candidates on each side of its
        image (right, left, below, above: along its flight line and across it); 0 keeps all.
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
    min_overlap: float = 0.1
    neighbours_per_side: int = 2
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
        if int(self.neighbours_per_side) != self.neighbours_per_side or self.neighbours_per_side < 0:
            raise InputError(f"neighbours_per_side: expected an integer >= 0, got {self.neighbours_per_side}")
        for name in ("min_inlier_ratio", "min_spread"):
            in_range(name, getattr(self, name), 0.0, 1.0)
        in_range("min_overlap", self.min_overlap, 0.0, 1.0, low_open=True)
        for name in ("search_floor_px", "gate_floor_px"):
            in_range(name, getattr(self, name), 0.0)


__all__ = ["DETECTORS", "HYBRID_MODELS", "METHODS", "RegistrationConfig"]
