"""``train_cli.py evaluate`` / ``record`` as a user runs them (subprocesses): the method as published, outputs
checked before the first episode and written as episodes finish, one-line errors for bad values."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CAV_ONLY = "sb3_magaddpg/Intersection-CAVOnly-v2"


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "offscreen"}
    return subprocess.run([sys.executable, "train_cli.py", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def _one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0]


@pytest.fixture(scope="module")
def magaddpg_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import torch as th

    from sb3_magaddpg import MAGADDPG
    from sb3_magaddpg.make_env import make_vec_env

    path = tmp_path_factory.mktemp("model") / "magaddpg.zip"
    venv = make_vec_env(CAV_ONLY, n_envs=1, seed=0, safety=True)
    model = MAGADDPG("MlpPolicy", venv, buffer_size=1_000, seed=0, device="cpu")
    with th.no_grad():  # an actor that always proposes full throttle: short episodes, the inspector at work
        for policy in (model.actor, model.actor_target):
            policy.mu[0].weight.zero_()
            policy.mu[0].bias.fill_(3.0)
    model.save(path)
    venv.close()
    return path


def test_a_magaddpg_model_is_evaluated_with_its_prior_and_inspector(magaddpg_zip: Path, tmp_path: Path) -> None:
    result = _cli("evaluate", "--model", str(magaddpg_zip), "--env", CAV_ONLY, "--episodes", "1", "--seed", "7",
                  "--out", str(tmp_path / "method"), "--no-progress")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "method" / "summary.json").read_text())
    assert (summary["algorithm"], summary["safety"], summary["prior"], summary["inspector"]) == \
        ("magaddpg", True, "attention", True)
    decisions = summary["prior_decisions"]
    assert decisions.get("attention", 0) > 0 and decisions.get("stand_in", 0) == 0  # the live actor's attention


def test_duration_sets_the_time_limit_of_the_episodes(tmp_path: Path) -> None:
    result = _cli("evaluate", "--policy", "full", "--safety", "--env", CAV_ONLY, "--episodes", "1", "--duration", "2",
                  "--out", str(tmp_path / "short"), "--no-progress")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "short" / "summary.json").read_text())
    assert summary["env_config"]["duration"] == 2.0 and summary["success_rate"] == 0.0  # no CAV crosses in 2 s
    with (tmp_path / "short" / "episodes.csv").open() as handle:
        assert [float(row["duration_s"]) for row in csv.DictReader(handle)] == [2.0]


def test_no_safety_is_the_ablation(magaddpg_zip: Path, tmp_path: Path) -> None:
    result = _cli("evaluate", "--model", str(magaddpg_zip), "--env", CAV_ONLY, "--episodes", "1", "--seed", "7",
                  "--no-safety", "--out", str(tmp_path / "ablation"), "--no-progress")
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "ablation" / "summary.json").read_text())
    assert (summary["algorithm"], summary["safety"], summary["prior"], summary["inspector"]) == \
        ("magaddpg", False, None, False)
    assert summary["prior_decisions"] == {} and summary["corrections_per_episode"] == 0


def test_record_runs_a_magaddpg_model_with_its_prior(magaddpg_zip: Path, tmp_path: Path) -> None:
    out = tmp_path / "episode.gif"
    result = _cli("record", "--model", str(magaddpg_zip), "--env", CAV_ONLY, "--seed", "3", "--max-steps", "2",
                  "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "algorithm magaddpg, safety True, prior attention, inspector True" in result.stdout
    assert "11 frames" in result.stdout  # every simulation frame: 1 + 2 decisions x 5 frames


def test_an_existing_file_as_out_fails_before_the_first_episode(tmp_path: Path) -> None:
    existing = tmp_path / "a_file"
    existing.write_text("not a folder")
    started = time.monotonic()
    result = _cli("evaluate", "--policy", "random", "--env", CAV_ONLY, "--episodes", "1000", "--out", str(existing))
    _one_line_error(result, str(existing), "existing file")
    assert time.monotonic() - started < 60  # 1000 episodes would take far longer
    assert existing.read_text() == "not a folder"


def test_an_unwritable_out_fails_before_the_first_episode() -> None:
    # /sys/kernel is a folder nobody may create files in, root included
    _one_line_error(_cli("evaluate", "--policy", "random", "--episodes", "1000", "--out", "/sys/kernel"),
                    "/sys/kernel", "not a writable folder")


def test_record_checks_its_out_first(tmp_path: Path) -> None:
    _one_line_error(_cli("record", "--policy", "random", "--out", str(tmp_path / "episode.png")), "episode.png",
                    ".gif or .mp4")


@pytest.mark.parametrize(("command", "args", "named"), [
    ("evaluate", ["--seed", "-1"], "-1"),
    ("evaluate", ["--episodes", "0"], "0"),
    ("evaluate", ["--env", "sb3_magaddpg/Intersection-Nowhere-v2"], "Intersection-Nowhere-v2"),
    ("evaluate", ["--num-threads", "0"], "0"),
    ("evaluate", ["--duration", "0"], "0"),
    ("record", ["--seed", "-1"], "-1"),
    ("record", ["--env", "Nowhere"], "Nowhere"),
])
def test_bad_values_are_one_line_errors(tmp_path: Path, command: str, args: list[str], named: str) -> None:
    out = tmp_path / ("out" if command == "evaluate" else "out.gif")
    result = _cli(command, "--policy", "random", *args, "--out", str(out))
    _one_line_error(result, named, args[0])
    assert not (tmp_path / "out" / "summary.json").exists()


def test_a_signal_during_an_episode_write_is_raised_after_it_also_with_other_threads() -> None:
    """``signals_deferred`` holds Ctrl-C for the whole block even where another thread could take the signal."""
    from sb3_magaddpg.evaluation.writer import signals_deferred

    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)  # a thread that does not block the signal
    other.start()
    done = []
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # (other tests' imports may change it)
    try:
        with pytest.raises(KeyboardInterrupt), signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # time for the handler to run, were the signal not held
            done.append("block finished")
        assert done == ["block finished"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored after the block
    finally:
        stop.set()
        signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_keeps_the_finished_episodes(tmp_path: Path, signum: int, status: int) -> None:
    """Ctrl-C (SIGINT) or ``kill`` (SIGTERM) during an evaluation: the finished episodes stay, summary included."""
    out = tmp_path / "eval"
    child = subprocess.Popen([sys.executable, "train_cli.py", "evaluate", "--policy", "random", "--env", CAV_ONLY,
                              "--episodes", "500", "--seed", "40", "--out", str(out), "--no-progress"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            episodes = out / "episodes.csv"
            if episodes.exists() and len(episodes.read_text().splitlines()) >= 3:  # header + 2 episodes
                break
            time.sleep(0.2)
        child.send_signal(signum)
        _, stderr = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == status, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    summary = json.loads((out / "summary.json").read_text())
    with (out / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert summary["interrupted"] is True and summary["episodes_requested"] == 500
    assert 2 <= summary["episodes"] == len(rows) < 500
    assert summary["seeds"] == [int(row["seed"]) for row in rows] == list(range(40, 40 + len(rows)))
    with (out / "trajectories.csv").open() as handle:
        episodes_in_trajectories = {int(row["episode"]) for row in csv.DictReader(handle)}
    assert episodes_in_trajectories == set(range(len(rows)))


def test_an_interrupt_raised_inside_a_compiled_call_is_still_an_interrupt() -> None:
    """A signal that lands in a numba function comes out of the call as a SystemError caused by the interrupt."""
    from sb3_magaddpg.evaluation.cli import Interrupted, interrupt_of

    term = Interrupted(143)
    try:
        try:
            raise term
        except Interrupted as cause:
            raise SystemError("<numba function> returned a result with an exception set") from cause
    except SystemError as error:
        assert interrupt_of(error) is term and interrupt_of(error).exit_code == 143
    assert isinstance(interrupt_of(KeyboardInterrupt()), KeyboardInterrupt)
    assert interrupt_of(SystemError("something else")) is None and interrupt_of(ValueError("x")) is None
