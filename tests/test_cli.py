"""train_cli.py as a user runs it: dispatch and --help, a short training run, defaults, bad input as one-line
errors, Ctrl-C / SIGTERM saving model and buffer atomically with exit status 130 / 143, resuming with -i."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium
import pytest
from stable_baselines3 import DDPG

import train_cli
from sb3_magaddpg import MADDPG, MAGADDPG
from sb3_magaddpg.cli import SUMMARIES
from sb3_magaddpg.zoo import DEFAULT_ENV, prepare_arguments
from tests.test_maddpg import small

ROOT = Path(__file__).resolve().parent.parent
ENV_ID = "sb3_magaddpg/Intersection-CAVOnly-v2"
RUN = "sb3_magaddpg-Intersection-CAVOnly-v2"
PARAMS = {"learning_starts": 64, "train_freq": 16, "batch_size": 32, "buffer_size": 4000}


def fast(**params: int) -> list[str]:
    """Tiny-budget hyperparameters (``-params``, given once: a second ``-params`` replaces the first)."""
    return ["-params", *[f"{key}:{value}" for key, value in {**PARAMS, **params}.items()], "--log-interval", "1"]
ENV = {**os.environ, "SDL_VIDEODRIVER": "offscreen", "PYTHONUNBUFFERED": "1"}


def cli(*args: str) -> list[str]:
    return [sys.executable, str(ROOT / "train_cli.py"), *args]


def command(tmp_path: Path, algo: str, steps: int, *extra: str, **params: int) -> list[str]:
    return cli("--algo", algo, "--env", ENV_ID, "-n", str(steps), "--seed", "3", "-f", str(tmp_path / "logs"),
               "--tensorboard-log", str(tmp_path / "tb"), *fast(**params), *extra)


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, cwd=cwd, env=ENV, timeout=600)


def test_options_first_mean_train_and_words_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setitem(train_cli.SUBCOMMANDS, "train", lambda rest: calls.append(("train", rest)))
    monkeypatch.setitem(train_cli.SUBCOMMANDS, "demo", lambda rest: calls.append(("demo", rest)))
    train_cli.main(["--algo", "maddpg"])
    train_cli.main(["demo", "--x"])
    train_cli.main(["train", "-n", "5"])
    train_cli.main([])
    assert calls == [("train", ["--algo", "maddpg"]), ("demo", ["--x"]), ("train", ["-n", "5"]), ("train", [])]
    with pytest.raises(SystemExit, match="unknown subcommand"):
        train_cli.main(["fly"])


def test_help_lists_the_subcommands_then_rl_zoo3_flags(tmp_path: Path) -> None:
    result = run(cli("--help"), tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    out = result.stdout
    for name, summary in SUMMARIES.items():
        assert f"  {name:<10} {summary}" in out
    assert out.index("demo") < out.index("--trained-agent")  # ours first, then rl-zoo3's flags
    assert "--algo magaddpg --env sb3_magaddpg/Intersection-Heterogeneous-v2" in out


def test_without_algo_and_env_it_trains_magaddpg_on_heterogeneous_traffic(tmp_path: Path) -> None:
    args = prepare_arguments([])
    assert args[args.index("--algo") + 1] == "magaddpg" and args[args.index("--env") + 1] == DEFAULT_ENV
    assert "--progress" in args and "--seed" in args
    assert args[args.index("--num-threads") + 1] == "1"
    assert prepare_arguments(["--num-threads", "2"]).count("--num-threads") == 1
    assert "--env" not in prepare_arguments(["--algo", "ppo"])  # rl-zoo3's own algorithms keep its defaults
    assert "--num-threads" not in prepare_arguments(["--algo", "ppo"])
    result = run(cli("-n", "32", "--seed", "1", "-f", str(tmp_path / "logs"), *fast()), tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    run_name = DEFAULT_ENV.replace("/", "-")
    model = MAGADDPG.load(tmp_path / "logs" / "magaddpg" / f"{run_name}_1" / f"{run_name}.zip")
    assert model.num_timesteps >= 32


def test_short_training_run_saves_a_loadable_model_and_logs_driving_stats(tmp_path: Path) -> None:
    result = run(command(tmp_path, "magaddpg", 256), tmp_path)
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


@pytest.fixture(scope="module")
def archives(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("archives")
    small(MAGADDPG).save(folder / "magaddpg.zip")
    DDPG("MlpPolicy", gymnasium.make("Pendulum-v1")).save(folder / "ddpg.zip")
    return folder


@pytest.mark.parametrize(("args", "message"), [
    (["-n", "0"], "error: -n/--n-timesteps must be a positive number of agent transitions, got '0'"),
    (["-n", "-5"], "error: -n/--n-timesteps must be a positive number of agent transitions, got '-5'"),
    (["-i", "{dir}/missing.zip"], "error: -i/--trained-agent: model file not found: '{dir}/missing.zip'"),
    (["-i", "{dir}/ddpg.zip"], "error: -i/--trained-agent '{dir}/ddpg.zip' is not a model of sb3-magaddpg's "
                               "algorithms (its policy is TD3Policy); --algo magaddpg cannot continue it"),
    (["--algo", "maddpg", "-i", "{dir}/magaddpg.zip"],
     "error: -i/--trained-agent '{dir}/magaddpg.zip' holds a MAGADDPG model, not --algo maddpg: continue it with "
     "--algo magaddpg"),
    (["--seed", "-1"], "error: --seed must be an integer in [0, 1000000)"),
    (["--conf-file", "nowhere.py"], "error: --conf-file: no such file 'nowhere.py' (installed configs: "
                                    "attention_maddpg, maddpg, magaddpg, stable)"),
    (["--env", ENV_ID, "--env-kwargs", "lanes:2.0", "-n", "8"],
     "error: config['lanes'] must be one of (1, 2, 3), got 2.0"),
    (["--env", ENV_ID, "--env-kwargs", "hv_arrival_rate:1e9", "-n", "8"],
     "error: config['hv_arrival_rate'] must be <= 10.0, got 1000000000.0"),
])
def test_bad_input_is_a_one_line_error_naming_the_value(args: list[str], message: str, archives: Path,
                                                        tmp_path: Path) -> None:
    result = run(cli(*[a.format(dir=archives) for a in args], "-f", str(tmp_path / "logs")), tmp_path)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(message.format(dir=archives)), result.stderr[-2000:]


def _interrupt(process: subprocess.Popen, signum: int, wait_for: str) -> str:
    """Send ``signum`` once a line containing ``wait_for`` is printed; the rest of the output."""
    assert process.stdout is not None
    lines = []
    for line in process.stdout:
        lines.append(line)
        if wait_for in line:
            break
    process.send_signal(signum)
    output, _ = process.communicate(timeout=300)
    return "".join(lines) + output


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_saves_model_and_replay_buffer_and_exits_non_zero(tmp_path: Path, signum: int,
                                                                    status: int) -> None:
    process = subprocess.Popen(command(tmp_path, "maddpg", 10**6), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, cwd=tmp_path, env=ENV)
    output = _interrupt(process, signum, "n_updates")  # once training has produced a first log table
    saved = tmp_path / "logs" / "maddpg" / f"{RUN}_1"
    assert process.returncode == status, output[-3000:]
    model = MADDPG.load(saved / f"{RUN}.zip")
    model.load_replay_buffer(saved / "replay_buffer.pkl")
    assert model.replay_buffer.size() > 0 and 0 < model.num_timesteps < 10**6
    assert not list(saved.glob(".*.tmp"))


def test_second_ctrl_c_while_saving_the_buffer_leaves_no_truncated_file(tmp_path: Path) -> None:
    # a buffer large enough (about 100 MB) that its save is still running when the second Ctrl-C arrives
    process = subprocess.Popen(command(tmp_path, "maddpg", 10**6, buffer_size=100_000), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=ENV)
    assert process.stdout is not None
    for line in process.stdout:
        if "n_updates" in line:
            break
    process.send_signal(signal.SIGINT)
    output = _interrupt(process, signal.SIGINT, "Saving replay buffer")
    saved = tmp_path / "logs" / "maddpg" / f"{RUN}_1"
    assert process.returncode == 130, output[-3000:]
    assert "Traceback" not in output
    assert MADDPG.load(saved / f"{RUN}.zip").num_timesteps > 0  # the model is saved first
    assert not list(saved.glob(".*.tmp"))
    if (saved / "replay_buffer.pkl").exists():  # the save finished before the second signal: a whole buffer
        model = MADDPG.load(saved / f"{RUN}.zip")
        model.load_replay_buffer(saved / "replay_buffer.pkl")
        assert model.replay_buffer.size() > 0
    else:
        assert "Interrupted again while saving" in output


def test_resume_continues_the_step_count_and_learns_at_once(tmp_path: Path) -> None:
    first = run(command(tmp_path, "maddpg", 256, "--save-replay-buffer"), tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    saved = tmp_path / "logs" / "maddpg" / f"{RUN}_1" / f"{RUN}.zip"
    before = MADDPG.load(saved)
    # learning_starts above the added steps: a count restarted at 0 would never update
    resumed = run(command(tmp_path, "maddpg", 64, "-i", str(saved), learning_starts=200), tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"Resuming at {before.num_timesteps} steps" in resumed.stdout
    after = MADDPG.load(tmp_path / "logs" / "maddpg" / f"{RUN}_2" / f"{RUN}.zip")
    assert after.num_timesteps >= before.num_timesteps + 64
    assert after._n_updates > before._n_updates
