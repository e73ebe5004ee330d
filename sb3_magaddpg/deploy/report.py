"""A deployment's timing figures: per-CAV decision latency, deadline misses, messages missing at their deadline.

From the simulator's rows of :data:`~sb3_magaddpg.deploy.simulator.DECISION_COLUMNS` (one per CAV and cycle):

- ``latency_ms``: from the simulator having sent the cycle's perceptions to the CAV's plan in its hands
  (the actor, Algorithm 1 after every intent, Algorithm 2 after the plans ranked before it, the messages);
- ``compute_ms``: the CAV's own computation in it, the waits for other CAVs' messages left out;
- ``publish_delay_ms``: from the cycle's start on the clock to the perceptions sent (the simulator's scene and
  messages; its step came before the cycle's start);
- deadline misses: cycles whose plan was not in by the deadline, per 1000 cycles;
- messages: the plans the simulator missed (late: came after the deadline; lost: never came), and the
  intents and plans each CAV waited for in vain (lost or late, as each CAV reported them).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def percentiles(values: list[float]) -> dict[str, float | None]:
    """``p50``, ``p99`` and ``max`` of ``values`` (NaNs left out; ``None`` when there is none)."""
    finite = np.asarray([v for v in values if not math.isnan(v)], dtype=float)
    if not finite.size:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {"p50": float(np.percentile(finite, 50)), "p99": float(np.percentile(finite, 99)),
            "max": float(finite.max()), "n": int(finite.size)}


def timing_report(rows: list[dict[str, Any]], counts: dict[int, dict[str, int]], plans_late: int,
                  cycle_ms: float) -> dict[str, Any]:
    """The figures of the module docstring, per CAV (``cav_<k>``) and over all of them.

    :param rows: the decision rows
    :param counts: each CAV's message counts as it last reported them (agent index -> counts)
    :param plans_late: plans the simulator took after their deadline
    :param cycle_ms: the cycle (the deadline after the publication) [ms]
    """
    agents = sorted({row["agent"] for row in rows})
    report: dict[str, Any] = {"cycle_ms": cycle_ms, "cycles": len({(r["episode"], r["cycle"]) for r in rows}),
                              "decisions": len(rows), "per_cav": {}}
    for agent in [*agents, "all"]:
        mine = [r for r in rows if agent in ("all", r["agent"])]
        missed = sum(r["status"] == "missed_deadline" for r in mine)
        statuses = {s: sum(r["status"] == s for r in mine) for s in sorted({r["status"] for r in mine})}
        report["per_cav"][agent] = {
            "decisions": len(mine), "latency_ms": percentiles([r["latency_ms"] for r in mine]),
            "compute_ms": percentiles([r["compute_ms"] for r in mine]),
            "publish_delay_ms": percentiles([r["publish_delay_ms"] for r in mine]),
            "deadline_misses": missed, "deadline_misses_per_1000": 1000.0 * missed / max(len(mine), 1),
            "statuses": statuses}
    missed = report["per_cav"].get("all", {}).get("deadline_misses", 0)
    waited = {key: sum(c[key] for c in counts.values()) for key in
              ("intents_expected", "intents_missing", "plans_expected", "plans_missing")}
    report["messages"] = {"plans_to_simulator": {"expected": len(rows), "in_time": len(rows) - missed,
                                                 "late": plans_late, "lost": max(missed - plans_late, 0)},
                          "v2v_missing_at_deadline": waited,
                          "v2v_missing_share": (waited["intents_missing"] + waited["plans_missing"])
                          / max(waited["intents_expected"] + waited["plans_expected"], 1)}
    return report


__all__ = ["percentiles", "timing_report"]
