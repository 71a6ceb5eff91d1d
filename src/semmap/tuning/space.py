"""The trade-off parameters of section 5.1 and how the tuner samples them."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from semmap.errors import ConfigError

MIN_AREA = 0.469       # r and c lie in [MIN_AREA, 1] and r * c >= MIN_AREA (the paper's training crops, 224 of 480)
ITERATIONS = tuple(range(6))  # CRF mean-field iterations I


@dataclass(frozen=True)
class Setting:
    """w: width multiplier; r: rescale; c: crop (fraction of each side); s: keyframe skip; I: CRF iterations."""

    w: float
    r: float
    c: float
    s: int = 1
    I: int = 0  # noqa: E741 - the paper's name

    @property
    def rc(self) -> float:
        return self.r * self.c

    def as_dict(self) -> dict:
        return {"w": self.w, "r": self.r, "c": self.c, "s": self.s, "I": self.I}

    @classmethod
    def of(cls, d: dict) -> "Setting":
        return cls(float(d["w"]), float(d["r"]), float(d["c"]), int(d.get("s", 1)), int(d.get("I", 0)))


def check_setting(s: Setting) -> None:
    """Refuse a setting outside the space (r, c in [MIN_AREA, 1], r c >= MIN_AREA, s >= 1, I in 0..5)."""
    problems = [name for name, ok in (("r", MIN_AREA <= s.r <= 1), ("c", MIN_AREA <= s.c <= 1),
                                      ("r*c", s.rc >= MIN_AREA - 1e-12), ("s", s.s >= 1), ("I", s.I in ITERATIONS))
                if not ok]
    if problems:
        raise ConfigError(f"setting {asdict(s)} is outside the tuning space ({', '.join(problems)}): r and c lie in "
                          f"[{MIN_AREA}, 1] with r*c >= {MIN_AREA}, s >= 1, I in 0..5")


def sample_rc(rng: np.random.Generator) -> tuple[float, float]:
    """r and c uniform in [MIN_AREA, 1], rejecting r * c < MIN_AREA (the paper's sampling)."""
    while True:
        r, c = rng.uniform(MIN_AREA, 1.0, size=2)
        if r * c >= MIN_AREA:
            return float(r), float(c)


def sample_rng(seed: int, index: int, stream: str) -> np.random.Generator:
    """The generator of sample `index` of a stream: the same whichever shard draws it."""
    return np.random.default_rng([int(seed), sum(map(ord, stream)), int(index)])


def cells(widths: list[float]) -> list[tuple[float, int]]:
    """The (w, I) combinations the accuracy model estimates, in order (12 for two widths)."""
    return [(float(w), i) for w in sorted(widths) for i in ITERATIONS]


def accuracy_setting(index: int, widths: list[float], seed: int) -> Setting:
    """Accuracy sample `index`: (w, I) in turn over the cells so each is sampled equally, r and c at random."""
    w, i = cells(widths)[index % len(cells(widths))]
    r, c = sample_rc(sample_rng(seed, index, "accuracy"))
    return Setting(w, r, c, 1, i)


def timing_iterations(index: int, widths_count: int) -> int:
    """The CRF iterations of timing sample `index`: 0..5 in turn for each width, the cycle shifted by one every
    full round so that every I (0 included: the network alone, without a CRF between its calls) also falls among
    the held-out samples (every 4th)."""
    k = int(index) // max(1, int(widths_count))
    return (k + k // len(ITERATIONS)) % len(ITERATIONS)


def timing_setting(index: int, count: int, widths: list[float], seed: int) -> Setting:
    """Timing sample `index` of `count`: w in turn, I in turn over 0..5 (timing_iterations; at I = 0 there is no
    CRF and its time is 0 by definition, and the network runs without a CRF between its calls, which makes it
    faster), r * c stratified over [MIN_AREA, 1] (one of `count` strata, in random order, so every width spans the
    range the models are used on), then r uniform where c = rc / r stays in the space."""
    rng = sample_rng(seed, index, "timing")
    stratum = int(sample_rng(seed, 0, "timing strata").permutation(int(count))[index])
    rc = MIN_AREA + (1.0 - MIN_AREA) * (stratum + float(rng.uniform())) / int(count)
    r = float(rng.uniform(max(MIN_AREA, rc), min(1.0, rc / MIN_AREA)))
    w = float(sorted(widths)[index % len(widths)])
    return Setting(w, r, min(1.0, rc / r), 1, timing_iterations(index, len(widths)))


def candidate_settings(count: int, widths: list[float], max_skip: int, seed: int) -> list[Setting]:
    """`count` settings drawn from the joint space for the front: w, I and s (1..max_skip) uniform, r and c as above."""
    rng = sample_rng(seed, 0, "candidates")
    out = []
    for _ in range(int(count)):
        r, c = sample_rc(rng)
        out.append(Setting(float(widths[int(rng.integers(len(widths)))]), r, c, int(rng.integers(1, max_skip + 1)),
                           int(rng.integers(0, 6))))
    return out


def parse_shard(text: str | None) -> tuple[int, int]:
    """'i/n' -> (i, n) with 0 <= i < n; None -> (0, 1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ConfigError(f"tune.shard={text}: must be i/n (this run's shard i of n, 0 <= i < n), e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise ConfigError(f"tune.shard={text}: must be i/n with 0 <= i < n, e.g. 0/4")
    return i, n


def shard_indices(count: int, shard: tuple[int, int]) -> list[int]:
    """The sample indices of one shard (i, n) of `count`: i, i + n, i + 2n, ..."""
    i, n = shard
    return list(range(i, int(count), n))
