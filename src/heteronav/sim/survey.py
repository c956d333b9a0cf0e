"""Survey flights: a lawnmower pattern over a scene, true poses, noisy telemetry, stereo pairs.

Flight lines run along the camera's +x axis (image right), so two shots of one line, or a shot and
its rig partner, form a rectified stereo pair. A single-camera survey (``stereo="none"``) renders
only the shots, with the true attitude jitter and the camera's lens distortion. With the default yaw of 90 deg (north) the camera's
x axis points east and images are north-up, like the map.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range, positive
from heteronav.errors import InputError
from heteronav.geometry.camera import Camera
from heteronav.geometry.pose import Pose, world_from_nadir_camera
from heteronav.io.telemetry import Telemetry
from heteronav.progress import ProgressHook
from heteronav.sim.config import CROSS_TRACK_PLANS, SurveySpec, TelemetryNoise
from heteronav.sim.render import Rendered, StereoRendered, render, render_stereo, skip_map
from heteronav.sim.scene import Scene

#: The camera must fly at least this far above the highest terrain point [m].
MIN_CLEARANCE_M = 0.05


def scene_camera(scene: Scene) -> Camera:
    """The scene's UAV camera, from its :class:`~heteronav.sim.config.CameraSpec`."""
    c = scene.config.camera
    return Camera.from_fov(c.width_px, c.height_px, c.hfov_deg, np.asarray(c.dist, float))


@dataclass(frozen=True)
class Shot:
    """One exposure: index, time [s], strip, true camera pose and true body attitude [rad]."""

    index: int
    t_s: float
    strip: int
    xyz_m: np.ndarray
    rpy_rad: np.ndarray

    @property
    def name(self) -> str:
        return f"shot_{self.index:04d}.png"

    def world_from_camera(self) -> Pose:
        return world_from_nadir_camera(self.xyz_m, *self.rpy_rad)

    def truth(self) -> Telemetry:
        return Telemetry(self.t_s, *self.xyz_m, *self.rpy_rad, image=self.name)


@dataclass(frozen=True)
class StereoPairSpec:
    """A stereo pair of the survey: left shot, right shot (or -1 for the rig's right camera), baseline [m]."""

    index: int
    left: int
    right: int
    baseline_m: float


def _check_spec(scene: Scene, spec: SurveySpec) -> None:
    in_range("overlap", spec.overlap, 0.0, 1.0, low_open=True, high_open=True)
    in_range("side_overlap", spec.side_overlap, 0.0, 1.0, low_open=True, high_open=True)
    positive("altitude_m", spec.altitude_m)
    positive("speed_m_s", spec.speed_m_s)
    top = float(scene.surface_m.max())
    if spec.altitude_m < top + MIN_CLEARANCE_M:
        raise InputError(f"altitude_m: {spec.altitude_m:g} m is below the terrain's highest point plus "
                         f"{MIN_CLEARANCE_M:g} m ({top + MIN_CLEARANCE_M:.2f} m)")
    if spec.cross_track not in CROSS_TRACK_PLANS:
        raise InputError(f"cross_track: expected 'auto', 'cover' or 'beyond', got {spec.cross_track!r}")
    if spec.stereo == "shots" and spec.attitude_jitter_deg > 0:
        raise InputError("stereo: 'shots' pairs need attitude_jitter_deg = 0 to be rectified; use 'rig'")


def _centres(lo: float, hi: float, footprint: float, overlap: float) -> np.ndarray:
    span = hi - lo
    if span <= footprint:
        return np.array([(lo + hi) / 2])
    n = int(np.ceil((span - footprint) / (footprint * (1 - overlap)) - 1e-9)) + 1
    return np.linspace(lo + footprint / 2, hi - footprint / 2, n)


#: Fewest shots a flight line of a single-camera (``stereo="none"``) survey takes.
MIN_SHOTS_PER_LINE = 3


def _motion_centres(lo: float, hi: float, footprint: float, overlap: float) -> np.ndarray:
    """Shot centres of a single-camera line over ``[lo, hi]`` (along-track coordinates [m]).

    Motion stereo needs every ground point in two shots. Consecutive shots ``c_k``, ``c_k+1`` see
    ``[c_k+1 - w/2, c_k + w/2]`` together (``w`` the footprint), so the line's second shot must lie
    at most ``w/2`` inside ``lo`` and its second-last at most ``w/2`` inside ``hi``: one shot more at
    each end than a covering line needs (the photogrammetric practice of flying a base beyond the
    block). Spacing ``(1 - overlap) w`` (the largest the overlap allows: the longest baselines),
    at least :data:`MIN_SHOTS_PER_LINE` shots, centred on the line. Before, the line's end shots
    were placed to cover the area with one footprint each: at the field's overlap 0.6 the last
    quarter footprint at each end was seen by one shot only, and a 0.76 m pit there never got depth.
    """
    step = footprint * (1 - overlap)
    span = max(hi - lo - footprint, 0.0)  # the range the second .. second-last shots must span
    n = max(int(np.ceil(span / step - 1e-9)) + 3, MIN_SHOTS_PER_LINE)
    mid = (lo + hi) / 2
    half = (n - 1) * step / 2
    return np.linspace(mid - half, mid + half, n)


def plan_survey(scene: Scene, camera: Camera, spec: SurveySpec, rng=None) -> list[Shot]:
    """Shots of a serpentine lawnmower flight covering the scene.

    A single-camera survey (``stereo="none"``) flies one shot beyond each end of a line
    (:func:`_motion_centres`) and, with ``cross_track="beyond"`` (its default through ``"auto"``),
    one line beyond each side of the area the same way: every point of the area then lies in two
    lines' footprints, so the ground at the area's outer edges is seen from both sides. With the
    covering lines of a rig survey (``cover``) the strip along the outer lines' far edges was seen
    from one side only: a box top there left the footprint of the outer line's neighbour (a point at
    height ``h`` is seen within ``(H - h) / H`` of the ground footprint), and the ground behind a
    wall's far face was hidden in every shot (lab layouts 5 and 8, issue 12). On the lab with the
    Tello-like camera it takes 5 lines instead of 3 (20 shots for 12, 19 s of flight for 10 s); on
    the field 20 lines for 18 (360 shots for 324).

    Parameters
    ----------
    scene : Scene
    camera : Camera
    spec : SurveySpec
        Altitude [m above the datum z = 0], forward and side overlap (fractions in (0, 1)), heading,
        speed, the true attitude jitter, and optionally the part of the scene to fly (``area_m``).
    rng : numpy.random.Generator or int, optional
        Source of the attitude jitter.

    Returns
    -------
    list of Shot

    Raises
    ------
    InputError
        For an overlap outside (0, 1), a non-positive speed, or an altitude below the terrain.
    """
    _check_spec(scene, spec)
    gen = np.random.default_rng(rng)
    yaw = np.deg2rad(spec.yaw_deg)
    ex = np.array([np.sin(yaw), -np.cos(yaw)])  # camera +x (image right) on the ground
    ey = np.array([np.cos(yaw), np.sin(yaw)])  # image up (body forward)
    x0, x1, y0, y1 = scene.grid.extent_xy
    if spec.area_m is not None:  # a crop: only this part of the scene is flown
        x0, x1 = max(x0, spec.area_m[0]), min(x1, spec.area_m[1])
        y0, y1 = max(y0, spec.area_m[2]), min(y1, spec.area_m[3])
    m = spec.margin_m
    corners = np.array([[x0 + m, y0 + m], [x1 - m, y0 + m], [x1 - m, y1 - m], [x0 + m, y1 - m]])
    a, b = corners @ ex, corners @ ey
    agl = spec.altitude_m - float(np.median(scene.truth.terrain.elevation))
    w = 2 * agl * np.tan(camera.hfov_rad / 2)
    h = 2 * agl * np.tan(camera.vfov_rad / 2)
    along = (_motion_centres if spec.stereo == "none" else _centres)(a.min(), a.max(), w, spec.overlap)
    plan = spec.cross_track if spec.cross_track != "auto" else ("beyond" if spec.stereo == "none" else "cover")
    # "beyond": every point of the area in two lines' footprints, as along a single-camera line
    across = (_motion_centres if plan == "beyond" else _centres)(b.min(), b.max(), h, spec.side_overlap)[::-1]
    shots: list[Shot] = []
    t, prev = 0.0, None
    jitter = np.deg2rad(spec.attitude_jitter_deg)
    for k, bb in enumerate(across):
        line = along if k % 2 == 0 else along[::-1]
        for aa in line:
            xy = aa * ex + bb * ey
            if prev is not None:
                t += float(np.hypot(*(xy - prev))) / spec.speed_m_s
            prev = xy
            rpy = np.array([0.0, 0.0, yaw])
            if jitter > 0:
                rpy = rpy + gen.normal(0.0, jitter, 3)
            shots.append(Shot(len(shots), t, k, np.array([xy[0], xy[1], spec.altitude_m]), rpy))
    return shots


def stereo_pairs(shots: list[Shot], spec: SurveySpec) -> list[StereoPairSpec]:
    """Stereo pairs of a survey: one per shot with the rig, consecutive shots of a strip, or none
    (``stereo="none"``: a single-camera survey renders no pairs; motion stereo chooses its own)."""
    if spec.stereo == "none":
        return []
    if spec.stereo == "rig":
        return [StereoPairSpec(i, s.index, -1, spec.baseline_m) for i, s in enumerate(shots)]
    yaw = np.deg2rad(spec.yaw_deg)
    ex = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    pairs: list[StereoPairSpec] = []
    for s0, s1 in zip(shots[:-1], shots[1:]):
        if s0.strip != s1.strip:
            continue
        d = float((s1.xyz_m - s0.xyz_m) @ ex)
        left, right = (s0, s1) if d > 0 else (s1, s0)
        pairs.append(StereoPairSpec(len(pairs), left.index, right.index, abs(d)))
    return pairs


def noisy_telemetry(shots: list[Shot], noise: TelemetryNoise, rng=None) -> list[Telemetry]:
    """Telemetry records: the true poses plus Gaussian noise and constant biases.

    ``gps_sigma_m`` perturbs x and y, ``altitude_sigma_m`` z, ``attitude_sigma_deg`` each of roll,
    pitch and yaw; ``bias_xyz_m`` and ``bias_rpy_deg`` are added to every record.
    """
    for name in ("gps_sigma_m", "altitude_sigma_m", "attitude_sigma_deg"):
        in_range(name, getattr(noise, name), 0.0)
    gen = np.random.default_rng(rng)
    sig_xyz = np.array([noise.gps_sigma_m, noise.gps_sigma_m, noise.altitude_sigma_m])
    sig_rpy = np.deg2rad(noise.attitude_sigma_deg)
    bias_xyz = np.asarray(noise.bias_xyz_m, float)
    bias_rpy = np.deg2rad(np.asarray(noise.bias_rpy_deg, float))
    out = []
    for s in shots:
        xyz = s.xyz_m + bias_xyz + gen.normal(0.0, 1.0, 3) * sig_xyz
        rpy = s.rpy_rad + bias_rpy + gen.normal(0.0, sig_rpy, 3)
        out.append(Telemetry(s.t_s, *xyz, *rpy, image=s.name))
    return out


@dataclass(frozen=True)
class SurveyFrame:
    """One rendered shot with its truth and telemetry."""

    shot: Shot
    view: Rendered
    telemetry: Telemetry


def render_shots(scene: Scene, camera: Camera, shots: list[Shot], telemetry: list[Telemetry], *,
                 noise_sigma: float = 0.0, rng=None, progress: ProgressHook | None = None) -> Iterator[SurveyFrame]:
    """Render each shot in turn (a generator, so a long survey never holds every image)."""
    gen = np.random.default_rng(rng)
    skip = skip_map(scene)
    if progress:
        progress(0, len(shots), "rendering shots")
    for i, (s, tel) in enumerate(zip(shots, telemetry)):
        view = render(scene, camera, s.world_from_camera(), noise_sigma=noise_sigma, rng=gen, skip=skip)
        yield SurveyFrame(s, view, tel)
        if progress:
            progress(i + 1, len(shots), "rendering shots")


def render_pairs(scene: Scene, camera: Camera, shots: list[Shot], pairs: list[StereoPairSpec], *,
                 noise_sigma: float = 0.0, rng=None, progress: ProgressHook | None = None,
                 left_views: dict | None = None) -> Iterator[tuple[StereoPairSpec, StereoRendered]]:
    """Render each stereo pair (rectified, distortion-free) with its exact left disparity.

    ``left_views`` maps a shot index to that shot's existing render, reused as the pair's left view;
    pass it only when those renders are distortion-free and carry the same noise setting.
    """
    gen = np.random.default_rng(rng)
    skip = skip_map(scene)
    ideal = Camera(camera.width, camera.height, camera.K, np.zeros(5))
    if progress:
        progress(0, len(pairs), "rendering stereo pairs")
    for i, p in enumerate(pairs):
        pose = shots[p.left].world_from_camera()
        left = (left_views or {}).get(p.left)
        yield p, render_stereo(scene, ideal, pose, p.baseline_m, noise_sigma=noise_sigma, rng=gen, skip=skip,
                               left=left)
        if progress:
            progress(i + 1, len(pairs), "rendering stereo pairs")
