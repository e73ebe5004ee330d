"""What the simulator sends one CAV each cycle: its observation and the part of the scene it perceives.

The in-process inspector reads one :class:`~sb3_magaddpg.safety.scene.Scene` of the whole road. A deployed CAV
gets only :func:`perceived_rows` of it: the CAVs (V2V), the HVs of its observation rows (its N_i), the vehicle
ahead of it, the crashed vehicles, and what the prediction of those needs (the leaders they follow and the
vehicles they yield to, transitively: an HV's predicted travel depends on nothing else). Algorithm 2 on this
:func:`sub_scene` decides the CAV's action exactly as on the whole scene: the inspector counts no other vehicle
for it (``tests/test_deploy.py`` checks it on recorded scenes).

:func:`scene_arrays` and :func:`scene_from_arrays` carry a scene through a message.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sb3_magaddpg.safety.scene import STATIC, Scene

INDEX_FIELDS = ("leader", "stop_for")  # per-row fields holding a row index (-1: none)


def perceived_rows(scene: Scene, cav: int, observed_ids: np.ndarray) -> np.ndarray:
    """The rows of ``scene`` CAV ``cav`` (an index into ``scene.cav_rows``) perceives, sorted.

    :param observed_ids: the vehicle identities of the CAV's observation rows (its N_i; -1 for empty rows)
    """
    keep = np.isin(scene.ids, np.asarray(observed_ids)[np.asarray(observed_ids) >= 0]) | (scene.kind == STATIC)
    keep[scene.cav_rows] = True
    leader = scene.leader[scene.cav_rows[cav]]
    if leader >= 0:
        keep[leader] = True
    while True:  # the leaders and yielded-to vehicles of the kept rows, until nothing is added
        links = np.concatenate([scene.leader[keep], scene.stop_for[keep]])
        grown = keep.copy()
        grown[links[links >= 0]] = True
        if (grown == keep).all():
            return np.flatnonzero(keep)
        keep = grown


def sub_scene(scene: Scene, rows: np.ndarray) -> Scene:
    """The scene of ``rows`` only (which must hold every CAV), row indices renumbered."""
    rows = np.asarray(rows, dtype=int)
    new_index = np.full(scene.n_vehicles, -1, dtype=int)
    new_index[rows] = np.arange(rows.size)
    values = {}
    for f in dataclasses.fields(Scene):
        if not f.init:
            continue
        value = getattr(scene, f.name)
        if f.name in INDEX_FIELDS:
            value = np.where(value[rows] >= 0, new_index[np.maximum(value[rows], 0)], -1)
        elif f.name == "cav_rows":
            value = new_index[value]
        elif f.name == "hv_entries":  # (N_cav, N): a column per row
            value = value[:, rows]
        elif isinstance(value, np.ndarray) and value.ndim and value.shape[0] == scene.n_vehicles and \
                f.name not in ("distances", "cav_entries"):
            value = value[rows]
        values[f.name] = value
    return Scene(**values)


def scene_arrays(scene: Scene) -> dict[str, np.ndarray]:
    """The scene's constructor fields as arrays, for :func:`~sb3_magaddpg.deploy.transport.pack`."""
    return {f"scene.{f.name}": np.asarray(getattr(scene, f.name)) for f in dataclasses.fields(Scene) if f.init}


def scene_from_arrays(arrays: dict[str, np.ndarray]) -> Scene:
    """The :class:`Scene` of :func:`scene_arrays`."""
    return Scene(**{name[len("scene."):]: value for name, value in arrays.items() if name.startswith("scene.")})


__all__ = ["perceived_rows", "scene_arrays", "scene_from_arrays", "sub_scene"]
