"""The shared actor as an ONNX model: its action and its attention weights (Algorithm 1's input) in one graph.

:func:`export_actor` writes ``actor.onnx`` and ``actor.json`` (what it was exported from, the observation shape,
the parity check) into a folder; :class:`OnnxActor` runs it with ONNX Runtime on one thread, as each CAV's
process does. The graph is the SB3 actor (ego-attention extractor, decoder, ``tanh``) followed by the policy's
``unscale_action`` (the action space's bounds), so its action is what ``model.predict(obs, deterministic=True)``
returns; its second output is the extractor's head-averaged attention (``model.attention_weights``).
:func:`parity` compares both outputs with torch on observations recorded from episodes of the model.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_magaddpg.envs import scenario_config
from sb3_magaddpg.make_env import make_parallel_env

ACTOR_FILE, METADATA_FILE = "actor.onnx", "actor.json"
OPSET = 17
PARITY_TOLERANCE = 1e-5  # the largest difference ONNX Runtime and torch may show on an action or a weight


class ActorGraph(nn.Module):
    """The model's actor, its action unscaled to the action space, and the attention of the same pass.

    :param model: an AttentionMADDPG / MAGADDPG model (its ``actor`` reads observations through ego-attention)
    """

    def __init__(self, model: Any) -> None:
        super().__init__()
        self.actor = model.actor
        self.extractor = model.attention_extractor
        space = model.action_space
        self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))

    def forward(self, observations: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        scaled = self.actor(observations)
        action = self.low + 0.5 * (scaled + 1.0) * (self.high - self.low)  # SB3's unscale_action
        return action, self.extractor.attention


def recorded_observations(model: Any, env_id: str, episodes: int, seed: int) -> np.ndarray:
    """Every CAV observation of ``episodes`` episodes of ``model`` alone (seeds ``seed``...), ``(n, rows, cols)``."""
    env = make_parallel_env(**scenario_config(env_id))
    recorded = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            while env.agents:
                agents = list(obs)
                batch = np.stack([obs[a] for a in agents])
                recorded.append(batch)
                actions, _ = model.predict(batch, deterministic=True)
                obs, *_ = env.step({a: np.asarray(actions[i], np.float32).reshape(1) for i, a in enumerate(agents)})
    finally:
        env.close()
    return np.concatenate(recorded).astype(np.float32)


class OnnxActor:
    """The exported actor under ONNX Runtime, on one thread (a CAV's process runs one).

    :param folder: a folder written by :func:`export_actor`
    """

    def __init__(self, folder: str | Path) -> None:
        import onnxruntime as ort

        folder = Path(folder)
        if not (folder / ACTOR_FILE).is_file():
            raise ValueError(f"{folder} holds no {ACTOR_FILE} (python train_cli.py export --model M.zip --out DIR)")
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(folder / ACTOR_FILE), options, providers=["CPUExecutionProvider"])

    def __call__(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(n, rows, cols)`` observations -> ``(n, action_dim)`` actions and ``(n, rows)`` attention weights."""
        action, attention = self.session.run(None, {"observation": np.asarray(observations, dtype=np.float32)})
        return action, attention


def parity(model: Any, folder: str | Path, observations: np.ndarray) -> dict[str, float]:
    """The largest differences between ONNX Runtime and torch on ``observations`` (actions, attention weights)."""
    graph = ActorGraph(model).eval()
    with th.no_grad():
        action, attention = (x.numpy() for x in graph(th.as_tensor(observations)))
    predicted, _ = model.predict(observations, deterministic=True)
    onnx_action, onnx_attention = OnnxActor(folder)(observations)
    return {"observations": int(observations.shape[0]),
            "max_action_error": float(np.abs(onnx_action - action).max()),
            "max_action_error_vs_predict": float(np.abs(onnx_action - predicted).max()),
            "max_attention_error": float(np.abs(onnx_attention - attention).max())}


def export_actor(model: Any, folder: str | Path, observations: np.ndarray, source: dict[str, Any]) -> dict[str, Any]:
    """Write ``actor.onnx`` and ``actor.json`` into ``folder`` and check them against torch on ``observations``.

    :param model: an AttentionMADDPG / MAGADDPG model
    :param folder: the output folder (created)
    :param observations: ``(n, rows, cols)`` recorded observations for the parity check
    :param source: what the model is (path, algorithm, env...), kept in ``actor.json``
    :return: the metadata written to ``actor.json``
    :raises ValueError: the model has no attention actor, or ONNX Runtime and torch differ beyond
        :data:`PARITY_TOLERANCE`
    """
    if not hasattr(model, "attention_extractor"):
        raise ValueError(f"a {type(model).__name__} model has no attention actor: the game prior needs one "
                         "(AttentionMADDPG or MAGADDPG)")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    graph = ActorGraph(model).eval()
    example = th.as_tensor(observations[:1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        th.onnx.export(graph, (example,), str(folder / ACTOR_FILE), input_names=["observation"],
                       output_names=["action", "attention"], opset_version=OPSET, dynamo=False,
                       dynamic_axes={name: {0: "batch"} for name in ("observation", "action", "attention")})
    check = parity(model, folder, observations)
    metadata = {**source, "observation_shape": list(observations.shape[1:]), "opset": OPSET,
                "parity": {**check, "tolerance": PARITY_TOLERANCE}}
    (folder / METADATA_FILE).write_text(json.dumps(metadata, indent=2))
    worst = max(check["max_action_error"], check["max_attention_error"])
    if worst > PARITY_TOLERANCE:
        raise ValueError(f"ONNX Runtime and torch differ by {worst:.2e} (> {PARITY_TOLERANCE:g}) on "
                         f"{check['observations']} recorded observations")
    return metadata


__all__ = ["ACTOR_FILE", "METADATA_FILE", "PARITY_TOLERANCE", "ActorGraph", "OnnxActor", "export_actor", "parity",
           "recorded_observations"]
