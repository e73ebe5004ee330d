"""One CAV's process (this module run by ``train_cli.py deploy``, ``simulator.BOOTSTRAP``).

It reads only its own ``perception_<k>`` topic (its observation and the scene it perceives) and the other CAVs'
V2V topics, and each cycle:

1. runs the ONNX actor on its observation: its proposed action and its attention row;
2. publishes its *intent* (proposal, attention row, observation row ids and distances) and waits for the
   intents of every live CAV: Algorithm 1's order from them (:func:`~sb3_magaddpg.deploy.decision.priority_order`);
3. waits for the final *plans* of the CAVs inspected before it, runs its part of Algorithm 2 against them
   (:func:`~sb3_magaddpg.deploy.decision.own_decision`) and publishes its plan (the simulator executes its action).

**A missing message.** When an intent of a live CAV is not in by the cycle's deadline minus two ``guard``
intervals, or the plan of a CAV before it by the deadline minus one (lost or late), the CAV brakes fully and
publishes that braking plan: every other CAV checked its own plan against this CAV's braking (or against the plan
it published), so braking is the decision that needs nothing it did not get. The CAVs after it receive that
braking plan before they stop waiting for it, and go on.

The process ends on a ``stop`` packet (status 0), on SIGINT (130) or SIGTERM (143), and when the process that
started it dies (Linux ``PR_SET_PDEATHSIG``, and a parent check at start): no orphan outlives a crashed simulator.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_magaddpg.deploy.decision import (
    Decision,
    braking_decision,
    check_deployable,
    inspection_sequence,
    own_decision,
    priority_order,
)
from sb3_magaddpg.deploy.onnx_actor import OnnxActor
from sb3_magaddpg.deploy.perception import scene_from_arrays
from sb3_magaddpg.deploy.transport import Bus, Inbox
from sb3_magaddpg.safety.wrapper import inspector_config_from_env

PR_SET_PDEATHSIG = 1


def bind_to_parent(parent: int) -> None:
    """Get SIGTERM when the parent dies (Linux; the simulator's bootstrap asked for it already, before the
    imports); exit at once if it already has."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:
        raise SystemExit(143)


def pin_to_core(agent: int) -> int | None:
    """Run on one core (core ``agent`` modulo the cores this process may use); return it (``None``: not Linux)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    core = cores[agent % len(cores)]
    os.sched_setaffinity(0, {core})
    return core


class Faults:
    """Injected faults of one CAV: a delay before its plan, or an intent / plan not sent, at given cycles.

    :param entries: dicts ``{"agent", "cycle", "delay"}`` (seconds) or ``{"agent", "cycle", "drop"}``
        (``"intent"`` or ``"plan"``); ``cycle`` counts the run's paced cycles from 0
    :param agent: this CAV's agent index
    """

    def __init__(self, entries: list[dict[str, Any]], agent: int) -> None:
        mine = [e for e in entries if int(e["agent"]) == agent]
        self.delays = {int(e["cycle"]): float(e["delay"]) for e in mine if "delay" in e}
        self.drops = {(int(e["cycle"]), str(e["drop"])) for e in mine if "drop" in e}

    def delay(self, cycle: int) -> float:
        return self.delays.get(cycle, 0.0)

    def dropped(self, cycle: int, topic: str) -> bool:
        return (cycle, topic) in self.drops


class Vehicle:
    """A CAV's decision loop over the bus (module docstring).

    :param agent: its agent index (``cav_<agent>``)
    :param bus: its :class:`~sb3_magaddpg.deploy.transport.Bus`
    :param actor: the ONNX actor
    :param settings: the deployment's settings (``env_config``, ``preset``, ``inspector_config``, ``prior``,
        ``guard``, ``faults``)
    """

    def __init__(self, agent: int, bus: Bus, actor: OnnxActor, settings: dict[str, Any]) -> None:
        self.agent, self.bus, self.actor = agent, bus, actor
        self.config = check_deployable(inspector_config_from_env(settings["env_config"], settings["preset"],
                                                                 **settings.get("inspector_config", {})))
        self.prior = settings["prior"]
        self.guard = float(settings["guard"])
        self.faults = Faults(settings.get("faults", []), agent)
        self.perceptions = Inbox(bus, f"perception_{agent}")
        self.intents, self.plans = Inbox(bus, "intent"), Inbox(bus, "plan")
        self.counts = {"intents_expected": 0, "intents_missing": 0, "plans_expected": 0, "plans_missing": 0}

    def run(self) -> None:
        """Decide on every perception until a ``stop`` packet."""
        done = -1
        while True:
            fresh = self.bus.take(self.perceptions.topic)
            if not fresh:
                self.bus.wait(time.monotonic() + 1.0)
                continue
            latest = max(fresh, key=lambda m: m.cycle)  # older perceptions are over: decide on the newest
            if latest.meta.get("stop"):
                return
            if latest.cycle > done:
                self.decide(latest)
                done = latest.cycle

    def decide(self, perception: Any) -> None:
        """One cycle (module docstring): actor, intent, Algorithm 1, plans before it, Algorithm 2, plan."""
        start = time.monotonic()
        cycle, meta, arrays = perception.cycle, perception.meta, perception.arrays
        index = int(meta["index"])
        # intents are waited for until two guards before the deadline, plans until one: a CAV that misses an
        # intent has sent its braking plan by the time the CAVs after it stop waiting for it
        deadline = float(meta["deadline"])
        agents = [int(a) for a in meta["agents"]]  # the agent of each CAV of scene.cav_rows
        action, attention = self.actor(arrays["observation"][None])
        intent = {"proposal": float(action[0, 0])}
        if self.agent not in agents:  # not a CAV of the scene (crashed on this step): not inspected, as in process
            self._send_plan(cycle, index, Decision(intent["proposal"], np.zeros(0), -1, False, False, 0, 0),
                            intent, "uninspected", time.monotonic() - start)
            return
        scene = scene_from_arrays(arrays)
        me = agents.index(self.agent)
        rows = {"attention": attention[0].astype(float), "row_ids": arrays["row_ids"],
                "row_distances": arrays["row_distances"]}
        if not self.faults.dropped(index, "intent"):
            self.bus.send("intent", cycle, self.agent, intent, rows)
        computing = time.monotonic() - start
        others = set(agents) - {self.agent}
        intents = self.intents.gather(cycle, others, deadline - 2 * self.guard)
        self.counts["intents_expected"] += len(others)
        self.counts["intents_missing"] += len(others - set(intents))
        status = "ok"
        resumed = time.monotonic()
        if set(intents) != others:
            decision, status = braking_decision(scene, me, self.config), "missing_intent"
        else:
            def stacked(key: str) -> np.ndarray:
                return np.stack([rows[key] if a == self.agent else intents[a].arrays[key] for a in agents])

            proposals = np.array([intent["proposal"] if a == self.agent else intents[a].meta["proposal"]
                                  for a in agents])
            order = priority_order(scene, stacked("attention"), stacked("row_ids"), stacked("row_distances"),
                                   **self.prior)
            sequence = inspection_sequence(order, scene, self.config).tolist()
            before = {agents[j] for j in sequence[: sequence.index(me)]}
            computing += time.monotonic() - resumed
            plans = self.plans.gather(cycle, before, deadline - self.guard)
            resumed = time.monotonic()
            self.counts["plans_expected"] += len(before)
            self.counts["plans_missing"] += len(before - set(plans))
            if set(plans) != before:
                decision, status = braking_decision(scene, me, self.config), "missing_plan"
            else:
                visible = np.stack([np.isin(scene.ids, ids) for ids in stacked("row_ids")])
                received = {j: plans[agents[j]].arrays["travel"] for j in sequence[: sequence.index(me)]}
                decision = own_decision(me, proposals, order, scene, self.config, visible, received)
        computing += time.monotonic() - resumed
        self._send_plan(cycle, index, decision, intent, status, computing)

    def _send_plan(self, cycle: int, index: int, decision: Decision, intent: dict[str, float], status: str,
                   computing: float) -> None:
        """Publish the plan (after an injected delay; not at all for an injected drop)."""
        time.sleep(self.faults.delay(index))
        if self.faults.dropped(index, "plan"):
            return
        self.bus.send("plan", cycle, self.agent,
                      {"action": decision.action, "proposal": intent["proposal"], "rank": decision.rank,
                       "committed": decision.committed, "corrected": decision.corrected,
                       "ci_before": decision.ci_before, "ci_after": decision.ci_after, "status": status,
                       "compute_s": computing, "stale": self.intents.stale + self.plans.stale, **self.counts},
                      {"travel": decision.travel})


def main(argv: list[str] | None = None) -> int:
    """``python -m sb3_magaddpg.deploy.vehicle --session S --agent K --actor DIR --settings FILE --parent PID``."""
    parser = argparse.ArgumentParser(prog="sb3_magaddpg.deploy.vehicle", description=__doc__)
    parser.add_argument("--session", required=True)
    parser.add_argument("--agent", type=int, required=True)
    parser.add_argument("--actor", required=True, help="a folder of train_cli.py export")
    parser.add_argument("--settings", required=True, help="the deployment's settings (JSON)")
    parser.add_argument("--parent", type=int, required=True, help="the simulator's pid")
    args = parser.parse_args(argv)
    bind_to_parent(args.parent)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        pin_to_core(args.agent)
        settings = json.loads(Path(args.settings).read_text())
        bus = Bus(args.session, writes=["intent", "plan"], reads=[f"perception_{args.agent}", "intent", "plan"],
                  domain=int(settings.get("domain", 0)))
        Vehicle(args.agent, bus, OnnxActor(args.actor), settings).run()
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
