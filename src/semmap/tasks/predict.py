"""task=predict: the segmenter (and the dense CRF when crf.iterations > 0) over every frame, written in the layout
labels=files reads, with colour overlays for a quick look.

DIR/<scene>/<frame_id>.png   class ids (8-bit, 16-bit past 255 classes), 0 = no prediction
DIR/<scene>/<frame_id>.npy   with task.probs=true: the probabilities (C,H,W) float32, which labels=files prefers
DIR/overlays/<scene>/<frame_id>.jpg   the frame blended with the predicted class colours (task.overlays)
DIR/predict.json             what made them (checkpoint and its sha256, CRF, prediction grid); a rerun into the same
                             DIR skips the frames already written and refuses to mix in another run's settings

Predictions are made on the prediction grid of map.crop and map.rescale (the frame itself by default), the grid
task=maps gives its label source, so `labels=files labels.path=DIR` with the same map settings reads them.
"""

from __future__ import annotations

import io
import logging
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from tqdm import tqdm

from semmap.errors import ConfigError, DataError
from semmap.evaluation.overlays import overlay, to_uint8
from semmap.mapping.frames import prediction_grid
from semmap.tasks.map_config import choose_scenes
from semmap.tasks.splits import dataset_for
from semmap.utils.io import atomic_path, file_digest, read_json, write_json_atomic
from semmap.utils.probabilities import predicted_labels

log = logging.getLogger(__name__)

MANIFEST = "predict.json"
OVERLAYS = "overlays"


def prediction_paths(root: Path, scene: str, frame_id: str, probs: bool, overlays: bool) -> dict[str, Path]:
    """The files one frame's prediction is written to (those labels=files finds first)."""
    paths = {"png": root / scene / f"{frame_id}.png"}
    if probs:
        paths["npy"] = root / scene / f"{frame_id}.npy"
    if overlays:
        paths["overlay"] = root / OVERLAYS / scene / f"{frame_id}.jpg"
    return paths


def write_label_png(path: Path, label: np.ndarray) -> Path:
    """(H,W) class ids as a single-channel PNG, 8-bit when they fit, else 16-bit; written atomically."""
    image = label.astype(np.uint8 if label.max(initial=0) <= 255 else np.uint16)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise DataError(path, "could not encode the label image")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.tobytes())
    return path


def write_npy(path: Path, array: np.ndarray) -> Path:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    return path


def write_overlay(path: Path, rgb: np.ndarray, label: np.ndarray, palette: np.ndarray) -> Path:
    with atomic_path(path) as tmp:
        ok, data = cv2.imencode(".jpg", cv2.cvtColor(overlay(rgb, label, palette=palette), cv2.COLOR_RGB2BGR),
                                [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise DataError(path, "could not encode the overlay")
        tmp.write_bytes(data.tobytes())
    return path


def manifest_of(cfg: DictConfig, source) -> dict:
    """What makes this run's predictions what they are: a rerun with other values must not share the folder."""
    return {"checkpoint": str(source.ckpt_path), "checkpoint_sha256": file_digest(source.ckpt_path),
            "crf_iterations": int(source.iterations),
            "crf": type(source.refine).__name__ if source.refine is not None else None,
            "grid": {"crop": float(cfg.map.crop), "rescale": float(cfg.map.rescale)}, "data": str(cfg.data.name),
            "image_size": None if cfg.data.get("image_size") is None else list(cfg.data.image_size),
            "probs": bool(cfg.task.probs), "classes": source.classes.name,
            "num_classes": source.classes.num_classes}


def check_resume(output_dir: Path, manifest: dict) -> bool:
    """True when output_dir already holds predictions of the same settings; ConfigError when of others."""
    path = output_dir / MANIFEST
    if not path.exists():
        return False
    before = read_json(path, "the predictions' manifest")
    differ = sorted(k for k in manifest if before.get(k) != manifest[k])
    if differ:
        raise ConfigError(f"{output_dir} holds predictions made with other settings ({', '.join(differ)}: "
                          f"{[before.get(k) for k in differ]} there, {[manifest[k] for k in differ]} now); "
                          "use a new output_dir or the same settings to resume")
    return True


def run(cfg: DictConfig, output_dir: Path) -> dict:
    output_dir = Path(output_dir)
    if cfg.task.get("threads"):
        torch.set_num_threads(int(cfg.task.threads))
    if cfg.labels.get("name") != "segmenter":
        raise ConfigError("task=predict runs the segmenter: use labels=segmenter (its default) with ckpt_path=CKPT")
    # predictions in the data's class set (classes=..., labels.source.classes), the checkpoint's mapped to it
    source = instantiate(cfg.labels.source)
    source.check()
    dataset = dataset_for(cfg.data, cfg.task.get("scenes"), "task.scenes")
    scenes = choose_scenes(cfg.task, dataset, source)
    frames = dataset.select_scenes(scenes)
    if len(frames) == 0:
        raise ConfigError(f"no frames to predict in scenes {scenes}")
    manifest = manifest_of(cfg, source)
    resumed = check_resume(output_dir, manifest)
    write_json_atomic(output_dir / MANIFEST, manifest)
    probs_too, overlays = bool(cfg.task.probs), bool(cfg.task.overlays)
    crop, rescale = float(cfg.map.crop), float(cfg.map.rescale)
    written = skipped = 0
    ms: list[float] = []
    for i in tqdm(range(len(frames)), desc="predicting", unit="frame", disable=None if cfg.task.progress else True):
        record = frames.records[i]
        paths = prediction_paths(output_dir, record.scene, record.frame_id, probs_too, overlays)
        if all(p.exists() for p in paths.values()):
            skipped += 1  # written by an earlier run of the same settings (each file is complete or absent)
            continue
        frame = frames[i]
        grid = prediction_grid(frame, crop, rescale)
        start = time.perf_counter()
        pred = source(grid)
        ms.append(1000 * (time.perf_counter() - start))
        label = predicted_labels(pred.probs, dim=0).numpy()
        label[~pred.labelled.numpy()] = 0
        write_label_png(paths["png"], label)
        if probs_too:
            write_npy(paths["npy"], pred.probs.numpy().astype(np.float32))
        if overlays:
            write_overlay(paths["overlay"], to_uint8(grid.rgb), label, source.classes.palette)
        written += 1
    report = {"frames": len(frames), "written": written, "skipped": skipped, "resumed": resumed, "scenes": scenes,
              "ms_per_frame": float(np.median(ms)) if ms else None, **manifest,
              "layout": "<scene>/<frame_id>.png" + (" and .npy" if probs_too else ""),
              "labels_files": f"labels=files labels.path={output_dir}"}
    write_json_atomic(output_dir / "report.json", report)
    print(f"predicted {written} frames ({skipped} already there) of {len(scenes)} scene(s) into {output_dir}"
          + (f", {report['ms_per_frame']:.0f} ms per frame" if ms else ""))
    print(f"use them with: evaluate.py task=maps labels=files labels.path={output_dir}")
    return report


__all__ = ["prediction_paths", "run", "write_label_png"]
