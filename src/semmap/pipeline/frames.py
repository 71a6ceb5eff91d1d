"""Which frames of a tracked scene the maps are built from and evaluated on."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from semmap.errors import ConfigError
from semmap.geometry.se3 import rotation_angle


def drop_teleports(poses: list, max_jump_m: float, max_jump_deg: float) -> tuple[list[int], list[int]]:
    """Indices of frames whose pose is continuous with the trajectory, and of those that jump.

    A jump: more than max_jump_m of translation or max_jump_deg of rotation per frame of index gap. The
    trajectory is anchored on its longest run of mutually continuous poses and grown from there in both
    directions, each pose compared with the last one accepted; so a bad first pose is the one dropped.
    """

    def jumps(i: int, j: int) -> bool:
        gap = abs(j - i)
        moved = float((poses[j][:3, 3] - poses[i][:3, 3]).norm())
        turned = math.degrees(float(rotation_angle(poses[i][:3, :3].T @ poses[j][:3, :3])))
        return moved > max_jump_m * gap or turned > max_jump_deg * gap

    valid = [i for i, T in enumerate(poses) if T is not None]
    if not valid:
        return [], []
    runs, start = [], 0
    for n in range(1, len(valid) + 1):
        if n == len(valid) or jumps(valid[n - 1], valid[n]):
            runs.append((start, n))
            start = n
    anchor = max(runs, key=lambda r: r[1] - r[0])[0]  # the first of the longest runs
    kept, jumped = [valid[anchor]], []
    for order in (valid[anchor + 1:], valid[anchor - 1::-1] if anchor else []):
        last = valid[anchor]
        for i in order:
            if jumps(last, i):
                jumped.append(i)
            else:
                kept.append(i)
                last = i
    return sorted(kept), sorted(jumped)


def evenly(items: list[int], count: int | None) -> list[int]:
    """At most `count` items spread evenly over the list (all of them when count is None)."""
    if count is None or len(items) <= count:
        return list(items)
    if count <= 0:
        return []
    step = len(items) / count
    return [items[int(k * step)] for k in range(count)]


@dataclass
class SceneFrames:
    """Frame indices of one scene: inference (maps are built from them), held-out, keyframes; skipped counts."""

    inference: list[int]
    heldout: list[int]
    keyframes: list[int]
    skipped: Counter = field(default_factory=Counter)


def select_frames(track, max_jump_m: float, max_jump_deg: float, keyframe_every: int = 1,
                  skip: int = 1) -> SceneFrames:
    """Keyframes (the tracker's, or every keyframe_every-th posed frame), inference frames (every skip-th
    keyframe) and the held-out frames (the other usable ones) of one scene's track."""
    skipped = Counter()
    skipped["no_pose"] = sum(T is None for T in track.T_wc)
    kept, jumped = drop_teleports(track.T_wc, max_jump_m, max_jump_deg)
    skipped["teleport"] = len(jumped)
    usable = set(kept)
    if track.keyframes:
        keyframes = [k for k in track.keyframes if k in usable]
    else:
        if keyframe_every < 1:
            raise ConfigError(f"map.keyframe_every must be >= 1, got {keyframe_every}")
        keyframes = kept[::keyframe_every]
    if skip < 1:
        raise ConfigError(f"map.skip must be >= 1, got {skip}")
    inference = keyframes[::skip]
    chosen = set(inference)
    heldout = [i for i in kept if i not in chosen]
    return SceneFrames(inference, heldout, keyframes, +skipped)
