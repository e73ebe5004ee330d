"""The inspector's scene read from the simulator, and its prediction of the HVs against the simulator itself."""

from __future__ import annotations

import math

import numpy as np

from sb3_magaddpg.envs.routes import RoutePath, drives_on_from, route_points, shares_lane_ahead
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.conflict import circle_radius
from sb3_magaddpg.safety.prediction import plan_travel, predict_traffic
from sb3_magaddpg.safety.scene import CAV, HV, POSE_SPEED, STATIC, conflict_exit, gather_scene, posed_route

HORIZON, SPEED_MAX = 8.0, 12.0


def states(steps: int, seed: int, action: float | None = None, **config):
    """The env after each of ``steps`` steps of random (or constant) CAV actions, heterogeneous traffic."""
    env = make_parallel_env(traffic="heterogeneous", seed=seed, **config)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            env.reset()
        env.step({a: np.array([rng.uniform(-1, 1) if action is None else action], np.float32) for a in env.agents})
        yield env


def test_the_scene_is_the_simulators_state():
    seen_yield = seen_leader = seen_crossing = seen_parted = seen_standing = 0
    for env in states(120, seed=3, hv_arrival_rate=0.8):
        u = env.unwrapped
        vehicles = u.road.vehicles
        scene = gather_scene(u, HORIZON, SPEED_MAX)
        assert scene.ids[: len(vehicles)].tolist() == [v.vehicle_id for v in vehicles]  # then the lane changers
        at_zero = int(np.flatnonzero(scene.distances == 0.0)[0])
        for k, v in enumerate(vehicles):
            want = STATIC if v.crashed else CAV if v.is_cav else HV
            assert scene.kind[k] == want and scene.speed[k] == max(v.speed, 0.0)
            if want == STATIC:
                np.testing.assert_allclose(scene.path_xy[k, at_zero], v.position, atol=1e-9)
                continue
            # its route: a CAV's on its lanes' centre line; an HV's posed where it really is when slow
            # (posed_route), the centre line from L / 2 + L on
            centre, heading = (x[0] for x in route_points([v], scene.distances[None]))
            if want == HV:
                centre, heading = posed_route(centre, heading, scene.distances, v.position, v.heading, v.LENGTH,
                                              max(v.speed, 0.0))
                if v.speed <= 0.0:
                    np.testing.assert_allclose(centre[at_zero], v.position, atol=1e-9)
                    seen_standing += 1
            np.testing.assert_allclose(scene.path_xy[k], centre)
            np.testing.assert_allclose(scene.path_heading[k], heading)
            front, gap = u.road.front_vehicle(v)
            assert (scene.leader[k] < 0) == (front is None or front not in vehicles)
            if scene.leader[k] >= 0:
                assert vehicles[scene.leader[k]] is front and scene.leader_gap[k] == gap
                # False: the leader crosses its lane; True too behind a leader that has left its lane for the junction
                parted = drives_on_from(v, front) and not shares_lane_ahead(v, front)
                assert scene.following[k] == (shares_lane_ahead(v, front) or parted)
                seen_leader += 1
                seen_crossing += int(not scene.following[k])
                seen_parted += int(parted)
            if want == HV:
                assert scene.idm[k].tolist() == [v.target_speed_of(v), v.COMFORT_ACC_MAX, -v.COMFORT_ACC_MIN,
                                                 v.TIME_WANTED, v.DISTANCE_WANTED]
                if v.yield_stop is not None and v.yield_to in vehicles:
                    assert scene.stop_gap[k] == v.yield_stop - v.distance_travelled + v.LENGTH
                    assert vehicles[scene.stop_for[k]] is v.yield_to and scene.stop_clear[k] >= 0
                    seen_yield += 1
        assert scene.cav_rows.tolist() == [k for k, v in enumerate(vehicles) if v.is_cav and not v.crashed]
    assert seen_leader > 100 and seen_yield > 5 and seen_crossing > 10 and seen_parted > 0 and seen_standing > 0


def test_the_hvs_move_as_predicted():
    """CAVs braking (so their plans are exact): the HVs' predicted travel over 2 s against the simulator's."""
    checked, close = 0, 0
    frames = 20  # 2 s at 10 Hz
    env = None
    for step, env in enumerate(states(60, seed=11, action=-1.0, hv_arrival_rate=0.6)):
        if step % 6 or len(env.agents) < 4:
            continue
        u = env.unwrapped
        scene = gather_scene(u, HORIZON, SPEED_MAX)
        cavs = scene.cav_rows
        travel = plan_travel(scene.speed[cavs], np.full((cavs.size, 1), -3.0), 3.0, SPEED_MAX, 0.1, frames, 5)
        predicted = predict_traffic(scene, travel[:, 0], 0.1, frames)[:, -1]
        vehicles, start = list(u.road.vehicles), [v.distance_travelled for v in u.road.vehicles]
        for _ in range(4):
            if env.agents:
                env.step({a: np.array([-1.0], np.float32) for a in env.agents})
        for k, v in enumerate(vehicles):
            if scene.kind[k] == HV and v in u.road.vehicles and not v.crashed:
                checked += 1
                close += math.isclose(v.distance_travelled - start[k], predicted[k], abs_tol=0.5)
    assert checked > 40 and close >= 0.85 * checked


def test_an_hv_changing_lanes_is_on_both_lanes():
    from sb3_magaddpg.envs.geometry import local_xy

    seen = 0
    for env in states(150, seed=5, lanes=3, hv_arrival_rate=1.0):
        u = env.unwrapped
        vehicles = list(u.road.vehicles)
        changing = [v for v in vehicles if not v.is_cav and not v.crashed and v.target_lane_index != v.lane_index]
        scene = gather_scene(u, HORIZON, SPEED_MAX)
        assert scene.n_vehicles == len(vehicles) + len(changing)
        at_zero = int(np.flatnonzero(scene.distances == 0.0)[0])
        for k, v in enumerate(changing):
            row = len(vehicles) + k
            assert scene.ids[row] == v.vehicle_id and scene.kind[row] == HV
            target = u.road.network.get_lane(v.target_lane_index)
            s = local_xy(target, *v.position.tolist())[0]
            np.testing.assert_allclose(scene.path_xy[row, at_zero], target.position(s, 0.0), atol=1e-6)
            seen += 1
    assert seen > 0


def _straight(x0: float, y0: float, heading: float, n: int) -> RoutePath:
    d = np.arange(n, dtype=float)
    xy = np.array([x0, y0]) + d[:, None] * np.array([math.cos(heading), math.sin(heading)])
    return RoutePath(xy, np.full(n, heading), d)


def test_a_vehicle_on_the_stretch_only_where_it_stands_leaves_it_one_sample_on():
    """``conflict_exit`` is 0 only when the vehicle is never on the stretch (an HV waiting for it is released)."""
    other = _straight(0.0, 0.0, 0.0, 20)  # east; its footprint grown by 0.5 m spans x in [-3, 3] where it stands
    assert conflict_exit(other, _straight(-4.4, -10.0, math.pi / 2, 21)) == 1.0  # [-5.9, -2.9]: at sample 0 only
    assert conflict_exit(other, _straight(-2.0, -10.0, math.pi / 2, 21)) == 3.0  # [-3.5, -0.5]: samples 0-2
    assert conflict_exit(other, _straight(-10.0, -10.0, math.pi / 2, 21)) == 0.0  # never
    assert other.at(2.5).distances.tolist() == [3.0] and other.at(100.0).distances.tolist() == [19.0]
    assert other.start().distances.tolist() == [0.0]


def test_an_hv_stopped_turned_off_its_lane_is_covered_where_it_really_is():
    """10000086: an HV stopped in the junction 0.33 rad off its lane's heading; its footprint circles, placed
    on its route at +-L/4, must cover its real rectangle (on the centre line they do not)."""
    length, width, turn = 5.0, 2.0, 0.33
    distances = np.arange(-3.0, 20.0, 1.0)
    lane = np.stack([distances, np.zeros_like(distances)], axis=1)  # the lane: east along y = 0
    position = np.array([0.0, 0.3])  # 0.3 m off the centre line, turned left
    points, headings = posed_route(lane, np.zeros_like(distances), distances, position, turn, length)
    radius = float(circle_radius(length, width))
    axis, side = np.array([math.cos(turn), math.sin(turn)]), np.array([-math.sin(turn), math.cos(turn)])
    corners = [position + a * length / 2 * axis + b * width / 2 * side for a in (-1, 1) for b in (-1, 1)]

    def circles(route: np.ndarray) -> list[np.ndarray]:
        return [np.array([np.interp(q, distances, route[:, 0]), np.interp(q, distances, route[:, 1])])
                for q in (-length / 4, length / 4)]

    def covered(route: np.ndarray) -> bool:
        return all(min(np.linalg.norm(c - o) for o in circles(route)) <= radius + 1e-9 for c in corners)

    assert covered(points) and not covered(lane)
    np.testing.assert_allclose(headings[np.abs(distances) <= length / 2], turn)
    np.testing.assert_allclose(points[distances >= 1.5 * length], lane[distances >= 1.5 * length])
    # a moving vehicle turns with its lane: the pose fades with the speed, none from POSE_SPEED on
    half = posed_route(lane, np.zeros_like(distances), distances, position, turn, length, POSE_SPEED / 2)
    np.testing.assert_allclose(half[0], (points + lane) / 2)
    moving = posed_route(lane, np.zeros_like(distances), distances, position, turn, length, POSE_SPEED)
    np.testing.assert_allclose(moving[0], lane)


def test_box_exit_is_where_the_cavs_footprint_has_left_the_junction_box():
    from sb3_magaddpg.envs.routes import box_exit
    from sb3_magaddpg.safety.scene import ENTRY_MARGIN

    seen_inside = seen_out = 0
    for lanes in (1, 2):
        for env in states(60, seed=4 + lanes, action=1.0, lanes=lanes):
            u = env.unwrapped
            scene = gather_scene(u, HORIZON, SPEED_MAX)
            for k, row in enumerate(scene.cav_rows):
                vehicle = u.road.vehicles[row]
                centre = scene.box_exit[k] - vehicle.LENGTH / 2.0 - ENTRY_MARGIN
                assert math.isclose(centre, box_exit(vehicle), abs_tol=1e-9)
                exit_lane = next(index for index in [vehicle.lane_index, *vehicle.route] if index[0].startswith("il"))
                start = u.road.network.get_lane((exit_lane[0], exit_lane[1], exit_lane[2] or 0)).position(0.0, 0.0)
                if centre > 0:  # the route point that far ahead is the exit lane's start
                    seen_inside += vehicle.lane_index[0].startswith("ir")
                    point, _ = route_points([vehicle], np.array([[centre]]))
                    assert np.allclose(point[0, 0], start, atol=1e-6)
                else:  # on the exit lane, |centre| behind... past its start
                    seen_out += 1
                    assert vehicle.lane_index[0].startswith("il")
                    assert math.isclose(-centre, u.road.network.get_lane(vehicle.lane_index)
                                        .local_coordinates(vehicle.position)[0], abs_tol=1e-6)
    assert seen_inside and seen_out
