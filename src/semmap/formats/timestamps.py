"""TUM RGB-D style lists ('timestamp value ...' lines) and nearest-timestamp association."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from semmap.errors import DataError
from semmap.utils.io import read_text


def read_stamped_lines(path: str | Path, min_fields: int = 2) -> list[tuple[float, list[str]]]:
    """Lines 'timestamp field ...' (# comments, blank lines skipped) -> [(t, fields)], refusing bad lines."""
    path = Path(path)
    rows = []
    for line_no, line in enumerate(read_text(path, "timestamp list").splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = text.replace(",", " ").split()
        if len(parts) < min_fields:
            raise DataError(path, f"line {line_no}: expected a timestamp and {min_fields - 1} more field(s), "
                                  f"found {len(parts)}: {text[:60]!r}")
        try:
            stamp = float(parts[0])
        except ValueError:
            raise DataError(path, f"line {line_no}: timestamp {parts[0]!r} is not a number") from None
        if not np.isfinite(stamp):
            raise DataError(path, f"line {line_no}: timestamp is not finite")
        rows.append((stamp, parts[1:]))
    if not rows:
        raise DataError(path, "no entries")
    return rows


def associate(stamps_a: np.ndarray, stamps_b: np.ndarray, max_dt: float) -> list[tuple[int, int]]:
    """Pairs (i, j) of a[i] and b[j] with |a[i]-b[j]| <= max_dt, each index used once, closest pairs first.

    Sorted by i. This is the greedy matching of the TUM benchmark's association tool.
    """
    a = np.asarray(stamps_a, dtype=np.float64)
    b = np.asarray(stamps_b, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        return []
    order = np.argsort(b)
    b_sorted = b[order]
    candidates = []
    for i, t in enumerate(a):
        lo = np.searchsorted(b_sorted, t - max_dt, side="left")
        hi = np.searchsorted(b_sorted, t + max_dt, side="right")
        for k in range(lo, hi):
            candidates.append((abs(b_sorted[k] - t), i, int(order[k])))
    candidates.sort()
    used_a, used_b, pairs = set(), set(), []
    for _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    return sorted(pairs)
