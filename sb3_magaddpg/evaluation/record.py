"""``python train_cli.py record ...``: a GIF (or MP4) of one episode, attention and inspector corrections drawn.

Every simulation frame is drawn (10 Hz by default, played in real time), rendered by highway-env's
``EnvViewer`` offscreen (``SDL_VIDEODRIVER=offscreen``; ``dummy`` gives black frames), framed on the junction:
a square of ``2 * view`` metres (default 100 m) centred on it, not the whole 200 m map. Drawn over the road
(world -> pixels by ``sim_surface.pos2pix``):

- vehicles coloured by who drives: each CAV in its own colour (cav_0..3: red, green, blue, orange), HVs by
  driver style (aggressive, normal, timid), crashed vehicles dark;
- each CAV's label, in its colour: its id, speed and, with the inspector, its rank (0 = inspected first);
- **attention** (models with an attention actor, ``model.attention_weights``): from each live CAV a line to
  every vehicle of its observation rows with head-averaged weight >= ``min_weight``, width and opacity
  growing with the weight, in the CAV's colour; rows map to vehicles by the env's ``observe().row_ids``; the
  weights of a decision are drawn during its frames, from the vehicles' current positions;
- **inspector corrections**: a red ring around each CAV whose action of the current decision was corrected
  (``info["safety"]["corrected"]``);
- the time and a legend.

A frame's road image is taken during the simulation; its overlays are drawn when the decision's infos
(corrections, ranks) are known, at the end of the decision. ``.gif`` is written with Pillow; ``.mp4`` with
imageio's ffmpeg writer (``pip install imageio-ffmpeg``).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sb3_magaddpg.envs import scenario_config
from sb3_magaddpg.evaluation.rollout import EVALUATION_SEED, Policy, every_frame, frame_time
from sb3_magaddpg.evaluation.writer import check_out_file
from sb3_magaddpg.make_env import make_parallel_env

CAV_COLOURS = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48)]  # cav_0 .. cav_3
HV_STYLE_COLOURS = {"aggressive": (145, 30, 180), "normal": (120, 120, 120), "timid": (70, 200, 200)}
CRASHED_COLOUR = (40, 40, 40)
CORRECTION_COLOUR = (255, 0, 0)
TEXT_COLOUR = (0, 0, 0)
VIEW = 50.0  # [m] half side of the framed square around the junction
OUTPUT_SUFFIXES = (".gif", ".mp4")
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


def _viewer(joint: Any, view: float) -> Any:
    from highway_env.envs.common.graphics import EnvViewer

    if joint.viewer is None:
        width = joint.config["screen_width"]
        joint.viewer = EnvViewer(joint, config={**joint.config, "scaling": width / (2 * view)})
    joint.viewer.observer_vehicle = _Origin()
    return joint.viewer


def _paint_vehicles(joint: Any) -> None:
    """Set the colour highway-env draws each vehicle with (``vehicle.color``): CAV index, HV style, crashed."""
    for k, cav in enumerate(joint.controlled_vehicles):
        cav.color = CRASHED_COLOUR if cav.crashed else CAV_COLOURS[k % 4]
    for vehicle in joint.road.vehicles:
        if not vehicle.is_cav:
            vehicle.color = CRASHED_COLOUR if vehicle.crashed else HV_STYLE_COLOURS.get(
                getattr(vehicle, "style", "normal"), HV_STYLE_COLOURS["normal"])


@dataclass
class Snapshot:
    """One simulation frame: the rendered road and vehicles, and what the overlays need of the state."""

    surface: Any  # a pygame.Surface copy of the viewer's road surface
    time_s: float
    positions: dict[int, np.ndarray]  # vehicle id -> position, vehicles on the road
    cavs: dict[int, tuple[np.ndarray, float]] = field(default_factory=dict)  # CAV index -> (position, speed)


def snapshot(joint: Any, view: float = VIEW) -> Snapshot:
    """Render the current frame (road and vehicles, no overlays) and keep the state the overlays need."""
    _paint_vehicles(joint)
    viewer = _viewer(joint, view)
    viewer.display()
    joint.enable_auto_render = False  # the recorder draws the frames itself
    on_road = {id(v) for v in joint.road.vehicles}
    cavs = {k: (np.array(cav.position, dtype=float), float(cav.speed))
            for k, cav in enumerate(joint.controlled_vehicles) if id(cav) in on_road}
    positions = {int(v.vehicle_id): np.array(v.position, dtype=float) for v in joint.road.vehicles}
    return Snapshot(viewer.sim_surface.copy(), frame_time(joint), positions, cavs)


def _font(size: int) -> Any:
    import pygame

    if not pygame.font.get_init():
        pygame.font.init()
    return pygame.font.Font(None, size)


def _legend(surface: Any, time_s: float, inspector: bool) -> None:
    import pygame

    font, big = _font(18), _font(26)
    entries: list[tuple[str, tuple[int, int, int], str]] = [
        (f"cav_{k}", colour, "box") for k, colour in enumerate(CAV_COLOURS)]
    entries += [(f"HV {style}", colour, "box") for style, colour in HV_STYLE_COLOURS.items()]
    entries += [("crashed", CRASHED_COLOUR, "box"), ("attention, width ~ weight", (90, 90, 90), "line")]
    if inspector:
        entries.append(("action corrected (inspector)", CORRECTION_COLOUR, "ring"))
    width = 40 + max(font.size(label)[0] for label, _, _ in entries)
    panel = pygame.Surface((width, 34 + 17 * len(entries)), pygame.SRCALPHA)
    panel.fill((255, 255, 255, 215))
    panel.blit(big.render(f"t = {time_s:5.1f} s", True, TEXT_COLOUR), (8, 6))
    for n, (label, colour, kind) in enumerate(entries):
        y = 34 + 17 * n
        if kind == "box":
            pygame.draw.rect(panel, colour, (8, y + 2, 18, 10))
        elif kind == "line":
            pygame.draw.line(panel, colour, (8, y + 7), (26, y + 7), 3)
        else:
            pygame.draw.circle(panel, colour, (17, y + 7), 6, 2)
        panel.blit(font.render(label, True, TEXT_COLOUR), (32, y))
    surface.blit(panel, (6, 6))


def draw_overlays(frame: Snapshot, sim_surface: Any, segments: list[AttentionSegment], corrected: list[int],
                  ranks: dict[int, int] | None = None, inspector: bool = False) -> np.ndarray:
    """Draw the attention lines, correction rings, CAV labels, time and legend on a frame; an (H, W, 3) image.

    :param frame: the frame (:func:`snapshot`)
    :param sim_surface: the viewer's surface (its ``pos2pix`` maps world to pixels)
    :param segments: the attention lines
    :param corrected: the CAV indices whose action the inspector corrected
    :param ranks: CAV index -> inspector rank (0 = first), shown in the labels
    :param inspector: the inspector runs (its legend entry is drawn)
    """
    import pygame

    surface = frame.surface.copy()
    overlay = pygame.Surface(surface.get_size(), pygame.SRCALPHA)
    for seg in segments:
        alpha = int(np.clip(80 + 175 * seg.weight, 0, 255))
        width = max(1, round(1 + 7 * seg.weight))
        pygame.draw.line(overlay, (*CAV_COLOURS[seg.cav % 4], alpha), sim_surface.pos2pix(*seg.start),
                         sim_surface.pos2pix(*seg.end), width)
    for k in corrected:
        if k in frame.cavs:
            pygame.draw.circle(overlay, (*CORRECTION_COLOUR, 255), sim_surface.pos2pix(*frame.cavs[k][0]),
                               max(4, sim_surface.pix(4.0)), 3)
    surface.blit(overlay, (0, 0))
    font = _font(17)
    for k, (position, speed) in frame.cavs.items():
        rank = "" if ranks is None or k not in ranks else f" rank {ranks[k]}"
        text = font.render(f" cav_{k} {speed:.1f} m/s{rank} ", True, (255, 255, 255), CAV_COLOURS[k % 4])
        x, y = sim_surface.pos2pix(*position)
        surface.blit(text, (x - text.get_width() // 2, y - sim_surface.pix(2.5) - text.get_height()))
    _legend(surface, frame.time_s, inspector)
    return np.ascontiguousarray(np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)))


def draw_frame(joint: Any, segments: list[AttentionSegment], corrected: list[int],
               ranks: dict[int, int] | None = None, view: float = VIEW) -> np.ndarray:
    """Render the current state with the overlays at once; an (H, W, 3) uint8 image."""
    frame = snapshot(joint, view)
    return draw_overlays(frame, joint.viewer.sim_surface, segments, corrected, ranks, inspector=ranks is not None)


def write_video(frames: list[np.ndarray], out: str | Path, fps: float) -> None:
    """Write frames to ``out``: ``.gif`` (Pillow) or ``.mp4`` (imageio with imageio-ffmpeg)."""
    out = Path(out)
    if out.suffix.lower() == ".mp4":
        import imageio.v2 as imageio

        with imageio.get_writer(out, fps=fps, codec="libx264", macro_block_size=8) as writer:
            for image in frames:
                writer.append_data(image)
        return
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(out, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)


def check_video_output(out: str | Path) -> Path:
    """Check ``--out`` before the episode runs: ``.gif`` or ``.mp4`` (with an encoder installed), writable."""
    path = check_out_file(out, OUTPUT_SUFFIXES)
    if path.suffix.lower() == ".mp4":
        try:
            import imageio.v2  # noqa: F401
            import imageio_ffmpeg  # noqa: F401
        except ImportError as error:
            raise ValueError(f"--out {path}: writing .mp4 needs imageio and imageio-ffmpeg "
                             "(pip install imageio imageio-ffmpeg); .gif needs nothing more") from error
    return path


def record_episode(policy: Policy, env_id: str, seed: int, out: str | Path, attention_fn: AttentionFn | None = None,
                   safety: bool = False, max_steps: int | None = None, min_weight: float = 0.02,
                   attach: Callable[[Any], None] | None = None, view: float = VIEW) -> int:
    """Run one episode of ``policy`` and write every simulation frame to ``out``; returns the number of frames.

    :param policy: the evaluation policy
    :param env_id: a scenario id of :data:`sb3_magaddpg.envs.SCENARIOS`
    :param seed: the scenario seed
    :param out: the ``.gif`` or ``.mp4`` path
    :param attention_fn: ``(n, rows, 8) observations -> (n, rows)`` attention weights, or ``None`` (no lines)
    :param safety: run behind the game prior and safety inspector (corrections ringed, ranks shown)
    :param max_steps: stop after this many decisions (default: the whole episode)
    :param min_weight: attention weights below this are not drawn
    :param attach: called with the env once built (e.g. to attach the live actor to the inspector)
    :param view: half side of the framed square around the junction [m]
    """
    out = check_video_output(out)
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    env = make_parallel_env(**scenario_config(env_id), safety=safety, render_mode="rgb_array")
    if attach is not None:
        attach(env)
    obs, _ = env.reset(seed=seed)
    joint = env.unwrapped
    images: list[np.ndarray] = []
    pending: list[Snapshot] = []  # this decision's frames, drawn once its infos are known
    decision: dict[str, Any] = {"weights": None, "cavs": [], "row_ids": None, "corrected": [], "ranks": None}

    def finish_frames() -> None:
        for frame in pending:
            segments = []
            if decision["weights"] is not None:
                segments = attention_segments(decision["weights"], decision["row_ids"], decision["cavs"],
                                              frame.positions, min_weight)
            images.append(draw_overlays(frame, joint.viewer.sim_surface, segments, decision["corrected"],
                                        decision["ranks"], inspector=safety))
        pending.clear()

    steps = 0
    with every_frame(joint, lambda: pending.append(snapshot(joint, view))):
        pending.append(snapshot(joint, view))  # the reset's frame, drawn with the first decision's attention
        while env.agents and (max_steps is None or steps < max_steps):
            if attention_fn is not None:
                agents = list(obs)
                decision.update(weights=np.asarray(attention_fn(np.stack([obs[a] for a in agents]))),
                                cavs=[int(a.split("_")[1]) for a in agents], row_ids=joint.observe().row_ids.copy())
            finish_frames()
            obs, _, _, _, infos = env.step(policy(obs, env))  # the hook snapshots the frames in between
            pending.append(snapshot(joint, view))  # the decision's last frame
            decision["corrected"] = [int(a.split("_")[1]) for a, info in infos.items()
                                     if info.get("safety", {}).get("corrected")]
            decision["ranks"] = ({int(a.split("_")[1]): int(info["safety"]["rank"]) for a, info in infos.items()
                                  if "safety" in info} if safety else None)
            finish_frames()
            steps += 1
    finish_frames()
    fps = float(joint.config["simulation_frequency"])
    env.close()
    write_video(images, out, fps)
    return len(images)


def record(argv: list[str]) -> Path:
    """``train_cli.py record``: parse the arguments and write the GIF or MP4."""
    from sb3_magaddpg.evaluation.cli import ArgumentParser, add_source_arguments, check_common_arguments, policy_source

    parser = ArgumentParser(prog="train_cli.py record", description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_source_arguments(parser)
    parser.add_argument("--seed", type=int, default=EVALUATION_SEED, help="the scenario seed")
    parser.add_argument("--out", required=True, help="output .gif, or .mp4 with imageio-ffmpeg installed")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many decisions")
    parser.add_argument("--min-weight", type=float, default=0.02, help="lightest attention weight drawn")
    parser.add_argument("--view", type=float, default=VIEW, help="half side of the framed square [m]")
    args = parser.parse_args(argv)
    check_common_arguments(args)
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps must be at least 1, got {args.max_steps}")
    if not 0.0 <= args.min_weight <= 1.0:
        raise ValueError(f"--min-weight must be in [0, 1], got {args.min_weight}")
    if not args.view > 0.0:
        raise ValueError(f"--view must be a positive number of metres, got {args.view}")
    check_video_output(args.out)
    source = policy_source(args.model, args.policy, args.safety, args.seed, args.num_threads)
    attention = source.attention

    def attach(env: Any) -> None:
        if source.setup.prior == "attention" and attention is not None:
            from sb3_magaddpg.safety.wrapper import attach_attention_source

            attach_attention_source(env, attention)

    n = record_episode(source.policy, args.env, args.seed, args.out, attention_fn=attention,
                       safety=source.setup.safety, max_steps=args.max_steps, min_weight=args.min_weight,
                       attach=attach, view=args.view)
    what = ", ".join(f"{k} {v}" for k, v in source.summary().items())
    print(f"wrote {args.out} ({n} frames; {what})")
    return Path(args.out)
