"""The level-k priority-based safety inspector (paper Algorithm 2), on a :class:`~sb3_magaddpg.safety.scene.Scene`.

Algorithm 2, line by line, as :func:`inspect` runs it (docs/safety.md gives the argument):

- line 1, *for CAV i in rank order*: the game prior's order, except that a CAV that can no longer stop before
  a conflict area with another CAV (or is inside one) is *committed* and goes before every CAV that is not
  (``committed_first``): the others must yield to it, whatever the ranks say;
- lines 3-4, *predict CAV i's trajectory under its action a and under every candidate a'*: each candidate is
  a plan, the candidate for one decision step and then (``fallback``) full braking to a standstill, the way
  out the CAV keeps; the candidate set always holds full braking;
- lines 8-9, *predict the other vehicles*: the HVs as the simulator moves them (IDM behind their leaders, yielding
  where the road's rule makes them yield), each HV anywhere between that prediction and braking at its limit
  from now on (``hv_braking``: it may slow down at any time), crashed vehicles static, the queue following
  CAV i on its lanes left out (they brake behind it); the CAVs
  ranked higher by their final plans (V2V), the CAVs ranked lower by their full braking
  (``lower_ranked="yield"``: under the level-k prior they give way);
- line 10, *CI_i(a')*: the conflict points of CAV i's plan with all of them over the horizon;
- lines 11-15, *a passes if CI_i(a) = 0, else a* = argmax SED(a, a') = CI_i(a) - CI_i(a')*: with the plans'
  fallback, CI_i(a') = 0 means the CAV can still brake to a stop without a conflict after a', so a passes
  only when it leaves the CAV that way out, and a* is the safe candidate closest to a (ties: the lower
  acceleration); where none is safe (a prediction failed), full braking, the proper response;
- beyond the paper, *reservations* (``reservation``, what keeps the ways out from becoming a gridlock): a CAV
  whose plan can no longer stop before a conflict area with another CAV is in the box and holds every conflict
  area of its path; a candidate is admissible only if its way out stops before the areas with the CAVs in the
  box (:func:`reserved_limit`), and a* is the admissible candidate of the largest SED (where no admissible
  candidate is safe, every candidate is admissible: safety before reservations). Without it, four
  left-turners can each keep a way out and all stop inside each other's paths. The same holds for the HVs
  (``hv_commitment``): a CAV's way out stops before its conflict area with an HV that is committed to it by the
  road's rule (``Scene.hv_entries``). Without it, a CAV's creep put its nose into the area of an HV that could no
  longer stop, and the road's rule 1 then held both inside, each with a metre of room (docs/safety.md);
- beyond the paper, *go plans* (``go_plans``): each candidate also with a second way out, full throttle until
  the CAV is out of the junction box, then braking; it passes with either (braking first). A CAV that executes
  one is *going*: at the next decision it is inspected first, seen on it by the others, and drives it on until
  out of the box. Without them a CAV enters an HV's path only where its braking would stand clear of it, and
  waits at its line for a gap as long as the horizon;
- beyond the paper, *release* (``release_speed``, the tie-break): a CAV that is waiting (slower than
  ``release_speed`` now and at the end of the step under a*) goes, with the largest candidate that is safe and
  admissible, if there is one that speeds it up and is larger than a*. Rank order breaks the tie: the CAVs
  inspected after it see its plan, and its reservations. Without it, a policy that brakes with its way free
  stands for good, and a symmetric standoff of deterministic actors never resolves.

``InspectorConfig.preset("paper", ...)`` is the paper's literal setting: T = 5 decision steps, the candidate held
over the horizon, the prior's order as it is, the HVs at their predictions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np

from sb3_magaddpg.envs.conflicts import stopping_distance
from sb3_magaddpg.safety.conflict import (
    DEFAULT_MARGIN,
    best_candidate,
    circle_radius,
    conflict_points,
    route_positions,
    safety_enhancement_degree,
    separations,
)
from sb3_magaddpg.safety.prediction import braking_travel, plan_travel, predict_traffic
from sb3_magaddpg.safety.scene import HV, STATIC, Scene

LowerRanked = Literal["yield", "proposed", "ignore"]
CLEARING_TIME = 3.5  # [s] the longest a left-turning CAV occupies a crossing conflict area (3-4 s)
PAPER_STEPS = 5  # the paper's T, in decision steps
STANDING_MARGIN = 0.25  # [m] the margin against a vehicle predicted to stand (the covering circles' cushion only)
RELEASE_SPEED = 3.0  # [m/s] a CAV slower than this, now and after its step, is waiting (the release rule)
PRESETS = ("default", "paper")


def default_horizon(speed_max: float, braking: float, dt: float, clearing: float = CLEARING_TIME) -> float:
    """The horizon safety needs [s]: one decision step, a full stop from the speed limit, the clearing of an area.

    A plan drives its candidate for ``dt`` and then brakes; the horizon must see it to the standstill
    (``dt + v_max / b``) and see a vehicle that is in or committed to the conflict area in front of it until
    that vehicle has cleared it (``clearing``).
    """
    return dt + speed_max / braking + clearing


@dataclass(frozen=True)
class InspectorConfig:
    """Settings of the safety inspector (the module docstring and docs/safety.md give each one's role).

    :param horizon: prediction horizon [s] (default: :func:`default_horizon` of the defaults, 8 s)
    :param dt: decision step [s]
    :param frame: simulation frame [s]: predictions and conflict checks run at every frame
    :param candidates: the CAV action set A_i, normalised to [-1, 1]; full braking (-1) is always added
    :param acc_range: accelerations [m/s^2] of the normalised actions -1 and +1 (-1 = full braking)
    :param speed_max: the CAVs' speed limit [m/s]
    :param margin: safety margin of the two-circle conflict test [m]
    :param standing_margin: the margin against a vehicle at rest over the whole horizon [m]: an HV or crashed
        vehicle in both bounds, a CAV whose plan (as the inspected CAV sees it) stands. ``margin`` absorbs errors
        in predicted motion, and such a vehicle has none; a CAV may pass it closer (an HV waiting at its stop
        line beside a turn)
    :param fallback: plans brake after their first decision step (``False``: the candidate is held)
    :param committed_first: inspect committed CAVs before the others
    :param hv_braking: an HV may brake at its braking limit at any time: it is anywhere between that braking and
        its prediction (``False``: at its prediction)
    :param lower_ranked: how a CAV sees the CAVs not inspected yet: ``"yield"`` (full braking), ``"proposed"``
        (their policy's action, then braking if ``fallback``) or ``"ignore"``
    :param reservation: a CAV's way out must stop before the conflict areas other CAVs have reserved
        (:func:`reserved_limit`; needs ``fallback``: a held candidate never stops)
    :param hv_commitment: a CAV's way out must stop before its conflict areas with HVs committed to them
        (``Scene.hv_entries``; needs ``fallback``)
    :param release_speed: a CAV slower than this [m/s], now and at the end of its step under a*, goes with the
        largest safe and admissible candidate (the release rule; 0 turns it off)
    :param wait_outside: with ``reservation``, a CAV outside the box whose path has an area with a CAV in it
        waits before its first area (:func:`reserved_limit`). Off: tried on the standstill benchmark and not
        adopted (docs/safety.md, "What is left in the box")
    :param go_plans: a CAV's way out may also be a *go plan*: the candidate for one step, then full throttle
        until it has left the junction box (``Scene.box_exit``), then full braking. It never stands in a conflict
        area, so the reservations and the HVs' commitments do not limit it; a CAV that executes one is *going*,
        and at the next decision it is inspected first, seen by the others on its go plan (``inspect``'s
        ``going``), and drives it on (a* is full throttle while that is safe) until it is out of the box. Go
        plans are checked against the HVs driving on whether they yield now or not, and every CAV counts every
        vehicle on the road (``inspect``'s ``visible`` is not used). Needs ``fallback``
    """

    horizon: float = 8.0
    dt: float = 0.5
    frame: float = 0.1
    candidates: tuple[float, ...] = field(default_factory=lambda: tuple(np.linspace(-1.0, 1.0, 9).tolist()))
    acc_range: tuple[float, float] = (-3.0, 3.0)
    speed_max: float = 12.0
    margin: float = DEFAULT_MARGIN
    standing_margin: float = STANDING_MARGIN
    fallback: bool = True
    committed_first: bool = True
    hv_braking: bool = True
    lower_ranked: LowerRanked = "yield"
    reservation: bool = True
    hv_commitment: bool = True
    release_speed: float = RELEASE_SPEED
    wait_outside: bool = False
    go_plans: bool = True

    def __post_init__(self) -> None:
        if not (self.frame > 0 and self.dt >= self.frame and self.horizon >= self.dt):
            raise ValueError(f"InspectorConfig: need frame > 0, dt >= frame and horizon >= dt, got frame={self.frame},"
                             f" dt={self.dt}, horizon={self.horizon}")
        if abs(self.dt / self.frame - round(self.dt / self.frame)) > 1e-6:
            raise ValueError(f"InspectorConfig: dt={self.dt} must be a whole number of frames of {self.frame} s")
        if self.lower_ranked not in ("yield", "proposed", "ignore"):
            raise ValueError(f"InspectorConfig.lower_ranked: unknown value {self.lower_ranked!r}; "
                             "use 'yield', 'proposed' or 'ignore'")
        if not self.candidates or max(abs(c) for c in self.candidates) > 1.0:
            raise ValueError(f"InspectorConfig.candidates must be actions in [-1, 1], got {self.candidates}")
        for rule in ("reservation", "hv_commitment", "go_plans"):
            if getattr(self, rule) and not self.fallback:
                raise ValueError(f"InspectorConfig: {rule}=True needs fallback=True (the rule is about where a "
                                 "plan's way out stops; a held candidate never stops)")
        if not self.release_speed >= 0:
            raise ValueError(f"InspectorConfig.release_speed must be >= 0 [m/s] (0: no release), got "
                             f"{self.release_speed}")
        if self.margin < 0 or self.standing_margin < 0:
            raise ValueError(f"InspectorConfig: margin and standing_margin must be >= 0, got {self.margin} and "
                             f"{self.standing_margin}")
        if self.acc_range[0] >= 0 or self.acc_range[1] <= 0:
            raise ValueError(f"InspectorConfig.acc_range must be (braking < 0, acceleration > 0), got {self.acc_range}")

    @classmethod
    def preset(cls, name: str, **values: Any) -> InspectorConfig:
        """A named setting: ``"default"`` (horizon from :func:`default_horizon`) or ``"paper"`` (T = 5 steps).

        :param name: one of :data:`PRESETS`
        :param values: the env-derived fields (``dt``, ``frame``, ``acc_range``, ``speed_max``) and any override
        """
        if name not in PRESETS:
            raise ValueError(f"unknown inspector preset {name!r}; known: {', '.join(PRESETS)}")
        base = cls(**{k: v for k, v in values.items() if k != "horizon"})
        if name == "paper":
            base = replace(base, horizon=PAPER_STEPS * base.dt, fallback=False, committed_first=False,
                           hv_braking=False, reservation=False, hv_commitment=False, release_speed=0.0,
                           standing_margin=base.margin, go_plans=False)
        else:
            base = replace(base, horizon=default_horizon(base.speed_max, base.braking, base.dt))
        return replace(base, **values) if "horizon" in values else base

    @cached_property
    def action_set(self) -> np.ndarray:
        """A_i: the candidates and full braking (and full throttle, with go plans: the going CAVs' way out), sorted,
        each once."""
        return np.unique(np.append(np.asarray(self.candidates, dtype=float), [-1.0, 1.0] if self.go_plans else -1.0))

    @property
    def braking(self) -> float:
        """Full braking [m/s^2] (> 0), the action -1."""
        return -self.acc_range[0]

    @property
    def throttle(self) -> float:
        """Full throttle [m/s^2] (> 0), the action +1: the go plans' acceleration."""
        return self.acc_range[1]

    @property
    def frames_per_step(self) -> int:
        """Simulation frames per decision step."""
        return round(self.dt / self.frame)

    @property
    def frames(self) -> int:
        """Predicted frames."""
        return round(self.horizon / self.frame)

    def to_acceleration(self, action: np.ndarray) -> np.ndarray:
        """Map normalised actions in [-1, 1] linearly to accelerations [m/s^2]."""
        lo, hi = self.acc_range
        return lo + (np.asarray(action, dtype=float) + 1.0) * (hi - lo) / 2.0


@dataclass
class InspectionResult:
    """What the inspector decided, per CAV (in the order of the input ``actions``).

    :param actions: (N_cav,) executed actions a* (the policy's action where not corrected)
    :param corrected: (N_cav,) True where a* replaced the policy's action
    :param rank: (N_cav,) the inspection order, 0 = first (the prior's rank after the committed CAVs)
    :param committed: (N_cav,) could no longer stop before a conflict area with another CAV
    :param ci_before: (N_cav,) CI_i under the policy's action
    :param ci_after: (N_cav,) CI_i under the executed action
    :param plans: (N_cav, T, 2) planned centre positions at the end of each decision step under a*
    :param blockers: per CAV, the scene rows of the vehicles its policy's action has conflict points with
        (empty where none, or where the CAV was not inspected: ``until``, ``received``)
    :param released: (N_cav,) True where the release rule made a waiting CAV go (default: none)
    :param going: (N_cav,) True where the executed action's way out is a go plan (``go_plans``; default: none):
        the ``going`` of the next decision, if a* is executed
    """

    actions: np.ndarray
    corrected: np.ndarray
    rank: np.ndarray
    committed: np.ndarray
    ci_before: np.ndarray
    ci_after: np.ndarray
    plans: np.ndarray
    blockers: list[np.ndarray] = field(default_factory=list)
    released: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    going: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def committed_cavs(scene: Scene, braking: float) -> np.ndarray:
    """(N_cav,) whether each CAV is inside, or can no longer stop before, a conflict area with another CAV."""
    reach = np.array([stopping_distance(float(v), braking) for v in scene.speed[scene.cav_rows]])
    entries = scene.cav_entries
    return ((entries <= 0.0) | (entries < reach[:, None])).any(axis=1) if entries.size else np.zeros(0, dtype=bool)


def inspection_order(order: np.ndarray, committed: np.ndarray) -> np.ndarray:
    """The prior's ``order`` with the committed CAVs moved before the others (each group in the prior's order)."""
    order = np.asarray(order, dtype=int)
    return np.concatenate([order[committed[order]], order[~committed[order]]])


def reserved_limit(entries: np.ndarray, stops: np.ndarray, i: int, own_stop: float, ds: float = 0.0,
                   wait_outside: bool = False) -> float:
    """How far CAV i's way out may go [m]: to its first conflict area with a CAV already in the box.

    CAV j is *in the box* when it is inside a conflict area with any CAV (``entries[j, k] <= 0``) or its plan,
    as i sees it, stops past its entry to one (``stops[j] > entries[j, k]``). Such a CAV holds every
    conflict area of its path: i's way out must stop before its own entry to its area with j. So a CAV that
    enters the box never stands on the path of one that was there first, and the first in is never held up
    by another CAV. An area i is inside, or can no longer stop before (its full braking, ``own_stop``, passes
    the entry), sets no limit: i is in the box too.

    The entries are route samples ``ds`` apart (the first whose footprint overlaps), so an area may begin up to
    ``ds`` before its entry and the sampling moves with the vehicle: the limit is one sample before the entry,
    and i's braking counts as past an entry only one sample beyond it. Without that slack a CAV waiting in
    front of a held area read, after one resampling, as past it, and entered the box behind the CAV in it.

    :param entries: (N_cav, N_cav) ``Scene.cav_entries``: CAV a's distance to its conflict area with CAV b [m]
        (0 inside, ``inf`` none)
    :param stops: (N_cav,) where each CAV's plan, as i sees it, comes to a stop [m along its route]
    :param i: the CAV being inspected
    :param own_stop: where i's full braking stops [m along its route]
    :param ds: the sampling step of the routes the entries were found on [m]
    :param wait_outside: a CAV not in the box yet whose path has an area with a CAV in the box stops before its
        *first* area (the nearest it can still stop before), not only before its area with that CAV: it enters
        the box only when no CAV in it can be waiting on its path. Without it, a CAV could enter its first area
        (with a CAV outside the box), stand there before its area with the CAV in the box, and close a ring of
        CAVs each standing in the next one's path (docs/safety.md, 30000131)
    """
    in_box = ((np.asarray(stops)[:, None] > entries) | (entries <= 0.0)).any(axis=1)  # (a standing CAV inside)
    holds = in_box & np.isfinite(entries[:, i])
    holds[i] = False
    own = entries[i]
    # (short-circuit: i outside the box, inside no area and past none of their entries for good, is tested last)
    if wait_outside and holds.any() and not ((own <= 0.0) | (np.isfinite(own) & (own + ds < own_stop))).any():
        return stop_limit(own, own_stop, ds)
    return stop_limit(np.where(holds, own, math.inf), own_stop, ds)


def stop_limit(entries: np.ndarray, own_stop: float, ds: float = 0.0) -> float:
    """How far a CAV's way out may go [m] to stop before the conflict areas ``entries`` metres ahead of it.

    One sample (``ds``) before the nearest area it can still stop before; an area it is inside (entry <= 0), or
    whose entry its full braking (``own_stop``) passes by more than a sample, sets no limit (:func:`reserved_limit`
    gives the reason for the slack). ``inf`` entries are no areas.
    """
    entries = np.asarray(entries, dtype=float)
    ahead = np.isfinite(entries) & (entries > 0.0) & (entries + ds >= own_stop)
    return float(entries[ahead].min() - ds) if ahead.any() else math.inf


def conflict_distance(fallback_separation: np.ndarray, radius_sum: np.ndarray,
                      margin: float | np.ndarray) -> np.ndarray:
    """(M,) the distance a CAV's footprints must keep from each other vehicle's over the horizon [m].

    ``r_i + r_m + margin``, unless the CAV's full braking already comes closer to vehicle m than that: the margin
    absorbs prediction errors, so a pair can drift into it, and the requirement is then what braking keeps (no
    closer than that), down to ``r_i + r_m`` (footprints touching).

    :param fallback_separation: (M, T) :func:`~sb3_magaddpg.safety.conflict.separations` of the CAV's full braking
    :param radius_sum: (M,) ``r_i + r_m``
    :param margin: the safety margin [m], one for all or (M,) one per vehicle
    """
    closest = fallback_separation.min(axis=1) if fallback_separation.shape[1] else np.full(radius_sum.shape, np.inf)
    return np.minimum(radius_sum + margin, np.maximum(radius_sum, closest - 1e-6))


def inspect(actions: np.ndarray, order: np.ndarray, scene: Scene, config: InspectorConfig | None = None,
            visible: np.ndarray | None = None, until: int | None = None,
            received: dict[int, np.ndarray] | None = None, going: np.ndarray | None = None) -> InspectionResult:
    """Correct the CAVs' actions in priority order (paper Algorithm 2; the module docstring maps the lines).

    :param actions: (N_cav,) the policy's normalised actions a, in the order of ``scene.cav_rows``
    :param order: (N_cav,) the game prior's order (indices into ``actions``), highest priority first
    :param scene: every vehicle on the road
    :param config: the inspector's settings
    :param visible: optional (N_cav, N) bool, the HVs each CAV perceives (its N_i); default all. CAVs share
        their plans by V2V and crashed vehicles are always counted.
    :param until: one CAV's part only (each CAV in its own process, ``sb3_magaddpg.deploy``): the inspection stops
        once CAV ``until`` is decided; the CAVs after it keep their actions
    :param received: the final plans of CAVs inspected before ``until``, as their V2V messages give them (CAV
        index -> (frames,) travel of the executed action's plan): taken as they are instead of inspected
    :param going: (N_cav,) the CAVs whose executed way out at the last decision was a go plan
        (``InspectionResult.going``; default none; ``go_plans`` only): inspected first with the committed CAVs,
        and seen by the others on their go plan until inspected
    """
    config = InspectorConfig() if config is None else config
    actions = np.asarray(actions, dtype=float).reshape(-1)
    order = np.asarray(order, dtype=int).reshape(-1)
    n_cav = scene.n_cav
    if actions.shape[0] != n_cav or sorted(order.tolist()) != list(range(n_cav)):
        raise ValueError(f"inspect: {actions.shape[0]} actions and order {order.tolist()} for {n_cav} CAVs "
                         "(one action per CAV, order a permutation)")
    if not np.all(np.isfinite(actions)):
        raise ValueError(f"inspect: actions must be finite, got {actions.tolist()}")
    k, fps = config.frames, config.frames_per_step
    cav_rows = scene.cav_rows
    committed = committed_cavs(scene, config.braking)
    going_in = np.zeros(n_cav, dtype=bool)
    if config.go_plans and going is not None:
        going_in = np.asarray(going, dtype=bool).reshape(n_cav)
    if config.committed_first:
        order = inspection_order(order, committed | going_in)
    go_until = scene.box_exit if config.go_plans else np.zeros(n_cav)  # where the go plans brake
    go_possible = go_until > 0.0  # (a go plan of a CAV out of the box is its braking plan)

    def plans(i: int | slice | np.ndarray, normalised: np.ndarray, go: bool | np.ndarray = False) -> np.ndarray:
        """Travel (R, C, K) of CAVs ``i`` under plans of ``normalised`` (R, C): braking plans, or go plans
        where ``go``."""
        rows = cav_rows[i].reshape(-1)
        return plan_travel(scene.speed[rows], config.to_acceleration(normalised).reshape(rows.size, -1),
                           config.braking, config.speed_max, config.frame, k, fps, config.fallback,
                           np.where(go, go_until[i], 0.0), config.throttle)

    # lines 3-4 for the policy's actions (clipped for the prediction only), and every CAV's full braking
    proposed = np.clip(actions, -1.0, 1.0)
    travel = plans(slice(None), np.stack([proposed, np.full(n_cav, -1.0)], axis=1))
    # lines 8-9: the HVs (behind the CAVs' proposals) and crashed vehicles; an HV anywhere between that
    # prediction and its hardest braking from now on (hv_braking)
    rows = np.flatnonzero((scene.kind == HV) | (scene.kind == STATIC))
    hvs = rows[scene.kind[rows] == HV]

    def bounds(yielding: bool) -> tuple[np.ndarray, np.ndarray]:
        """(N, K) each row's travel in the slowest and the fastest case (the HVs yielding or not)."""
        upper = predict_traffic(scene, travel[:, 0], config.frame, k, yielding)  # every row
        lower = upper.copy()
        if config.hv_braking:
            lower[hvs] = np.minimum(braking_travel(scene.speed[hvs], scene.accel_bound[hvs], config.frame, k),
                                    upper[hvs])
        return lower, upper

    lower, upper = bounds(True)
    # the go plans pass in front of the HVs: an HV yielding now may stop yielding as the road's rule reads the pair
    # again, so they are checked against the HVs driving on as if no one had the right of way over them
    go_bounds = bounds(False) if config.go_plans else (lower, upper)
    radius, reach = circle_radius(scene.length, scene.width), scene.length / 4.0
    # a go plan commits a CAV to crossing in front of traffic it can no longer stop for: with go plans every CAV
    # counts every vehicle on the road (the junction seen whole, as by a roadside unit), not only its own N_i
    everyone = visible is None or config.go_plans
    seen = np.ones((n_cav, rows.size), dtype=bool) if everyone else np.asarray(visible, bool)[:, rows]
    seen |= scene.kind[rows] == STATIC
    # a vehicle at rest over the whole horizon, in both bounds, has no motion to mispredict (standing_margin);
    # a CAV, when its plan as i sees it stands
    standing = upper[rows].max(axis=1, initial=0.0) <= 0.0
    go_standing = go_bounds[1][rows].max(axis=1, initial=0.0) <= 0.0

    executed = actions.copy()
    final = travel[:, 1].copy()  # each CAV's plan as the others see it: full braking until it is inspected
    if config.lower_ranked == "proposed":
        final = travel[:, 0].copy()
    if going_in.any():  # a going CAV's way out is its go plan, full throttle on: its continuation
        final[going_in] = plans(np.flatnonzero(going_in), np.ones((int(going_in.sum()), 1)), True)[:, 0]
    going_out = np.zeros(n_cav, dtype=bool)
    decided = np.zeros(n_cav, dtype=bool)
    ci_before, ci_after = np.zeros(n_cav, dtype=int), np.zeros(n_cav, dtype=int)
    blockers = [np.zeros(0, dtype=int) for _ in range(n_cav)]
    released = np.zeros(n_cav, dtype=bool)
    for i in order:  # line 1
        if received is not None and i in received:  # a higher-ranked CAV's final plan, received by V2V
            final[i], decided[i] = received[i], True
            continue
        # the HVs it perceives and the vehicle ahead of it; the queue following it on its lanes brakes behind it
        # (their IDM): the rear is theirs to keep. The whole queue: the HVs further back are predicted behind
        # the ones ahead of them, which follow CAV i's proposal, and would drive into a CAV that brakes instead
        ahead = rows == scene.leader[cav_rows[i]]
        counted = (seen[i] | ahead) & ~scene.queued_behind(cav_rows[i])[rows]
        cavs = [j for j in range(n_cav) if j != i and (decided[j] or config.lower_ranked != "ignore")]
        other_rows = np.concatenate([rows[counted], cav_rows[cavs]])
        radius_sum = radius[cav_rows[i]] + radius[other_rows]
        cav_at_rest = final[cavs].max(axis=1, initial=0.0) <= 0.0
        kinds = (False, True) if go_possible[i] else (False,)  # braking plans, and go plans before the box exit
        others, margins = [], []  # per kind: the go plans' with the HVs not yielding
        for go in kinds:
            low_hv, high_hv, at_rest_hv = (*go_bounds, go_standing) if go else (lower, upper, standing)
            margins.append(np.where(np.concatenate([at_rest_hv[counted], cav_at_rest]), config.standing_margin,
                                    config.margin))
            others.append((np.ascontiguousarray(scene.path_xy[other_rows]),
                           np.concatenate([low_hv[rows[counted]], final[cavs]]),
                           np.concatenate([high_hv[rows[counted]], final[cavs]]), reach[other_rows],
                           radius_sum + margins[-1], scene.distances[0], scene.ds, fps))
        # line 10 for a and, in the same pass, for every candidate a' (row 0: a; row 1: full braking, the
        # smallest of A_i). With go plans (go_plans, a CAV not out of the box yet) the same candidates again, with
        # full throttle out of the box as the way out (rows C..); they never stand in an area, so no reservation
        # limits them
        candidates = np.concatenate([[proposed[i]], config.action_set])
        n_c = candidates.size
        own_path, own_reach = np.ascontiguousarray(scene.path_xy[cav_rows[i]]), reach[cav_rows[i]]
        travels = [plans(np.array([i]), candidates, go)[0] for go in kinds]
        separation = [separations(own_path, travel_k, own_reach, *others[go]) for travel_k, go in zip(travels, kinds,
                                                                                                      strict=True)]
        # the way out, the plan the others checked theirs against (full braking, or full throttle out of the box
        # for a going CAV): the margin is relaxed to what it keeps (conflict_distance)
        way_out = 2 * n_c - 1 if going_in[i] and go_possible[i] else 1
        threshold = [conflict_distance(separation[way_out // n_c][way_out % n_c], radius_sum, margins[go])
                     for go in kinds]
        points = [conflict_points(sep, thr) for sep, thr in zip(separation, threshold, strict=True)]  # (C, M, T)
        blockers[i] = other_rows[points[0][0].any(axis=1)]
        ci = np.concatenate([pts.sum(axis=(1, 2)) for pts in points])
        own_travel, is_go = np.concatenate(travels), np.repeat(kinds, n_c)
        candidates = np.tile(candidates, len(kinds))
        ci_before[i] = ci_after[i] = ci[0]
        final[i] = own_travel[0]
        limit = math.inf  # the reservations: where the way out must stop, before the areas others hold
        if config.reservation and n_cav > 1:
            limit = reserved_limit(scene.cav_entries, final[:, -1], int(i), own_travel[1, -1], scene.ds,
                                   config.wait_outside)
        if config.hv_commitment:
            limit = min(limit, stop_limit(scene.hv_entries[i, rows[counted]], own_travel[1, -1], scene.ds))
        reserved = (own_travel[:, -1] <= limit) | is_go
        reserved[1] = True  # full braking, whatever the sampling slack
        # a reservation never costs safety: where no admissible candidate is safe, every candidate is admissible
        admissible = reserved if (reserved & (ci == 0)).any() else np.ones(candidates.size, dtype=bool)
        passing = [r for r in (0, n_c)[: len(kinds)] if ci[r] == 0 and admissible[r]]
        best = passing[0] if passing else None  # a passes (on its braking plan where that is safe)
        if way_out >= n_c and ci[way_out] == 0:  # a going CAV drives its go plan on until it is out of the box
            best = way_out  # (it entered without the reservations: it must not come to stand in an area)
            executed[i] = candidates[best]
        if best is None:  # lines 11-13: a* = argmax SED among the admissible candidates
            if (ci[admissible] == 0).any():  # the safe candidate closest to a (a braking plan before a go plan)
                sed = np.where(admissible, safety_enhancement_degree(ci[0], ci), -np.inf)
                best = best_candidate(candidates, sed, candidates[0])
            else:  # none is safe (a prediction error broke the way out): the proper response, the way out
                best = way_out
            executed[i] = candidates[best]
        ci_after[i], final[i], going_out[i] = ci[best], own_travel[best], is_go[best]
        # the release: a waiting CAV goes with the largest safe, admissible candidate, if that is more than a*
        speed = scene.speed[cav_rows[i]]
        after = speed + float(config.to_acceleration(min(max(executed[i], -1.0), 1.0))) * config.dt
        speeds_up = (candidates > executed[i]) & (config.to_acceleration(candidates) > 0)
        go = np.flatnonzero(reserved & (ci == 0) & speeds_up)
        if speed < config.release_speed and after < config.release_speed and go.size:
            best = int(go[np.argmax(candidates[go])])
            executed[i], ci_after[i], final[i], released[i] = candidates[best], ci[best], own_travel[best], True
            going_out[i] = is_go[best]
        decided[i] = True
        if i == until:
            break

    corrected = executed != actions
    rank = np.empty(n_cav, dtype=int)
    rank[order] = np.arange(n_cav)
    ends = plans(slice(None), np.clip(executed, -1, 1)[:, None], going_out)[:, 0, fps - 1 :: fps]
    plans_xy = route_positions(scene, cav_rows, ends)  # (N_cav, T, 2) at the end of each decision step
    return InspectionResult(executed, corrected, rank, committed, ci_before, ci_after, plans_xy, blockers, released,
                            going_out)


__all__ = ["CLEARING_TIME", "PAPER_STEPS", "PRESETS", "RELEASE_SPEED", "STANDING_MARGIN", "InspectionResult",
           "InspectorConfig", "committed_cavs", "conflict_distance", "default_horizon", "inspect", "inspection_order",
           "reserved_limit", "stop_limit"]
