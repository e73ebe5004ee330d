"""Reference implementations for the road's tests: highway-env's own searches, run as highway-env runs them."""

from __future__ import annotations

from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle


def route_network(network: RoadNetwork, route: list) -> RoadNetwork:
    """The roads of ``route`` only; a road where the route fixes the lane id holds that lane at every id."""
    sub = RoadNetwork()
    for _from, _to, _id in route:
        lanes = network.graph[_from][_to]
        sub.graph.setdefault(_from, {})[_to] = list(lanes) if _id is None else [lanes[_id]] * len(lanes)
    return sub


class RouteConnectedRoad(Road):
    """highway-env's own connected-lane search (``neighbour_vehicles_connected_lanes``) on each vehicle's route.

    The reference for our search: highway-env's ``Road.neighbour_vehicles`` run on a network of the vehicle's
    route roads, so the lanes it chains are the route's.
    """

    def neighbour_vehicles(self, vehicle: Vehicle, lane_index: tuple | None = None) -> tuple:
        lane_index = lane_index or vehicle.lane_index
        route = list(vehicle.route or [])
        if lane_index[:2] not in [index[:2] for index in route]:
            route = [(lane_index[0], lane_index[1], None), *route]
        view = Road(network=route_network(self.network, route), vehicles=self.vehicles, np_random=self.np_random,
                    neighbour_vehicles_connected_lanes=True)
        return Road.neighbour_vehicles(view, vehicle, lane_index)


def reference_neighbours(road: Road, vehicle: Vehicle, lane_index: tuple | None = None) -> tuple:
    """highway-env's connected-lane ``neighbour_vehicles`` on the vehicle's route, for any road's vehicles."""
    return RouteConnectedRoad.neighbour_vehicles(road, vehicle, lane_index)
