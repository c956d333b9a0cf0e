"""Stereo on the simulator's survey pairs, against their exact disparity and elevation.

For each rendered pair the estimated disparity becomes depth (Z = f B / d) and then a world point
along the same pixel ray; the elevation error is that point's z minus the z of the true surface
point on the ray. Pixels are split by the scene's truth: ``flat`` (ground, farther than
``margin_m`` from every labelled feature), ``hazard`` (the hazard map), ``other`` (the rest).

Every hill and pit at least ``min_relief_m`` high or deep is checked: its relief in the estimated
elevation (median inside 0.3 radius minus the median on a ring at 1.6-2.2 radii) must have the
truth's sign and at least half its size.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from heteronav.errors import InputError
from heteronav.progress import ProgressHook

#: Features this far from flat-ground pixels keep depth edges out of the flat-ground figure [m].
FLAT_MARGIN_M = 0.05
#: Hills and pits at least this high or deep must show up [m] (issue 4).
MIN_RELIEF_M = 0.05
#: A feature "shows up" when its estimated relief is at least this share of the true relief.
DETECT_SHARE = 0.5


@dataclass(frozen=True)
class RegionErrors:
    """Errors over one class of pixels: disparity [px] and elevation [cm]."""

    n_px: int
    density: float
    disp_rmse_px: float
    disp_bad1: float
    elev_rmse_cm: float
    elev_mae_cm: float
    elev_bias_cm: float


@dataclass(frozen=True)
class ReliefCheck:
    """One hill or pit: true and estimated relief [m] (negative for pits), and the verdict."""

    kind: str
    x_m: float
    y_m: float
    height_m: float
    true_relief_m: float
    est_relief_m: float
    detected: bool


@dataclass(frozen=True)
class SimEvaluation:
    """Result of :func:`evaluate_sim`."""

    scene: str
    method: str
    n_pairs: int
    flat: RegionErrors
    hazard: RegionErrors
    other: RegionErrors
    reliefs: tuple[ReliefCheck, ...]
    time_s_per_pair: float

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def _region(de: np.ndarray, ze: np.ndarray, has: np.ndarray) -> RegionErrors:
    n = int(has.size)
    if n == 0:
        nan = float("nan")
        return RegionErrors(0, nan, nan, nan, nan, nan, nan)
    ok = np.isfinite(de) & np.isfinite(ze)
    d, z = de[ok], ze[ok] * 100.0
    return RegionErrors(n, float(ok.mean()), float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan"),
                        float((np.count_nonzero(np.abs(d) > 1.0) + (n - d.size)) / n),
                        float(np.sqrt(np.mean(z ** 2))) if z.size else float("nan"),
                        float(np.mean(np.abs(z))) if z.size else float("nan"),
                        float(np.mean(z)) if z.size else float("nan"))


def evaluate_sim(scene, method: str | None = None, *, max_pairs: int | None = None, noise_sigma: float = 0.0,
                 rng=None, progress: ProgressHook | None = None, **disparity_kwargs) -> SimEvaluation:
    """Run a stereo method on a scene's survey pairs and measure disparity and elevation errors.

    Parameters
    ----------
    scene : heteronav.sim.Scene
        A simulator scene (its survey spec gives the pairs).
    method : str, optional
        Stereo method (default: the ``survey`` preset, SGBM with sub-pixel refinement).
    max_pairs : int, optional
        Use only the first pairs (all by default).
    noise_sigma : float
        Image noise of the renderer [grey levels].
    rng : Generator or int, optional
        For the image noise.
    progress : ProgressHook, optional
    **disparity_kwargs
        Passed to :func:`heteronav.perception.stereo.disparity`.

    Returns
    -------
    SimEvaluation
    """
    from heteronav.perception.stereo import disparity
    from heteronav.sim.survey import plan_survey, render_pairs, scene_camera, stereo_pairs

    if max_pairs is not None and int(max_pairs) <= 0:
        raise InputError(f"max_pairs: expected a positive number, got {max_pairs}")
    if method is None and "preset" not in disparity_kwargs:
        disparity_kwargs["preset"] = "survey"
    cam = scene_camera(scene)
    shots = plan_survey(scene, cam, scene.config.survey)
    pairs = stereo_pairs(shots, scene.config.survey)[: max_pairs or None]
    grid = scene.grid
    labels = scene.truth.labels
    margin = int(np.ceil(FLAT_MARGIN_M / grid.resolution_m))
    near_feature = ndimage.binary_dilation(labels != 0, iterations=margin)
    hazard_map = scene.truth.terrain.hazard
    uv = cam.pixel_grid()
    acc = {"flat": ([], [], []), "hazard": ([], [], []), "other": ([], [], [])}
    est_elev = np.full(grid.shape, np.nan, np.float32)
    true_elev = np.full(grid.shape, np.nan, np.float32)
    total_t = 0.0
    used = None
    for i, (spec, st) in enumerate(render_pairs(scene, cam, shots, pairs, noise_sigma=noise_sigma, rng=rng)):
        gt = st.disparity_px
        lo = max(int(np.floor(np.nanmin(gt))) - 4, 0)
        hi = int(np.ceil(np.nanmax(gt))) + 4
        t0 = time.perf_counter()
        res = disparity(st.left.image, st.right.image, method, max_disp=hi, min_disp=lo, focal_px=st.focal_px,
                        baseline_m=st.baseline_m, **disparity_kwargs)
        total_t += time.perf_counter() - t0
        used = res.method
        pose = st.left.world_from_camera
        z_true = st.left.depth_m.ravel().astype(np.float64)
        z_est = res.depth_m().ravel().astype(np.float64)
        has = np.isfinite(z_true)
        p_true = cam.unproject(pose, uv[has], z_true[has])
        p_est = np.full_like(p_true, np.nan)
        ok = np.isfinite(z_est[has])
        p_est[ok] = cam.unproject(pose, uv[has][ok], z_est[has][ok])
        rc = grid.world_to_index(p_true[:, :2])
        inside = grid.contains(rc)
        rc = np.clip(rc, 0, np.array(grid.shape) - 1)
        hz = hazard_map[rc[:, 0], rc[:, 1]] & inside
        flat = ~near_feature[rc[:, 0], rc[:, 1]] & inside & ~hz
        de = (res.disparity_px.ravel() - gt.ravel())[has]
        ze = p_est[:, 2] - p_true[:, 2]
        for key, m in (("flat", flat), ("hazard", hz), ("other", ~flat & ~hz)):
            acc[key][0].append(de[m])
            acc[key][1].append(ze[m])
        # Elevation rasters for the relief checks (last pair that sees a cell wins).
        est_elev[rc[inside, 0], rc[inside, 1]] = p_est[inside, 2]
        true_elev[rc[inside, 0], rc[inside, 1]] = p_true[inside, 2]
        if progress:
            progress(i + 1, len(pairs), "stereo on survey pairs")
    if used is None:
        raise InputError("scene: its survey has no stereo pairs")
    regions = {k: _region(np.concatenate(v[0]), np.concatenate(v[1]), np.concatenate(v[0])) for k, v in acc.items()}
    reliefs = tuple(_relief_checks(scene, est_elev, true_elev))
    return SimEvaluation(scene.name, used, len(pairs), regions["flat"], regions["hazard"], regions["other"],
                         reliefs, total_t / len(pairs))


def _relief_checks(scene, est_elev: np.ndarray, true_elev: np.ndarray):
    grid = scene.grid
    xs, ys = grid.xy_mesh()
    for o in scene.truth.obstacles:
        if o.kind not in ("hill", "pit") or abs(o.height_m) < MIN_RELIEF_M:
            continue
        rad = float(o.size_m[0])
        dist = np.hypot(xs - o.x_m, ys - o.y_m)
        core = dist <= 0.3 * rad
        ring = (dist >= 1.6 * rad) & (dist <= 2.2 * rad) & (scene.truth.labels == 0)

        def relief(e):
            a, b = e[core], e[ring]
            a, b = a[np.isfinite(a)], b[np.isfinite(b)]
            if a.size < 10 or b.size < 10:
                return float("nan")
            return float(np.median(a) - np.median(b))

        t, e = relief(true_elev), relief(est_elev)
        seen = np.isfinite(t)
        detected = bool(seen and np.isfinite(e) and np.sign(e) == np.sign(t) and abs(e) >= DETECT_SHARE * abs(t))
        yield ReliefCheck(o.kind, float(o.x_m), float(o.y_m), float(o.height_m), t, e, detected)
