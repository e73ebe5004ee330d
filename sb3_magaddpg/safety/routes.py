"""Conflict tables over pairs of routes: the two-circle conflict test as a lookup on 1-D route positions.

Every vehicle drives a known route (a fixed sequence of lanes, ``traffic.route_lanes``) along its
centre line, so whether two vehicles conflict is a function of their two arc lengths along their
routes only. :class:`RouteTables` registers each route by its geometry (the lanes' closed-form
parameters, so routes are shared by every env and reset with the same layout) and precomputes, lazily
per pair of routes, a grid over ``(s_a, s_b)`` sampled every ``resolution`` metres of the test whether
a footprint circle of a vehicle at ``s_a`` on route a and one of a vehicle at ``s_b`` on route b are
closer than ``r_a + r_b + margin`` (the test of :mod:`~sb3_magaddpg.safety.conflict`, circles at
``s +- L/4`` on the route). A lookup rounds both arc lengths to the nearest cell, which moves the pair's
distance by at most ``resolution`` (it is 1-Lipschitz in each arc length), so the grid holds
``CONFLICT`` where the cell centres are closer than the conflict distance less ``resolution``, and in
the band within ``resolution`` of it ``NEAR_IN`` / ``NEAR_OUT`` (the cell centres inside / outside the
conflict distance). The band's samples are decided by the exact test (``exact=True``, the default) or
by the cell centres (``exact=False``: the test on both positions rounded to the 0.5 m cells, the
inspector's ``boundary="cells"``). Grids are built in blocks (only block pairs whose bounding circles
are close are computed) and stored cropped to their non-zero cells, all in one flat array, so a step's
lookups of all pairs, candidates and samples are one fancy index.

The same machinery keeps, per pair of routes, the stand-in prior's distance to the first conflict
zone (:meth:`RouteTables.zone_distance`, see ``game_prior.conflict_zone_distance``).

Arc lengths are measured from the start of the route (the route's first lane's origin); past the
route's last lane it is extended along that lane, before its first lane backwards along it; cells
outside ``[S_MIN, route length + EXTRA]`` never conflict (not reached in the env: vehicles leave the
road 20 m before their route's end and the prediction looks at most 40 m ahead).
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from sb3_magaddpg.safety.conflict import DEFAULT_LENGTH, DEFAULT_MARGIN, DEFAULT_WIDTH

_UIDS = itertools.count()
S_MIN = -25.0  # [m] first cell of every route (HVs may reverse a little past their first lane's start)
EXTRA = 60.0  # [m] cells past the route's end (the prediction look-ahead plus slack)
BLOCK = 64  # cells per block of the block-wise grid construction
ZONE_SCALAR_LIMIT = 5  # up to this many vehicles, zone_distance looks up on Python ints (numpy's per-call overhead)
POSITIONS_SCALAR_LIMIT = 24  # up to this many points, positions interpolates on Python floats (the same reason)
EXACT_SCALAR_LIMIT = 4  # up to this many boundary samples, trajectory_conflicts tests them on Python floats
# conflict grid values: no conflict, conflict, and the band within one cell of the conflict distance with the
# cell centres outside / inside it (odd = a conflict of the cell centres: ``value & 1``)
NONE, CONFLICT, NEAR_OUT, NEAR_IN = 0, 1, 2, 3
LaneRow = tuple[float, ...]  # (kind, x0 | cx, y0 | cy, ux | radius, uy | direction, start_phase, length)
_STRAIGHT, _CIRCULAR = 0.0, 1.0


def route_xy(rows: Sequence[LaneRow], s: np.ndarray) -> np.ndarray:
    """Positions (..., 2) at arc lengths ``s`` from the start of the route of lanes ``rows``.

    Lane k is used for ``ends[k-1] < s <= ends[k]``; the first lane also for ``s < 0``, the last past
    the route's end (both extended by their own formula: a straight lane linearly).
    """
    s = np.asarray(s, dtype=float)
    out = np.empty((*s.shape, 2))
    ends = np.cumsum([row[6] for row in rows])
    lane = np.minimum(np.searchsorted(ends, s, side="left"), len(rows) - 1)
    before = np.concatenate([[0.0], ends[:-1]])
    for k, row in enumerate(rows):
        mask = lane == k
        local = s[mask] - before[k]
        if row[0] == _CIRCULAR:
            phi = row[4] * local / row[3] + row[5]
            out[mask] = np.stack([row[1] + row[3] * np.cos(phi), row[2] + row[3] * np.sin(phi)], axis=-1)
        else:
            out[mask] = np.stack([row[1] + local * row[3], row[2] + local * row[4]], axis=-1)
    return out


class _FlatStore:
    """2-D arrays stored cropped, end to end in one flat array, read with one fancy index for many grids.

    The flat array is a buffer grown by doubling (adding a grid copies only that grid); past the stored
    grids it holds the fill value, never read. A grid whose non-zero cells lie along the diagonal
    (two routes sharing a lane: a long band) can be stored sheared, row ``i`` holding cells
    ``(i, i + d)`` for the band's offsets ``d`` (``add(..., diagonal=True)``), a fraction of its box.
    """

    def __init__(self, fill: float | bool, dtype: type) -> None:
        self.fill, self.dtype = fill, dtype
        self.flat = np.full(1024, fill, dtype=dtype)  # index 0: the fill value
        self._rows: list[tuple[int, int, int, int, int]] = [(0, 0, 0, 0, 0)]  # base, lo_a, lo_b, rows, cols
        # per grid, for lookup: base, the full-grid cell of the border's first row, the first column's cell
        # (or diagonal offset), the bordered grid's last row and column, its row stride, sheared (0 / 1);
        # id 0: everything on index 0, the fill value
        self._layout: list[tuple[int, int, int, int, int, int, int]] = [(0, 0, 0, 0, 0, 1, 0)]
        self._diagonals: list[tuple[int, int]] = [(1, 0)]  # per grid: the range of ib - ia over its non-fill cells
        self._size = 1
        self._refresh()

    @property
    def meta(self) -> np.ndarray:
        """(grids, 5) int: base offset, first cell on a, first cell on b, rows, cols of each stored grid's box."""
        if self._dirty:
            self._refresh()
        return self._meta

    def add(self, grid: np.ndarray, lo_a: int, lo_b: int, diagonal: bool = False) -> int:
        """Store ``grid`` (cells ``lo_a..``, ``lo_b..`` of the full grid); return its id.

        It is stored with a border of one cell of the fill value on every side (so a lookup clamps a cell
        outside the grid onto the border instead of testing it); with ``diagonal``, sheared if that is
        smaller (the grid's non-fill cells, on rows ``lo_a..``, are then kept by their diagonal offset).
        """
        grid = np.asarray(grid)
        rows, cols = grid.shape
        stored, first, shear = grid, lo_b, 0
        ia, ib = np.nonzero(grid != self.fill)
        offset = ib - ia  # (lo_b + ib) - (lo_a + ia), less lo_b - lo_a
        if ia.size:
            self._diagonals.append((lo_b - lo_a + int(offset.min()), lo_b - lo_a + int(offset.max())))
        else:
            self._diagonals.append((1, 0))  # (an empty range)
        if diagonal and ia.size:
            width = int(offset.max() - offset.min()) + 1
            if width * rows < rows * cols:
                stored = np.full((rows, width), self.fill, dtype=self.dtype)
                stored[ia, offset - offset.min()] = grid[ia, ib]
                first, shear = lo_b - lo_a + int(offset.min()), 1
        padded = np.full((stored.shape[0] + 2, stored.shape[1] + 2), self.fill, dtype=self.dtype)
        padded[1:-1, 1:-1] = stored
        values = padded.ravel()
        end = self._size + values.size
        if end > self.flat.size:
            grown = np.full(max(end, 2 * self.flat.size), self.fill, dtype=self.dtype)
            grown[: self._size] = self.flat[: self._size]
            self.flat = grown
        self.flat[self._size : end] = values
        self._rows.append((self._size, lo_a, lo_b, rows, cols))
        self._layout.append((self._size, lo_a - 1, first - 1, stored.shape[0] + 1, stored.shape[1] + 1,
                             stored.shape[1] + 2, shear))
        self._size = end
        self._dirty = True
        return len(self._rows) - 1

    @property
    def rows(self) -> list[tuple[int, int, int, int, int]]:
        """Per stored grid (id 0 = the fill): base offset, first cell on a, first cell on b, rows, cols (ints).

        For a grid not sheared, the base is the flat index of its border cell before its first cell: cell
        ``(la, lb)`` of the box (``0 <= la < rows``, ``0 <= lb < cols``) is at ``base + (la + 1) * (cols + 2)
        + lb + 1``.
        """
        return self._rows

    @property
    def diagonals(self) -> list[tuple[int, int]]:
        """Per stored grid: the smallest and largest diagonal offset ``ib - ia`` (full-grid cells) of its non-fill
        cells (id 0, or no such cell: an empty range)."""
        return self._diagonals

    @property
    def size(self) -> int:
        """Cells stored (bytes for int8), borders included."""
        return self._size

    def _refresh(self) -> None:
        self._meta = np.array(self._rows, dtype=np.int64)
        self._lookup_meta = np.array(self._layout, dtype=np.int64)
        self._dirty = False

    def lookup(self, ids: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
        """Values at cells ``(ia, ib)`` of grids ``ids`` (broadcast together); id 0 and outside = fill."""
        if self._dirty:
            self._refresh()
        meta = self._lookup_meta[ids]
        # a cell outside the grid is clamped onto its border (the fill value); a sheared grid's column is the
        # cell's diagonal offset ib - ia
        la = np.minimum(np.maximum(ia - meta[..., 1], 0), meta[..., 3])
        lb = np.minimum(np.maximum(ib - meta[..., 6] * ia - meta[..., 2], 0), meta[..., 4])
        return self.flat[meta[..., 0] + la * meta[..., 5] + lb]


def _crop(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """Bounding box ``(a0, a1, b0, b1)`` of the True cells, None if there are none."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _close_cells(points_a: np.ndarray, points_b: np.ndarray, threshold: float) -> np.ndarray:
    """(Ga, Gb) min distance between the points of cell i of a (points_a (Ga, k, 2)) and of cell j of b.

    Computed block-wise, only for block pairs whose bounding circles come within ``threshold``
    (elsewhere ``inf``; so the result is exact wherever it is below ``threshold``).
    """
    ga, gb = points_a.shape[0], points_b.shape[0]
    out = np.full((ga, gb), np.inf)

    def blocks(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n_blocks = -(-points.shape[0] // BLOCK)
        padded = np.concatenate([points, np.repeat(points[-1:], n_blocks * BLOCK - points.shape[0], axis=0)])
        padded = padded.reshape(n_blocks, BLOCK, -1, 2)
        centre = padded.reshape(n_blocks, -1, 2).mean(axis=1)
        radius = np.linalg.norm(padded - centre[:, None, None], axis=-1).max(axis=(1, 2))
        return padded, centre, radius

    pa, ca, ra = blocks(points_a)
    pb, cb, rb = blocks(points_b)
    near_a, near_b = np.nonzero(np.linalg.norm(ca[:, None] - cb[None], axis=-1) < ra[:, None] + rb[None] + threshold)
    for lo in range(0, near_a.size, 16):  # a few block pairs at a time (bounded memory)
        ka, kb = near_a[lo : lo + 16], near_b[lo : lo + 16]
        diff = pa[ka][:, :, None, :, None, :] - pb[kb][:, None, :, None, :, :]  # (P, B, B, k, k, 2)
        close = np.sqrt(np.einsum("...i,...i->...", diff, diff).min(axis=(-1, -2)))
        for block_a, block_b, values in zip(ka.tolist(), kb.tolist(), close, strict=True):
            a0, b0 = block_a * BLOCK, block_b * BLOCK
            rows, cols = min(BLOCK, ga - a0), min(BLOCK, gb - b0)
            out[a0 : a0 + rows, b0 : b0 + cols] = values[:rows, :cols]
    return out


def _timed_build(build: Callable[[RouteTables, int, int], None]) -> Callable[[RouteTables, int, int], None]:
    """A table build that adds its wall time to the registry's ``build_seconds``."""

    @functools.wraps(build)
    def timed(self: RouteTables, ra: int, rb: int) -> None:
        start = time.perf_counter()
        try:
            build(self, ra, rb)
        finally:
            self.build_seconds += time.perf_counter() - start

    return timed


class RouteTables:
    """Routes by geometry and, lazily per pair of routes, their conflict grid and prior zone table.

    :param length: vehicle length [m] (all vehicles; the env's are 5 x 2 m)
    :param width: vehicle width [m]
    :param margin: the conflict margin [m] (``InspectorConfig.margin``)
    :param resolution: cell size of the grids [m]
    :param zone_radius: the stand-in prior's conflict radius [m] (``time_to_conflict_prior``)
    :param zone_window: the stand-in prior's path length on both sides [m]
    :param zone_step: the stand-in prior's sampling step along both paths [m] (a multiple of ``resolution``)
    """

    def __init__(self, length: float = DEFAULT_LENGTH, width: float = DEFAULT_WIDTH, margin: float = DEFAULT_MARGIN,
                 resolution: float = 0.5, zone_radius: float = 3.0, zone_window: float = 40.0,
                 zone_step: float = 2.0) -> None:
        self.length, self.width, self.margin, self.resolution = length, width, margin, resolution
        self.threshold = 2.0 * math.hypot(length / 4.0, width / 2.0) + margin
        self.zone_radius, self.zone_window, self.zone_step = zone_radius, zone_window, zone_step
        self._ids: dict[tuple[LaneRow, ...], int] = {}
        self.rows: list[tuple[LaneRow, ...]] = []
        self.cells: list[int] = []
        self._centres: list[np.ndarray] = []
        self._points = np.zeros((0, 2))  # every route's cell centres end to end
        self._steps = np.zeros((0, 2))  # from each centre to the next
        self._base = np.zeros(0, dtype=np.int64)
        self._last = np.zeros(0, dtype=np.int64)  # per route: its last cell but one (cells - 2)
        self._segments = np.zeros((0, 4))  # per cell centre: the centre and the step to the next, (x, y, dx, dy)
        self._segment_list: list[list[float]] = []  # (the same, and _base, _last, as Python lists)
        self._base_list: list[int] = []
        self._last_list: list[int] = []
        self._quarter = np.array([length / 4.0, -length / 4.0])  # the footprint circles' offsets
        self._circles: list[np.ndarray] = []
        # per cell: both footprint circles' centres and the steps to the next cell's, (cells, 2, 2, 2)
        self._circle_table = np.zeros((0, 2, 2, 2))
        self.band = resolution + 1e-6  # |change of the distance| when both arc lengths move by <= resolution / 2
        self.conflicts = _FlatStore(0, np.int8)
        self.zones = _FlatStore(np.inf, np.float32)
        self._conflict_slot = np.full((0, 0), -1, dtype=np.int64)  # -1 = not built, else store id (0 = empty)
        self._slot_lists: list[list[int]] = []  # the same as Python lists (slot_lists)
        self._zone_slot = np.full((0, 0), -1, dtype=np.int64)
        self._zone_known: dict[tuple[int, int], int] = {}  # built zone slots by route pair
        self.build_seconds = 0.0  # wall time spent building grids and zone tables so far
        self.uid = next(_UIDS)  # identifies this registry in caches kept elsewhere (unlike id(), never reused)

    # -- routes -------------------------------------------------------------------------------------
    def route_id(self, rows: tuple[LaneRow, ...]) -> int:
        """The id of the route made of lanes ``rows`` (registered on first sight)."""
        rid = self._ids.get(rows)
        if rid is None:
            rid = self._ids[rows] = len(self.rows)
            self.rows.append(rows)
            total = sum(row[6] for row in rows)
            n = math.ceil((total + EXTRA - S_MIN) / self.resolution) + 1
            s = S_MIN + self.resolution * np.arange(n)
            quarter = self.length / 4.0
            self.cells.append(n)
            self._centres.append(route_xy(rows, s)[:, None, :])
            self._base = np.append(self._base, self._points.shape[0])
            self._last = np.append(self._last, n - 2)
            self._points = np.concatenate([self._points, self._centres[-1][:, 0]])
            self._steps = np.diff(self._points, axis=0, append=self._points[-1:])  # point k + 1 - point k
            self._segments = np.concatenate([self._points, self._steps], axis=1)
            self._segment_list, self._base_list, self._last_list = (
                self._segments.tolist(), self._base.tolist(), self._last.tolist())
            circles = route_xy(rows, s[:, None] + np.array([quarter, -quarter]))  # (cells, 2, 2)
            self._circles.append(circles)
            steps = np.concatenate([circles[1:] - circles[:-1], np.zeros((1, 2, 2))])
            self._circle_table = np.concatenate([self._circle_table, np.stack([circles, steps], axis=2)])
            size = len(self.rows)
            for name in ("_conflict_slot", "_zone_slot"):
                old = getattr(self, name)
                grown = np.full((size, size), -1, dtype=np.int64)
                grown[: old.shape[0], : old.shape[1]] = old
                setattr(self, name, grown)
            for line in self._slot_lists:
                line.append(-1)
            self._slot_lists.append([-1] * size)
        return rid

    def cell(self, s: np.ndarray) -> np.ndarray:
        """Cell index of arc lengths ``s`` (nearest cell; clamping is left to the grids' bounds)."""
        return np.rint((np.asarray(s, dtype=float) - S_MIN) / self.resolution).astype(np.int64)

    def cell_list(self, s: list[float]) -> list[int]:
        """:meth:`cell` on Python floats (``round`` rounds half to even, as ``np.rint``), for a few arc lengths."""
        resolution = self.resolution
        return [round((x - S_MIN) / resolution) for x in s]

    def positions(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Positions (N, ..., 2) at arc lengths ``s`` (N, ...) along routes ``route`` (N,), linear between cells."""
        route = np.asarray(route, dtype=np.int64)
        s = np.asarray(s, dtype=float)
        if 0 < s.size <= POSITIONS_SCALAR_LIMIT and route.shape == s.shape[:1]:
            try:
                return self._positions_floats(route, s)
            except (ValueError, OverflowError):  # a non-finite arc length: numpy's result
                pass
        shape = (-1,) + (1,) * (s.ndim - 1)
        u = (s - S_MIN) / self.resolution
        # the segment floor(u), clamped to [0, last]: truncation equals floor for u >= 0, both clamp to 0 below
        k = np.minimum(np.maximum(u.astype(np.int64), 0), self._last[route].reshape(shape))
        segment = self._segments[self._base[route].reshape(shape) + k]  # (..., 4): start point, step
        return segment[..., :2] + (u - k)[..., None] * segment[..., 2:]

    def _positions_floats(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """:meth:`positions` on Python floats, for a few points: the same operations, point by point."""
        segments, base, last, resolution = self._segment_list, self._base_list, self._last_list, self.resolution
        out = []
        for rid, line in zip(route.tolist(), s.reshape(s.shape[0], -1).tolist(), strict=True):
            first, final = base[rid], last[rid]
            for x in line:
                u = (x - S_MIN) / resolution
                k = int(u)
                if k < 0:
                    k = 0
                if k > final:
                    k = final
                x0, y0, dx, dy = segments[first + k]
                t = u - k
                out.append((x0 + t * dx, y0 + t * dy))
        return np.array(out, dtype=float).reshape(*s.shape, 2)

    # -- conflict grids -----------------------------------------------------------------------------
    def conflict_slots(self, route_a: np.ndarray, route_b: np.ndarray) -> np.ndarray:
        """Store ids of the conflict grids of route pairs (broadcast), built where missing (0 = never conflict)."""
        slots = self._conflict_slot[route_a, route_b]
        if (slots < 0).any():
            a, b = np.broadcast_arrays(route_a, route_b)
            for ra, rb in set(zip(a[slots < 0].tolist(), b[slots < 0].tolist(), strict=True)):
                self._build_conflict(ra, rb)
            slots = self._conflict_slot[route_a, route_b]
        return slots

    def slot_lists(self, route_a: list[int], route_b: list[int]) -> list[list[int]]:
        """:meth:`conflict_slots` of the pairs ``(route_a[i], route_b[j])`` as nested Python lists (a few routes)."""
        table = self._slot_lists
        out = []
        for ra in route_a:
            row = table[ra]
            line = [row[rb] for rb in route_b]
            if -1 in line:
                for rb in set(rb for rb, slot in zip(route_b, line, strict=True) if slot < 0):
                    self._build_conflict(ra, rb)
                line = [row[rb] for rb in route_b]
            out.append(line)
        return out

    @_timed_build
    def _build_conflict(self, ra: int, rb: int) -> None:
        d = _close_cells(self._circles[ra], self._circles[rb], self.threshold + self.band)
        grid = np.where(d < self.threshold - self.band, CONFLICT, np.where(
            d < self.threshold + self.band, np.where(d < self.threshold, NEAR_IN, NEAR_OUT), NONE))
        grid = grid.astype(np.int8)
        box = _crop(grid > 0)
        cropped = None if box is None else grid[box[0] : box[1], box[2] : box[3]]
        slot = 0 if box is None else self.conflicts.add(cropped, box[0], box[2], diagonal=True)
        self._conflict_slot[ra, rb] = slot
        if box is None:
            self._conflict_slot[rb, ra] = 0
        elif self._conflict_slot[rb, ra] < 0:
            self._conflict_slot[rb, ra] = self.conflicts.add(cropped.T, box[2], box[0], diagonal=True)
        self._slot_lists[ra][rb] = int(self._conflict_slot[ra, rb])
        self._slot_lists[rb][ra] = int(self._conflict_slot[rb, ra])

    def in_conflict(self, slots: np.ndarray, route_a: np.ndarray, s_a: np.ndarray, route_b: np.ndarray,
                    s_b: np.ndarray, exact: bool = True) -> np.ndarray:
        """Conflict flags of vehicles at ``s_a`` on ``route_a`` and at ``s_b`` on ``route_b`` (all broadcast).

        ``slots = conflict_slots(route_a, route_b)``. Cells within ``resolution`` of the conflict
        distance are decided by the exact two-circle test on positions interpolated between cells, or with
        ``exact=False`` by the cell centres.
        """
        value = self.conflicts.lookup(slots, self.cell(s_a), self.cell(s_b))
        if not exact:
            return np.array((value & 1) != 0)
        flags = np.array(value == CONFLICT)
        check = np.asarray(value >= NEAR_OUT)
        if check.any():
            shape = value.shape
            pick = [np.broadcast_to(x, shape)[check] for x in (route_a, s_a, route_b, s_b)]
            flags[check] = self._exact(*pick)
        return flags

    def trajectory_conflicts(self, route: np.ndarray, s: np.ndarray, cells: np.ndarray, slots: np.ndarray,
                             rows_a: np.ndarray, rows_b: np.ndarray, exact: bool = True) -> np.ndarray:
        """Conflict flags (Q, K) of trajectory ``rows_a[q]`` against ``rows_b[q]``, sample by sample.

        The trajectories are rows of ``s`` (R, K) (arc lengths at the K time samples) on routes
        ``route`` (R,), ``cells = cell(s)``; ``slots`` (Q,) the pairs' grids (``conflict_slots``).
        Equal to ``in_conflict(slots[q], route[a], s[a], route[b], s[b], exact)`` row by row, for many
        pairs in one lookup.
        """
        value = self.conflicts.lookup(slots[:, None], cells[rows_a], cells[rows_b])
        if not exact:  # the band decided by the cell centres
            return (value & 1).view(bool)
        flags = value == CONFLICT
        check = value >= NEAR_OUT
        checks = np.count_nonzero(check)
        if checks:
            q, k = check.nonzero()
            qa, qb = rows_a[q], rows_b[q]
            if checks <= EXACT_SCALAR_LIMIT:
                flags[q, k] = self._exact_floats(route[qa].tolist() + route[qb].tolist(),
                                                 s[qa, k].tolist() + s[qb, k].tolist())
            else:
                ab, kk = np.concatenate([qa, qb]), np.concatenate([k, k])
                flags[q, k] = self._exact_pairs(route[ab], s[ab, kk])
        return flags

    def _exact(self, route_a: np.ndarray, s_a: np.ndarray, route_b: np.ndarray, s_b: np.ndarray) -> np.ndarray:
        """The two-circle test (m,) on positions interpolated between cells, for m pairs of vehicles."""
        return self._exact_pairs(np.concatenate([route_a, route_b]), np.concatenate([s_a, s_b]))

    def _exact_pairs(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """:meth:`_exact` of the m pairs ``(k, m + k)`` of vehicles on routes ``route`` (2m,) at ``s`` (2m,).

        Each footprint circle's centre is interpolated linearly between its centres at the two cells around
        ``s`` (the centres the grids are built from), extended past a route's ends.
        """
        m = s.shape[0] // 2
        u = (s - S_MIN) / self.resolution
        k = np.minimum(np.maximum(u.astype(np.int64), 0), self._last[route])  # = floor(u) clamped, see positions
        table = self._circle_table[self._base[route] + k]  # (2m, 2 circles, (centre, step), 2)
        centres = table[:, :, 0] + (u - k)[:, None, None] * table[:, :, 1]  # (2m, 2, 2)
        diff = centres[:m, :, None] - centres[m:, None]
        return np.einsum("mijk,mijk->mij", diff, diff).min(axis=(1, 2)) < self.threshold**2

    def _exact_floats(self, route: list[int], s: list[float]) -> list[bool]:
        """:meth:`_exact_pairs` on Python floats (the same operations, the same values), for a few pairs."""
        resolution, base, last = self.resolution, self._base_list, self._last_list
        index, offsets = [], []
        for rid, x in zip(route, s, strict=True):
            u = (x - S_MIN) / resolution
            k = int(u)  # = floor(u) clamped to [0, last], as _exact_pairs
            if k < 0:
                k = 0
            elif k > last[rid]:
                k = last[rid]
            index.append(base[rid] + k)
            offsets.append(u - k)
        centres = []
        for ((a, da), (b, db)), f in zip(self._circle_table[index].tolist(), offsets, strict=True):
            centres.append((a[0] + f * da[0], a[1] + f * da[1], b[0] + f * db[0], b[1] + f * db[1]))
        m, limit = len(s) // 2, self.threshold**2
        out = []
        for p, q in zip(centres[:m], centres[m:], strict=True):
            close = False
            for px, py in ((p[0], p[1]), (p[2], p[3])):
                for qx, qy in ((q[0], q[1]), (q[2], q[3])):
                    dx, dy = px - qx, py - qy
                    if dx * dx + dy * dy < limit:
                        close = True
            out.append(close)
        return out

    # -- the stand-in prior's conflict zones --------------------------------------------------------
    def zone_distance(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(N, N) distance along route i from ``s_i`` to its first conflict zone with route j's path ahead.

        As ``game_prior.conflict_zone_distance`` on the paths ``[s, s + zone_window]`` sampled every
        ``zone_step``: the first sample of i's path within ``zone_radius`` of a sample of j's path
        (samples on the cells nearest ``s``); ``inf`` if none and on the diagonal.
        """
        route = np.asarray(route, dtype=np.int64)
        n = route.shape[0]
        if n <= ZONE_SCALAR_LIMIT:
            return np.array(self.zone_distance_lists(route.tolist(), np.asarray(s, dtype=float).tolist()),
                            dtype=float).reshape(n, n)
        slots = self._zone_slot[route[:, None], route[None, :]]
        if (slots < 0).any():
            for ra, rb in {(int(route[i]), int(route[j])) for i, j in zip(*np.nonzero(slots < 0), strict=True)}:
                self._build_zone(ra, rb)
            slots = self._zone_slot[route[:, None], route[None, :]]
        cells = self.cell(s)
        d = self.zones.lookup(slots, cells[:, None], cells[None, :]).astype(float)
        diagonal = np.arange(d.shape[0])
        d[diagonal, diagonal] = np.inf
        return d

    def zone_distance_lists(self, route: list[int], s: list[float]) -> list[list[float]]:
        """:meth:`zone_distance` on Python lists (the same values), for the few CAVs of a step."""
        known = self._zone_known
        cells = self.cell_list(s)
        rows, item = self.zones.rows, self.zones.flat.item
        out = []
        for i, (ra, a) in enumerate(zip(route, cells, strict=True)):
            line = []
            for j, (rb, b) in enumerate(zip(route, cells, strict=True)):
                if i == j:
                    line.append(math.inf)
                    continue
                slot = known.get((ra, rb))
                if slot is None:
                    if self._zone_slot[ra, rb] < 0:
                        self._build_zone(ra, rb)
                        rows, item = self.zones.rows, self.zones.flat.item  # the store may have grown
                    slot = known[ra, rb] = int(self._zone_slot[ra, rb])
                base, lo_a, lo_b, n_rows, n_cols = rows[slot]
                la, lb = a - lo_a, b - lo_b
                line.append(item(base + (la + 1) * (n_cols + 2) + lb + 1) if 0 <= la < n_rows and 0 <= lb < n_cols
                            else math.inf)
            out.append(line)
        return out

    @_timed_build
    def _build_zone(self, ra: int, rb: int) -> None:
        near = _close_cells(self._centres[ra], self._centres[rb], self.zone_radius) < self.zone_radius
        box = _crop(near)
        if box is None:
            self._zone_slot[ra, rb] = 0
            return
        q = max(round(self.zone_step / self.resolution), 1)  # cells between two path samples
        m = round(self.zone_window / self.zone_step) + 1  # samples per path
        w = q * (m - 1)
        a0, a1, b0, b1 = max(box[0] - w, 0), box[1], max(box[2] - w, 0), box[3]
        near = near[a0:a1, b0:b1]
        rows, cols = near.shape
        # hit[u, jb]: cell u of route a within the radius of one of b's samples jb, jb + q, ..., jb + w
        tb = -(-cols // q)
        padded = np.zeros((rows, tb * q), dtype=np.int64)
        padded[:, :cols] = near
        counts = np.concatenate([np.zeros((rows, 1, q), dtype=np.int64),
                                 np.cumsum(padded.reshape(rows, tb, q), axis=1)], axis=1)  # (rows, tb + 1, q)
        t = np.arange(tb)
        hit = (counts[:, np.minimum(t + m, tb)] > counts[:, t]).reshape(rows, tb * q)[:, :cols]
        # first sample ia + q k (k < m) of a's path that hits, per residue class of ia modulo q
        ta = -(-rows // q)
        big = np.iinfo(np.int64).max // 2
        index = np.full((ta * q, cols), big, dtype=np.int64)
        index[:rows] = np.where(hit, np.arange(rows)[:, None] // q, big)
        index = index.reshape(ta, q, cols)
        after = np.minimum.accumulate(index[::-1], axis=0)[::-1].reshape(ta * q, cols)[:rows]
        k = after - np.arange(rows)[:, None] // q
        first = np.where(k < m, k * q * self.resolution, np.inf)
        self._zone_slot[ra, rb] = self.zones.add(first.astype(np.float32), a0, b0)


_TABLES: dict[tuple[float, ...], RouteTables] = {}


def route_tables(length: float = DEFAULT_LENGTH, width: float = DEFAULT_WIDTH, margin: float = DEFAULT_MARGIN,
                 resolution: float = 0.5, zone_radius: float = 3.0, zone_window: float = 40.0,
                 zone_step: float = 2.0) -> RouteTables:
    """The process-wide :class:`RouteTables` for these settings (grids are shared by every env)."""
    key = (float(length), float(width), float(margin), float(resolution), float(zone_radius), float(zone_window),
           float(zone_step))
    if key not in _TABLES:
        _TABLES[key] = RouteTables(*key)
    return _TABLES[key]
