"""Walking a run's config against the settings table: every leaf key's rule, then the rules that join several keys;
`check_settings` is the one validation the entry points run."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from semmap.errors import ConfigError
from semmap.tasks.setting_rules import Dict, Rule, show
from semmap.tasks.settings import RULES, rule_for, rules_of


@dataclass(frozen=True)
class Leaf:
    key: str  # dotted
    parent: DictConfig
    name: str
    interpolated: bool

    def value(self):
        """The resolved value (lists and mappings as plain Python), or a ConfigError naming the key."""
        try:
            value = self.parent[self.name]
        except OmegaConfBaseException as error:
            raw = self.parent._get_node(self.name)._value()
            raise ConfigError(f"{self.key}={raw}: cannot be resolved: {str(error).splitlines()[0]}") from None
        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
        return value


def leaves(cfg: DictConfig, rules: Mapping[str, Rule] = RULES, prefix: str = "") -> Iterator[Leaf]:
    """The keys a rule applies to: every value that is not a group of keys, and groups whose rule is a Dict."""
    for name in cfg.keys():
        key = f"{prefix}{name}"
        interpolated = OmegaConf.is_interpolation(cfg, name)
        node = cfg._get_node(name)
        if not interpolated and isinstance(node, DictConfig) and not node._is_none() and not node._is_missing() \
                and not isinstance(rule_for(key, rules), Dict):
            if len(node) == 0 and rule_for(key, rules) is None:
                yield Leaf(key, cfg, str(name), False)  # an empty group with no rule: reported as uncovered
            yield from leaves(node, rules, key + ".")
        else:
            yield Leaf(key, cfg, str(name), interpolated)


def missing_keys(cfg, prefix: str = "") -> list[str]:
    """Dotted keys whose value is ??? (not through interpolations, which point at them)."""
    found = []
    for key in cfg.keys() if isinstance(cfg, DictConfig) else range(len(cfg)):
        path = f"{prefix}{key}"
        if OmegaConf.is_missing(cfg, key):
            found.append(path)
            continue
        node = cfg._get_node(key)
        if not OmegaConf.is_interpolation(cfg, key) and OmegaConf.is_config(node):
            found += missing_keys(node, path + ".")
    return found


def body_of(cfg: DictConfig) -> DictConfig:
    """The run's settings without Hydra's own node (which Hydra checks)."""
    if "hydra" not in cfg:
        return cfg
    return OmegaConf.masked_copy(cfg, [k for k in cfg.keys() if k != "hydra"])


# --- rules that join several keys ---------------------------------------------------------------------------------

def check_output_dir(cfg: DictConfig) -> None:
    """output_dir is a folder, or can be made one: no file in its place or above it, and writable."""
    if "output_dir" not in cfg:
        return
    folder = Path(str(cfg.output_dir))
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"output_dir={folder}: is a file, not a folder; name a new or existing folder")
    existing = next(p for p in [folder, *folder.absolute().parents] if p.exists())
    if not existing.is_dir():
        raise ConfigError(f"output_dir={folder}: {existing} is a file, so the folder cannot be made")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"output_dir={folder}: cannot write in {existing} (permission denied)")


def check_training(cfg: DictConfig) -> None:
    trainer = cfg.get("trainer")
    if trainer is None or "max_steps" not in trainer:
        return
    if trainer.max_steps == -1 and trainer.get("max_epochs", -1) in (-1, None):
        raise ConfigError("trainer.max_steps=-1: with trainer.max_epochs=-1 too, training would never end; "
                          "set trainer.max_steps=N or trainer.max_epochs=N")
    total = (cfg.get("scheduler") or {}).get("total_iters")
    if "PolynomialLR" in str((cfg.get("scheduler") or {}).get("_target_", "")) and total is not None and total < 1:
        raise ConfigError(f"scheduler.total_iters={total}: the poly schedule needs a number of steps >= 1 "
                          "(trainer.max_steps, or scheduler=constant to train by epochs)")


def check_occupancy(cfg: DictConfig) -> None:
    occupancy = OmegaConf.select(cfg, "map.occupancy")
    if occupancy is None or not {"clamp_min", "clamp_max", "occupancy_threshold"} <= set(occupancy):
        return
    lo, mid, hi = occupancy.clamp_min, occupancy.occupancy_threshold, occupancy.clamp_max
    if not lo < mid < hi:
        raise ConfigError(f"map.occupancy: clamp_min={lo}, occupancy_threshold={mid}, clamp_max={hi}: must be "
                          "clamp_min < occupancy_threshold < clamp_max")


def check_extractor(cfg: DictConfig) -> None:
    """The ORB extractor's thresholds, of poses=orb (poses.source) and of poses=semslam's ORB guess (poses.orb)."""
    for key in ("poses.source.extractor", "poses.orb.source.extractor"):
        extractor = OmegaConf.select(cfg, key)
        if extractor is None or not {"fast_threshold", "min_fast_threshold"} <= set(extractor):
            continue
        if extractor.min_fast_threshold > extractor.fast_threshold:
            raise ConfigError(f"{key}.min_fast_threshold={extractor.min_fast_threshold}: must be <= "
                              f"{key}.fast_threshold ({extractor.fast_threshold})")


def check_field_scales(cfg: DictConfig) -> None:
    """mapper.field: as many geometry as appearance scales (the attention's tokens), and a list of geometry grid
    kinds gives one kind per geometry scale."""
    field = OmegaConf.select(cfg, "mapper.field")
    if field is None or "geo_resolutions" not in field or "app_resolutions" not in field:
        return
    geo, app = list(field.geo_resolutions), list(field.app_resolutions)
    if len(geo) != len(app):
        raise ConfigError(f"mapper.field.geo_resolutions={show(geo)} and mapper.field.app_resolutions={show(app)}: "
                          "must give the same number of scales (each scale is one attention token of every type)")
    kinds = field.get("geo_grid")
    if isinstance(kinds, ListConfig) and len(kinds) != len(geo):
        raise ConfigError(f"mapper.field.geo_grid={show(list(kinds))}: must give one grid kind per geometry scale "
                          f"({len(geo)} in mapper.field.geo_resolutions={show(geo)})")


def check_render_samples(cfg: DictConfig) -> None:
    """mapper.sampling: a view rendered without depth needs near-surface or stratified samples."""
    sampling = OmegaConf.select(cfg, "mapper.sampling")
    if sampling is None or not {"surface", "render_stratified"} <= set(sampling):
        return
    if sampling.surface + sampling.render_stratified < 1:
        raise ConfigError(f"mapper.sampling.surface={sampling.surface} and mapper.sampling.render_stratified="
                          f"{sampling.render_stratified}: a view would be rendered with no samples; give one of "
                          "them at least 1")


def check_tracker(cfg: DictConfig) -> None:
    """mapper.tracking: the Gauss-Newton tracker works on surface points, and the last frame's colour term is its."""
    tracking = OmegaConf.select(cfg, "mapper.tracking")
    if tracking is None or not {"optimizer", "mode", "frame_rgb"} <= set(tracking):
        return
    if tracking.optimizer == "gauss_newton" and tracking.mode != "surface":
        raise ConfigError(f"mapper.tracking.mode={tracking.mode}: the Gauss-Newton tracker works on surface points "
                          "(mode=surface); with mode=render give mapper.tracking.optimizer=adam "
                          "(and mapper.tracking.iterations=30)")
    if tracking.frame_rgb is not None and tracking.frame_rgb > 0 and tracking.optimizer != "gauss_newton":
        raise ConfigError(f"mapper.tracking.frame_rgb={tracking.frame_rgb}: the last frame's colour term is part of "
                          "the Gauss-Newton tracker (mapper.tracking.optimizer=gauss_newton); with "
                          f"optimizer={tracking.optimizer} give mapper.tracking.frame_rgb=0")


ONLINE_TASKS = ("semslam", "semslam_ablation")  # the online Sem-SLAM loop keeps its tensors on the CPU


def check_online_device(cfg: DictConfig) -> None:
    """task=semslam and task=semslam_ablation run on the CPU, and so does the Sem-SLAM map's own fit in task=maps:
    a CUDA device is refused there, not silently left unused or failing half-way."""
    device = str(cfg.get("device") or "cpu")
    if cfg.task.get("name") in ONLINE_TASKS and device != "cpu":
        raise ConfigError(f"device={device}: task={cfg.task.name} runs on the CPU only (the online loop's tracking, "
                          "mapping and scoring keep their tensors there); give device=cpu")
    methods = OmegaConf.select(cfg, "map.methods", default=None) or []
    if cfg.task.get("name") != "maps" or "semslam" not in methods:
        return
    builder = OmegaConf.select(cfg, "map.builders.semslam", default=None)
    if builder is None or builder.get("ckpt_path") or str(builder.get("device") or "cpu") == "cpu":
        return
    raise ConfigError(f"map.builders.semslam.device={builder.device}: without map.semslam.ckpt_path the Sem-SLAM map "
                      "fits itself to the observations, which runs on the CPU only; give "
                      "map.builders.semslam.device=cpu (the other maps keep their device), or a trained field as "
                      "map.semslam.ckpt_path")


def check_names(cfg: DictConfig) -> None:
    names, paths = OmegaConf.select(cfg, "task.names"), cfg.get("ckpt_paths")
    if cfg.task.get("name") == "compare_models" and names is not None and len(names) != len(paths or []):
        raise ConfigError(f"task.names={show(list(names))}: must give one name per checkpoint "
                          f"({len(paths or [])} in ckpt_paths)")


def check_maps(cfg: DictConfig) -> None:
    """task=maps: map.methods names builders, and some map is left once those this pose source cannot feed are out."""
    if cfg.task.get("name") != "maps":
        return
    from hydra.utils import get_class

    from semmap.tasks.map_config import map_configs

    configs = map_configs(cfg.map)  # unknown names, a map.extra without _target_, nothing at all
    poses = str(OmegaConf.select(cfg, "poses.source._target_", default=""))
    provides = frozenset(getattr(get_class(poses), "provides", ())) if poses else frozenset()
    left, dropped = [], []
    for key, node in configs.items():
        try:
            need = frozenset(getattr(get_class(str(node._target_)), "needs", ()))
        except Exception:  # noqa: BLE001 - a target that does not import fails with its own message when built
            need = frozenset()
        (dropped if need - provides else left).append(key)
    if not left:
        raise ConfigError(f"map.methods={show(list(cfg.map.methods))}: {', '.join(dropped)} needs the map points of "
                          f"poses=orb, which poses={cfg.poses.get('name')} does not give, so no map is left to build; "
                          "add single_view, bayes or max, or use poses=orb")


CHECKS: list[Callable[[DictConfig], None]] = [check_training, check_occupancy, check_extractor, check_field_scales,
                                              check_render_samples, check_tracker, check_online_device, check_names,
                                              check_maps, check_output_dir]


def check_settings(cfg: DictConfig) -> None:
    """Every setting of the run against its rule, then the rules that join keys; the first break is a ConfigError."""
    cfg = body_of(cfg)
    missing = missing_keys(cfg)
    if missing:
        raise ConfigError(f"{', '.join(missing)} must be set, e.g. on the command line: {missing[0]}=...")
    rules = rules_of(cfg)
    found = list(leaves(cfg, rules))
    for leaf in sorted(found, key=lambda leaf: leaf.interpolated):  # literal values first: the keys users set
        rule = rule_for(leaf.key, rules)
        if rule is None:
            continue
        value = leaf.value()
        if not rule.allows(value):
            raise ConfigError(rule.message(leaf.key, value))
    for check in CHECKS:
        check(cfg)


__all__ = ["CHECKS", "check_settings", "leaves", "missing_keys"]
