"""Local control around what the global path did not know: a dynamic window approach (DWA).

Why DWA (Fox, Burgard & Thrun, IEEE RAM 1997) and not MPPI or regulated pure pursuit:

* it searches the robot's **own velocity space**: every candidate is a constant twist ``(v, omega)``
  reachable within one control period under the acceleration limits, driven along the exact arc
  of the unicycle model (eq. 2.9, :func:`heteronav.vehicles.ugv.unicycle_step`), and it is
  commanded through the same wheel saturation as the tracker, so it cannot ask the skid-steer
  for what it cannot do;
* each arc is checked against the costmap **and against the movers' predicted positions at the
  same instants** (constant-velocity prediction), which is what a moving obstacle needs; regulated
  pure pursuit only slows down near obstacles and never leaves the path;
* it is cheap and deterministic: ~100 arcs x 15 instants, vectorised, well above 20 Hz on one core
  (benchmarks/results/dynamic_*.md), while MPPI needs thousands of noisy rollouts per cycle and
  an rng in the control loop.

Hand-back to eq. 2.14: :func:`path_ahead_is_free` tells when the next stretch of the global path
is clear of sensed obstacles and of the movers' predicted positions; then the tracking law of
:func:`heteronav.vehicles.ugv_control.tracking_control` drives (with a reference taken on the path
at the robot's progress point) and the DWA is idle.

Frames: world ENU metres, poses ``(x_m, y_m, heading_rad)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range, positive
from heteronav.errors import InputError


@dataclass(frozen=True)
class DwaParams:
    """Dynamic window settings.

    Parameters
    ----------
    v_max_m_s : float
        Forward speed limit [m/s].
    v_reverse_m_s : float
        Largest reverse speed [m/s] (>= 0), to back away from an approaching mover.
    omega_max_rad_s : float
        Yaw-rate limit [rad/s].
    accel_m_s2, alpha_rad_s2 : float
        Acceleration limits that bound the dynamic window [m/s^2], [rad/s^2].
    horizon_s : float
        Length of each simulated arc [s].
    n_steps : int
        Instants checked along an arc.
    n_v, n_omega : int
        Samples of the window in v and omega.
    safety_m : float
        Extra distance kept from obstacles and movers [m].
    w_carrot, w_path, w_speed, w_clear : float
        Weights of the score: distance from the arc's end to the carrot point and to the path
        (per metre of ``v_max * horizon``), progress (how much nearer the carrot the arc's end is
        than the robot now, per metre of ``v_max * horizon``), clearance (fraction of
        ``clear_cap_m``).
    clear_cap_m : float
        Clearance beyond which more does not score [m].
    w_mover, mover_comfort_m : float
        Penalty weight on how far the smallest predicted gap to a mover over the arc falls below
        ``mover_comfort_m`` (fraction of it), so the robot keeps its distance before it must.
    mover_safety_m : float
        Distance kept from a mover's predicted disc [m] (movers turn and change speed).
    mover_horizon_s : float or None
        How far ahead the movers' predictions are checked [s] (default ``2 * horizon_s``). Beyond
        ``horizon_s`` the robot is taken to have stopped at its arc's end (an arc is safe only if
        stopping after it is), so it starts to yield to a mover that will reach it in 2-4 s,
        not only in the last 2 s, which is less than the UGV needs to get out of its way.
    n_reach_v, n_reach_omega : int
        Extra target twists over the whole velocity space (``[0, v_max] x [-omega_max,
        omega_max]``, this many samples each; 0 disables them), rolled out with the twist ramping
        to the target at ``accel_m_s2`` / ``alpha_rad_s2`` (:func:`ramp_rollouts`): a standing robot
        sees that it can accelerate out of a mover's way, which one period's window cannot show.
    w_track, track_s : float
        Penalty per mover whose **track** holds the rollout's end, where the robot stands if it
        stops: the segment the mover walks along, ``track_s`` (default ``mover_horizon``) of its
        speed behind it and ahead of it, widened by both radii and ``mover_safety_m``. Movers turn
        round (a patrol's ends) and come back faster than the prediction says, so the robot waits
        beside a mover's line, not on it.
    edge_band_m, w_edge : float
        Movers enter the scene from outside it, where the UAV does not report them: a mover
        appears at the edge and may reach a robot ``edge_band_m`` from it (the largest kind's
        radius plus 1 s of the fastest speed, plus the robot's radius) before the robot could get out of
        its way. A rollout's end within that band of the scene's edge (``dwa_command(...,
        bounds=...)``) is penalised by ``w_edge`` times how far into the band it lies (fraction of
        it), so the robot does not wait or evade toward the edge where it need not. 0 disables it.
    w_heading : float
        Weight of the heading term (Fox et al.'s "heading"): the angle between the robot's heading
        at the rollout's end and the bearing from there to the carrot, as a fraction of pi. Without
        it an arc that ends near the carrot facing away scores as well as one facing on. Off by
        default (0): at 0.5 it turned the UGV sharply toward its carrot, and on scene1 it swung
        into boxes the camera had not seen (3 static collisions in 100 trials, seventh session).
    mover_lead_s : float
        Every predicted disc is also wider by the mover's speed x this [s] from the first instant:
        how far the mover gets before the robot's command takes effect.
    mover_spread : float
        A mover's predicted disc grows by this fraction of its reported speed per second of
        prediction (the reports' 10 % velocity noise, and random walks that turn): at 4 s a lab
        vehicle at its own speed (0.41 m/s) is 0.25 m wider. Every mover check uses it, through one rule
        (:meth:`MoverPrediction.gap`): the DWA's rollouts and its evasion, the tracker's
        path-ahead check and the drive's no-path checks (standing still, backing off).
    """

    v_max_m_s: float = 0.3
    v_reverse_m_s: float = 0.1
    omega_max_rad_s: float = 2.0
    accel_m_s2: float = 1.0
    alpha_rad_s2: float = 6.0
    horizon_s: float = 2.0
    n_steps: int = 12
    n_v: int = 9
    n_omega: int = 15
    safety_m: float = 0.02
    w_carrot: float = 1.0
    w_path: float = 0.6
    w_speed: float = 0.3
    w_clear: float = 0.4
    clear_cap_m: float = 0.1
    w_mover: float = 1.0
    mover_comfort_m: float = 0.3
    mover_safety_m: float = 0.1
    mover_horizon_s: float | None = None
    n_reach_v: int = 5
    n_reach_omega: int = 9
    w_track: float = 0.5
    track_s: float | None = None
    mover_spread: float = 0.15
    mover_lead_s: float = 0.0
    w_heading: float = 0.0
    edge_band_m: float = 0.0
    w_edge: float = 1.0

    @property
    def mover_horizon(self) -> float:
        return max(self.horizon_s, self.mover_horizon_s if self.mover_horizon_s is not None else 2 * self.horizon_s)

    def __post_init__(self) -> None:
        for name in ("v_max_m_s", "omega_max_rad_s", "accel_m_s2", "alpha_rad_s2", "horizon_s", "clear_cap_m"):
            positive(name, getattr(self, name))
        for name in ("mover_spread", "mover_lead_s", "edge_band_m", "w_edge", "w_heading"):
            in_range(name, getattr(self, name), 0.0)

    @classmethod
    def for_robot(cls, speed_m_s: float, robot_radius_m: float) -> "DwaParams":
        """Defaults scaled to a robot's cruise speed and size."""
        # Reversing at up to half the cruise speed: the depth camera looks forward, so what is
        # behind the UGV was never seen; the drive allows a reverse rollout only along the track
        # the robot itself drove (``dwa_command(..., reverse_ok=...)``), the one place behind it
        # known to be free (reversing anywhere drove it into unseen box sides in the lab trials).
        return cls(v_max_m_s=speed_m_s, v_reverse_m_s=0.5 * speed_m_s, accel_m_s2=3.0 * speed_m_s,
                   safety_m=0.1 * robot_radius_m, clear_cap_m=0.6 * robot_radius_m,
                   mover_comfort_m=2.0 * robot_radius_m, mover_safety_m=1.0 * robot_radius_m)


@dataclass(frozen=True)
class MoverPrediction:
    """Movers as the UGV knows them: positions [m] at ``t_s``, velocities [m/s] and radii [m].

    ``age_s`` (M,), optional: how old each mover's report already is at ``t_s`` [s] (a coasted
    track, predicted on from its last report); a prediction's disc grows with its whole age
    (:meth:`grown_radius`).
    """

    xy_m: np.ndarray
    v_m_s: np.ndarray
    radius_m: np.ndarray
    t_s: float
    age_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.age_s is not None:
            age = np.asarray(self.age_s, float)
            if age.shape != np.shape(self.radius_m) or not np.all(np.isfinite(age)) or np.any(age < 0):
                raise InputError(f"age_s: expected {np.shape(self.radius_m)} finite ages >= 0 [s], one a mover, "
                                 f"got shape {age.shape}")

    @classmethod
    def none(cls) -> "MoverPrediction":
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), 0.0)

    def at(self, t_s) -> np.ndarray:
        """(T, M, 2) predicted positions at times (T,) [s] (constant velocity)."""
        tau = np.asarray(t_s, float).reshape(-1, 1, 1) - self.t_s
        return self.xy_m[None] + tau * self.v_m_s[None]

    def grown_radius(self, t_s, spread: float, lead_s: float = 0.0) -> np.ndarray:
        """(T, M) radius [m] of each mover's predicted disc at times (T,) [s]: its radius plus its
        reported speed x (``lead_s`` + ``spread`` x the prediction's age), the age being the
        report's own age plus the time since ``t_s`` (never less than the radius)."""
        tau = np.maximum(np.asarray(t_s, float).reshape(-1, 1) - self.t_s, 0.0)
        if self.age_s is not None:
            tau = tau + np.asarray(self.age_s, float)[None]
        return self.radius_m[None] + np.hypot(*self.v_m_s.T)[None] * (float(lead_s) + float(spread) * tau)

    def gap(self, xy_m: np.ndarray, t_s, spread: float, lead_s: float = 0.0) -> np.ndarray:
        """(T, P, M) distance [m] from points ``xy_m`` (T, P, 2), where the robot is at times
        ``t_s`` (T,) [s], to each mover's grown predicted disc (:meth:`grown_radius`; negative
        inside). The one disc rule of the DWA, the tracker's check and the drive's no-path checks."""
        t = np.asarray(t_s, float).reshape(-1)
        mp = self.at(t)  # (T, M, 2)
        xy = np.asarray(xy_m, float)
        d = np.hypot(xy[:, :, None, 0] - mp[:, None, :, 0], xy[:, :, None, 1] - mp[:, None, :, 1])
        return d - self.grown_radius(t, spread, lead_s)[:, None, :]


def arcs(pose, v: np.ndarray, w: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Poses along constant-twist arcs: (S, T, 3) for S twists ``(v, w)`` at T times [s] (exact eq. 2.9)."""
    x0, y0, th0 = float(pose[0]), float(pose[1]), float(pose[2])
    t = times[None, :]
    dth = w[:, None] * t
    chord = v[:, None] * t * np.sinc(dth / (2 * np.pi))
    mid = th0 + dth / 2
    return np.stack([x0 + chord * np.cos(mid), y0 + chord * np.sin(mid), th0 + dth], axis=-1)


def ramp_rollouts(pose, v0: float, w0: float, v_target: np.ndarray, w_target: np.ndarray, accel_m_s2: float,
                  alpha_rad_s2: float, horizon_s: float, n_steps: int, substeps: int = 2) -> np.ndarray:
    """Poses (S, n_steps, 3) at ``horizon_s * k / n_steps`` (k = 1..n_steps) of rollouts whose twist
    ramps from ``(v0, w0)`` to each target ``(v_target, w_target)`` (S,) at the acceleration
    limits [m/s^2], [rad/s^2] and then holds it.

    Each of ``substeps`` pieces per instant is driven as the exact arc (eq. 2.9) of the twist at
    the piece's middle; a target within one piece's reach is the constant-twist arc of
    :func:`arcs` up to that first piece.
    """
    x0, y0, th0 = float(pose[0]), float(pose[1]), float(pose[2])
    n = int(n_steps) * int(substeps)
    d = horizon_s / n
    tau = (np.arange(n) + 0.5) * d  # middle of each piece
    v = v0 + np.clip(np.asarray(v_target, float)[:, None] - v0, -accel_m_s2 * tau, accel_m_s2 * tau)
    w = w0 + np.clip(np.asarray(w_target, float)[:, None] - w0, -alpha_rad_s2 * tau, alpha_rad_s2 * tau)
    dth = w * d
    th_start = th0 + np.concatenate([np.zeros((len(v), 1)), np.cumsum(dth, axis=1)[:, :-1]], axis=1)
    chord = v * d * np.sinc(dth / (2 * np.pi))
    mid = th_start + dth / 2
    x = x0 + np.cumsum(chord * np.cos(mid), axis=1)
    y = y0 + np.cumsum(chord * np.sin(mid), axis=1)
    th = th_start + dth
    k = np.arange(int(substeps) - 1, n, int(substeps))
    return np.stack([x[:, k], y[:, k], th[:, k]], axis=-1)


@dataclass(frozen=True)
class DwaChoice:
    """What :func:`dwa_command` chose: the twist to command now (the first control period's step
    toward the rollout's target twist), whether the rollout is collision-free over the horizon,
    the first-collision time of the best rollout if none is (inf when free), and the target."""

    v_m_s: float
    omega_rad_s: float
    admissible: bool
    collision_time_s: float
    target_v_m_s: float = 0.0
    target_omega_rad_s: float = 0.0
    #: Whether some rollout other than standing still stays clear of static obstacles (when the
    #: choice is not admissible only because of the movers, the robot waits; it is not boxed in).
    static_way_out: bool = True


def dwa_command(pose, v_now: float, w_now: float, dt_s: float, carrot_xy, path_xy: np.ndarray, clearance,
                movers: MoverPrediction, t_now_s: float, robot_radius_m: float, params: DwaParams,
                footprint_ok=None, reverse_ok=None, footprint_lw=None, bounds=None) -> DwaChoice:
    """One DWA cycle.

    Parameters
    ----------
    pose : (3,) array_like
        Current pose.
    v_now, w_now : float
        Current twist [m/s], [rad/s].
    dt_s : float
        Control period [s]: the window is ``v_now +- accel dt`` and ``w_now +- alpha dt``.
    carrot_xy : (2,) array_like or None
        Point on the global path to head for [m]; None when there is no path (the drive's
        no-path branch, evading a mover): the carrot and progress terms are then 0, and only
        safety (the movers' penalty, clearance, the scene's edge) scores.
    path_xy : (N, 2) ndarray
        Stretch of the global path ahead [m].
    clearance : callable
        ``clearance((..., 2) world points) -> (...,)`` distance to the nearest obstacle [m]
        (e.g. :meth:`heteronav.vehicles.costmap.LocalCostmap.clearance_at`).
    movers : MoverPrediction
    t_now_s : float
        Current time [s] (for the movers' prediction).
    robot_radius_m : float
        Circumscribed radius [m].
    params : DwaParams
    footprint_ok : callable, optional
        ``footprint_ok(rollouts (S, T, 3)) -> (S,) bool``: an extra static check of each rollout's
        poses (the drive's: the footprint stays out of cells the depth camera never saw); a
        rollout it rejects counts as one that hits a static obstacle.
    reverse_ok : callable, optional
        ``reverse_ok(rollouts (R, T, 3)) -> (R,) bool``, the same for the rollouts that reverse
        (a target or window speed below zero; the drive's: they stay on the robot's own track).
    footprint_lw : (float, float), optional
        The footprint rectangle's length and width [m]: the evasion (when no rollout keeps the
        margins) then measures true contact from the rectangle, not from the circumscribed disc
        (sideways the disc is ``radius - width / 2`` too wide: 7 cm for the lab UGV).
    bounds : (float, float, float, float), optional
        The scene's extent ``(x_min, x_max, y_min, y_max)`` [m], where the UAV reports movers:
        with ``params.edge_band_m`` > 0, rollout ends near its edge are penalised (see
        :class:`DwaParams`).

    Returns
    -------
    DwaChoice
        The best collision-free arc's twist; if every arc collides, the one whose first collision
        comes last (``admissible`` False).
    """
    p = params
    v_lo = max(-p.v_reverse_m_s, v_now - p.accel_m_s2 * dt_s)
    v_hi = min(p.v_max_m_s, v_now + p.accel_m_s2 * dt_s)
    v_hi = max(v_hi, v_lo)  # after backing off (v_now < 0) the window starts at a standstill
    w_lo = max(-p.omega_max_rad_s, w_now - p.alpha_rad_s2 * dt_s)
    w_hi = min(p.omega_max_rad_s, w_now + p.alpha_rad_s2 * dt_s)
    vs = np.unique(np.r_[np.linspace(v_lo, v_hi, p.n_v), np.clip(0.0, v_lo, v_hi)])
    ws = np.unique(np.r_[np.linspace(w_lo, w_hi, p.n_omega), np.clip(0.0, w_lo, w_hi)])
    V, W = np.meshgrid(vs, ws, indexing="ij")
    V, W = V.reshape(-1), W.reshape(-1)
    # Reversing is straight only, whoever calls: a reverse target turns at zero rate (a reverse
    # arc that turns swings the front corners sideways, into what the forward camera never saw:
    # a lab trial, seed 6061 #72, clipped the map's hazard so). The window's reverse speeds keep
    # only its zero-turn target.
    keep = (V >= -1e-12) | (np.abs(W) < 1e-12)
    V, W = V[keep], W[keep]
    if p.n_reach_v > 0 and p.n_reach_omega > 0:
        # Targets over the whole velocity space, reached at the acceleration limits: from a
        # standstill the window alone holds only slow arcs, which cannot get out of a mover's way.
        # Reverse targets (half as many steps, straight) when the robot may reverse.
        n_back = max(p.n_reach_v // 2, 1) if p.v_reverse_m_s > 0 else 0
        rv, rw = np.meshgrid(np.linspace(0.0, p.v_max_m_s, p.n_reach_v),
                             np.linspace(-p.omega_max_rad_s, p.omega_max_rad_s, p.n_reach_omega), indexing="ij")
        v_back = np.linspace(-p.v_reverse_m_s, 0.0, n_back + 1)[:-1]
        V = np.r_[V, v_back, rv.reshape(-1)]
        W = np.r_[W, np.zeros(n_back), rw.reshape(-1)]
    times = np.linspace(p.horizon_s / p.n_steps, p.horizon_s, p.n_steps)
    traj = ramp_rollouts(pose, v_now, w_now, V, W, p.accel_m_s2, p.alpha_rad_s2, p.horizon_s, p.n_steps)
    xy = traj[..., :2]
    static_clear = clearance(xy) - robot_radius_m  # (S, T)
    if footprint_ok is not None:
        # A rejected rollout hits "static" from its first instant (standing still is kept below).
        static_clear = np.where(np.asarray(footprint_ok(traj), bool)[:, None], static_clear, -np.inf)
    back = V < -1e-12
    if reverse_ok is not None and back.any():
        rev_ok = np.ones(len(V), bool)
        rev_ok[back] = np.asarray(reverse_ok(traj[back]), bool)
        static_clear = np.where(rev_ok[:, None], static_clear, -np.inf)
    clear = static_clear
    mover_pen = np.zeros(len(V))
    if len(movers.radius_m):
        # Past the arc's horizon the robot is taken to stand at the arc's end (it stops there).
        n_hold = int(np.ceil((p.mover_horizon - p.horizon_s) / (p.horizon_s / p.n_steps) - 1e-9))
        t_all = np.r_[times, p.horizon_s + (np.arange(n_hold) + 1) * (p.horizon_s / p.n_steps)]
        xy_all = np.concatenate([xy, np.repeat(xy[:, -1:], n_hold, axis=1)], axis=1)
        mp = movers.at(t_now_s + t_all)  # (T', M, 2)
        # The prediction's uncertainty grows with its age (velocity noise, turning walks).
        grown = movers.grown_radius(t_now_s + t_all, p.mover_spread, p.mover_lead_s)  # (T', M)
        d = movers.gap(xy_all.transpose(1, 0, 2), t_now_s + t_all, p.mover_spread, p.mover_lead_s).transpose(1, 0, 2)
        d = d.min(axis=2) - robot_radius_m
        if footprint_lw is not None:
            # The rectangle's distance to each grown disc at every instant (body frame).
            L2, W2 = 0.5 * float(footprint_lw[0]), 0.5 * float(footprint_lw[1])
            th = np.concatenate([traj[..., 2], np.repeat(traj[:, -1:, 2], n_hold, axis=1)], axis=1)[:, :, None]
            rx = mp[None, :, :, 0] - xy_all[:, :, None, 0]
            ry = mp[None, :, :, 1] - xy_all[:, :, None, 1]
            u = np.abs(np.cos(th) * rx + np.sin(th) * ry) - L2
            w_ = np.abs(-np.sin(th) * rx + np.cos(th) * ry) - W2
            contact = (np.hypot(np.maximum(u, 0.0), np.maximum(w_, 0.0)) + np.minimum(np.maximum(u, w_), 0.0)
                       - grown[None]).min(axis=2)
        else:
            contact = d
        # A mover's gap counts against its own, larger margin (it may turn or speed up).
        clear = np.minimum(np.concatenate([clear, np.repeat(clear[:, -1:], n_hold, axis=1)], axis=1),
                           d - (p.mover_safety_m - p.safety_m))
        mover_pen = np.clip(1.0 - d.min(axis=1) / p.mover_comfort_m, 0.0, 1.0)
        if p.w_track > 0:
            mover_pen = mover_pen + p.w_track * _in_tracks(xy[:, -1], movers, robot_radius_m + p.mover_safety_m,
                                                          p.track_s if p.track_s is not None else p.mover_horizon)
        times = t_all
    else:
        contact = None
    hit = clear < p.safety_m
    first = np.where(hit.any(axis=1), times[np.argmax(hit, axis=1)], np.inf)
    ok = ~np.isfinite(first)
    # Standing still never drives into a static obstacle, whatever the costmap says.
    still = np.all(np.abs(traj - np.asarray(pose, float)[None, None]) < 1e-12, axis=(1, 2))
    static_ok = ~(static_clear < p.safety_m).any(axis=1) | still
    # What is commanded now: the first control period's step toward the target.
    V_cmd = v_now + np.clip(V - v_now, -p.accel_m_s2 * dt_s, p.accel_m_s2 * dt_s)
    W_cmd = w_now + np.clip(W - w_now, -p.alpha_rad_s2 * dt_s, p.alpha_rad_s2 * dt_s)
    scale = max(p.v_max_m_s * p.horizon_s, 1e-9)
    end = xy[:, -1]
    has_carrot = carrot_xy is not None
    # Without a carrot every rollout is scored as if it ended on it: no carrot, progress or heading term.
    carrot = np.asarray(carrot_xy if has_carrot else pose[:2], float)
    d_carrot = np.hypot(*(end - carrot[None]).T) / scale if has_carrot else np.zeros(len(V))
    if len(path_xy):
        d_path = np.min(np.hypot(end[:, None, 0] - path_xy[None, :, 0], end[:, None, 1] - path_xy[None, :, 1]),
                        axis=1) / scale
    else:
        d_path = np.zeros(len(V))
    # Speed scores as the progress the rollout makes toward the carrot (seventh session: it scored
    # the distance travelled in any direction, so among movers, where the carrot term was flat,
    # a fast tight circle outscored turning toward the carrot and the lab UGV drove loops).
    here_c = float(np.hypot(*(np.asarray(pose, float)[:2] - carrot)))
    progress = np.maximum(here_c - d_carrot * scale, 0.0) if has_carrot else np.zeros(len(V))
    score = (p.w_carrot * d_carrot + p.w_path * d_path - p.w_speed * progress / scale
             - p.w_clear * np.clip(clear.min(axis=1), 0.0, p.clear_cap_m) / p.clear_cap_m + p.w_mover * mover_pen)
    if p.w_heading > 0 and has_carrot:
        to_c = carrot[None] - end
        bearing = np.arctan2(to_c[:, 1], to_c[:, 0])
        err = np.abs(np.angle(np.exp(1j * (bearing - traj[:, -1, 2]))))
        err = np.where(np.hypot(to_c[:, 0], to_c[:, 1]) < 1e-9, 0.0, err)  # on the carrot: no bearing to face
        # Reversing faces away from where it goes: its heading term is that of its back.
        err = np.where(back, np.pi - err, err)
        score = score + p.w_heading * err / np.pi
    if bounds is not None and p.edge_band_m > 0:
        x_lo, x_hi, y_lo, y_hi = (float(b) for b in bounds)
        d_edge = np.minimum.reduce([end[:, 0] - x_lo, x_hi - end[:, 0], end[:, 1] - y_lo, y_hi - end[:, 1]])
        score = score + p.w_edge * np.clip(1.0 - d_edge / p.edge_band_m, 0.0, 1.0)
    # Reversing is for getting out of a mover's way: only when no forward rollout is admissible.
    if (ok & ~back).any():
        ok = ok & ~back
    if ok.any():
        k = int(np.flatnonzero(ok)[np.argmin(score[ok])])
        return DwaChoice(float(V_cmd[k]), float(W_cmd[k]), True, float("inf"), float(V[k]), float(W[k]))
    # Every arc collides. Static obstacles come first: only arcs that stay clear of them (standing
    # still always does) are considered. Among those, evasion: with movers, the one whose true
    # contact with a mover (footprint disc against its grown predicted disc, no margin) comes
    # last, and then the one that keeps the largest true gap over the whole horizon; a robot
    # already inside a mover's margin thus still gets out of its way instead of taking any arc.
    way_out = bool((static_ok & ~still).any())
    cand_all = np.flatnonzero(static_ok)
    if cand_all.size == 0:
        # Moving too fast to stop within the window: brake hardest, toward a standstill in both
        # speed and turn rate (sixth session: this took the smallest *signed* speed, so a robot
        # reversing kept reversing at full speed, and turning, into a map hazard: lab, seed 777).
        a_v = np.abs(V_cmd)
        slow = np.flatnonzero(a_v <= a_v.min() + 1e-12)
        a_w = np.abs(W_cmd[slow])
        cand_all = slow[a_w <= a_w.min() + 1e-12]
    if contact is not None and (mover_first := _first_time(contact[cand_all] < 0.0, times)).size:
        step = p.horizon_s / p.n_steps
        cand = cand_all[mover_first >= mover_first.max() - 0.5 * step]
        gap = contact[cand].min(axis=1)
        best = gap.max()
        # Near-ties in the gap (within a cell's worth: the reports' noise) go to the DWA's score.
        close = cand[gap >= best - p.safety_m]
        k = int(close[np.argmin(score[close])])
        return DwaChoice(float(V_cmd[k]), float(W_cmd[k]), False, float(first[k]), float(V[k]), float(W[k]), way_out)
    latest = first[cand_all].max()
    cand = cand_all[first[cand_all] >= latest - 1e-12]
    upto = np.arange(len(times))[None, :] < np.argmax(hit[cand], axis=1)[:, None]
    gap = np.where(upto, clear[cand], np.inf).min(axis=1)
    gap = np.where(np.isfinite(gap), gap, clear[cand].min(axis=1))
    k = int(cand[np.argmax(gap)])
    return DwaChoice(float(V_cmd[k]), float(W_cmd[k]), False, float(first[k]), float(V[k]), float(W[k]), way_out)


def _first_time(hit: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(S,) first time at which each row of ``hit`` (S, T) is true (inf if never)."""
    return np.where(hit.any(axis=1), times[np.argmax(hit, axis=1)], np.inf)


def _in_tracks(end_xy: np.ndarray, movers: MoverPrediction, reach_m: float, track_s: float) -> np.ndarray:
    """(S,) how many movers' tracks (see :class:`DwaParams` ``w_track``) hold each point of ``end_xy`` (S, 2)."""
    spd = np.hypot(*movers.v_m_s.T)
    moving = spd > 1e-6
    if not moving.any():
        return np.zeros(len(end_xy))
    u = movers.v_m_s[moving] / spd[moving, None]
    half = spd[moving] * track_s
    rel = end_xy[:, None, :] - movers.xy_m[None, moving]  # (S, M, 2)
    along = np.clip(np.einsum("smk,mk->sm", rel, u), -half[None], half[None])
    off = np.hypot(rel[..., 0] - along * u[None, :, 0], rel[..., 1] - along * u[None, :, 1])
    return np.sum(off < (movers.radius_m[moving] + reach_m)[None], axis=1).astype(float)


def path_ahead_is_free(pose, path_xy: np.ndarray, clearance, movers: MoverPrediction, t_now_s: float,
                       speed_m_s: float, robot_radius_m: float, params: DwaParams) -> bool:
    """Whether the path ahead (``v_max * horizon`` of it, plus the robot's radius) is clear.

    Clear means: every path point keeps ``robot_radius_m + safety_m`` from sensed and mapped
    obstacles, and, with the robot driving along it at ``speed_m_s`` from now (as far as it gets
    within ``params.mover_horizon``), no mover's
    predicted position comes within ``robot_radius_m + radius + 2 safety_m`` of where the robot
    would be at the same instant (with half a second of slack either way), nor comes that close to
    the robot's current position within the horizon (``robot_radius_m + radius + mover_safety_m +
    safety_m``).
    """
    if len(path_xy) == 0:
        return False
    seg = np.hypot(*np.diff(np.vstack([np.asarray(pose, float)[None, :2], path_xy]), axis=0).T)
    s = np.cumsum(seg)
    reach = params.v_max_m_s * params.horizon_s + robot_radius_m
    pts = path_xy[s <= reach]
    if len(pts) == 0:
        pts = path_xy[:1]
        s = s[:1]
    else:
        s = s[s <= reach]
    if np.any(clearance(pts) < robot_radius_m + params.safety_m):
        return False
    if len(movers.radius_m):
        # Movers are checked along the path as far as the robot gets within the movers' horizon.
        s_all = np.cumsum(seg)
        far = s_all <= params.v_max_m_s * params.mover_horizon + robot_radius_m
        if far.sum() > len(pts):
            pts, s = path_xy[far], s_all[far]
        t_here = t_now_s + s / max(speed_m_s, 1e-9)
        for dt in (-0.5, 0.0, 0.5):
            d = movers.gap(pts[:, None], np.maximum(t_here + dt, t_now_s), params.mover_spread,
                           params.mover_lead_s)  # (P, 1, M)
            if np.any(d < robot_radius_m + params.mover_safety_m + params.safety_m):
                return False
        # Also whatever comes to where the robot is now within the horizon (it may have to turn
        # in place or start slowly before it is anywhere along the path).
        # Over the movers' whole horizon: the tracker may turn in place first, and a faster mover
        # from behind needs the robot to start getting out of its way early.
        if not standing_is_safe(pose, movers, t_now_s, robot_radius_m + params.mover_safety_m, params):
            return False
    return True


def standing_is_safe(pose, movers: MoverPrediction, t_now_s: float, keep_m: float, params: DwaParams) -> bool:
    """Whether every mover's grown predicted disc (:meth:`MoverPrediction.gap`) keeps ``keep_m``
    plus ``params.safety_m`` from the robot's centre ``pose[:2]`` while it stands there over the
    movers' horizon (``params.mover_horizon``, sampled at twice the DWA's instants)."""
    if not len(movers.radius_m):
        return True
    tau = np.linspace(0.0, params.mover_horizon, 2 * params.n_steps + 1)
    here = np.broadcast_to(np.asarray(pose, float)[:2], (len(tau), 1, 2))
    return bool(np.all(movers.gap(here, t_now_s + tau, params.mover_spread, params.mover_lead_s)
                       >= keep_m + params.safety_m))
