"""Random search over the CRF kernel parameters: what is sampled and how (the scoring lives with the task)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch

from semmap.errors import ConfigError

PARAMS = ("gaussian_sxy", "gaussian_compat", "bilateral_sxy", "bilateral_srgb", "bilateral_compat")


def check_ranges(ranges: dict) -> dict[str, tuple[float, float]]:
    """{param: [low, high]} with 0 < low <= high for each of PARAMS (unlisted ones stay fixed)."""
    if not isinstance(ranges, Mapping):
        raise ConfigError(f"crf.search.ranges must map CRF parameters to [low, high], got {ranges!r}")
    out = {}
    for name, bounds in ranges.items():
        if name not in PARAMS:
            raise ConfigError(f"crf.search.ranges.{name}: not a CRF parameter; known: {', '.join(PARAMS)}")
        shown = list(bounds) if isinstance(bounds, Sequence) and not isinstance(bounds, str) else bounds
        try:
            lo, hi = (float(v) for v in shown)
        except (TypeError, ValueError):  # not a pair of numbers: a scalar, null, three values, text
            lo = hi = math.nan
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ConfigError(f"crf.search.ranges.{name} must be [low, high] with 0 < low <= high, got {shown!r}")
        out[name] = (lo, hi)
    if not out:
        raise ConfigError("crf.search.ranges names no parameter to search")
    return out


def sample_params(ranges: dict[str, tuple[float, float]], generator: torch.Generator) -> dict[str, float]:
    """One draw: each parameter log-uniform in its [low, high] (widths and weights are scale parameters)."""
    draw = torch.rand(len(ranges), generator=generator, dtype=torch.float64).tolist()
    return {name: math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
            for u, (name, (lo, hi)) in zip(draw, ranges.items())}


def candidates(start: dict[str, float], ranges: dict[str, tuple[float, float]], samples: int,
               seed: int = 0) -> list[dict[str, float]]:
    """The parameters to try: `start` first (so the search never ends worse than it began), then `samples`
    random draws, each a copy of `start` with the ranged parameters replaced."""
    if isinstance(samples, bool) or not isinstance(samples, (int, float)) or int(samples) != samples or samples < 1:
        raise ConfigError(f"crf.search.samples must be a whole number >= 1, got {samples}")
    generator = torch.Generator().manual_seed(int(seed))
    return [dict(start)] + [{**start, **sample_params(ranges, generator)} for _ in range(int(samples))]
