"""task=maps: build every configured map side by side from the same frames, score them, write the report.

Per scene: poses from the pose source; keyframes (the tracker's, or every map.keyframe_every-th posed frame);
inference frames = every map.skip-th keyframe, labelled by the label source on the prediction grid (crop c,
rescale r); every map integrates the same observations; each is then rendered into inference and held-out
frames and scored against ground truth, and matched in 3D against a cloud from ground-truth labels and poses.
This module reads the config and writes files; the work is semmap.pipeline's.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections import Counter
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from semmap.class_sets import SCANNET20, ClassSet, check_data_classes, configured_class_set
from semmap.errors import ConfigError, SemmapError
from semmap.evaluation.maps import Score2D
from semmap.mapping.multi_view_stats import accuracy_of
from semmap.pipeline import (BuildStats, GridSettings, MatchSettings, Observer, TrackKeypoints, View,
                             build_maps, combined_block, evenly, gt_cloud, method_block, score_maps, select_frames)
from semmap.tasks.map_config import choose_scenes, map_configs
from semmap.tasks.map_report import write_report
from semmap.tasks.splits import dataset_for
from semmap.utils.io import atomic_dir, write_json_atomic

log = logging.getLogger(__name__)


def build_scene_maps(configs: dict[str, DictConfig], track, classes=SCANNET20) -> dict:
    """Fresh maps for one scene (report key -> map), exporting in the colours of `classes`; maps that need what
    this track lacks are left out."""
    have = {"keypoints"} if track.map_points is not None else set()
    maps = {}
    for key, node in configs.items():
        m = instantiate(node)
        if hasattr(m, "palette"):
            m.palette = classes.palette
        missing = set(getattr(m, "needs", ())) - have
        if missing:
            log.warning("%s needs %s (the map points of poses=orb); it is left out", key, ", ".join(sorted(missing)))
            continue
        maps[key] = m
    return maps


def export_maps(maps: dict, folder: Path) -> dict[str, dict]:
    """Each map's files (its own export), their names and sizes; the first file is the map's own format.

    task=maps exports into a hidden staging folder (maps_output) that replaces DIR/maps only once every
    scene's maps are written, so DIR/maps holds one run's complete set or nothing.
    """
    files = {}
    for key, m in maps.items():
        paths = m.export(folder, key)
        files[key] = {"files": [p.name for p in paths], "bytes_disk": paths[0].stat().st_size,
                      "bytes_disk_all": sum(p.stat().st_size for p in paths)}
    return files


@contextlib.contextmanager
def maps_output(output_dir: Path, export: bool):
    """Where a run exports its maps: a fresh hidden folder DIR/.maps.tmp-<pid>-<hex> that takes the place of
    DIR/maps (the old set removed) when the block succeeds, and is removed when it fails; stale ones of killed
    runs are removed first (semmap.utils.io.atomic_dir). Yields None when the run exports nothing (task.export
    false: DIR/maps is left as it is)."""
    if not export:
        yield None
        return
    with atomic_dir(output_dir / "maps") as staging:
        yield staging


def map_files(staging: Path | None) -> list[str]:
    """The files a run exported, as paths relative to the run folder once in place: maps/[scene/]name."""
    if staging is None:
        return []
    return sorted(f"maps/{p.relative_to(staging).as_posix()}" for p in staging.rglob("*") if p.is_file())


def combine_scenes(per_scene: dict[str, dict], order: list[str]) -> tuple[dict, dict]:
    """(methods, frames) of a report over several scenes from the scenes' own reports: each map's 2D scores from
    the merged confusions of all scenes (scores_2d), its other figures combined (combined_block); frame counts
    summed. One code for a multi-scene run and for task=summarize's merge of single-scene runs."""
    blocks, merged, counts = {}, {}, Counter()
    for report in per_scene.values():
        for key, block in report["methods"].items():
            blocks.setdefault(key, []).append(block)
            state = report["scores_2d"][key]
            inf, held = merged.get(key, (Score2D(), Score2D()))
            merged[key] = (inf.merge(Score2D.from_state(state["inference"])),
                           held.merge(Score2D.from_state(state["heldout"])))
        counts.update({"frames": report["frames"], "inference": report["inference_frames"],
                       "heldout": report["heldout_frames"]})
        counts.update({f"skipped_{k}": v for k, v in report["skipped"].items()})
    keys = [k for k in order if k in blocks] + [k for k in blocks if k not in order]
    return {key: combined_block(blocks[key], *merged[key]) for key in keys}, dict(counts)


def map_scene(cfg: DictConfig, configs: dict, frames, track, label_source, output_dir: Path, folder: str | None,
              classes: ClassSet, maps_root: Path | None = None):
    """Build, export, score and draw the maps of one scene (labelled in `classes`); returns its report and its
    maps' 2D scores.

    The maps are exported under maps_root (default DIR/maps), in its subfolder `folder` when given.
    """
    cfg_map, cfg_task = cfg.map, cfg.task
    progress = bool(cfg_task.progress)
    chosen = select_frames(track, float(cfg_map.max_jump_m), float(cfg_map.max_jump_deg),
                           int(cfg_map.keyframe_every), int(cfg_map.skip))
    scene = frames[0].scene if len(frames) else "?"
    if not chosen.inference:
        raise SemmapError(f"scene {scene}: no inference frames (no frame has a usable pose)")
    maps = build_scene_maps(configs, track, classes)
    grid = GridSettings(float(cfg_map.crop), float(cfg_map.rescale), float(cfg_map.min_depth),
                        float(cfg_map.max_depth))
    observer = Observer(label_source, grid, classes.num_classes)
    keypoints = TrackKeypoints(track.map_points) if track.map_points is not None else None
    observations = (observer.observe(frames[i], track.T_wc[i], i, keypoints and keypoints.in_frame(
        i, (frames[i].height, frames[i].width), grid)) for i in chosen.inference)
    build = build_maps(tqdm(observations, total=len(chosen.inference), desc=f"building maps ({scene})",
                            unit="frame", disable=not progress), maps, stats=BuildStats())
    maps_root = output_dir / "maps" if maps_root is None else maps_root
    maps_folder = maps_root if folder is None else maps_root / folder
    files = export_maps(maps, maps_folder) if cfg_task.export else {}
    eval_inf = evenly(chosen.inference, cfg_task.inference_eval_frames)
    eval_held = evenly(chosen.heldout, cfg_task.heldout_frames)
    views = lambda idx: [View.of(frames[i], track.T_wc[i]) for i in idx]  # noqa: E731
    bar = lambda items, what: tqdm(items, desc=f"evaluating ({what})", unit="frame", leave=False,  # noqa: E731
                                   disable=not progress)
    cloud = gt_cloud(frames, track.ground_truth, int(cfg_task.gt_every), float(cfg_task.gt_voxel),
                     float(cfg_map.min_depth), float(cfg_map.max_depth))
    scores = score_maps(maps, views(eval_inf), views(eval_held), cloud,
                        MatchSettings(float(cfg_task.match_radius), float(cfg_task.point_voxel)), bar)
    report = {"frames": len(frames), "keyframes": len(chosen.keyframes), "inference_frames": len(chosen.inference),
              "heldout_frames": len(chosen.heldout), "evaluated": {"inference": len(eval_inf), "heldout": len(eval_held)},
              "skipped": dict(chosen.skipped), "pixels": dict(observer.pixels),
              "gt_cloud_points": 0 if cloud is None else int(cloud[0].shape[0]), "track": dict(track.info),
              "labels_ms_per_frame": 1000 * observer.label_seconds / max(1, observer.frames),
              "methods": {k: method_block(m, scores[k], build, k, files.get(k)) for k, m in maps.items()},
              "per_pixel": accuracy_of(observer.confusion),
              "scores_2d": {k: {"inference": v.inference.state(), "heldout": v.heldout.state()}
                            for k, v in scores.items()}}
    if cfg_task.figures:
        from semmap.evaluation.map_figures import scene_figures

        report["figures"] = scene_figures(maps, frames, track, eval_held or eval_inf, output_dir, folder, classes)
    return report, scores, chosen


def run(cfg: DictConfig, output_dir: Path) -> dict:
    if cfg.task.get("threads"):  # the settings were checked at the entry point (semmap.tasks.settings)
        torch.set_num_threads(int(cfg.task.threads))
    return build_and_evaluate(cfg, dataset_for(cfg.data, cfg.task.get("scenes"), "task.scenes"), Path(output_dir))


def build_and_evaluate(cfg: DictConfig, dataset, output_dir: Path) -> dict:
    """The body of task=maps on a ready dataset (anything with scenes, select_scenes, has_labels, frames), for
    settings already checked (semmap.tasks.setting_checks.check_settings)."""
    configs = map_configs(cfg.map)
    if not dataset.has_labels:
        raise ConfigError(f"data={cfg.data.name} has no ground-truth labels: task=maps evaluates against them")
    classes = configured_class_set(cfg)
    check_data_classes(dataset, classes, str(cfg.data.name), "maps")
    label_source = instantiate(cfg.labels.source)
    if hasattr(label_source, "check"):
        label_source.check()
    scenes = choose_scenes(cfg.task, dataset, label_source)
    pose_source = instantiate(cfg.poses.source)
    per_scene = {}
    with maps_output(output_dir, bool(cfg.task.export)) as staging:  # DIR/maps: this run's whole set or nothing
        for scene in scenes:
            frames = dataset.select_scenes([scene])
            track = pose_source.run(frames, progress=bool(cfg.task.progress))
            report, scores, chosen = map_scene(cfg, configs, frames, track, label_source, output_dir,
                                               None if len(scenes) == 1 else scene, classes, maps_root=staging)
            per_scene[scene] = report
            log.info("scene %s done", scene)
        methods, counts = combine_scenes(per_scene, list(configs))
        report = {"task": "maps", "data": cfg.data.name, "classes": classes.name, "poses": cfg.poses.name,
                  "labels": cfg.labels.name,
                  "labels_config": OmegaConf.to_container(cfg.labels, resolve=True),
                  "parameters": {"w": getattr(label_source, "width", None), "r": float(cfg.map.rescale),
                                 "c": float(cfg.map.crop), "s": int(cfg.map.skip),
                                 "I": getattr(label_source, "iterations", None)},
                  "resolutions": [float(r) for r in cfg.map.resolutions],
                  "ray_casting": "exact" if not cfg.map.get("coherence") else "coherent",
                  "scenes": list(per_scene), "frames": counts, "methods": methods, "per_scene": per_scene,
                  "map_files": map_files(staging)}  # DIR/maps holds exactly these (task.export false: none)
        if cfg.task.figures:
            from semmap.evaluation.map_figures import resolution_plot

            plot = resolution_plot(report, output_dir / "accuracy_vs_resolution.png")
            report["figures"] = {"accuracy_vs_resolution": plot}
            report["figures"].update(per_scene[scenes[0]].get("figures", {}))
    write_json_atomic(output_dir / "report.json", report)
    write_report(report, output_dir)
    for key, b in methods.items():
        print(f"{key:>14s}: acc {fmt(b['overall_acc'])}  mIoU {fmt(b['miou'])}  coverage {fmt(b['coverage'])}  "
              f"held-out acc {fmt(b['heldout']['overall_acc'])}  3D acc {fmt(b['acc_3d'])}  "
              f"{b.get('voxels', b.get('points', b['elements']))} elements, {b['ms_per_frame']:.0f} ms/frame")
    print(f"report: {output_dir / 'report.json'}, {output_dir / 'report.html'}")
    return report


def fmt(value) -> str:
    return "  -  " if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:5.1f}"
