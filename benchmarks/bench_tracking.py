"""Tracking: frames/s of the ORB RGB-D front end at 640x480 against bare OpenCV ORB extraction on the same frames.

Frames are loaded before timing, so the figures are tracking alone (the loaders have their own benchmark).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2

from semmap.data.frames import FramesDataset
from semmap.data.synthetic import SyntheticScenes
from semmap.evaluation.trajectory import evaluate_trajectory
from semmap.tracking.features import to_gray
from semmap.tracking.orb import OrbTracker

SHARED_DATA = Path(os.environ.get("SEMMAP_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
SEVEN_SCENES = SHARED_DATA / "7scenes_tsdf_fusion_python" / "data"


def _sequences() -> dict:
    synthetic = SyntheticScenes(progress=False)
    sequences = {s: [synthetic[i] for i in synthetic.frame_indices(s)] for s in synthetic.scenes}
    if SEVEN_SCENES.is_dir():
        dataset = FramesDataset(SEVEN_SCENES)
        sequences["7scenes"] = [dataset[i] for i in range(len(dataset))]
    return sequences


def _orb_only(frames: list, n_features: int) -> float:
    orb = cv2.ORB_create(nfeatures=n_features, scaleFactor=1.2, nlevels=8, fastThreshold=20)
    start = time.perf_counter()
    for frame in frames:
        orb.detectAndCompute(to_gray(frame.rgb), None)
    return len(frames) / (time.perf_counter() - start)


def run() -> dict:
    rows = {}
    total_frames, total_seconds, total_ref = 0, 0.0, 0.0
    for name, frames in _sequences().items():
        tracker = OrbTracker()
        start = time.perf_counter()
        track = tracker.run(frames)
        seconds = time.perf_counter() - start
        ref_fps = _orb_only(frames, tracker.extractor.n_features)
        ate = evaluate_trajectory(track.trajectory(), track.ground_truth_trajectory(), "se3")["ate_rmse"]
        rows[name] = {"frames": len(frames), "size": [frames[0].width, frames[0].height],
                      "fps": len(frames) / seconds, "orb_extraction_fps": ref_fps,
                      "tracking_vs_extraction": (len(frames) / seconds) / ref_fps, "ate_rmse_m": ate,
                      "lost": track.info["lost"], "keyframes": track.info["keyframes"],
                      "mean_observations": track.info["mean_observations"]}
        total_frames += len(frames)
        total_seconds += seconds
        total_ref += len(frames) / ref_fps
    fps = total_frames / total_seconds
    summary = [f"{name}: {r['fps']:.1f} frames/s ({r['size'][0]}x{r['size'][1]}), ATE {100 * r['ate_rmse_m']:.2f} cm, "
               f"{r['tracking_vs_extraction']:.2f}x of bare ORB extraction ({r['orb_extraction_fps']:.1f} frames/s)"
               for name, r in rows.items()]
    summary.append(f"all: {fps:.1f} frames/s tracking over {total_frames} frames "
                   f"({fps * total_ref / total_frames:.2f}x of bare ORB extraction); goal >= 15 frames/s")
    return {"sequences": rows, "fps": fps, "tracking_vs_extraction": fps * total_ref / total_frames,
            "summary": summary}
