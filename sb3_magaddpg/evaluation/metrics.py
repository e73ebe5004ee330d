"""The evaluation metrics (paper section V-C) from episode records, and the files they are written to."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sb3_magaddpg.evaluation.pet import post_encroachment_time
from sb3_magaddpg.evaluation.rollout import EpisodeRecord

PET_BINS = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 10.0, np.inf]


def episode_pets(record: EpisodeRecord) -> list[tuple[int, int, bool, float]]:
    """PET of every pair (a CAV, any other vehicle) of an episode: ``(cav_id, other_id, other_is_cav, pet_s)``.

    From the trajectory rows (every simulation frame); ``record.pets`` when already computed.
    """
    if record.pets is not None:
        return record.pets
    rows = np.array([(r[3], r[2], r[5], r[6], r[9], r[4]) for r in record.rows], dtype=float).reshape(-1, 6)
    tracks: dict[int, tuple[np.ndarray, ...]] = {}
    for vid in np.unique(rows[:, 0]).astype(int):
        sel = rows[rows[:, 0] == vid]
        tracks[vid] = (sel[:, 1], sel[:, 2:4], sel[:, 4], bool(sel[0, 5]))
    pets = []
    cav_ids = sorted(v for v, t in tracks.items() if t[3])
    for cav in cav_ids:
        t_a, xy_a, h_a, _ = tracks[cav]
        for other, (t_b, xy_b, h_b, other_is_cav) in tracks.items():
            if other == cav or (other_is_cav and other < cav):
                continue
            if xy_a.shape[0] < 2 or xy_b.shape[0] < 2:
                continue
            lo, hi = np.maximum(xy_a.min(0), xy_b.min(0)), np.minimum(xy_a.max(0), xy_b.max(0))
            if np.any(lo - hi > 4.0):  # bounding boxes apart: no shared road space
                continue
            pet = post_encroachment_time(t_a, xy_a, h_a, t_b, xy_b, h_b)
            if pet is not None:
                pets.append((cav, other, other_is_cav, pet))
    return pets


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _pet_stats(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"count": 0}
    counts, _ = np.histogram(values, bins=PET_BINS)
    return {"count": len(values), "mean_s": float(np.mean(values)),
            "quantiles_s": {str(q): float(np.quantile(values, q)) for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
            "histogram": {"bins_s": [b if np.isfinite(b) else "inf" for b in PET_BINS], "counts": counts.tolist()}}


EPISODE_COLUMNS = ("episode", "seed", "success", "duration_s", "cavs_crashed", "cav_cav_collision",
                   "cav_hv_collision", "cavs_arrived", "travel_time_mean_s", "mean_speed", "pet_min_s", "corrections")


def episode_row(record: EpisodeRecord) -> dict[str, Any]:
    """The ``episodes.csv`` row of one episode (:data:`EPISODE_COLUMNS`)."""
    pets = episode_pets(record)
    partners = list(record.crash_partner_is_cav.values())
    return {
        "episode": record.episode, "seed": record.seed, "success": record.success,
        "duration_s": record.duration_s,
        "cavs_crashed": sum(record.crashed.values()),
        "cav_cav_collision": any(p is True for p in partners),
        "cav_hv_collision": any(p is False for p in partners),
        "cavs_arrived": len(record.arrival_time_s),
        "travel_time_mean_s": _mean(list(record.arrival_time_s.values())),
        "mean_speed": _mean(record.cav_speeds),
        "pet_min_s": min((p[3] for p in pets), default=None),
        "corrections": record.corrections,
    }


def summarize(records: list[EpisodeRecord]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary dict and one row per episode."""
    episode_rows, pets_all, pets_cav, pets_hv = [], [], [], []
    for record in records:
        pets = episode_pets(record)
        pets_all += [p[3] for p in pets]
        pets_cav += [p[3] for p in pets if p[2]]
        pets_hv += [p[3] for p in pets if not p[2]]
        episode_rows.append(episode_row(record))
    n = max(len(records), 1)
    summary = {
        "episodes": len(records),
        "success_rate": sum(r["success"] for r in episode_rows) / n,
        "collision_rate": sum(r["cavs_crashed"] > 0 for r in episode_rows) / n,
        "cav_cav_collision_rate": sum(r["cav_cav_collision"] for r in episode_rows) / n,
        "cav_hv_collision_rate": sum(r["cav_hv_collision"] for r in episode_rows) / n,
        "cav_crash_rate": sum(r["cavs_crashed"] for r in episode_rows) / (4 * n),
        "arrival_rate": sum(r["cavs_arrived"] for r in episode_rows) / (4 * n),
        "pet_mean_s": _mean(pets_all),
        "pet": {"all": _pet_stats(pets_all), "cav_cav": _pet_stats(pets_cav), "cav_hv": _pet_stats(pets_hv)},
        "mean_speed": _mean([s for r in records for s in r.cav_speeds]),
        "mean_abs_acceleration": _mean([abs(a) for r in records for a in r.cav_accelerations]),
        "travel_time_mean_s": _mean([t for r in records for t in r.arrival_time_s.values()]),
        "corrections_per_episode": sum(r.corrections for r in records) / n,
        "prior_decisions": {prior: sum(r.prior_decisions.get(prior, 0) for r in records)
                            for prior in sorted({p for r in records for p in r.prior_decisions})},
        "seeds": [r.seed for r in records],
    }
    return summary, episode_rows


def write_outputs(out_dir: str | Path, records: list[EpisodeRecord], extra: dict[str, Any]) -> dict[str, Any]:
    """Write ``summary.json``, ``episodes.csv`` and ``trajectories.csv`` into ``out_dir``; return the summary.

    All at once; :class:`sb3_magaddpg.evaluation.writer.EvaluationWriter` writes them episode by episode.
    """
    from sb3_magaddpg.evaluation.writer import EvaluationWriter

    writer = EvaluationWriter(out_dir)
    try:
        for record in records:
            writer.add(record, keep_rows=True)
    finally:
        writer.close()
    return writer.write_summary(extra)
