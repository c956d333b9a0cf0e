"""Per-frame placements of the three methods, from accepted pairs and telemetry priors.

``pose``: the telemetry alone. ``features``: the main connected group, composed along the
strongest pairs, refined (:mod:`heteronav.mapping.homography_refine`) and tied to the ground by one
similarity. ``hybrid``: each group refined as camera poses (:mod:`heteronav.mapping.pose_refine`)
or as homographies, tied to its priors, and gated per frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from heteronav.geometry.homography import apply_homography
from heteronav.geometry.similarity import similarity_matrix
from heteronav.mapping.frames import Frame
from heteronav.mapping.graph import components, spanning_order
from heteronav.mapping.homography_refine import refine_placements
from heteronav.mapping.pair_match import PairMatch
from heteronav.mapping.pose_refine import refine_poses
from heteronav.mapping.priors import control_points, prior_ground_from_image, shift_m
from heteronav.mapping.register_config import RegistrationConfig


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


def spanning_init(n: int, root: int, pairs: list[PairMatch], G_root: np.ndarray) -> dict[int, np.ndarray]:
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


def similarity_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(3, 3) similarity minimising |S src - dst|^2 (Umeyama, no reflection) for (N, 2) points."""
    return similarity_matrix(src, dst)


def register_pose(frames: list[Frame], config: RegistrationConfig) -> list[Placement]:
    out = []
    for f in frames:
        G = prior_ground_from_image(f, config.ground_z_m)
        if G is None:
            reason = "no telemetry" if f.world_from_camera is None else "telemetry pose does not see the ground plane"
            out.append(Placement(f.name, False, None, "none", reason))
        else:
            out.append(Placement(f.name, True, G, "telemetry", prior_shift_m=0.0))
    return out


def frame_groups(n: int, pairs: list[PairMatch]) -> list[list[int]]:
    """Connected groups of frames in the pair graph (singletons included), largest first."""
    return components(n, [(p.i, p.j) for p in pairs])


def place_group(frames, group: list[int], pairs, priors, n_inl, config, gen,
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
    G = spanning_init(len(frames), root, sub, np.eye(3))
    if config.refine and len(G) > 1:
        G = refine_placements(frames, G, sub, {root}, {k: config.feature_sigma_px for k in G}, rng=gen)
    georef = [k for k in G if k in tie]
    if not georef or root not in priors:
        return G, False
    base = priors[root]
    return tied_to_priors(frames, {k: base @ Gk for k, Gk in G.items()}, georef, tie), True


def tied_to_priors(frames, G: dict[int, np.ndarray], georef: list[int], priors) -> dict[int, np.ndarray]:
    """``S @ G[k]`` for every k, with the similarity ``S`` fitted from the placements of the frames
    ``georef`` to their priors at the image corners and centres."""
    src = np.concatenate([apply_homography(G[k], control_points(frames[k])) for k in georef])
    dst = np.concatenate([apply_homography(priors[k], control_points(frames[k])) for k in georef])
    S = similarity_fit(src, dst)
    out = {}
    for k, Gk in G.items():
        Gk = S @ Gk
        out[k] = Gk / Gk[2, 2]
    return out


def place_features(frames, pairs, priors, tie, n_pairs, n_inl, config, gen, why_alone) -> list[Placement]:
    if not pairs:
        return [Placement(f.name, False, None, "none", f"not matched: {why_alone(k)}") for k, f in enumerate(frames)]
    main = frame_groups(len(frames), pairs)[0]
    G, _ = place_group(frames, main, pairs, priors, n_inl, config, gen, tie)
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


def place_hybrid(frames, pairs, priors, stated, gsd, sigma, n_pairs, n_inl, config, gen,
                  why_alone) -> list[Placement]:
    """Each connected group refined (poses, or free homographies), tied to its priors, gated per frame."""
    G: dict[int, np.ndarray] = {}
    src: dict[int, str] = {}
    reason: dict[int, str] = {}
    for group in frame_groups(len(frames), pairs):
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
            Gg = tied_to_priors(frames, Gg, group, priors)
        else:
            Gg, _ = place_group(frames, group, pairs, priors, n_inl, config, gen)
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


__all__ = ["Placement", "frame_groups", "place_features", "place_group", "place_hybrid", "register_pose",
           "similarity_fit", "spanning_init", "tied_to_priors"]
