"""Online Sem-SLAM at the default settings (configs/mapper/default.yaml) on a whole synthetic sequence: tracking and
mapping time per frame, split, the first frame's mapping, and the frames per second against the online issue's
goal of 1 frame/s at 160x120 (no published Sem-SLAM code exists to run beside it: the ratio is to the goal).

Every frame is new to the tracker and the mapper (one pass over the sequence, as a user runs it). Figures are
medians over the frames, with the load average beside them; ATE is printed so a faster setting that loses the
track shows as such. The same pass is timed again with mapper.tracking.guess=orb and its motion prior (the ORB front
end's time counts as tracking time).
"""

from __future__ import annotations

import os
import statistics
import time

SCENE, FRAMES = "scene0000_00", 60
DATA = ["data.num_scenes=1", "data.frames_per_scene=60"]  # the README's room: the goal is set on 50 frames or more


ORB_GUESS = ["mapper.tracking.guess=orb"]  # ORB's frame-to-frame motion as the guess, held by its prior (1 cm, 0.5 deg)


def measure(extra: list[str]) -> dict:
    """One pass over the sequence with the default settings plus `extra` overrides."""
    from hydra.utils import instantiate

    from benchmarks.config import composed
    from semmap.tasks.semslam_online import ate_of, run_online, scene_frames

    cfg = composed("evaluate", ["task=semslam", *DATA, f"task.scene={SCENE}", f"task.frames={FRAMES}",
                                "task.progress=false", *extra])
    _, frames, indices = scene_frames(cfg)
    source = instantiate(cfg.labels.source)
    load_before = os.getloadavg()
    started = time.perf_counter()
    outcome = run_online(cfg, frames, indices, source, progress=False)
    wall = time.perf_counter() - started
    load_after = os.getloadavg()
    records = outcome.records[1:]
    mapped = [1000 * r.map_seconds for r in records if r.mapped]
    comparison, _ = ate_of(outcome, "none")
    return {"fps": round(len(outcome.records) / outcome.seconds, 3),
            "fps_after_first": round(len(records) / sum(r.track_seconds + r.map_seconds for r in records), 3),
            "first_mapping_s": round(outcome.records[0].map_seconds, 2),
            "tracking_ms_median": round(statistics.median(1000 * r.track_seconds for r in records), 1),
            "mapping_ms_median": round(statistics.median(mapped) if mapped else 0.0, 1),
            "frame_ms_median": round(statistics.median(1000 * (r.track_seconds + r.map_seconds) for r in records), 1),
            "wall_s": round(wall, 1), "ate_rmse": None if comparison is None else comparison.report["ate_rmse"],
            "failures": sum(r.failed for r in outcome.records), "every": int(cfg.mapper.mapping.every),
            "size": list(cfg.mapper.image_size),
            "load_average": [round(load_before[0], 2), round(load_after[0], 2)]}


def run() -> dict:
    default, orb = measure([]), measure(ORB_GUESS)

    def lines(name: str, m: dict) -> list[str]:
        ate = "-" if m["ate_rmse"] is None else f"{100 * m['ate_rmse']:.1f} cm"
        return [f"{name}: {FRAMES} frames of {SCENE} at {m['size'][1]}x{m['size'][0]}: {m['fps']:.2f} frames/s with "
                f"the first frame's mapping ({m['first_mapping_s']:.1f} s), {m['fps_after_first']:.2f} frames/s after "
                f"it (goal 1 frame/s)",
                f"  tracking median {m['tracking_ms_median']:.0f} ms/frame; mapping median {m['mapping_ms_median']:.0f} "
                f"ms per mapping (every {m['every']} frames); tracking + mapping median {m['frame_ms_median']:.0f} "
                f"ms/frame; ATE {ate}, tracking failures {m['failures']}; load average {m['load_average'][0]:.2f} -> "
                f"{m['load_average'][1]:.2f}"]

    summary = lines("defaults", default) + lines("guess=orb with a 1 cm / 0.5 degree prior", orb)
    return {"frames": FRAMES, "scene": SCENE, **default, "goal_fps": 1.0, "orb_guess": orb, "summary": summary}
