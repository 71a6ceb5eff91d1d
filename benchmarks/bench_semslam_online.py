"""Online Sem-SLAM at the default settings (configs/mapper/default.yaml) on a whole synthetic sequence: tracking and
mapping time per frame, split, the first frame's mapping, and the frames per second against the online issue's
goal of 1 frame/s at 160x120 (no published Sem-SLAM code exists to run beside it: the ratio is to the goal).

Every frame is new to the tracker and the mapper (one pass over the sequence, as a user runs it). Figures are
medians over the frames, with the load average beside them; ATE is printed so a faster setting that loses the
track shows as such.
"""

from __future__ import annotations

import os
import statistics
import time

SCENE, FRAMES = "scene0001_00", 24


def run() -> dict:
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from semmap.tasks.semslam_online import ate_of, run_online, scene_frames
    from benchmarks import __file__ as here
    from pathlib import Path

    configs = Path(here).resolve().parents[1] / "configs"
    with initialize_config_dir(config_dir=str(configs), version_base=None):
        cfg = compose("evaluate", overrides=["task=semslam", f"task.scene={SCENE}", f"task.frames={FRAMES}",
                                             "task.progress=false"])
    _, frames, indices = scene_frames(cfg)
    source = instantiate(cfg.labels.source)
    load_before = os.getloadavg()
    started = time.perf_counter()
    outcome = run_online(cfg, frames, indices, source, progress=False)
    wall = time.perf_counter() - started
    load_after = os.getloadavg()
    records = outcome.records[1:]
    track_ms = statistics.median(1000 * r.track_seconds for r in records)
    mapped = [1000 * r.map_seconds for r in records if r.mapped]
    map_ms = statistics.median(mapped) if mapped else 0.0
    per_frame = statistics.median(1000 * (r.track_seconds + r.map_seconds) for r in records)
    fps = len(outcome.records) / outcome.seconds
    fps_after_first = len(records) / sum(r.track_seconds + r.map_seconds for r in records)
    comparison, _ = ate_of(outcome, "none")
    ate = None if comparison is None else comparison.report["ate_rmse"]
    first_s = outcome.records[0].map_seconds
    summary = [f"{FRAMES} frames of {SCENE} at {cfg.mapper.image_size[1]}x{cfg.mapper.image_size[0]}: {fps:.2f} "
               f"frames/s with the first frame's mapping ({first_s:.1f} s), {fps_after_first:.2f} frames/s after it "
               f"(goal 1 frame/s)",
               f"tracking median {track_ms:.0f} ms/frame; mapping median {map_ms:.0f} ms per mapping "
               f"(every {cfg.mapper.mapping.every} frames); tracking + mapping median {per_frame:.0f} ms/frame",
               f"ATE {'-' if ate is None else f'{100 * ate:.1f} cm'}, tracking failures "
               f"{sum(r.failed for r in outcome.records)}; load average {load_before[0]:.2f} -> {load_after[0]:.2f}"]
    return {"frames": FRAMES, "scene": SCENE, "fps": round(fps, 3), "fps_after_first": round(fps_after_first, 3),
            "first_mapping_s": round(first_s, 2), "tracking_ms_median": round(track_ms, 1),
            "mapping_ms_median": round(map_ms, 1), "frame_ms_median": round(per_frame, 1),
            "wall_s": round(wall, 1), "ate_rmse": ate, "goal_fps": 1.0,
            "load_average": [round(load_before[0], 2), round(load_after[0], 2)], "summary": summary}
