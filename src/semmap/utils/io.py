"""File IO with clear errors (naming the file and the problem) and atomic writes."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
from pathlib import Path

import cv2
import numpy as np

from semmap.errors import DataError


TMP_SUFFIX = ".tmp"  # temporary names end in this, never in the target's extension (.ply, .bt, .json ...)


def _create_temp_file(path: Path) -> Path:
    """A new empty hidden file `.NAME.<random>.tmp` beside `path`, created with mode 0o666 less the umask (as
    an ordinary open() would; mkstemp's 0o600 would hide reports and maps from the group and a web server)."""
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{TMP_SUFFIX}"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside `path`; it is renamed onto `path` only if the block succeeds.

    The temporary name is hidden and ends in .tmp (not in the target's extension, so a reader globbing for
    *.ply never picks up a half-written file); the file gets the mode an ordinary write would (0o666 less the
    umask), kept even when the writer recreates the file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temp_file(path)
    mode = tmp.stat().st_mode & 0o777  # what the kernel gave 0o666 under the umask (and any default ACL)
    try:
        yield tmp
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_dirs(path: str | Path) -> list[Path]:
    """Remove the leftovers of atomic_dir(path) by processes no longer running (a run killed with SIGKILL):
    hidden siblings `.NAME.tmp-<pid>-<hex>` and `.NAME.old-<pid>-<hex>`. Returns what was removed."""
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for kind in ("tmp", "old"):
        for stale in path.parent.glob(f".{path.name}.{kind}-*"):
            pid = stale.name[len(f".{path.name}.{kind}-"):].split("-")[0]
            if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
                _remove(stale)
                removed.append(stale)
    return removed


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_dir(path: str | Path):
    """Yield a new empty hidden folder `.NAME.tmp-<pid>-<hex>` beside `path` to fill; when the block succeeds
    it takes the place of `path` whole (a folder there before, another run's set, is removed), else it is
    removed. So `path` holds one complete set of files or nothing. Leftovers of killed runs are removed first.

    A file (not a folder) at `path` is refused with DataError before any work. Between the two renames that
    swap an old folder out and the new one in, a crash leaves no `path` (and a hidden `.NAME.old-*`, removed by
    the next run), never a mixture.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DataError(path, "exists and is not a folder (the run writes a folder of that name)")
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_dirs(path)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = path.parent / f".{path.name}.tmp-{tag}"
    tmp.mkdir()  # mode 0o777 less the umask, as an ordinary folder
    try:
        yield tmp
        if path.is_dir():
            old = path.parent / f".{path.name}.old-{tag}"
            os.replace(path, old)
            os.replace(tmp, path)
            _remove(old)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            _remove(tmp)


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


def read_bytes(path: str | Path, what: str = "file") -> bytes:
    """The whole file, refusing a missing or unreadable one."""
    path = require_file(path, what)
    try:
        return path.read_bytes()
    except OSError as error:
        raise DataError(path, f"{what} cannot be read ({error.strerror or error})") from None


def read_text(path: str | Path, what: str = "text file") -> str:
    """A UTF-8 text file (a leading BOM dropped), refusing binary content and other encodings."""
    path = Path(path)
    data = read_bytes(path, what)
    if b"\x00" in data:
        raise DataError(path, f"{what} is not a text file (it holds NUL bytes: binary data, or UTF-16)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise DataError(path, f"{what} is not UTF-8 text (byte {error.start}: binary data or another "
                              "encoding)") from None


def read_json(path: str | Path, what: str = "JSON file"):
    """A JSON file -> its value, refusing binary content and invalid JSON with the line of the problem."""
    path = Path(path)
    try:
        return json.loads(read_text(path, what))
    except json.JSONDecodeError as error:
        raise DataError(path, f"{what} is not valid JSON ({error.msg}, line {error.lineno})") from None


JPEG_START, JPEG_SCAN, JPEG_END = b"\xff\xd8", b"\xff\xda", b"\xff\xd9"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def image_bytes_problem(data: bytes) -> str | None:
    """Why the bytes of a JPEG or PNG file are not a whole image (None when they are, and for other formats).

    Decoders return what they decoded of a truncated JPEG (the rest grey) and only warn on stderr, so the file is
    checked first: a JPEG's end-of-image marker must follow its last scan, a PNG's chunks must run to IEND.
    """
    if not data:
        return "empty (0 bytes)"
    if data.startswith(JPEG_START):
        scan = data.rfind(JPEG_SCAN)
        if scan < 0:
            return "corrupt: a JPEG without image data (no start-of-scan marker)"
        if data.rfind(JPEG_END) < scan:
            return "truncated: the JPEG data ends before its end-of-image marker (FF D9)"
    elif data.startswith(PNG_SIGNATURE):
        pos = len(PNG_SIGNATURE)
        while pos + 8 <= len(data):
            length, kind = int.from_bytes(data[pos:pos + 4], "big"), data[pos + 4:pos + 8]
            pos += 12 + length  # length, type, data, CRC
            if kind == b"IEND":
                return None if pos <= len(data) else "truncated: the PNG data ends inside its IEND chunk"
        return "truncated: the PNG data ends before its IEND chunk"
    return None


def read_image(path: str | Path, flags: int, what: str) -> np.ndarray:
    """cv2.imdecode of a file that is checked to be whole first (`image_bytes_problem`), as cv2 arrays (BGR)."""
    path = Path(path)
    data = read_bytes(path, what)
    problem = image_bytes_problem(data)
    if problem is not None:
        raise DataError(path, f"{what} is {problem}")
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error:
        image = None
    if image is None:
        raise DataError(path, f"{what} does not decode (corrupt or not an image)")
    return image


def read_image_size(path: str | Path, what: str) -> tuple[int, int]:
    """(H, W) of an image from its header, as `read_image` will decode it (EXIF rotations applied)."""
    from PIL import Image, UnidentifiedImageError

    path = require_file(path, what)
    try:
        with Image.open(path) as image:
            width, height = image.size
            if image.getexif().get(0x0112) in (5, 6, 7, 8):  # EXIF orientations that swap the axes
                width, height = height, width
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        raise DataError(path, f"{what} does not decode (corrupt or not an image)") from None
    return int(height), int(width)


def read_rgb(path: str | Path) -> np.ndarray:
    """Colour image -> (H,W,3) uint8 RGB; a truncated or corrupt file is a DataError."""
    image = read_image(path, cv2.IMREAD_COLOR, "colour image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def write_rgb(path: str | Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if str(path).lower().endswith((".jpg", ".jpeg")) else []
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), params):
        raise DataError(path, "could not write image")


def read_uint16_png(path: str | Path, what: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Single-channel 16-bit image -> (H,W) uint16, refusing 8-bit, colour or wrongly sized files."""
    path = Path(path)
    image = read_image(path, cv2.IMREAD_UNCHANGED, what)
    if image.ndim != 2:
        raise DataError(path, f"{what} must have one channel, found {image.shape[2]}")
    if image.dtype != np.uint16:
        raise DataError(path, f"{what} must be 16-bit (uint16), found {image.dtype}")
    if shape is not None and image.shape != tuple(shape):
        raise DataError(path, f"{what} is {image.shape[1]}x{image.shape[0]}, expected {shape[1]}x{shape[0]}")
    return image


def read_label_png(path: str | Path, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Single-channel 8- or 16-bit label image -> (H,W) int64."""
    path = Path(path)
    image = read_image(path, cv2.IMREAD_UNCHANGED, "label image")
    if image.ndim != 2:
        raise DataError(path, f"label image must have one channel, found {image.shape[2]}")
    if image.dtype not in (np.uint8, np.uint16):
        raise DataError(path, f"label image must be 8- or 16-bit, found {image.dtype}")
    if shape is not None and image.shape != tuple(shape):
        raise DataError(path, f"label image is {image.shape[1]}x{image.shape[0]}, expected {shape[1]}x{shape[0]}")
    return image.astype(np.int64)


def read_matrix(path: str | Path, shape: tuple[int, int], what: str = "matrix") -> np.ndarray:
    """Whitespace-separated numbers -> float64 array of the given shape (inf/nan allowed through)."""
    path = Path(path)
    try:
        values = np.array(read_text(path, what).split(), dtype=np.float64)
    except ValueError as error:
        raise DataError(path, f"{what} holds text that is not a number ({error})") from None
    if values.size != shape[0] * shape[1]:
        raise DataError(path, f"{what} must hold {shape[0]}x{shape[1]} numbers, found {values.size}")
    return values.reshape(shape)


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex): which checkpoint made a set of outputs."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
