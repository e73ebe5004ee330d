"""Rule-based reference policies for the evaluation table: plain IDM driving and FCFS reservation.

Both are evaluation :data:`~sb3_magaddpg.evaluation.rollout.Policy` callables ``(obs, env) -> actions``.
They ignore the observation matrices and read the simulator through ``env.unwrapped`` (the state a
connected intersection manager would have: every CAV's position, speed and route via V2I, the HVs as
seen by the road-side sensors). Every CAV's longitudinal acceleration comes from IDM (paper eqs. 4-5)
with the **Normal** style of Table I (``DRIVER_STYLES["normal"]``: a = 1.34 m/s^2, b = 2.06 m/s^2,
T = 1.14 s, d0 = 3.67 m + 5 m vehicle length centre to centre, delta = 4) and the env's
``hv_desired_speed`` as v0, computed once per decision (0.5 s) and held, as any policy action. The
action is ``acceleration / cav_max_acceleration`` clipped to [-1, 1].

**IDM** (:func:`idm_policy`): each CAV follows its leader on its current lane
(``road.neighbour_vehicles``) and yields by the HVs' own rule: the road's constant-speed prediction
over ``T_h`` (``road.conflicting_pairs()``), and for each conflicting pair ``road.yield_decision()``
(a vehicle committed to the conflict area has the right of way; otherwise the lower route priority
yields). When the yielding vehicle is the CAV,
its target speed is 0 for that decision (IDM's free-road term with v0 = 0 saturates: full braking,
``-cav_max_acceleration``, and no creeping once stopped). CAV-CAV pairs follow the same rule. Read
literally the rule releases a yielding vehicle as soon as its own slowed-down constant-speed prediction
no longer overlaps, and it re-accelerates into the conflict (the HVs do the same); the option
``release_speed`` (default ``None``: the rule as the HVs apply it) predicts a CAV that yielded at the
previous decision at ``max(v, release_speed)``, i.e. it is released only when going would be free.

**FCFS** (:func:`fcfs_policy`): a reservation-based intersection manager for the CAVs.

- *Conflicts*: two CAVs conflict when their paths inside the junction box (their ``ir -> il`` lanes,
  sampled every 0.5 m) come within ``conflict_radius`` = 3 m (in the one-lane junction a CAV's left turn
  crosses those of the two adjacent arms; the opposite left turn stays 5.1 m away).
- *Order*: at the first decision of an episode (or the first call of the policy on it) each CAV's
  arrival time at its box entry is estimated at its current speed, ``t = d / max(v, 1 m/s)`` with d the
  distance left on its approach lane (0 for a CAV already in or past the box); the CAVs are served in
  increasing t (ties: lower arm index). The order is kept for the whole episode.
- *Reservation*: a CAV may enter the box when every earlier CAV whose path conflicts with its own has
  left the box (its rear past the box exit, i.e. half a length along the exit lane; arrived, i.e.
  removed from the road; or crashed). Otherwise it stops before the entry: IDM with a virtual stopped
  leader placed so that IDM's standstill gap d0 puts the front bumper ``stop_margin`` = 1 m before the
  entry line. Once a CAV is in the box it is never stopped by the manager.
- *HVs are not connected*: a CAV follows an HV leader by IDM and yields to HVs by the HVs' own
  constant-speed rule (as in :func:`idm_policy`, for CAV-HV pairs only: CAV-CAV conflicts are the
  manager's).

Both policies keep per-episode state keyed on the env's current road object (new at every reset).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sb3_magaddpg.envs.config import DRIVER_STYLES
from sb3_magaddpg.envs.idm import idm_acceleration

VEHICLE_LENGTH = 5.0  # [m] highway-env's Vehicle.LENGTH
ACC_MAX = 6.0  # [m/s^2] the bound on every IDM command (highway-env's IDMVehicle.ACC_MAX)


class IDMParams(NamedTuple):
    """IDM parameters of one vehicle (paper eqs. 4-5); the jam distance centre to centre."""

    desired_speed: float
    acc_max: float
    comfort_decel: float
    time_headway: float
    jam_distance: float
    delta: float


def normal_style_idm(desired_speed: float) -> IDMParams:
    """IDM parameters of one vehicle with the Normal style of Table I (jam distance centre to centre)."""
    style = DRIVER_STYLES["normal"]
    return IDMParams(desired_speed, style["max_acceleration"], style["max_deceleration"], style["time_headway"],
                     style["jam_distance"] + VEHICLE_LENGTH, 4.0)


def _agent_index(agent: str) -> int:
    return int(agent.split("_")[1])


def _leader(road: Any, cav: Any) -> tuple[float, float]:
    """Centre-to-centre gap to the leader on the CAV's lane and its speed (``inf`` gap without leader)."""
    front, _ = road.neighbour_vehicles(cav)
    if front is None:
        return np.inf, 0.0
    return float(cav.lane_distance_to(front)), float(max(front.speed, 0.0))


def _idm(speed: float, gap: float, leader_speed: float, idm: IDMParams) -> float:
    """The HVs' IDM command (the simulator's formula and bound) for a CAV driven as a Normal-style driver."""
    acc = idm_acceleration(speed, idm.desired_speed, gap, speed - leader_speed, idm.acc_max, idm.comfort_decel,
                           idm.time_headway, idm.jam_distance, idm.delta)
    return float(np.clip(acc, -ACC_MAX, ACC_MAX))


def yielding_cavs(road: Any, cav_cav_pairs: bool = True, hv_pairs: bool = True,
                  speeds: dict[int, float] | None = None) -> set[int]:
    """Python ids of the CAVs that the HVs' yielding rule makes yield now.

    The road's own rule (``road.yield_decision``: a vehicle committed to the conflict area has the right of way,
    between vehicles that can both stop the route priority decides; with ``yield_rule="lane_priority"``,
    highway-env's lane-priority rule) on the pairs whose constant-speed predictions over T_h conflict.

    :param road: the env's ``IntersectionRoad``
    :param cav_cav_pairs: include CAV-CAV conflicts
    :param hv_pairs: include CAV-HV conflicts
    :param speeds: prediction speeds overriding some vehicles' own (``road.conflicting_pairs``)
    """
    vehicles = road.vehicles
    out: set[int] = set()
    for i, j in road.conflicting_pairs(speeds):
        a, b = vehicles[i], vehicles[j]
        if not (a.is_cav or b.is_cav):
            continue
        if (a.is_cav and b.is_cav and not cav_cav_pairs) or (a.is_cav != b.is_cav and not hv_pairs):
            continue
        if getattr(road, "yield_rule", "committed") == "lane_priority":  # the rule of the v0 world
            loser = road.lane_priority_yielder(a, b)
        else:
            decision = road.yield_decision(a, b)
            loser = None if decision is None else decision[0]
        if loser is not None and loser.is_cav and not loser.crashed:
            out.add(id(loser))
    return out


class _ReferencePolicy:
    """Shared machinery: IDM parameters from the env config, acceleration -> normalised action."""

    def __init__(self, release_speed: float | None = None) -> None:
        self.release_speed = release_speed
        self._road_key: int | None = None
        self._yielded: set[int] = set()

    def _new_episode(self, env: Any) -> None:
        """Reset the per-episode state (called on the first decision of each episode)."""

    def _release_speeds(self, joint: Any) -> dict[int, float]:
        if self.release_speed is None:
            return {}
        return {id(c): max(float(c.speed), self.release_speed) for c in joint.controlled_vehicles
                if id(c) in self._yielded}

    def __call__(self, obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        joint = env.unwrapped
        if id(joint.road) != self._road_key:
            self._road_key = id(joint.road)
            self._yielded = set()
            self._new_episode(joint)
        a_max = float(joint.config["cav_max_acceleration"])
        idm = normal_style_idm(float(joint.config["hv_desired_speed"]))
        accelerations = self.accelerations(joint, [_agent_index(a) for a in obs], idm, a_max)
        return {agent: np.array([np.clip(acc / a_max, -1.0, 1.0)], dtype=np.float32)
                for agent, acc in zip(obs, accelerations, strict=True)}

    def accelerations(self, joint: Any, indices: list[int], idm: IDMParams, a_max: float) -> list[float]:
        """Acceleration commands [m/s^2] of the CAVs ``indices`` (into ``controlled_vehicles``)."""
        raise NotImplementedError


class IDMReference(_ReferencePolicy):
    """CAVs driven as Normal-style IDM vehicles that yield by the HVs' constant-speed rule.

    :param release_speed: a CAV that yielded at the previous decision is predicted at at least this
        speed [m/s] (``None``: its own speed, the HVs' rule exactly)
    """

    def __init__(self, release_speed: float | None = None) -> None:
        super().__init__(release_speed)

    def accelerations(self, joint: Any, indices: list[int], idm: IDMParams, a_max: float) -> list[float]:
        road = joint.road
        yielding = yielding_cavs(road, speeds=self._release_speeds(joint))
        self._yielded = yielding
        out = []
        for k in indices:
            cav = joint.controlled_vehicles[k]
            gap, leader_speed = _leader(road, cav)
            acc = _idm(cav.speed, gap, leader_speed, idm)
            if id(cav) in yielding:
                acc = -a_max  # target speed 0: the free-road term saturates
            out.append(acc)
        return out


def box_paths(joint: Any, spacing: float = 0.5) -> list[np.ndarray]:
    """Each CAV's path through the junction box (its ``ir -> il`` lane of the route) as (K, 2) points."""
    network = joint.road.network
    paths = []
    for cav in joint.controlled_vehicles:
        index = next(i for i in cav.route if i[0].startswith("ir"))
        lane = network.get_lane(index)
        s = np.arange(0.0, lane.length + spacing, spacing)
        paths.append(np.array([lane.position(min(x, lane.length), 0.0) for x in s]))
    return paths


def conflict_matrix(paths: list[np.ndarray], conflict_radius: float = 3.0) -> np.ndarray:
    """(N, N) bool: paths ``i`` and ``j`` come within ``conflict_radius`` of each other (False on the diagonal)."""
    n = len(paths)
    out = np.zeros((n, n), dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            gap = np.linalg.norm(paths[i][:, None, :] - paths[j][None, :, :], axis=-1).min()
            out[i, j] = out[j, i] = gap < conflict_radius
    return out


def box_phase(cav: Any, road: Any) -> str:
    """``approach``, ``box`` or ``left`` (rear past the box exit, arrived or crashed)."""
    if cav.crashed or not any(v is cav for v in road.vehicles) or getattr(cav, "arrived", False):
        return "left"
    origin = cav.lane_index[0]
    if origin.startswith("o"):
        return "approach"
    if origin.startswith("ir"):
        return "box"
    s = cav.lane.local_coordinates(cav.position)[0]
    return "left" if s >= cav.LENGTH / 2 else "box"


def distance_to_box(cav: Any) -> float:
    """Distance [m] from the CAV's centre to its box entry (0 once in or past the box)."""
    if not cav.lane_index[0].startswith("o"):
        return 0.0
    return max(float(cav.lane.length - cav.lane.local_coordinates(cav.position)[0]), 0.0)


class FCFSReference(_ReferencePolicy):
    """First come, first served reservation of the junction box among the CAVs (see the module docstring).

    :param conflict_radius: CAV paths closer than this inside the box conflict [m]
    :param stop_margin: the waiting CAV's front bumper stops this far before the box entry [m]
    """

    def __init__(self, conflict_radius: float = 3.0, stop_margin: float = 1.0,
                 release_speed: float | None = None) -> None:
        super().__init__(release_speed)
        self.conflict_radius = conflict_radius
        self.stop_margin = stop_margin
        self.order: list[int] = []  # indices into controlled_vehicles, first served first
        self.conflicts = np.zeros((0, 0), dtype=bool)

    def _new_episode(self, joint: Any) -> None:
        cavs = joint.controlled_vehicles
        self.conflicts = conflict_matrix(box_paths(joint), self.conflict_radius)
        eta = [distance_to_box(c) / max(float(c.speed), 1.0) if box_phase(c, joint.road) == "approach" else -1.0
               for c in cavs]
        self.order = sorted(range(len(cavs)), key=lambda k: (eta[k], k))

    def allowed(self, joint: Any, k: int) -> bool:
        """Whether CAV ``k`` holds the reservation: every earlier conflicting CAV has left the box."""
        rank = self.order.index(k)
        return all(box_phase(joint.controlled_vehicles[j], joint.road) == "left"
                   for j in self.order[:rank] if self.conflicts[k, j])

    def accelerations(self, joint: Any, indices: list[int], idm: IDMParams, a_max: float) -> list[float]:
        road = joint.road
        yielding = yielding_cavs(road, cav_cav_pairs=False, speeds=self._release_speeds(joint))
        self._yielded = yielding
        out = []
        for k in indices:
            cav = joint.controlled_vehicles[k]
            gap, leader_speed = _leader(road, cav)
            acc = _idm(cav.speed, gap, leader_speed, idm)
            if box_phase(cav, road) == "approach" and not self.allowed(joint, k):
                stop_gap = distance_to_box(cav) - cav.LENGTH / 2 - self.stop_margin + idm.jam_distance
                acc = min(acc, _idm(cav.speed, stop_gap, 0.0, idm))
            if id(cav) in yielding:
                acc = -a_max
            out.append(acc)
        return out


def idm_policy(release_speed: float | None = None) -> IDMReference:
    """The IDM reference :data:`~sb3_magaddpg.evaluation.rollout.Policy` (see the module docstring).

    :param release_speed: prediction speed floor [m/s] of a CAV that yielded at the last decision
    """
    return IDMReference(release_speed)


def fcfs_policy(conflict_radius: float = 3.0, stop_margin: float = 1.0) -> FCFSReference:
    """The FCFS reservation reference :data:`~sb3_magaddpg.evaluation.rollout.Policy` (see the module docstring).

    :param conflict_radius: CAV paths closer than this inside the box conflict [m]
    :param stop_margin: a waiting CAV's front bumper stops this far before the box entry [m]
    """
    return FCFSReference(conflict_radius, stop_margin)
