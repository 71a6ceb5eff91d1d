"""The frame-by-frame story of an online SLAM run as one figure: pose error, tracking loss and time per frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from semmap.evaluation.figures import save_figure  # noqa: E402


@dataclass
class FrameTimeline:
    """Per frame (F,) arrays: tracked loss (nan where not tracked), failed, mapped, keyframe, held out (bool),
    seconds spent tracking and mapping, and the translation error in metres (nan where unknown)."""

    loss: np.ndarray
    failed: np.ndarray
    mapped: np.ndarray
    keyframe: np.ndarray
    heldout: np.ndarray
    track_seconds: np.ndarray
    map_seconds: np.ndarray
    error: np.ndarray

    def __post_init__(self):
        lengths = {len(getattr(self, name)) for name in self.__dataclass_fields__}
        if len(lengths) != 1:
            raise ValueError(f"the timeline's per-frame arrays differ in length: {sorted(lengths)}")


def plot_online_timeline(timeline: FrameTimeline, path: str | Path, title: str = "") -> Path:
    """Three panels over the frame index: translation error (failed frames marked), the tracked loss, and the
    seconds each frame spent tracking and mapping (the first frame's mapping is clipped to keep the rest legible)."""
    frames = np.arange(len(timeline.loss))
    failed = timeline.failed.astype(bool)
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ax = axes[0]
    if np.isfinite(timeline.error).any():
        ax.plot(frames, timeline.error * 100, "-", color="tab:red", lw=1.0, label="translation error")
        ax.plot(frames[failed], timeline.error[failed] * 100, "x", color="k", ms=6, label="tracking failed")
        ax.set(ylabel="error (cm)", title="pose error against the reference (after alignment)")
    else:
        ax.text(0.5, 0.5, "no reference poses to compare with", ha="center", va="center", transform=ax.transAxes)
        ax.set(title="pose error")
    for k in frames[timeline.keyframe.astype(bool)]:
        ax.axvline(k, color="0.85", lw=0.8, zorder=0)
    if np.isfinite(timeline.error).any():
        ax.legend(fontsize=8, loc="upper left")
    ax = axes[1]
    tracked = np.isfinite(timeline.loss)
    ax.plot(frames[tracked], timeline.loss[tracked], ".-", color="tab:blue", lw=0.8, ms=3, label="tracked loss")
    ax.plot(frames[failed & tracked], timeline.loss[failed & tracked], "x", color="k", ms=6, label="failed")
    held = timeline.heldout.astype(bool) & tracked
    ax.plot(frames[held], timeline.loss[held], "o", mfc="none", color="0.5", ms=5, label="held out (not mapped)")
    ax.set(ylabel="loss", title="tracking loss at the tracked pose")
    ax.legend(fontsize=8, loc="upper left")
    ax = axes[2]
    track_ms, map_ms = timeline.track_seconds * 1000, timeline.map_seconds * 1000
    later = (track_ms + map_ms)[1:]
    cap = 1.15 * (float(later.max()) if later.size and later.max() > 0 else 1.0)  # the frames after the first
    ax.bar(frames, track_ms, color="tab:blue", label="tracking")
    ax.bar(frames, np.minimum(map_ms, cap - track_ms), bottom=track_ms, color="tab:orange", label="mapping")
    if len(frames) and track_ms[0] + map_ms[0] > cap:
        ax.text(0, cap * 0.98, f"first mapping {map_ms[0] / 1000:.1f} s", fontsize=8, va="top")
    ax.set_ylim(0, cap)
    ax.set(xlabel="frame", ylabel="ms", title="time per frame")
    ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
