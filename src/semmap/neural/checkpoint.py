"""A trained field's checkpoint: the Lightning checkpoint of train.py experiment=semslam, rebuilt into the field."""

from __future__ import annotations

from pathlib import Path

import torch

from semmap.errors import DataError
from semmap.neural.field import SemanticField

META_KEY = "semmap_field"  # the field's constructor arguments (SemanticField.spec), beside Lightning's keys
PREFIX = "field."           # the field's weights inside the LightningModule's state_dict


def field_meta(field: SemanticField, **extra) -> dict:
    """What a checkpoint records to rebuild the field: its spec and any extra facts (scene, label source ...)."""
    return {"spec": dict(field.spec), **extra}


def load_field(path: str | Path, map_location="cpu") -> tuple[SemanticField, dict]:
    """(field in eval mode, metadata) from a checkpoint of train.py experiment=semslam; DataError when the file
    is missing, unreadable, not a field checkpoint, or holds non-finite weights."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "no such checkpoint file")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # noqa: BLE001 - a truncated or foreign file is the user's problem
        raise DataError(path, f"cannot be read as a checkpoint ({type(error).__name__})") from None
    meta = checkpoint.get(META_KEY) if isinstance(checkpoint, dict) else None
    if not isinstance(meta, dict) or "spec" not in meta:
        raise DataError(path, "is not a Sem-SLAM field checkpoint (written by train.py experiment=semslam)")
    spec = dict(meta["spec"])
    field = SemanticField(spec.pop("lo"), spec.pop("hi"), spec.pop("num_classes"), **spec)
    state = {k[len(PREFIX):]: v for k, v in checkpoint["state_dict"].items() if k.startswith(PREFIX)}
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise DataError(path, f"holds non-finite weights ({', '.join(bad[:3])}): the run diverged")
    try:
        field.load_state_dict(state)
    except RuntimeError as error:
        raise DataError(path, f"its weights do not fit the field it describes ({str(error).splitlines()[0]})") from None
    return field.eval(), meta


def save_field(path: str | Path, field: SemanticField, **extra) -> Path:
    """Write the field as load_field reads it (the same layout as train.py experiment=semslam's checkpoints),
    atomically: an earlier checkpoint at `path` stays whole until the new one is complete."""
    from semmap.utils.io import atomic_path

    checkpoint = {"state_dict": {PREFIX + k: v.detach().cpu() for k, v in field.state_dict().items()},
                  META_KEY: field_meta(field, **extra)}
    with atomic_path(path) as tmp:
        torch.save(checkpoint, tmp)
    return Path(path)
