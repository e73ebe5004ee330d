"""Episode GIFs: every simulation frame written, the junction framed, attention lines mapped to the right vehicles
and drawn, corrections ringed, labels and legend drawn, MP4 with an encoder."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from PIL import Image

from sb3_magaddpg.evaluation import model_policy, random_policy
from sb3_magaddpg.evaluation.record import VIEW, attention_segments, draw_frame, record_episode
from sb3_magaddpg.make_env import make_parallel_env, make_vec_env

CAV_ONLY = "sb3_magaddpg/Intersection-CAVOnly-v2"


def _frames(path) -> list[np.ndarray]:
    image = Image.open(path)
    out = []
    for k in range(image.n_frames):
        image.seek(k)
        out.append(np.asarray(image.convert("RGB")))
    return out


def test_attention_segments_map_rows_to_vehicles() -> None:
    row_ids = np.array([[0, 1, 7, -1], [1, 0, 7, -1], [2, 0, 1, -1], [3, 0, 1, -1]])
    weights = np.array([[0.5, 0.3, 0.2, 0.0], [0.9, 0.01, 0.09, 0.0]])  # cav_0 and cav_1 live
    positions = {0: np.array([0.0, 10.0]), 1: np.array([10.0, 0.0]), 7: np.array([-5.0, -5.0])}
    segments = attention_segments(weights, row_ids, [0, 1], positions, min_weight=0.02)
    assert [(s.cav, s.end, s.weight) for s in segments] == [(0, (10.0, 0.0), 0.3), (0, (-5.0, -5.0), 0.2),
                                                            (1, (-5.0, -5.0), 0.09)]
    assert all(s.start == tuple(positions[s.cav]) for s in segments)  # from the ego CAV
    assert attention_segments(weights, row_ids, [0, 1], {1: positions[1]}) == []  # cav_0 gone, cav_1's targets gone


def test_random_policy_gif(tmp_path) -> None:
    out = tmp_path / "random.gif"
    n = record_episode(random_policy(0), "sb3_magaddpg/Intersection-Heterogeneous-v2", seed=5, out=out, max_steps=6)
    frames = _frames(out)
    assert n == len(frames) == 1 + 6 * 5 and frames[0].shape == (600, 600, 3)  # every frame: 5 per decision
    assert all((a != b).any() for a, b in itertools.pairwise(frames))  # vehicles move and the clock runs
    assert Image.open(out).info["duration"] == 100  # real time at 10 Hz


def _visible_cavs(joint) -> list[int]:
    return [k for k, cav in enumerate(joint.controlled_vehicles) if np.abs(cav.position).max() < VIEW - 6]


def test_the_frame_shows_the_junction_with_labels_and_legend() -> None:
    env = make_parallel_env(traffic="cav_only", lanes=1, seed=0, render_mode="rgb_array")
    env.reset(seed=0)
    joint = env.unwrapped
    visible = _visible_cavs(joint)
    assert visible
    labelled = draw_frame(joint, [], [], ranks={k: k for k in range(4)})
    assert joint.viewer.sim_surface.scaling == pytest.approx(600 / (2 * VIEW))  # 100 m across, not the 200 m map
    colours = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48))
    for k in visible:
        assert (labelled == colours[k]).all(axis=2).sum() > 400  # the CAV and its label in its colour
    light = (labelled[:150, :150] > 200).all(axis=2)
    assert light.mean() > 0.3  # the legend's light panel, top left, over the grey ground
    env.close()


def test_mp4_output(tmp_path) -> None:
    import imageio.v3 as iio

    out = tmp_path / "episode.mp4"
    n = record_episode(random_policy(0), CAV_ONLY, seed=5, out=out, max_steps=2)
    assert n == 11 and sum(1 for _ in iio.imiter(out)) == 11


def test_correction_ring_is_drawn() -> None:
    env = make_parallel_env(traffic="cav_only", lanes=1, seed=0, render_mode="rgb_array")
    env.reset(seed=0)
    k = _visible_cavs(env.unwrapped)[0]
    plain = draw_frame(env.unwrapped, [], [])
    ringed = draw_frame(env.unwrapped, [], [k])
    changed = (plain != ringed).any(axis=2)
    assert changed.any()
    assert (ringed[changed] == [255, 0, 0]).all(axis=1).mean() > 0.5  # red
    env.close()


@pytest.fixture(scope="module")
def tiny_attention_model():
    from sb3_magaddpg import AttentionMADDPG

    venv = make_vec_env(CAV_ONLY, n_envs=1, seed=0)
    model = AttentionMADDPG("MlpPolicy", venv, buffer_size=2_000, learning_starts=100, train_freq=100,
                            gradient_steps=1, seed=0, device="cpu")
    model.learn(300)
    return model


def test_attention_lines_are_drawn(tmp_path, tiny_attention_model) -> None:
    policy = model_policy(tiny_attention_model)
    with_lines, without = tmp_path / "attention.gif", tmp_path / "plain.gif"
    record_episode(policy, CAV_ONLY, seed=3, out=with_lines, attention_fn=tiny_attention_model.attention_weights,
                   max_steps=2)
    record_episode(policy, CAV_ONLY, seed=3, out=without, max_steps=2)
    a, b = _frames(with_lines), _frames(without)
    assert len(a) == len(b) == 11
    differs = (a[0] != b[0]).any(axis=2)
    assert differs.sum() > 100  # the lines between the four CAVs


def test_record_subcommand_with_a_reference_policy(tmp_path) -> None:
    from train_cli import main

    out = tmp_path / "fcfs.gif"
    main(["record", "--policy", "fcfs", "--env", CAV_ONLY, "--seed", "1", "--out", str(out), "--max-steps", "2",
          "--safety"])
    assert len(_frames(out)) == 11
