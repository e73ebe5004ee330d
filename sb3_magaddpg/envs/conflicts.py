"""Conflict areas and commitment: the decision of the HVs' yielding rule for one pair of vehicles.

The **conflict area** of vehicle A with vehicle B is the stretch of A's route ahead on which A's footprint
would overlap B's footprint somewhere on B's route ahead (B's current position included). A's *entry
distance* is how far A's centre is from the start of that stretch: 0 when A is already inside it, ``inf``
when the two routes do not meet within the sampled paths. Footprints are the vehicle's rectangle grown by
``FOOTPRINT_MARGIN`` on every side.

A vehicle is **committed** to the conflict area when it is inside it, or when it can no longer stop before
it: its entry distance is shorter than the distance it covers during its response time plus its braking
distance at its braking limit (``v tau + v^2 / (2 b_max)``).

**Who yields** (:func:`yielding_side`), whatever the lane priorities:

1. when one is inside the area and the other inside too or committed (it will be inside, it cannot stop
   before), their *room* decides: how far each can drive before touching the other where that one would
   stand if it braked now (rectangles grown by ``ROOM_MARGIN``). A vehicle whose way is free drives on and
   clears the area, and the other yields, instead of stopping in the area where it would stand in the free
   one's way; if both ways are free the slower one yields; if neither is and both are inside, the one with
   less room yields;
2. otherwise a vehicle inside never yields to one outside (it has to clear the area), and a committed vehicle
   has the right of way over one that can still stop;
3. when both are committed, the one arriving later (entry distance over speed) yields;
4. when both can still stop, the priority rule stays: the lower route priority yields, at equal priority the
   one arriving later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sb3_magaddpg.envs.geometry import rectangles_overlap
from sb3_magaddpg.envs.routes import RoutePath

VEHICLE_LENGTH, VEHICLE_WIDTH = 5.0, 2.0  # [m] highway-env's Vehicle.LENGTH, Vehicle.WIDTH
FOOTPRINT_MARGIN = 0.5  # [m] added on every side of a vehicle's rectangle in the conflict-area test
ROOM_MARGIN = 0.25  # [m] the same in rule 1's room: the route's 1 m sampling and the steering's lag in the turns


def conflict_entries(a: RoutePath, b: RoutePath, margin: float = FOOTPRINT_MARGIN) -> tuple[float, float]:
    """Distances [m] along ``a`` and along ``b`` to their conflict area (0: inside now, ``inf``: the paths do not meet).

    ``a``'s entry is its first sample at which a footprint (vehicle rectangle grown by ``margin``) overlaps the
    footprint at any sample of ``b``; ``b``'s the same the other way round.
    """
    c = np.ascontiguousarray  # (one compiled signature)
    first_a, first_b = _first_overlaps(c(a.points, dtype=float), c(a.headings, dtype=float), c(b.points, dtype=float),
                                       c(b.headings, dtype=float), VEHICLE_LENGTH + 2 * margin,
                                       VEHICLE_WIDTH + 2 * margin)
    if first_a < 0:
        return math.inf, math.inf
    return float(a.distances[first_a]), float(b.distances[first_b])


def conflict_entries_of_pairs(paths: list[RoutePath], pairs: list[tuple[int, int]],
                              margin: float = FOOTPRINT_MARGIN) -> np.ndarray:
    """(M, 2) :func:`conflict_entries` of the pairs ``(paths[a], paths[b])`` of ``pairs``, all in one compiled call.

    :param paths: the routes
    :param pairs: M pairs ``(a, b)`` of indices into ``paths``
    :param margin: grown on every side of the footprints [m]
    """
    entries = np.full((len(pairs), 2), math.inf)
    if not pairs:
        return entries
    sizes = np.array([path.distances.size for path in paths], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    points = np.concatenate([np.asarray(path.points, dtype=float).reshape(-1, 2) for path in paths])
    headings = np.concatenate([np.asarray(path.headings, dtype=float) for path in paths])
    distances = np.concatenate([np.asarray(path.distances, dtype=float) for path in paths])
    index = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    firsts = _pairs_first_overlaps(points, headings, starts, index, VEHICLE_LENGTH + 2 * margin,
                                   VEHICLE_WIDTH + 2 * margin)
    meet = firsts[:, 0] >= 0
    entries[meet] = distances[starts[index[meet]] + firsts[meet]]
    return entries


@njit(cache=True)
def _pairs_first_overlaps(points: np.ndarray, headings: np.ndarray, starts: np.ndarray, pairs: np.ndarray,
                          length: float, width: float) -> np.ndarray:
    """:func:`_first_overlaps` of each pair of paths (rows ``starts[k]`` to ``starts[k + 1]`` of ``points`` and
    ``headings`` are path ``k``): (M, 2)."""
    out = np.empty((pairs.shape[0], 2), dtype=np.int64)
    for m in range(pairs.shape[0]):
        a, b = pairs[m, 0], pairs[m, 1]
        out[m, 0], out[m, 1] = _first_overlaps(points[starts[a] : starts[a + 1]], headings[starts[a] : starts[a + 1]],
                                               points[starts[b] : starts[b + 1]], headings[starts[b] : starts[b + 1]],
                                               length, width)
    return out


@njit(cache=True)
def _first_overlaps(a_xy: np.ndarray, a_heading: np.ndarray, b_xy: np.ndarray, b_heading: np.ndarray,
                    length: float, width: float) -> tuple[int, int]:
    """The first sample of ``a`` whose footprint overlaps one of ``b``'s, and the same of ``b`` (-1, -1: none).

    Samples whose centres are farther apart than the footprints' diagonal cannot overlap. The scans along a path
    jump over the samples that are surely that far (:func:`_far_samples`): the same samples are tested as one by
    one.
    """
    reach2 = length * length + width * width  # centres farther apart than the diagonal cannot overlap
    reach = math.sqrt(reach2)
    if a_xy.shape[0] == 0 or b_xy.shape[0] == 0:
        return -1, -1
    for axis in range(2):  # the paths' bounding boxes are apart
        if a_xy[:, axis].min() > b_xy[:, axis].max() + reach or b_xy[:, axis].min() > a_xy[:, axis].max() + reach:
            return -1, -1
    step_a, step_b = _longest_step(a_xy), _longest_step(b_xy)

    first_a = -1
    for i in range(a_xy.shape[0]):
        j = 0
        while j < b_xy.shape[0]:
            dx, dy = a_xy[i, 0] - b_xy[j, 0], a_xy[i, 1] - b_xy[j, 1]
            d2 = dx * dx + dy * dy
            if d2 <= reach2 and rectangles_overlap(a_xy[i, 0], a_xy[i, 1], a_heading[i], b_xy[j, 0], b_xy[j, 1],
                                                   b_heading[j], length, width):
                first_a = i
                break
            j += 1 + _far_samples(d2, reach, step_b, b_xy.shape[0])
        if first_a >= 0:
            break
    if first_a < 0:
        return -1, -1
    for j in range(b_xy.shape[0]):  # no sample of a before first_a overlaps any of b
        i = first_a
        while i < a_xy.shape[0]:
            dx, dy = a_xy[i, 0] - b_xy[j, 0], a_xy[i, 1] - b_xy[j, 1]
            d2 = dx * dx + dy * dy
            if d2 <= reach2 and rectangles_overlap(a_xy[i, 0], a_xy[i, 1], a_heading[i], b_xy[j, 0], b_xy[j, 1],
                                                   b_heading[j], length, width):
                return first_a, j
            i += 1 + _far_samples(d2, reach, step_a, a_xy.shape[0])
    return first_a, -1  # not reached: (first_a, some j) overlaps


@njit(cache=True)
def _longest_step(xy: np.ndarray) -> float:
    """The longest distance between two consecutive samples of a path (0 for fewer than two)."""
    step = 0.0
    for i in range(xy.shape[0] - 1):
        dx, dy = xy[i + 1, 0] - xy[i, 0], xy[i + 1, 1] - xy[i, 1]
        step = max(step, math.sqrt(dx * dx + dy * dy))
    return step


@njit(cache=True)
def _far_samples(d2: float, reach: float, step: float, samples: int) -> int:
    """How many of the next samples of a path are surely farther than ``reach`` from a point.

    ``d2`` is the point's squared distance from the current sample, ``step`` the longest distance between two
    consecutive samples: the ``k``-th next sample is at least ``sqrt(d2) - k step`` away. 1 um is kept aside for
    the rounding of these distances (1e-11 m at most), so those samples fail the test ``d2 <= reach^2`` too.
    """
    excess = math.sqrt(d2) - reach - 1e-6
    if not (excess > 0.0 and step > 0.0):  # (and NaN: none)
        return 0
    return int(min(excess / step, float(samples)))


def stopping_distance(speed: float, braking: float, response_time: float = 0.0) -> float:
    """Distance [m] covered before standstill: ``v tau`` during the response time, then ``v^2 / (2 b)``."""
    speed = max(speed, 0.0)
    return speed * response_time + speed * speed / (2.0 * braking)


@dataclass(frozen=True)
class ConflictSide:
    """One vehicle of a conflicting pair as the yielding rule sees it.

    :param entry: distance [m] along its route to the conflict area (0 inside, ``inf`` none)
    :param speed: its speed [m/s]
    :param braking: its braking limit [m/s^2]
    :param response_time: how long [s] it takes to start braking
    :param priority: the lane priority of its route through the box
    :param room: how far [m] it can drive before touching the other vehicle where that one would stand if it
        braked now (``inf``: it can drive on; rule 1, filled in by the road only where rule 1 applies)
    """

    entry: float
    speed: float
    braking: float
    response_time: float
    priority: int
    room: float = math.inf

    @property
    def inside(self) -> bool:
        """Already inside the conflict area."""
        return self.entry <= 0.0

    @property
    def committed(self) -> bool:
        """Inside the conflict area, or unable to stop before it at its braking limit."""
        return self.inside or self.entry < self.stop

    @property
    def stop(self) -> float:
        """How far [m] it drives if it starts braking now (response time, then its braking limit)."""
        return stopping_distance(self.speed, self.braking, self.response_time)

    @property
    def arrival(self) -> float:
        """Time [s] to the conflict area at the current speed."""
        return self.entry / max(self.speed, 1e-3)


def room_decides(a: ConflictSide, b: ConflictSide) -> bool:
    """Whether rule 1 applies: one is inside the area and the other inside too or committed (inside is committed)."""
    return (a.inside and b.committed) or (b.inside and a.committed)


def yielding_side(a: ConflictSide, b: ConflictSide) -> int | None:
    """Who yields in a pair: 0 for ``a``, 1 for ``b``, ``None`` when their routes do not meet (see the module doc)."""
    if math.isinf(a.entry) or math.isinf(b.entry):
        return None
    if room_decides(a, b):
        free_a, free_b = math.isinf(a.room), math.isinf(b.room)
        if free_a != free_b:  # the one whose way is free drives on
            return 1 if free_a else 0
        if free_a:  # both free: the one standing (or slower) waits, the other is on its way out
            return 0 if a.speed < b.speed else 1
        if a.inside and b.inside:  # neither can get out: the one with less room
            return 0 if a.room < b.room else 1
    if a.inside != b.inside:
        return 1 if a.inside else 0
    if a.committed != b.committed:
        return 1 if a.committed else 0
    if not a.committed and a.priority != b.priority:
        return 0 if a.priority < b.priority else 1
    if a.arrival != b.arrival:
        return 0 if a.arrival > b.arrival else 1
    return 0 if a.entry > b.entry else 1
