"""The safety inspector on route positions: Algorithm 2 with the conflict test as a table lookup.

Same procedure, prediction and decision rule as :func:`~sb3_magaddpg.safety.inspector.inspect`
(closed-form CAV rollouts, IDM for the HVs, the ``may_conflict``-style cull, ``decide``), but every
vehicle is a route id and an arc length along its route (:class:`RouteScene`), and whether two
vehicles conflict at a sample is read from the precomputed grid of their two routes
(:class:`~sb3_magaddpg.safety.routes.RouteTables`) instead of interpolating paths and computing 2-D
circle distances. The result equals the path inspector's except where a pair is within the grid
resolution (0.5 m) of the conflict distance (``tests/test_inspector_tables.py``).

Per step the work is a few array passes: every predicted trajectory (each CAV under each candidate,
each HV kept by the cull) is a row of one bank; the pairs left by the cull are looked up in one pass
for every CAV's policy action (candidate 0), and the other candidates of a CAV only when ``decide``
finds conflict points under its policy action (the only CAVs whose other candidates it reads). The
result equals the all-pairs, all-candidates computation (``tests/test_inspector_reference.py``).

The scenes are small (4 CAVs, ~10 other vehicles), so what is per pair or per vehicle (the cull's
box test, the pair lists, the policy actions' conflict points) runs on Python ints and floats: at
these sizes numpy's per-call overhead (~1 us a call) costs more than the arithmetic. What is per
sample (rollouts, cells, grid lookups, the exact checks) stays on arrays.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sb3_magaddpg.safety.conflict import _per_step
from sb3_magaddpg.safety.inspector import CandidateConflicts, InspectionResult, InspectorConfig, decide
from sb3_magaddpg.safety.prediction import (
    SCALAR_IDM_LIMIT,
    IDMParams,
    rollout_constant_accel,
    rollout_idm,
    rollout_idm_rows,
)
from sb3_magaddpg.safety.routes import RouteTables


@dataclass
class RouteScene:
    """Every vehicle on the road as a position along its route (one row each, CAVs and HVs).

    :param route: (N,) route ids in ``tables``
    :param s: (N,) arc lengths along the routes [m]
    :param speed: (N,) speeds [m/s]
    :param tables: the route registry and conflict grids (vehicle size and margin are the tables')
    :param idm: IDM parameters (N,) each (HV rows read)
    :param leader_gap: (N,) centre-to-centre gap to the leader [m], ``np.inf`` if none
    :param leader_speed: (N,) leader speeds [m/s]
    :param ids: (N,) vehicle identities (default ``arange(N)``)
    :param model: instead of ``idm``, ``leader_gap``, ``leader_speed``: ``model(rows)`` -> their values
        for the HV rows the inspector predicts (the wrapper looks leaders up only for those)
    :param model_rows: with ``model``, the same values per row as Python floats, ``model_rows(rows)`` ->
        ``[(v0, a, b, time_headway, d0, delta, leader_gap, leader_speed), ...]`` (the IDM rollout on floats
        reads them directly)

    :meth:`from_lists` builds one from Python lists (no conversions; the lists are kept for the inspector).
    """

    route: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    tables: RouteTables
    idm: IDMParams | None = None
    leader_gap: np.ndarray | None = None
    leader_speed: np.ndarray | None = None
    ids: np.ndarray | None = None
    model: Callable[[np.ndarray], tuple[IDMParams, np.ndarray, np.ndarray]] | None = None
    model_rows: Callable[[list[int]], list[tuple[float, ...]]] | None = None

    @classmethod
    def from_lists(cls, route: list[int], s: list[float], speed: list[float], tables: RouteTables, ids: list[int],
                   model: Callable[[np.ndarray], tuple[IDMParams, np.ndarray, np.ndarray]],
                   model_rows: Callable[[list[int]], list[tuple[float, ...]]] | None = None,
                   accel: list[float] | None = None) -> RouteScene:
        """A scene of N vehicles from lists of their route ids, arc lengths, speeds (floats) and ids.

        The lists are kept for the inspector; the arrays ``route``, ``s``, ``speed``, ``ids`` are made on
        first access. ``accel``: per vehicle, its IDM a (what ``model`` would give; read by the cull
        before any model), default unknown.
        """
        scene = _ListRouteScene.__new__(_ListRouteScene)
        scene.tables = tables
        scene.idm = scene.leader_gap = scene.leader_speed = None
        scene.model, scene.model_rows = model, model_rows
        scene._lists, scene._ids, scene._accel = (route, s, speed), ids, accel
        return scene

    def lists(self) -> tuple[list[int], list[float], list[float]]:
        """``route``, ``s`` and ``speed`` as Python lists."""
        lists = self.__dict__.get("_lists")
        if lists is None:
            lists = self._lists = (self.route.tolist(), self.s.tolist(), self.speed.tolist())
        return lists

    def accel_bounds(self, rows: list[int], limit: float) -> list[float]:
        """Upper bounds of the rows' IDM accelerations in the prediction: their a (``idm.acc_max``, or the list
        given to :meth:`from_lists`), capped at ``limit`` (the prediction's clip); ``limit`` where unknown."""
        given = self.__dict__.get("_accel")
        if given is not None:
            values = [given[k] for k in rows]
        elif self.idm is not None:
            values = np.asarray(self.idm.acc_max, dtype=float)[rows].tolist() if rows else []
        else:
            return [limit] * len(rows)
        return [a if 0.0 < a < limit else limit for a in values]

    def hv_model_rows(self, rows: list[int]) -> list[tuple[float, ...]]:
        """:meth:`hv_model` per row as Python floats ``(v0, a, b, time_headway, d0, delta, gap, leader speed)``."""
        if self.model_rows is not None:
            return self.model_rows(rows)
        idm, gap, lead = self.hv_model(np.asarray(rows, dtype=int))
        return [tuple(row) for row in np.stack([*idm, gap, lead], axis=1).tolist()]

    def __post_init__(self) -> None:
        self.route = np.asarray(self.route, dtype=np.int64).reshape(-1)
        n = self.route.shape[0]
        self.s = np.asarray(self.s, dtype=float).reshape(n)
        self.speed = np.asarray(self.speed, dtype=float).reshape(n)
        if self.model is None:
            self.idm = IDMParams.default(n) if self.idm is None else IDMParams(
                *(np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in self.idm))
            gap = np.inf if self.leader_gap is None else self.leader_gap
            self.leader_gap = np.broadcast_to(np.asarray(gap, dtype=float), (n,))
            lead = 0.0 if self.leader_speed is None else self.leader_speed
            self.leader_speed = np.broadcast_to(np.asarray(lead, dtype=float), (n,))
        self.ids = np.arange(n) if self.ids is None else np.asarray(self.ids).reshape(n)

    def hv_model(self, rows: np.ndarray) -> tuple[IDMParams, np.ndarray, np.ndarray]:
        """IDM parameters, leader gaps and leader speeds of the vehicles ``rows``."""
        if self.model is not None:
            return self.model(rows)
        return self.idm.take(rows), self.leader_gap[rows], self.leader_speed[rows]

    @property
    def n_vehicles(self) -> int:
        """N, the number of vehicles."""
        return int(self.route.shape[0])


class _ListRouteScene(RouteScene):
    """A :class:`RouteScene` made by :meth:`RouteScene.from_lists`: its arrays built from the lists when read."""

    _ARRAYS = {"route": (0, np.int64), "s": (1, float), "speed": (2, float)}

    def __getattr__(self, name: str) -> np.ndarray:  # called only for attributes not set yet
        if name in self._ARRAYS:
            k, dtype = self._ARRAYS[name]
            value = np.array(self.__dict__["_lists"][k], dtype=dtype)
            setattr(self, name, value)
            return value
        raise AttributeError(name)

    @property
    def ids(self) -> np.ndarray:
        """(N,) vehicle identities."""
        cached = self.__dict__.get("_ids_array")
        if cached is None:
            cached = self._ids_array = np.array(self._ids, dtype=np.int64)
        return cached

    @property
    def n_vehicles(self) -> int:
        """N, the number of vehicles."""
        return len(self._lists[0])


def inspect_routes(
    actions: np.ndarray | list[float],
    cav_index: np.ndarray | list[int],
    order: np.ndarray | list[int],
    scene: RouteScene,
    config: InspectorConfig | None = None,
    visible: np.ndarray | list[list[bool]] | None = None,
) -> InspectionResult:
    """Correct the CAVs' actions in priority order (Algorithm 2) on a :class:`RouteScene`.

    Arguments and result as :func:`~sb3_magaddpg.safety.inspector.inspect` (``actions``, ``cav_index`` and
    ``order`` may also be lists, ``visible`` nested lists of bools); ``config.margin`` must be the tables'
    margin. ``plans`` are interpolated on the route's cells.
    """
    config = InspectorConfig() if config is None else config
    tables = scene.tables
    if abs(config.margin - tables.margin) > 1e-12:
        raise ValueError("inspect_routes: config.margin differs from the route tables' margin")
    # (lists of Python floats and ints are taken as they are)
    action_list = actions if isinstance(actions, list) else np.asarray(actions, dtype=float).reshape(-1).tolist()
    cav_rows = cav_index if isinstance(cav_index, list) else np.asarray(cav_index, dtype=int).reshape(-1).tolist()
    order_list = order if isinstance(order, list) else np.asarray(order, dtype=int).reshape(-1).tolist()
    n_cav, n = len(action_list), scene.n_vehicles
    if len(cav_rows) != n_cav or sorted(order_list) != list(range(n_cav)):
        raise ValueError("inspect: cav_index and order must have one entry per action, order a permutation")
    grid, lowest = _candidate_grid(config.candidates)
    n_c, n_k = grid.size + 1, config.horizon * config.substeps
    clipped = [min(max(a, -1.0), 1.0) for a in action_list]  # the policy actions clipped (for the prediction)
    candidates = np.empty((n_cav, n_c))
    candidates[:, 0] = clipped
    candidates[:, 1:] = grid
    route_list, s_list, speed_list = scene.lists()
    s_rel = rollout_constant_accel(
        np.array([speed_list[k] for k in cav_rows])[:, None], config.to_acceleration(candidates), config.dt,
        config.horizon, config.substeps, config.speed_max,
    )  # (N_cav, C, K)
    route_cav = [route_list[k] for k in cav_rows]
    s_cav = np.array([s_list[k] for k in cav_rows])[:, None, None] + s_rel

    # the pairs that may conflict (a few CAVs and vehicles: on Python ints and floats): per CAV, the other
    # CAVs and the HVs it sees whose cell ranges over the horizon reach their grid's box of True cells
    cav_set = set(cav_rows)
    hv_rows = [k for k in range(n) if k not in cav_set]
    others = cav_rows + hv_rows
    slots = tables.slot_lists(route_cav, [route_list[k] for k in others])  # (N_cav, N)
    seen = visible if visible is None or isinstance(visible, list) else np.asarray(visible, dtype=bool).tolist()
    if config.cull:
        # the cell ranges each vehicle can reach over the horizon: a CAV under its candidates, an HV by IDM, whose
        # acceleration never exceeds its a (<= the clip): s + v H + a H^2 / 2 at most, or the speed bound's
        horizon_s = config.horizon * config.dt
        hv_speed = [speed_list[k] for k in hv_rows]
        hv_accel = scene.accel_bounds(hv_rows, config.idm_accel_bound)
        hv_free = [v * horizon_s + 0.5 * a * horizon_s**2 for v, a in zip(hv_speed, hv_accel, strict=True)]
        hv_reach = [min(x, max(config.speed_max, v) * horizon_s) for x, v in zip(hv_free, hv_speed, strict=True)]
        s0 = [s_list[k] for k in others]
        lo = tables.cell_list(s0)
        end = s_rel[:, :, -1]
        hi = tables.cell_list([x + r for x, r in zip(s0, end.max(axis=1).tolist() + hv_reach, strict=True)])
        braking = end.min(axis=1).tolist()  # each CAV's least travel (its full braking)
        resolution = tables.resolution
    boxes = tables.conflicts.rows  # per grid: base, first cell on a, first cell on b, rows, cols
    diagonals = tables.conflicts.diagonals  # per grid: the range of cell b - cell a over its True cells
    near_cav, hv_near = [], []
    for i in range(n_cav):
        line = slots[i]
        if config.cull:
            a_lo, a_hi, a_s, a_brake = lo[i], hi[i], s0[i], braking[i]
            near = []
            for j in range(len(others)):
                if j >= n_cav and seen is not None and not seen[i][others[j]]:
                    near.append(False)
                    continue
                slot, b_lo, b_hi = line[j], lo[j], hi[j]
                _, a0, b0, rows, cols = boxes[slot]
                d_lo, d_hi = diagonals[slot]
                if not (a_lo < a0 + rows and a_hi >= a0 and b_lo < b0 + cols and b_hi >= b0 and b_lo - a_hi <= d_hi):
                    near.append(False)  # the cell ranges miss the grid's box, or b stays too far behind a
                    continue
                # the pair's offset b - a stays below the grid's (the bands of routes sharing a lane: b too far
                # ahead)? For an HV, b - a is at most s_b + v H + a H^2 / 2 - (s_a + CAV i's full braking), the
                # larger of its values now and at the horizon (a convex bound minus a concave travel), plus
                # one cell for the rounding of both to cells
                if j >= n_cav:
                    gap = max(s0[j] - a_s, s0[j] + hv_free[j - n_cav] - a_s - a_brake)
                    near.append(gap / resolution + 1.0 >= d_lo)
                else:
                    near.append(b_hi - a_lo >= d_lo)
        else:
            near = [j < n_cav or seen is None or seen[i][others[j]] for j in range(len(others))]
        near[i] = False
        near_cav.append(near[:n_cav])
        hv_near.append([h for h in range(len(hv_rows)) if near[n_cav + h]])
    kept = sorted(set().union(*hv_near))  # the HVs some CAV may meet
    position = {h: t for t, h in enumerate(kept)}
    n_bank = n_cav * n_c  # every predicted trajectory is a row of one bank: CAV i, candidate c is row i * C + c
    hv_pairs = [[(n_bank + position[h], slots[i][n_cav + h]) for h in hv_near[i]]
                for i in range(n_cav)]  # per CAV: (bank row, grid) of the HVs it may meet
    cav_pairs = [[(j, slots[i][j]) for j in range(n_cav) if near_cav[i][j]] for i in range(n_cav)]

    # the HVs follow the CAVs in the bank
    bank_s = s_cav.reshape(n_bank, n_k)
    bank_route = [rid for rid in route_cav for _ in range(n_c)]
    if kept:
        hv_list = [hv_rows[h] for h in kept]
        if len(hv_list) <= SCALAR_IDM_LIMIT:  # on Python floats, as rollout_idm does at this size
            s_hv = rollout_idm_rows([speed_list[k] for k in hv_list], scene.hv_model_rows(hv_list),
                                    config.dt / config.substeps, n_k, config.speed_max, config.idm_accel_bound,
                                    start=[s_list[k] for k in hv_list])
        else:
            hv_index = np.array(hv_list, dtype=int)
            idm, gap, lead = scene.hv_model(hv_index)
            s_hv = scene.s[hv_index][:, None] + rollout_idm(
                scene.speed[hv_index], idm, gap, lead, config.dt, config.horizon, config.substeps, config.speed_max,
                config.idm_accel_bound,
            )
        bank_s = np.concatenate([bank_s, s_hv])
        bank_route += [route_list[k] for k in hv_list]
    bank_route = np.array(bank_route, dtype=np.int64)
    cells = tables.cell(bank_s)

    # per CAV: policy action, full braking (= argmin(candidates, axis=1): the first lowest candidate)
    usual = [(0, 0 if not c > lowest[0] else lowest[1]) for c in clipped]
    # the plan decide expects of CAV j when it inspects CAV i: the policy action of a higher-ranked CAV (its
    # correction, if any, is looked up then), the assumed plan of a lower-ranked one (None: not considered)
    rank_of = {cav: r for r, cav in enumerate(order_list)}
    assumed = {"yield": [braking for _, braking in usual], "proposed": [0] * n_cav,
               "ignore": [None] * n_cav}[config.lower_ranked]
    expected = [[0 if rank_of[j] < rank_of[i] else assumed[j] for j in range(n_cav)] for i in range(n_cav)]
    lookups = _PairLookups(tables, bank_route, bank_s, cells, config.substeps, n_c, hv_pairs, cav_pairs, expected,
                           exact=config.boundary == "exact")

    chosen, ci_before, ci_after, rank = decide(candidates, order_list, near_cav, usual, lookups.conflicts(),
                                               config.lower_ranked)
    chosen_list = chosen.tolist()
    corrected = chosen != 0
    grid_list = grid.tolist()
    executed = np.array([grid_list[c - 1] if c else a for a, c in zip(action_list, chosen_list, strict=True)])
    return InspectionResult(executed, corrected, rank, ci_before, ci_after,
                            functools.partial(_plan_positions, tables, route_cav, s_cav, chosen_list, config.substeps))


def _plan_positions(tables: RouteTables, route: list[int], s_cav: np.ndarray, chosen: list[int],
                    substeps: int) -> np.ndarray:
    """(N_cav, T, 2) positions at the end of each policy step of each CAV's executed candidate."""
    s_plan = s_cav[np.arange(len(chosen)), chosen][:, substeps - 1 :: substeps]
    return tables.positions(np.array(route, dtype=np.int64), s_plan)


@functools.lru_cache(maxsize=8)
def _candidate_grid(candidates: tuple[float, ...]) -> tuple[np.ndarray, tuple[float, int]]:
    """The candidate grid as an array (read-only, shared), and its lowest value with its column in ``candidates``.

    The column counts the policy action's column 0: ``1 + argmin(grid)``.
    """
    grid = np.asarray(candidates, dtype=float)
    grid.flags.writeable = False
    k = int(np.argmin(grid))
    return grid, (float(grid[k]), k + 1)


class _PairLookups:
    """The conflict points of CAV candidates with the HVs and CAV plans they may meet, read from the route grids.

    Trajectories are rows of one bank (``bank_route`` (R,), ``bank_s`` (R, K), ``cells = cell(bank_s)``): CAV
    i under candidate c is row ``i * C + c``. The pairs, per CAV i: ``hv_pairs[i]``, the (bank row, grid) of
    each HV it may meet; ``cav_pairs[i]``, the (j, grid) of each other CAV j it may meet. ``expected[i][j]``:
    the candidate of CAV j that :func:`decide` is expected to assume when it inspects CAV i (None: none).
    ``exact``: the boundary samples' test (``InspectorConfig.boundary``).
    """

    def __init__(self, tables: RouteTables, bank_route: np.ndarray, bank_s: np.ndarray, cells: np.ndarray,
                 substeps: int, n_c: int, hv_pairs: list[list[tuple[int, int]]],
                 cav_pairs: list[list[tuple[int, int]]], expected: list[list[int | None]], exact: bool = True) -> None:
        self.tables, self.bank_route, self.bank_s, self.cells = tables, bank_route, bank_s, cells
        self.substeps, self.n_c, self.exact = substeps, n_c, exact
        self.hv_pairs, self.cav_pairs, self.expected = hv_pairs, cav_pairs, expected

    def points(self, rows_a: np.ndarray, rows_b: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """Conflict points (Q,) (policy steps with a conflict) of trajectory pairs ``(rows_a[q], rows_b[q])``."""
        if rows_a.size == 0:
            return np.zeros(0, dtype=int)
        flags = self.tables.trajectory_conflicts(self.bank_route, self.bank_s, self.cells, slots, rows_a, rows_b,
                                                 self.exact)
        return _per_step(flags, self.substeps).sum(axis=-1)

    def conflicts(self) -> CandidateConflicts:
        """Every CAV's policy action looked up now (one pass), its other candidates when :func:`decide` asks.

        Against another CAV j the pass takes the plan :func:`decide` expects of j (``expected[i][j]``,
        None: j is not considered); another plan is looked up when decide asks for it.
        """
        n_cav, n_c = len(self.hv_pairs), self.n_c
        rows_a, rows_b, slots = [], [], []
        for i in range(n_cav):
            for row, slot in self.hv_pairs[i]:
                rows_a.append(i * n_c)
                rows_b.append(row)
                slots.append(slot)
            for j, slot in self.cav_pairs[i]:
                c = self.expected[i][j]
                if c is not None:
                    rows_a.append(i * n_c)
                    rows_b.append(j * n_c + c)
                    slots.append(slot)
        points = iter(self.points(np.array(rows_a, dtype=int), np.array(rows_b, dtype=int),
                                  np.array(slots, dtype=int)).tolist())
        ci_hv, known = [0] * n_cav, {}
        for i in range(n_cav):  # in the order of the pass
            ci_hv[i] = sum(next(points) for _ in self.hv_pairs[i])
            for j, _ in self.cav_pairs[i]:
                if self.expected[i][j] is not None:
                    known[i, j, self.expected[i][j]] = next(points)
        return _LazyConflicts(ci_hv, known, self)

    def plan_points(self, i: int, j: int, c: int) -> int:
        """CAV i's policy action against CAV j driving candidate c."""
        slot = dict(self.cav_pairs[i])[j]
        return int(self.points(np.array([i * self.n_c]), np.array([j * self.n_c + c]), np.array([slot]))[0])

    def full(self, i: int, plans: list[tuple[int, int]]) -> np.ndarray:
        """(C,) CI of CAV i's candidates with the HVs it may meet and the plans ``(j, c)``, one lookup pass."""
        n_c = self.n_c
        slot_of = dict(self.cav_pairs[i])
        rows_b = [row for row, _ in self.hv_pairs[i]] + [j * n_c + c for j, c in plans]
        slots = [slot for _, slot in self.hv_pairs[i]] + [slot_of[j] for j, _ in plans]
        if not rows_b:
            return np.zeros(n_c, dtype=int)
        points = self.points(np.tile(np.arange(i * n_c, (i + 1) * n_c), len(rows_b)), np.repeat(rows_b, n_c),
                             np.repeat(slots, n_c))
        return points.reshape(len(rows_b), n_c).sum(axis=0)


class _LazyConflicts(CandidateConflicts):
    """:class:`CandidateConflicts` with the policy actions looked up (Python ints), the rest on demand.

    ``ci_hv[i]``: CAV i's policy action's conflict points with its HVs; ``known[i, j, c]``: with CAV j
    driving candidate c, for the plans looked up in the first pass.
    """

    def __init__(self, ci_hv: list[int], known: dict[tuple[int, int, int], int], lookups: _PairLookups) -> None:
        self.ci_hv, self.known = ci_hv, known
        self.lookups = lookups

    def first(self, i: int) -> int:
        return self.ci_hv[i]

    def plan_points(self, i: int, j: int, c: int) -> int:
        points = self.known.get((i, j, c))
        return self.lookups.plan_points(i, j, c) if points is None else points

    def full(self, i: int, plans: list[tuple[int, int]]) -> np.ndarray:
        return self.lookups.full(i, plans)
