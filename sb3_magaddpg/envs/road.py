"""The cross-shaped unsignalized intersection with 1, 2 or 3 lanes per direction.

The layout generalises highway-env's ``IntersectionEnv._make_road`` (same node names, lane width,
100 m approach and exit lanes, same right-of-way priorities) to several lanes:

- nodes ``o{c}`` (outer end of arm c), ``ir{c}`` (entry into the junction box), ``il{c}`` (exit
  from the box), with c = 0 south, 1 west, 2 north, 3 east;
- approach ``o{c} -> ir{c}`` and exit ``il{c} -> o{c}``: ``lanes`` lanes each, lane 0 next to the
  centre line (the leftmost lane of the driver), lane ``lanes - 1`` at the kerb;
- through the box: straight ``ir{c} -> il{c+2}`` from every lane to the same lane, left turn
  ``ir{c} -> il{c+1}`` from lane 0 only, right turn ``ir{c} -> il{c-1}`` from the kerb lane only.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import AbstractLane, CircularLane, LineType, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork

LANE_WIDTH = AbstractLane.DEFAULT_WIDTH  # 4 m
ACCESS_LENGTH = 100.0  # [m] approach and exit lanes
SPEED_LIMIT = 10.0  # [m/s]
APPROACHES = ("south", "west", "north", "east")


def box_half_size(lanes: int) -> float:
    """Half the side of the junction box: the road half-width plus the kerb radius room (7 m)."""
    return lanes * LANE_WIDTH + 7.0


def _rotation(corner: int) -> np.ndarray:
    angle = np.radians(90 * corner)
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def make_intersection_network(lanes: int) -> RoadNetwork:
    """Build the road network of the junction with ``lanes`` lanes in each direction of every arm."""
    if lanes not in (1, 2, 3):
        raise ValueError(f"lanes must be 1, 2 or 3, got {lanes!r}")
    w = LANE_WIDTH
    outer = box_half_size(lanes)
    offsets = [(k + 0.5) * w for k in range(lanes)]  # lateral offset of lane k from the centre line
    n, c, s = LineType.NONE, LineType.CONTINUOUS, LineType.STRIPED
    net = RoadNetwork()

    def sides(k: int) -> list[int]:
        # lane 0 borders the centre line (continuous), the kerb lane the road edge (continuous)
        return [c if k == 0 else s, c if k == lanes - 1 else n]

    for corner in range(4):
        rot = _rotation(corner)
        horizontal = corner % 2 == 1
        priority = 3 if horizontal else 1
        for k, p in enumerate(offsets):
            start, end = rot @ np.array([p, ACCESS_LENGTH + outer]), rot @ np.array([p, outer])
            net.add_lane(f"o{corner}", f"ir{corner}", StraightLane(start, end, line_types=sides(k),
                                                                   priority=priority, speed_limit=SPEED_LIMIT))
        # Right turn, kerb lane to kerb lane of the arm on the right
        p_kerb = offsets[-1]
        net.add_lane(f"ir{corner}", f"il{(corner - 1) % 4}", CircularLane(
            rot @ np.array([outer, outer]), outer - p_kerb,
            np.radians(90 * corner + 180), np.radians(90 * corner + 270),
            line_types=[n, n], priority=priority, speed_limit=SPEED_LIMIT))
        # Left turn, lane 0 to lane 0 of the arm on the left
        p0 = offsets[0]
        radius = outer + p0
        net.add_lane(f"ir{corner}", f"il{(corner + 1) % 4}", CircularLane(
            rot @ np.array([-radius + p0, radius - p0]), radius, np.radians(90 * corner), np.radians(90 * corner - 90),
            clockwise=False, line_types=[n, n], priority=priority - 1, speed_limit=SPEED_LIMIT))
        # Straight, every lane
        for p in offsets:
            net.add_lane(f"ir{corner}", f"il{(corner + 2) % 4}", StraightLane(
                rot @ np.array([p, outer]), rot @ np.array([p, -outer]), line_types=[n, n],
                priority=priority, speed_limit=SPEED_LIMIT))
        # Exit lanes of arm (corner - 1), built in this corner's frame as highway-env does
        for k, p in enumerate(offsets):
            start, end = rot @ np.array([outer, p]), rot @ np.array([ACCESS_LENGTH + outer, p])
            net.add_lane(f"il{(corner - 1) % 4}", f"o{(corner - 1) % 4}", StraightLane(
                start, end, line_types=sides(k)[::-1], priority=priority, speed_limit=SPEED_LIMIT))
    return net


ROUTE_TURNS = ("straight", "left", "right")
_TURN_ARMS = {"straight": 2, "left": 1, "right": -1}  # exit arm - origin arm (mod 4) of each turn


def exit_arm(origin: int, turn: str) -> int:
    """The arm a vehicle leaves by, coming from arm ``origin`` and turning ``turn``."""
    return (origin + _TURN_ARMS[turn]) % 4


def is_priority_arm(network: RoadNetwork, arm: int) -> bool:
    """Whether arm ``arm`` is on the priority road: its approach lanes have the highest priority of the four arms.

    Read from the lanes' ``priority`` (the right-of-way of highway-env's yielding rule); on this network
    the horizontal road, arms 1 (west) and 3 (east).
    """
    def approach_priority(c: int) -> int:
        return max(lane.priority for lane in network.graph[f"o{c}"][f"ir{c}"])

    return approach_priority(arm) == max(approach_priority(c) for c in range(4))


def approach_arm(lane_index: LaneIndex, turn: str) -> int:
    """The arm a vehicle on lane ``lane_index`` of the route ``turn`` came from.

    On the approach (``o{c} -> ir{c}``) and in the box (``ir{c} -> il{d}``) the lane names it; on the
    exit lane ``il{d} -> o{d}`` it is the arm the turn leads from to ``d``. (The lane index, not the
    route: highway-env drops the lanes already driven from a vehicle's ``route``.)
    """
    _from = lane_index[0]
    if _from.startswith("il"):
        return (int(_from[2:]) - _TURN_ARMS[turn]) % 4
    return int(_from[2:] if _from.startswith("ir") else _from[1:])


def route_lanes(origin: int, turn: str, lane: int, lanes: int) -> list[LaneIndex]:
    """The route as lane indexes: approach lane, connection through the box, exit lane.

    Turning vehicles keep a fixed lane id (lane 0 for left, the kerb lane for right), so MOBIL never
    moves them off it; straight-going vehicles leave the approach lane id open (``None``) and may change
    lanes on the approach.
    """
    dest = exit_arm(origin, turn)
    if turn == "straight":
        return [(f"o{origin}", f"ir{origin}", None), (f"ir{origin}", f"il{dest}", None),
                (f"il{dest}", f"o{dest}", None)]
    exit_lane = 0 if turn == "left" else lanes - 1
    return [(f"o{origin}", f"ir{origin}", lane), (f"ir{origin}", f"il{dest}", 0), (f"il{dest}", f"o{dest}", exit_lane)]


def allowed_start_lanes(turn: str, lanes: int) -> list[int]:
    """Approach lanes a route may start from: left turns from lane 0, right turns from the kerb lane."""
    if turn == "left":
        return [0]
    if turn == "right":
        return [lanes - 1]
    return list(range(lanes))
