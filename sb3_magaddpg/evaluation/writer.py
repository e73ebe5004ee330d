"""Evaluation outputs written as the episodes finish, so that an interrupted evaluation keeps what it ran.

``episodes.csv`` and ``trajectories.csv`` get each episode's rows (flushed) when it ends; ``summary.json``
is written at the end, or of the finished episodes when the evaluation is interrupted (``"interrupted":
true``). The output folder is checked before the first episode (:func:`check_out_dir`).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

from sb3_magaddpg.evaluation.metrics import EPISODE_COLUMNS, episode_pets, episode_row, summarize
from sb3_magaddpg.evaluation.rollout import TRAJECTORY_COLUMNS, EpisodeRecord


def _check_writable(folder: Path, what: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise ValueError(f"{what} {folder} is not a writable folder ({error.strerror or error})") from error


def check_out_dir(path: str | Path) -> Path:
    """Create the output folder ``path`` (with its parents) and check that files can be written in it.

    :raises ValueError: ``path`` is an existing file, or the folder cannot be created or written to
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--out {folder} is an existing file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"--out {folder}: the folder cannot be created ({error.strerror or error})") from error
    _check_writable(folder, "--out")
    return folder


def check_out_file(path: str | Path, suffixes: tuple[str, ...]) -> Path:
    """Check an output file path before the work that fills it: its suffix, and that its folder is writable.

    :param path: the file to write (it may exist: it is replaced)
    :param suffixes: the allowed suffixes, e.g. ``(".gif", ".mp4")``
    :raises ValueError: a wrong suffix, a folder at ``path``, or a folder that cannot be created or written to
    """
    file = Path(path)
    if file.suffix.lower() not in suffixes:
        raise ValueError(f"--out {file} must end in {' or '.join(suffixes)}")
    if file.is_dir():
        raise ValueError(f"--out {file} is an existing folder, not a file")
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"--out {file}: its folder cannot be created ({error.strerror or error})") from error
    _check_writable(file.parent, f"--out {file}: its folder")
    return file


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends, so an episode is written whole or not at all.

    While the block runs, the two signals are only noted; at its end the previous handlers are back and each
    noted signal is raised again. (Blocking the signals with ``pthread_sigmask`` is not enough: it holds them
    for the calling thread only, and the process's other threads, numba's or torch's, still take them.) Outside
    the main thread, where handlers cannot be set, the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, _frame: noted.append(signum)) for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(noted):
            signal.raise_signal(signum)


class EvaluationWriter:
    """Write ``episodes.csv`` and ``trajectories.csv`` episode by episode, then ``summary.json``.

    :param out_dir: the output folder (checked and created by :func:`check_out_dir`)
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out = check_out_dir(out_dir)
        self.records: list[EpisodeRecord] = []
        self._episodes = open(self.out / "episodes.csv", "w", newline="")  # noqa: SIM115 (closed in close())
        self._trajectories = open(self.out / "trajectories.csv", "w", newline="")  # noqa: SIM115
        self._episode_csv = csv.DictWriter(self._episodes, fieldnames=list(EPISODE_COLUMNS))
        self._episode_csv.writeheader()
        self._trajectory_csv = csv.writer(self._trajectories)
        self._trajectory_csv.writerow(TRAJECTORY_COLUMNS)
        self._flush()

    def _flush(self) -> None:
        for handle in (self._episodes, self._trajectories):
            handle.flush()

    def add(self, record: EpisodeRecord, keep_rows: bool = False) -> None:
        """Append a finished episode to both CSV files (flushed, whole even on Ctrl-C) and keep it for the summary.

        :param record: the episode
        :param keep_rows: keep its trajectory rows in memory; by default they are dropped once written
            (``record.rows`` emptied, its PETs kept in ``record.pets``), so a long evaluation holds no
            trajectories
        """
        record.pets = episode_pets(record)
        row = episode_row(record)
        with signals_deferred():
            self._episode_csv.writerow(row)
            self._trajectory_csv.writerows(record.rows)
            self._flush()
            self.records.append(record)
        if not keep_rows:
            record.rows = []

    def write_summary(self, extra: dict[str, Any], interrupted: bool = False) -> dict[str, Any]:
        """Write ``summary.json`` of the episodes added so far (atomically: a temporary file, then renamed).

        :param extra: keys added to the summary (model, env, commit...)
        :param interrupted: mark the summary as the one of an interrupted evaluation
        :return: the summary
        """
        summary = {**summarize(self.records)[0], **extra}
        if interrupted:
            summary["interrupted"] = True
        temporary = self.out / "summary.json.tmp"
        temporary.write_text(json.dumps(summary, indent=2, default=str))
        os.replace(temporary, self.out / "summary.json")
        return summary

    def close(self) -> None:
        """Close the CSV files."""
        for handle in (self._episodes, self._trajectories):
            handle.close()

    def __enter__(self) -> EvaluationWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()


__all__ = ["EvaluationWriter", "check_out_dir", "check_out_file"]
