"""Telemetry that contradicts the images: per-frame yaw, position and height checks from feature pairs.

Each accepted feature pair ``(i, j)`` (``H_i_from_j``: frame j's pixels -> frame i's) places frame j
through frame i's telemetry: ``G_j_via_i = G_i @ H_i_from_j``. Compared with j's own telemetry
placement ``G_j`` at j's image centre, it measures what the telemetry gets wrong **relative to
frame i**:

- yaw: the angle between the two placements' image +u directions on the ground,
  ``d_ij = c_j - c_i`` where ``c_k`` is frame k's yaw correction (true minus telemetry);
- position: the ground shift of j's image centre, ``o_j - o_i``;
- height: the log of the ratio of the two placements' ground sampling, ``log s_j - log s_i``.

Per frame the corrections are solved over the pair graph with the telemetry as the gauge: the
majority of frames keeps its telemetry. Yaw: a spanning tree along the strongest pairs, then a
shift by the circular median. Position and height: robust least squares (soft-L1) of the pair
differences plus a prior of zero correction per frame, so that frames whose telemetry agrees with
its neighbours stay at zero and an outlier takes the whole disagreement.

A frame is flagged when its yaw correction exceeds :data:`YAW_FLAG_DEG`, its position correction
exceeds the stated-sigma gate (``gate_sigmas`` x the stated ground sigma + ``gate_floor_px``
ground pixels), or its height correction exceeds ``gate_sigmas`` x the stated relative height
sigma (plus 2 %). Flags are strings; a yaw flag contains the word ``yaw``, a position flag ``gps``,
a height flag ``altitude``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from heteronav.geometry.homography import apply_homography
from heteronav.geometry.pose import Pose
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.graph import spanning_order

#: The robust solves with at most this many unknowns use a dense Jacobian (an exact trust-region
#: step); larger ones a sparse one (LSMR), so that a survey of hundreds of frames stays linear. (It was
#: 600: the position solve of 288 field frames, 576 unknowns, took 2.9 CPU s dense and 0.04 s sparse,
#: the two answers 3 mm apart, against gates of metres.)
DENSE_MAX_PARAMS = 100
#: A frame whose telemetry yaw disagrees with the images by more than this is flagged [deg].
YAW_FLAG_DEG = 20.0
#: A yaw correction within this of 180 deg confirms the flipped-yaw hypothesis [deg].
FLIP_TOLERANCE_DEG = 20.0


@dataclass(frozen=True)
class PairEvidence:
    """One feature pair's placement of frame j through frame i's telemetry (see the module docstring).

    Attributes
    ----------
    i, j : int
    weight : float
        Inlier count.
    yaw_rad : float
        ``c_j - c_i`` [rad], wrapped to (-pi, pi].
    shift_m : (2,) ndarray
        ``o_j - o_i`` [m, world x y].
    log_scale : float
        ``log s_j - log s_i``.
    """

    i: int
    j: int
    weight: float
    yaw_rad: float
    shift_m: np.ndarray
    log_scale: float


@dataclass(frozen=True)
class TelemetryCheck:
    """Per-frame corrections the images ask for, and the flags they raise.

    Attributes
    ----------
    yaw_rad, shift_m, log_scale : dict
        Frame index -> yaw correction [rad], centre correction (2,) [m], log height ratio; only
        frames with at least one pair.
    flags : dict[int, list[str]]
        Frame index -> flags (empty list when the telemetry agrees).
    flipped : set[int]
        Frames whose yaw correction is 180 deg within :data:`FLIP_TOLERANCE_DEG`.
    n_pairs : int
        Pairs the check used.
    """

    yaw_rad: dict = field(default_factory=dict)
    shift_m: dict = field(default_factory=dict)
    log_scale: dict = field(default_factory=dict)
    flags: dict = field(default_factory=dict)
    flipped: set = field(default_factory=set)
    n_pairs: int = 0

    @property
    def flagged(self) -> set[int]:
        """Frames with at least one flag."""
        return {k for k, v in self.flags.items() if v}


def _centre(frame: Frame) -> np.ndarray:
    return np.array([[(frame.camera.width - 1) / 2, (frame.camera.height - 1) / 2]])


def _local(G: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Ground point of pixel c, the heading of the image +u axis there [rad], and log ground sampling."""
    p = apply_homography(G, np.r_[c, c + [1.0, 0.0], c + [0.0, 1.0]])
    a, b = p[1] - p[0], p[2] - p[0]
    return p[0], float(np.arctan2(a[1], a[0])), 0.5 * float(np.log(max(abs(a[0] * b[1] - a[1] * b[0]), 1e-300)))


def pair_evidence(frames: list[Frame], priors: dict[int, np.ndarray], i: int, j: int,
                  H_i_from_j: np.ndarray, weight: float) -> PairEvidence:
    """What one pair says about frame j's telemetry relative to frame i's."""
    c = _centre(frames[j])
    p_via, a_via, s_via = _local(priors[i] @ H_i_from_j, c)
    p_own, a_own, s_own = _local(priors[j], c)
    d = float(np.angle(np.exp(1j * (a_via - a_own))))
    return PairEvidence(i, j, float(weight), d, p_via - p_own, s_via - s_own)


def _solve_yaw(nodes: list[int], ev: list[PairEvidence]) -> dict[int, float]:
    """Yaw correction per node: spanning tree along the strongest pairs, then the circular median at 0."""
    edges = [(e.weight, e.i, e.j, e.yaw_rad) for e in ev]
    c: dict[int, float] = {}
    for _, parent, child, d, rev in spanning_order(nodes, edges):
        c[child] = 0.0 if parent is None else c[parent] + (-d if rev else d)
    vals = np.array([c[k] for k in c])
    # circular median: the value minimising the summed angular distance, among the values themselves
    dist = np.abs(np.angle(np.exp(1j * (vals[:, None] - vals[None, :])))).sum(1)
    m = vals[int(np.argmin(dist))]
    return {k: float(np.angle(np.exp(1j * (v - m)))) for k, v in c.items()}


def _solve_linear(nodes: list[int], ev: list[PairEvidence], value, dim: int, sigma: dict[int, float],
                  pair_sigma: dict[int, float]) -> dict[int, np.ndarray]:
    """Robust least squares of ``x_j - x_i = m_ij`` and ``x_k = 0`` (soft-L1), per coordinate block of ``dim``."""
    idx = {k: n for n, k in enumerate(nodes)}
    meas = [(idx[e.i], idx[e.j], np.atleast_1d(value(e)), e) for e in ev if e.i in idx and e.j in idx]
    sig = np.array([sigma[k] for k in nodes])
    psig = np.array([pair_sigma[k] for k in nodes])
    ii = np.array([m[0] for m in meas], int)
    jj = np.array([m[1] for m in meas], int)
    mv = np.array([m[2] for m in meas], float).reshape(len(meas), dim)
    wv = 1.0 / np.hypot(psig[ii], psig[jj])  # (n_meas,)

    def res(x):
        X = x.reshape(len(nodes), dim)
        return np.concatenate([((X[jj] - X[ii] - mv) * wv[:, None]).ravel(), (X / sig[:, None]).ravel()])

    # the residuals are linear in x: their Jacobian is a constant sparse matrix (two entries per
    # measured coordinate, one per prior), dense for small problems as finite differences gave it
    n_par = len(nodes) * dim
    c = np.arange(dim)
    r_meas = (np.arange(len(meas))[:, None] * dim + c).ravel()
    base = len(meas) * dim
    rows = np.concatenate([r_meas, r_meas, base + np.arange(n_par)])
    cols = np.concatenate([(jj[:, None] * dim + c).ravel(), (ii[:, None] * dim + c).ravel(), np.arange(n_par)])
    vals = np.concatenate([np.repeat(wv, dim), -np.repeat(wv, dim), np.repeat(1.0 / sig, dim)])
    J = coo_matrix((vals, (rows, cols)), shape=(base + n_par, n_par)).tocsr()
    jac = J.toarray() if n_par <= DENSE_MAX_PARAMS else J
    sol = least_squares(res, np.zeros(n_par), jac=lambda x: jac, loss="soft_l1", f_scale=1.0, method="trf")
    X = sol.x.reshape(len(nodes), dim)
    return {k: X[idx[k]] for k in nodes}


def check_telemetry(frames: list[Frame], priors: dict[int, np.ndarray], pairs, stated_m: dict[int, float],
                    gsd_m: dict[int, float], sigma: TelemetrySigma, *, gate_sigmas: float = 5.0,
                    gate_floor_px: float = 3.0, feature_sigma_px: float = 1.0,
                    ground_z_m: float = 0.0) -> TelemetryCheck:
    """Compare every frame's feature-derived placement with its telemetry, and flag disagreements.

    Parameters
    ----------
    frames : list of Frame
    priors : dict[int, (3, 3) ndarray]
        Telemetry ``ground_from_image`` of each frame that has one.
    pairs : iterable of (i, j, H_i_from_j (3, 3), weight)
        Accepted feature pairs (homographies fitted to features alone, not to the priors).
    stated_m, gsd_m : dict[int, float]
        Stated 1-sigma ground error [m] and ground sampling [m/px] of each frame with a prior.
    sigma : TelemetrySigma
    gate_sigmas, gate_floor_px, feature_sigma_px : float
        Position gate in stated sigmas plus a floor in ground pixels; the features' 1-sigma error [px].
    ground_z_m : float

    Returns
    -------
    TelemetryCheck
    """
    pairs = [p for p in pairs if p[0] in priors and p[1] in priors]
    ev = [pair_evidence(frames, priors, i, j, H, w) for i, j, H, w in pairs]
    nodes = sorted({e.i for e in ev} | {e.j for e in ev})
    out = TelemetryCheck(n_pairs=len(ev))
    if not nodes:
        return out
    yaw = _solve_yaw(nodes, ev)
    # position and height: measured after undoing the yaw corrections (a wrong yaw of frame i moves
    # every frame placed through it), so re-measure with the corrected priors
    fixed = {k: (corrected_prior(frames[k], yaw_rad=yaw[k], ground_z_m=ground_z_m)
                 if abs(yaw[k]) > np.deg2rad(YAW_FLAG_DEG) else None) for k in nodes}
    pri2 = {k: (priors[k] if fixed.get(k) is None else fixed[k]) for k in priors}
    ev2 = [pair_evidence(frames, pri2, i, j, H, w) for i, j, H, w in pairs]
    gate = {k: gate_sigmas * stated_m[k] + gate_floor_px * gsd_m[k] for k in nodes}
    pair_sig = {k: max(feature_sigma_px * gsd_m[k], 1e-6) for k in nodes}
    shift = _solve_linear(nodes, ev2, lambda e: e.shift_m, 2, {k: gate[k] / gate_sigmas for k in nodes}, pair_sig)
    rel_h = {}
    for k in nodes:
        h = float(frames[k].world_from_camera.translation[2] - ground_z_m)
        a = np.deg2rad(sigma.attitude_sigma_deg)
        rel_h[k] = float(np.hypot(sigma.altitude_sigma_m / max(h, 1e-9), np.tan(a))) + 0.004
    logs = _solve_linear(nodes, ev2, lambda e: e.log_scale, 1, rel_h, {k: 1e-3 for k in nodes})
    flags: dict[int, list[str]] = {}
    flipped = set()
    for k in nodes:
        f = []
        deg = float(np.rad2deg(yaw[k]))
        if abs(deg) > YAW_FLAG_DEG:
            flip = abs(abs(deg) - 180.0) < FLIP_TOLERANCE_DEG
            if flip:
                flipped.add(k)
            f.append(f"yaw: telemetry yaw disagrees with the images by {-deg:+.0f} deg"
                     + (" (flipped-yaw hypothesis confirmed by features)" if flip else ""))
        d = float(np.linalg.norm(shift[k]))
        if d > gate[k]:
            f.append(f"gps: telemetry position disagrees with the images by {d:.3g} m > gate {gate[k]:.3g} m")
        ls = float(logs[k][0])
        lim = gate_sigmas * rel_h[k] + 0.02
        if abs(ls) > lim:
            f.append(f"altitude: telemetry height disagrees with the images' scale by {100 * np.expm1(ls):+.0f} % "
                     f"> {100 * lim:.0f} %")
        flags[k] = f
    return TelemetryCheck(yaw, {k: shift[k] for k in nodes}, {k: float(logs[k][0]) for k in nodes}, flags, flipped,
                          len(ev))


def corrected_pose(pose: Pose, *, yaw_rad: float = 0.0, shift_xy_m=(0.0, 0.0), log_scale: float = 0.0,
                   ground_z_m: float = 0.0) -> Pose:
    """A ``world_from_camera`` pose turned by ``yaw_rad`` about the vertical through its centre, moved by
    ``shift_xy_m`` and with its height above ``ground_z_m`` scaled by ``exp(log_scale)``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    t = np.array(pose.translation, float).copy()
    t[:2] += np.asarray(shift_xy_m, float)
    t[2] = ground_z_m + (t[2] - ground_z_m) * float(np.exp(log_scale))
    return Pose(Rz @ pose.rotation, t, pose.to_frame, pose.from_frame)


def corrected_prior(frame: Frame, *, yaw_rad: float = 0.0, shift_xy_m=(0.0, 0.0), log_scale: float = 0.0,
                    ground_z_m: float = 0.0) -> np.ndarray:
    """The telemetry homography of a frame after :func:`corrected_pose`."""
    from heteronav.geometry.homography import image_from_ground

    p = corrected_pose(frame.world_from_camera, yaw_rad=yaw_rad, shift_xy_m=shift_xy_m, log_scale=log_scale,
                       ground_z_m=ground_z_m)
    H = np.linalg.inv(image_from_ground(frame.camera.K, p, ground_z_m))
    return H / H[2, 2]


__all__ = ["FLIP_TOLERANCE_DEG", "PairEvidence", "TelemetryCheck", "YAW_FLAG_DEG", "check_telemetry",
           "corrected_pose", "corrected_prior", "pair_evidence"]
