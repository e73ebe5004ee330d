"""The safety inspector (Algorithm 2) on hand-made scenes, and its kernels against pair-by-pair references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_magaddpg.envs.config import DRIVER_STYLES
from sb3_magaddpg.safety.conflict import conflict_points, route_positions, separations
from sb3_magaddpg.safety.inspector import InspectorConfig, default_horizon, inspect, reserved_limit, stop_limit
from sb3_magaddpg.safety.prediction import plan_travel, predict_traffic
from sb3_magaddpg.safety.scene import CAV, HV, STATIC, Scene

CONFIG = InspectorConfig()  # 8 s horizon, 0.5 s decisions, 0.1 s frames, +-3 m/s^2, 12 m/s


def normal_idm(v0: float = 9.0) -> list[float]:
    style = DRIVER_STYLES["normal"]
    return [v0, style["max_acceleration"], style["max_deceleration"], style["time_headway"],
            style["jam_distance"] + 5.0]


def scene_of(*vehicles: dict, **extra: object) -> Scene:
    """Vehicles on straight routes: dicts of ``start`` (x, y), ``heading`` [rad], ``speed``, ``kind``."""
    distances = np.arange(-2.5, 140.0, 1.0)
    xy, heading = [], []
    for v in vehicles:
        direction = np.array([math.cos(v["heading"]), math.sin(v["heading"])])
        xy.append(np.asarray(v["start"], float) + distances[:, None] * direction)
        heading.append(np.full(distances.size, v["heading"]))
    idm = np.array([normal_idm(v.get("v0", 9.0)) for v in vehicles])
    return Scene(distances, np.stack(xy), np.stack(heading), [v["speed"] for v in vehicles],
                 [v.get("kind", CAV) for v in vehicles], idm=idm, **extra)


EAST, NORTH = 0.0, math.pi / 2


def replay_conflicts(scene: Scene, executed: np.ndarray, config: InspectorConfig = CONFIG) -> int:
    """Conflict points between the CAVs when every one drives its executed action's plan (a, then braking).

    Circle to circle, pair by pair: the inspector's footprints (circles against a swept route stretch) are the
    more cautious, so a plan it passes has none here.
    """
    rows = scene.cav_rows
    travel = plan_travel(scene.speed[rows], config.to_acceleration(executed)[:, None], config.braking,
                         config.speed_max, config.frame, config.frames, config.frames_per_step)
    quarter = scene.length[rows, None] / 4.0
    circles = np.stack([route_positions(scene, rows, travel[:, 0] + quarter),
                        route_positions(scene, rows, travel[:, 0] - quarter)], axis=-2)  # (N_cav, K, 2, 2)
    total = 0
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            gaps = np.linalg.norm(circles[i][:, :, None] - circles[j][:, None, :], axis=-1).min(axis=(1, 2))
            steps = gaps.reshape(-1, config.frames_per_step).min(axis=1)
            total += int((steps < 3.7).sum())
    return total


def test_default_horizon_covers_a_stop_from_the_speed_limit_and_the_clearing_of_an_area():
    assert default_horizon(12.0, 3.0, 0.5) == pytest.approx(0.5 + 4.0 + 3.5)
    config = InspectorConfig.preset("default", dt=0.5, frame=0.1, acc_range=(-3.0, 3.0), speed_max=12.0)
    assert config.horizon == pytest.approx(8.0) and config.fallback and config.committed_first
    paper = InspectorConfig.preset("paper", dt=0.5, frame=0.1)
    assert paper.horizon == pytest.approx(2.5) and not paper.fallback and not paper.committed_first
    assert not paper.hv_braking
    with pytest.raises(ValueError, match="unknown inspector preset 'long'"):
        InspectorConfig.preset("long")
    with pytest.raises(ValueError, match="whole number of frames"):
        InspectorConfig(dt=0.5, frame=0.3)


def test_parallel_cavs_in_adjacent_lanes_pass_unchanged():
    scene = scene_of({"start": (-40, 0), "heading": EAST, "speed": 10.0},
                     {"start": (-40, 4), "heading": EAST, "speed": 10.0})
    result = inspect(np.array([1.0, 0.3]), np.array([0, 1]), scene)
    assert result.actions.tolist() == [1.0, 0.3] and not result.corrected.any()
    assert result.ci_before.tolist() == [0, 0]
    assert result.plans.shape == (2, CONFIG.frames // CONFIG.frames_per_step, 2)


def test_crossing_cavs_the_lower_ranked_yields_and_both_keep_a_way_out():
    # cav 0 east, cav 1 north, both 30 m from the crossing at 10 m/s, both proposing full throttle
    scene = scene_of({"start": (-30, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -31), "heading": NORTH, "speed": 10.0})
    proposed = np.array([1.0, 1.0])
    assert replay_conflicts(scene, proposed) > 0  # as proposed, their ways out cross
    result = inspect(proposed, np.array([0, 1]), scene)
    assert not result.corrected[0] and result.corrected[1]  # the higher-ranked one keeps its action
    assert result.ci_before[1] > 0 and result.ci_after[1] == 0
    assert replay_conflicts(scene, result.actions) == 0


def test_a_committed_lower_ranked_cav_keeps_going_and_the_higher_ranked_one_yields():
    # cav 1 is 6 m from the crossing at 6 m/s and needs 6 m to stop: it can no longer stop before the area
    scene = scene_of({"start": (-14, 0), "heading": EAST, "speed": 6.0},
                     {"start": (0, -6), "heading": NORTH, "speed": 6.0})
    proposed, prior = np.array([1.0, 0.0]), np.array([0, 1])  # the prior ranks cav 0 first
    result = inspect(proposed, prior, scene)
    assert result.committed.tolist() == [False, True]
    assert result.rank.tolist() == [1, 0]  # the committed one is inspected first and keeps its action
    assert not result.corrected[1] and result.corrected[0]
    assert replay_conflicts(scene, result.actions) == 0
    # the prior's order as it is: cav 0 plans around cav 1 braking to a stop inside the area, and cav 1, with
    # cav 0's plan fixed first, has no way out
    literal = inspect(proposed, prior, scene, InspectorConfig(committed_first=False))
    assert literal.rank.tolist() == [0, 1]


def test_an_hv_on_the_crossing_road_is_not_assumed_to_yield():
    scene = scene_of({"start": (-25, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -25), "heading": NORTH, "speed": 9.0, "kind": HV})
    result = inspect(np.array([1.0]), np.array([0]), scene)
    assert result.corrected[0] and result.ci_after[0] == 0
    assert result.blockers[0].tolist() == [1]  # what the policy's action conflicts with: the HV's row


def test_an_hv_that_yields_to_the_cav_lets_it_through():
    # the HV waits before the crossing (virtual stopped car 20 m ahead) until the CAV has driven 31 m
    scene = scene_of({"start": (-25, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -27), "heading": NORTH, "speed": 6.0, "kind": HV},
                     stop_gap=[math.inf, 20.0], stop_for=[-1, 0], stop_clear=[0.0, 31.0])
    result = inspect(np.array([1.0]), np.array([0]), scene)
    assert not result.corrected[0] and result.blockers[0].size == 0


def test_the_vehicle_ahead_may_brake_harder_than_the_cav():
    # an HV 12 m ahead at the CAV's speed: its prediction keeps the gap, its 6 m/s^2 braking would not
    vehicles = ({"start": (-40, 0), "heading": EAST, "speed": 10.0},
                {"start": (-28, 0), "heading": EAST, "speed": 10.0, "kind": HV, "v0": 10.0})
    scene = scene_of(*vehicles, leader=[1, -1], leader_gap=[12.0, math.inf])
    assert inspect(np.array([0.0]), np.array([0]), scene).corrected[0]
    assert not inspect(np.array([0.0]), np.array([0]), scene, InspectorConfig(hv_braking=False)).corrected[0]


def test_an_hv_that_may_slow_down_is_not_passed_right_behind():
    # the HV crosses 2 m ahead of the CAV's path at 6 m/s: as predicted it has cleared before the CAV arrives,
    # braking at its limit it would stop on the CAV's path
    scene = scene_of({"start": (-16, 0), "heading": EAST, "speed": 8.0},
                     {"start": (0, -2), "heading": NORTH, "speed": 6.0, "kind": HV})
    assert not inspect(np.array([0.0]), np.array([0]), scene, InspectorConfig(hv_braking=False)).corrected[0]
    result = inspect(np.array([0.0]), np.array([0]), scene)
    assert result.corrected[0] and result.ci_after[0] == 0


def test_an_hv_whose_leader_is_the_crossing_cav_is_not_a_follower():
    # the CAV crosses the lane of a stopped HV in front of it (the HV's leader search finds it on its lane)
    vehicles = ({"start": (-4, 0), "heading": EAST, "speed": 5.0},
                {"start": (3, -4.5), "heading": NORTH, "speed": 0.0, "kind": HV})
    crossing = scene_of(*vehicles, leader=[-1, 0], leader_gap=[math.inf, 5.0], following=[False, False])
    following = scene_of(*vehicles, leader=[-1, 0], leader_gap=[math.inf, 5.0], following=[False, True])
    assert inspect(np.array([1.0]), np.array([0]), crossing).corrected[0]
    assert not inspect(np.array([1.0]), np.array([0]), following).corrected[0]


def test_the_whole_queue_behind_a_braking_cav_is_left_to_brake_behind_it():
    # HV 1 follows the CAV, HV 2 (aggressive: short headway) follows HV 1; a crashed car ahead makes the CAV
    # brake fully. The HVs are predicted behind the CAV's proposal (+1), so HV 2, behind HV 1, reached the
    # braking CAV at the end of the 8 s: HV 2 is in the CAV's queue, and its rear is the queue's to keep
    # (30000084: the phantom conflict made full braking unsafe, which lifted the reservations: the CAV entered
    # the box and stood in another's path)
    scene = scene_of({"start": (0, 0), "heading": EAST, "speed": 7.35},
                     {"start": (-24, 0), "heading": EAST, "speed": 7.6, "kind": HV},
                     {"start": (-45, 0), "heading": EAST, "speed": 7.6, "kind": HV},
                     {"start": (16, 0), "heading": EAST, "speed": 0.0, "kind": STATIC},
                     leader=[3, 0, 1, -1], leader_gap=[16.0, 24.0, 21.0, math.inf],
                     following=[True, True, True, False])
    style = DRIVER_STYLES["aggressive"]
    scene.idm[2] = [9.0, style["max_acceleration"], style["max_deceleration"], style["time_headway"],
                    style["jam_distance"] + 5.0]
    assert scene.queued_behind(0).tolist() == [False, True, True, False]
    assert scene.queued_behind(1).tolist() == [False, False, True, False]
    result = inspect(np.array([1.0]), np.array([0]), scene)
    assert result.actions[0] == -1.0 and result.ci_after[0] == 0  # before: HV 2 in conflict with full braking


def test_a_crashed_vehicle_stays_where_it_is():
    scene = scene_of({"start": (-40, 0), "heading": EAST, "speed": 10.0},
                     {"start": (-15, 0), "heading": EAST, "speed": 8.0, "kind": STATIC})
    result = inspect(np.array([0.0]), np.array([0]), scene)
    assert result.corrected[0] and result.ci_after[0] == 0
    assert result.plans[0, -1, 0] < -15 - 3.7  # it stops short of the wreck


def test_the_paper_preset_does_not_see_past_its_2_5_s():
    # at 15 m/s the CAV needs 37.5 m (5 s) to stop: a wreck 45 m ahead is out of the paper's sight
    fast = {"speed_max": 15.0}
    scene = scene_of({"start": (-45, 0), "heading": EAST, "speed": 15.0},
                     {"start": (0, 0), "heading": EAST, "speed": 0.0, "kind": STATIC})
    paper = InspectorConfig.preset("paper", **fast)
    default = InspectorConfig.preset("default", **fast)
    assert not inspect(np.array([1.0]), np.array([0]), scene, paper).corrected[0]
    assert inspect(np.array([1.0]), np.array([0]), scene, default).corrected[0]


def test_without_a_safe_candidate_the_cav_brakes_fully():
    scene = scene_of({"start": (-10, 0), "heading": EAST, "speed": 12.0},
                     {"start": (0, 0), "heading": EAST, "speed": 0.0, "kind": STATIC})
    result = inspect(np.array([1.0]), np.array([0]), scene)
    assert result.actions[0] == -1.0 and result.ci_after[0] > 0


def test_bad_input_is_named():
    scene = scene_of({"start": (-40, 0), "heading": EAST, "speed": 10.0})
    with pytest.raises(ValueError, match="finite"):
        inspect(np.array([np.nan]), np.array([0]), scene)
    with pytest.raises(ValueError, match="one action per CAV"):
        inspect(np.array([0.0, 0.0]), np.array([0, 1]), scene)
    with pytest.raises(ValueError, match="lower_ranked"):
        InspectorConfig(lower_ranked="maybe")


# -- the prediction --------------------------------------------------------------------------------------
def test_a_yielding_hv_waits_until_the_vehicle_has_cleared():
    vehicles = ({"start": (-50, 0), "heading": EAST, "speed": 0.0},
                {"start": (0, -30), "heading": NORTH, "speed": 8.0, "kind": HV})
    scene = scene_of(*vehicles, stop_gap=[math.inf, 20.0], stop_for=[-1, 0], stop_clear=[0.0, 30.0])
    frames = 80
    standing = predict_traffic(scene, np.zeros((1, frames)), 0.1, frames)
    assert standing[1, -1] < 20.0 - 5.0  # it stops behind the virtual car at the entry
    passing = predict_traffic(scene, np.linspace(1.0, 60.0, frames)[None], 0.1, frames)
    assert passing[1, -1] > standing[1, -1] + 5.0 > 20.0 - 5.0  # released once the CAV has driven past 30 m


def test_an_hv_follows_its_leader_and_never_reverses():
    vehicles = ({"start": (-20, 0), "heading": EAST, "speed": 0.0, "kind": STATIC},
                {"start": (-45, 0), "heading": EAST, "speed": 9.0, "kind": HV})
    scene = scene_of(*vehicles, leader=[-1, 0], leader_gap=[math.inf, 25.0])
    travel = predict_traffic(scene, np.zeros((0, 80)), 0.1, 80)
    assert travel[0].max() == 0.0  # the wreck stays
    assert np.all(np.diff(travel[1]) >= 0) and travel[1, -1] < 25.0 - 5.0


def reference_plans(speed: float, accel: float, braking: float, vmax: float, frame: float, frames: int,
                    first: int) -> list[float]:
    """The CAV's integration in the simulator (``Vehicle.step`` with the CAV's command cut), frame by frame."""
    s, v, out = 0.0, speed, []
    for k in range(frames):
        a = accel if k < first else -braking
        a = min(max(a, -v / frame), (vmax - v) / frame)
        s += v * frame
        v += a * frame
        out.append(s)
    return out


def test_plans_equal_the_simulators_integration():
    speeds, accels = np.array([0.0, 4.0, 11.5]), np.array([-3.0, -0.7, 0.0, 1.3, 3.0])
    travel = plan_travel(speeds, np.broadcast_to(accels, (3, 5)), 3.0, 12.0, 0.1, 60, 5)
    for r, speed in enumerate(speeds):
        for c, accel in enumerate(accels):
            assert travel[r, c] == pytest.approx(reference_plans(speed, accel, 3.0, 12.0, 0.1, 60, 5), abs=1e-9)


def point_on(path: np.ndarray, d0: float, ds: float, s: np.ndarray) -> np.ndarray:
    """Points ``s`` metres along a route sampled at ``d0 + i ds`` (linear, the end segments extended)."""
    x = (np.asarray(s, dtype=float) - d0) / ds
    i = np.clip(np.floor(x).astype(int), 0, path.shape[0] - 2)
    return path[i] + (x - i)[..., None] * (path[i + 1] - path[i])


def dense_stretch_distance(point: np.ndarray, path: np.ndarray, d0: float, ds: float, a: float, b: float) -> float:
    """Distance from ``point`` to the route stretch [a, b], the stretch sampled every millimetre."""
    points = point_on(path, d0, ds, np.linspace(a, b, max(int((b - a) / 1e-3), 1) + 1))
    return float(np.linalg.norm(points - point, axis=1).min())


@pytest.mark.parametrize("seed", range(3))
def test_separations_equal_the_dense_reference(seed):
    rng = np.random.default_rng(seed)
    d0, ds, frames = -3.0, 1.0, 12
    paths = np.cumsum(rng.uniform(-1, 1, (3, 40, 2)), axis=1)  # wiggly routes, one sample per metre
    paths[:, :, 0] += np.array([0.0, 6.0, 16.0])[:, None]  # near the CAV, and farther away
    own_path = np.cumsum(rng.uniform(-1, 1, (40, 2)), axis=0)
    own_travel, own_reach = rng.uniform(0, 30, (2, frames)), 1.25
    own = np.stack([point_on(own_path, d0, ds, own_travel + own_reach),
                    point_on(own_path, d0, ds, own_travel - own_reach)], axis=-2)  # (2, K, 2, 2) circle centres
    lower = np.cumsum(rng.uniform(0, 1.5, (3, frames)), axis=1)
    upper = lower + rng.uniform(0, 6, (3, frames)) * (np.arange(3) > 0)[:, None]  # vehicle 0: one trajectory
    reach = np.array([1.25, 1.25, 0.8])
    exact = separations(own_path, own_travel, own_reach, paths, lower, upper, reach, np.full(3, np.inf), d0, ds, 5)
    cutoff = np.array([3.7, 2.0, 5.0])  # the farther ones may be a lower bound, at least the cutoff
    separation = separations(own_path, own_travel, own_reach, paths, lower, upper, reach, cutoff, d0, ds, 5)
    assert separation.shape == (2, 3, 3)
    for c in range(2):
        for m in range(3):
            for step in range(3):
                want = min(dense_stretch_distance(own[c, k, p], paths[m], d0, ds, lower[m, k] - reach[m],
                                                  upper[m, k] + reach[m])
                           for k in range(step * 5, min(step * 5 + 5, frames)) for p in range(2))
                assert want - 2e-3 <= exact[c, m, step] <= want + 1e-9
                if separation[c, m, step] != exact[c, m, step]:
                    assert cutoff[m] <= separation[c, m, step] <= exact[c, m, step]
    assert (separation != exact).any() and (separation == exact).any()
    threshold = rng.uniform(1.0, 4.0, 3)
    np.testing.assert_array_equal(conflict_points(separation, threshold), separation < threshold[None, :, None])


def test_reserved_limit_stops_a_way_out_before_the_areas_of_the_cavs_in_the_box():
    inf = math.inf
    entries = np.array([[inf, 20.0, 30.0],
                        [5.0, inf, inf],
                        [8.0, inf, inf]])  # cav 0 crosses the paths of cavs 1 and 2
    # cav 1's plan stops past its entry (6 > 5): it is in the box, cav 0 must stop before its area with it
    assert reserved_limit(entries, np.array([0.0, 6.0, 3.0]), 0, own_stop=10.0) == 20.0
    assert reserved_limit(entries, np.array([0.0, 6.0, 9.0]), 0, own_stop=10.0) == 20.0  # the nearer one
    assert reserved_limit(entries, np.array([0.0, 4.0, 7.0]), 0, own_stop=10.0) == inf  # nobody in the box
    # cav 0's own full braking passes its entry to the area with cav 1: it is in the box too, no limit there
    assert reserved_limit(entries, np.array([0.0, 6.0, 3.0]), 0, own_stop=21.0) == inf
    # cav 1 and cav 2 do not meet: cav 2 in the box sets no limit for cav 1
    assert reserved_limit(entries, np.array([0.0, 0.0, 9.0]), 1, own_stop=1.0) == inf


def test_a_cav_in_the_box_holds_its_area_until_it_has_cleared_it():
    # cav 1 is 4 m before the crossing at 10 m/s: in the box; cav 0 is 25 m away at 10 m/s and proposes full
    # throttle, whose way out (22 m of braking after the step) would stop inside the area cav 1 holds
    scene = scene_of({"start": (-25, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -4), "heading": NORTH, "speed": 10.0})
    proposed, prior = np.array([1.0, 1.0]), np.array([0, 1])
    result = inspect(proposed, prior, scene)
    assert result.committed.tolist() == [False, True] and not result.corrected[1]
    assert result.corrected[0] and result.ci_before[0] == 0  # no conflict point: the reservation corrected it
    config = CONFIG
    executed = plan_travel(scene.speed[:1], config.to_acceleration(result.actions[:1])[:, None], config.braking,
                           config.speed_max, config.frame, config.frames, config.frames_per_step)[0, 0]
    assert executed[-1] <= scene.cav_entries[0, 1]  # its way out stops before the area
    # without the rule the way out passes: cav 1 will be gone when cav 0 stops there
    assert not inspect(proposed, prior, scene, InspectorConfig(reservation=False)).corrected.any()
    with pytest.raises(ValueError, match="reservation=True needs fallback=True"):
        InspectorConfig(fallback=False)


def test_a_reservation_never_costs_safety():
    # as before, cav 1 holds the crossing; an HV coming south crosses cav 0's road 15 m ahead of it. Braking
    # (and every candidate that stops before cav 1's area) meets the HV; only the faster candidates pass in
    # front of it, and their ways out stop inside the area cav 1 holds: safety comes first
    scene = scene_of({"start": (-25, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -4), "heading": NORTH, "speed": 10.0},
                     {"start": (-15, 17), "heading": -NORTH, "speed": 10.0, "kind": HV, "v0": 10.0})
    result = inspect(np.array([-1.0, 1.0]), np.array([0, 1]), scene)
    assert result.ci_before[0] > 0 and result.ci_after[0] == 0 and result.actions[0] > 0
    stop = plan_travel(scene.speed[:1], CONFIG.to_acceleration(result.actions[:1])[:, None], CONFIG.braking,
                       CONFIG.speed_max, CONFIG.frame, CONFIG.frames, CONFIG.frames_per_step)[0, 0, -1]
    assert stop > scene.cav_entries[0, 1]  # not admissible under the reservation, and still chosen


def test_the_reserved_limit_keeps_one_route_sample_of_slack():
    inf = math.inf
    entries = np.array([[inf, 20.0], [5.0, inf]])
    stops = np.array([0.0, 6.0])  # cav 1 is in the box
    assert reserved_limit(entries, stops, 0, own_stop=10.0, ds=1.0) == 19.0  # one sample before the entry
    # braking that ends within one sample past the entry may be a sampling artefact: the area is still held
    assert reserved_limit(entries, stops, 0, own_stop=20.5, ds=1.0) == 19.0
    assert reserved_limit(entries, stops, 0, own_stop=21.5, ds=1.0) == inf  # past it for good: in the box too


def test_a_conflict_area_does_not_move_as_the_other_cav_drives_towards_it():
    """CAV 0's entry to its area with CAV 1 is where their routes cross, wherever CAV 1 is on its way there.

    (With the area looked for on a window of CAV 1's route, it began short of the crossing, grew towards CAV 0
    as CAV 1 came nearer, and a CAV that had stopped one sample before it found itself inside: 30000131.)
    """
    entries = [scene_of({"start": (-20, 0), "heading": EAST, "speed": 5.0},
                        {"start": (0, -far), "heading": NORTH, "speed": 5.0}).cav_entries[0, 1]
               for far in (10.0, 38.0, 60.0, 90.0)]
    assert np.isfinite(entries[0]) and entries == [entries[0]] * 4
    assert 20.0 - 1.0 - 5.0 / 2 - 2.0 < entries[0] <= 20.0 - 1.0 - 5.0 / 2  # its front, grown, at CAV 1's side


def test_a_cav_standing_inside_an_area_is_in_the_box():
    inf = math.inf
    entries = np.array([[inf, 0.0], [12.0, inf]])  # cav 0 stands inside its area with cav 1
    stops = np.array([0.0, 5.0])
    assert reserved_limit(entries, stops, 1, own_stop=5.0, ds=1.0) == 11.0  # cav 0 holds it: cav 1 waits
    assert reserved_limit(entries, np.array([0.0, 13.0]), 0, own_stop=0.0, ds=1.0) == inf  # inside: no limit


def test_wait_outside_keeps_a_cav_out_of_the_box_while_one_in_it_crosses_its_path():
    """The ring of 30000131: CAV 3 is in the box; CAV 2's first area is with CAV 1 (outside), its second with 3."""
    inf = math.inf
    entries = np.array([[inf, 18.0, inf, 10.0],  # each CAV's distance to its area with each other CAV
                        [10.0, inf, 18.0, inf],
                        [inf, 7.0, inf, 15.0],
                        [20.0, inf, 0.0, inf]])  # CAV 3 is inside its area with CAV 2
    stops = np.array([9.0, 9.0, 0.0, 5.0])
    assert reserved_limit(entries, stops, 2, own_stop=3.0, ds=1.0) == 14.0  # before its area with CAV 3 only
    assert reserved_limit(entries, stops, 2, own_stop=3.0, ds=1.0, wait_outside=True) == 6.0  # before its first
    # CAV 1 shares no area with CAV 3 (opposite left turns) and may enter; CAV 3 itself is not held
    assert reserved_limit(entries, stops, 1, own_stop=3.0, ds=1.0, wait_outside=True) == inf
    assert reserved_limit(entries, stops, 3, own_stop=0.0, ds=1.0, wait_outside=True) == inf
    # a CAV already in the box (inside its first area) is held before its area with the CAV in the box only
    inside = entries.copy()
    inside[2, 1] = 0.0
    assert reserved_limit(inside, stops, 2, own_stop=1.0, ds=1.0, wait_outside=True) == 14.0


def test_a_standing_hv_is_passed_closer_than_a_moving_one():
    """``standing_margin``: an HV at rest over the whole horizon (here waiting for the CAV) has no motion to
    mispredict; its front circle is 3.65 m from the CAV's path: beyond 3.20 + 0.25, within 3.20 + 0.5."""
    scene = scene_of({"start": (-20, 0), "heading": EAST, "speed": 8.0},
                     {"start": (0, -4.9), "heading": NORTH, "speed": 0.0, "kind": HV},
                     stop_gap=[math.inf, 1.0], stop_for=[-1, 0], stop_clear=[0.0, 1e3])
    assert CONFIG.standing_margin == 0.25 and CONFIG.margin == 0.5
    assert not inspect(np.array([1.0]), np.array([0]), scene).corrected[0]
    assert inspect(np.array([1.0]), np.array([0]), scene, InspectorConfig(standing_margin=0.5)).corrected[0]
    paper = InspectorConfig.preset("paper")
    assert paper.standing_margin == paper.margin
    with pytest.raises(ValueError, match="standing_margin"):
        InspectorConfig(standing_margin=-0.1)


def way_out_stop(scene: Scene, action: float, config: InspectorConfig = CONFIG) -> float:
    """Where CAV 0's plan under ``action`` (one step, then full braking) comes to a stop [m]."""
    travel = plan_travel(scene.speed[:1], config.to_acceleration(np.array([action]))[:, None], config.braking,
                         config.speed_max, config.frame, config.frames, config.frames_per_step)
    return float(travel[0, 0, -1])


def test_stop_limit_is_one_sample_before_the_nearest_area_the_cav_can_still_stop_before():
    inf = math.inf
    assert stop_limit(np.array([inf, 20.0, 30.0]), own_stop=10.0, ds=1.0) == 19.0
    assert stop_limit(np.array([inf, 20.0, 12.0]), own_stop=10.0, ds=1.0) == 11.0  # the nearer one
    assert stop_limit(np.array([0.0, 20.0]), own_stop=10.0, ds=1.0) == 19.0  # inside the first: no limit there
    assert stop_limit(np.array([8.0, 20.0]), own_stop=10.0, ds=1.0) == 19.0  # its braking passes the first
    assert stop_limit(np.array([inf, inf]), own_stop=10.0) == inf and stop_limit(np.zeros(0), 1.0) == inf


def committed_hv_scene(hv_entry: float, cav_speed: float = 10.0) -> Scene:
    """CAV 0 driving east towards the road of an HV that stands waiting for it 6 m south of its path (as the
    road's rule 1 has it when the CAV's nose is in the area and the HV cannot stop); the HV is committed to
    their area ``hv_entry`` metres ahead of the CAV."""
    return scene_of({"start": (-25, 0), "heading": EAST, "speed": cav_speed},
                    {"start": (0, -9), "heading": NORTH, "speed": 0.0, "kind": HV},
                    stop_gap=[math.inf, 1.0], stop_for=[-1, 0], stop_clear=[0.0, 1e3],
                    hv_entries=[[math.inf, hv_entry]])


def test_a_way_out_stops_before_the_area_of_an_hv_committed_to_it():
    scene = committed_hv_scene(hv_entry=20.0)
    # full throttle, then braking from 11.5 m/s, stops 27 m on: inside the area the HV holds
    assert way_out_stop(scene, 1.0) > 20.0
    result = inspect(np.array([1.0]), np.array([0]), scene)
    assert result.corrected[0] and result.ci_before[0] == 0  # no conflict point: the HV's commitment corrected it
    assert way_out_stop(scene, float(result.actions[0])) <= 19.0
    # the rule off: the waiting HV is no conflict point, and the proposal passes
    assert not inspect(np.array([1.0]), np.array([0]), scene, InspectorConfig(hv_commitment=False)).corrected[0]
    assert not InspectorConfig.preset("paper").hv_commitment
    with pytest.raises(ValueError, match="hv_commitment=True needs fallback=True"):
        InspectorConfig(fallback=False, reservation=False)
    with pytest.raises(ValueError, match=r"Scene.hv_entries must be \(N_cav=1, N=2\)"):
        scene_of({"start": (0, 0), "heading": EAST, "speed": 0.0},
                 {"start": (9, 9), "heading": EAST, "speed": 0.0, "kind": HV}, hv_entries=[[1.0]])


def test_a_waiting_cav_goes_with_the_largest_safe_candidate():
    free = scene_of({"start": (-25, 0), "heading": EAST, "speed": 0.0})
    result = inspect(np.array([-1.0]), np.array([0]), free)
    assert result.actions[0] == 1.0 and result.corrected[0] and result.released[0] and result.ci_after[0] == 0
    # slow and staying slow: waiting too (2 m/s + 1.5 m/s^2 x 0.5 s < 3 m/s)
    slow = scene_of({"start": (-25, 0), "heading": EAST, "speed": 2.0})
    assert inspect(np.array([0.5]), np.array([0]), slow).released[0]
    # not waiting: faster than release_speed, or speeding up past it
    moving = scene_of({"start": (-25, 0), "heading": EAST, "speed": 8.0})
    assert not inspect(np.array([-1.0]), np.array([0]), moving).corrected[0]
    assert not inspect(np.array([1.0]), np.array([0]), slow).corrected[0]
    # the rule off
    off = inspect(np.array([-1.0]), np.array([0]), free, InspectorConfig(release_speed=0.0))
    assert off.actions[0] == -1.0 and not off.released[0] and InspectorConfig.preset("paper").release_speed == 0.0
    with pytest.raises(ValueError, match="release_speed must be >= 0"):
        InspectorConfig(release_speed=-1.0)


def test_a_waiting_cav_is_not_released_into_what_others_hold():
    # standing 0.9 m before the area of a committed HV: every candidate but braking stops in it
    held = committed_hv_scene(hv_entry=0.9, cav_speed=0.0)
    result = inspect(np.array([-1.0]), np.array([0]), held)
    assert result.actions[0] == -1.0 and not result.released[0]
    # a few metres before it: it creeps, no further than one sample before the area
    near = committed_hv_scene(hv_entry=4.0, cav_speed=0.0)
    result = inspect(np.array([-1.0]), np.array([0]), near)
    assert result.released[0] and way_out_stop(near, float(result.actions[0])) <= 3.0
    # an HV about to cross just ahead of its front: no candidate that goes is safe
    crossing = scene_of({"start": (0, 0), "heading": EAST, "speed": 0.0},
                        {"start": (5, -12), "heading": NORTH, "speed": 9.0, "kind": HV})
    result = inspect(np.array([-1.0]), np.array([0]), crossing)
    assert not result.released[0] and result.actions[0] == -1.0


GO, BRAKING = InspectorConfig(go_plans=True), InspectorConfig(go_plans=False)  # (go plans are the default)


def go_plan_travel(scene: Scene, action: float, config: InspectorConfig = GO) -> np.ndarray:
    """(frames,) the travel of the single CAV's go plan under ``action`` (full throttle out of the box, braking)."""
    return plan_travel(scene.speed[:1], config.to_acceleration(np.array([action]))[:, None], config.braking,
                       config.speed_max, config.frame, config.frames, config.frames_per_step, True,
                       scene.box_exit[:1], config.throttle)[0, 0]


def test_go_plans_brake_once_out_of_the_box():
    assert InspectorConfig().go_plans and not InspectorConfig.preset("paper").go_plans
    scene = scene_of({"start": (-6, 0), "heading": EAST, "speed": 4.0}, box_exit=[16.0])
    travel = go_plan_travel(scene, 1.0)
    speed = np.diff(np.concatenate([[0.0], travel])) / GO.frame
    out = int(np.argmax(travel >= 16.0))  # the first frame past the box's exit
    assert np.all(np.diff(speed[: out + 1]) > 0)  # full throttle until then
    assert np.all(np.diff(speed[out + 1 :]) <= 0) and speed[-1] == 0.0  # then full braking to a standstill
    # a braking plan is a go plan whose exit is behind the CAV (0, the default)
    braking = plan_travel(scene.speed[:1], np.array([[3.0]]), 3.0, 12.0, 0.1, GO.frames, 5)[0, 0]
    zero = plan_travel(scene.speed[:1], np.array([[3.0]]), 3.0, 12.0, 0.1, GO.frames, 5, True, np.zeros(1), 3.0)
    assert zero[0, 0].tobytes() == braking.tobytes()
    with pytest.raises(ValueError, match="go_plans=True needs fallback=True"):
        InspectorConfig(go_plans=True, fallback=False, reservation=False, hv_commitment=False)


def test_a_cav_too_close_to_stop_clear_of_an_hvs_path_goes_through_on_a_go_plan():
    # 6 m before the HV's lane at 4 m/s: braking stops it with its nose in the HV's path as the HV comes (9 m/s,
    # 30 m away); full throttle clears the path long before
    scene = scene_of({"start": (-6, 0), "heading": EAST, "speed": 4.0},
                     {"start": (0, -30), "heading": NORTH, "speed": 9.0, "kind": HV}, box_exit=[16.0])
    braking_only = inspect(np.array([1.0]), np.array([0]), scene, BRAKING)
    assert braking_only.ci_after[0] > 0 and braking_only.actions[0] == -1.0  # no way out: full braking
    going = inspect(np.array([1.0]), np.array([0]), scene, GO)
    assert not going.corrected[0] and going.going[0] and going.ci_after[0] == 0
    travel = go_plan_travel(scene, 1.0)
    hv = predict_traffic(scene, travel[None], GO.frame, GO.frames)[1]
    cav_x, hv_y = -6.0 + travel, -30.0 + hv
    # (circle centres a quarter length from each car's centre; radius sum plus margin 3.7 m)
    gap = np.hypot(np.maximum(cav_x - 1.25, 0.0), np.minimum(hv_y + 1.25, 0.0))
    assert gap.min() > 3.7
    assert np.allclose(going.plans[0, :, 0], -6.0 + travel[GO.frames_per_step - 1 :: GO.frames_per_step])


def test_a_cav_that_can_brake_safely_keeps_braking_as_its_way_out():
    # far from the HV's lane: the braking plan of a is safe, so the go plans are not its way out
    scene = scene_of({"start": (-40, 0), "heading": EAST, "speed": 8.0},
                     {"start": (0, -30), "heading": NORTH, "speed": 9.0, "kind": HV}, box_exit=[50.0])
    result = inspect(np.array([0.0]), np.array([0]), scene, GO)
    assert not result.corrected[0] and not result.going[0]
    assert result.actions.tobytes() == inspect(np.array([0.0]), np.array([0]), scene, BRAKING).actions.tobytes()


def test_going_cavs_are_inspected_first_and_seen_on_their_go_plan():
    # cav 1 has just crossed into cav 0's path; cav 0, 25 m before it at 10 m/s, wants full throttle
    scene = scene_of({"start": (-25, 0), "heading": EAST, "speed": 10.0},
                     {"start": (0, -3), "heading": NORTH, "speed": 4.0}, box_exit=[35.0, 13.0])
    # without going flags: cav 1 (inside, committed) first; cav 0 brakes for cav 1's braking plan inside the area
    result = inspect(np.array([1.0, 1.0]), np.array([0, 1]), scene, GO)
    assert result.rank.tolist() == [1, 0] and result.corrected[0]
    # both going: cav 0 first by the prior, seeing cav 1 on its go plan, out of its way in time
    both = inspect(np.array([1.0, 1.0]), np.array([0, 1]), scene, GO, going=np.array([True, True]))
    assert both.rank.tolist() == [0, 1] and not both.corrected.any() and both.going.all()
    # the flags do nothing without go plans
    plain = inspect(np.array([1.0, 1.0]), np.array([0, 1]), scene, BRAKING, going=np.array([True, True]))
    assert plain.rank.tolist() == [1, 0] and not plain.going.any()


def test_a_going_cav_that_proposes_to_brake_where_it_cannot_is_kept_going():
    # 7 m before the HV's lane at 6 m/s, the HV 18 m from the CAV's lane at 9 m/s: a full step of braking leaves
    # no time to get out of its way after
    scene = scene_of({"start": (-7, 0), "heading": EAST, "speed": 6.0},
                     {"start": (0, -18), "heading": NORTH, "speed": 9.0, "kind": HV}, box_exit=[17.0])
    result = inspect(np.array([-1.0]), np.array([0]), scene, GO, going=np.array([True]))
    assert result.corrected[0] and result.going[0] and result.ci_after[0] == 0 and result.actions[0] > -1.0
    assert result.ci_before[0] > 0  # (its braking plan stops in the HV's path)
