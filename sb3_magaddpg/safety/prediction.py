"""Trajectory prediction along the routes (paper Algorithm 2, lines 3-4 and 8-9), frame by frame as the simulator.

Every vehicle keeps to its route's centre line (the env's lane-following steering), so a trajectory is the
distance travelled along the route at each simulation frame. The integration is the simulator's
(``Vehicle.step``, explicit Euler, position first): ``s <- s + v h``, then ``v <- v + a h`` with the command cut
so that the speed stays in ``[0, v_max]``.

- A CAV drives a *plan*: a candidate acceleration for the first decision step, then (``fallback``) its full
  braking until it stands still: the way out it keeps if nothing better is found later. Without fallback the
  candidate is held over the whole horizon (the paper's reading). A *go plan* (``go_until``) drives at full
  throttle after the first step until it has travelled ``go_until`` metres (out of the junction box), and
  only then brakes: the way out of a CAV that can no longer stop where it is safe to stand.
- An HV drives as the simulator moves it: IDM with its driver style's parameters (the one formula,
  :func:`sb3_magaddpg.envs.idm.idm_acceleration`), behind its leader along the route, behind the virtual
  stopped car at a conflict area's entry while it yields (until the vehicle it yields to has cleared the area),
  every command bounded by its braking limit, no reversing.
- A crashed vehicle stays where it is.

The frame loops are compiled (numba): they are the inspector's hot loop, and this is their only implementation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sb3_magaddpg.envs.idm import idm_acceleration
from sb3_magaddpg.safety.scene import HV, STATIC, Scene


@njit(cache=True)
def _plans(speed: np.ndarray, acceleration: np.ndarray, braking: float, speed_max: float, frame: float,
           frames: int, first_frames: int, fallback: bool, go_until: np.ndarray, throttle: float) -> np.ndarray:
    rows, count = acceleration.shape
    out = np.empty((rows, count, frames))
    for r in range(rows):
        for c in range(count):
            s, v = 0.0, speed[r]
            for k in range(frames):
                if k < first_frames or not fallback:
                    a = acceleration[r, c]
                else:  # the way out: full throttle until go_until (a go plan; 0 for none), then full braking
                    a = throttle if s < go_until[r] else -braking
                s += v * frame
                v = min(max(v + a * frame, 0.0), speed_max)
                out[r, c, k] = s
    return out


def plan_travel(speed: np.ndarray, acceleration: np.ndarray, braking: float, speed_max: float, frame: float,
                frames: int, first_frames: int, fallback: bool = True, go_until: np.ndarray | None = None,
                throttle: float = 0.0) -> np.ndarray:
    """Distance travelled [m] at each frame 1..``frames`` under plans (the candidate, then full braking).

    :param speed: (R,) current speeds [m/s]
    :param acceleration: (R, C) candidate accelerations [m/s^2]
    :param braking: full braking [m/s^2] (> 0) of the fallback
    :param speed_max: the speed limit [m/s]
    :param frame: simulation frame [s]
    :param frames: predicted frames
    :param first_frames: frames of the first decision step (the candidate's)
    :param fallback: brake after the first decision step (else hold the candidate)
    :param go_until: (R,) go plans: after the first step, full throttle (``throttle``) until this travel [m], then
        full braking (default 0: brake at once, the braking plans)
    :param throttle: full throttle [m/s^2] of the go plans
    :return: (R, C, frames)
    """
    speed = np.ascontiguousarray(speed, dtype=float).reshape(-1)
    acceleration = np.ascontiguousarray(acceleration, dtype=float).reshape(speed.size, np.shape(acceleration)[-1])
    go_until = np.zeros(speed.size) if go_until is None else np.ascontiguousarray(go_until, dtype=float).reshape(-1)
    return _plans(speed, acceleration, float(braking), float(speed_max), float(frame), int(frames),
                  int(first_frames), bool(fallback), go_until, float(throttle))


def braking_travel(speed: np.ndarray, braking: np.ndarray, frame: float, frames: int) -> np.ndarray:
    """(R, frames) distance travelled braking at ``braking`` [m/s^2] (R,) from ``speed`` (R,) until standstill."""
    return plan_travel(speed, -np.asarray(braking, dtype=float).reshape(-1, 1), 0.0, np.inf, frame, frames,
                       frames)[:, 0]


@njit(cache=True)
def _traffic(kind: np.ndarray, speed: np.ndarray, idm: np.ndarray, delta: np.ndarray, bound: np.ndarray,
             leader: np.ndarray, leader_gap: np.ndarray, stop_gap: np.ndarray, stop_for: np.ndarray,
             stop_clear: np.ndarray, cav_rows: np.ndarray, cav_travel: np.ndarray, frame: float,
             frames: int) -> np.ndarray:
    n = speed.shape[0]
    s, v, acc = np.zeros(n), speed.copy(), np.zeros(n)
    for r in range(n):
        if kind[r] == STATIC:
            v[r] = 0.0
    previous = np.zeros(cav_rows.shape[0])
    out = np.zeros((n, frames))
    for k in range(frames):
        for r in range(n):  # the HVs' commands from the state at frame k (every vehicle acts, then moves)
            if kind[r] != HV:
                continue
            v0, a_max, b, headway, d0 = idm[r, 0], idm[r, 1], idm[r, 2], idm[r, 3], idm[r, 4]
            j = leader[r]
            gap = leader_gap[r] + s[j] - s[r] if j >= 0 else np.inf
            rate = v[r] - v[j] if j >= 0 else 0.0
            a = idm_acceleration(v[r], v0, gap, rate, a_max, b, headway, d0, delta[r])
            if np.isfinite(stop_gap[r]) and (stop_for[r] < 0 or s[stop_for[r]] < stop_clear[r]):
                # yielding: behind a virtual stopped car at the conflict area's entry
                a = min(a, idm_acceleration(v[r], v0, stop_gap[r] - s[r], v[r], a_max, b, headway, d0, delta[r]))
            a = min(max(a, -bound[r]), bound[r])  # the braking limit
            acc[r] = max(a, -v[r] / frame)  # no reversing
        for r in range(n):
            if kind[r] == HV:
                s[r] += v[r] * frame
                v[r] += acc[r] * frame
        for c in range(cav_rows.shape[0]):  # the CAVs move as planned; their speed is what the HVs behind see
            row = cav_rows[c]
            s[row] = cav_travel[c, k]
            v[row] = (cav_travel[c, k] - previous[c]) / frame
            previous[c] = cav_travel[c, k]
        out[:, k] = s
    return out


def predict_traffic(scene: Scene, cav_travel: np.ndarray, frame: float, frames: int,
                    yielding: bool = True) -> np.ndarray:
    """(N, frames) distance travelled by every vehicle: CAVs as given, HVs as the simulator moves them, crashed 0.

    :param scene: the scene
    :param cav_travel: (N_cav, frames) the CAVs' trajectories in the order of ``scene.cav_rows`` (the HVs behind
        a CAV follow it)
    :param frame: simulation frame [s]
    :param frames: predicted frames
    :param yielding: the HVs yielding now keep yielding (``False``: no HV yields, each drives behind its leader)
    """
    travel = np.ascontiguousarray(cav_travel, dtype=float).reshape(scene.n_cav, frames)
    stop_gap = scene.stop_gap if yielding else np.full(scene.n_vehicles, np.inf)
    return _traffic(scene.kind.astype(np.int64), scene.speed, np.ascontiguousarray(scene.idm, dtype=float),
                    scene.delta, scene.accel_bound, scene.leader.astype(np.int64), scene.leader_gap, stop_gap,
                    scene.stop_for.astype(np.int64), scene.stop_clear, scene.cav_rows.astype(np.int64), travel,
                    float(frame), int(frames))


__all__ = ["braking_travel", "plan_travel", "predict_traffic"]
