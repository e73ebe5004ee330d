"""T-step trajectory prediction along lane paths (paper Algorithm 2, lines 3-4 and 8-9).

The env's lane-following controller (paper eqs. 1-2) keeps every vehicle on its lane centre line,
so a vehicle's future is its path ahead plus a longitudinal speed profile. The prediction model is
therefore 1-D along the path, with the same speed update as the kinematic model (paper eq. 3):

    for each of the ``horizon * substeps`` sub-steps of length ``h = dt / substeps``:
        s <- s + v * h
        v <- clip(v + acc * h, 0, speed_max)

(explicit Euler, position first, as highway-env's ``Vehicle.step``; the env's CAV cuts its command
so that the speed stays in [0, max_speed], which is the clip above).

``dt`` is the policy step (the env's decision period; 0.5 s -> a 2.5 s horizon for T = 5) and
``substeps`` the number of simulation frames per policy step (the env holds the action for the
whole policy step). The acceleration is held constant over the horizon for a CAV (its candidate
action) and recomputed by IDM (paper eqs. 4-5) at every sub-step for an HV.

Array contract (N vehicles, P polyline points):

- ``path_xy (N, P, 2)``: each vehicle's path ahead, point 0 = its current position [m].
- ``path_s (N, P)``: cumulative arc length, ``path_s[:, 0] == 0``, non-decreasing. A shorter path
  is padded by repeating its last point. Beyond the last point the path is extended along its last
  segment, so the env should give at least ``speed_max * horizon * dt`` metres of path.
- arc lengths ``s (N, ...)``: any trailing shape; positions come back as ``(N, ..., 2)``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

_EPS = 1e-9


class IDMParams(NamedTuple):
    """Per-vehicle IDM parameters (paper eqs. 4-5), each an array of shape (N,).

    :param desired_speed: v_0 [m/s]
    :param acc_max: a, the maximum (comfortable) acceleration, highway-env's COMFORT_ACC_MAX [m/s^2]
    :param comfort_decel: b > 0, the comfortable deceleration, highway-env's -COMFORT_ACC_MIN [m/s^2]
    :param time_headway: T, the desired time headway [s]
    :param jam_distance: d_0, the jam distance measured centre to centre (as highway-env's
        DISTANCE_WANTED with its centre-to-centre ``lane_distance_to``) [m]
    :param delta: the acceleration exponent
    """

    desired_speed: np.ndarray
    acc_max: np.ndarray
    comfort_decel: np.ndarray
    time_headway: np.ndarray
    jam_distance: np.ndarray
    delta: np.ndarray

    @classmethod
    def default(cls, n: int, desired_speed: float = 10.0) -> IDMParams:
        """highway-env IDMVehicle defaults for n vehicles: a = 3, b = 5, T = 1.5 s, d_0 = 10 m, delta = 4."""
        return cls(*(np.full(n, x, dtype=float) for x in (desired_speed, 3.0, 5.0, 1.5, 10.0, 4.0)))

    def take(self, index: np.ndarray) -> IDMParams:
        """The parameters of the vehicles ``index``."""
        return IDMParams(*(np.asarray(x, dtype=float)[index] for x in self))


def uniform_step(path_s: np.ndarray) -> float | None:
    """The common sampling step ``ds`` if every row of ``path_s`` is ``0, ds, 2 ds, ...`` (ds > 0), else None."""
    path_s = np.asarray(path_s, dtype=float)
    if path_s.ndim != 2 or path_s.shape[1] < 2 or path_s.shape[0] == 0:
        return None
    ds = float(path_s[0, 1])
    grid = ds * np.arange(path_s.shape[1])
    return ds if ds > _EPS and bool(np.all(np.abs(path_s - grid) <= 1e-9 * max(1.0, grid[-1]))) else None


def path_points(path_xy: np.ndarray, path_s: np.ndarray, s: np.ndarray, step: float | None = None) -> np.ndarray:
    """Positions at arc lengths ``s`` along each vehicle's path (piecewise-linear interpolation).

    :param path_xy: (N, P, 2) polylines
    :param path_s: (N, P) cumulative arc lengths (non-decreasing)
    :param s: (N, ...) arc lengths; outside ``[0, path_s[:, -1]]`` the first / last non-degenerate
        segment is extended linearly
    :param step: ``uniform_step(path_s)`` if known (every row sampled every ``step`` metres from 0):
        the segment is then found by division instead of a search (same result to rounding)
    :return: (N, ..., 2) positions
    """
    path_xy = np.asarray(path_xy, dtype=float)
    path_s = np.asarray(path_s, dtype=float)
    s = np.asarray(s, dtype=float)
    n, p = path_s.shape
    flat = s.reshape(n, int(np.prod(s.shape[1:], dtype=int)))
    if n == 0 or flat.size == 0:
        return np.zeros((*s.shape, 2))
    if step is not None and p > 1:
        u = flat / step
        k = np.minimum(np.maximum(np.floor(u), 0.0), p - 2).astype(np.intp)
        rows = np.arange(n)[:, None]
        p0 = path_xy[rows, k]
        t = (u - k)[..., None]
        return (p0 + t * (path_xy[rows, k + 1] - p0)).reshape(*s.shape, 2)
    if p == 1:
        return np.broadcast_to(path_xy[:, None, 0, :], (*flat.shape, 2)).reshape(*s.shape, 2).copy()
    valid = np.diff(path_s, axis=1) > _EPS  # (N, P-1) non-degenerate segments
    has_valid = valid.any(axis=1)
    first_k = np.argmax(valid, axis=1)
    last_k = np.where(has_valid, p - 2 - np.argmax(valid[:, ::-1], axis=1), 0)
    # segment k with path_s[k] <= s < path_s[k+1]; duplicates are skipped because all are counted
    # k = (number of path_s <= s) - 1, one searchsorted over rows laid end to end
    lo, hi = path_s[:, :1], path_s[:, -1:]
    stride = float(np.max(hi - lo)) + 1.0
    offset = np.arange(n, dtype=float)[:, None] * stride - lo
    k = np.searchsorted((path_s + offset).ravel(), (np.clip(flat, lo, hi) + offset).ravel(), side="right")
    k = k.reshape(flat.shape) - 1 - np.arange(n)[:, None] * p
    k = np.clip(k, first_k[:, None], last_k[:, None])
    s0 = np.take_along_axis(path_s, k, axis=1)
    s1 = np.take_along_axis(path_s, k + 1, axis=1)
    p0 = np.take_along_axis(path_xy, k[..., None], axis=1)
    p1 = np.take_along_axis(path_xy, k[..., None] + 1, axis=1)
    span = s1 - s0
    t = np.where(span > _EPS, (flat - s0) / np.where(span > _EPS, span, 1.0), 0.0)
    return (p0 + t[..., None] * (p1 - p0)).reshape(*s.shape, 2)


def rollout_constant_accel(
    speed: np.ndarray,
    accel: np.ndarray,
    dt: float = 0.5,
    horizon: int = 5,
    substeps: int = 1,
    speed_max: float = 40.0,
) -> np.ndarray:
    """Arc lengths travelled under an acceleration held for the whole horizon (the CAV model).

    :param speed: current speeds, any shape broadcastable with ``accel``, e.g. (N_cav, 1)
    :param accel: accelerations [m/s^2], e.g. (N_cav, C) candidates
    :param dt: policy step [s]; the horizon is ``horizon * dt`` seconds
    :param horizon: T, the number of predicted policy steps
    :param substeps: integration sub-steps per policy step (simulation frames per policy step)
    :param speed_max: speed upper bound [m/s] (the lower bound is 0: no reversing)
    :return: (*broadcast shape, horizon * substeps) arc length at the end of every sub-step
    """
    h = dt / substeps
    v, a = np.asarray(speed, dtype=float), np.asarray(accel, dtype=float)
    # Closed form of the Euler loop: with a constant acceleration the clipped speed after the first
    # sub-step is clip(v_1 + a h m, 0, speed_max) m sub-steps later (the clip is absorbing), and
    # s_k = h * (v_0 + ... + v_{k-1}). (np.minimum / np.maximum: np.clip's overhead on small arrays.)
    v1 = np.minimum(np.maximum(v + a * h, 0.0), speed_max)
    speeds = np.empty((*v1.shape, horizon * substeps))
    speeds[..., 0] = v
    later = speeds[..., 1:]
    np.multiply(a[..., None], _ramp(h, horizon * substeps - 1), out=later)
    later += v1[..., None]
    np.minimum(np.maximum(later, 0.0, out=later), speed_max, out=later)
    np.add.accumulate(speeds, axis=-1, out=speeds)  # = np.cumsum
    speeds *= h
    return speeds


@functools.lru_cache(maxsize=16)
def _ramp(h: float, n: int) -> np.ndarray:
    """``h * arange(n)``, the sub-step times (read-only, shared)."""
    ramp = h * np.arange(n, dtype=float)
    ramp.flags.writeable = False
    return ramp


def idm_acceleration(
    speed: np.ndarray,
    gap: np.ndarray,
    leader_speed: np.ndarray,
    idm: IDMParams,
    accel_bound: float = 6.0,
) -> np.ndarray:
    """IDM acceleration (paper eqs. 4-5), vectorised over vehicles.

    ``acc = a [1 - (v / v_0)^delta - (d* / d)^2]`` with
    ``d* = max(0, d_0 + v T + v (v - v_l) / (2 sqrt(a b)))``; the interaction term
    is dropped where there is no leader (``gap`` infinite).

    :param speed: (N,) speeds [m/s]
    :param gap: (N,) centre-to-centre distance to the leader along the path [m], ``np.inf`` if none
    :param leader_speed: (N,) leader speeds [m/s] (ignored without leader)
    :param idm: per-vehicle parameters
    :param accel_bound: the result is clipped to ``[-accel_bound, accel_bound]`` (highway-env's ACC_MAX)
    :return: (N,) accelerations [m/s^2]
    """
    v = np.maximum(speed, 0.0)
    a = idm.acc_max
    free = 1.0 - np.power(v / np.maximum(np.abs(idm.desired_speed), _EPS), idm.delta)
    has_leader = np.isfinite(gap)
    d_star = (
        idm.jam_distance
        + v * idm.time_headway
        + v * (v - leader_speed) / (2.0 * np.sqrt(a * idm.comfort_decel))
    )
    d = np.maximum(np.where(has_leader, gap, 1.0), 1e-3)
    interaction = np.where(has_leader, (np.maximum(d_star, 0.0) / d) ** 2, 0.0)
    return np.clip(a * (free - interaction), -accel_bound, accel_bound)


def rollout_idm(
    speed: np.ndarray,
    idm: IDMParams,
    leader_gap: np.ndarray,
    leader_speed: np.ndarray,
    dt: float = 0.5,
    horizon: int = 5,
    substeps: int = 1,
    speed_max: float = 40.0,
    accel_bound: float = 6.0,
) -> np.ndarray:
    """Arc lengths travelled by HVs following IDM along their paths, the leader at constant speed.

    :param speed: (N,) current speeds [m/s]
    :param idm: per-HV IDM parameters, arrays of shape (N,)
    :param leader_gap: (N,) current centre-to-centre gap to the leader along the path, ``np.inf`` if none
    :param leader_speed: (N,) leader speeds, held constant over the horizon
    :param dt: policy step [s]
    :param horizon: T, the number of predicted policy steps
    :param substeps: integration sub-steps per policy step
    :param speed_max: speed upper bound [m/s]
    :param accel_bound: IDM acceleration bound [m/s^2]
    :return: (N, horizon * substeps) arc length at the end of every sub-step
    """
    h = dt / substeps
    if np.ndim(speed) == 1 and len(speed) <= SCALAR_IDM_LIMIT:
        return _rollout_idm_floats(speed, idm, leader_gap, leader_speed, h, horizon * substeps, speed_max,
                                   accel_bound)
    v = np.maximum(np.asarray(speed, dtype=float), 0.0)  # no reversing
    gap0 = np.asarray(leader_gap, dtype=float)
    has_leader = np.isfinite(gap0)
    v_lead = np.where(has_leader, np.asarray(leader_speed, dtype=float), 0.0)
    gap0 = np.where(has_leader, gap0, 0.0)
    # idm_acceleration with its per-vehicle constants hoisted out of the loop (same formula)
    a = np.asarray(idm.acc_max, dtype=float)
    inv_v0 = 1.0 / np.maximum(np.abs(idm.desired_speed), _EPS)
    inv_2sqrt_ab = 1.0 / (2.0 * np.sqrt(a * idm.comfort_decel))
    interacting = has_leader.astype(float)
    s = np.zeros(v.shape)
    out = np.empty((*v.shape, horizon * substeps))
    for k in range(horizon * substeps):
        gap = np.maximum(gap0 + v_lead * (k * h) - s, 1e-3)  # (np.clip is slow on small arrays)
        d_star = np.maximum(idm.jam_distance + v * (idm.time_headway + (v - v_lead) * inv_2sqrt_ab), 0.0)
        acc = a * (1.0 - (v * inv_v0) ** idm.delta - interacting * (d_star / gap) ** 2)
        s = s + v * h
        v = np.minimum(np.maximum(v + np.minimum(np.maximum(acc, -accel_bound), accel_bound) * h, 0.0), speed_max)
        out[..., k] = s
    return out


SCALAR_IDM_LIMIT = 16  # up to this many HVs, the IDM loop runs on Python floats (numpy's per-call overhead)


def _rollout_idm_floats(
    speed: np.ndarray, idm: IDMParams, leader_gap: np.ndarray, leader_speed: np.ndarray, h: float, samples: int,
    speed_max: float, accel_bound: float,
) -> np.ndarray:
    """:func:`rollout_idm` on Python floats, one HV at a time: the same formula and operation order."""
    n = len(speed)
    table = np.empty((9, n))
    for k, x in enumerate((speed, leader_gap, leader_speed, *idm)):
        table[k] = x  # broadcast
    speeds, gaps, leads, *params = table.tolist()
    return rollout_idm_rows(speeds, [(*p, g, lead) for *p, g, lead in zip(*params, gaps, leads, strict=True)], h,
                            samples, speed_max, accel_bound)


def rollout_idm_rows(speed: list[float], params: list[tuple[float, ...]], h: float, samples: int,
                     speed_max: float = 40.0, accel_bound: float = 6.0,
                     start: list[float] | None = None) -> np.ndarray:
    """:func:`rollout_idm` for a few HVs given as Python floats: (N, samples) arc lengths at every sub-step.

    :param speed: N current speeds [m/s]
    :param params: per HV ``(v0, a, b, time_headway, d0, delta, leader_gap, leader_speed)`` (gap ``inf``: no
        leader)
    :param h: the sub-step [s] (``dt / substeps``)
    :param samples: sub-steps (``horizon * substeps``)
    :param start: N arc lengths added to the travelled ones (``start[i] + s``, the same floats as adding them
        to the result), default none
    """
    times = _sample_times(h, samples)  # k * h
    lo = -accel_bound
    out: list[float] = []
    for n, (v, (v0, a, b, headway, d0, delta, gap0, v_lead)) in enumerate(zip(speed, params, strict=True)):
        origin = 0.0 if start is None else start[n]
        v = max(v, 0.0)
        inv_v0 = 1.0 / max(abs(v0), _EPS)
        s = 0.0
        has_leader = math.isfinite(gap0)
        inv_2sqrt_ab = 1.0 / (2.0 * math.sqrt(a * b)) if has_leader else 0.0
        for t in times:  # clips as conditionals: builtin min/max calls dominate otherwise
            if has_leader:
                gap = gap0 + v_lead * t - s
                if gap < 1e-3:
                    gap = 1e-3
                d_star = d0 + v * (headway + (v - v_lead) * inv_2sqrt_ab)
                if d_star < 0.0:
                    d_star = 0.0
                acc = a * (1.0 - (v * inv_v0) ** delta - (d_star / gap) ** 2)
            else:
                acc = a * (1.0 - (v * inv_v0) ** delta)
            s = s + v * h
            if acc > accel_bound:
                acc = accel_bound
            elif acc < lo:
                acc = lo
            v = v + acc * h
            if v < 0.0:
                v = 0.0
            elif v > speed_max:
                v = speed_max
            out.append(origin + s)
    return np.array(out, dtype=float).reshape(len(speed), samples)


@functools.lru_cache(maxsize=16)
def _sample_times(h: float, samples: int) -> tuple[float, ...]:
    """``k * h`` for the samples k (the leader's constant-speed travel times)."""
    return tuple(k * h for k in range(samples))
