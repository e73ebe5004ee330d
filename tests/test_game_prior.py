"""Algorithm 1 (game prior) on known attention matrices, and the stand-in prior."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_magaddpg.safety import (
    PriorityScore,
    Scene,
    cav_order,
    fcfs_score,
    first_come_first_served,
    game_prior,
    global_attention,
    interaction_objects,
    level_rank,
)


def test_threshold_distance_and_ego_row_are_respected():
    attention = np.array([[0.50, 0.30, 0.04, 0.10, 0.06]])
    row_ids = np.array([[7, 1, 2, 3, 4]])
    distances = np.array([[0.0, 10.0, 10.0, 45.0, 39.9]])
    obj = interaction_objects(attention, row_ids, distances, dis_0=40.0, delta_0=0.05, q_max=5)
    # row 0 (ego) never, row 2 below delta_0, row 3 beyond dis_0 (the paper's ">" is a typo)
    assert obj.selected.tolist() == [[False, True, False, False, True]]
    assert obj.ids.tolist() == [[1, 4, -1, -1, -1]]
    np.testing.assert_allclose(obj.weights, [[0.30, 0.06, 0, 0, 0]])


def test_absent_rows_and_boundaries_are_not_selected():
    attention = np.array([[0.2, 0.4, 0.05, 0.3]])
    row_ids = np.array([[0, -1, 2, 3]])
    distances = np.array([[0.0, 1.0, 1.0, 40.0]])
    obj = interaction_objects(attention, row_ids, distances)
    # absent row, attention == delta_0 and distance == dis_0 are all excluded (strict inequalities)
    assert not obj.selected.any()
    assert (obj.ids == -1).all()


def test_q_cap_keeps_the_most_attended_in_descending_order():
    attention = np.array([[0.0, 0.10, 0.30, 0.08, 0.20, 0.12, 0.20]])
    row_ids = np.array([[9, 1, 2, 3, 4, 5, 6]])
    distances = np.full((1, 7), 5.0)
    obj = interaction_objects(attention, row_ids, distances, q_max=3)
    # 0.30, then the 0.20 tie in row order (4 before 6); 0.12 and below are cut by Q = 3
    assert obj.ids.tolist() == [[2, 4, 6]]
    assert obj.selected.sum() == 3


def test_fewer_rows_than_q_pads():
    obj = interaction_objects(np.array([[0.5, 0.5]]), np.array([[0, 1]]), np.array([[0.0, 3.0]]), q_max=5)
    assert obj.ids.shape == (1, 5)
    assert obj.ids[0].tolist() == [1, -1, -1, -1, -1]


def test_global_attention_matches_vehicles_by_identity_not_row():
    # CAV 10 sees HV 3 in row 1 and CAV 11 in row 2; CAV 11 sees them in the opposite rows
    attention = np.array([[0.2, 0.5, 0.3], [0.1, 0.25, 0.65]])
    row_ids = np.array([[10, 3, 11], [11, 10, 3]])
    distances = np.full((2, 3), 10.0)
    bat = global_attention(interaction_objects(attention, row_ids, distances))
    assert bat.ids.tolist() == [3, 10, 11]
    np.testing.assert_allclose(bat.score, [0.5 + 0.65, 0.25, 0.3])


def test_global_attention_only_counts_selecting_cavs():
    attention = np.array([[0.2, 0.5, 0.3], [0.1, 0.88, 0.02]])
    row_ids = np.array([[10, 3, 11], [11, 5, 3]])
    distances = np.array([[0.0, 10.0, 10.0], [0.0, 50.0, 10.0]])
    bat = global_attention(interaction_objects(attention, row_ids, distances), vehicle_ids=[3, 5, 10, 11])
    # CAV 11 selected nobody: HV 5 is too far, HV 3 below the threshold
    np.testing.assert_allclose(bat.score, [0.5, 0.0, 0.0, 0.3])


def test_level_rank_orders_by_global_attention_and_ties_deterministically():
    priority = PriorityScore(np.array([1, 2, 3, 4]), np.array([0.2, 0.9, 0.0, 0.2]))
    cav_ids = np.array([4, 3, 2, 1])
    # 2 first (0.9); 4 and 1 tie at 0.2 -> position in cav_ids (4 first); then 3
    assert level_rank(cav_ids, priority).tolist() == [2, 0, 3, 1]
    # a tie-break score overrides the position
    assert level_rank(cav_ids, priority, tie_break=np.array([0.0, 0.0, 0.0, 1.0])).tolist() == [2, 3, 0, 1]
    # CAVs no one selected score 0
    assert level_rank(np.array([7, 8]), PriorityScore(np.array([], int), np.array([]))).tolist() == [0, 1]


def test_game_prior_end_to_end_ranks_the_most_attended_cav_first():
    # three CAVs (ids 0, 1, 2) and an HV (id 5); everyone looks mostly at CAV 2
    attention = np.array(
        [
            [0.1, 0.2, 0.6, 0.1],  # CAV 0 sees 1, 2, 5
            [0.1, 0.1, 0.7, 0.1],  # CAV 1 sees 0, 2, 5
            [0.2, 0.3, 0.4, 0.1],  # CAV 2 sees 5, 1, 0
        ]
    )
    row_ids = np.array([[0, 1, 2, 5], [1, 0, 2, 5], [2, 5, 1, 0]])
    prior = game_prior(attention, row_ids, np.full((3, 4), 20.0), cav_ids=np.array([0, 1, 2]))
    # BAt: CAV 2 = 0.6 + 0.7, CAV 1 = 0.2 + 0.4, CAV 0 = 0.1 + 0.1
    assert prior.order.tolist() == [2, 1, 0]
    assert prior.rank.tolist() == [2, 1, 0]


def _reference_algorithm_1(attention, row_ids, distances, dis_0, delta_0, q_max):
    """Slow loop, Algorithm 1 as written (with "<" on line 6)."""
    chosen = []
    for i in range(attention.shape[0]):
        po = []
        for j in range(1, attention.shape[1]):
            if row_ids[i, j] >= 0 and distances[i, j] < dis_0 and attention[i, j] > delta_0:
                po.append((attention[i, j], j))
                po.sort(key=lambda x: (-x[0], x[1]))
                if len(po) > q_max:
                    po.pop()
        chosen.append([(int(row_ids[i, j]), w) for w, j in po])
    bat: dict[int, float] = {}
    for objs in chosen:
        for vid, w in objs:
            bat[vid] = bat.get(vid, 0.0) + w
    return chosen, bat


@pytest.mark.parametrize("seed", range(5))
def test_vectorised_algorithm_1_equals_the_reference_loop(seed):
    rng = np.random.default_rng(seed)
    n_cav, m, n_ids = 4, 9, 12
    attention = rng.dirichlet(np.ones(m), size=n_cav)
    attention[:, 3] = attention[:, 4]  # exact ties
    row_ids = np.stack([rng.permutation(n_ids)[:m] for _ in range(n_cav)])
    row_ids[rng.random((n_cav, m)) < 0.15] = -1
    distances = rng.uniform(0, 60, (n_cav, m))
    obj = interaction_objects(attention, row_ids, distances, 40.0, 0.05, 3)
    chosen, bat = _reference_algorithm_1(attention, row_ids, distances, 40.0, 0.05, 3)
    for i in range(n_cav):
        ids = [v for v in obj.ids[i].tolist() if v >= 0]
        assert ids == [vid for vid, _ in chosen[i]]
    got = global_attention(obj)
    assert got.ids.tolist() == sorted(bat)
    np.testing.assert_allclose(got.score, [bat[k] for k in sorted(bat)])


def _straight(start, direction, length=40.0):
    distances = np.arange(-2.5, length + 0.5, 1.0)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start, float) + distances[:, None] * d, np.full(distances.size, math.atan2(d[1], d[0])), distances


def crossing_scene(speeds):
    """Three CAVs: a east and b north towards one crossing (a 20 m, b 30 m from it), c far away."""
    paths = [_straight((-20, 0), (1, 0)), _straight((0, -30), (0, 1)), _straight((-20, 200), (1, 0))]
    return Scene(paths[0][2], np.stack([p[0] for p in paths]), np.stack([p[1] for p in paths]), speeds,
                 np.zeros(3, dtype=int))


def test_the_stand_in_prior_is_first_come_first_served_at_the_conflict_areas():
    scene = crossing_scene([8.0, 8.0, 8.0])
    entries = scene.cav_entries  # the road's conflict areas (footprints 6 x 3 m)
    assert entries[0, 1] == pytest.approx(20 - 3.0 - 1.5, abs=0.6)  # half a footprint's length and width
    assert entries[1, 0] == pytest.approx(entries[0, 1] + 10, abs=0.6)
    assert np.isinf(entries[0, 2]) and np.isinf(entries[2, 0]) and np.isinf(np.diag(entries)).all()
    score = fcfs_score(entries, scene.speed)
    assert cav_order(score).tolist() == [0, 1, 2] and score[2] == 0.0  # a is closer; c has no conflict
    prior = first_come_first_served(np.array([5, 6, 7]), entries, np.array([2.0, 12.0, 8.0]))
    assert level_rank(np.array([5, 6, 7]), prior).tolist() == [1, 0, 2]  # b much faster: it arrives first


def test_cav_order_uses_algorithm_1_when_attention_is_given_and_the_stand_in_breaks_ties():
    attention = np.array([[0.5, 0.0, 0.5], [0.5, 0.5, 0.0], [1.0, 0.0, 0.0]])
    row_ids = np.array([[10, 11, 12], [11, 10, 12], [12, 10, 11]])
    distances = np.array([[0.0, 10.0, 10.0], [0.0, 10.0, 10.0], [0.0, 10.0, 10.0]])
    order = cav_order(np.array([0.1, 0.9, 0.5]), attention, row_ids, distances, np.array([10, 11, 12]))
    assert order.tolist() == [2, 0, 1]  # cav 12 is attended by cav 10, cav 10 by cav 11; 11 by nobody
    assert cav_order(np.array([0.1, 0.9, 0.5])).tolist() == [1, 2, 0]
