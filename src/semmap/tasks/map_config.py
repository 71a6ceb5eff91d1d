"""task=maps' settings: the maps the config asks for (report key -> builder config), and its scenes.

Their values are checked once, with every other setting, by semmap.tasks.settings."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from semmap.errors import ConfigError
from semmap.tasks.splits import split_scenes


def map_configs(cfg_map: DictConfig) -> dict[str, DictConfig]:
    """Report key -> the config that builds that map (instantiated once per scene).

    map.methods names entries of map.builders: a builder with a `resolution` key is built at every size of
    map.resolutions under the key <method>_<size> (bayes_0.02); the others under their name. map.extra adds a
    user's own maps by config alone (+map.extra.mine._target_=pkg.module.MyMap), under their own keys.
    """
    builders = cfg_map.builders
    resolutions = [float(r) for r in cfg_map.resolutions]
    configs: dict[str, DictConfig] = {}
    methods = "[" + ", ".join(str(m) for m in cfg_map.methods) + "]"
    for method in cfg_map.methods:
        if method not in builders:
            raise ConfigError(f"map.methods={methods}: unknown method {method!r}; known: {', '.join(builders)} "
                              "(or add your own map under map.extra)")
        node = builders[method]
        if "resolution" not in node:
            configs[method] = node
            continue
        for r in resolutions:  # each > 0, at least one: semmap.tasks.settings
            configs[f"{method}_{r:g}"] = OmegaConf.merge(node, {"resolution": r})
    for key, node in (cfg_map.get("extra") or {}).items():
        if not OmegaConf.is_dict(node) or "_target_" not in node:
            raise ConfigError(f"map.extra.{key} must be a config with a _target_ (the map's class), got {node!r}")
        configs[str(key)] = node
    if not configs:
        raise ConfigError(f"map.methods={methods}: there is nothing to build (map.extra adds no map either); "
                          f"name one or more of {', '.join(builders)}")
    return configs


def choose_scenes(cfg_task: DictConfig, dataset, label_source) -> list[str]:
    """task.scenes, or the checkpoint's train/val/test scenes (task.split, labels=segmenter), or every scene."""
    if not cfg_task.get("scenes"):
        return split_scenes(cfg_task.get("split"), getattr(label_source, "meta", None), dataset,
                            checkpoint=getattr(label_source, "ckpt_path", None))
    scenes = list(cfg_task.scenes)
    missing = [s for s in scenes if s not in dataset.scenes]
    if missing:
        raise ConfigError(f"scene(s) {missing} are not in data={dataset.__class__.__name__} (scenes: {dataset.scenes})")
    return scenes
