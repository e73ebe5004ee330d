"""Model archives on disk: atomic writes, and which algorithm saved an archive (read without loading it).

An interrupted write (a second Ctrl-C, a ``kill``, a full disk) must never leave a truncated model or replay
buffer where the next run would load it: :func:`atomic_file` writes to a temporary file in the target's
folder and renames it over the target only once it is complete (``os.replace`` is atomic on one file system).

:func:`saved_algorithm` reads an SB3 ``.zip``'s ``data`` entry, which holds the model's attributes as JSON, and
tells the algorithm from them: the policy class (``MADDPGPolicy`` for MADDPG, ``AttentionMADDPGPolicy`` for
the attention algorithms) and the ``n_attached`` attribute that only MAGADDPG has. Nothing is unpickled: the
policy class name is read from the pickle's opcodes.

:func:`evaluation_copy` writes the archive a model is committed as (``models/``): the same archive with each
optimizer's moment estimates left out. It loads with the algorithm's ``load`` and acts exactly as the full
one; training resumed from it starts its optimizers afresh.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import io
import json
import os
import pickletools
import secrets
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

OUR_POLICIES = {"MADDPGPolicy": "MADDPG", "AttentionMADDPGPolicy": "AttentionMADDPG"}


def with_suffix(path: str | os.PathLike[str], suffix: str) -> Path:
    """``path`` with ``.suffix`` added when it has none, as SB3 names the files it saves."""
    path = Path(path)
    return path if path.suffix else path.with_name(f"{path.name}.{suffix}")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str], suffix: str) -> Iterator[IO[bytes]]:
    """A binary file object whose content replaces ``path`` only when the ``with`` block completes.

    The data goes to a hidden temporary file in the same folder (created if needed), is flushed to disk,
    then renamed to ``path``; on any exception, ``KeyboardInterrupt`` included, the temporary file is
    removed and ``path`` keeps its previous content (or stays absent).

    :param path: the target file; ``.suffix`` is added when it has no suffix (SB3's naming)
    :param suffix: e.g. ``"zip"`` or ``"pkl"``
    """
    target = with_suffix(path, suffix)
    target.parent.mkdir(parents=True, exist_ok=True)
    # the name is chosen before the file exists, so a signal at any point after ``try`` (even as the file
    # is being created) finds it to remove; ``"xb"`` never opens a file that is already there
    temporary = target.parent / f".{target.name}.{secrets.token_hex(8)}.tmp"
    try:
        with open(temporary, "xb") as file:  # mode 0666 less the umask: an ordinary file once renamed
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, target)
    except BaseException as error:
        if not (isinstance(error, FileExistsError) and error.filename == str(temporary)):  # not another's file
            with contextlib.suppress(FileNotFoundError):
                os.unlink(temporary)
        raise


def _pickled_class_name(entry: Any) -> str | None:
    """The class name of a pickled class reference in SB3's JSON (``{":serialized:": base64}``), unpickling nothing."""
    if not isinstance(entry, dict) or not isinstance(entry.get(":serialized:"), str):
        return None
    try:
        strings = [arg for opcode, arg, _ in pickletools.genops(base64.b64decode(entry[":serialized:"]))
                   if isinstance(arg, str) and "UNICODE" in opcode.name]
    except (ValueError, binascii.Error):
        return None
    return strings[1].rsplit(".", 1)[-1] if len(strings) >= 2 else None


def archive_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``data`` entry (the model's attributes) of an SB3 archive; ``ValueError`` if it is not one.

    :param path: the ``.zip`` (``.zip`` is added when the name has no suffix, as SB3's ``load`` does)
    """
    path = Path(path)
    if not path.is_file() and not path.suffix:
        path = with_suffix(path, "zip")
    if not path.is_file():
        raise ValueError(f"model file not found: {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not a Stable-Baselines3 model archive (corrupt or another file): {error}") \
            from error
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not a Stable-Baselines3 model archive (its data entry is not a dict)")
    return data


def saved_algorithm(path: str | os.PathLike[str]) -> tuple[str | None, str | None]:
    """Which algorithm saved the archive at ``path``.

    :return: ``(algorithm, policy)``: the algorithm is ``"MADDPG"``, ``"AttentionMADDPG"``, ``"MAGADDPG"`` or
        ``None`` for a model of another algorithm (PPO, DDPG...); the policy is the saved policy class's name
        (``None`` if unreadable)
    :raises ValueError: the file is missing or not an SB3 archive
    """
    data = archive_data(path)
    policy = _pickled_class_name(data.get("policy_class"))
    algorithm = OUR_POLICIES.get(policy or "") if "n_agents" in data else None
    if algorithm == "AttentionMADDPG" and "n_attached" in data:
        algorithm = "MAGADDPG"
    return algorithm, policy


def check_archive(path: str | os.PathLike[str], algorithm: str) -> str:
    """Raise a one-line ``ValueError`` unless ``path`` holds a model that ``algorithm`` can load.

    MADDPG archives load as MADDPG only; AttentionMADDPG and MAGADDPG archives (the same networks) load as
    either of the two. Returns the archive's own algorithm.

    :param path: the ``.zip``
    :param algorithm: the class name of the loading algorithm
    """
    saved, policy = saved_algorithm(path)
    if saved is None:
        raise ValueError(f"{path} is not a model of sb3-magaddpg's algorithms (its policy is {policy or 'unknown'}:"
                         f" a model of another algorithm, e.g. PPO or DDPG); {algorithm} cannot load it")
    attention = {"AttentionMADDPG", "MAGADDPG"}
    if saved != algorithm and not {saved, algorithm} <= attention:
        raise ValueError(f"{path} holds a {saved} model; {algorithm} cannot load it (load it with {saved})")
    return saved


def evaluation_copy(source: str | os.PathLike[str], target: str | os.PathLike[str]) -> None:
    """Write ``target``: the SB3 archive ``source`` without its optimizers' state, compressed.

    Every ``*.optimizer.pth`` entry keeps its parameter groups (learning rate, betas, which parameters), so
    ``load`` accepts the archive, and loses ``state`` (Adam's step counts and moment estimates): about half an
    archive of our algorithms. The networks, the model's attributes and every other entry are copied unchanged.
    Written atomically (:func:`atomic_file`).

    :raises ValueError: ``source`` is not an SB3 archive
    """
    import torch as th  # only here: reading an archive's attributes needs no torch

    archive_data(source)  # a clear error for a file that is not an archive
    with zipfile.ZipFile(with_suffix(source, "zip")) as archive, atomic_file(target, "zip") as file, \
            zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED) as copy:
        for entry in archive.infolist():
            content = archive.read(entry)
            if entry.filename.endswith(".optimizer.pth"):
                state = th.load(io.BytesIO(content), map_location="cpu", weights_only=True)
                buffer = io.BytesIO()
                th.save({**state, "state": {}}, buffer)
                content = buffer.getvalue()
            copy.writestr(entry.filename, content)
