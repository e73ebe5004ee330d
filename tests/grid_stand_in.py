"""A stand-in for ``train_cli.py`` in tests/test_grid.py: the files experiments/grid.py reads, in a fraction of a
second.

Copied as ``train_cli.py`` into a test's ``--root``. Training counts its steps (slowly while a file ``SLOW`` is in
the working folder), writes a TensorBoard scalar and saves ``<-f>/<algo>/<env>_<i>/<env>.zip`` holding
``num_timesteps`` the way rl-zoo3 does; on SIGTERM it saves the model and ``replay_buffer.pkl`` and exits 143 as
``train_cli.py`` does; ``-i`` continues a saved model. ``evaluate`` writes ``summary.json``, ``episodes.csv`` and
``trajectories.csv`` (five episodes, ending at 11, 24.5 and 38 s with success, at 44 s in a crash, and at the time
limit, ``--duration`` or 30 s, with a CAV still on the road). Every call is appended to ``calls.jsonl`` in the
working folder.
"""

from __future__ import annotations

import json
import signal
import sys
import time
import zipfile
from pathlib import Path


def option(args: list[str], flag: str) -> str | None:
    return args[args.index(flag) + 1] if flag in args else None


def steps_of(model: str) -> int:
    with zipfile.ZipFile(model) as archive:
        return int(json.loads(archive.read("data"))["num_timesteps"])


def save(folder: Path, name: str, steps: int, buffer: bool) -> None:
    with zipfile.ZipFile(folder / f"{name}.zip", "w") as archive:
        archive.writestr("data", json.dumps({"num_timesteps": steps}))
    if buffer:
        (folder / "replay_buffer.pkl").write_bytes(b"buffer")


def log_scalar(tb_dir: Path, step: int) -> None:
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    writer = EventFileWriter(str(tb_dir))
    value = Summary.Value(tag="rollout/mean_reward", simple_value=0.25)
    writer.add_event(Event(step=step, wall_time=time.time(), summary=Summary(value=[value])))
    writer.close()


def stop(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def train(args: list[str]) -> int:
    name = str(option(args, "--env")).replace("/", "-")
    runs = Path(str(option(args, "-f"))) / str(option(args, "--algo"))
    folder = runs / f"{name}_{len(list(runs.glob(f'{name}_*'))) + 1}"
    folder.mkdir(parents=True)
    resumed = option(args, "-i")
    if resumed is not None and not (Path(resumed).parent / "replay_buffer.pkl").is_file():
        print(f"no replay buffer beside {resumed}")
        return 2
    done = 0 if resumed is None else steps_of(resumed)
    target = done + int(str(option(args, "-n")))
    signal.signal(signal.SIGTERM, stop)
    print(f"training from {done} to {target} steps", flush=True)
    try:
        while done < target:
            time.sleep(0.05 if Path("SLOW").exists() else 0.0)
            done = min(target, done + 10)
    except KeyboardInterrupt:
        save(folder, name, done, buffer=True)
        print(f"Interrupted at {done} steps: saving the model and the replay buffer", flush=True)
        return 143
    log_scalar(Path(str(option(args, "--tensorboard-log"))), done)
    save(folder, name, done, buffer=False)
    return 0


def evaluate(args: list[str]) -> int:
    out = Path(str(option(args, "--out")))
    out.mkdir(parents=True, exist_ok=True)
    summary = {"episodes": int(str(option(args, "--episodes"))), "success_rate": 0.75, "collision_rate": 0.25,
               "safety": "--safety" in args, "first_seed": option(args, "--seed"),
               "model_steps": None if option(args, "--model") is None else steps_of(str(option(args, "--model")))}
    (out / "summary.json").write_text(json.dumps(summary))
    limit = option(args, "--duration") or "30"
    (out / "episodes.csv").write_text("episode,success,duration_s,cavs_crashed\n0,True,11.0,0\n1,True,24.5,0\n"
                                      f"2,True,38.0,0\n3,False,44.0,1\n4,False,{limit},0\n")
    (out / "trajectories.csv").write_text("episode,time_s,vehicle_id\n0,0.0,0\n")
    return 0


def main() -> int:
    args = sys.argv[1:]
    with Path("calls.jsonl").open("a") as calls:
        calls.write(json.dumps(args) + "\n")
    return evaluate(args) if args[:1] == ["evaluate"] else train(args)


if __name__ == "__main__":
    sys.exit(main())
