"""task.split: the scenes of a checkpoint's train/val/test split, chosen one way for every task."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import instantiate
from omegaconf import DictConfig

from semmap.errors import ConfigError, DataError, UnknownScenes, error_chain

SPLITS = ("train", "val", "test")


def split_scenes(split: str | None, meta: dict | None, dataset, *, checkpoint: str | Path | None = None,
                 null_hint: str = "use every frame") -> list[str]:
    """The scenes of the checkpoint's `split` (train, val or test, as its metadata records them), or every scene
    of `dataset` for split None.

    meta: the checkpoint's metadata (load_segmenter), or None for a run without a checkpoint. A split that
    is not recorded (or is empty) is a DataError naming `checkpoint`, or, without one, a ConfigError asking for
    labels=segmenter or task.scenes. Recorded scenes missing from the dataset are a ConfigError. `null_hint` ends
    the messages: "...; use task.split=null to <null_hint>".
    """
    if split is None:
        return list(dataset.scenes)
    if split not in SPLITS:
        raise ConfigError(f"task.split must be train, val, test or null, got {split!r}")
    scenes = ((meta or {}).get("splits") or {}).get(split)
    if not scenes:
        if checkpoint is None:
            raise ConfigError(f"task.split={split} needs labels=segmenter with a checkpoint that records its "
                              "splits; or name the scenes with task.scenes=[...]")
        raise DataError(checkpoint, f"records no {split} split; use task.split=null to {null_hint}")
    scenes = list(scenes)
    missing = [s for s in scenes if s not in dataset.scenes]
    if missing:
        raise ConfigError(f"the checkpoint's {split} scenes {missing} are not in this dataset "
                          f"(scenes: {dataset.scenes}); use task.split=null to {null_hint}")
    return scenes


def split_dataset(split: str | None, meta: dict | None, dataset, **kwargs):
    """(the frames of split_scenes(...), those scenes): `dataset` itself for split None, else its scene view."""
    scenes = split_scenes(split, meta, dataset, **kwargs)
    return (dataset if split is None else dataset.select_scenes(scenes)), scenes


__all__ = ["SPLITS", "dataset_for", "split_dataset", "split_scenes"]


RENDERED_ON_FIRST_USE = ("semmap.data.synthetic.SyntheticScenes",)  # datasets whose scenes cost minutes to build


def dataset_for(data: DictConfig, scenes, key: str):
    """The dataset of the `data` config, for the synthetic data built for `scenes` alone where a task names them
    (under `key`, e.g. task.scenes) and data.scenes does not: a fresh machine then renders only those rooms, not all
    data.num_scenes. Other datasets list their scenes cheaply and are built whole (their scene names need not be
    folder names: a flat 7-Scenes folder is one scene named after it). A name the data lacks is refused under `key`."""
    if isinstance(scenes, str):
        scenes = [scenes]
    if not scenes or data.get("scenes") is not None or data.dataset.get("_target_") not in RENDERED_ON_FIRST_USE:
        return instantiate(data.dataset)
    try:
        return instantiate(data.dataset, scenes=list(scenes))
    except Exception as error:  # noqa: BLE001 - Hydra wraps the dataset's own error; only unknown names are renamed
        unknown = next((e for e in error_chain(error) if isinstance(e, UnknownScenes)), None)
        if unknown is None:
            raise
        raise UnknownScenes(unknown.unknown, unknown.where, key) from None
