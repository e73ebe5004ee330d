"""When the safety inspector guards the training episodes: a schedule over the training's progress.

The paper's Algorithm 3 keeps the inspector on for the whole of training; its text says the inspector corrects
the agents' "exploratory behavior during the initial stages" (section IV-D). A schedule gives the probability
that a training episode is guarded (the inspector corrects its actions) as a function of the fraction of
training done, ``progress`` in [0, 1]:

- ``"always"``: 1 throughout (Algorithm 3 read literally, the default);
- ``"off"``: 0 throughout (the inspector only monitors, as for Attention-MADDPG with an inspector at evaluation);
- ``"fade:<start>:<end>"``: 1 until ``start``, then linearly down to 0 at ``end`` (fractions of training,
  ``0 <= start <= end <= 1``), 0 after; e.g. ``"fade:0.2:0.6"``.

Each episode draws once whether it is guarded (:class:`~sb3_magaddpg.safety.wrapper.SafetyWrapper`'s
``guard_probability``), so an episode is either corrected throughout or not at all. Evaluation is not affected:
an evaluation env is guarded unless built with ``safety_inspector=False``.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("always", "off", "fade")


@dataclass(frozen=True)
class InspectorSchedule:
    """The probability that a training episode is guarded, over the fraction of training done.

    :param kind: ``"always"``, ``"off"`` or ``"fade"``
    :param start: ``"fade"``: the fraction of training until which every episode is guarded
    :param end: ``"fade"``: the fraction from which no episode is guarded
    """

    kind: str = "always"
    start: float = 0.0
    end: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"inspector schedule: unknown kind {self.kind!r}; use 'always', 'off' or "
                             "'fade:<start>:<end>'")
        if self.kind == "fade" and not 0.0 <= self.start <= self.end <= 1.0:
            raise ValueError(f"inspector schedule 'fade:{self.start}:{self.end}': need 0 <= start <= end <= 1 "
                             "(fractions of training)")

    @classmethod
    def parse(cls, text: str | InspectorSchedule) -> InspectorSchedule:
        """A schedule from its text: ``"always"``, ``"off"`` or ``"fade:<start>:<end>"``."""
        if isinstance(text, InspectorSchedule):
            return text
        parts = str(text).strip().split(":")
        if parts[0] == "fade":
            try:
                start, end = (float(x) for x in parts[1:])
            except ValueError:
                raise ValueError(f"inspector schedule {text!r}: write 'fade:<start>:<end>' with two fractions of "
                                 "training, e.g. 'fade:0.2:0.6'") from None
            return cls("fade", start, end)
        if len(parts) != 1:
            raise ValueError(f"inspector schedule {text!r}: only 'fade' takes arguments")
        return cls(parts[0])

    def __str__(self) -> str:
        return f"fade:{self.start:g}:{self.end:g}" if self.kind == "fade" else self.kind

    def value(self, progress: float) -> float:
        """The probability that an episode starting at ``progress`` (fraction of training done) is guarded."""
        if self.kind == "always":
            return 1.0
        if self.kind == "off":
            return 0.0
        if progress <= self.start:
            return 1.0
        if progress >= self.end:
            return 0.0
        return (self.end - progress) / (self.end - self.start)


__all__ = ["KINDS", "InspectorSchedule"]
