"""Rolling local costmap around the UGV, fed by its depth sensor and layered on the UAV's map.

Layers, all on a square window of the drive grid (cell-aligned with it) centred on the robot:

* **static**: the UAV terrain map's obstacles (hazard or unknown), cut out of the global map;
* **obstacle**: a hit counter per cell. Each valid depth return whose height above the UAV
  map's ground exceeds ``obstacle_height_m`` **marks** its cell (+``mark``, saturating at
  ``max_hits``); every cell its ray crosses up to 1.5 cells short of the return is **cleared**
  (-1, down to 0). A cell is occupied at ``occupied_hits`` or more: a robot that sees an obstacle
  face only while it is in the field of view must not forget it when a grazing ray passes, so one
  return marks and it takes ``max_hits`` clear rays to forget a saturated cell. A mover that
  walked away is cleared by the rays that now pass through its cells. Invalid returns (NaN: out of
  range, no surface) neither mark nor clear.
* **seen**: cells some ray has crossed or ended in (gaps of a cell between one frame's rays
  closed), or that the robot's own footprint covered
  (:meth:`LocalCostmap.mark_seen`); the rest of the window is *unknown*: a box there may be one the
  depth camera never saw (outside its 58-deg field of view, inside its minimum range, or behind
  the robot). ``unknown_distance_m`` is the distance from each cell centre to the nearest unknown
  cell; the drive keeps its footprint out of unknown cells (:mod:`heteronav.vehicles.dynamic_drive`);
* **inflation**: ``distance_m``, the Euclidean distance from each cell centre to the nearest
  static or occupied cell [m]; the robot's centre is safe where it exceeds the robot's radius,
  and ``inflated`` blocks the cells within ``robot_radius_m + margin_m``.

When the robot moves the window is re-centred on it (whole cells); counts of cells that leave the
window are dropped (the global planner keeps what it was told, see
:mod:`heteronav.vehicles.dynamic_drive`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import ndimage

from heteronav.checks import positive
from heteronav.errors import InputError
from heteronav.geometry.grid import GridSpec


@njit(cache=True, nogil=True)
def _mark_clear(hits, seen, r0, c0, x0, y0, res, ground, ox, oy, pts, valid, h_obs, max_hits, mark):
    """Update ``hits`` (a window whose cell (0, 0) is global cell (r0, c0)) with depth points, and
    set ``seen`` on every cell a ray crossed or ended in."""
    wr, wc = hits.shape
    gr, gc = ground.shape
    for i in range(pts.shape[0]):
        if not valid[i]:
            continue
        px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
        c = int(math.floor((px - x0) / res + 0.5))
        r = int(math.floor((y0 - py) / res + 0.5))
        obstacle = False
        if 0 <= r < gr and 0 <= c < gc:
            g = ground[r, c]
            obstacle = not (g == g) or pz - g > h_obs  # unknown ground: treat as an obstacle
        # Clear along the ray in the ground plane, half a cell at a time, up to the end cell.
        dx, dy = px - ox, py - oy
        length = math.sqrt(dx * dx + dy * dy)
        # Clear only up to 1.5 cells short of the return: a ray grazing an obstacle's edge, or
        # landing on the ground at its foot, does not wipe the obstacle's own cells.
        reach = max(length - 1.5 * res, 0.0)
        n = int(reach / (0.5 * res)) + 1
        last_r, last_c = -1, -1
        for k in range(n):
            t = (k / n) * (reach / length) if length > 0 else 0.0
            qc = int(math.floor((ox + t * dx - x0) / res + 0.5)) - c0
            qr = int(math.floor((y0 - (oy + t * dy)) / res + 0.5)) - r0
            if qr == r - r0 and qc == c - c0:
                break
            if (qr != last_r or qc != last_c) and 0 <= qr < wr and 0 <= qc < wc:
                if hits[qr, qc] > 0:
                    hits[qr, qc] -= 1
                seen[qr, qc] = True
            last_r, last_c = qr, qc
        er, ec = r - r0, c - c0
        if 0 <= er < wr and 0 <= ec < wc:
            seen[er, ec] = True
            if obstacle:
                hits[er, ec] = min(hits[er, ec] + mark, max_hits)


class LocalCostmap:
    """A rolling window over the drive grid (see the module docstring).

    Parameters
    ----------
    grid : GridSpec
        The drive grid.
    ground_m : (H, W) float array_like
        The UAV map's elevation [m] (NaN unknown): the reference for a return's height.
    static_blocked : (H, W) bool array_like
        The UAV map's obstacles (hazard | unknown), not inflated.
    size_m : float
        Window side [m]; rounded up to an odd number of cells.
    robot_radius_m : float
        The UGV's circumscribed radius [m].
    obstacle_height_m : float
        A return this far above the mapped ground is an obstacle [m].
    margin_m : float
        Extra inflation beyond the robot's radius in :attr:`inflated` [m].
    occupied_hits, max_hits, mark : int
        Hit count at which a cell is occupied, its saturation, and what one return adds.
    """

    def __init__(self, grid: GridSpec, ground_m, static_blocked, size_m: float, robot_radius_m: float,
                 obstacle_height_m: float, margin_m: float = 0.0, occupied_hits: int = 1, max_hits: int = 6,
                 mark: int = 3) -> None:
        self.grid = grid
        self.ground = np.ascontiguousarray(np.asarray(ground_m, np.float64))
        self.static_blocked = np.asarray(static_blocked, bool)
        for name, arr in (("ground_m", self.ground), ("static_blocked", self.static_blocked)):
            if arr.shape != grid.shape:
                raise InputError(f"{name}: expected shape {grid.shape} (the grid's), got {arr.shape}")
        n = int(math.ceil(positive("size_m", size_m) / grid.resolution_m))
        self.n = n + (1 - n % 2)
        self.robot_radius_m = positive("robot_radius_m", robot_radius_m)
        self.obstacle_height_m = positive("obstacle_height_m", obstacle_height_m)
        self.margin_m = float(margin_m)
        self.occupied_hits = int(occupied_hits)
        self.max_hits = int(max_hits)
        self.mark = int(mark)
        self.hits = np.zeros((self.n, self.n), np.int16)
        self.seen = np.zeros((self.n, self.n), np.bool_)
        #: Time each occupied cell was first marked [s] (inf where free): a tracked mover's disc
        #: resets only cells marked in the last ``mover_reset_age_s``.
        self.first_t = np.full((self.n, self.n), np.inf)
        self.mover_reset_age_s = 1.0
        self.r0 = 0
        self.c0 = 0
        self._placed = False
        self._dist = None
        self._udist = None

    # ------------------------------------------------------------------ window
    def recentre(self, xy_m) -> None:
        """Move the window so that its centre cell holds ``xy_m`` (counts kept where it overlaps)."""
        rc = self.grid.world_to_index(np.asarray(xy_m, float).reshape(1, 2))[0]
        r0, c0 = int(rc[0]) - self.n // 2, int(rc[1]) - self.n // 2
        if self._placed and (r0, c0) == (self.r0, self.c0):
            return
        new = np.zeros_like(self.hits)
        new_seen = np.zeros_like(self.seen)
        new_t = np.full(self.first_t.shape, np.inf)
        if self._placed:
            dr, dc = r0 - self.r0, c0 - self.c0
            n = self.n
            if abs(dr) < n and abs(dc) < n:
                dst = (slice(max(0, -dr), n - max(0, dr)), slice(max(0, -dc), n - max(0, dc)))
                src = (slice(max(0, dr), n - max(0, -dr)), slice(max(0, dc), n - max(0, -dc)))
                new[dst] = self.hits[src]
                new_seen[dst] = self.seen[src]
                new_t[dst] = self.first_t[src]
        self.hits, self.first_t, self.r0, self.c0, self._placed = new, new_t, r0, c0, True
        self.seen = new_seen
        self._dist = None
        self._udist = None

    def window(self) -> tuple[slice, slice, slice, slice]:
        """(rows, cols) slices of the global grid inside the window, and the matching window slices."""
        g0r, g0c = max(self.r0, 0), max(self.c0, 0)
        g1r, g1c = min(self.r0 + self.n, self.grid.rows), min(self.c0 + self.n, self.grid.cols)
        return (slice(g0r, g1r), slice(g0c, g1c), slice(g0r - self.r0, g1r - self.r0),
                slice(g0c - self.c0, g1c - self.c0))

    # ------------------------------------------------------------------ layers
    def update(self, points_m: np.ndarray, valid: np.ndarray, origin_xy, exclude_xy=None, exclude_radius_m=None,
               t_s: float = 0.0) -> None:
        """Mark and clear with one frame's points ((N, 3) world [m], (N,) valid) seen from ``origin_xy``.

        ``exclude_xy`` (K, 2) and ``exclude_radius_m`` (K,): discs [m] of tracked movers. Returns
        inside them are dropped, and their cells that were first marked less than
        ``mover_reset_age_s`` before ``t_s`` [s] are reset (the mover's own returns from before
        it was tracked or from outside its predicted disc), so the obstacle layer holds what is
        static and the movers are handled by their predictions. Older cells are kept: a mover
        that walks over a box the robot saw (movers ignore the terrain) must not make the robot
        forget the box (it did: a vehicle's disc wiped a box the UGV then drove into).
        """
        if not self._placed:
            self.recentre(origin_xy)
        pts = np.ascontiguousarray(points_m, np.float64)
        valid = np.asarray(valid, bool)
        if exclude_xy is not None and len(exclude_xy):
            ex = np.asarray(exclude_xy, float).reshape(-1, 2)
            er = np.asarray(exclude_radius_m, float).reshape(-1)
            d = np.hypot(pts[:, None, 0] - ex[None, :, 0], pts[:, None, 1] - ex[None, :, 1])
            valid = valid & ~np.any(d <= er[None], axis=1)
            res, (x0, y0) = self.grid.resolution_m, self.grid.origin_xy
            cx = x0 + (np.arange(self.n) + self.c0) * res
            cy = y0 - (np.arange(self.n) + self.r0) * res
            for (mx, my), mr in zip(ex, er):
                rows = np.abs(cy - my) <= mr
                cols = np.abs(cx - mx) <= mr
                if rows.any() and cols.any():
                    sub = np.hypot(cx[cols][None, :] - mx, cy[rows][:, None] - my) <= mr
                    ix = np.ix_(rows, cols)
                    block = self.hits[ix]
                    young = sub & (t_s - self.first_t[ix] < self.mover_reset_age_s)
                    block[young] = 0
                    self.hits[ix] = block
        frame_seen = np.zeros_like(self.seen)
        _mark_clear(self.hits, frame_seen, self.r0, self.c0, self.grid.origin_xy[0], self.grid.origin_xy[1],
                    self.grid.resolution_m, self.ground, float(origin_xy[0]), float(origin_xy[1]), pts,
                    np.ascontiguousarray(valid, np.bool_), self.obstacle_height_m, self.max_hits, self.mark)
        # The frame's rays fan out (32 columns over 58 deg: ~1 cell apart at 0.6 m in the lab) and
        # each stops 1.5 cells short of its return, so single cells between them go unseen; a
        # box (at least several cells wide) cannot hide in such a gap: close them.
        self.seen |= ndimage.binary_closing(frame_seen, structure=np.ones((3, 3), bool), border_value=0)
        self.seen |= frame_seen
        occ = self.hits > 0
        self.first_t[occ & ~np.isfinite(self.first_t)] = t_s
        self.first_t[~occ] = np.inf
        self._dist = None
        self._udist = None

    def mark_seen(self, xy_m) -> None:
        """Mark the cells holding world points ``xy_m`` (..., 2) [m] as seen (e.g. the cells the
        robot's footprint covers: nothing static stands where the robot is)."""
        r, c, inside = self._cells(xy_m)
        if inside.any():
            self.seen[r[inside], c[inside]] = True
            self._udist = None

    @property
    def unknown_distance_m(self) -> np.ndarray:
        """(n, n) float: distance from each cell centre to the nearest cell no ray has seen and the
        robot has not covered (inf if there is none; off-window counts as unknown) [m]."""
        if self._udist is None:
            pad = np.zeros((self.n + 2, self.n + 2), bool)
            pad[1:-1, 1:-1] = self.seen
            self._udist = (ndimage.distance_transform_edt(pad) * self.grid.resolution_m)[1:-1, 1:-1]
        return self._udist

    def unknown_clearance_at(self, xy_m: np.ndarray) -> np.ndarray:
        """(...,) distance [m] from world points (..., 2) to the nearest unknown cell (0 off the window)."""
        r, c, inside = self._cells(xy_m)
        out = np.zeros(np.shape(xy_m)[:-1])
        out[inside] = self.unknown_distance_m[r[inside], c[inside]]
        return out

    def _cells(self, xy_m):
        xy = np.asarray(xy_m, float)
        res, (x0, y0) = self.grid.resolution_m, self.grid.origin_xy
        c = np.floor((xy[..., 0] - x0) / res + 0.5).astype(np.int64) - self.c0
        r = np.floor((y0 - xy[..., 1]) / res + 0.5).astype(np.int64) - self.r0
        return r, c, (r >= 0) & (r < self.n) & (c >= 0) & (c < self.n)

    @property
    def occupied(self) -> np.ndarray:
        """(n, n) bool: cells the depth sensor holds occupied."""
        return self.hits >= self.occupied_hits

    def static_window(self) -> np.ndarray:
        """(n, n) bool: the UAV map's obstacles in the window (off-map cells count as obstacles)."""
        out = np.ones((self.n, self.n), bool)
        gr, gc, wr, wc = self.window()
        out[wr, wc] = self.static_blocked[gr, gc]
        return out

    @property
    def distance_m(self) -> np.ndarray:
        """(n, n) float: distance from each cell centre to the nearest static or occupied cell [m]."""
        if self._dist is None:
            blocked = self.static_window() | self.occupied
            if blocked.any():
                self._dist = ndimage.distance_transform_edt(~blocked) * self.grid.resolution_m
            else:
                self._dist = np.full(blocked.shape, np.inf)
        return self._dist

    @property
    def inflated(self) -> np.ndarray:
        """(n, n) bool: cells within ``robot_radius_m + margin_m`` of an obstacle."""
        return self.distance_m <= self.robot_radius_m + self.margin_m

    def occupied_inflated(self) -> np.ndarray:
        """(n, n) bool: cells within ``robot_radius_m + margin_m`` of an *occupied* (sensed) cell."""
        occ = self.occupied
        if not occ.any():
            return np.zeros_like(occ)
        d = ndimage.distance_transform_edt(~occ) * self.grid.resolution_m
        return d <= self.robot_radius_m + self.margin_m

    def clearance_at(self, xy_m: np.ndarray) -> np.ndarray:
        """(...,) distance [m] from world points (..., 2) to the nearest obstacle (0 off the window)."""
        xy = np.asarray(xy_m, float)
        res, (x0, y0) = self.grid.resolution_m, self.grid.origin_xy
        c = np.floor((xy[..., 0] - x0) / res + 0.5).astype(np.int64) - self.c0
        r = np.floor((y0 - xy[..., 1]) / res + 0.5).astype(np.int64) - self.r0
        inside = (r >= 0) & (r < self.n) & (c >= 0) & (c < self.n)
        d = self.distance_m
        out = np.zeros(xy.shape[:-1])
        out[inside] = d[r[inside], c[inside]]
        return out
