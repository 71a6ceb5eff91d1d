"""File IO with clear errors (naming the file and the problem) and atomic writes."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from semmap.errors import DataError


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside `path`; it is renamed onto `path` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, data) -> Path:
    return write_text_atomic(path, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")


def to_jsonable(value):
    """Numbers, arrays and tensors -> plain JSON types (NaN becomes null)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if hasattr(value, "tolist"):  # numpy and torch
        return to_jsonable(value.tolist())
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def require_file(path: str | Path, what: str = "file") -> Path:
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"{what} not found" if not path.exists() else f"{what} is not a regular file")
    return path


def require_dir(path: str | Path, what: str = "folder") -> Path:
    path = Path(path)
    if not path.is_dir():
        raise DataError(path, f"{what} not found" if not path.exists() else f"{what} is not a folder")
    return path


def read_rgb(path: str | Path) -> np.ndarray:
    """Colour image -> (H,W,3) uint8 RGB."""
    path = require_file(path, "colour image")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(path, "colour image does not decode (corrupt or not an image)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def write_rgb(path: str | Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if str(path).lower().endswith((".jpg", ".jpeg")) else []
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), params):
        raise DataError(path, "could not write image")


def read_uint16_png(path: str | Path, what: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Single-channel 16-bit image -> (H,W) uint16, refusing 8-bit, colour or wrongly sized files."""
    path = require_file(path, what)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(path, f"{what} does not decode (corrupt or not an image)")
    if image.ndim != 2:
        raise DataError(path, f"{what} must have one channel, found {image.shape[2]}")
    if image.dtype != np.uint16:
        raise DataError(path, f"{what} must be 16-bit (uint16), found {image.dtype}")
    if shape is not None and image.shape != tuple(shape):
        raise DataError(path, f"{what} is {image.shape[1]}x{image.shape[0]}, expected {shape[1]}x{shape[0]}")
    return image


def read_label_png(path: str | Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Single-channel 8- or 16-bit label image -> (H,W) int64."""
    path = require_file(path, "label image")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(path, "label image does not decode (corrupt or not an image)")
    if image.ndim != 2:
        raise DataError(path, f"label image must have one channel, found {image.shape[2]}")
    if image.dtype not in (np.uint8, np.uint16):
        raise DataError(path, f"label image must be 8- or 16-bit, found {image.dtype}")
    if shape is not None and image.shape != tuple(shape):
        raise DataError(path, f"label image is {image.shape[1]}x{image.shape[0]}, expected {shape[1]}x{shape[0]}")
    return image.astype(np.int64)


def read_matrix(path: str | Path, shape: tuple[int, int], what: str = "matrix") -> np.ndarray:
    """Whitespace-separated numbers -> float64 array of the given shape (inf/nan allowed through)."""
    path = require_file(path, what)
    try:
        values = np.array(path.read_text().split(), dtype=np.float64)
    except ValueError as error:
        raise DataError(path, f"{what} holds text that is not a number ({error})") from None
    if values.size != shape[0] * shape[1]:
        raise DataError(path, f"{what} must hold {shape[0]}x{shape[1]} numbers, found {values.size}")
    return values.reshape(shape)
