"""The robots the mission commands: a *world* gives the drive a UGV link and the landing a UAV.

A world is any object with

- ``ugv_link(settings, start_hint) -> link``: the UGV as the team reaches it. The link has
  ``step(v, omega, dt)`` (apply a twist command for one period), ``odometry() -> (v, omega)``
  (the wheel odometry's measurement over that period) and ``fixes() -> list[MarkerFix]`` (the
  UAV's marker fixes of the UGV that have arrived);
- ``land(uav_start_xyz, rng, config, from_index) -> LandingResult``: the UAV returns and lands on
  the UGV while it drives what the link was commanded, from control period ``from_index`` on;
- ``truth_track() -> (t_s, pose)``: only for scoring, the UGV's true track.

:class:`SimWorld` is the simulator's world: it moves the true UGV with the skid-steer model
(slip, saturation) and produces the sensors' readings from the truth with the stated noise model:

* **wheel odometry**: the achieved twist times a constant scale error drawn once per run
  (1-sigma ``drive.odometry_scale_sigma`` on the speed, ``drive.odometry_yaw_scale_sigma`` on the
  yaw rate) plus white noise per sample (``drive.odometry_speed_noise_m_s``,
  ``drive.odometry_yaw_rate_noise_deg_s``): integrated, it drifts without bound;
* **marker fixes**: the UAV, hovering over the area at ``drive.uav_height_m`` (default the
  survey's median height), sees the UGV's marker at ``drive.marker_rate_hz``; a share
  ``drive.marker_dropout`` of frames is lost; a fix is the true pose plus Gaussian error
  (``drive.marker_sigma_fraction`` x the camera's height above the roof per axis,
  ``drive.marker_yaw_sigma_deg`` in heading) and arrives ``drive.marker_latency_s`` after capture.

This is the only module of :mod:`heteronav.mission` that imports the simulator (the landing's own
simulated world is :mod:`heteronav.mission.landing.world`).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from heteronav.errors import InputError
from heteronav.estimation.ugv_pose import MarkerFix


class SimUgvLink:
    """The simulated UGV behind a link: true pose, odometry and marker fixes (module docstring)."""

    def __init__(self, scene, settings, uav_height_m: float, rng) -> None:
        from heteronav.vehicles.ugv import DiffDriveParams

        self.rng = np.random.default_rng(rng)
        u = scene.truth.ugv
        self.pose = np.array([u.x_m, u.y_m, u.yaw_rad], float)
        self.params = DiffDriveParams()
        self.s = settings
        self.scale_v = 1.0 + self.rng.normal(0.0, settings.odometry_scale_sigma)
        self.scale_w = 1.0 + self.rng.normal(0.0, settings.odometry_yaw_scale_sigma)
        self.sigma_fix = settings.marker_sigma_fraction * max(uav_height_m - u.spec.height_m, 0.1)
        self.sigma_fix_yaw = np.deg2rad(settings.marker_yaw_sigma_deg)
        self.t = 0.0
        self.next_frame = 0.0
        self.pending: deque = deque()
        self._odo = (0.0, 0.0)
        self.track_t = [0.0]
        self.track = [self.pose.copy()]
        self.commands: list[tuple[float, float]] = []

    def step(self, v: float, w: float, dt: float) -> None:
        from heteronav.vehicles.ugv import apply_drive, unicycle_step

        if dt <= 0:
            return
        v_real, w_real = apply_drive(float(v), float(w), self.params)
        self.pose = unicycle_step(self.pose, v_real, w_real, dt)
        self.commands.append((float(v), float(w)))
        self.sense(self.pose, v_real, w_real, dt)

    def sense(self, pose, v_real: float, w_real: float, dt: float) -> None:
        """The sensors' readings over one period that ended at true ``pose`` with the achieved
        twist ``(v_real, w_real)``: odometry, and the marker fixes captured in it (queued with
        their latency)."""
        self.pose = np.array(pose, float)
        self.t += dt
        s = self.s
        self._odo = (v_real * self.scale_v + self.rng.normal(0.0, s.odometry_speed_noise_m_s),
                     w_real * self.scale_w + self.rng.normal(0.0, np.deg2rad(s.odometry_yaw_rate_noise_deg_s)))
        self.track_t.append(self.t)
        self.track.append(self.pose.copy())
        while self.t >= self.next_frame - 1e-12:
            self.next_frame += 1.0 / s.marker_rate_hz
            if self.rng.random() < s.marker_dropout:
                continue
            z = self.pose + np.array([*self.rng.normal(0.0, self.sigma_fix, 2), self.rng.normal(0.0, self.sigma_fix_yaw)])
            self.pending.append((self.t + s.marker_latency_s, MarkerFix(self.t, z, self.sigma_fix, self.sigma_fix_yaw)))

    def odometry(self) -> tuple[float, float]:
        return self._odo

    def fixes(self) -> list[MarkerFix]:
        out = []
        while self.pending and self.pending[0][0] <= self.t + 1e-12:
            out.append(self.pending.popleft()[1])
        return out


class EstimatedPose:
    """A :class:`heteronav.vehicles.dynamic_drive.PoseSource`: the mission's pose estimator fed by
    the simulated odometry and marker fixes of the drive's true motion (the noise model of
    :class:`SimUgvLink`), so the dynamic drive steers on the estimate like the ordinary drive."""

    def __init__(self, sensors: SimUgvLink, estimator) -> None:
        self.sensors = sensors
        self.estimator = estimator

    def pose(self) -> np.ndarray:
        return np.asarray(self.estimator.pose, float)

    def advance(self, true_pose, v_m_s: float, omega_rad_s: float, dt_s: float) -> None:
        self.sensors.sense(true_pose, v_m_s, omega_rad_s, dt_s)
        vm, wm = self.sensors.odometry()
        self.estimator.predict(vm, wm, dt_s)
        for fix in self.sensors.fixes():
            self.estimator.update(fix)


class SimWorld:
    """The simulator's robots in a scene (see the module docstring).

    Parameters
    ----------
    scene : Scene
    rng : Generator or int
        Seeds the sensors' noise and the landing.
    """

    def __init__(self, scene, rng=0) -> None:
        self._scene = scene
        self._config: Any = None  # a SceneConfig to generate the scene from on first use
        self._truth_dir: Any = None  # a truth folder with a stored world to map it from
        self.rng = np.random.default_rng(rng)
        self.link: SimUgvLink | None = None

    @property
    def scene(self):
        """The simulated scene; a world rebuilt from a truth folder generates it on first use."""
        if self._scene is None:
            if self._truth_dir is not None:
                from heteronav.sim.world_store import read_world

                self._scene = read_world(self._truth_dir, self._config)
            else:
                from heteronav.sim import load_scene

                self._scene = load_scene(self._config)
        return self._scene

    @classmethod
    def from_truth_dir(cls, truth_dir, rng=0) -> "SimWorld":
        """The world behind a simulated survey folder.

        A folder written with its world (``truth/world/``, :mod:`heteronav.sim.world_store`) maps
        the scene's arrays from those files: only the pages the drive and the landing touch become
        resident. An older folder's scene is regenerated from ``truth/scene.json`` when the drive or
        the landing first needs it (terrain and textures: several times the map's memory on a
        field-size world), so the processing stages run without it, as on a real flight.
        """
        from heteronav.mapping.stitch_stage import read_scene_json
        from heteronav.sim.config import config_from_dict
        from heteronav.sim.world_store import has_world, read_world

        info = read_scene_json(truth_dir)
        if "config" not in info:
            raise InputError("truth/scene.json: has no scene config to rebuild the simulated world from")
        world = cls(None, rng)
        world._config = config_from_dict(info["config"])
        if has_world(truth_dir):
            world._truth_dir = truth_dir
            world._scene = read_world(truth_dir, world._config)  # checked now; mapped, not read
        return world

    def release(self) -> None:
        """Drop the scene of a world read from a truth folder (the robots' part stays: the UGV's
        true track for scoring); a later use of :attr:`scene` maps or generates it again. A world
        given its scene in memory keeps it (nothing could rebuild it)."""
        if self._config is not None:
            self._scene = None

    def ugv_link(self, settings, uav_height_m: float) -> SimUgvLink:
        self.link = SimUgvLink(self.scene, settings, uav_height_m, self.rng.integers(2 ** 63))
        return self.link

    def dynamic_drive(self, terrain, settings, speed_m_s: float, progress=None, goal_xy=None,
                      goal_radius_m: float | None = None, estimator=None, uav_height_m: float | None = None):
        """Drive among ``settings.movers`` movers and ``settings.unseen_boxes`` boxes the survey
        missed, on the mission's map ``terrain`` (None: the scene's true map, for tests) toward the
        detected goal, with the depth sensor,
        the local costmap, D* Lite and the DWA (:mod:`heteronav.vehicles.dynamic_drive`).

        With ``estimator`` (a :class:`~heteronav.estimation.ugv_pose.UgvPoseEstimator`) the
        controller steers on its estimate, fed by this world's odometry and marker fixes of the
        drive's true motion (UAV at ``uav_height_m``, default 3 m above the UGV's roof); without
        it, on the true pose. Collisions are judged on the true pose either way.

        Returns
        -------
        (DriveResult, DriveWorld)
        """
        from heteronav.vehicles.dynamic_bench import drive_configs, mission_world
        from heteronav.vehicles.dynamic_drive import drive_dynamic

        world, base = mission_world(self.scene, terrain, settings.movers, settings.unseen_boxes, speed_m_s,
                                    self.rng.integers(2 ** 63), goal_xy, goal_radius_m)
        reactive, _ = drive_configs(base)
        source = None
        if estimator is not None:
            h = uav_height_m if uav_height_m is not None else self.scene.truth.ugv.spec.height_m + 3.0
            sensors = SimUgvLink(self.scene, settings, h, self.rng.integers(2 ** 63))
            sensors.pose = np.asarray(world.start_pose, float).copy()
            source = EstimatedPose(sensors, estimator)
        return drive_dynamic(world, reactive, self.rng.integers(2 ** 63), progress, pose_source=source), world

    def truth_track(self) -> tuple[np.ndarray, np.ndarray]:
        if self.link is None:
            raise InputError("world: the UGV has not been driven")
        return np.array(self.link.track_t), np.array(self.link.track)

    def land(self, uav_start_xyz, rng=None, config=None, from_index: int = 0):
        """The UAV lands on the UGV while it replays its true track from sample ``from_index`` on
        (the landing's ``t = 0``)."""
        from heteronav.mission.landing import LandingConfig, UgvMotion, simulate_landing

        t, pose = self.truth_track()
        k = min(max(int(from_index), 0), len(t) - 2)
        motion = UgvMotion(t[k:] - t[k], pose[k:])
        return simulate_landing(self.scene, motion, uav_start_xyz, rng=self.rng if rng is None else rng,
                                config=config or LandingConfig())


def simulate_survey(scene_name: str, seed: int | None, out_dir, *, rng=None, progress=None, overrides=None,
                    workers: int | None = None):
    """Fly the built-in scene's survey into ``out_dir`` (a survey folder with ``truth/`` and the team's
    ``team.json``); returns the scene.

    The shots are rendered on a process pool of ``workers`` (None or 0: every core; 1: this
    process); the folder is the same on any number of workers (``heteronav survey``'s, byte for byte).
    """
    from heteronav.parallel import make_executor
    from heteronav.sim import load_scene
    from heteronav.sim.stage import write_survey

    scene = load_scene(scene_name, seed, **(overrides or {}))
    with make_executor(workers or None) as ex:
        write_survey(scene, out_dir, rng=rng, progress=progress, team=team_of(scene), executor=ex)
    return scene


def team_of(scene) -> dict:
    """What a team flying this scene states about its robots and sensors (``team.json``)."""
    from heteronav.sim.stage import team_file

    return team_file(scene)


__all__ = ["EstimatedPose", "SimUgvLink", "SimWorld", "simulate_survey", "team_of"]
