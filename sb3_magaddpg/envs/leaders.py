"""The nearest vehicles ahead and behind along chains of lanes, for every searching vehicle of a frame at once.

A *chain* is the lanes a vehicle's neighbour search looks at, in order, each with the offset that carries its
longitudinal coordinates into the frame of the chain's first lane: highway-env's ``Road.neighbour_vehicles``
with ``neighbour_vehicles_connected_lanes`` (its PR #667) loops over the lane and its connected lanes the same
way. A vehicle counts on the first lane of the chain that holds it (highway-env's ``lane.on_lane`` with the
table's margin: within the half width plus the margin, from one vehicle length before the lane's start to one
after its end), at its coordinate on that lane plus the lane's offset; the front is the nearest at or ahead of
the searching vehicle's coordinate, the rear the nearest behind it. Ties go as in highway-env's loop over
the vehicles sorted by coordinate: on one lane the lowest row (front) or the highest row (rear), across lanes
the earlier lane of the chain.

Compiled (numba): the search runs every frame for every human driver; this is its only implementation.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import AbstractLane
from numba import njit

from sb3_magaddpg.envs.geometry import LaneTable, frame_xy

VEHICLE_LENGTH = float(AbstractLane.VEHICLE_LENGTH)  # [m] how far beyond either end a lane holds a vehicle


@njit(cache=True)
def _held(table_kinds: np.ndarray, table_frames: np.ndarray, half_widths: np.ndarray, lengths: np.ndarray,
          lane: int, x: float, y: float) -> tuple[bool, float]:
    """Whether lane ``lane`` holds the point (x, y) (``on_lane``), and the point's coordinate on it."""
    f = table_frames[lane]
    s, r = frame_xy(table_kinds[lane], f[0], f[1], f[2], f[3], f[4], x, y)
    return abs(r) <= half_widths[lane] and -VEHICLE_LENGTH <= s < lengths[lane] + VEHICLE_LENGTH, s


@njit(cache=True)
def _chain_neighbours(kinds: np.ndarray, frames: np.ndarray, half_widths: np.ndarray, lengths: np.ndarray,
                      positions: np.ndarray, chains: np.ndarray, offsets: np.ndarray, own_rows: np.ndarray,
                      own_positions: np.ndarray, fronts: np.ndarray, rears: np.ndarray, gaps: np.ndarray) -> None:
    n = positions.shape[0]
    for q in range(chains.shape[0]):
        fronts[q], rears[q], gaps[q] = -1, -1, np.inf
        own_x, own_y = (positions[own_rows[q], 0], positions[own_rows[q], 1]) if own_rows[q] >= 0 else (
            own_positions[q, 0], own_positions[q, 1])
        own = _held(kinds, frames, half_widths, lengths, chains[q, 0], own_x, own_y)[1]
        front_value, rear_value = np.inf, -np.inf
        for c in range(chains.shape[1]):
            lane = chains[q, c]
            if lane < 0:
                break
            bound = own - offsets[q, c]  # the searching vehicle in this lane's frame
            ahead, ahead_row, behind, behind_row = np.inf, -1, -np.inf, -1
            for k in range(n):
                if k == own_rows[q]:
                    continue
                x, y = positions[k, 0], positions[k, 1]
                held, s = _held(kinds, frames, half_widths, lengths, lane, x, y)
                if not held:
                    continue
                on_earlier = False
                for earlier in range(c):
                    if _held(kinds, frames, half_widths, lengths, chains[q, earlier], x, y)[0]:
                        on_earlier = True
                        break
                if on_earlier:  # it counts on the earlier lane
                    continue
                if s >= bound:
                    if s < ahead:
                        ahead, ahead_row = s, k
                elif s >= behind:
                    behind, behind_row = s, k
            if ahead_row >= 0 and ahead + offsets[q, c] < front_value:
                front_value, fronts[q] = ahead + offsets[q, c], ahead_row
            if behind_row >= 0 and behind + offsets[q, c] > rear_value:
                rear_value, rears[q] = behind + offsets[q, c], behind_row
        if fronts[q] >= 0:  # the front's coordinate on the chain's first lane, extended past its end
            front = fronts[q]
            gaps[q] = _held(kinds, frames, half_widths, lengths, chains[q, 0], positions[front, 0],
                            positions[front, 1])[1] - own


def chain_neighbours(table: LaneTable, positions: np.ndarray, chains: np.ndarray, offsets: np.ndarray,
                     own_rows: np.ndarray, own_positions: np.ndarray, fronts: np.ndarray, rears: np.ndarray,
                     gaps: np.ndarray) -> None:
    """Rows of each searching vehicle's front and rear neighbours along its chain (-1: none), and the front gaps.

    The gap is the front's coordinate on the chain's first lane minus the searching vehicle's (``inf`` with no
    front): highway-env's ``lane_distance_to`` along that lane, the IDM's gap centre to centre. The results go
    into the caller's arrays (a compiled function's new arrays cost more to hand back than these to pass in, and
    the road passes the same ones every frame).

    :param table: the road network's lanes
    :param positions: (N, 2) every vehicle's position
    :param chains: (Q, C) each search's lanes (rows of ``table``) in order, -1 past the chain's end
    :param offsets: (Q, C) each chain lane's offset into the frame of the chain's first lane
    :param own_rows: (Q,) the searching vehicle's own row, never its own neighbour and its position (-1: not among
        the N)
    :param own_positions: (Q, 2) the position of a searching vehicle not among the N (read where ``own_rows`` is -1)
    :param fronts: (Q,) int, filled with the front rows
    :param rears: (Q,) int, filled with the rear rows
    :param gaps: (Q,) float, filled with the gaps to the fronts
    """
    _chain_neighbours(table.kinds, table.frames, table.half_widths, table.lengths, positions, chains, offsets,
                      own_rows, own_positions, fronts, rears, gaps)
