"""task=maps: build single-view, multi-view and Bayesian / max-fusion voxel maps side by side and evaluate them.

Per scene: poses from the pose source; keyframes (the tracker's, or every map.keyframe_every-th posed frame);
inference frames = every map.skip-th keyframe, labelled by the label source on the prediction grid (crop c,
rescale r); every map is built from the same inference frames; then each map is rendered (z-buffered) into
inference frames and into held-out frames and scored against ground truth, and matched in 3D against a cloud
built from ground-truth labels and poses.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import ConfigError, SemmapError
from semmap.evaluation.maps import Score2D, multiview_statistics, score_3d, voxel_majority
from semmap.evaluation.segmentation import confusion_matrix, metrics_from_confusion
from semmap.geometry.voxels import OutsideTreeError, scan_keys
from semmap.mapping.export import save_npz, write_bt, write_ply
from semmap.mapping.frames import LabelledFrame, depth_validity, grid_to_frame_pixels, prediction_grid, \
    unproject_pixels
from semmap.mapping.multi_view import MultiViewMap
from semmap.mapping.octree import prune
from semmap.mapping.probabilities import ProbabilityError, check_probabilities, predicted_labels
from semmap.mapping.render import render_labels
from semmap.mapping.single_view import SingleViewMap
from semmap.mapping.voxel_map import VoxelMap
from semmap.tasks.map_report import write_report
from semmap.utils.io import write_json_atomic

log = logging.getLogger(__name__)
VOXEL_METHODS = ("bayes", "max")
POINT_METHODS = ("single_view", "multi_view")


def res_key(resolution: float) -> str:
    return f"{resolution:g}"


def method_keys(methods, resolutions) -> list[str]:
    """The report's method names: single_view, multi_view, bayes_<res>, max_<res> in the order asked."""
    known = POINT_METHODS + VOXEL_METHODS
    keys = []
    for m in methods:
        if m not in known:
            raise ConfigError(f"map.methods: unknown method {m!r}; known: {', '.join(known)}")
        if m in VOXEL_METHODS:
            if not resolutions:
                raise ConfigError(f"map.methods has {m} but map.resolutions is empty")
            keys += [f"{m}_{res_key(r)}" for r in resolutions]
        else:
            keys.append(m)
    return list(dict.fromkeys(keys))


def rotation_angle_deg(R: torch.Tensor) -> float:
    cos = (float(R.diagonal().sum()) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def drop_teleports(poses: list, max_jump_m: float, max_jump_deg: float) -> tuple[list[int], list[int]]:
    """Indices of frames whose pose is continuous with the trajectory, and of those that jump.

    A jump: more than max_jump_m of translation or max_jump_deg of rotation per frame of index gap. The
    trajectory is anchored on its longest run of mutually continuous poses and grown from there in both
    directions, each pose compared with the last one accepted; so a bad first pose is the one dropped.
    """

    def jumps(i: int, j: int) -> bool:
        gap = abs(j - i)
        moved = float((poses[j][:3, 3] - poses[i][:3, 3]).norm())
        turned = rotation_angle_deg(poses[i][:3, :3].T @ poses[j][:3, :3])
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
    inference: list[int]
    heldout: list[int]
    keyframes: list[int]
    skipped: Counter = field(default_factory=Counter)


def select_frames(track, cfg_map: DictConfig) -> SceneFrames:
    """Keyframes, inference frames (every s-th keyframe) and the held-out frames of one scene's track."""
    skipped = Counter()
    skipped["no_pose"] = sum(T is None for T in track.T_wc)
    kept, jumped = drop_teleports(track.T_wc, float(cfg_map.max_jump_m), float(cfg_map.max_jump_deg))
    skipped["teleport"] = len(jumped)
    usable = set(kept)
    if track.keyframes:
        keyframes = [k for k in track.keyframes if k in usable]
    else:
        every = int(cfg_map.keyframe_every)
        if every < 1:
            raise ConfigError(f"map.keyframe_every must be >= 1, got {every}")
        keyframes = kept[::every]
    skip = int(cfg_map.skip)
    if skip < 1:
        raise ConfigError(f"map.skip must be >= 1, got {skip}")
    inference = keyframes[::skip]
    chosen = set(inference)
    heldout = [i for i in kept if i not in chosen]
    return SceneFrames(inference, heldout, keyframes, +skipped)


def check_prediction(probs: torch.Tensor, labelled: torch.Tensor, grid, where: str) -> None:
    """Refuse predictions of the wrong size or that are not probability distributions."""
    if probs.dim() != 3 or probs.shape[0] != NUM_CLASSES or tuple(probs.shape[1:]) != (grid.height, grid.width):
        raise SemmapError(f"{where}: the label source gave probabilities of shape {tuple(probs.shape)}, expected "
                          f"({NUM_CLASSES}, {grid.height}, {grid.width}) (the frame's prediction grid)")
    if tuple(labelled.shape) != (grid.height, grid.width):
        raise SemmapError(f"{where}: labelled mask {tuple(labelled.shape)} does not match the prediction grid")
    try:
        check_probabilities(probs[:, labelled], dim=0)
    except ProbabilityError as error:
        raise SemmapError(f"{where}: {error}") from None


class SceneBuilder:
    """Builds every requested map of one scene from its inference frames, timing each map's own work."""

    def __init__(self, cfg: DictConfig, keys: list[str], track, scene_frames):
        self.cfg, self.keys, self.track, self.frames = cfg, keys, track, scene_frames
        builders = cfg.map.builders
        self.maps: dict[str, object] = {}
        for key in keys:
            if key in POINT_METHODS:
                self.maps[key] = instantiate(builders[key])
            else:
                method, res = key.split("_", 1)
                self.maps[key] = instantiate(builders[method])(resolution=float(res), device=cfg.get("device", "cpu"))
        self.coherence = instantiate(cfg.map.coherence) if cfg.map.get("coherence") else None
        self.seconds = Counter()
        self.frames_built = 0
        self.pixels = Counter()
        self.per_pixel = torch.zeros(NUM_CLASSES, NUM_CLASSES, dtype=torch.int64)
        self.label_seconds = 0.0
        self.resolutions = sorted({float(k.split("_", 1)[1]) for k in keys if k.split("_", 1)[0] in VOXEL_METHODS})
        mv = self.maps.get("multi_view")
        if mv is not None:
            points = track.map_points
            if points is None:
                raise ConfigError("map.methods has multi_view, which needs the map points of poses=orb")
            colours = torch.as_tensor(points.colors, dtype=torch.float32) / 255.0 if points.colors is not None else None
            mv.set_points(torch.as_tensor(points.positions_w, dtype=torch.float32), colours)
            self.obs_frame = torch.as_tensor(points.obs_frame, dtype=torch.int64)

    def add(self, index: int, frame, label_source) -> None:
        cfg = self.cfg
        T_wc = self.track.T_wc[index]
        grid = prediction_grid(frame.with_(T_wc=T_wc), float(cfg.map.crop), float(cfg.map.rescale))
        where = f"{frame.scene}/{frame.frame_id}"
        start = time.perf_counter()
        probs, labelled = label_source(grid)
        self.label_seconds += time.perf_counter() - start
        probs, labelled = probs.to(torch.float32), labelled.to(torch.bool)
        check_prediction(probs, labelled, grid, where)
        if grid.label is not None:
            truth = grid.label
            self.per_pixel += confusion_matrix(predicted_labels(probs, dim=0)[labelled], truth[labelled])
        start = time.perf_counter()
        valid, counts = depth_validity(grid.depth[0], float(cfg.map.min_depth), float(cfg.map.max_depth))
        self.pixels.update(counts)
        self.pixels["used"] += int(valid.sum())
        points, pix = unproject_pixels(grid.depth[0], grid.K, T_wc, valid)
        P = probs.reshape(NUM_CLASSES, -1).index_select(1, pix).T.contiguous()
        rgb = grid.rgb.reshape(3, -1).index_select(1, pix).T
        lab = labelled.reshape(-1).index_select(0, pix)
        shared = time.perf_counter() - start
        sv = self.maps.get("single_view")
        if sv is not None:
            start = time.perf_counter()
            sv.add(points[lab], P[lab], rgb[lab])
            self.seconds["single_view"] += shared + time.perf_counter() - start
        origin = T_wc[:3, 3].to(torch.float32)
        for res in self.resolutions:
            start = time.perf_counter()
            ray_start = None
            if self.coherence is not None:
                starts = self.coherence.starts(grid.depth[0], valid, res, float(grid.K[0, 0]))
                ray_start = starts.reshape(-1).index_select(0, pix)
            try:
                keys = scan_keys(origin, points, res, float(cfg.map.max_range), ray_start)
            except OutsideTreeError as error:
                raise SemmapError(f"frame {where}: {error}") from None
            scan = time.perf_counter() - start
            for method in VOXEL_METHODS:
                key = f"{method}_{res_key(res)}"
                if key in self.maps:
                    start = time.perf_counter()
                    self.maps[key].apply(keys, P, rgb, lab)
                    self.seconds[key] += shared + scan + time.perf_counter() - start
        mv = self.maps.get("multi_view")
        if mv is not None:
            start = time.perf_counter()
            self.add_observations(mv, index, frame, grid, probs, labelled)
            self.seconds["multi_view"] += time.perf_counter() - start
        self.frames_built += 1

    def add_observations(self, mv: MultiViewMap, index: int, frame, grid, probs, labelled) -> None:
        """The keypoints of this (key)frame that observe map points take the predictions at their pixels."""
        points = self.track.map_points
        obs = (self.obs_frame == index).nonzero().squeeze(1)
        if not obs.numel():
            return
        uv = torch.as_tensor(points.obs_uv, dtype=torch.float32)[obs]
        uv = grid_to_frame_pixels(uv, (frame.height, frame.width), float(self.cfg.map.crop),
                                  float(self.cfg.map.rescale))
        px, py = torch.round(uv[:, 0]).long(), torch.round(uv[:, 1]).long()
        inside = (px >= 0) & (px < grid.width) & (py >= 0) & (py < grid.height)
        px, py, obs = px[inside], py[inside], obs[inside]
        has = labelled[py, px]
        px, py, obs = px[has], py[has], obs[has]
        if not obs.numel():
            return
        gt = grid.label[py, px] if grid.label is not None else None
        mv.add(torch.as_tensor(points.obs_point, dtype=torch.int64)[obs], probs[:, py, px].T, gt)


def gt_cloud(frames, track, every: int, voxel: float, min_depth: float, max_depth: float):
    """The ground-truth labelled cloud of a scene from GT labels and GT poses, one point per voxel."""
    pts, labs = [], []
    for i in range(0, len(frames), max(1, every)):
        T = track.ground_truth[i] if track.ground_truth else None
        frame = frames[i]
        if T is None or frame.label is None:
            continue
        valid, _ = depth_validity(frame.depth[0], min_depth, max_depth)
        valid &= frame.label != UNLABELLED
        p, pix = unproject_pixels(frame.depth[0], frame.K, T, valid)
        pts.append(p)
        labs.append(frame.label.reshape(-1).index_select(0, pix))
    if not pts:
        return None
    return voxel_majority(torch.cat(pts), torch.cat(labs), voxel)


def map_elements(m) -> dict:
    return m.elements()


def map_size(key: str, m) -> dict:
    out = {"bytes": int(m.nbytes())}
    if isinstance(m, VoxelMap):
        occupied = m.occupied_mask()
        out["voxels"] = int(occupied.sum())
        out["labelled_voxels"] = int(m.semantic_occupied()[0].numel())
        out["known_voxels"] = len(m)
        tree = prune(m.keys(), m.logodds)
        out["octree"] = {"leaves": tree.leaves, "nodes": tree.nodes, "bytes": tree.nbytes()}
        out["bytes_per_occupied_voxel"] = out["bytes"] / max(1, out["voxels"])
    else:
        out["points"] = len(m)
    return out


def export_maps(maps: dict, folder: Path) -> dict[str, dict]:
    """Write each map (PLY, and .bt / .npz for voxel maps) and return the files and their sizes."""
    files: dict[str, dict] = {}
    for key, m in maps.items():
        e = m.elements()
        paths = [write_ply(folder / f"{key}.ply", e["centres"], e["label"], e["colour"], e["confidence"])]
        if isinstance(m, VoxelMap):
            paths.append(save_npz(folder / f"{key}.npz", m))
            if key.startswith("bayes_"):
                paths.append(write_bt(folder / f"{key}.bt", m))
        main = paths[1] if isinstance(m, VoxelMap) else paths[0]
        files[key] = {"files": [p.name for p in paths], "bytes_disk": main.stat().st_size,
                      "bytes_disk_all": sum(p.stat().st_size for p in paths)}
    return files


def evaluate_2d(maps: dict, frames, track, indices: list[int], progress: bool, what: str) -> dict[str, Score2D]:
    scores = {k: Score2D() for k in maps}
    elements = {k: m.elements() for k, m in maps.items()}
    for i in tqdm(indices, desc=f"evaluating ({what})", unit="frame", disable=not progress, leave=False):
        frame = frames[i]
        if frame.label is None:
            continue
        T = track.T_wc[i]
        for key, m in maps.items():
            e = elements[key]
            pred = render_labels(e["centres"], e["label"], frame.K, T, frame.height, frame.width, m.half_size)
            scores[key].add(pred, frame.label)
    return scores


def evaluate_3d(maps: dict, cloud, cfg_task: DictConfig) -> dict[str, dict]:
    out = {}
    for key, m in maps.items():
        e = m.elements()
        centres, labels = e["centres"], e["label"]
        if isinstance(m, VoxelMap):
            radius = max(float(cfg_task.match_radius), m.resolution)
        else:
            radius = float(cfg_task.match_radius)
            if centres.shape[0] and key == "single_view":
                centres, labels = voxel_majority(centres, labels, float(cfg_task.point_voxel))
        if cloud is None:
            out[key] = {"acc_3d": math.nan, "miou_3d": math.nan, "completeness_3d": math.nan}
        else:
            out[key] = score_3d(centres, labels, cloud[0], cloud[1], radius)
    return out


def choose_scenes(cfg_task: DictConfig, dataset, label_source) -> list[str]:
    """task.scenes, or the checkpoint's train/val/test scenes (task.split, labels=segmenter), or every scene."""
    split = cfg_task.get("split")
    if cfg_task.get("scenes"):
        scenes = list(cfg_task.scenes)
    elif split is not None:
        if split not in ("train", "val", "test"):
            raise ConfigError(f"task.split must be train, val, test or null, got {split!r}")
        splits = (getattr(label_source, "meta", None) or {}).get("splits") or {}
        if split not in splits:
            raise ConfigError(f"task.split={split} needs labels=segmenter with a checkpoint that records its "
                              "splits; or name the scenes with task.scenes=[...]")
        scenes = list(splits[split])
    else:
        scenes = list(dataset.scenes)
    missing = [s for s in scenes if s not in dataset.scenes]
    if missing:
        raise ConfigError(f"scene(s) {missing} are not in data={dataset.__class__.__name__} (scenes: {dataset.scenes})")
    return scenes


def scene_view(dataset, scene: str):
    return dataset.select_scenes([scene])


NUMBERS = {"map": ("rescale", "crop", "skip", "keyframe_every", "min_depth", "max_depth", "max_range", "max_jump_m",
                   "max_jump_deg"),
           "task": ("inference_eval_frames", "heldout_frames", "gt_voxel", "gt_every", "match_radius", "point_voxel")}
MAY_BE_NULL = {"task.inference_eval_frames", "task.heldout_frames", "task.threads"}


def check_numbers(cfg: DictConfig) -> None:
    """Refuse non-numeric values of the task's numeric keys up front, naming the key."""
    def check(name: str, value) -> None:
        if value is None and name in MAY_BE_NULL:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{name} must be a number, got {value!r}") from None

    for group, keys in NUMBERS.items():
        for key in keys:
            if key in cfg[group]:
                check(f"{group}.{key}", cfg[group][key])
    resolutions = cfg.map.resolutions
    if not OmegaConf.is_list(resolutions) or not len(resolutions):
        raise ConfigError(f"map.resolutions must be a list of sizes in metres, got {resolutions!r}")
    for r in resolutions:
        check("map.resolutions", r)


def run(cfg: DictConfig, output_dir: Path) -> dict:
    check_numbers(cfg)
    if cfg.task.get("threads"):
        torch.set_num_threads(int(cfg.task.threads))
    method_keys(list(cfg.map.methods), [float(r) for r in cfg.map.resolutions])  # bad names fail before loading
    return build_and_evaluate(cfg, instantiate(cfg.data.dataset), Path(output_dir))


def build_and_evaluate(cfg: DictConfig, dataset, output_dir: Path) -> dict:
    """The body of task=maps on a ready dataset (anything with scenes, select_scenes, has_labels, frames)."""
    check_numbers(cfg)
    cfg_map, cfg_task = cfg.map, cfg.task
    resolutions = [float(r) for r in cfg_map.resolutions]
    for r in resolutions:
        if not r > 0:
            raise ConfigError(f"map.resolutions must be positive, got {r}")
    keys = method_keys(list(cfg_map.methods), resolutions)
    if not dataset.has_labels:
        raise ConfigError(f"data={cfg.data.name} has no ground-truth labels: task=maps evaluates against them")
    label_source = instantiate(cfg.labels.source)
    if hasattr(label_source, "check"):
        label_source.check()
    scenes = choose_scenes(cfg_task, dataset, label_source)
    pose_source = instantiate(cfg.poses.source)
    if "multi_view" in keys and cfg.poses.name != "orb":
        log.warning("multi_view needs the map points of poses=orb; it is left out with poses=%s", cfg.poses.name)
        keys = [k for k in keys if k != "multi_view"]
    progress = bool(cfg_task.progress)
    single_scene = len(scenes) == 1
    per_scene, totals = {}, {}
    all_frames = Counter()
    for scene in scenes:
        frames = scene_view(dataset, scene)
        track = pose_source.run(frames, progress=progress)
        chosen = select_frames(track, cfg_map)
        if not chosen.inference:
            raise SemmapError(f"scene {scene}: no inference frames (no frame has a usable pose)")
        builder = SceneBuilder(cfg, keys, track, chosen)
        for i in tqdm(chosen.inference, desc=f"building maps ({scene})", unit="frame", disable=not progress):
            builder.add(i, frames[i], label_source)
        folder = output_dir / "maps" if single_scene else output_dir / "maps" / scene
        files = export_maps(builder.maps, folder) if cfg_task.export else {}
        eval_inf = evenly(chosen.inference, cfg_task.inference_eval_frames)
        eval_held = evenly(chosen.heldout, cfg_task.heldout_frames)
        s_inf = evaluate_2d(builder.maps, frames, track, eval_inf, progress, "inference frames")
        s_held = evaluate_2d(builder.maps, frames, track, eval_held, progress, "held-out frames")
        cloud = gt_cloud(frames, track, int(cfg_task.gt_every), float(cfg_task.gt_voxel),
                         float(cfg_map.min_depth), float(cfg_map.max_depth))
        s3d = evaluate_3d(builder.maps, cloud, cfg_task)
        scene_report = {"frames": len(frames), "keyframes": len(chosen.keyframes),
                        "inference_frames": len(chosen.inference), "heldout_frames": len(chosen.heldout),
                        "evaluated": {"inference": len(eval_inf), "heldout": len(eval_held)},
                        "skipped": dict(chosen.skipped), "pixels": dict(builder.pixels),
                        "gt_cloud_points": 0 if cloud is None else int(cloud[0].shape[0]),
                        "track": dict(track.info), "labels_ms_per_frame": 1000 * builder.label_seconds /
                        max(1, builder.frames_built), "methods": {}}
        for key, m in builder.maps.items():
            block = {**s_inf[key].metrics(), "heldout": s_held[key].metrics(), **s3d[key], **map_size(key, m),
                     "ms_per_frame": 1000 * builder.seconds[key] / max(1, builder.frames_built)}
            block.update(files.get(key, {}))
            if key == "multi_view":
                obs = m.observations()
                stats = multiview_statistics(obs["point"], obs["probs"], obs["gt"], m.aggregate(), m.floor)
                block["per_pixel"] = accuracy_from(builder.per_pixel)
                block.update(stats)
            scene_report["methods"][key] = block
            totals.setdefault(key, {"inf": Score2D(), "held": Score2D(), "3d": [], "size": [], "ms": []})
            totals[key]["inf"] = totals[key]["inf"].merge(s_inf[key])
            totals[key]["held"] = totals[key]["held"].merge(s_held[key])
            totals[key]["3d"].append(s3d[key])
            totals[key]["size"].append(block)
        scene_report["per_pixel"] = accuracy_from(builder.per_pixel)
        per_scene[scene] = scene_report
        all_frames.update({"frames": len(frames), "inference": len(chosen.inference),
                           "heldout": len(chosen.heldout)})
        all_frames.update({f"skipped_{k}": v for k, v in chosen.skipped.items()})
        figures_scene = scene
        if cfg_task.figures:
            from semmap.evaluation.map_figures import scene_figures

            per_scene[scene]["figures"] = scene_figures(builder.maps, frames, track, eval_held or eval_inf,
                                                        output_dir, scene if not single_scene else None,
                                                        render_labels)
        log.info("scene %s done", figures_scene)
    report = assemble_report(cfg, keys, per_scene, totals, dict(all_frames), label_source)
    if cfg_task.figures:
        from semmap.evaluation.map_figures import resolution_plot

        report["figures"] = {"accuracy_vs_resolution": resolution_plot(report, output_dir / "accuracy_vs_resolution.png")}
        report["figures"].update(per_scene[scenes[0]].get("figures", {}))
    write_json_atomic(output_dir / "report.json", report)
    write_report(report, output_dir)
    for key, block in report["methods"].items():
        print(f"{key:>14s}: acc {fmt(block['overall_acc'])}  mIoU {fmt(block['miou'])}  coverage "
              f"{fmt(block['coverage'])}  held-out acc {fmt(block['heldout']['overall_acc'])}  3D acc "
              f"{fmt(block['acc_3d'])}  {block.get('voxels', block.get('points'))} elements, "
              f"{block['ms_per_frame']:.0f} ms/frame")
    print(f"report: {output_dir / 'report.json'}, {output_dir / 'report.html'}")
    return report


def fmt(value) -> str:
    return "  -  " if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:5.1f}"


def accuracy_from(cm: torch.Tensor) -> dict:
    m = metrics_from_confusion(cm)
    return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"]}


def assemble_report(cfg, keys, per_scene, totals, frames, label_source) -> dict:
    """report.json: every method over all scenes (2D scores summed over frames, 3D and sizes averaged)."""
    methods = {}
    for key in keys:
        if key not in totals:
            continue
        t = totals[key]
        blocks = t["size"]
        block = {**t["inf"].metrics(), "heldout": t["held"].metrics()}
        for name in ("acc_3d", "miou_3d", "completeness_3d"):
            block[name] = mean_of([b[name] for b in t["3d"]])
        count_key = "voxels" if "voxels" in blocks[0] else "points"
        block[count_key] = sum(b[count_key] for b in blocks)
        block["bytes"] = sum(b["bytes"] for b in blocks)
        if "bytes_disk" in blocks[0]:
            block["bytes_disk"] = sum(b["bytes_disk"] for b in blocks)
        block["ms_per_frame"] = mean_of([b["ms_per_frame"] for b in blocks])
        if count_key == "voxels":
            block["known_voxels"] = sum(b["known_voxels"] for b in blocks)
            block["labelled_voxels"] = sum(b["labelled_voxels"] for b in blocks)
            block["octree"] = {k: sum(b["octree"][k] for b in blocks) for k in ("leaves", "nodes", "bytes")}
            block["bytes_per_occupied_voxel"] = block["bytes"] / max(1, block["voxels"])
        if key == "multi_view":
            for name in ("per_pixel", "per_feature", "multi_view", "multi_view_mean", "multi_view_vote"):
                block[name] = {m: mean_of([b[name][m] for b in blocks]) for m in ("overall_acc", "mean_class_acc")}
            for name in ("obs_per_point", "agreement_when_wrong", "kl_when_wrong"):
                block[name] = mean_of([b[name] for b in blocks])
            for name in ("map_points", "wrong_points", "wrong_pairs"):
                block[name] = sum(b[name] for b in blocks)
        methods[key] = block
    params = {"w": getattr(label_source, "width", None), "r": float(cfg.map.rescale), "c": float(cfg.map.crop),
              "s": int(cfg.map.skip), "I": int(cfg.crf.iterations) if cfg.labels.name == "segmenter" else None}
    return {"task": "maps", "data": cfg.data.name, "poses": cfg.poses.name, "labels": cfg.labels.name,
            "labels_config": OmegaConf.to_container(cfg.labels, resolve=True), "parameters": params,
            "resolutions": [float(r) for r in cfg.map.resolutions],
            "ray_casting": "exact" if not cfg.map.get("coherence") else "coherent",
            "scenes": list(per_scene), "frames": frames, "methods": methods, "per_scene": per_scene}


def mean_of(values) -> float:
    finite = [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(finite) / len(finite) if finite else math.nan


__all__ = ["run", "method_keys", "select_frames", "drop_teleports", "LabelledFrame"]
