"""The simulator's side of a deployment: the CAVs' processes, and the env stepped in real time.

:class:`Deployment` starts one :mod:`~sb3_magaddpg.deploy.vehicle` process per CAV (each pinned to one core),
opens the simulator's DDS participant, and ends every process it started when it exits, whatever the reason:
a ``stop`` packet, then SIGTERM, then SIGKILL, each after a grace period. A CAV process that dies is a
:class:`DeploymentError` at the next cycle.

:class:`RealTimeDecisions` is the evaluation's policy (``run_episode(policy, env, ...)`` of
:mod:`sb3_magaddpg.evaluation.rollout`, which records the episode as ``evaluate`` does). Cycle ``n`` of an
episode begins at the wall-clock time ``t0 + n * cycle`` (``cycle`` = the decision step times ``time_scale``,
1 = real time): the simulator publishes each live CAV's perception (its observation and
:func:`~sb3_magaddpg.deploy.perception.perceived_rows` of the scene) and waits for the CAVs' plans until the
cycle's end, its *deadline*. A CAV whose plan is not in by then **missed its deadline: it brakes fully**
(the continuation of its last plan, which is what the others checked theirs against); its late plan is
discarded. Then the env steps (simulating the decision step) and the next cycle begins on the clock.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper

from sb3_magaddpg.deploy.perception import perceived_rows, scene_arrays, sub_scene
from sb3_magaddpg.deploy.transport import Bus, Inbox
from sb3_magaddpg.safety.inspector import InspectorConfig
from sb3_magaddpg.safety.scene import gather_scene

STARTUP_TIMEOUT = 300.0  # [s] for the CAV processes to start and answer a whole warm-up cycle (a loaded machine)
GRACE = 3.0  # [s] given to a process to end after a stop packet, then after SIGTERM
# a CAV process asks for SIGTERM on its parent's death before its (slow) imports, then runs its module
BOOTSTRAP = ("import ctypes, runpy, signal, sys\n"
             "if sys.platform.startswith('linux'):\n"
             "    ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG\n"
             "runpy.run_module('sb3_magaddpg.deploy.vehicle', run_name='__main__', alter_sys=True)")
DECISION_COLUMNS = ("episode", "cycle", "agent", "status", "rank", "corrected", "proposal", "executed",
                    "latency_ms", "compute_ms", "publish_delay_ms")


class DeploymentError(RuntimeError):
    """A CAV process ended, or never answered: the deployment stops."""


class Deployment:
    """The CAV processes and the simulator's bus, as a context manager (everything ends on exit).

    :param actor_dir: the exported actor (``train_cli.py export``)
    :param settings: what every CAV process reads (``env_config``, ``preset``, ``prior``, ``guard``, ``faults``)
    :param out_dir: where ``settings.json`` and ``processes.json`` (the pids) are written
    :param n_agents: the CAVs, one process each
    """

    def __init__(self, actor_dir: str | Path, settings: dict[str, Any], out_dir: str | Path, n_agents: int) -> None:
        self.actor_dir, self.out = Path(actor_dir), Path(out_dir)
        self.settings, self.n_agents = settings, n_agents
        self.session = uuid.uuid4().hex[:12]
        self.processes: list[subprocess.Popen] = []
        self.bus: Bus | None = None
        self.cycle = 0  # the packets' sequence number, over the whole run

    def __enter__(self) -> Deployment:
        settings_file = self.out / "settings.json"
        settings_file.write_text(json.dumps(self.settings, indent=2, default=float))
        child_env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
        try:
            for agent in range(self.n_agents):
                self.processes.append(subprocess.Popen(
                    [sys.executable, "-c", BOOTSTRAP, "--session", self.session, "--agent", str(agent), "--actor",
                     str(self.actor_dir), "--settings", str(settings_file), "--parent", str(os.getpid())],
                    env=child_env))
            self.write_state("starting")
            self.bus = Bus(self.session, writes=[f"perception_{k}" for k in range(self.n_agents)], reads=["plan"],
                           domain=int(self.settings.get("domain", 0)))
            self.plans = Inbox(self.bus, "plan")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def write_state(self, state: str) -> None:
        """``processes.json``: the pids of the simulator and the CAV processes, and ``state`` (starting, running)."""
        (self.out / "processes.json").write_text(json.dumps(
            {"simulator": os.getpid(), "cavs": [p.pid for p in self.processes], "state": state}))

    def check_alive(self) -> None:
        """:class:`DeploymentError` naming the first CAV process that has ended."""
        for agent, process in enumerate(self.processes):
            if process.poll() is not None:
                raise DeploymentError(f"the process of cav_{agent} (pid {process.pid}) ended with status "
                                      f"{process.returncode}")

    def publish(self, agent: int, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Send CAV ``agent`` its perception of the current cycle."""
        assert self.bus is not None
        self.bus.send(f"perception_{agent}", self.cycle, -1, meta, arrays)

    def close(self) -> None:
        """Stop every CAV process: a ``stop`` packet, then SIGTERM, then SIGKILL; each is waited for."""
        if self.bus is not None:
            for agent in range(self.n_agents):
                self.bus.send(f"perception_{agent}", self.cycle + 1, -1, {"stop": True})
        for sig in (None, signal.SIGTERM, signal.SIGKILL):
            if sig is not None:
                for process in self.processes:
                    if process.poll() is None:
                        process.send_signal(sig)
            end = time.monotonic() + GRACE
            for process in self.processes:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(max(end - time.monotonic(), 0.01))
            if all(p.poll() is not None for p in self.processes):
                break
        self.bus = None


class DecisionInfo(BaseParallelWrapper):
    """Adds each CAV's ``info["safety"]`` of the deployed decisions (as the safety wrapper reports it in process).

    :param env: the intersection's parallel env (no safety wrapper: the inspector runs in the CAVs' processes)
    """

    def __init__(self, env: Any) -> None:
        super().__init__(env)
        self.safety: dict[str, dict[str, Any]] = {}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        for agent, safety in self.safety.items():
            if agent in infos:
                infos[agent]["safety"] = safety
        self.safety = {}
        return obs, rewards, terms, truncs, infos


class RealTimeDecisions:
    """The deployed CAVs as an evaluation policy, cycles paced by the wall clock (module docstring).

    :param deployment: the running :class:`Deployment`
    :param config: the inspector's settings (its horizon sizes the perceived scene)
    :param time_scale: wall-clock seconds per simulated second (1: real time)
    :param faults: the injected faults (their cycles are this run's paced cycles, from 0)
    """

    def __init__(self, deployment: Deployment, config: InspectorConfig, time_scale: float = 1.0) -> None:
        self.deployment, self.config, self.time_scale = deployment, config, float(time_scale)
        self.cycle_s = config.dt * self.time_scale
        self.index = 0  # paced cycles so far, over the run
        self.episode = -1
        self.rows: list[dict[str, Any]] = []  # DECISION_COLUMNS, one per CAV and cycle
        self.plans_late = 0
        self.counts: dict[int, dict[str, int]] = {}  # each CAV's message counts since the warm-up, as last reported
        self._warm_up_counts: dict[int, dict[str, int]] = {}  # what the warm-up's cycles added to them
        self._warm_up_late = 0
        self._start = 0.0
        self._step = 0

    def warm_up(self, env: Any, seed: int) -> None:
        """Whole cycles, unpaced and unrecorded, until every CAV answers two in a row: the processes are up,
        discovery is done, the compiled kernels are loaded.

        :raises DeploymentError: no two such cycles within :data:`STARTUP_TIMEOUT`
        """
        env.reset(seed=seed)
        end, answered = time.monotonic() + STARTUP_TIMEOUT, 0
        while answered < 2:
            if time.monotonic() > end:
                raise DeploymentError(f"the CAV processes did not answer within {STARTUP_TIMEOUT:.0f} s")
            self.deployment.check_alive()
            agents = list(env.agents)
            plans, _ = self._exchange(env, agents, -1, time.monotonic() + 5.0)
            complete = set(plans) == {int(a.split("_")[1]) for a in agents}
            ok = all(p.meta["status"] in ("ok", "uninspected") for p in plans.values())
            answered = answered + 1 if complete and ok else 0
            self._warm_up_counts.update({k: message_counts(p.meta) for k, p in plans.items()})
        self._warm_up_late = self.plans_late  # messages missed while discovery was under way are not the run's

    def __call__(self, obs: dict[str, np.ndarray], env: Any) -> dict[str, np.ndarray]:
        """One paced cycle: publish the perceptions, wait for the plans until the deadline, brake the late."""
        joint = env.unwrapped
        if joint.steps == 0:  # a new episode: its first cycle begins now
            self.episode += 1
            self._start, self._step = time.monotonic(), 0
        begin = self._start + self._step * self.cycle_s
        time.sleep(max(begin - time.monotonic(), 0.0))
        self.deployment.check_alive()
        agents = list(obs)
        deadline = begin + self.cycle_s
        plans, published = self._exchange(env, agents, self.index, deadline)
        actions, safety = {}, {}
        for agent in agents:
            k = int(agent.split("_")[1])
            plan = plans.get(k)
            row = {"episode": self.episode, "cycle": self.index, "agent": agent, "publish_delay_ms":
                   1e3 * (published - begin)}
            if plan is None:  # missed its deadline: full braking, the continuation of its last plan
                actions[agent] = np.array([-1.0], dtype=np.float32)
                row.update(status="missed_deadline", rank=-1, corrected=True, proposal=float("nan"), executed=-1.0,
                           latency_ms=float("nan"), compute_ms=float("nan"))
                safety[agent] = {"corrected": True, "prior": "attention", "deadline_missed": True}
            else:
                meta = plan.meta
                actions[agent] = np.array([meta["action"]], dtype=np.float32)
                before = self._warm_up_counts.get(k, {})
                self.counts[k] = {key: value - before.get(key, 0) for key, value in message_counts(meta).items()}
                row.update(status=meta["status"], rank=meta["rank"], corrected=meta["corrected"],
                           proposal=meta["proposal"], executed=meta["action"],
                           latency_ms=1e3 * (plan.received - published), compute_ms=1e3 * meta["compute_s"])
                safety[agent] = {key: meta[key] for key in ("rank", "committed", "corrected", "ci_before",
                                                            "ci_after")}
                safety[agent].update(proposed=np.array([meta["proposal"]], dtype=np.float32), prior="attention",
                                     deadline_missed=False)
            self.rows.append(row)
        env.safety = safety
        self.index += 1
        self._step += 1
        return actions

    def _exchange(self, env: Any, agents: list[str], index: int, deadline: float) -> tuple[dict[int, Any], float]:
        """Publish the live CAVs' perceptions for a new cycle: the plans in by ``deadline`` (by agent index) and
        the time the last perception was sent."""
        joint = env.unwrapped
        deployment = self.deployment
        deployment.cycle += 1
        scene = gather_scene(joint, self.config.horizon, self.config.speed_max,
                             hv_commitments=self.config.hv_commitment)
        observations = joint.observe()
        order = [joint.cav_ids.index(int(vid)) for vid in scene.ids[scene.cav_rows]]  # agent of each scene CAV
        live = {int(a.split("_")[1]) for a in agents}
        for k in sorted(live):  # a live agent whose CAV the scene does not hold (crashed on this step) is not inspected
            arrays = {"observation": observations.matrices[k], "row_ids": observations.row_ids[k],
                      "row_distances": observations.row_distances[k]}
            if k in order:
                arrays.update(scene_arrays(sub_scene(scene, perceived_rows(scene, order.index(k), arrays["row_ids"]))))
            deployment.publish(k, {"index": index, "deadline": deadline, "agents": [a for a in order if a in live]},
                               arrays)
        published = time.monotonic()
        plans = deployment.plans.gather(deployment.cycle, live, deadline)
        self.plans_late = deployment.plans.stale - self._warm_up_late
        return plans, published


def message_counts(meta: dict[str, Any]) -> dict[str, int]:
    """A CAV's message counts (intents and plans it waited for and missed, packets taken late) from its plan."""
    return {key: int(meta[key]) for key in ("intents_expected", "intents_missing", "plans_expected",
                                            "plans_missing", "stale")}


__all__ = ["BOOTSTRAP", "DECISION_COLUMNS", "DecisionInfo", "Deployment", "DeploymentError", "RealTimeDecisions"]
