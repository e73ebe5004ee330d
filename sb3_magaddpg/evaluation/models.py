"""Trained models from their archives: which algorithm saved one, loading it as that class, and how it runs.

One place decides, for every command (``evaluate``, ``record``, ``demo``; ``train_cli.py -i`` checks archives
with the same function):

- :func:`archive_algorithm` names the algorithm that saved a Stable-Baselines3 ``.zip`` (``maddpg``,
  ``attention_maddpg``, ``magaddpg``), read by :func:`sb3_magaddpg.maddpg.archive.saved_algorithm` without
  loading it: SB3 archives do not store the algorithm's class, only its saved attributes; the policy class
  tells MADDPG (``MADDPGPolicy``) from the attention algorithms (``AttentionMADDPGPolicy``), and a MA-GA-DDPG
  archive is the one with MAGADDPG's own attribute ``n_attached``;
- :func:`load_model` loads it as that class;
- :func:`safety_setup` says whether it runs behind the game prior and safety inspector: MA-GA-DDPG by default
  (they are part of the method, Algorithm 3), the others only when asked; with an attention actor the prior
  ranks the CAVs on the live attention, else on the stand-in prior.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

from sb3_magaddpg.maddpg.archive import saved_algorithm

# algorithm name (as train_cli.py --algo) -> class name in sb3_magaddpg.maddpg
ALGORITHM_CLASSES = {"maddpg": "MADDPG", "attention_maddpg": "AttentionMADDPG", "magaddpg": "MAGADDPG"}
METHOD_WITH_SAFETY = "magaddpg"  # the algorithm whose prior and inspector are part of the method


def archive_algorithm(path: str | Path) -> str:
    """The algorithm (``maddpg``, ``attention_maddpg`` or ``magaddpg``) that saved the archive ``path``.

    :raises ValueError: the file is missing, is not an SB3 archive, or was saved by another algorithm
        (e.g. PPO, DDPG), naming its policy class
    """
    saved, policy = saved_algorithm(path)
    if saved is None:
        raise ValueError(f"{path} is not a model of maddpg, attention_maddpg or magaddpg (its policy is "
                         f"{policy or 'unknown'}: a model of another algorithm, e.g. PPO or DDPG)")
    return {cls: name for name, cls in ALGORITHM_CLASSES.items()}[saved]


def model_class(path: str | Path) -> type:
    """The class to load the archive ``path`` with (:func:`archive_algorithm`)."""
    from sb3_magaddpg import maddpg

    return getattr(maddpg, ALGORITHM_CLASSES[archive_algorithm(path)])


def load_model(path: str | Path) -> Any:
    """Load a saved MADDPG / AttentionMADDPG / MAGADDPG ``.zip`` as its own class on the CPU.

    :raises ValueError: as :func:`archive_algorithm`, or when SB3 cannot read the archive
    """
    cls = model_class(path)
    try:
        return cls.load(path, device="cpu")
    except Exception as error:  # a damaged archive fails in many ways inside SB3
        raise ValueError(f"could not load the model {path}: {error}") from error


def algorithm_of(model: Any) -> str:
    """The algorithm name of a loaded model (``maddpg``, ``attention_maddpg``, ``magaddpg``), else its class name."""
    names = {cls: name for name, cls in ALGORITHM_CLASSES.items()}
    return names.get(type(model).__name__, type(model).__name__)


class SafetySetup(NamedTuple):
    """How a policy is evaluated: behind the safety wrapper or not, and with which prior."""

    safety: bool  # the env is wrapped with the game prior and the inspector
    prior: str | None  # "attention" (the model's live attention), "stand_in", or None without the wrapper
    inspector: bool  # the inspector corrects the actions

    def summary(self) -> dict[str, Any]:
        """The keys written to ``summary.json``: ``safety``, ``prior``, ``inspector``."""
        return {"safety": self.safety, "prior": self.prior, "inspector": self.inspector}


def safety_setup(algorithm: str | None, safety: bool | None, has_attention: bool) -> SafetySetup:
    """The safety setup of an evaluation.

    :param algorithm: the model's algorithm (:func:`archive_algorithm`), ``None`` for a reference policy
    :param safety: ``True`` (``--safety``), ``False`` (``--no-safety``) or ``None`` (the default: on for
        MA-GA-DDPG, off otherwise)
    :param has_attention: the policy has an attention actor to feed the game prior
    """
    on = (algorithm == METHOD_WITH_SAFETY) if safety is None else bool(safety)
    if not on:
        return SafetySetup(False, None, False)
    return SafetySetup(True, "attention" if has_attention else "stand_in", True)


__all__ = ["ALGORITHM_CLASSES", "SafetySetup", "algorithm_of", "archive_algorithm", "load_model", "model_class",
           "safety_setup"]
