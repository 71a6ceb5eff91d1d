"""Pretrained backbone weights from a local file (nothing is downloaded), 3-channel filters widened to RGB-D."""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch import nn

from semmap.errors import DataError
from semmap.utils.io import require_file

log = logging.getLogger(__name__)


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict (or {'state_dict': ...}) from a file, loaded with weights_only=True (no pickled code)."""
    path = require_file(path, "weights file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unreadable file is the user's
        raise DataError(path, f"cannot be read as a PyTorch weights file ({type(error).__name__}: "
                              f"{str(error).splitlines()[0] if str(error) else ''})") from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise DataError(path, "does not hold a state dict (a mapping of names to tensors)")
    return state


def widen_input_filters(weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """(O,3,k,k) RGB filters -> (O,in_channels,k,k): extra input channels get the mean of the RGB filters."""
    extra = weight.mean(dim=1, keepdim=True).expand(-1, in_channels - weight.shape[1], -1, -1)
    return torch.cat([weight, extra], dim=1)


def load_backbone_weights(backbone: nn.Module, path: str | Path) -> nn.Module:
    """Load a backbone's weights from `path` (keys as in the backbone; extra keys such as a classifier are ignored).

    A first convolution stored with 3 input channels is widened to the backbone's 4 (RGB-D): the depth filter
    is the mean of the RGB filters. Missing or differently shaped weights -> DataError naming the file.
    """
    path = Path(path)
    state = read_state_dict(path)
    own = backbone.state_dict()
    loaded, missing, mismatched = {}, [], []
    for key, target in own.items():
        if key not in state:
            if not key.endswith("num_batches_tracked"):
                missing.append(key)
            continue
        value = state[key]
        if value.shape != target.shape:
            widen = (value.ndim == 4 and value.shape[1] == 3 and target.shape[1] > 3
                     and value.shape[0] == target.shape[0] and value.shape[2:] == target.shape[2:])
            if not widen:
                mismatched.append(f"{key} {tuple(value.shape)} vs {tuple(target.shape)}")
                continue
            value = widen_input_filters(value, target.shape[1])
        loaded[key] = value.to(target.dtype)
    if missing:
        raise DataError(path, f"{len(missing)} backbone weight(s) missing, e.g. {', '.join(missing[:3])} "
                              "(is this the weights file of another backbone?)")
    if mismatched:
        raise DataError(path, f"{len(mismatched)} weight(s) of the wrong shape, e.g. {'; '.join(mismatched[:3])}")
    backbone.load_state_dict(loaded, strict=False)
    ignored = len(set(state) - set(own))
    log.info("loaded %d backbone tensors from %s (%d extra keys ignored)", len(loaded), path, ignored)
    return backbone
