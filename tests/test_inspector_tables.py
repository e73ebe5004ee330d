"""The table-based inspector (route conflict grids) against the 2-D circle tests on paths."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.conflict import vehicle_circles
from sb3_magaddpg.safety.game_prior import conflict_zone_distance
from sb3_magaddpg.safety.prediction import rollout_constant_accel
from sb3_magaddpg.safety.routes import RouteTables, route_tables, route_xy


def env_states(steps: int, seed: int, lanes: int = 1):
    """(wrapper, route scene, path scene) on ``steps`` states of a random-policy heterogeneous episode."""
    env = make_parallel_env(traffic="heterogeneous", lanes=lanes, safety=True, safety_inspector=False,
                            safety_method="tables")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            env.reset()
        routes, _ = env.route_scene()
        paths, _ = env.scene()
        yield env, routes, paths
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})


@pytest.mark.parametrize("lanes", [1, 2])
def test_table_conflicts_equal_the_circle_test_except_at_the_boundary(lanes):
    checked = conflicts = 0
    for env, routes, paths in env_states(40, seed=3 + lanes, lanes=lanes):
        cfg, tables = env.config, routes.tables
        acc = np.linspace(-5.0, 5.0, 4)
        s_rel = rollout_constant_accel(paths.speed[:, None], acc[None], cfg.dt, cfg.horizon, cfg.substeps,
                                       cfg.speed_max)  # (N, 4, K): every vehicle under 4 accelerations
        circles = vehicle_circles(paths.path_xy, paths.path_s, s_rel, paths.length, paths.step)
        s = routes.s[:, None, None] + s_rel
        n = routes.n_vehicles
        slots = tables.conflict_slots(routes.route[:, None], routes.route[None, :])
        for i in range(n):
            for j in range(i + 1, n):
                flags = tables.in_conflict(slots[i, j], routes.route[i], s[i][:, None], routes.route[j],
                                           s[j][None])
                diff = circles[i][:, None, :, :, None] - circles[j][None, :, :, None, :]
                distance = np.sqrt((diff**2).sum(-1)).min(axis=(-1, -2))  # (4, 4, K)
                mismatch = flags != (distance < tables.threshold)
                # only within one grid cell of the conflict distance (there: the paths' 2 m chords)
                assert np.all(np.abs(distance[mismatch] - tables.threshold) <= tables.resolution)
                checked += flags.size
                conflicts += int(flags.sum())
    assert conflicts > 50 and checked > 10 * conflicts


def test_zone_distance_equals_the_path_prior_up_to_one_sample():
    agree = total = 0
    for _, routes, paths in env_states(60, seed=8):
        cav = np.flatnonzero([row < 4 for row in range(routes.n_vehicles)])  # the env's CAVs come first
        want = conflict_zone_distance(paths.path_xy[cav], paths.path_s[cav], ds=2.0)
        got = routes.tables.zone_distance(routes.route[cav], routes.s[cav])
        both = np.isfinite(want) & np.isfinite(got)
        assert np.all(np.abs(got[both] - want[both]) <= 2.0 + 1e-9)
        agree += int((np.isclose(got, want) | (np.isinf(got) & np.isinf(want))).sum())
        total += want.size
    assert agree >= 0.9 * total


def test_table_inspector_decides_as_the_path_inspector_on_env_states():
    same = total = corrected = 0
    for env, _, _ in env_states(120, seed=21):
        live = list(env.agents)
        actions = np.random.default_rng(len(live) + total).uniform(-1.0, 1.0, len(live))
        env.method = "tables"
        tables, _ = env._inspect(live, actions)
        env.method = "paths"
        paths, _ = env._inspect(live, actions)
        same += int((tables.actions == paths.actions).sum())
        total += len(live)
        corrected += int(paths.corrected.sum())
        np.testing.assert_allclose(tables.plans[tables.actions == paths.actions],
                                   paths.plans[tables.actions == paths.actions], atol=0.1)
    assert corrected > 10 and same >= 0.95 * total


def test_grids_are_built_lazily_and_shared():
    tables = RouteTables()
    straight = ((0.0, 0.0, -50.0, 0.0, 1.0, 0.0, 100.0),)  # a straight route northwards through the origin
    crossing = ((0.0, -50.0, 0.0, 1.0, 0.0, 0.0, 100.0),)  # eastwards
    a, b = tables.route_id(straight), tables.route_id(crossing)
    assert tables.route_id(straight) == a and a != b
    assert tables.conflicts.meta.shape[0] == 1  # nothing built yet
    slot = tables.conflict_slots(np.array(a), np.array(b))
    assert slot > 0 and tables.conflict_slots(np.array(b), np.array(a)) > 0
    # both cars at the crossing (s = 50 m) conflict, 10 m apart they do not
    assert tables.in_conflict(slot, a, 50.0, b, 50.0) and not tables.in_conflict(slot, a, 40.0, b, 50.0)
    # just outside / inside the conflict distance 3.7 m along the diagonal: decided exactly
    assert not tables.in_conflict(slot, a, 50.0 - 1.25 - 2.63, b, 50.0 - 1.25 - 2.63)
    assert tables.in_conflict(slot, a, 50.0 - 1.25 - 2.6, b, 50.0 - 1.25 - 2.6)
    assert route_tables() is route_tables()


def test_positions_on_python_floats_equal_the_array_interpolation(monkeypatch):
    import sb3_magaddpg.safety.routes as routes_module

    tables = RouteTables()
    arc = ((1.0, 0.0, 0.0, 20.0, 1.0, 0.0, 0.5 * np.pi * 20.0),)  # a quarter circle of radius 20 m
    straight = ((0.0, 0.0, -50.0, 0.0, 1.0, 0.0, 100.0),)
    ids = np.array([tables.route_id(arc), tables.route_id(straight)])
    rng = np.random.default_rng(0)
    for shape in [(2,), (2, 3), (2, 5, 2)]:
        route = rng.choice(ids, shape[0])
        s = rng.uniform(-30.0, 200.0, shape)  # before the first cell, along, and past the routes' ends
        small = tables.positions(route, s)
        with monkeypatch.context() as patch:
            patch.setattr(routes_module, "POSITIONS_SCALAR_LIMIT", 0)
            np.testing.assert_array_equal(small, tables.positions(route, s))


def test_boundary_test_interpolates_the_circles_within_millimetres_of_the_exact_geometry():
    # the exact test of the band cells interpolates each footprint circle's centre between its positions at
    # the two cell centres around s; on a curve that is a chord of the arc, off by millimetres
    tables = RouteTables()
    radius = 12.0
    arc = ((1.0, 0.0, 0.0, radius, 1.0, 0.0, 0.5 * np.pi * radius),)  # a tight quarter circle
    straight = ((0.0, 5.0, -50.0, 0.0, 1.0, 0.0, 100.0),)
    ids = [tables.route_id(arc), tables.route_id(straight)]
    rng = np.random.default_rng(1)
    route = np.array([ids[0]] * 200 + [ids[1]] * 200)
    s = np.concatenate([rng.uniform(0.0, arc[0][6], 200), rng.uniform(0.0, 100.0, 200)])
    quarter = tables.length / 4.0
    exact = np.stack([route_xy(tables.rows[r], s_k + np.array([quarter, -quarter])) for r, s_k in
                      zip(route.tolist(), s.tolist(), strict=True)])  # (400, 2, 2) closed-form centres
    diff = exact[:200, :, None] - exact[200:, None]
    distance = np.sqrt((diff**2).sum(-1)).min(axis=(1, 2))
    flags = tables._exact_pairs(route, s)
    mismatch = flags != (distance < tables.threshold)
    sagitta = tables.resolution**2 / (8.0 * (radius - tables.width))  # of a 0.5 m chord on the inner circle
    assert np.all(np.abs(distance[mismatch] - tables.threshold) <= 2 * sagitta)
    assert flags.any() and not flags.all()


def test_zone_distance_on_lists_equals_the_array_version():
    for _, routes, _ in env_states(40, seed=21):
        tables = routes.tables
        cav = np.arange(min(4, routes.n_vehicles))
        want = tables.zone_distance(routes.route[cav], routes.s[cav])
        got = tables.zone_distance_lists(routes.route[cav].tolist(), routes.s[cav].tolist())
        np.testing.assert_array_equal(np.array(got, dtype=float), want)


def test_zone_distance_on_lists_builds_zones_as_it_goes():
    # a fresh registry: every zone table is built inside the call (the store grows meanwhile)
    for _, routes, _ in env_states(5, seed=22):
        fresh = RouteTables()
        ids = [fresh.route_id(rows) for rows in routes.tables.rows]
        cav = np.arange(min(4, routes.n_vehicles))
        route = [ids[r] for r in routes.route[cav].tolist()]
        got = fresh.zone_distance_lists(route, routes.s[cav].tolist())
        np.testing.assert_array_equal(np.array(got, dtype=float),
                                      routes.tables.zone_distance(routes.route[cav], routes.s[cav]))


def test_sheared_grids_read_as_the_dense_grid():
    # a band along the diagonal (two routes sharing a lane) is stored sheared, a blob as its box; both read
    # exactly as the dense full grid, inside and outside their boxes
    from sb3_magaddpg.safety.routes import _FlatStore

    rng = np.random.default_rng(3)
    size = 200
    a, b = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    band = np.where(np.abs(b - a - 7) <= 3, 1, 0) + np.where(np.abs(b - a - 7) == 4, 2, 0)
    blob = np.where((a - 90) ** 2 + (b - 120) ** 2 < 300, 1, 0)
    store, ids = _FlatStore(0, np.int8), []
    for full in (band, blob):
        rows, cols = np.flatnonzero(full.any(1)), np.flatnonzero(full.any(0))
        box = full[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
        ids.append(store.add(box, int(rows[0]), int(cols[0]), diagonal=True))
    assert store.size < band.size // 10 + blob.size  # the band takes a fraction of its box
    ia, ib = rng.integers(-20, size + 20, (2, 5000))
    for slot, full in zip(ids, (band, blob), strict=True):
        inside = (ia >= 0) & (ia < size) & (ib >= 0) & (ib < size)
        want = np.where(inside, full[np.clip(ia, 0, size - 1), np.clip(ib, 0, size - 1)], 0)
        np.testing.assert_array_equal(store.lookup(np.full(ia.shape, slot), ia, ib), want)
    np.testing.assert_array_equal(store.lookup(np.zeros(3, dtype=int), ia[:3], ib[:3]), 0)  # id 0: nothing
    for slot, full in zip(ids, (band, blob), strict=True):  # the cull's range of b - a over the True cells
        offset = b[full > 0] - a[full > 0]
        assert store.diagonals[slot] == (offset.min(), offset.max())


def test_slot_lists_equal_the_slot_array():
    for _, routes, _ in env_states(30, seed=23):
        tables, route = routes.tables, routes.route
        cav = route[: min(4, route.size)]
        assert tables.slot_lists(cav.tolist(), route.tolist()) == tables.conflict_slots(cav[:, None],
                                                                                         route[None, :]).tolist()


def test_boundary_test_on_floats_equals_the_array_version(monkeypatch):
    import sb3_magaddpg.safety.routes as routes_module

    tables = RouteTables()
    arc = ((1.0, 0.0, 0.0, 12.0, 1.0, 0.0, 0.5 * np.pi * 12.0),)
    straight = ((0.0, 5.0, -50.0, 0.0, 1.0, 0.0, 100.0),)
    ids = [tables.route_id(arc), tables.route_id(straight)]
    rng = np.random.default_rng(2)
    route = np.array([ids[0]] * 300 + [ids[1]] * 300)
    s = np.concatenate([rng.uniform(-30.0, 80.0, 300), rng.uniform(-30.0, 170.0, 300)])  # beyond both ends too
    assert tables._exact_floats(route.tolist(), s.tolist()) == tables._exact_pairs(route, s).tolist()
    # trajectory_conflicts: the few boundary samples on floats, many on arrays, the same flags
    for _, routes, _ in env_states(20, seed=24):
        n, k = routes.n_vehicles, 25
        bank_s = routes.s[:, None] + np.linspace(0.0, 20.0, k)[None] * rng.uniform(0, 1, (n, 1))
        cells = routes.tables.cell(bank_s)
        rows_a, rows_b = np.repeat(np.arange(n), n), np.tile(np.arange(n), n)
        slots = routes.tables.conflict_slots(routes.route[rows_a], routes.route[rows_b])
        args = (routes.route, bank_s, cells, slots, rows_a, rows_b)
        with monkeypatch.context() as patch:
            patch.setattr(routes_module, "EXACT_SCALAR_LIMIT", 10**9)
            floats = routes.tables.trajectory_conflicts(*args)
            patch.setattr(routes_module, "EXACT_SCALAR_LIMIT", 0)
            np.testing.assert_array_equal(floats, routes.tables.trajectory_conflicts(*args))


def test_cell_boundary_is_the_circle_test_on_positions_rounded_to_cells():
    # boundary="cells": the pairs within one cell of the conflict distance are decided on the cell centres, so
    # the flag is the two-circle test with both vehicles moved to the centres of their cells
    tables = RouteTables()
    arc = ((1.0, 0.0, 0.0, 12.0, 1.0, 0.0, 0.5 * np.pi * 12.0),)
    straight = ((0.0, 5.0, -50.0, 0.0, 1.0, 0.0, 100.0),)
    a, b = tables.route_id(arc), tables.route_id(straight)
    slot = tables.conflict_slots(np.array(a), np.array(b))
    rng = np.random.default_rng(4)
    s_a, s_b = rng.uniform(0.0, 19.0, 4000), rng.uniform(35.0, 65.0, 4000)
    got = tables.in_conflict(slot, a, s_a, b, s_b, exact=False)
    exact = tables.in_conflict(slot, a, s_a, b, s_b)
    quarter = tables.length / 4.0
    rounded = [cell_centres(tables, x) for x in (s_a, s_b)]
    centres = [route_xy(tables.rows[r], x[:, None] + np.array([quarter, -quarter])) for r, x in zip((a, b), rounded,
                                                                                                   strict=True)]
    diff = centres[0][:, :, None] - centres[1][:, None]
    distance = np.sqrt((diff**2).sum(-1)).min(axis=(1, 2))
    want = distance < tables.threshold
    tie = np.abs(distance - tables.threshold) < 1e-9
    np.testing.assert_array_equal(got[~tie], want[~tie])
    assert got.any() and not got.all() and (got != exact).any()  # the band was hit, and decided otherwise
    assert np.all(np.abs(distance[got != exact] - tables.threshold) <= tables.resolution)


def cell_centres(tables: RouteTables, s: np.ndarray) -> np.ndarray:
    """The arc lengths of the centres of the cells of ``s``."""
    from sb3_magaddpg.safety.routes import S_MIN

    return S_MIN + tables.resolution * tables.cell(s)


def test_cell_boundary_inspector_decides_mostly_as_the_exact_one():
    import dataclasses

    same = total = corrected = 0
    for env, _, _ in env_states(150, seed=25):
        live = list(env.agents)
        actions = np.random.default_rng(total).uniform(-1.0, 1.0, len(live))
        exact, _ = env._inspect(live, actions)
        env.config, exact_config = dataclasses.replace(env.config, boundary="cells"), env.config
        cells, _ = env._inspect(live, actions)
        env.config = exact_config
        same += int((cells.actions == exact.actions).sum())
        corrected += int(exact.corrected.sum())
        total += len(live)
    assert corrected > 10 and same >= 0.95 * total


def test_unknown_boundary_is_refused():
    from sb3_magaddpg.safety.inspector import InspectorConfig

    with pytest.raises(ValueError, match="boundary"):
        InspectorConfig(boundary="nearest")
