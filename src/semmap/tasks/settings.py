"""The one validation of a run's settings, before any work or output: a rule for every key of every shipped config.

`check_settings(cfg)` is what train.py and evaluate.py run (through runner.CheckSettings, before Hydra writes
anything): keys that are still ??? first, then every leaf key against its rule in RULES (type, sign, range,
choices, list length, null or not), literal values before interpolated ones (so a bad `data.max_depth` is named,
not the keys that copy it), then the few rules that join several keys (CHECKS). A value that breaks a rule is one
ConfigError line naming the key, the value and what is allowed:

    trainer.max_steps=-5: must be an integer >= 1 or -1 (-1 = no limit: train by trainer.max_epochs)

Keys a user adds with +key=value have no rule and pass unchecked; tests/tasks/test_bad_settings.py asserts that
every key of every shipped config has one. Checks that need data (a file's contents, a checkpoint's splits) stay
where the data is read.
"""

from __future__ import annotations

from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf

from semmap.tasks.setting_rules import (AnyValue, Bool, Device, Dict, Rule, Section, choice, integer, list_of, number,
                                        one_of, pair, path, text)


# --- the table: one rule per dotted key (a * matches one level) -------------------------------------------------

count = integer(1)
maybe_count = integer(1, null=True)
positive = number(above=0)
nonnegative = number(0)
fraction = number(0, 1)
open_fraction = number(above=0, hi=1)
probability = number(0, 1)
name = text()
iterations = integer(0, 5, note="mean-field iterations of the dense CRF")
image_size = list_of(integer(8), length=2, kind="[H, W]", null=True)
scene_names = list_of(text(), null=True)
split = choice("train", "val", "test", null=True)
threads = integer(1, null=True, note="torch threads; null = torch's default")
trajectory_format = choice("tum", "rows4x4", "kitti", "redwood", null=True, note="null = detected from the file")
alignment = choice("none", "se3", "sim3")
accuracy_frames = integer(1, null=True, note="frames per scene; null = all of them")
max_range = one_of(choice(-1.0), positive, note="metres; -1 = no limit")
device = Device()
crf_device = Device(names=("cpu", "auto"))
classes = integer(2, note="class ids of the class set, unlabelled (0) included")

# the keys instantiate reads, wherever they are
SPECIAL = {"_target_": text(kind="a class or function path, e.g. pkg.module.Name"), "_partial_": Bool(),
           "_convert_": choice("none", "partial", "object", "all"), "_recursive_": Bool()}

CRF = {"iterations": iterations, "gaussian_sxy": positive, "gaussian_compat": nonnegative,
       "bilateral_sxy": positive, "bilateral_srgb": positive, "bilateral_compat": nonnegative, "device": crf_device,
       "threads": threads,
       "downsample": integer(1, 4, note="iterations before the last on every n-th pixel; 1 = all on every pixel")}

DATA = {"name": text(), "root": path(null=True), "scenes": scene_names, "every_n": count, "image_size": image_size,
        "intrinsics": list_of(number(), length=4, said="[fx, fy, cx, cy] (4 numbers)", null=True),
        "max_depth": positive, "camera": text(null=True), "camera_file": path(null=True), "num_scenes": count,
        "frames_per_scene": count, "seed": integer(), "step": positive, "split_group": count,
        "split_file": path(null=True), "label_map": path(null=True), "label_offset": integer(),
        "max_dt": positive, "max_dt_groundtruth": positive, "trajectory": path()}

POSES = {"name": text(), "path": path(null=True), "format": trajectory_format, "align": alignment,
         "anchor": choice("gt", "identity"), "fps": positive, "max_dt": positive,
         "n_features": integer(50, note="ORB keypoints per frame")}

ORB = {"min_depth": nonnegative, "max_depth": positive, "depth_sigma": list_of(nonnegative, length=2),
       "cull_min_found_ratio": fraction, "cull_min_observations": count, "keyframe_max_gap": count,
       "keyframe_ratio": fraction, "keyframe_rotation_deg": positive, "keyframe_translation": positive,
       "local_keyframes": count, "max_hamming": integer(0, 256), "max_lost": integer(0), "min_init_points": count,
       "min_inliers": count, "ransac_iterations": count, "ransac_threshold": positive, "ratio": open_fraction,
       "refine_radius": positive, "relocalise_min_inliers": count, "search_radius": positive,
       "extractor.fast_threshold": integer(1, 255), "extractor.min_fast_threshold": integer(1, 255),
       "extractor.min_fraction": fraction, "extractor.n_features": integer(50, note="ORB keypoints per frame"),
       "extractor.n_levels": count, "extractor.scale_factor": number(above=1)}

OCCUPANCY = {"prob_hit": number(above=0.5, below=1), "prob_miss": number(above=0, below=0.5),
             "clamp_min": number(above=0, below=1), "clamp_max": number(above=0, below=1),
             "occupancy_threshold": number(above=0, below=1)}

MAPPER = {
    "fusion": choice("concat", "cross", "cross_self"), "grid": choice("planes", "planes_product", "dense"), "field": Section(),
    "field.geo_resolutions": list_of(positive, min_len=1, note="metres per cell, one per scale"),
    "field.app_resolutions": list_of(positive, min_len=1, note="metres per cell, one per scale"),
    "field.channels": count, "field.hidden": count, "field.truncation": positive, "field.sdf_unit": positive,
    "field.alpha_geo": positive, "field.alpha_sem": positive, "field.grid": choice("planes", "planes_product", "dense"),
    "field.geo_grid": one_of(choice("planes", "planes_product", "dense"),
                             list_of(choice("planes", "planes_product", "dense"), min_len=1,
                                     note="one kind per geometry scale"), null=True),
    "field.fusion": choice("concat", "cross", "cross_self"),
    "sampling.stratified": count, "sampling.surface": integer(0), "sampling.band": positive,
    "sampling.coarse": integer(2), "sampling.near": positive, "sampling.render_stratified": integer(0),
    "weights.rgb": nonnegative, "weights.sem": nonnegative, "weights.depth": nonnegative, "weights.feat": nonnegative,
    "loss.ssim_rgb": fraction, "loss.ssim_sem": fraction, "loss.ce_sem": nonnegative, "loss.sdf": nonnegative,
    "loss.sem_moves_surface": Bool(), "loss.sem_trains_shared": Bool(),
    "patches": count, "patch_size": integer(3, note="pixels per patch side (SSIM needs at least 3)"),
    "grid_lr": positive, "network_lr": positive, "image_size": list_of(integer(8), length=2, kind="[H, W]"),
    "heldout_every": integer(2, note="every n-th posed frame is held out"),
    "bounds": list_of(list_of(number(), length=3), length=2, kind="[[x0, y0, z0], [x1, y1, z1]]", null=True),
    "bounds_margin": nonnegative, "eval_scale": open_fraction, "min_opacity": fraction, "log_images": integer(0),
    "mesh_resolution": positive, "online_margin": nonnegative, "compile": Bool(),
    "tracking.guess": choice("constant_velocity", "orb"), "tracking.agree_translation": nonnegative,
    "tracking.agree_rotation_deg": nonnegative,
    "tracking.iterations": integer(0), "tracking.mode": choice("surface", "render"),
    "tracking.optimizer": choice("adam", "gauss_newton"), "tracking.gradient_step": positive,
    "tracking.prior_translation": number(0, null=True, note="null: 1 cm with guess=orb, else none"),
    "tracking.prior_rotation_deg": number(0, null=True, note="null: 0.5 degrees with guess=orb, else none"),
    "tracking.frame_rgb": number(0, null=True, note="null: 30 with optimizer=gauss_newton, else none"),
    "tracking.pixels": count, "tracking.patches": count,
    "tracking.patch_size": integer(3, note="pixels per patch side (SSIM needs at least 3)"),
    "tracking.lr_translation": positive, "tracking.lr_rotation": positive, "tracking.stratified": integer(0),
    "tracking.surface": integer(0), "tracking.max_loss_ratio": positive,
    "tracking.max_loss_growth": number(above=1, null=True, note="null: off"), "tracking.rgb_scale": nonnegative,
    "tracking.sem_scale": nonnegative, "tracking.depth_scale": nonnegative, "tracking.max_translation": positive,
    "tracking.max_rotation_deg": number(above=0, hi=180),
    "tracking.velocity_window": count, "tracking.min_inside": fraction,
    "mapping.first_iterations": count, "mapping.iterations": integer(0), "mapping.every": count,
    "mapping.window": count, "mapping.keyframe_every": count, "mapping.selection": choice("recent", "random"),
    "mapping.patches": count, "mapping.stratified": count, "mapping.surface": integer(0), "mapping.patch_size": integer(3, note="pixels per patch side (SSIM needs at least 3)"),
    "mapping.joint_poses": Bool(), "mapping.pose_lr": positive,
}

RULES: dict[str, Rule] = {
    # top level
    "seed": integer(null=True), "device": device, "output_dir": path(), "num_classes": classes,
    "ckpt_path": path(null=True), "ckpt_paths": list_of(path()), "reports": list_of(path()),
    "est": path(), "ref": path(), "est_format": trajectory_format, "ref_format": trajectory_format,
    "align": alignment, "max_dt": positive, "rpe_delta": count, "fps": positive,
    # data
    **{f"data.{k}": r for k, r in DATA.items()}, "data.dataset": Section(),
    **{f"data.dataset.{k}": r for k, r in DATA.items()},
    # poses, and poses=semslam's ORB front end of mapper.tracking.guess=orb (poses=orb's file at poses.orb)
    "poses.orb": Section(),
    **{f"{at}.{k}": r for at in ("poses", "poses.orb") for k, r in POSES.items()},
    **{f"{at}.source": Section() for at in ("poses", "poses.orb")},
    **{f"{at}.source.{k}": r for at in ("poses", "poses.orb") for k, r in {**POSES, **ORB}.items()},
    # labels
    "labels.name": text(), "labels.path": path(null=True), "labels.features": Bool(), "labels.ckpt_path": path(null=True),
    "labels.noise": choice("gaussian", "salt_pepper"), "labels.level": probability, "labels.seed": integer(),
    "labels.source.ckpt_path": path(null=True), "labels.source.device": device, "labels.source.features": Bool(),
    "labels.source.iterations": iterations, "labels.source.refine": AnyValue(), "labels.source.path": path(null=True),
    "labels.source.noise": choice("gaussian", "salt_pepper"), "labels.source.level": probability,
    "labels.source.seed": integer(),
    # dense CRF
    **{f"crf.{k}": r for k, r in CRF.items()}, "crf.backend": choice("fast", "pydensecrf"), "crf.refiner": AnyValue(),
    **{f"crf.fast.{k}": r for k, r in CRF.items()}, **{f"crf.pydensecrf.{k}": r for k, r in CRF.items()},
    "crf.search.max_frames": maybe_count, "crf.search.per_scene": count, "crf.search.samples": count,
    "crf.search.seed": integer(), "crf.search.save_to": path(null=True),
    "crf.search.name": text(pattern=r"[A-Za-z0-9_][A-Za-z0-9_.-]*",
                            kind="a plain file name (letters, digits, _ . -; no folder)"),
    "crf.search.ranges.*": pair(positive),
    # the Sem-SLAM field
    **{f"mapper.{k}": r for k, r in MAPPER.items()},
    # maps
    "map.methods": list_of(text()), "map.resolutions": list_of(positive, min_len=1, note="voxel sizes in metres"),
    "map.rescale": open_fraction, "map.crop": open_fraction, "map.skip": count, "map.keyframe_every": count,
    "map.min_depth": nonnegative, "map.max_depth": positive, "map.max_range": max_range,
    "map.max_jump_m": number(above=0, note="metres per frame"),
    "map.max_jump_deg": number(above=0, hi=180, note="degrees per frame"),
    **{f"map.occupancy.{k}": r for k, r in OCCUPANCY.items()},
    "map.coherence": Section(null=True), "map.coherence.strides": list_of(count, min_len=1),
    "map.coherence.window": positive, "map.coherence.margin": nonnegative,
    "map.coherence.flat_skip": number(0, inf=True), "map.coherence.finest_tail": number(0, null=True),
    "map.extra": Dict(kind="a mapping of report key to a map's config (with _target_)"),
    "map.builders.*.resolution": positive, "map.builders.*.device": device, "map.builders.*.max_range": max_range,
    "map.builders.*.occupancy": AnyValue(), "map.builders.*.coherence": AnyValue(),
    "map.builders.*.write_octomap": Bool(), "map.builders.*.keep_probs": Bool(),
    "map.builders.*.floor": number(above=0, below=1), "map.builders.*.fusion.floor": number(above=0, below=1),
    "map.builders.*.fusion.decay": number(above=0, hi=1),
    "map.builders.*.fusion.dtype": choice("float32", "float16"), "map.builders.*.fusion.top_k": maybe_count,
    "map.builders.*.block_bits": integer(0, hi=5, note="blocks of 2**block_bits voxels a side"),
    "map.builders.*.ckpt_path": path(null=True), "map.builders.*.iterations": count,
    "map.builders.*.render_scale": open_fraction, "map.builders.*.element_resolution": positive,
    "map.builders.*.mesh_resolution": positive,
    "map.semslam.ckpt_path": path(null=True), "map.semslam.iterations": count,
    "map.semslam.render_scale": open_fraction, "map.semslam.element_resolution": positive,
    # tasks
    "task.name": text(), "task.run": Section(), "task.scenes": scene_names, "task.scene": text(null=True), "task.split": split,
    "task.progress": Bool(), "task.runs": list_of(path(), null=True), "task.probs": Bool(), "task.overlays": Bool(), "task.align": alignment, "task.figure_frames": integer(0),
    "task.checkpoint_every": count, "task.mesh": Bool(), "poses.first": AnyValue(), "task.figures": Bool(), "task.export": Bool(), "task.test": Bool(),
    "task.threads": threads, "task.examples": integer(0), "task.frames": integer(0), "task.sheet_frames": integer(0),
    "task.inference_eval_frames": accuracy_frames, "task.heldout_frames": accuracy_frames,
    "task.gt_voxel": positive, "task.gt_every": count, "task.match_radius": positive, "task.point_voxel": positive,
    "task.iterations": list_of(iterations, min_len=1), "task.refine": AnyValue(),
    "task.max_abs_diff": positive, "task.min_argmax_agreement": fraction, "task.opset": integer(11),
    "task.reference": choice("float64", "float32"), "task.names": list_of(text(), null=True),
    "task.trace_size": list_of(integer(8), length=2, kind="[H, W]"),
    "task.random_shapes": list_of(list_of(integer(1), length=3, kind="[B, H, W]"), kind="[[B, H, W], ...]"),
    # training
    "model.in_channels": choice(3, 4, note="RGB or RGB-D"), "model.num_classes": classes, "model.width_mult": positive,
    "model.aux": Bool(), "model.head_channels": count, "model.backbone_weights": path(null=True),
    "module.num_classes": classes, "module.max_depth": positive, "module.image_size": image_size,
    "module.aux_weight": nonnegative, "module.channels_last": Bool(), "module.class_weighting": Bool(),
    "module.class_weight_power": number(0, 1, note="class weights = (1 / frequency) ** power"),
    "module.log_images": integer(0), "module.scheduler_interval": choice("step", "epoch"),
    "optimizer.lr": positive, "optimizer.weight_decay": nonnegative, "optimizer.momentum": number(0, below=1),
    "scheduler.power": positive, "scheduler.total_iters": integer(-1), "scheduler.factor": positive,
    "scheduler.total_steps": integer(-1), "scheduler.max_lr": positive, "scheduler.pct_start": open_fraction,
    "scheduler.anneal_strategy": choice("cos", "linear"), "scheduler.cycle_momentum": Bool(),
    "scheduler.div_factor": positive, "scheduler.final_div_factor": positive,
    "datamodule": Section(null=True), "module": Section(null=True), "datamodule.dataset": AnyValue(), "datamodule.batch_size": count, "datamodule.eval_batch_size": count,
    "datamodule.crop_size": list_of(integer(8), length=2, kind="[H, W]"),
    "datamodule.scale_area": pair(open_fraction), "datamodule.flip": Bool(), "datamodule.augment": Bool(), "datamodule.num_workers": integer(0),
    "datamodule.max_depth": positive, "datamodule.splits": Dict(null=True, kind="a mapping of split to scenes"),
    "datamodule.split_group": count, "datamodule.val_fraction": fraction, "datamodule.test_fraction": fraction,
    "datamodule.train_samples_per_epoch": maybe_count, "datamodule.cache_frames": Bool(),
    "datamodule.eval_every_n": count,
    "datamodule.class_focus": number(0, 1, note="probability of a crop placed around a pixel of a class drawn uniformly"),
    "trainer.accelerator": Device(names=("cpu", "auto"), gpu_names=("gpu", "cuda"), indexed=False),
    "trainer.devices": one_of(count, choice(-1, "auto"), list_of(integer(0), min_len=1)),
    "trainer.num_nodes": count, "trainer.strategy": text(),
    "trainer.precision": choice("32-true", "32", 32, "16-mixed", "bf16-mixed", "16-true", "bf16-true", "64-true",
                                "64", 64, "16", 16, "bf16"),
    "trainer.max_steps": one_of(count, choice(-1), note="-1 = no limit: train by trainer.max_epochs"),
    "trainer.max_epochs": one_of(count, choice(-1), null=True, note="-1 = no limit"),
    "trainer.val_check_interval": integer(1, note="training steps between validations"),
    "trainer.check_val_every_n_epoch": maybe_count,
    "trainer.limit_val_batches": one_of(fraction, integer(0)),
    "trainer.limit_test_batches": one_of(fraction, integer(0)),
    "trainer.num_sanity_val_steps": integer(-1), "trainer.log_every_n_steps": count,
    "trainer.gradient_clip_val": number(0, null=True), "trainer.deterministic": one_of(Bool(), choice("warn")),
    "trainer.enable_progress_bar": Bool(),
    "trainer.fast_dev_run": one_of(Bool(), count, note="true or a number of batches"),
    "trainer.overfit_batches": one_of(integer(0), open_fraction, note="batches, or a fraction of them"),
    "trainer.profiler": one_of(Section(null=True), choice("simple", "advanced", "pytorch")),
    "trainer.profiler.dirpath": path(null=True), "trainer.profiler.filename": text(null=True),
    "logger": Section(null=True), "logger.save_dir": path(), "logger.name": text(),
    "logger.version": one_of(integer(0), text()), "logger.default_hp_metric": Bool(),
    "logger.*": Section(null=True), "logger.*.save_dir": path(), "logger.*.name": text(),
    "logger.*.version": one_of(integer(0), text()), "logger.*.default_hp_metric": Bool(),
    "extras": Section(), "extras.print_config": Bool(),
    "classes.name": choice("scannet20", "nyu40", "ade20k", "file"), "classes.path": path(null=True),
    "classes.num_classes": classes, "module.classes": text(), "module.classes_path": path(null=True),
    "datamodule.num_classes": classes, "data.dataset.classes": text(), "data.dataset.num_classes": classes,
    "labels.source.num_classes": classes, "labels.source.classes": text(), "labels.source.classes_path": path(null=True),
    "map.builders.*.num_classes": classes, "map.builders.*.fusion.num_classes": classes,
    "optimized_metric": text(null=True, note="a report key such as val/mean_class_acc"),
    "callbacks": Section(null=True), "callbacks.*": Section(null=True),
    "callbacks.*.dirpath": path(null=True), "callbacks.*.filename": text(), "callbacks.*.monitor": text(null=True),
    "callbacks.*.mode": choice("min", "max"), "callbacks.*.save_top_k": integer(-1),
    "callbacks.*.auto_insert_metric_name": Bool(), "callbacks.*.enable_version_counter": Bool(),
    "callbacks.*.every_n_train_steps": maybe_count, "callbacks.*.logging_interval": choice("step", "epoch", null=True),
    # task=tune
    "tune.ckpt_w05": path(null=True), "tune.ckpt_w1": path(null=True), "tune.accuracy_samples": count,
    "tune.frames_per_sample": count, "tune.timing_samples": count, "tune.timing_frames": count,
    "tune.density_samples": count, "tune.density_max_skip": count, "tune.candidates": count, "tune.max_skip": count,
    "tune.keyframe_ms": one_of(positive, choice("auto"), note="milliseconds, or auto (poses=orb's keyframe rate)"),
    "tune.objective": choice("overall", "per_class"),
    "tune.accuracy_model": choice("mean", "additive", "auto"), "tune.choose": choice("accuracy_se", "accuracy", "density"),
    "tune.min_density": number(0, 1, note="r^2 c^2 / s"), "tune.validate": integer(0),
    "tune.validation_scene": text(null=True), "tune.eval_frames": maybe_count,
    "tune.write_config": path(null=True),
    "tune.shard": text(pattern=r"[0-9]+/[0-9]+", kind="i/n (shard i of n, 0 <= i < n)", null=True),
    "tune.merge": list_of(path(), min_len=1, null=True, note="folders of earlier task=tune runs"),
    "tune.seed": integer(),
    "search.trial": integer(0), "search.seed": integer(), "search.lr": pair(positive),
    "search.weight_decay": pair(positive),
}

# Rules that depend on the run: (key, value) of the group chosen -> rules that replace the general ones.
needs = lambda what: f"{what} needs it"  # noqa: E731
CONTEXT: dict[tuple[str, str], dict[str, Rule]] = {
    ("task.name", "segmentation"): {"ckpt_path": path(required=needs("task=segmentation"))},
    ("task.name", "predict"): {"ckpt_path": path(required=needs("task=predict"))},
    ("task.name", "summarize"): {"task.runs": list_of(path(), min_len=1, note="folders of task=maps runs: "
                                                                            "task.runs=[DIR/0,DIR/1]")},
    ("task.name", "crf_compare"): {"ckpt_path": path(required=needs("task=crf_compare")), "task.frames": count},
    ("task.name", "crf_search"): {"ckpt_path": path(required=needs("task=crf_search")),
                                  "crf.iterations": integer(1, 5, note="0 leaves the output unchanged: search at "
                                                                       "the iterations you will use")},
    ("task.name", "export_onnx"): {"ckpt_path": path(required=needs("task=export_onnx")),
                                   "task.threads": integer(1, note="onnxruntime and torch threads")},
    ("task.name", "compare_models"): {"ckpt_paths": list_of(path(), min_len=1,
                                                            note="task=compare_models ckpt_paths=[a.ckpt,b.ckpt]")},
    ("task.name", "crf_table"): {"reports": list_of(path(), min_len=1,
                                                    note="task=segmentation report.json files: reports=[a,b]")},
    ("task.name", "semslam"): {"task.frames": integer(2, null=True, note="the first N frames; null = all")},
    ("task.name", "semslam_ablation"): {"task.frames": integer(2, null=True, note="the first N frames; null = all"),
                                        "task.tables": list_of(choice("losses", "noise", "weights", "fusion"),
                                                               min_len=1),
                                        "task.rows": integer(1, null=True, note="rows per table; null = all"),
                                        "task.seeds": list_of(integer(), min_len=1, null=True,
                                                              note="one run per seed, e.g. [0,1,2]")},
    ("labels.name", "segmenter"): {"labels.ckpt_path": path(required=needs("labels=segmenter"))},
    ("labels.name", "files"): {"labels.path": path(required=needs("labels=files"))},
    ("classes.name", "file"): {"classes.path": path(required=needs("classes=file"))},
    ("poses.name", "file"): {"poses.path": path(required=needs("poses=file"))},
}


def rule_for(key: str, rules: Mapping[str, Rule] = RULES) -> Rule | None:
    """The rule of a dotted key: its own, else a pattern's (* = one level), else that of instantiate's keys."""
    if key in rules:
        return rules[key]
    parts = key.split(".")
    if parts[-1] in SPECIAL:  # instantiate's own keys, before a pattern such as logger.* could claim them
        return SPECIAL[parts[-1]]
    for pattern, rule in rules.items():
        if "*" in pattern:
            shape = pattern.split(".")
            if len(shape) == len(parts) and all(s in ("*", p) for s, p in zip(shape, parts)):
                return rule
    return SPECIAL.get(parts[-1])


def rules_of(cfg: DictConfig) -> dict[str, Rule]:
    """RULES with the CONTEXT rules of this run's task and groups."""
    rules = dict(RULES)
    for (key, value), extra in CONTEXT.items():
        if OmegaConf.select(cfg, key, default=None, throw_on_resolution_failure=False) == value:
            rules.update(extra)
    return rules
