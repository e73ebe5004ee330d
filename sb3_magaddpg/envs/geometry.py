"""highway-env's lane geometry and collision tests on plain floats, and one rectangle-overlap test on arrays.

highway-env's lanes convert numpy 2-vectors one point at a time; these functions compute the same numbers
as the lanes' own methods (``local_coordinates``, ``heading_at``, ``position``, ``distance_with_heading``)
on floats, with each lane's geometry cached on it. ``frame_xy`` (a lane's coordinates of a point), the lane
choice ``closest_lane`` and ``rectangles_overlap`` (the footprint test) are compiled: Python calls them through
``local_xy``, ``closest_lane`` and ``rotated_rectangles_overlap`` (many pairs at once), the compiled searches
(``leaders.py``, the conflict areas of ``conflicts.py``, the steering of ``vehicles.py``) directly.
``JunctionNetwork`` is a road network whose ``get_closest_lane_index`` is ``closest_lane`` over all its lanes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork
from numba import njit

STRAIGHT, CIRCULAR, OTHER = 0, 1, 2  # the kinds of lane_frame


def lane_frame(lane: AbstractLane) -> tuple:
    """The lane's geometry as plain floats, cached on the lane (lanes are immutable once built)."""
    frame = lane.__dict__.get("_scalar_frame")
    if frame is None:
        if isinstance(lane, StraightLane):
            frame = (STRAIGHT, float(lane.start[0]), float(lane.start[1]), float(lane.direction[0]),
                     float(lane.direction[1]), float(lane.heading), float(lane.length))
        elif isinstance(lane, CircularLane):
            frame = (CIRCULAR, float(lane.center[0]), float(lane.center[1]), float(lane.radius),
                     float(lane.direction), float(lane.start_phase), float(lane.length))
        else:
            frame = (OTHER,)
        lane._scalar_frame = frame
    return frame


@dataclass(frozen=True)
class LaneTable:
    """Every lane of a road network as arrays, for the compiled searches over many lanes and vehicles.

    Row ``k`` is ``lanes[k]``: its kind (straight or circular), its :func:`lane_frame` floats after the kind
    (the arguments of :func:`frame_xy`), its half width plus the ``on_lane`` margin, its length.
    """

    lanes: tuple[AbstractLane, ...]
    rows: dict[int, int]  # Python id of a lane -> its row
    kinds: np.ndarray  # (L,) STRAIGHT or CIRCULAR
    frames: np.ndarray  # (L, 5)
    half_widths: np.ndarray  # (L,)
    lengths: np.ndarray  # (L,)


def lane_table(network: RoadNetwork, margin: float = 1.0) -> LaneTable:
    """The network's lanes as a :class:`LaneTable`, cached on the network (networks are not changed once built).

    :param margin: lateral margin [m] of the ``on_lane`` test (highway-env's neighbour search: 1 m)
    """
    key = ("_lane_table", margin)
    table = network.__dict__.get(key)
    if table is None:
        lanes = tuple(lane for ends in network.graph.values() for parallel in ends.values() for lane in parallel)
        frames = [lane_frame(lane) for lane in lanes]
        if any(frame[0] not in (STRAIGHT, CIRCULAR) for frame in frames):
            raise ValueError(f"lane tables need straight or circular lanes, got {[type(x).__name__ for x in lanes]}")
        table = LaneTable(lanes=lanes, rows={id(lane): k for k, lane in enumerate(lanes)},
                          kinds=np.array([frame[0] for frame in frames], dtype=np.int64),
                          frames=np.array([frame[1:6] for frame in frames], dtype=float),
                          half_widths=np.array([lane.width / 2 + margin for lane in lanes], dtype=float),
                          lengths=np.array([lane.length for lane in lanes], dtype=float))
        network.__dict__[key] = table
    return table


@njit(cache=True)
def frame_xy(kind: int, a: float, b: float, c: float, d: float, e: float, x: float, y: float,
             ) -> tuple[float, float]:
    """The lane coordinates (s, r) of the point (x, y) on a straight or circular lane given by its frame floats.

    The one implementation of highway-env's ``local_coordinates`` here: :func:`local_xy` calls it from Python,
    the compiled searches over many vehicles from their loops. Straight: ``a, b`` the start, ``c, d`` the
    direction; circular: ``a, b`` the centre, ``c`` the radius, ``d`` the direction (+-1), ``e`` the start phase.
    """
    dx, dy = x - a, y - b
    if kind == STRAIGHT:
        return dx * c + dy * d, dx * -d + dy * c
    phi = e + (((math.atan2(dy, dx) - e) + math.pi) % (2 * math.pi) - math.pi)  # e + wrap_to_pi(phi - e)
    return d * (phi - e) * c, d * (c - math.sqrt(dx * dx + dy * dy))


@njit(cache=True)
def wrap_to_pi(angle: float) -> float:
    """``highway_env.utils.wrap_to_pi`` on a float."""
    return ((angle + math.pi) % (2 * math.pi)) - math.pi


def local_xy(lane: AbstractLane, x: float, y: float) -> tuple[float, float]:
    """``lane.local_coordinates((x, y))`` as two floats."""
    f = getattr(lane, "_scalar_frame", None) or lane_frame(lane)
    if f[0] == OTHER:
        s, r = lane.local_coordinates(np.array([x, y]))
        return float(s), float(r)
    return frame_xy(f[0], f[1], f[2], f[3], f[4], f[5], x, y)


def frame_array(lane: AbstractLane) -> np.ndarray:
    """The lane's :func:`lane_frame` as a float array (7,), the argument of the compiled lane functions; cached.

    :raises ValueError: the lane is neither straight nor circular
    """
    array = lane.__dict__.get("_frame_array")
    if array is None:
        frame = lane_frame(lane)
        if frame[0] == OTHER:
            raise ValueError(f"compiled lane functions need straight or circular lanes, got {type(lane).__name__}")
        array = lane._frame_array = np.array(frame, dtype=float)
    return array


@njit(cache=True)
def frame_heading(frame: np.ndarray, s: float) -> float:
    """``lane.heading_at(s)`` of the straight or circular lane with the :func:`frame_array` ``frame``."""
    if frame[0] == STRAIGHT:
        return frame[5]
    return frame[4] * s / frame[3] + frame[5] + math.pi / 2 * frame[4]


@njit(cache=True)
def _max(a: float, b: float) -> float:
    """Python's ``max(a, b)`` (``b`` only when it is greater) in compiled code."""
    return b if b > a else a


@njit(cache=True)
def closest_lane(frames: np.ndarray, x: float, y: float, heading: float) -> tuple[int, float]:
    """The lane among ``frames`` (C, 7) (:func:`frame_array` rows) closest to the pose, and the pose's s on it.

    highway-env's ``get_closest_lane_index`` criterion, ``lane.distance_with_heading((x, y), heading)`` (heading
    weight 1): ``|r|`` plus how far s lies outside ``[0, length]`` plus the heading error; the first of equal
    distances wins. s is the lane's ``local_coordinates((x, y))[0]``, the same float as :func:`local_xy`'s.
    ``(-1, 0.0)`` when no distance is below ``inf``.
    """
    best, best_distance, best_s = -1, math.inf, 0.0
    for k in range(frames.shape[0]):
        f = frames[k]
        s, r = frame_xy(int(f[0]), f[1], f[2], f[3], f[4], f[5], x, y)
        distance = abs(r) + _max(s - f[6], 0.0) + _max(-s, 0.0) + abs(wrap_to_pi(heading - frame_heading(f, s)))
        if distance < best_distance:
            best, best_distance, best_s = k, distance, s
    return best, best_s


class JunctionNetwork(RoadNetwork):
    """A road network on the lanes of another, whose closest-lane search over all its lanes is compiled.

    highway-env's ``get_closest_lane_index`` (every vehicle created on a road asks for it) computes
    ``distance_with_heading`` lane by lane in numpy, about 7 us a lane: 0.1 to 0.3 ms for each vehicle placed on
    the junction. Here :func:`closest_lane` (the same criterion) runs over every lane's :func:`frame_array` row in
    one call, in the network's lane order, the first of equal distances winning as with highway-env's ``argmin``.
    Without a heading it is highway-env's own search (``distance``, which has no compiled form here).

    :param network: the network whose graph (and every other attribute) this one shares; its lanes must be straight
        or circular and, as for :func:`lane_table`, not change afterwards
    """

    def __init__(self, network: RoadNetwork) -> None:
        super().__init__()
        vars(self).update(vars(network))  # the same graph and lanes, shared rather than copied

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        if heading is None:
            return super().get_closest_lane_index(position, heading)
        indexes, frames = self._lane_frames()
        k, _ = closest_lane(frames, float(position[0]), float(position[1]), float(heading))
        return indexes[max(k, 0)]  # none below inf (a NaN pose): the first lane, as argmin's

    def _lane_frames(self) -> tuple[list[LaneIndex], np.ndarray]:
        """Every lane's index and :func:`frame_array` row (L, 7), in the order of highway-env's search; cached."""
        cached = self.__dict__.get("_lane_frames_cache")
        if cached is None:
            lanes = [((_from, _to, _id), lane) for _from, to_dict in self.graph.items()
                     for _to, parallel in to_dict.items() for _id, lane in enumerate(parallel)]
            cached = self._lane_frames_cache = ([index for index, _ in lanes],
                                                np.array([frame_array(lane) for _, lane in lanes]).reshape(-1, 7))
        return cached


def rectangle_corners(x: float, y: float, heading: float, length: float, width: float) -> list[tuple[float, float]]:
    """The corners of ``RoadObject.polygon()`` (same order, without the closing repeat) as floats."""
    return [(px, py) for px, py in corners(x, y, heading, length, width).tolist()]


@njit(cache=True)
def corners(x: float, y: float, heading: float, length: float, width: float) -> np.ndarray:
    """:func:`rectangle_corners` as a (4, 2) array, compiled."""
    c, s = math.cos(heading), math.sin(heading)
    half_l, half_w = length / 2, width / 2
    out = np.empty((4, 2))
    for k, (lx, ly) in enumerate(((-half_l, -half_w), (-half_l, half_w), (half_l, half_w), (half_l, -half_w))):
        out[k, 0], out[k, 1] = c * lx - s * ly + x, s * lx + c * ly + y
    return out


def polygons_intersecting(a: list[tuple[float, float]], b: list[tuple[float, float]],
                          displacement_a: tuple[float, float], displacement_b: tuple[float, float],
                          ) -> tuple[bool, bool, np.ndarray | None]:
    """``highway_env.utils.are_polygons_intersecting`` (separating axes, with displacement) on float corners.

    :return: whether they intersect now, whether they will within the displacements, and the translation that
        separates them (``None`` unless they will intersect)
    """
    intersecting, will_intersect, tx, ty = separating_axes(
        np.array(a, dtype=float).reshape(4, 2), np.array(b, dtype=float).reshape(4, 2),
        float(displacement_a[0]) - float(displacement_b[0]), float(displacement_a[1]) - float(displacement_b[1]))
    return intersecting, will_intersect, np.array([tx, ty]) if will_intersect else None


@njit(cache=True)
def separating_axes(a: np.ndarray, b: np.ndarray, dvx: float, dvy: float) -> tuple[bool, bool, float, float]:
    """:func:`polygons_intersecting` on (4, 2) corners and the relative displacement (``a``'s minus ``b``'s), compiled.

    highway-env's loop: the edges' normals of ``a`` then ``b``; the intervals of both projections (``a``'s grown
    by the displacement); an axis that separates them now or after the displacement clears the flag; a polygon's
    remaining edges are skipped once both flags are clear; the translation is along the axis of the smallest
    overlap, pointing from ``b`` to ``a``.
    """
    intersecting = will_intersect = True
    min_distance = math.inf
    axis_x = axis_y = 0.0
    centre_dx = (a[0, 0] + a[1, 0] + a[2, 0] + a[3, 0]) / 4 - (b[0, 0] + b[1, 0] + b[2, 0] + b[3, 0]) / 4
    centre_dy = (a[0, 1] + a[1, 1] + a[2, 1] + a[3, 1]) / 4 - (b[0, 1] + b[1, 1] + b[2, 1] + b[3, 1]) / 4
    for polygon in (a, b):
        for k in range(4):
            x1, y1, x2, y2 = polygon[k, 0], polygon[k, 1], polygon[(k + 1) % 4, 0], polygon[(k + 1) % 4, 1]
            nx, ny = -y2 + y1, x2 - x1
            norm = math.sqrt(nx * nx + ny * ny)
            nx, ny = nx / norm, ny / norm
            min_a, max_a = _projection(a, nx, ny)
            min_b, max_b = _projection(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity_projection = nx * dvx + ny * dvy
            if velocity_projection < 0:
                min_a += velocity_projection
            else:
                max_a += velocity_projection
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                sign = 1.0 if centre_dx * nx + centre_dy * ny > 0 else -1.0
                axis_x, axis_y = sign * nx, sign * ny
    return intersecting, will_intersect, min_distance * axis_x, min_distance * axis_y


@njit(cache=True)
def _projection(polygon: np.ndarray, nx: float, ny: float) -> tuple[float, float]:
    """The smallest and largest projection of the corners on (nx, ny) (the first of equal ones, as ``min``/``max``)."""
    low = high = polygon[0, 0] * nx + polygon[0, 1] * ny
    for k in range(1, 4):
        value = polygon[k, 0] * nx + polygon[k, 1] * ny
        if value < low:
            low = value
        if value > high:
            high = value
    return low, high


@njit(cache=True)
def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


@njit(cache=True)
def rectangles_overlap(ax: float, ay: float, a_heading: float, bx: float, by: float, b_heading: float,
                       length: float, width: float) -> bool:
    """Separating-axis test of two ``length`` x ``width`` rectangles (touching counts as overlapping).

    highway-env's ``are_polygons_intersecting`` without displacement, written with the four edge directions
    directly: separated when, on one of them, the centre distance exceeds the sum of the two half-extents.
    """
    dx, dy = bx - ax, by - ay
    relative = b_heading - a_heading
    c, s = abs(math.cos(relative)), abs(math.sin(relative))
    half_l, half_w = length / 2, width / 2
    along, across = half_l * c + half_w * s, half_l * s + half_w * c  # other rectangle's half-extents
    for heading in (a_heading, b_heading):
        ux, uy = math.cos(heading), math.sin(heading)
        if abs(dx * ux + dy * uy) > half_l + along or abs(-dx * uy + dy * ux) > half_w + across:
            return False
    return True


@njit(cache=True)
def rotated_rectangles_overlap(centres_a: np.ndarray, headings_a: np.ndarray, centres_b: np.ndarray,
                               headings_b: np.ndarray, length: float, width: float) -> np.ndarray:
    """:func:`rectangles_overlap` of pairs of rectangles: (P, 2) centres and (P,) headings each, (P,) bool."""
    out = np.empty(headings_a.shape[0], dtype=np.bool_)
    for p in range(out.shape[0]):
        out[p] = rectangles_overlap(centres_a[p, 0], centres_a[p, 1], headings_a[p], centres_b[p, 0],
                                    centres_b[p, 1], headings_b[p], length, width)
    return out
