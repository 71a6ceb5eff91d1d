"""Checkpoints of our training: the metadata that rebuilds the plain network, and safe loading (no pickled code)."""

from __future__ import annotations

import importlib
from pathlib import Path

import torch
from torch import nn

from semmap.errors import ConfigError, DataError
from semmap.utils.io import atomic_path, require_file

META_KEY = "semmap"          # where our metadata sits in a checkpoint (Lightning's or our own)
BUILDERS_MODULE = "semmap.models.builders"
SOURCE_ATTR = "checkpoint_path"  # load_segmenter records the file on the net: errors about its outputs name it


def checkpoint_of(net: nn.Module, default: str = "the segmenter") -> str:
    """The checkpoint file `net` was loaded from (load_segmenter), for errors that are the network's."""
    return str(getattr(net, SOURCE_ATTR, None) or default)


def non_finite_tensors(named) -> list[str]:
    """Names of the floating-point tensors of (name, tensor) pairs that hold NaN or inf."""
    return [name for name, t in named if torch.is_floating_point(t) and not bool(torch.isfinite(t).all())]


def segmenter_meta(net: nn.Module, *, max_depth: float, image_size=None, prefix: str = "", **extra) -> dict:
    """What a checkpoint needs to rebuild `net`: builder, its arguments, classes, channels, depth range."""
    spec = getattr(net, "spec", None)
    if not spec:
        raise ValueError("the network has no build spec (build it with a semmap.models.builders function)")
    return {"arch": spec["builder"].rsplit(".", 1)[-1], "builder": spec["builder"], "kwargs": dict(spec["kwargs"]),
            "num_classes": int(net.num_classes), "in_channels": int(net.in_channels), "max_depth": float(max_depth),
            "image_size": None if image_size is None else [int(v) for v in image_size], "state_prefix": prefix,
            **extra}


def checkpoint_classes(meta: dict):
    """The ClassSet the checkpoint's network predicts (semmap.class_sets; scannet20 for older checkpoints)."""
    from semmap.class_sets import recorded_class_set

    try:
        return recorded_class_set(meta.get("classes"), int(meta.get("num_classes", 21)))
    except ValueError as error:
        raise DataError(meta.get("path", "the checkpoint"), f"is {error}") from None


def build_from_meta(meta: dict, path: str | Path = "<checkpoint>") -> nn.Module:
    """Call the builder named in the metadata; only the builders of semmap.models.builders are accepted."""
    builder = str(meta.get("builder", ""))
    module_name, _, name = builder.rpartition(".")
    builders = importlib.import_module(BUILDERS_MODULE)
    if module_name != BUILDERS_MODULE or name not in builders.__all__:
        raise DataError(path, f"names an unknown model builder {builder!r}; known: {', '.join(builders.__all__)}")
    try:
        return getattr(builders, name)(**dict(meta.get("kwargs") or {}))
    except (TypeError, ValueError, ConfigError) as error:
        raise DataError(path, f"holds arguments that {name} does not accept ({error})") from None


def read_checkpoint(path: str | Path, map_location="cpu") -> dict:
    """The checkpoint dictionary, loaded with weights_only=True; DataError if unreadable or not ours."""
    path = require_file(path, "checkpoint")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # noqa: BLE001 - a truncated or foreign file is the user's problem
        first = str(error).splitlines()[0] if str(error) else ""
        raise DataError(path, f"cannot be read as a checkpoint ({type(error).__name__}: {first[:200]})") from None
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("state_dict"), dict):
        raise DataError(path, "is not a checkpoint (no state_dict)")
    meta = checkpoint.get(META_KEY)
    if not isinstance(meta, dict) or "builder" not in meta:
        raise DataError(path, "is not a semmap segmenter checkpoint (no model metadata; was it written by train.py?)")
    return checkpoint


def load_segmenter(path: str | Path, map_location="cpu", *, num_classes: int | None = None,
                   in_channels: int | None = None) -> tuple[nn.Module, dict]:
    """Rebuild the plain network of a checkpoint written by our training; returns (net in eval mode, metadata).

    metadata: {'arch', 'builder', 'kwargs', 'num_classes', 'in_channels', 'max_depth', 'image_size', ...}.
    Given num_classes / in_channels, a checkpoint with other values is refused; so is one whose weights or
    batch-norm statistics hold NaN or inf (a diverged training run). Any problem -> DataError(path). The net
    remembers `path` (checkpoint_of), so inference can blame non-finite outputs on the checkpoint.
    """
    checkpoint = read_checkpoint(path, map_location)
    meta = dict(checkpoint[META_KEY])
    for key, want in (("num_classes", num_classes), ("in_channels", in_channels)):
        if want is not None and meta.get(key) != want:
            raise DataError(path, f"is a model with {key}={meta.get(key)}, expected {want}")
    net = build_from_meta(meta, path)
    prefix = meta.get("state_prefix", "")
    state = {k[len(prefix):]: v for k, v in checkpoint["state_dict"].items() if k.startswith(prefix)}
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as error:
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        raise DataError(path, f"weights do not fit the {meta['arch']} it names: {' '.join(lines[1:3])[:300]}") from None
    tensors = [*net.named_parameters(), *net.named_buffers()]
    bad = non_finite_tensors(tensors)
    if bad:
        raise DataError(path, f"holds NaN/inf weights ({len(bad)} of {len(tensors)} tensors, e.g. {bad[0]}): "
                              "the training that wrote it diverged")
    setattr(net, SOURCE_ATTR, str(path))
    meta["epoch"], meta["global_step"] = checkpoint.get("epoch"), checkpoint.get("global_step")
    meta.setdefault("path", str(path))
    return net.eval().to(map_location if isinstance(map_location, (str, torch.device)) else "cpu"), meta


def save_segmenter(net: nn.Module, path: str | Path, *, max_depth: float, image_size=None, **extra) -> Path:
    """Write a plain checkpoint {'state_dict', 'semmap'} that load_segmenter reads (atomically)."""
    payload = {"state_dict": net.state_dict(),
               META_KEY: segmenter_meta(net, max_depth=max_depth, image_size=image_size, **extra)}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)
