"""Algorithm 2 (safety inspector) on hand-made scenes, and the vectorised code against slow loops."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_magaddpg.safety import (
    IDMParams,
    InspectorConfig,
    Scene,
    best_candidate,
    circle_radius,
    conflict_index,
    idm_acceleration,
    inspect,
    path_points,
    rollout_constant_accel,
    rollout_idm,
    vehicle_circles,
)


def straight(start, direction, length=80.0, points=21):
    s = np.linspace(0.0, length, points)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start, float) + s[:, None] * d, s


def scene_of(paths, speeds, **kwargs):
    return Scene(np.stack([p[0] for p in paths]), np.stack([p[1] for p in paths]), np.asarray(speeds), **kwargs)


# --- prediction -------------------------------------------------------------------------------------


def test_path_points_interpolates_pads_and_extrapolates():
    xy = np.array([[[0, 0], [10, 0], [10, 10], [10, 10]]], float)  # an L, last point repeated (padding)
    s = np.array([[0, 10, 20, 20]], float)
    got = path_points(xy, s, np.array([[0.0, 5.0, 10.0, 15.0, 20.0, 25.0, -2.0]]))
    np.testing.assert_allclose(got[0], [[0, 0], [5, 0], [10, 0], [10, 5], [10, 10], [10, 15], [-2, 0]])


def test_constant_accel_rollout_stops_without_reversing_and_caps_speed():
    s = rollout_constant_accel(
        np.array([4.0, 8.0]), np.array([-4.0, 4.0]), dt=0.5, horizon=5, substeps=10, speed_max=10.0
    )
    assert s.shape == (2, 50)
    assert s[0, -1] == pytest.approx(4.0**2 / (2 * 4.0), abs=0.15)  # stops after ~v^2 / 2b
    assert (np.diff(s[0]) >= 0).all()
    assert np.diff(s[1]).max() <= 10.0 * 0.05 + 1e-12  # never faster than speed_max


def test_rollout_equals_a_scalar_loop():
    rng = np.random.default_rng(0)
    v0, acc = rng.uniform(0, 12, 6), rng.uniform(-5, 5, 6)
    got = rollout_constant_accel(v0, acc, dt=7 / 15, horizon=5, substeps=7, speed_max=9.0)
    for n in range(6):
        v, s, h = v0[n], 0.0, (7 / 15) / 7
        for k in range(35):
            s += v * h
            v = min(max(v + acc[n] * h, 0.0), 9.0)
            assert got[n, k] == pytest.approx(s)


def test_idm_free_road_leader_and_vectorisation():
    idm = IDMParams.default(3, desired_speed=10.0)
    acc = idm_acceleration(np.array([0.0, 10.0, 8.0]), np.array([np.inf, np.inf, 12.0]), np.array([0, 0, 0.0]), idm)
    assert acc[0] == pytest.approx(3.0)  # a at standstill
    assert acc[1] == pytest.approx(0.0)  # at v_0
    assert acc[2] == -6.0  # closing on a stopped leader: clipped at the bound
    # a queue: the HV stays behind its stopped leader, speeds never negative
    s = rollout_idm(np.array([8.0]), IDMParams.default(1), np.array([25.0]), np.array([0.0]), substeps=5)
    assert s[0, -1] < 25.0 - 5.0
    assert (np.diff(s[0]) >= 0).all()


def _scalar_idm_rollout(v, p, gap0, vl, dt, horizon, substeps, vmax=40.0, bound=6.0):
    h, s, out = dt / substeps, 0.0, []
    for k in range(horizon * substeps):
        acc = p[1] * (1 - (max(v, 0) / p[0]) ** p[5])
        if np.isfinite(gap0):
            d_star = max(0.0, p[4] + v * p[3] + v * (v - vl) / (2 * np.sqrt(p[1] * p[2])))
            acc -= p[1] * (d_star / max(gap0 + vl * k * h - s, 1e-3)) ** 2
        s += v * h
        v = min(max(v + min(max(acc, -bound), bound) * h, 0.0), vmax)
        out.append(s)
    return np.array(out)


def test_idm_rollout_equals_a_scalar_loop_with_heterogeneous_parameters():
    rng = np.random.default_rng(1)
    n = 8
    idm = IDMParams(
        rng.uniform(6, 14, n),
        rng.uniform(1, 4, n),
        rng.uniform(2, 6, n),
        rng.uniform(0.8, 2, n),
        rng.uniform(6, 12, n),
        np.full(n, 4.0),
    )
    v0, gap, vl = rng.uniform(0, 12, n), rng.uniform(8, 40, n), rng.uniform(0, 10, n)
    gap[::3] = np.inf
    got = rollout_idm(v0, idm, gap, vl, dt=0.5, horizon=5, substeps=3)
    for i in range(n):
        ref = _scalar_idm_rollout(v0[i], [x[i] for x in idm], gap[i], vl[i] if np.isfinite(gap[i]) else 0.0, 0.5, 5, 3)
        np.testing.assert_allclose(got[i], ref, rtol=1e-9, atol=1e-9)


# --- the inspector on hand-made scenes ---------------------------------------------------------------


def crossing_scene():
    """CAV 0 eastbound, CAV 1 northbound, both 20 m before the crossing at 8 m/s: they meet at ~2.5 s."""
    return scene_of([straight((-20, 0), (1, 0)), straight((0, -20), (0, 1))], [8.0, 8.0])


@pytest.mark.parametrize("order", [[0, 1], [1, 0]])
def test_collision_course_the_lower_ranked_cav_is_corrected(order):
    result = inspect(np.array([0.0, 0.0]), np.array([0, 1]), np.array(order), crossing_scene())
    high, low = order
    assert result.rank[high] == 0 and result.rank[low] == 1
    assert not result.corrected[high] and result.actions[high] == 0.0 and result.ci_before[high] == 0
    assert result.corrected[low]
    assert result.ci_before[low] > 0 and result.ci_after[low] == 0
    assert result.plans.shape == (2, 5, 2)


def test_the_correction_is_the_smallest_change_that_removes_the_conflicts():
    result = inspect(np.array([0.0, 0.0]), np.array([0, 1]), np.array([0, 1]), crossing_scene())
    assert result.actions[1] == -0.5
    # every candidate strictly closer to the policy action than a* still conflicts with CAV 0's plan
    closer = [c for c in InspectorConfig().candidates if abs(c) < abs(result.actions[1])]
    assert closer
    for c in closer:
        only_c = InspectorConfig(candidates=(c,), lower_ranked="ignore")
        assert inspect(np.array([0.0, c]), np.array([0, 1]), np.array([0, 1]), crossing_scene(), only_c).ci_before[1]


def test_proposed_mode_makes_the_higher_ranked_cav_react_to_the_lower_ranked_plan():
    config = InspectorConfig(lower_ranked="proposed")
    result = inspect(np.array([0.0, 0.0]), np.array([0, 1]), np.array([0, 1]), crossing_scene(), config)
    assert result.corrected[0] and result.ci_after[0] == 0
    assert not result.corrected[1]  # CAV 0's corrected plan already removed the conflict


def test_yield_mode_the_higher_ranked_cav_reacts_when_the_lower_ranked_cannot_stop():
    # CAV 1 (lower ranked) is 6 m before the crossing at 9 m/s: even full braking does not keep it out
    scene = scene_of([straight((-12, 0), (1, 0)), straight((0, -6), (0, 1))], [8.0, 9.0])
    result = inspect(np.array([0.0, 0.0]), np.array([0, 1]), np.array([0, 1]), scene)
    assert result.corrected[0] and result.actions[0] < 0 and result.ci_after[0] == 0
    assert not result.corrected[1]


def test_degenerate_inputs():
    empty = inspect(np.zeros(0), np.zeros(0, int), np.zeros(0, int), crossing_scene())
    assert empty.actions.shape == (0,) and empty.plans.shape == (0, 5, 2)
    alone = inspect(np.array([0.2]), np.array([0]), np.array([0]), Scene(np.zeros((1, 1, 2)), np.zeros((1, 1)), [3.0]))
    assert alone.actions.tolist() == [0.2]
    with pytest.raises(ValueError, match="permutation"):
        inspect(np.zeros(2), np.array([0, 1]), np.array([0, 0]), crossing_scene())
    with pytest.raises(ValueError, match="path_s"):
        Scene(np.zeros((2, 3, 2)), np.zeros((2, 4)), [1.0, 2.0])


def test_no_conflict_no_change():
    # side by side in adjacent lanes (centres 4 m apart) and a CAV far away: nothing to correct
    scene = scene_of([straight((0, 0), (1, 0)), straight((0, 4), (1, 0)), straight((0, 100), (-1, 0))], [9, 9, 9])
    actions = np.array([0.3, -1.4, 0.9])  # out of range values pass untouched too
    result = inspect(actions, np.array([0, 1, 2]), np.array([2, 0, 1]), scene)
    np.testing.assert_array_equal(result.actions, actions)
    assert not result.corrected.any()
    assert (result.ci_before == 0).all() and (result.ci_after == 0).all()


def test_cav_brakes_for_a_queued_hv_predicted_by_idm():
    # HV (row 1) stopped 25 m ahead of the CAV on the same lane, itself behind a stopped leader
    scene = scene_of(
        [straight((0, 0), (1, 0)), straight((25, 0), (1, 0))],
        [10.0, 0.0],
        leader_gap=np.array([np.inf, 7.0]),
        leader_speed=np.array([0.0, 0.0]),
    )
    result = inspect(np.array([0.5]), np.array([0]), np.array([0]), scene)
    assert result.corrected[0] and result.actions[0] < 0.0
    assert result.ci_after[0] < result.ci_before[0]
    # an HV the CAV does not perceive is not counted
    hidden = inspect(np.array([0.5]), np.array([0]), np.array([0]), scene, visible=np.array([[True, False]]))
    assert not hidden.corrected[0]


def test_best_candidate_ties():
    cands = np.array([0.1, -1.0, -0.5, 0.0, 0.5, 1.0])
    assert best_candidate(cands, np.array([0, 2, 2, 0, 2, 2]), 0.1) == 4  # closest to 0.1 among the best
    assert best_candidate(cands, np.array([0, 0, 1, 0, 1, 0]), 0.0) == 2  # equidistant: the lower one
    assert best_candidate(cands, np.zeros(6), 0.1) == 0  # nothing better: the policy's action


def test_config_validation_and_action_mapping():
    with pytest.raises(ValueError, match="lower_ranked"):
        InspectorConfig(lower_ranked="nope")
    with pytest.raises(ValueError, match="candidates"):
        InspectorConfig(candidates=(2.0,))
    np.testing.assert_allclose(InspectorConfig(acc_range=(-3, 2)).to_acceleration([-1, 0, 1]), [-3, -0.5, 2])


# --- vectorised == slow reference loops ----------------------------------------------------------------


def wiggly_paths(rng, n, points=25, seg=3.0):
    heading = rng.uniform(-np.pi, np.pi, n)[:, None] + np.cumsum(rng.normal(0, 0.08, (n, points - 1)), axis=1)
    steps = seg * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    start = rng.uniform(-25, 25, (n, 1, 2))
    xy = np.concatenate([start, start + np.cumsum(steps, axis=1)], axis=1)
    return xy, np.concatenate([np.zeros((n, 1)), np.cumsum(np.full((n, points - 1), seg), axis=1)], axis=1)


def ref_point(xy, s_path, s):
    """Scalar path point: np.interp inside, the end segments extended outside."""
    if s > s_path[-1]:
        return xy[-1] + (s - s_path[-1]) * (xy[-1] - xy[-2]) / (s_path[-1] - s_path[-2])
    if s < 0:
        return xy[0] + s * (xy[1] - xy[0]) / s_path[1]
    return np.array([np.interp(s, s_path, xy[:, 0]), np.interp(s, s_path, xy[:, 1])])


def ref_conflict_steps(xy_a, sp_a, s_a, len_a, rad_a, xy_b, sp_b, s_b, len_b, rad_b, substeps, margin):
    """Number of conflicting steps of a pair, with scalar loops."""
    count = 0
    for k in range(len(s_a) // substeps):
        hit = False
        for m in range(k * substeps, (k + 1) * substeps):
            for oa in (len_a / 4, -len_a / 4):
                for ob in (len_b / 4, -len_b / 4):
                    pa, pb = ref_point(xy_a, sp_a, s_a[m] + oa), ref_point(xy_b, sp_b, s_b[m] + ob)
                    hit |= np.linalg.norm(pa - pb) < rad_a + rad_b + margin
        count += hit
    return count


@pytest.mark.parametrize("seed", range(3))
def test_conflict_index_equals_a_reference_loop(seed):
    rng = np.random.default_rng(seed)
    n, k, sub = 6, 10, 2
    xy, sp = wiggly_paths(rng, n)
    s = np.cumsum(rng.uniform(0.5, 4.0, (n, k)), axis=1)
    length, width = rng.uniform(4, 6, n), rng.uniform(1.8, 2.2, n)
    rad = circle_radius(length, width)
    got = conflict_index(vehicle_circles(xy, sp, s, length), rad, substeps=sub, margin=0.5)
    ref = sum(
        ref_conflict_steps(xy[i], sp[i], s[i], length[i], rad[i], xy[j], sp[j], s[j], length[j], rad[j], sub, 0.5)
        for i in range(n)
        for j in range(i + 1, n)
    )
    assert got == ref


def reference_inspect(actions, cav_index, order, scene, config):
    """Algorithm 2 with scalar loops (lower_ranked="yield")."""
    n = scene.n_vehicles
    rad = circle_radius(scene.length, scene.width)
    k_all = config.horizon * config.substeps
    hv = [r for r in range(n) if r not in cav_index]
    s_hv = {
        r: _scalar_idm_rollout(
            scene.speed[r],
            [x[r] for x in scene.idm],
            scene.leader_gap[r],
            scene.leader_speed[r] if np.isfinite(scene.leader_gap[r]) else 0.0,
            config.dt,
            config.horizon,
            config.substeps,
        )
        for r in hv
    }
    cands = [[float(np.clip(a, -1, 1)), *config.candidates] for a in actions]

    def s_cav(i, c):
        a = float(config.to_acceleration(cands[i][c]))
        return rollout_constant_accel(
            np.array([scene.speed[cav_index[i]]]),
            np.array([a]),
            config.dt,
            config.horizon,
            config.substeps,
            config.speed_max,
        )[0]

    def pair(row_a, s_a, row_b, s_b):
        return ref_conflict_steps(
            scene.path_xy[row_a],
            scene.path_s[row_a],
            s_a,
            scene.length[row_a],
            rad[row_a],
            scene.path_xy[row_b],
            scene.path_s[row_b],
            s_b,
            scene.length[row_b],
            rad[row_b],
            config.substeps,
            config.margin,
        )

    chosen = {}
    out = list(actions)
    for r, i in enumerate(order):
        others = [(j, chosen[j]) for j in order[:r]] + [(j, int(np.argmin(cands[j]))) for j in order[r + 1 :]]
        ci = []
        for c in range(len(cands[i])):
            s_i = s_cav(i, c)
            assert len(s_i) == k_all
            ci.append(
                sum(pair(cav_index[i], s_i, h, s_hv[h]) for h in hv)
                + sum(pair(cav_index[i], s_i, cav_index[j], s_cav(j, cj)) for j, cj in others)
            )
        best = 0
        if ci[0] > 0:
            key = [(ci[c], abs(cands[i][c] - cands[i][0]), cands[i][c], c) for c in range(len(ci))]
            best = min(key)[3]
        chosen[i] = best
        if best:
            out[i] = cands[i][best]
    return np.array(out)


@pytest.mark.parametrize("seed", range(3))
def test_inspect_equals_a_reference_loop_on_random_scenes(seed):
    rng = np.random.default_rng(seed + 10)
    n, n_cav = 6, 3
    xy, sp = wiggly_paths(rng, n)
    # pull everyone towards the middle so that conflicts happen
    xy = xy - xy[:, :1] * 0.8
    sp = np.concatenate([np.zeros((n, 1)), np.cumsum(np.linalg.norm(np.diff(xy, axis=1), axis=-1), axis=1)], 1)
    scene = Scene(
        xy,
        sp,
        rng.uniform(3, 10, n),
        length=rng.uniform(4, 6, n),
        leader_gap=np.where(rng.random(n) < 0.5, rng.uniform(8, 30, n), np.inf),
        leader_speed=rng.uniform(0, 8, n),
        idm=IDMParams.default(n, desired_speed=9.0),
    )
    cav_index = np.array([0, 2, 4])
    actions = rng.uniform(-1, 1, n_cav)
    order = rng.permutation(n_cav)
    config = InspectorConfig(horizon=4, substeps=2, candidates=(-1.0, -0.5, 0.0, 0.5, 1.0))
    got = inspect(actions, cav_index, order, scene, config)
    np.testing.assert_allclose(got.actions, reference_inspect(actions, cav_index, order, scene, config))
