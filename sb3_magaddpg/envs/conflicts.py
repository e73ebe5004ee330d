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

1. a vehicle inside the area never yields to one outside it (it has to clear the area); when both are
   inside, the one with less room yields: the one that would touch the other sooner if that one stood still
   (a vehicle with its way free drives on and clears the area);
2. otherwise a committed vehicle has the right of way over one that can still stop;
3. when both are committed, the one arriving later (entry distance over speed) yields;
4. when both can still stop, the priority rule stays: the lower route priority yields, at equal priority the
   one arriving later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sb3_magaddpg.envs.geometry import rotated_rectangles_overlap
from sb3_magaddpg.envs.routes import RoutePath

VEHICLE_LENGTH, VEHICLE_WIDTH = 5.0, 2.0  # [m] highway-env's Vehicle.LENGTH, Vehicle.WIDTH
FOOTPRINT_MARGIN = 0.5  # [m] added on every side of a vehicle's rectangle in the conflict-area test


def conflict_entries(a: RoutePath, b: RoutePath, margin: float = FOOTPRINT_MARGIN) -> tuple[float, float]:
    """Distances [m] along ``a`` and along ``b`` to their conflict area (0: inside now, ``inf``: the paths do not meet).

    ``a``'s entry is its first sample at which a footprint (vehicle rectangle grown by ``margin``) overlaps the
    footprint at any sample of ``b``; ``b``'s the same the other way round (one overlap test serves both).
    """
    length, width = VEHICLE_LENGTH + 2 * margin, VEHICLE_WIDTH + 2 * margin
    reach = math.hypot(length, width)  # centres farther apart than the diagonal cannot overlap
    low_a, high_a, low_b, high_b = a.points.min(0), a.points.max(0), b.points.min(0), b.points.max(0)
    if np.any(low_a > high_b + reach) or np.any(low_b > high_a + reach):  # the paths' boxes are apart
        return math.inf, math.inf
    delta = a.points[:, None, :] - b.points[None, :, :]
    close_a, close_b = np.nonzero(delta[..., 0] ** 2 + delta[..., 1] ** 2 <= reach ** 2)
    if close_a.size == 0:
        return math.inf, math.inf
    hit = rotated_rectangles_overlap(a.points[close_a], a.headings[close_a], b.points[close_b],
                                     b.headings[close_b], length, width)
    if not hit.any():
        return math.inf, math.inf
    return float(a.distances[close_a[hit].min()]), float(b.distances[close_b[hit].min()])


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
    :param room: how far [m] it can drive before touching the other vehicle where that one stands now (``inf``:
        it can drive on; the tie rule when both are inside)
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
        return self.inside or self.entry < stopping_distance(self.speed, self.braking, self.response_time)

    @property
    def arrival(self) -> float:
        """Time [s] to the conflict area at the current speed."""
        return self.entry / max(self.speed, 1e-3)


def yielding_side(a: ConflictSide, b: ConflictSide) -> int | None:
    """Who yields in a pair: 0 for ``a``, 1 for ``b``, ``None`` when their routes do not meet (see the module doc)."""
    if math.isinf(a.entry) or math.isinf(b.entry):
        return None
    if a.inside and b.inside:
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
