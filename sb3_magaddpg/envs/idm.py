"""The intelligent driver model (paper eqs. 4-5), the one formula every HV command and HV prediction comes from.

A compiled (numba) function of floats: the simulator's human drivers call it from Python, the safety
inspector's prediction from its compiled loop over the predicted frames.
"""

from __future__ import annotations

import math

from numba import njit

EPS = 1e-2  # highway-env's ``not_zero``: |x| below this counts as this


@njit(cache=True)
def idm_desired_gap(speed: float, approach_rate: float, acc_max: float, comfort_braking: float,
                    time_headway: float, distance_wanted: float) -> float:
    """IDM desired gap (eq. 5) ``d0 + v T + v dv / (2 sqrt(a b))``, centre to centre [m].

    :param speed: the follower's speed v [m/s]
    :param approach_rate: the closing speed dv [m/s]
    :param acc_max: a, the maximum acceleration [m/s^2]
    :param comfort_braking: b > 0, the comfortable deceleration [m/s^2]
    :param time_headway: T [s]
    :param distance_wanted: d0, the jam distance centre to centre [m]
    """
    return distance_wanted + speed * time_headway + speed * approach_rate / (2.0 * math.sqrt(acc_max * comfort_braking))


@njit(cache=True)
def idm_acceleration(speed: float, target_speed: float, gap: float, approach_rate: float, acc_max: float,
                     comfort_braking: float, time_headway: float, distance_wanted: float, delta: float) -> float:
    """IDM acceleration (eq. 4) ``a (1 - (v / v0)^delta - (d* / d)^2)`` [m/s^2], highway-env's form.

    :param speed: the follower's speed v [m/s] (negative counts as 0 in the free-road term)
    :param target_speed: its desired speed v0 [m/s]
    :param gap: centre-to-centre distance d to the leader [m]; ``inf`` = free road (no interaction term)
    :param approach_rate: the closing speed dv [m/s]
    :param acc_max: a [m/s^2]
    :param comfort_braking: b > 0 [m/s^2]
    :param time_headway: T [s]
    :param distance_wanted: d0, centre to centre [m]
    :param delta: the acceleration exponent
    """
    free = acc_max * (1.0 - (max(speed, 0.0) / max(abs(target_speed), EPS)) ** delta)
    if math.isinf(gap):
        return free
    desired = idm_desired_gap(speed, approach_rate, acc_max, comfort_braking, time_headway, distance_wanted)
    return free - acc_max * (desired / max(abs(gap), EPS)) ** 2


__all__ = ["idm_acceleration", "idm_desired_gap"]
