"""train.py experiment=semslam: fit the Sem-SLAM field to one scene's frames with known poses (Lightning).

Frames are labelled by the label source (labels=gt | gt_noisy | files | segmenter) at the data's resolution,
then brought to mapper.image_size; every mapper.heldout_every-th posed frame is held out for evaluation.
Writes DIR/checkpoints/last.ckpt (resume with ckpt_path=), DIR/tensorboard/, DIR/mesh.ply (the class-coloured
mesh) and DIR/report.json.
"""

from __future__ import annotations

import logging
import math
import resource
import time
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from semmap.class_sets import check_data_classes, configured_class_set
from semmap.classes import NUM_CLASSES
from semmap.errors import ConfigError, DataError, SemmapError
from semmap.lit.semslam import FieldViews, SemSLAMModule
from semmap.neural.batch import FieldView
from semmap.neural.bounds import bounds_from_views, check_bounds
from semmap.neural.checkpoint import load_field
from semmap.neural.evaluate import score_views
from semmap.neural.losses import LossWeights
from semmap.neural.mesh import extract_mesh, write_mesh_ply
from semmap.neural.optimise import Sampling
from semmap.tasks.splits import dataset_for
from semmap.tasks.train import remove_new, run_outputs, snapshot
from semmap.utils.io import write_json_atomic
from semmap.lit.loggers import build_loggers

log = logging.getLogger(__name__)


def labelled_views(frames, track, label_source, size: tuple[int, int], progress: bool,
                   num_classes: int = NUM_CLASSES) -> list[FieldView]:
    """FieldViews of the frames with a pose, labelled at the frame's size and then resized to size (H, W)."""
    from semmap.tasks.semslam_online import frame_view

    views = []
    for i in tqdm(track.valid_indices(), desc="labelling frames", unit="frame", disable=not progress):
        view = frame_view(frames[i], label_source, size, num_classes)
        view.T_wc = track.T_wc[i].to(torch.float32)
        views.append(view)
    if not views:
        raise SemmapError("no frame of the scene has a pose: nothing to fit")
    return views


def split_views(views: list[FieldView], heldout_every: int) -> tuple[list[FieldView], list[FieldView]]:
    """(training views, held-out views): every heldout_every-th view (from the second on) is held out."""
    held = [v for k, v in enumerate(views) if k % heldout_every == heldout_every // 2]
    train = [v for k, v in enumerate(views) if k % heldout_every != heldout_every // 2]
    if not train or not held:
        raise ConfigError(f"mapper.heldout_every={heldout_every} leaves no training or no held-out view of "
                          f"{len(views)} posed frames")
    return train, held


def scene_bounds(cfg_mapper: DictConfig, views: list[FieldView]) -> tuple[torch.Tensor, torch.Tensor]:
    """mapper.bounds when given (checked to hold every camera), else the box of the views' depth and cameras."""
    cameras = torch.stack([v.T_wc[:3, 3] for v in views])
    if cfg_mapper.get("bounds") is not None:
        lo, hi = (torch.tensor(list(b), dtype=torch.float32) for b in cfg_mapper.bounds)
        check_bounds(lo, hi, cameras)
        return lo, hi
    return bounds_from_views([v.depth for v in views], [v.K for v in views], [v.T_wc for v in views],
                             float(cfg_mapper.bounds_margin))


def check_resume(path, field) -> Path:
    """A checkpoint to resume from must be a field checkpoint of the same field (sizes, bounds, classes)."""
    _, meta = load_field(path)
    if meta["spec"] != field.spec:
        differ = sorted(k for k in set(meta["spec"]) | set(field.spec) if meta["spec"].get(k) != field.spec.get(k))
        raise DataError(path, f"holds another field than this run builds (differs in {', '.join(differ)}): resume "
                              "with the data, scene and mapper settings it was trained with")
    return Path(path)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    m = cfg.mapper
    progress = bool(cfg.task.get("progress", True))
    dataset = dataset_for(cfg.data, cfg.task.get("scene"), "task.scene")
    classes = configured_class_set(cfg)
    check_data_classes(dataset, classes, str(cfg.data.name), "the Sem-SLAM field's renderings")
    scene = cfg.task.get("scene") or dataset.scenes[0]
    if scene not in dataset.scenes:
        raise ConfigError(f"task.scene={scene} is not a scene of data={cfg.data.name} ({', '.join(dataset.scenes[:5])} ...)")
    frames = dataset.select_scenes([scene])
    label_source = instantiate(cfg.labels.source)
    if hasattr(label_source, "check"):
        label_source.check()
    track = instantiate(cfg.poses.source).run(frames, progress=progress)
    views = labelled_views(frames, track, label_source, tuple(m.image_size), progress, classes.num_classes)
    train_views, held_views = split_views(views, int(m.heldout_every))
    lo, hi = scene_bounds(m, views)
    feature_dim = 0 if train_views[0].features is None else int(train_views[0].features.shape[0])
    from semmap.tasks.semslam_online import compiled_as_configured

    field = compiled_as_configured(m, instantiate(m.field)(lo=lo, hi=hi, num_classes=classes.num_classes,
                                                           feature_dim=feature_dim))
    sampling = Sampling(**OmegaConf.to_container(m.sampling, resolve=True))
    weights = LossWeights(**OmegaConf.to_container(m.weights, resolve=True),
                          **OmegaConf.to_container(m.loss, resolve=True))
    meta = {"scene": scene, "data": cfg.data.name, "labels": cfg.labels.name, "poses": cfg.poses.name}
    module = SemSLAMModule(field, sampling, weights, grid_lr=float(m.grid_lr), network_lr=float(m.network_lr),
                           eval_scale=float(m.eval_scale), min_opacity=float(m.min_opacity),
                           log_images=int(m.log_images), max_depth=float(cfg.data.max_depth), meta=meta,
                           classes=classes)
    data = FieldViews(train_views, held_views, int(m.patches), int(m.patch_size), int(cfg.seed or 0))
    ckpt_path = check_resume(cfg.ckpt_path, field) if cfg.get("ckpt_path") else None

    callbacks = [instantiate(c, dirpath=str(output_dir / "checkpoints")) for c in (cfg.get("callbacks") or {}).values()
                 if c is not None]
    logger = build_loggers(cfg.get("logger"), output_dir)
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=logger, default_root_dir=str(output_dir))
    outputs = run_outputs(output_dir, logger)
    before = snapshot(outputs)
    started = time.perf_counter()
    try:
        trainer.fit(module, datamodule=data, ckpt_path=str(ckpt_path) if ckpt_path else None)
    except BaseException:
        if not module.train_losses and trainer.is_global_zero:
            remove_new(outputs, before)
        raise
    fit_seconds = time.perf_counter() - started
    field.eval()
    scores = score_views(field, held_views, sampling, 1.0, float(m.min_opacity),
                         lambda items: tqdm(items, desc="rendering held-out views", unit="view", disable=not progress))
    metrics = scores.metrics(list(classes.names))
    mesh_path = write_mesh_ply(output_dir / "mesh.ply", extract_mesh(field, float(m.mesh_resolution)), classes.palette)
    steps = module.step_seconds[1:] or module.step_seconds
    report = {"task": "semslam_fit", "scene": scene, "data": cfg.data.name, "labels": cfg.labels.name,
              "poses": cfg.poses.name, "fusion": field.spec["fusion"], "grid": field.spec["grid"],
              "compiled": field.compiled,
              "image_size": list(m.image_size), "train_views": len(train_views), "heldout_views": len(held_views),
              **{k: v for k, v in metrics.items()},
              "params": sum(p.numel() for p in field.parameters()),
              "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
              "ms_per_iteration": 1000 * sum(steps) / len(steps) if steps else math.nan,
              "iterations": int(trainer.global_step), "fit_seconds": fit_seconds,
              "loss_first": module.first_terms, "loss_last": module.last_terms,
              "alpha_geo": float(field.alpha_geo.detach()), "alpha_sem": float(field.alpha_sem.detach()),
              "bounds": [lo.tolist(), hi.tolist()], "mesh": str(mesh_path),
              "last_checkpoint": str(output_dir / "checkpoints" / "last.ckpt")
              if (output_dir / "checkpoints" / "last.ckpt").exists() else None,
              "weights": OmegaConf.to_container(m.weights, resolve=True),
              "resumed_from": str(ckpt_path) if ckpt_path else None}
    if trainer.is_global_zero:
        write_json_atomic(output_dir / "report.json", report)
        print(f"Sem-SLAM field on {scene} ({len(train_views)} views, {report['iterations']} iterations, "
              f"{report['ms_per_iteration']:.0f} ms each): held-out mIoU {100 * metrics['miou']:.1f}% "
              f"(input labels {100 * metrics['input_miou']:.1f}%), depth L1 {100 * metrics['depth_l1']:.2f} cm, "
              f"PSNR {metrics['psnr']:.1f} dB\nreport: {output_dir / 'report.json'}   mesh: {mesh_path}")
    return report
