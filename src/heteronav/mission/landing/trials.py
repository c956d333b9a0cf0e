"""Monte Carlo evaluation of the landing: seeds x UGV speeds x path kinds.

Each trial draws, from its own child of the study's random generator: a hazard-clear UGV path
(:func:`~heteronav.mission.landing.world.random_ugv_motion`), the UAV's start (hovering
``START_HEIGHT_M`` above the ground, within ``START_OFFSET_M`` of the UGV, at a random heading),
and every noise of the landing run. Trials are independent and reproducible from
``(seed, trial index)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heteronav.checks import in_range
from heteronav.errors import InputError
from heteronav.mission.landing.loop import LandingConfig, LandingResult
from heteronav.mission.landing.world import PATH_KINDS, Scene, hazard_clearance_m, random_ugv_motion, simulate_landing, skip_map
from heteronav.progress import ProgressHook

#: The UAV returns from its survey at the lab's flight height [m above the ground datum].
START_HEIGHT_M = 1.5
#: Largest horizontal distance between the UAV's start and the UGV's [m].
START_OFFSET_M = 0.5
#: Most trials one study runs.
MAX_TRIALS = 10_000


@dataclass(frozen=True)
class Trial:
    """One Monte Carlo trial: its index, path kind, UGV speed [m/s] and result."""

    index: int
    path: str
    speed_m_s: float
    result: LandingResult

    def as_dict(self) -> dict:
        return {"trial": self.index, "path": self.path, "ugv_speed_m_s": self.speed_m_s, **self.result.summary()}


@dataclass(frozen=True)
class LandingStudy:
    """Trials of one (path, speed) cell and their statistics.

    Attributes
    ----------
    path : str
    speed_m_s : float
    seed : int or None
    trials : tuple of Trial
    """

    path: str
    speed_m_s: float
    seed: int | None
    trials: tuple[Trial, ...]

    @property
    def success_rate(self) -> float:
        """Share of trials that landed, 0-1."""
        return float(np.mean([t.result.success for t in self.trials])) if self.trials else math.nan

    def _errors(self) -> np.ndarray:
        return np.array([t.result.error_m for t in self.trials if t.result.success])

    def stats(self) -> dict:
        """Success rate, landing error over successful trials (median, p95, max) [m], time to land
        (median, max) [s], aborts and wall-clock runtime per trial [s]."""
        e = self._errors()
        times = np.array([t.result.time_s for t in self.trials if t.result.success])
        run = np.array([t.result.runtime_s for t in self.trials])
        statuses: dict[str, int] = {}
        for t in self.trials:
            statuses[t.result.status.value] = statuses.get(t.result.status.value, 0) + 1

        def q(a, p):
            return float(np.percentile(a, p)) if len(a) else None

        return {
            "path": self.path, "ugv_speed_m_s": self.speed_m_s, "trials": len(self.trials),
            "success_rate": self.success_rate, "statuses": statuses,
            "median_error_m": q(e, 50), "p95_error_m": q(e, 95), "max_error_m": q(e, 100),
            "median_time_s": q(times, 50), "max_time_s": q(times, 100),
            "aborts": int(sum(t.result.aborts for t in self.trials)),
            "median_ugv_speed_at_touchdown_m_s": q(np.array([t.result.ugv_speed_m_s for t in self.trials
                                                              if t.result.success]), 50),
            "runtime_per_trial_s": float(np.mean(run)) if len(run) else None,
        }

    def as_dict(self) -> dict:
        """Statistics and every trial's summary, JSON-ready."""
        return {**self.stats(), "seed": self.seed, "per_trial": [t.as_dict() for t in self.trials]}


def run_trials(scene: Scene, n_trials: int, speed_m_s: float, path: str = "straight", rng=0,
               config: LandingConfig = LandingConfig(), progress: ProgressHook | None = None) -> LandingStudy:
    """Run ``n_trials`` independent landings on one path kind at one UGV speed.

    Parameters
    ----------
    scene : Scene
    n_trials : int
        At least 1.
    speed_m_s : float
        UGV speed [m/s], 0-5.
    path : {"straight", "curved"}
    rng : int or numpy.random.Generator
        The study's seed; trial ``i`` uses the ``i``-th spawned child.
    config : LandingConfig
    progress : ProgressHook, optional
        Called after each trial.

    Returns
    -------
    LandingStudy
    """
    if isinstance(n_trials, bool) or not isinstance(n_trials, (int, np.integer)) or not 1 <= n_trials <= MAX_TRIALS:
        raise InputError(f"n_trials: expected an integer in [1, {MAX_TRIALS}], got {n_trials!r}")
    if path not in PATH_KINDS:
        raise InputError(f"path: expected one of {', '.join(PATH_KINDS)}, got {path!r}")
    speed = in_range("speed_m_s", speed_m_s, 0.0, 5.0)
    seed = int(rng) if isinstance(rng, (int, np.integer)) else None
    children = np.random.default_rng(rng).spawn(int(n_trials))
    skip = skip_map(scene, ground_only=True)
    clearance = hazard_clearance_m(scene)
    ground = scene.truth.terrain.elevation
    trials = []
    label = f"landing {path} {speed:g} m/s"
    if progress is not None:
        progress(0, n_trials, label)
    for i, gen in enumerate(children):
        motion = random_ugv_motion(scene, path, speed, config.max_time_s, gen, clearance)
        p0 = motion.pose[0]
        r = START_OFFSET_M * math.sqrt(gen.uniform())
        a = gen.uniform(-math.pi, math.pi)
        xy = p0[:2] + r * np.array([math.cos(a), math.sin(a)])
        r, c = scene.grid.clamped_index(xy)
        z0 = float(np.nan_to_num(ground[r[0], c[0]]))
        yaw = gen.uniform(-math.pi, math.pi)
        res = simulate_landing(scene, motion, [xy[0], xy[1], z0 + START_HEIGHT_M], gen, config, yaw, skip=skip)
        trials.append(Trial(i, path, speed, res))
        if progress is not None:
            progress(i + 1, n_trials, label)
    return LandingStudy(path, speed, seed, tuple(trials))
