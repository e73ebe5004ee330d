"""train_cli.py: dispatch, a short training run on the intersection, Ctrl-C saving model and buffer."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import train_cli
from sb3_magaddpg import MAGADDPG

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "sb3_magaddpg/Intersection-CAVOnly-v1"
RUN = "sb3_magaddpg-Intersection-CAVOnly-v1"
FAST = ["-params", "learning_starts:64", "train_freq:16", "batch_size:32", "--log-interval", "1"]


def command(tmp_path: Path, algo: str, steps: int) -> list[str]:
    return [sys.executable, str(ROOT / "train_cli.py"), "--algo", algo, "--env", ENV_ID, "-n", str(steps),
            "--seed", "3", "-f", str(tmp_path / "logs"), "--tensorboard-log", str(tmp_path / "tb"), *FAST]


def test_options_first_mean_train_and_words_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setitem(train_cli.SUBCOMMANDS, "train", lambda rest: calls.append(("train", rest)))
    monkeypatch.setitem(train_cli.SUBCOMMANDS, "demo", lambda rest: calls.append(("demo", rest)))
    train_cli.main(["--algo", "maddpg"])
    train_cli.main(["demo", "--x"])
    train_cli.main(["train", "-n", "5"])
    assert calls == [("train", ["--algo", "maddpg"]), ("demo", ["--x"]), ("train", ["-n", "5"])]
    with pytest.raises(SystemExit, match="unknown subcommand"):
        train_cli.main(["fly"])


def test_short_training_run_saves_a_loadable_model_and_logs_driving_stats(tmp_path: Path) -> None:
    result = subprocess.run(command(tmp_path, "magaddpg", 256), capture_output=True, text=True, cwd=tmp_path,
                            env={**os.environ, "SDL_VIDEODRIVER": "offscreen"}, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    saved = tmp_path / "logs" / "magaddpg" / f"{RUN}_1"
    model = MAGADDPG.load(saved / f"{RUN}.zip")
    assert model.n_agents == 4 and model.num_timesteps >= 256
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (run_dir,) = (tmp_path / "tb" / RUN).iterdir()
    events = EventAccumulator(str(run_dir))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    expected = {"rollout/success_rate", "rollout/collision_rate", "rollout/mean_speed", "train/critic_loss",
                "train/actor_loss", "rollout/episode_reward", "safety/correction_rate",
                "safety/conflicts_per_episode"}  # magaddpg trains with the inspector
    assert expected <= tags, sorted(tags)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_saves_model_and_replay_buffer(tmp_path: Path, signum: int) -> None:
    process = subprocess.Popen(command(tmp_path, "maddpg", 10**6), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=tmp_path, env={**os.environ, "SDL_VIDEODRIVER": "offscreen"})
    assert process.stdout is not None
    for line in process.stdout:  # wait until training has produced a first log table
        if "n_updates" in line:
            break
    process.send_signal(signum)
    output, _ = process.communicate(timeout=300)
    saved = tmp_path / "logs" / "maddpg" / f"{RUN}_1"
    assert process.returncode == 0, output[-3000:]
    assert (saved / f"{RUN}.zip").is_file()
    assert (saved / "replay_buffer.pkl").is_file()
