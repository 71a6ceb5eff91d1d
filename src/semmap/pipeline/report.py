"""The report blocks of maps: one block per map and scene, and the blocks of several scenes combined."""

from __future__ import annotations

import math

from semmap.evaluation.maps import Score2D
from semmap.pipeline.build import BuildStats
from semmap.pipeline.score import MapScore

SCORES_2D = ("overall_acc", "mean_class_acc", "miou", "coverage", "heldout")


def map_statistics(m) -> dict:
    """The map's own figures (statistics() where it has one) and its element count."""
    own = m.statistics() if callable(getattr(m, "statistics", None)) else {}
    return {"elements": len(m.elements()), **own}


def method_block(m, score: MapScore, build: BuildStats, key: str, files: dict | None = None) -> dict:
    """One map's block of one scene: 2D scores (inference and held-out), 3D match, size, time, files."""
    block = {**score.inference.metrics(), "heldout": score.heldout.metrics(), **score.matched_3d,
             "bytes": int(m.nbytes()), **map_statistics(m), "ms_per_frame": build.ms_per_frame(key)}
    block.update(files or {})
    return block


def mean_of(values) -> float:
    finite = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(finite) / len(finite) if finite else math.nan


def combine_values(values: list):
    """Integers summed, floats averaged (NaN left out), dicts key by key; other values (lists, text) dropped."""
    first = values[0]
    if isinstance(first, dict):
        out = {}
        for k in first:
            combined = combine_values([v[k] for v in values if isinstance(v, dict) and k in v])
            if combined is not None:
                out[k] = combined
        return out
    if isinstance(first, bool) or not isinstance(first, (int, float)):
        return None
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return sum(values)
    return mean_of(values)


def combined_block(blocks: list[dict], inference: Score2D, heldout: Score2D) -> dict:
    """A map's block over several scenes: the 2D scores of the frames of all scenes together (from the merged
    confusions), every other number combined by combine_values."""
    rest = combine_values([{k: v for k, v in b.items() if k not in SCORES_2D} for b in blocks])
    return {**inference.metrics(), "heldout": heldout.metrics(), **rest}
