"""Multi-view structure from motion with pycolmap (COLMAP's incremental mapper and bundle adjustment).

The engine is COLMAP (Schönberger & Frahm, CVPR 2016) through its Python bindings, in the ``sfm``
extra. This module only prepares its inputs and reads its outputs:

1. SIFT features of every image (COLMAP's extractor), exhaustive matching with geometric
   verification;
2. the **known intrinsics** as COLMAP's starting cameras: PINHOLE, one camera shared by all images
   when their K are equal (as COLMAP's single-camera mode, and pycolmap's own pipeline given one
   camera, do), else one per image. By default the bundle adjustments treat them as pycolmap's
   defaults do: the focal length (and any extra parameters) refined, the principal point fixed
   (``ColmapConfig.refine_intrinsics``; off, every intrinsic stays as given). The refined K of each
   view is in the result;
3. incremental mapping (COLMAP's initial-pair choice, registration, triangulation, local and global
   BA), seeded from ``rng`` and single-threaded so that a run is reproducible;
4. when GPS (or any world) centres are given, the model is moved onto them by the similarity that
   COLMAP's ``align_reconstruction_to_locations`` fits (RANSAC over the centres): the telemetry is
   the prior on the model's scale, rotation and position, not on its shape.

Frames: view ``k`` has ``x_cam = R_k X + t_k`` (``camera_from_world``, OpenCV camera axes, the same
as COLMAP's ``cam_from_world``). Without centres the world is COLMAP's (arbitrary similarity);
:func:`evaluate_against` removes it before any comparison with a calibration.

A reconstruction that splits into several models keeps the largest one; every view of another
model, and every view COLMAP did not register, is reported unregistered with its reason. Poses of
unregistered views are NaN, never a guess.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from heteronav.checks import as_array
from heteronav.errors import InputError, MissingExtraError
from heteronav.geometry.similarity import umeyama
from heteronav.perception.sfm import rotation_error_deg
from heteronav.progress import ProgressHook

#: Largest seed handed to COLMAP's generator.
_SEED_MAX = 2 ** 31 - 1


def require_pycolmap():
    """The ``pycolmap`` module; a named error when the ``sfm`` extra is missing.

    Raises
    ------
    MissingExtraError
        If pycolmap is not installed (``pip install 'heteronav[sfm]'``).
    """
    try:
        import pycolmap
    except ImportError:
        raise MissingExtraError("pycolmap", "sfm") from None
    return pycolmap


@dataclass(frozen=True)
class ColmapConfig:
    """Settings handed to COLMAP (its defaults otherwise).

    Parameters
    ----------
    max_features : int
        SIFT keypoints per image.
    refine_intrinsics : bool
        COLMAP's default (True): its bundle adjustments and absolute-pose steps refine the focal
        length and the extra parameters, the principal point stays fixed. False: every intrinsic is
        held at the given K (the calibration is trusted).
    num_threads : int
        COLMAP threads; 1 (the default) makes a run reproducible from its seed.
    min_model_size : int
        Smallest model COLMAP keeps [views].
    """

    max_features: int = 8192
    refine_intrinsics: bool = True
    num_threads: int = 1
    min_model_size: int = 3

    def __post_init__(self) -> None:
        for name in ("max_features", "num_threads", "min_model_size"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name}: expected a positive integer, got {getattr(self, name)}")


@dataclass(frozen=True)
class ViewStatus:
    """Whether a view was registered, and why not.

    Attributes
    ----------
    registered : bool
    reason : str
        ``"registered"`` or, when not registered, why (e.g. ``"in a second model of 3 views"``).
    n_points : int
        Triangulated points the view observes; 0 when unregistered.
    reproj_px : float
        Mean reprojection error of the view's observations [px]; NaN when unregistered.
    """

    registered: bool
    reason: str
    n_points: int = 0
    reproj_px: float = float("nan")


@dataclass(frozen=True)
class MultiViewResult:
    """A multi-view reconstruction.

    Attributes
    ----------
    R : (V, 3, 3) ndarray
        ``camera_from_world`` rotations; NaN for unregistered views.
    t : (V, 3) ndarray
        ``camera_from_world`` translations (world units); NaN when unregistered.
    status : tuple of ViewStatus, length V
    points : (P, 3) ndarray
        Triangulated points, world frame.
    colours : (P, 3) uint8 ndarray
        RGB of each point.
    reproj_px : float
        Mean reprojection error over all observations [px].
    n_observations : int
    n_models : int
        Models COLMAP built (more than 1: the reconstruction split; the largest is kept).
    n_verified_pairs : int
        Image pairs that passed COLMAP's geometric verification.
    georeferenced : bool
        True when the model was moved onto the given centres (world = their frame, metres).
    Ks : (V, 3, 3) ndarray or None
        Each view's intrinsics as COLMAP left them (refined when ``refine_intrinsics``) [px].
    n_cameras : int
        COLMAP cameras (1 when all views share one K).
    """

    R: np.ndarray
    t: np.ndarray
    status: tuple
    points: np.ndarray
    colours: np.ndarray
    reproj_px: float
    n_observations: int
    n_models: int
    n_verified_pairs: int
    georeferenced: bool = False
    Ks: np.ndarray | None = None
    n_cameras: int = 0

    @property
    def registered(self) -> np.ndarray:
        """(V,) bool: which views are registered."""
        return np.array([s.registered for s in self.status])

    def centres(self) -> np.ndarray:
        """(V, 3) camera centres in the world, ``C = -R^T t`` (NaN when unregistered)."""
        return -np.einsum("vji,vj->vi", self.R, self.t)


def evaluate_against(result, R_true: np.ndarray, t_true: np.ndarray) -> dict:
    """Errors of the registered cameras against a calibration, after a similarity alignment of the centres.

    Parameters
    ----------
    result : MultiViewResult
        (anything with ``registered``, ``R`` and ``centres()``)
    R_true, t_true : (V, 3, 3), (V, 3) ndarray
        ``camera_from_world`` of each view in the calibration's world frame and units.

    Returns
    -------
    dict
        ``registered``, ``centre_err`` (per registered view, calibration units), ``centre_err_mean``,
        ``centre_err_max``, ``rot_err_deg`` (per view), ``rot_err_deg_mean``, ``rot_err_deg_max``,
        ``scale`` (calibration units per model unit); NaN errors when fewer than 3 views are registered.
    """
    reg = np.flatnonzero(result.registered)
    out = {"registered": int(len(reg)), "views": [int(v) for v in reg]}
    if len(reg) < 3:
        return out | {"centre_err_mean": float("nan"), "centre_err_max": float("nan"),
                      "rot_err_deg_mean": float("nan"), "rot_err_deg_max": float("nan")}
    C_est = result.centres()[reg]
    C_true = -np.einsum("vji,vj->vi", R_true[reg], t_true[reg])
    s, Ra, ta = umeyama(C_est, C_true)
    ce = np.linalg.norm((s * C_est @ Ra.T + ta) - C_true, axis=1)
    # rotations: the world rotation that best maps the model's orientations onto the calibration's
    # (chordal L2 mean of R_true^T R_est), so the figure measures the cameras, not the centre fit
    U, _, Vt = np.linalg.svd(sum(R_true[v].T @ result.R[v] for v in reg))
    Rw = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    re = np.array([rotation_error_deg(result.R[v] @ Rw.T, R_true[v]) for v in reg])
    return out | {"scale": s, "centre_err": ce.tolist(), "centre_err_mean": float(ce.mean()),
                  "centre_err_max": float(ce.max()), "rot_err_deg": re.tolist(),
                  "rot_err_deg_mean": float(re.mean()), "rot_err_deg_max": float(re.max())}


def _set_cameras(pycolmap, db_path: Path, names: list[str], Ks: np.ndarray) -> None:
    """Give every image of COLMAP's database its own fixed PINHOLE camera from ``Ks``."""
    with pycolmap.Database.open(str(db_path)) as db:
        by_name = {im.name: im for im in db.read_all_images()}
        for n, K in zip(names, Ks):
            im = by_name.get(n)
            if im is None:
                raise InputError(f"images: COLMAP could not read {n!r}")
            cam = db.read_camera(im.camera_id)
            cam.model = pycolmap.CameraModelId.PINHOLE
            cam.params = [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])]
            cam.has_prior_focal_length = True
            db.update_camera(cam)


def _shared_K(Ks: np.ndarray) -> np.ndarray | None:
    """The one K of all views when they are equal (to 1e-9 relative), else None."""
    return Ks[0] if np.allclose(Ks, Ks[0][None], rtol=1e-9, atol=0.0) else None


def _K_of(cam) -> np.ndarray:
    """3x3 K of a COLMAP PINHOLE or SIMPLE_PINHOLE camera."""
    p = np.asarray(cam.params, float)
    fx, fy, cx, cy = (p[0], p[0], p[1], p[2]) if len(p) == 3 else (p[0], p[1], p[2], p[3])
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def colmap_sfm(image_dir, names, Ks, *, centres=None, config: ColmapConfig | None = None, rng=None,
               progress: ProgressHook | None = None) -> MultiViewResult:
    """Incremental SfM of calibrated images with COLMAP (given intrinsics, optional GPS similarity).

    Parameters
    ----------
    image_dir : path-like
        Folder holding the images (COLMAP reads them from disk).
    names : sequence of str, length V >= 2
        Image file names inside ``image_dir``; the result's views are in this order.
    Ks : (V, 3, 3) array_like
        Intrinsics of each image [px] (undistorted images): COLMAP's starting cameras, refined as
        pycolmap refines them by default, or kept fixed (``config.refine_intrinsics``).
    centres : (V, 3) array_like, optional
        Telemetry camera centres (world ENU, metres; NaN rows for images without one). With at
        least 3 finite rows the model is moved onto them by a similarity (scale, rotation, shift).
    config : ColmapConfig, optional
    rng : Generator or int, optional
        Seeds COLMAP's RANSAC and mapper.
    progress : ProgressHook, optional

    Returns
    -------
    MultiViewResult

    Raises
    ------
    MissingExtraError
        Without the ``sfm`` extra (pycolmap).
    InputError
        Naming ``names``, ``Ks`` or ``centres`` when they do not fit, or ``images`` when COLMAP
        reconstructs nothing.
    """
    pycolmap = require_pycolmap()
    config = config or ColmapConfig()
    names = [str(n) for n in names]
    V = len(names)
    if V < 2:
        raise InputError(f"names: expected at least 2 images, got {V}")
    if len(set(names)) != V:
        raise InputError("names: the same image appears twice")
    Ks = as_array("Ks", Ks, (V, 3, 3))
    if centres is not None:
        centres = as_array("centres", centres, (V, 3))
    d = Path(image_dir)
    missing = [n for n in names if not (d / n).is_file()]
    if missing:
        raise InputError(f"names: no such image in {str(d)!r}: {missing[:3]}")
    seed = int(np.random.default_rng(rng).integers(0, _SEED_MAX))
    pycolmap.set_random_seed(seed)
    steps = 4
    with tempfile.TemporaryDirectory(prefix="heteronav_colmap_") as tmp:
        work = Path(tmp)
        db = work / "database.db"
        ext = pycolmap.FeatureExtractionOptions()
        ext.sift.max_num_features = int(config.max_features)
        ext.num_threads = int(config.num_threads)
        shared = _shared_K(Ks)
        if shared is not None:  # one camera for all views, as pycolmap's own pipeline given one K
            ro = pycolmap.ImageReaderOptions()
            ro.camera_model = "PINHOLE"
            ro.camera_params = ",".join(repr(float(v)) for v in (shared[0, 0], shared[1, 1], shared[0, 2],
                                                                  shared[1, 2]))
            pycolmap.extract_features(str(db), str(d), image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=ro, extraction_options=ext, device=pycolmap.Device.cpu)
        else:
            pycolmap.extract_features(str(db), str(d), image_names=names,
                                      camera_mode=pycolmap.CameraMode.PER_IMAGE, extraction_options=ext,
                                      device=pycolmap.Device.cpu)
            _set_cameras(pycolmap, db, names, Ks)
        if progress:
            progress(1, steps, "COLMAP features")
        match = pycolmap.FeatureMatchingOptions()
        match.num_threads = int(config.num_threads)
        pycolmap.match_exhaustive(str(db), matching_options=match, device=pycolmap.Device.cpu)
        with pycolmap.Database.open(str(db)) as dbh:
            n_verified = int(dbh.num_verified_image_pairs())
        if progress:
            progress(2, steps, "COLMAP matching")
        opts = pycolmap.IncrementalPipelineOptions()
        opts.random_seed = seed
        opts.num_threads = int(config.num_threads)
        opts.min_model_size = int(config.min_model_size)
        if not config.refine_intrinsics:  # else pycolmap's defaults: focal + extra refined, principal point fixed
            opts.ba_refine_focal_length = False
            opts.ba_refine_principal_point = False
            opts.ba_refine_extra_params = False
            opts.mapper.abs_pose_refine_focal_length = False
            opts.mapper.abs_pose_refine_extra_params = False
        (work / "sparse").mkdir()
        models = pycolmap.incremental_mapping(str(db), str(d), str(work / "sparse"), opts)
        if progress:
            progress(3, steps, "COLMAP mapping")
        if not models:
            raise InputError(f"images: COLMAP reconstructed no model from {V} images "
                             f"({n_verified} verified pairs)")
        ranked = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
        rec = ranked[0]
        georef = False
        if centres is not None:
            ok = np.isfinite(centres).all(1)
            if ok.sum() >= 3:
                ro = pycolmap.RANSACOptions()
                ro.max_error = float(max(np.ptp(centres[ok], axis=0).max() * 0.05, 1e-3))
                sim = pycolmap.align_reconstruction_to_locations(
                    rec, [names[k] for k in np.flatnonzero(ok)], centres[ok], 3, ro)
                if sim is not None:
                    rec.transform(sim)
                    georef = True
        other = {}
        for m, r in enumerate(ranked[1:], start=2):
            for im in r.images.values():
                if im.has_pose:
                    other[im.name] = f"in model {m} of {r.num_reg_images()} views (the reconstruction split)"
        R = np.full((V, 3, 3), np.nan)
        t = np.full((V, 3), np.nan)
        K_out = np.array(Ks, float, copy=True)
        status = []
        by_name = {im.name: im for im in rec.images.values()}
        for k, n in enumerate(names):
            im = by_name.get(n)
            if im is None or not im.has_pose:
                status.append(ViewStatus(False, other.get(n, "COLMAP did not register it")))
                continue
            pose = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
            R[k] = pose.rotation.matrix()
            t[k] = np.asarray(pose.translation, float)
            K_out[k] = _K_of(rec.cameras[im.camera_id])
            errs = [rec.points3D[p.point3D_id].error for p in im.points2D if p.has_point3D()]
            status.append(ViewStatus(True, "registered", len(errs), float(np.mean(errs)) if errs else float("nan")))
        pts = rec.points3D
        P = np.array([p.xyz for p in pts.values()], float).reshape(-1, 3)
        C = np.array([p.color for p in pts.values()], np.uint8).reshape(-1, 3)
        n_obs = int(rec.compute_num_observations())
        reproj = float(rec.compute_mean_reprojection_error())
    if progress:
        progress(4, steps, "COLMAP done")
    return MultiViewResult(R, t, tuple(status), P, C, reproj, n_obs, len(models), n_verified, georef, K_out,
                           1 if shared is not None else V)


__all__ = ["ColmapConfig", "MultiViewResult", "ViewStatus", "colmap_sfm", "evaluate_against", "require_pycolmap",
           "umeyama"]
