"""Real-time deployment (train_cli.py export / deploy): the ONNX actor, one CAV's part of Algorithms 1 and 2,
the deployed episode against the in-process one, injected faults, and every process ending on Ctrl-C or a crash.

The tests check behaviour, never timings: deadlines are missed on purpose by injected delays and drops.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_magaddpg.deploy.cli import deploy, deployment_env_config, export_model, parse_faults
from sb3_magaddpg.deploy.decision import DEPLOYED_INSPECTOR, inspection_sequence, own_decision, priority_order
from sb3_magaddpg.deploy.perception import perceived_rows, scene_arrays, scene_from_arrays, sub_scene
from sb3_magaddpg.deploy.transport import pack, unpack
from sb3_magaddpg.evaluation.models import load_model
from sb3_magaddpg.evaluation.rollout import model_policy, run_evaluation
from sb3_magaddpg.evaluation.writer import EvaluationWriter
from sb3_magaddpg.make_env import make_parallel_env
from sb3_magaddpg.safety.inspector import inspect
from sb3_magaddpg.safety.scene import gather_scene
from sb3_magaddpg.safety.wrapper import inspector_config_from_env

ROOT = Path(__file__).resolve().parents[1]
ENV = "sb3_magaddpg/Intersection-Heterogeneous-v2"
SEED = 10_000_003  # an evaluation seed
SHORT = 4.0  # [s] episodes of the deployment tests
CYCLES = 8  # their decisions at 2 Hz (no CAV arrives within 4 s)


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained MA-GA-DDPG model (random actor weights: varied actions and attention)."""
    from sb3_magaddpg import MAGADDPG
    from sb3_magaddpg.make_env import make_vec_env

    path = tmp_path_factory.mktemp("model") / "magaddpg.zip"
    venv = make_vec_env(ENV, n_envs=1, seed=0, safety=True)
    MAGADDPG("MlpPolicy", venv, buffer_size=1_000, seed=0, device="cpu").save(path)
    venv.close()
    return path


@pytest.fixture(scope="module")
def actor_dir(model_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("actor")
    export_model(str(model_zip), folder, ENV, episodes=1)
    return folder


def test_onnx_actor_agrees_with_torch_on_recorded_observations(actor_dir: Path) -> None:
    metadata = json.loads((actor_dir / "actor.json").read_text())
    parity = metadata["parity"]
    assert parity["observations"] >= 4 and metadata["observation_shape"] == [15, 8]
    assert parity["max_action_error"] <= parity["tolerance"]
    assert parity["max_attention_error"] <= parity["tolerance"]
    assert parity["max_action_error_vs_predict"] <= parity["tolerance"]  # what model.predict gives


def test_one_cavs_part_on_its_perceived_scene_equals_the_whole_inspection() -> None:
    """Each CAV, in inspection order, on the scene it perceives (sent through a message) with the plans of the
    CAVs before it, decides what the in-process inspection of the whole road decides; every CAV computes the
    same order from the published attention rows."""
    rng = np.random.default_rng(0)
    checked = committed_hvs = 0
    for seed, lanes in ((0, 1), (1, 2), (2, 3)):
        env = make_parallel_env(traffic="heterogeneous", lanes=lanes, seed=seed)
        env.reset(seed=seed)
        joint = env.unwrapped
        config = inspector_config_from_env(joint.config, **DEPLOYED_INSPECTOR)
        for _ in range(25):
            if not env.agents:
                break
            scene = gather_scene(joint, config.horizon, config.speed_max)
            committed_hvs += int(np.isfinite(scene.hv_entries).any())  # (their columns go with the rows sent)
            observations = joint.observe()
            agents = [joint.cav_ids.index(int(v)) for v in scene.ids[scene.cav_rows]]
            attention = rng.dirichlet(np.ones(15), size=len(agents))
            row_ids, distances = observations.row_ids[agents], observations.row_distances[agents]
            proposals = rng.uniform(-1, 1, len(agents))
            executed = {f"cav_{k}": np.zeros(1, np.float32) for k in range(4)}
            if agents:
                order = priority_order(scene, attention, row_ids, distances)
                visible = np.stack([np.isin(scene.ids, ids) for ids in row_ids])
                whole = inspect(proposals, order, scene, config, visible=visible)
                received: dict[int, np.ndarray] = {}
                for i in inspection_sequence(order, scene, config):
                    sent = scene_arrays(sub_scene(scene, perceived_rows(scene, i, row_ids[i])))
                    local = scene_from_arrays(unpack(pack({}, sent))[1])
                    assert (priority_order(local, attention, row_ids, distances) == order).all()
                    mine = own_decision(i, proposals, order, local, config,
                                        np.stack([np.isin(local.ids, ids) for ids in row_ids]), dict(received))
                    received[i] = mine.travel
                    assert (mine.action, mine.rank, mine.ci_before) == (whole.actions[i], whole.rank[i],
                                                                        whole.ci_before[i])
                    checked += 1
                executed.update({f"cav_{k}": np.array([whole.actions[n]], np.float32) for n, k in enumerate(agents)})
            env.step({a: executed[a] for a in env.agents})
    assert checked > 100 and committed_hvs > 0


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def deployed(actor_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One deployment of two short episodes: the first without faults, the second with the faults of
    :func:`test_a_slow_cav_brakes_and_a_lost_message_makes_the_cavs_that_miss_it_brake` (paced cycles 8 + k)."""
    out = tmp_path_factory.mktemp("deployed")
    deploy(["--model", str(actor_dir), "--env", ENV, "--episodes", "2", "--seed", str(SEED), "--duration",
            str(SHORT), "--out", str(out), "--no-progress", "--inject-delay", f"1:{CYCLES + 2}:600",
            "--inject-drop", f"2:{CYCLES + 4}:intent", "--inject-drop", f"3:{CYCLES + 5}:plan"])
    return out


def decision_rows(out: Path, episode: int) -> dict[tuple[int, str], dict[str, str]]:
    """The decisions of one episode by (cycle within the episode, agent)."""
    rows = [r for r in read_csv(out / "decisions.csv") if int(r["episode"]) == episode]
    first = min(int(r["cycle"]) for r in rows)
    return {(int(r["cycle"]) - first, r["agent"]): r for r in rows}


def test_a_deployed_episode_equals_the_in_process_one(model_zip: Path, deployed: Path, tmp_path: Path) -> None:
    """Without a missed deadline, the deployed CAVs drive the episode the in-process evaluation drives."""
    decisions = decision_rows(deployed, 0)
    assert {c for c, _ in decisions} == set(range(CYCLES))  # the whole first episode: the faults' cycles come after
    if any(row["status"] not in ("ok", "uninspected") for row in decisions.values()):
        pytest.skip("a deadline was missed on this machine: the episodes may differ from there")
    model = load_model(model_zip)
    with EvaluationWriter(tmp_path) as writer:
        run_evaluation(model_policy(model), ENV, episodes=1, seed=SEED, safety=True, progress=False,
                       attention_source=model.attention_weights, on_episode=writer.add, duration=SHORT,
                       safety_inspector_config=dict(DEPLOYED_INSPECTOR))
    ours = [r for r in read_csv(deployed / "trajectories.csv") if r["episode"] == "0"]
    theirs = read_csv(tmp_path / "trajectories.csv")
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs, strict=True):
        assert (a["frame"], a["vehicle_id"], a["crashed"], a["arrived"]) == (b["frame"], b["vehicle_id"],
                                                                            b["crashed"], b["arrived"])
        assert abs(float(a["x"]) - float(b["x"])) <= 0.01 and abs(float(a["y"]) - float(b["y"])) <= 0.01
    mine, reference = read_csv(deployed / "episodes.csv")[0], read_csv(tmp_path / "episodes.csv")[0]
    assert (mine["success"], mine["corrections"]) == (reference["success"], reference["corrections"])


def test_a_slow_cav_brakes_and_a_lost_message_makes_the_cavs_that_miss_it_brake(deployed: Path) -> None:
    """cav_1's plan of cycle 2 comes 600 ms late: it misses its deadline and brakes, the CAVs waiting for that
    plan brake, its late plan is discarded. cav_2's intent of cycle 4 is lost: every other CAV brakes, cav_2 goes
    on. cav_3's plan of cycle 5 is lost: the simulator brakes it, and the CAVs after it brake."""
    rows = decision_rows(deployed, 1)
    assert {a for c, a in rows if c == 5} == {"cav_0", "cav_1", "cav_2", "cav_3"}  # all four still driving
    slow = rows[(2, "cav_1")]
    assert slow["status"] == "missed_deadline" and float(slow["executed"]) == -1.0
    for agent in ("cav_0", "cav_1", "cav_3"):
        assert rows[(4, agent)]["status"] == "missing_intent" and float(rows[(4, agent)]["executed"]) == -1.0
    assert rows[(4, "cav_2")]["status"] == "ok"
    assert rows[(5, "cav_3")]["status"] == "missed_deadline" and float(rows[(5, "cav_3")]["executed"]) == -1.0
    for (cycle, _agent), row in rows.items():
        if cycle in (2, 5) and row["status"] == "missing_plan":  # waited for the late or lost plan
            assert float(row["executed"]) == -1.0
    messages = json.loads((deployed / "summary.json").read_text())["deployment"]["messages"]
    assert messages["plans_to_simulator"]["late"] >= 1 and messages["plans_to_simulator"]["lost"] >= 1
    assert messages["v2v_missing_at_deadline"]["intents_missing"] >= 3
    # the counts are the episodes' own: each inspected CAV waited for the intents of the others of its cycle,
    # and nothing of the warm-up cycles (discovery under way) is in them
    cycles: dict[tuple[str, str], int] = {}
    for row in read_csv(deployed / "decisions.csv"):
        if row["status"] != "uninspected":
            cycles[row["episode"], row["cycle"]] = cycles.get((row["episode"], row["cycle"]), 0) + 1
    assert messages["v2v_missing_at_deadline"]["intents_expected"] == sum(m * (m - 1) for m in cycles.values())


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def wait_until(condition, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


@pytest.mark.parametrize("event", ["ctrl-c", "cav crash", "simulator crash"])
def test_every_process_ends_on_ctrl_c_and_on_a_crash_of_any_one(actor_dir: Path, tmp_path: Path, event: str) -> None:
    command = [sys.executable, str(ROOT / "train_cli.py"), "deploy", "--model", str(actor_dir), "--env", ENV,
               "--episodes", "50", "--seed", str(SEED), "--out", str(tmp_path), "--no-progress"]
    simulator = subprocess.Popen(command, cwd=ROOT, start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        pids = tmp_path / "processes.json"
        # running: the CAV processes answered the warm-up cycles, the episodes' paced cycles go on
        assert wait_until(lambda: pids.exists() and "running" in pids.read_text(), 240)
        cavs = json.loads(pids.read_text())["cavs"]
        time.sleep(1.0)
        if event == "ctrl-c":
            os.killpg(simulator.pid, signal.SIGINT)  # what a terminal sends to the whole foreground group
        elif event == "cav crash":
            os.kill(cavs[1], signal.SIGKILL)
        else:
            os.kill(simulator.pid, signal.SIGKILL)
        status = simulator.wait(60)
        assert wait_until(lambda: not any(alive(p) for p in cavs), 30), "a CAV process outlived the run"
        error = simulator.stderr.read()
        if event == "ctrl-c":
            assert status == 130
            assert json.loads((tmp_path / "summary.json").read_text())["interrupted"] is True
        elif event == "cav crash":
            assert status == 1 and "error: the process of cav_1" in error
            assert json.loads((tmp_path / "summary.json").read_text())["interrupted"] is True
        else:
            assert status == -signal.SIGKILL
    finally:
        if simulator.poll() is None:
            os.killpg(simulator.pid, signal.SIGKILL)
            simulator.wait()


def test_bad_input_is_a_one_line_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--decision-rate must be a whole number"):
        deployment_env_config(ENV, 0, None)
    with pytest.raises(ValueError, match="unknown scenario --env"):
        deployment_env_config("sb3_magaddpg/Intersection-Nowhere-v2", None, None)
    with pytest.raises(ValueError, match=r"--decision-rate must be .* in \[1, 100\]"):
        deployment_env_config(ENV, 1000, None)
    with pytest.raises(ValueError, match=r"--duration -1.0: .*duration"):
        deployment_env_config(ENV, None, -1.0)
    with pytest.raises(ValueError, match=r"--inject-drop '1:2:everything': expected AGENT:CYCLE:intent\|plan"):
        parse_faults([], ["1:2:everything"])
    result = subprocess.run([sys.executable, str(ROOT / "train_cli.py"), "deploy", "--model",
                             str(tmp_path / "missing.zip"), "--out", str(tmp_path / "out")], capture_output=True,
                            text=True, cwd=ROOT)
    assert result.returncode == 1 and result.stderr.strip().count("\n") == 0 and "no such file" in result.stderr
    assert deployment_env_config(ENV, 20, None)["simulation_frequency"] == 20


def test_the_deployment_refuses_go_plans_with_a_clear_error() -> None:
    """A deployed CAV perceives only its own vehicles: the inspector's go plans are not run there."""
    from sb3_magaddpg.deploy.decision import check_deployable
    from sb3_magaddpg.safety.inspector import InspectorConfig

    braking = InspectorConfig(**DEPLOYED_INSPECTOR)
    assert check_deployable(braking) == braking and not braking.go_plans
    with pytest.raises(ValueError, match="without go plans"):
        check_deployable(InspectorConfig())  # (go plans are the default)
