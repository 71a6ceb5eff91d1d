"""Build maps from a stream of observations, timing each map's own work and the shared work it uses."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Iterable

from semmap.observation import Observation


@dataclass
class BuildStats:
    """seconds: report key -> seconds charged to that map; frames: observations integrated."""

    seconds: Counter = field(default_factory=Counter)
    frames: int = 0

    def ms_per_frame(self, key: str) -> float:
        return 1000 * self.seconds[key] / max(1, self.frames)


def build_maps(observations: Iterable[Observation], maps: dict, timer: Callable[[], float] = time.perf_counter,
               stats: BuildStats | None = None) -> BuildStats:
    """Integrate every observation into every map (report key -> map of the map protocol), in order.

    A map is charged its own time plus the whole cost of each shared step it uses (the unprojection, the ray
    cast of its resolution), whichever map computed it first. Nothing is written or printed.
    """
    stats = stats or BuildStats()
    for obs in observations:
        for key, m in maps.items():
            obs.begin_account()
            start = timer()
            m.integrate(obs)
            elapsed = timer() - start
            fresh, shared = obs.end_account()
            stats.seconds[key] += elapsed - fresh + shared
        stats.frames += 1
    return stats
