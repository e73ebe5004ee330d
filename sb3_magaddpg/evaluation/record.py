"""``python train_cli.py record ...``: an animated GIF of one episode, attention and inspector corrections drawn.

One frame per decision (2 Hz), rendered by highway-env's ``EnvViewer`` offscreen (``SDL_VIDEODRIVER=offscreen``),
centred on the junction (the viewer's ``observer_vehicle`` is a fixed point at the origin instead of the
first CAV). Overlays, drawn with pygame on the viewer's surface (world -> pixels by ``sim_surface.pos2pix``):

- **attention** (models with an attention actor, ``model.attention_weights``): from each live CAV a line to
  every vehicle of its observation rows with head-averaged weight >= ``min_weight``, width and opacity
  growing with the weight, in the CAV's colour; rows map to vehicles by the env's ``observe().row_ids``;
- **inspector corrections** (``--safety``): a red ring around each CAV whose last action was corrected
  (``info["safety"]["corrected"]``).

The GIF is written with Pillow at the policy frequency (one frame per 0.5 s decision, played in real time).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sb3_magaddpg.envs import SCENARIOS, scenario_config
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED, Policy, model_policy
from sb3_magaddpg.make_env import make_parallel_env

CAV_COLOURS = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48)]  # cav_0 .. cav_3
CORRECTION_COLOUR = (255, 0, 0)
AttentionFn = Callable[[np.ndarray], np.ndarray]


class AttentionSegment(NamedTuple):
    """A line from a CAV to a vehicle it attends to (world coordinates)."""

    cav: int  # index of the CAV (cav_k)
    start: tuple[float, float]
    end: tuple[float, float]
    weight: float


class _Origin:
    """A fixed point for the viewer to centre on (it reads ``.position`` only)."""

    position = np.zeros(2)


def attention_segments(weights: np.ndarray, row_ids: np.ndarray, cav_indices: list[int],
                       positions: dict[int, np.ndarray], min_weight: float = 0.02) -> list[AttentionSegment]:
    """The attention lines of the live CAVs.

    :param weights: (n_live, rows) head-averaged attention of the live CAVs, in the order of ``cav_indices``
    :param row_ids: (4, rows) vehicle id of every observation row of every CAV (-1: empty)
    :param cav_indices: the CAV index (k of ``cav_k``) of each row of ``weights``
    :param positions: vehicle id -> world position, for the vehicles on the road
    :param min_weight: lighter weights are not drawn
    :return: one segment per (CAV, attended vehicle); row 0 (the ego) is skipped
    """
    segments = []
    for n, k in enumerate(cav_indices):
        ids = row_ids[k]
        ego = int(ids[0])
        if ego not in positions:
            continue
        for row in range(1, len(ids)):
            vid, w = int(ids[row]), float(weights[n, row])
            if vid < 0 or w < min_weight or vid not in positions:
                continue
            segments.append(AttentionSegment(k, tuple(map(float, positions[ego])), tuple(map(float, positions[vid])),
                                             w))
    return segments


def _viewer(joint: Any) -> Any:
    from highway_env.envs.common.graphics import EnvViewer

    if joint.viewer is None:
        joint.viewer = EnvViewer(joint)
    joint.viewer.observer_vehicle = _Origin()
    return joint.viewer


def draw_frame(joint: Any, segments: list[AttentionSegment], corrected: list[int]) -> np.ndarray:
    """Render the current state with the overlays; an (H, W, 3) uint8 image."""
    import pygame

    viewer = _viewer(joint)
    viewer.display()
    surface = viewer.sim_surface
    overlay = pygame.Surface(surface.get_size(), pygame.SRCALPHA)
    for seg in segments:
        alpha = int(np.clip(80 + 175 * seg.weight, 0, 255))
        width = max(1, round(1 + 7 * seg.weight))
        pygame.draw.line(overlay, (*CAV_COLOURS[seg.cav % 4], alpha), surface.pos2pix(*seg.start),
                         surface.pos2pix(*seg.end), width)
    for k in corrected:
        cav = joint.controlled_vehicles[k]
        pygame.draw.circle(overlay, (*CORRECTION_COLOUR, 255), surface.pos2pix(*cav.position),
                           max(4, surface.pix(4.0)), 3)
    surface.blit(overlay, (0, 0))
    joint.enable_auto_render = False  # no extra renders inside the next simulation frames
    return viewer.get_image().copy()


def record_episode(policy: Policy, env_id: str, seed: int, out: str | Path, attention_fn: AttentionFn | None = None,
                   safety: bool = False, max_steps: int | None = None, min_weight: float = 0.02,
                   attach: Callable[[Any], None] | None = None) -> int:
    """Run one episode of ``policy`` and write it to the GIF ``out``; returns the number of frames.

    :param policy: the evaluation policy
    :param env_id: a scenario id of :data:`sb3_magaddpg.envs.SCENARIOS`
    :param seed: the scenario seed
    :param out: the ``.gif`` path
    :param attention_fn: ``(n, rows, 8) observations -> (n, rows)`` attention weights, or ``None`` (no lines)
    :param safety: run with the safety inspector (corrections are ringed)
    :param max_steps: stop after this many decisions (default: the whole episode)
    :param min_weight: attention weights below this are not drawn
    :param attach: called with the env once built (e.g. to attach the live actor to the inspector)
    """
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    from PIL import Image

    env = make_parallel_env(**scenario_config(env_id), safety=safety, render_mode="rgb_array")
    if attach is not None:
        attach(env)
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    frames: list[np.ndarray] = []
    corrected: list[int] = []
    steps = 0

    def frame(current: dict[str, np.ndarray]) -> None:
        segments: list[AttentionSegment] = []
        if attention_fn is not None and current:
            agents = list(current)
            weights = np.asarray(attention_fn(np.stack([current[a] for a in agents])))
            positions = {int(v.vehicle_id): np.asarray(v.position) for v in joint.road.vehicles}
            segments = attention_segments(weights, joint.observe().row_ids, [int(a.split("_")[1]) for a in agents],
                                          positions, min_weight)
        frames.append(draw_frame(joint, segments, corrected))

    while env.agents and (max_steps is None or steps < max_steps):
        frame(obs)
        actions = policy(obs, env)
        obs, _, _, _, infos = env.step(actions)
        corrected = [int(a.split("_")[1]) for a, info in infos.items() if info.get("safety", {}).get("corrected")]
        steps += 1
    frame({a: o for a, o in obs.items() if a in env.agents})
    env.close()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    duration = int(1000 / joint.config["policy_frequency"])
    images[0].save(out, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return len(images)


def record(argv: list[str]) -> Path:
    """``train_cli.py record``: parse the arguments and write the GIF."""
    from sb3_magaddpg.evaluation.cli import REFERENCE_POLICIES, load_model

    parser = argparse.ArgumentParser(prog="train_cli.py record", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--model", help="a trained model .zip")
    source.add_argument("--policy", choices=list(REFERENCE_POLICIES), help="a reference policy instead of a model")
    parser.add_argument("--env", default="sb3_magaddpg/Intersection-Heterogeneous-v1", choices=list(SCENARIOS))
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED, help="the scenario seed")
    parser.add_argument("--out", required=True, help="output .gif")
    parser.add_argument("--safety", action="store_true", help="run with the safety inspector, ring corrections")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many decisions")
    parser.add_argument("--min-weight", type=float, default=0.02, help="lightest attention weight drawn")
    args = parser.parse_args(argv)
    attention_fn, attach = None, None
    if args.model:
        model = load_model(args.model)
        policy = model_policy(model)
        attention_fn = getattr(model, "attention_weights", None)
        if attention_fn is not None and args.safety:
            def attach(env: Any) -> None:
                env.set_attention_source(attention_fn)
    else:
        policy = REFERENCE_POLICIES[args.policy](args.seed)
    n = record_episode(policy, args.env, args.seed, args.out, attention_fn=attention_fn, safety=args.safety,
                       max_steps=args.max_steps, min_weight=args.min_weight, attach=attach)
    print(f"wrote {args.out} ({n} frames)")
    return Path(args.out)
