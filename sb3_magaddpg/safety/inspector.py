"""Level-k priority-based safety inspector (paper Algorithm 2), pure numpy.

Inputs per env step (array contract; N vehicles on the road, N_cav of them CAVs, P path points):

- ``actions (N_cav,)``: the policy's actions, normalised to [-1, 1]; ``acc_range`` maps them
  linearly to accelerations in m/s^2 (as highway-env's ContinuousAction).
- ``cav_index (N_cav,)``: the scene rows of the CAVs, in the order of ``actions``.
- ``order (N_cav,)``: priority order from :func:`~sb3_magaddpg.safety.game_prior.level_rank`,
  indices into ``actions``, highest priority (processed first) first.
- ``scene``: a :class:`Scene` with one row per vehicle (CAVs and HVs): path ahead, speed, size,
  IDM parameters and leader (the latter two are read for HV rows only).

Procedure, for CAV i in rank order (Alg. 2 lines 1-15):

1. Predict its trajectory T steps ahead under its policy action a and under every candidate a'
   of its action set (all CAVs and all candidates at once, :mod:`~sb3_magaddpg.safety.prediction`).
2. Others' trajectories: HVs by IDM along their paths (leader at constant speed, so the HVs do not
   depend on any CAV action); higher-ranked CAVs by their final (possibly corrected) plans, sent by
   V2V; lower-ranked CAVs, not yet inspected, according to ``lower_ranked``:
   ``"yield"`` (default): their most cautious candidate (full braking), since under the level-k
   prior they give way; what remains is what they could not avoid anyway;
   ``"proposed"``: their policy's action (Alg. 2 read literally; the higher-ranked CAV may then
   yield to a lower-ranked one); ``"ignore"``: not counted.
3. CI_i(a') = number of conflict points (pair, step) between CAV i and those vehicles
   (:mod:`~sb3_magaddpg.safety.conflict`). Pairs not involving CAV i are the same for every a'
   and cancel in SED, so they are not computed.
4. CI_i(a) == 0: a passes unchanged. Otherwise a* = argmax SED(a, a') = CI_i(a) - CI_i(a') over
   the candidates, which include a itself (SED = 0): a is replaced only by a strictly safer
   candidate; ties go to the candidate closest to a, then to the lower acceleration.

Default candidate set: ``np.linspace(-1, 1, 9)`` (steps of 0.25, i.e. 1.25 m/s^2 for the
default ``acc_range`` of +-5 m/s^2), plus the policy's own action.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from sb3_magaddpg.safety.conflict import (
    DEFAULT_LENGTH,
    DEFAULT_MARGIN,
    DEFAULT_WIDTH,
    _in_conflict,
    _per_step,
    best_candidate,
    circle_radius,
    pair_conflicts,
    safety_enhancement_degree,
    vehicle_circles,
)
from sb3_magaddpg.safety.prediction import (
    IDMParams,
    path_points,
    rollout_constant_accel,
    rollout_idm,
    uniform_step,
)

LowerRanked = Literal["yield", "proposed", "ignore"]
Boundary = Literal["exact", "cells"]


@dataclass
class Scene:
    """Every vehicle on the road at the current step, one row each (CAVs and HVs alike).

    :param path_xy: (N, P, 2) path ahead along the lane centre line; point 0 = current position [m]
    :param path_s: (N, P) cumulative arc length, starting at 0, non-decreasing (pad by repetition)
    :param speed: (N,) current speeds [m/s]
    :param length: (N,) vehicle lengths [m], default 5
    :param width: (N,) vehicle widths [m], default 2
    :param idm: IDM parameters, arrays of shape (N,) (HV rows only are read), default highway-env's
    :param leader_gap: (N,) centre-to-centre gap along the path to the leader [m], ``np.inf`` if none
    :param leader_speed: (N,) leader speeds [m/s]
    :param ids: (N,) vehicle identities (for diagnostics; default ``arange(N)``)

    ``step`` (set on construction) is the paths' common sampling step when every row of ``path_s``
    is ``0, ds, 2 ds...`` (as the env's), else None; interpolation then skips its segment search.
    """

    path_xy: np.ndarray
    path_s: np.ndarray
    speed: np.ndarray
    length: np.ndarray | None = None
    width: np.ndarray | None = None
    idm: IDMParams | None = None
    leader_gap: np.ndarray | None = None
    leader_speed: np.ndarray | None = None
    ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.path_xy = np.asarray(self.path_xy, dtype=float)
        self.path_s = np.asarray(self.path_s, dtype=float)
        self.speed = np.asarray(self.speed, dtype=float).reshape(-1)
        n = self.speed.shape[0]
        if self.path_xy.ndim != 3 or self.path_xy.shape[0] != n or self.path_xy.shape[2] != 2:
            raise ValueError(f"path_xy must be (N={n}, P, 2), got {self.path_xy.shape}")
        if self.path_s.shape != self.path_xy.shape[:2]:
            raise ValueError(f"path_s must be {self.path_xy.shape[:2]}, got {self.path_s.shape}")

        def column(x: np.ndarray | None, default: float) -> np.ndarray:
            return np.full(n, default) if x is None else np.broadcast_to(np.asarray(x, dtype=float), (n,))

        self.length = column(self.length, DEFAULT_LENGTH)
        self.width = column(self.width, DEFAULT_WIDTH)
        self.leader_gap = column(self.leader_gap, np.inf)
        self.leader_speed = column(self.leader_speed, 0.0)
        self.idm = (
            IDMParams.default(n) if self.idm is None else IDMParams(*(column(x, 0.0) for x in self.idm))
        )
        self.ids = np.arange(n) if self.ids is None else np.asarray(self.ids).reshape(n)
        self.step = uniform_step(self.path_s)

    @property
    def n_vehicles(self) -> int:
        """N, the number of vehicles."""
        return int(self.speed.shape[0])


@dataclass(frozen=True)
class InspectorConfig:
    """Settings of the safety inspector (see the module docstring and docs/safety.md).

    :param horizon: T, predicted policy steps
    :param dt: policy step [s] (horizon * dt seconds are predicted)
    :param substeps: integration and conflict-check samples per policy step (simulation frames per
        policy step, e.g. 7 for 15 Hz simulation and a 7/15 s policy step)
    :param candidates: the CAV action set A_i, normalised to [-1, 1]
    :param acc_range: accelerations [m/s^2] of the normalised actions -1 and +1
    :param speed_max: speed upper bound of every vehicle in the prediction [m/s]
    :param idm_accel_bound: HV IDM acceleration bound [m/s^2]
    :param margin: safety margin of the two-circle conflict test [m]
    :param lower_ranked: how a CAV sees the CAVs ranked below it ("yield", "proposed" or "ignore")
    :param cull: skip the vehicle pairs that ``may_conflict`` proves cannot conflict (same result;
        ``False`` computes every pair, the reference of the tests)
    :param boundary: the route-table inspector's test of a pair within one 0.5 m cell of the conflict
        distance: ``"exact"`` (the two-circle test on the interpolated positions) or ``"cells"`` (on both
        positions rounded to their cells: cheaper, the conflict distance then holds to +-0.5 m); the
        path inspector always tests exactly
    """

    horizon: int = 5
    dt: float = 0.5
    substeps: int = 5
    candidates: tuple[float, ...] = field(default_factory=lambda: tuple(np.linspace(-1.0, 1.0, 9)))
    acc_range: tuple[float, float] = (-5.0, 5.0)
    speed_max: float = 40.0
    idm_accel_bound: float = 6.0
    margin: float = DEFAULT_MARGIN
    lower_ranked: LowerRanked = "yield"
    cull: bool = True
    boundary: Boundary = "exact"

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.substeps < 1 or self.dt <= 0:
            raise ValueError("InspectorConfig: horizon and substeps must be >= 1 and dt > 0")
        if self.lower_ranked not in ("yield", "proposed", "ignore"):
            raise ValueError(f"InspectorConfig.lower_ranked: unknown value {self.lower_ranked!r}")
        if self.boundary not in ("exact", "cells"):
            raise ValueError(f"InspectorConfig.boundary: unknown value {self.boundary!r} (use 'exact' or 'cells')")
        if not self.candidates or max(abs(c) for c in self.candidates) > 1.0:
            raise ValueError("InspectorConfig.candidates must be a non-empty set of actions in [-1, 1]")

    def to_acceleration(self, action: np.ndarray) -> np.ndarray:
        """Map normalised actions in [-1, 1] linearly to accelerations [m/s^2]."""
        lo, hi = self.acc_range
        return lo + (np.asarray(action, dtype=float) + 1.0) * (hi - lo) / 2.0


class InspectionResult:
    """What the inspector decided, per CAV (all arrays in the order of the input ``actions``).

    :param actions: (N_cav,) executed actions a* (the policy's action where not corrected)
    :param corrected: (N_cav,) True where a* differs from the policy's action
    :param rank: (N_cav,) priority rank, 0 = highest (inspected first)
    :param ci_before: (N_cav,) CI_i under the policy's action
    :param ci_after: (N_cav,) CI_i under the executed action
    :param plans: (N_cav, T, 2) planned centre positions at the end of each policy step under a*, or a
        function returning them (computed on first access: the wrapper itself never reads them)
    """

    __slots__ = ("_plans", "actions", "ci_after", "ci_before", "corrected", "rank")

    def __init__(self, actions: np.ndarray, corrected: np.ndarray, rank: np.ndarray, ci_before: np.ndarray,
                 ci_after: np.ndarray, plans: np.ndarray | Callable[[], np.ndarray]) -> None:
        self.actions, self.corrected, self.rank = actions, corrected, rank
        self.ci_before, self.ci_after = ci_before, ci_after
        self._plans = plans

    @property
    def plans(self) -> np.ndarray:
        """(N_cav, T, 2) planned centre positions at the end of each policy step under a*."""
        if callable(self._plans):
            self._plans = self._plans()
        return self._plans

    def __repr__(self) -> str:
        return (f"InspectionResult(actions={self.actions!r}, corrected={self.corrected!r}, rank={self.rank!r}, "
                f"ci_before={self.ci_before!r}, ci_after={self.ci_after!r})")


def predict_cav_circles(
    scene: Scene, cav_index: np.ndarray, candidates: np.ndarray, config: InspectorConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Arc lengths and footprint circles of every CAV under every candidate.

    :param scene: the scene
    :param cav_index: (N_cav,) CAV rows
    :param candidates: (N_cav, C) normalised candidate actions per CAV
    :param config: inspector settings
    :return: s (N_cav, C, K) and circles (N_cav, C, K, 2, 2), K = horizon * substeps
    """
    s = rollout_constant_accel(
        scene.speed[cav_index][:, None],
        config.to_acceleration(candidates),
        config.dt,
        config.horizon,
        config.substeps,
        config.speed_max,
    )
    circles = vehicle_circles(scene.path_xy[cav_index], scene.path_s[cav_index], s, scene.length[cav_index],
                              scene.step)
    return s, circles


def predict_hv_circles(scene: Scene, hv_index: np.ndarray, config: InspectorConfig) -> np.ndarray:
    """Footprint circles (N_hv, K, 2, 2) of the HVs predicted by IDM along their paths."""
    idm = scene.idm.take(hv_index)
    s = rollout_idm(
        scene.speed[hv_index],
        idm,
        scene.leader_gap[hv_index],
        scene.leader_speed[hv_index],
        config.dt,
        config.horizon,
        config.substeps,
        config.speed_max,
        config.idm_accel_bound,
    )
    return vehicle_circles(scene.path_xy[hv_index], scene.path_s[hv_index], s, scene.length[hv_index], scene.step)


def may_conflict(
    scene: Scene, rows_a: np.ndarray, reach_a: np.ndarray, rows_b: np.ndarray, reach_b: np.ndarray,
    margin: float = DEFAULT_MARGIN,
) -> np.ndarray:
    """Conservative pre-check: (A, B) False where vehicles a and b cannot conflict within the horizon.

    Vehicle a's centre stays on its path within arc lengths [0, reach_a]; its circles within L/4 of it.
    The pair can only conflict if those swept path pieces come within ``r_a + r_b + margin`` plus the
    circle offsets, the path sampling steps and any extension past the path's end.

    :param scene: the scene
    :param rows_a: (A,) scene rows
    :param reach_a: (A,) upper bounds of the arc length travelled over the horizon [m]
    :param rows_b: (B,) scene rows
    :param reach_b: (B,) upper bounds of the arc length travelled [m]
    :param margin: the conflict margin [m]
    """
    def side(rows: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        path_s = scene.path_s[rows]
        step = np.diff(path_s, axis=1).max(axis=1, initial=0.0)
        mask = path_s <= (reach + step)[:, None]
        slack = scene.length[rows] / 4 + circle_radius(scene.length[rows], scene.width[rows]) + step
        return mask, slack + np.maximum(reach - path_s[:, -1], 0.0), scene.path_xy[rows]

    mask_a, slack_a, xy_a = side(rows_a, np.asarray(reach_a, dtype=float))
    mask_b, slack_b, xy_b = side(rows_b, np.asarray(reach_b, dtype=float))
    diff = xy_a[:, :, None, None, :] - xy_b[None, None]
    d2 = np.einsum("apbqk,apbqk->apbq", diff, diff)
    d2 = np.where(mask_a[:, :, None, None] & mask_b[None, None], d2, np.inf).min(axis=(1, 3))
    return d2 < (slack_a[:, None] + slack_b[None, :] + margin) ** 2


def inspect(
    actions: np.ndarray,
    cav_index: np.ndarray,
    order: np.ndarray,
    scene: Scene,
    config: InspectorConfig | None = None,
    visible: np.ndarray | None = None,
) -> InspectionResult:
    """Correct the CAVs' actions in priority order (paper Algorithm 2).

    :param actions: (N_cav,) the policy's normalised actions a
    :param cav_index: (N_cav,) scene rows of the CAVs
    :param order: (N_cav,) priority order (indices into ``actions``), highest first
    :param scene: every vehicle's state, path and model parameters
    :param config: inspector settings (defaults: T = 5, dt = 0.5 s, 5 sub-steps, 9 candidates)
    :param visible: optional (N_cav, N) bool, the HVs each CAV perceives (its N_i); CAV columns are
        ignored (CAVs share plans by V2V). Default: every HV counts.
    :return: executed actions and per-CAV diagnostics
    """
    config = InspectorConfig() if config is None else config
    actions = np.asarray(actions, dtype=float).reshape(-1)
    cav_index = np.asarray(cav_index, dtype=int).reshape(-1)
    order = np.asarray(order, dtype=int).reshape(-1)
    n_cav, n = actions.shape[0], scene.n_vehicles
    if cav_index.shape[0] != n_cav or sorted(order.tolist()) != list(range(n_cav)):
        raise ValueError("inspect: cav_index and order must have one entry per action, order a permutation")
    grid = np.asarray(config.candidates, dtype=float)
    # candidate 0 = the policy's action (clipped to the action range for the prediction only)
    candidates = np.concatenate(
        [np.clip(actions, -1.0, 1.0)[:, None], np.broadcast_to(grid, (n_cav, grid.size))], 1
    )
    s_cav = rollout_constant_accel(
        scene.speed[cav_index][:, None], config.to_acceleration(candidates), config.dt, config.horizon,
        config.substeps, config.speed_max,
    )  # (N_cav, C, K)
    rad = circle_radius(scene.length, scene.width)
    rad_cav = rad[cav_index]

    # Conservative cull (may_conflict): the pairs whose swept paths over the horizon never come close
    # cannot conflict under any candidate; they are not computed (their conflict points are 0).
    hv_index = np.setdiff1d(np.arange(n), cav_index)
    horizon_s = config.horizon * config.dt
    speed_hv = scene.speed[hv_index]
    hv_reach = np.minimum(
        speed_hv * horizon_s + 0.5 * config.idm_accel_bound * horizon_s**2,
        np.maximum(config.speed_max, speed_hv) * horizon_s,
    )
    cav_reach = s_cav[:, :, -1].max(axis=1)
    if config.cull:
        near = may_conflict(scene, cav_index, cav_reach, np.concatenate([cav_index, hv_index]),
                            np.concatenate([cav_reach, hv_reach]), config.margin)
    else:
        near = np.ones((n_cav, n_cav + hv_index.size), dtype=bool)
    near_cav = near[:, :n_cav] & ~np.eye(n_cav, dtype=bool)
    seen = near[:, n_cav:]
    if visible is not None:
        seen = seen & np.asarray(visible, bool)[:, hv_index]
    keep = seen.any(axis=0)
    hv_index, seen = hv_index[keep], seen[:, keep]
    circ_cav = None
    if hv_index.size or near_cav.any():
        circ_cav = vehicle_circles(scene.path_xy[cav_index], scene.path_s[cav_index], s_cav,
                                   scene.length[cav_index], scene.step)
    ci_hv = np.zeros((n_cav, candidates.shape[1]), dtype=int)
    if hv_index.size:
        circ_hv = predict_hv_circles(scene, hv_index, config)
        # the (CAV, HV) pairs left by the cull, all candidates at once: (pairs, C, T) conflict points
        pi, pj = np.nonzero(seen)
        threshold = (rad_cav[pi] + rad[hv_index][pj] + config.margin)[:, None]
        points = _per_step(_in_conflict(circ_cav[pi], circ_hv[pj][:, None], threshold), config.substeps)
        np.add.at(ci_hv, pi, points.sum(axis=2))

    cautious = np.argmin(candidates, axis=1)  # full braking, the "yield" assumption
    # CAV-CAV conflict points for the two plans another CAV usually has (its policy action, slot 0, and
    # its full braking, slot 1), all close pairs at once: table[i, c, j, slot]; other plans on demand.
    usual = np.stack([np.zeros(n_cav, dtype=int), cautious], axis=1)  # (N_cav, 2) candidate indices
    table = np.zeros((n_cav, candidates.shape[1], n_cav, 2), dtype=int)
    if near_cav.any():
        pi, pj = np.nonzero(near_cav)
        threshold = (rad_cav[pi] + rad_cav[pj] + config.margin)[:, None, None]
        plans_j = circ_cav[pj[:, None], usual[pj]]  # (pairs, 2, K, 2, 2)
        flags = _in_conflict(circ_cav[pi][:, :, None], plans_j[:, None], threshold)  # (pairs, C, 2, K)
        table[pi, :, pj] = _per_step(flags, config.substeps).sum(axis=-1)

    def extra(i: int, j: int, c: int) -> np.ndarray:
        return pair_conflicts(
            circ_cav[i], rad_cav[i], circ_cav[j, c][None], rad_cav[j][None], config.substeps, config.margin
        ).sum(axis=(1, 2))

    chosen, ci_before, ci_after, rank = decide(candidates, order, near_cav, usual,
                                               CandidateConflicts(ci_hv, table, extra, usual), config.lower_ranked)
    corrected = chosen != 0
    executed = np.where(corrected, candidates[np.arange(n_cav), chosen], actions)
    steps = slice(config.substeps - 1, None, config.substeps)
    s_plan = s_cav[np.arange(n_cav), chosen][:, steps]
    plans = path_points(scene.path_xy[cav_index], scene.path_s[cav_index], s_plan, scene.step)
    return InspectionResult(executed, corrected, rank, ci_before, ci_after, plans)


class CandidateConflicts:
    """Conflict points of the CAVs' candidates, as :func:`decide` reads them (all computed up front).

    :param ci_hv: (N_cav, C) conflict points with the HVs (and static vehicles) per candidate
    :param table: (N_cav, C, N_cav, 2) conflict points of CAV i's candidates with CAV j's two usual plans
    :param extra: ``extra(i, j, c)`` -> (C,) conflict points of i's candidates with j driving candidate c
    :param usual: (N_cav, 2) the candidates of each CAV's two tabulated plans (policy action, full braking)

    A subclass may compute :meth:`full` on demand: :func:`decide` asks for it only for the CAVs whose
    policy action (candidate 0: :meth:`first` and :meth:`plan_points`) has conflict points.
    """

    def __init__(self, ci_hv: np.ndarray, table: np.ndarray, extra: Callable[[int, int, int], np.ndarray],
                 usual: np.ndarray) -> None:
        self.ci_hv, self.table, self.extra = ci_hv, table, extra
        self.usual = np.asarray(usual).tolist()
        self._extra: dict[tuple[int, int, int], np.ndarray] = {}

    def _plan(self, i: int, j: int, c: int) -> np.ndarray:
        """(C,) conflict points of CAV i's candidates with CAV j driving candidate c."""
        if c in self.usual[j]:
            return self.table[i][:, j, self.usual[j].index(c)]
        key = (i, j, c)
        if key not in self._extra:
            self._extra[key] = self.extra(i, j, c)
        return self._extra[key]

    def first(self, i: int) -> int:
        """CAV i's policy action's conflict points with the HVs."""
        return int(self.ci_hv[i, 0])

    def plan_points(self, i: int, j: int, c: int) -> int:
        """CAV i's policy action's conflict points with CAV j driving candidate c."""
        return int(self._plan(i, j, c)[0])

    def full(self, i: int, plans: list[tuple[int, int]]) -> np.ndarray:
        """(C,) CI of every candidate of CAV i: with its HVs and with the plans ``(j, c)`` of the other CAVs."""
        ci = self.ci_hv[i].copy()
        for j, c in plans:
            ci += self._plan(i, j, c)
        return ci


def decide(
    candidates: np.ndarray, order: np.ndarray | Sequence[int], near_cav: np.ndarray | Sequence[Sequence[bool]],
    usual: np.ndarray | Sequence[Sequence[int]], conflicts: CandidateConflicts, lower_ranked: LowerRanked,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 2's loop in rank order, from precomputed conflict points (shared by both inspectors).

    CI_i is summed for the policy's action first; the other candidates are read only where it is > 0.

    :param candidates: (N_cav, C) candidates, column 0 = the policy's action
    :param order: (N_cav,) priority order (an array or a list)
    :param near_cav: (N_cav, N_cav) bool, the CAV pairs that may conflict (an array or nested lists)
    :param usual: (N_cav, 2) the candidate indices of the two tabulated plans of each CAV (policy, braking),
        an array or a list of pairs
    :param conflicts: the conflict points of each CAV's candidates with the HVs and the other CAVs' plans
    :param lower_ranked: the lower-ranked CAVs' assumed plans
    :return: chosen candidate (N_cav,), ci_before, ci_after, rank
    """
    n_cav = candidates.shape[0]
    usual_list = usual.tolist() if isinstance(usual, np.ndarray) else usual
    near = near_cav.tolist() if isinstance(near_cav, np.ndarray) else near_cav
    order_list = order.tolist() if isinstance(order, np.ndarray) else list(order)
    chosen = [0] * n_cav  # executed candidate per CAV (0 = policy action)
    ci_before, ci_after = [0] * n_cav, [0] * n_cav
    for r, i in enumerate(order_list):
        others = [(j, chosen[j]) for j in order_list[:r]]
        if lower_ranked == "yield":
            others += [(j, usual_list[j][1]) for j in order_list[r + 1 :]]
        elif lower_ranked == "proposed":
            others += [(j, 0) for j in order_list[r + 1 :]]
        plans = [(j, c) for j, c in others if near[i][j]]  # CAV j driving candidate c, the pairs the cull kept
        ci0 = conflicts.first(i)
        for j, c in plans:
            ci0 += conflicts.plan_points(i, j, c)
        ci_before[i] = ci_after[i] = ci0
        if ci0 > 0:
            ci = conflicts.full(i, plans)
            sed = safety_enhancement_degree(ci[0], ci)
            chosen[i] = best_candidate(candidates[i], sed, candidates[i, 0])
            ci_after[i] = int(ci[chosen[i]])
    rank = np.empty(n_cav, dtype=int)
    rank[order] = np.arange(n_cav)
    return np.array(chosen, dtype=int), np.array(ci_before, dtype=int), np.array(ci_after, dtype=int), rank
