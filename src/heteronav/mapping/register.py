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

``features`` and ``hybrid`` then compare each frame's feature placement with its telemetry
(:mod:`heteronav.mapping.telemetry_check`) and flag the frames whose yaw, position or height the
images contradict; hybrid corrects their telemetry from the images and registers again, features
leaves them out of the tie to the ground. Nothing georeferenced is changed without a flag.

One module per job: settings (:mod:`~heteronav.mapping.register_config`), telemetry placement and
overlap (:mod:`~heteronav.mapping.priors`), matching a pair (:mod:`~heteronav.mapping.pair_match`,
on :mod:`heteronav.perception.features`), homography refinement
(:mod:`~heteronav.mapping.homography_refine`), pose refinement (:mod:`~heteronav.mapping.pose_refine`),
placement per method (:mod:`~heteronav.mapping.placement`), view graphs
(:mod:`~heteronav.mapping.graph`), the telemetry check; this module composes them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from heteronav.errors import InputError
from heteronav.mapping.parallel_tasks import work_folder
from heteronav.mapping.frames import Frame, TelemetrySigma
from heteronav.mapping.homography_refine import refine_placements
from heteronav.mapping.pair_match import PairMatch, detect_features, match_pair
from heteronav.mapping.placement import Placement, place_features, place_hybrid, register_pose
from heteronav.mapping.priors import (candidate_pairs, frame_gsd_m, prior_ground_from_image, shift_m,
                                      stated_sigma_m)
from heteronav.mapping.register_config import DETECTORS, HYBRID_MODELS, METHODS, RegistrationConfig
from heteronav.mapping.telemetry_check import TelemetryCheck, check_telemetry, corrected_pose
from heteronav.progress import ProgressHook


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


def register_frames(frames: list[Frame], method: str = "hybrid", *, config: RegistrationConfig | None = None,
                    sigma: TelemetrySigma | None = None, rng=None,
                    progress: ProgressHook | None = None, executor=None, work_dir=None) -> Registration:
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
    executor : heteronav.parallel.Executor, optional
        Where the per-frame feature detection and the per-pair matching run (default: this
        process). The tasks get paths (an :class:`~heteronav.mapping.frames.ImageSource`, the
        features' files), not arrays, when the frames are lazy.
    work_dir : path-like, optional
        Where the features' files go (one ``.npz`` per frame); default a temporary folder, removed
        afterwards. A Dask cluster's workers must see it (a shared file system).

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
        pl = register_pose(frames, config)
        return Registration(method, _sized(frames, pl), (), True, time.perf_counter() - t0)
    with work_folder(work_dir, "heteronav-features-") as wd:
        return _register_features(frames, method, config, sigma, gen, progress, executor, wd, t0)


class _Matcher:
    """Runs candidate pairs' matches through the executor, each pair once per prior.

    Every pair has its own RANSAC seeds, drawn from ``(base seed, i, j)``, so a pair's result does
    not depend on which other pairs are matched, in which order or on how many workers; a pair
    asked again with the same prior (the second registration after a telemetry correction, for
    the frames it did not correct) is answered from the first time.
    """

    def __init__(self, feats: list[str], frames, config, gen, executor, progress) -> None:
        self.feats, self.frames, self.config, self.executor, self.progress = feats, frames, config, executor, progress
        self.base = int(gen.integers(0, 2 ** 31 - 1))
        self.cache: dict = {}

    @staticmethod
    def _key(i, j, Hp, rad):
        return (i, j, None if Hp is None else np.asarray(Hp, float).tobytes(), rad)

    def _hit(self, key, fallback: bool) -> bool:
        return key in self.cache and (self.cache[key][1] or not fallback)

    def run(self, jobs) -> list:
        """``jobs``: (i, j, H_j_from_i prior or None, radius or None, fallback); results in order,
        each ``(PairMatch or None, reason, free match (H, inliers) or None)``.

        A pair whose guided match is known (asked before without the fallback) and failed is
        matched again only without the prior (the task's ``"free"`` mode), not guided a second time.
        """
        from heteronav.mapping.parallel_tasks import pair_match_task
        from heteronav.parallel import run_map

        todo, items, names = [], [], []
        for i, j, Hp, rad, fb in jobs:
            key = self._key(i, j, Hp, rad)
            if self._hit(key, fb) or any(key == t[0] for t in todo):
                continue
            seeds = np.random.SeedSequence([self.base, i, j]).generate_state(2)
            fi, fj = self.frames[i].camera, self.frames[j].camera
            known = self.cache.get(key)
            mode = fb
            if fb and known is not None and known[0][0] is None:
                mode = "free"  # the guided match failed before: only the free match is missing
            todo.append((key, fb))
            items.append((self.feats[i], self.feats[j], (fi.width, fi.height), (fj.width, fj.height), Hp, rad,
                          (int(seeds[0]), int(seeds[1])), mode))
            names.append(f"{self.frames[i].name}|{self.frames[j].name}")
        if items:
            out = run_map(self.executor, pair_match_task, items, label="matching pairs", names=names,
                          progress=self.progress, config=self.config)
            for (key, fb), res in zip(todo, out):
                if res[0] is None and res[1] is None:  # the "free" mode: the guided answer is the known one
                    res = (None, self.cache[key][0][1], res[2])
                self.cache[key] = (res, fb)
        results = []
        for i, j, Hp, rad, fb in jobs:
            pm, why, free = self.cache[self._key(i, j, Hp, rad)][0]
            results.append((pm, why, free if fb else None))
        return results


def _register_features(frames, method, config, sigma, gen, progress, executor, wd: Path, t0: float) -> Registration:
    from heteronav.mapping.parallel_tasks import stitch_features_task
    from heteronav.parallel import run_map

    # each frame's features go to a file: the workers read them, nothing holds every frame's
    items = [(k, f.image if f.image is not None else f.source) for k, f in enumerate(frames)]
    feats = run_map(executor, stitch_features_task, items, label="detecting features",
                    names=[f.name for f in frames], progress=progress, out_dir=str(wd), config=config)
    matcher = _Matcher(feats, frames, config, gen, executor, progress)
    reg = _register_matched(frames, method, matcher, config, sigma, gen, progress)
    if not config.check_telemetry or reg.check is None or not reg.check.flagged:
        return replace(reg, seconds=time.perf_counter() - t0)
    chk = reg.check
    notes = {k: list(v) for k, v in chk.flags.items() if v}
    if method == "features":
        # the flagged frames' telemetry stays out of the tie to the ground (their images still place them)
        reg = _register_matched(frames, method, matcher, replace(config, check_telemetry=False), sigma, gen, None,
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
        reg = _register_matched(fixed, method, matcher, replace(config, check_telemetry=False), sigma, gen, None)
    pl = tuple(replace(p, flags=tuple(notes.get(k, ()))) for k, p in enumerate(reg.placements))
    return replace(reg, placements=pl, check=chk, seconds=time.perf_counter() - t0)


def _sized(frames: list[Frame], placements) -> tuple[Placement, ...]:
    return tuple(replace(p, width=f.camera.width, height=f.camera.height) for f, p in zip(frames, placements))


def _accepted(frames, method, cand, matched, priors, stated, gsd, config):
    """The matched pairs that are accepted (hybrid: they agree with the two priors to within their
    stated errors) and the reason of each pair that is not, keyed ``"name_i|name_j"``."""
    pairs: list[PairMatch] = []
    failures: dict[str, str] = {}
    for i, j in cand:
        pm, why, _ = matched[(i, j)]
        if pm is None:
            failures[f"{frames[i].name}|{frames[j].name}"] = why
            continue
        if method == "hybrid":
            Gj_via_i = priors[i] @ pm.H_i_from_j
            gate = config.gate_sigmas * np.hypot(stated[i], stated[j]) + config.gate_floor_px * gsd[j]
            dis = shift_m(Gj_via_i, priors[j], frames[j])
            if dis > gate:
                failures[f"{frames[i].name}|{frames[j].name}"] = f"pair disagrees with telemetry by {dis:.3g} m > {gate:.3g} m"
                continue
        pairs.append(PairMatch(i, j, pm.H_i_from_j, pm.uv_i, pm.uv_j, pm.n_matches))
    return pairs, failures


def _register_matched(frames, method, matcher: _Matcher, config, sigma, gen, progress,
                      exclude_from_tie=frozenset()) -> Registration:
    """Pair matching and placement of ``features`` / ``hybrid`` (features already detected, in files)."""
    n = len(frames)
    priors = {k: G for k, f in enumerate(frames) if (G := prior_ground_from_image(f, config.ground_z_m)) is not None}
    stated = {k: stated_sigma_m(frames[k], sigma, config.ground_z_m) for k in priors}
    gsd = {k: frame_gsd_m(frames[k], priors[k]) for k in priors}
    cand = candidate_pairs(frames, priors, method, config)
    guide = {}
    for i, j in cand:
        Hp, rad = None, None
        if method == "hybrid":
            Hp = np.linalg.inv(priors[j]) @ priors[i]
            rad_m = config.search_sigmas * np.hypot(stated[i], stated[j])
            rad = float(max(rad_m / gsd[j], config.search_floor_px))
        guide[(i, j)] = (Hp, rad)
    # every pair guided by its prior first, in parallel through the executor; in the order of cand
    matched = dict(zip(cand, matcher.run([(i, j, *guide[(i, j)], False) for i, j in cand])))
    pairs, failures = _accepted(frames, method, cand, matched, priors, stated, gsd, config)
    if method == "hybrid" and config.check_telemetry:
        # a frame that none of its pairs' guided matches accepted: do its images, matched without
        # the prior, contradict its telemetry? (a flipped yaw, a GPS jump: the telemetry check's
        # evidence). Frames with an accepted pair are not matched again.
        ok = {k for p in pairs for k in (p.i, p.j)}
        again = [(i, j) for i, j in cand if (i not in ok or j not in ok) and matched[(i, j)][0] is None]
        if again:
            for ij, res in zip(again, matcher.run([(i, j, *guide[(i, j)], True) for i, j in again])):
                matched[ij] = res
    evidence = []  # (i, j, H_i_from_j, weight) fitted to features alone: the telemetry check's input
    for (i, j) in cand:
        pm, _, free = matched[(i, j)]
        if free is not None:
            evidence.append((i, j, free[0], free[1]))
        if pm is not None:
            evidence.append((i, j, pm.H_i_from_j, len(pm.uv_i)))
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
        pl = place_features(frames, pairs, priors, tie, n_pairs, n_inl, config, gen, _why_alone)
        georef = bool(tie) and any(p.placed for p in pl)
        return Registration(method, _sized(frames, pl), tuple(pairs), georef, 0.0, failures, chk)
    pl = place_hybrid(frames, pairs, priors, stated, gsd, sigma, n_pairs, n_inl, config, gen, _why_alone)
    return Registration(method, _sized(frames, pl), tuple(pairs), True, 0.0, failures, chk)


__all__ = ["DETECTORS", "HYBRID_MODELS", "METHODS", "PairMatch", "Placement", "Registration", "RegistrationConfig",
           "detect_features", "match_pair", "prior_ground_from_image", "refine_placements", "register_frames",
           "shift_m"]
