"""The timing models of section 5.4: network time f_net(w, rc) and CRF time f_crf(I, rc), fitted by least squares on
x^i y^j, and checked on held-out settings.

w takes only the checkpoints' values: with two of them w^2 is an exact linear combination of 1 and w, so the
network basis keeps i in {0, 1} (six terms: the same span as one quadratic in rc per width); with one width it is
a quadratic in rc alone. The CRF basis is the full nine terms, fitted on settings with I >= 1; at I = 0 there is no
CRF and f_crf is 0 by definition. Both are fitted by Huber-weighted least squares (a timing disturbed by another
process does not bend the fit); the held-out RMSE is plain.

A CRF run between two network calls slows the second (the CRF's lattice evicts the network's weights and buffers
from the caches: 5-8% in a one-off probe at 120x160 on one core; each fit finds its own value). The network model carries it as one factor,
f_net(w, rc) (1 + crf_slowdown [I > 0]), fitted with the polynomial from samples at I = 0 and I > 0, so settings
without a CRF are not predicted at the slower time (ours; the paper's model has no such term).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semmap.tuning.polynomial import HUBER_K, FitError, PolyFit, fit_polynomial, full_terms, rmse
from semmap.tuning.space import Setting, timing_iterations

HOLDOUT_EVERY = 4  # every 4th timing sample (of each width) is held out of the fit and measures its error


@dataclass
class TimingSample:
    """A setting's measured times (ms, the median over its frames) and how many frames were timed."""

    setting: Setting
    net_ms: float
    crf_ms: float
    frames: int = 1

    def as_dict(self) -> dict:
        return {**self.setting.as_dict(), "net_ms": self.net_ms, "crf_ms": self.crf_ms, "frames": self.frames}

    @classmethod
    def of(cls, d: dict) -> "TimingSample":
        return cls(Setting.of(d), float(d["net_ms"]), float(d["crf_ms"]), int(d.get("frames", 1)))


def net_terms(widths) -> list[tuple[int, int]]:
    """The network basis in (w, rc): i <= 1 with two widths (w^2 is collinear), i = 0 with one."""
    return full_terms(min(len(set(widths)), 2) - 1, 2)


CRF_TERMS = full_terms(2, 2)


def is_heldout(index: int, widths_count: int) -> bool:
    """Whether timing sample `index` is held out: every HOLDOUT_EVERY-th round of the widths (so every width is)."""
    return (int(index) // max(1, int(widths_count))) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1


def min_timing_samples(widths) -> int:
    """The fewest timing samples (in timing_setting's order) whose fit part covers both bases (the CRF's on its
    samples with I >= 1), holds a sample at I = 0 for the CRF's slowdown of the network, and whose held-out part is
    not empty."""
    nw = len(set(widths))
    n = 1
    while True:
        fit = [k for k in range(n) if not is_heldout(k, nw)]
        crf_fit = [k for k in fit if timing_iterations(k, nw) > 0]
        if (len(fit) > len(net_terms(widths)) and len(crf_fit) >= len(CRF_TERMS) and len(crf_fit) < len(fit)
                and n > len(fit)):
            return n
        n += 1


@dataclass
class TimingModel:
    """f_net(w, rc) (1 + crf_slowdown [I > 0]) + f_crf(I, rc) in milliseconds per inference frame."""

    net: PolyFit
    crf: PolyFit
    crf_slowdown: float = 0.0

    def net_ms(self, w, rc, I=0) -> np.ndarray:  # noqa: E741
        on = np.atleast_1d(np.asarray(I)) > 0
        return np.maximum(self.net(w, rc), 0.0) * (1.0 + self.crf_slowdown * on)

    def crf_ms(self, I, rc) -> np.ndarray:  # noqa: E741
        I = np.atleast_1d(np.asarray(I, dtype=np.float64))  # noqa: E741
        return np.where(I > 0, np.maximum(self.crf(I, rc), 0.0), 0.0)

    def predict(self, settings: list[Setting]) -> np.ndarray:
        """Network + CRF milliseconds per inference frame, one per setting."""
        w = np.array([s.w for s in settings])
        rc = np.array([s.rc for s in settings])
        I = np.array([s.I for s in settings])  # noqa: E741
        return self.net_ms(w, rc, I) + self.crf_ms(I, rc)


def huber_loss(residuals: np.ndarray, scale: float) -> float:
    a = np.abs(residuals) / max(scale, 1e-12)
    return float(np.where(a <= HUBER_K, 0.5 * a ** 2, HUBER_K * a - 0.5 * HUBER_K ** 2).sum())


SLOWDOWN_RANGE = (-0.2, 0.5)  # the CRF's slowdown of the network searched over this range (a fraction)


def fit_network(w, rc, on, ms, terms) -> tuple[PolyFit, float]:
    """f(w, rc) and the slowdown d of ms ~ f(w, rc) (1 + d on) that minimise the Huber loss of the residuals (d by a
    search over SLOWDOWN_RANGE, coarse then fine; f by the Huber fit at each d); d = 0 when the samples hold only
    one kind."""
    w, rc, ms = (np.asarray(v, dtype=np.float64) for v in (w, rc, ms))
    on = np.asarray(on, dtype=bool)
    first = fit_polynomial(w, rc, ms, terms, "w", "rc", robust=True)
    if on.all() or not on.any():
        return first, 0.0
    r0 = ms - first(w, rc)
    scale = 1.4826 * float(np.median(np.abs(r0 - np.median(r0)))) or 1e-6 * float(np.abs(ms).max())

    def at(d):
        f = fit_polynomial(w, rc, ms / (1.0 + d * on), terms, "w", "rc", robust=True)
        return huber_loss(ms - f(w, rc) * (1.0 + d * on), scale), d, f

    best = min((at(d) for d in np.arange(SLOWDOWN_RANGE[0], SLOWDOWN_RANGE[1] + 1e-9, 0.01)), key=lambda t: t[0])
    best = min((at(best[1] + d) for d in np.arange(-0.01, 0.0101, 0.001)), key=lambda t: t[0])
    return best[2], float(best[1])


def split(samples: list[TimingSample]) -> tuple[list[TimingSample], list[TimingSample]]:
    """(fit, held out): every HOLDOUT_EVERY-th round of the widths is held out (is_heldout)."""
    nw = len({s.setting.w for s in samples})
    held = [s for k, s in enumerate(samples) if is_heldout(k, nw)]
    fit = [s for k, s in enumerate(samples) if not is_heldout(k, nw)]
    return fit, held


def fit_timing(samples: list[TimingSample], widths) -> tuple[TimingModel, dict]:
    """Fit both models on the fit part of the samples; report (the shape of the paper's Table 2) per model:
    range_ms (of all measured times), rmse_ms (on the held-out samples), fit_rmse_ms, coef, samples, basis."""
    need = min_timing_samples(widths)
    if len(samples) < need:
        raise FitError(f"{len(samples)} timing samples are fewer than the {need} the fit needs "
                       f"({max(len(net_terms(widths)), len(CRF_TERMS))} polynomial terms, plus every "
                       f"{HOLDOUT_EVERY}th round held out to measure the error, and samples with and without a "
                       "CRF): raise tune.timing_samples")
    fit, held = split(samples)

    def arrays(part, x):
        return (np.array([getattr(s.setting, x) for s in part], dtype=np.float64),
                np.array([s.setting.rc for s in part]))

    def net_args(part):
        return (*arrays(part, "w"), np.array([s.setting.I for s in part]))

    net, slowdown = fit_network(*arrays(fit, "w"), [s.setting.I > 0 for s in fit], [s.net_ms for s in fit],
                                net_terms(widths))
    crf_fit = [s for s in fit if s.setting.I > 0]
    crf = fit_polynomial(*arrays(crf_fit, "I"), [s.crf_ms for s in crf_fit], CRF_TERMS, "I", "rc", robust=True)
    model = TimingModel(net, crf, slowdown)
    crf_held = [s for s in held if s.setting.I > 0]

    def block(name, f, part_fit, part_held, measured, args, basis):
        every = [measured(s) for s in samples if name == "net" or s.setting.I > 0]
        return {"range_ms": [float(min(every)), float(max(every))],
                "rmse_ms": rmse(f(*args(part_held)), [measured(s) for s in part_held]),
                "fit_rmse_ms": rmse(f(*args(part_fit)), [measured(s) for s in part_fit]),
                "coef": (net if name == "net" else crf).coefficients(),
                "samples": {"fit": len(part_fit), "heldout": len(part_held)}, "basis": basis, "fit": "Huber-weighted least squares"}

    basis = ("w^i rc^j, i <= 1, j <= 2 (w takes two values: w^2 is collinear with 1 and w)"
             if len(set(widths)) > 1 else "rc^j, j <= 2 (one width)")
    report = {"net": block("net", model.net_ms, fit, held, lambda s: s.net_ms, net_args,
                           f"{basis}, times (1 + crf_slowdown) where a CRF runs (I > 0)"),
              "crf": block("crf", model.crf_ms, crf_fit, crf_held, lambda s: s.crf_ms,
                           lambda part: arrays(part, "I"), "I^i rc^j, i, j <= 2, fitted on I >= 1; 0 at I = 0")}
    report["net"]["crf_slowdown"] = slowdown
    # what a setting with a CRF is predicted as: network + CRF together, whose errors need not be independent (a
    # slower machine slows both), so its held-out error is measured as a whole, not combined from the two
    total = lambda part: model.predict([s.setting for s in part])  # noqa: E731
    measured_total = lambda part: [s.net_ms + s.crf_ms for s in part]  # noqa: E731
    every_total = measured_total([s for s in samples if s.setting.I > 0])
    report["total"] = {"range_ms": [float(min(every_total)), float(max(every_total))],
                       "rmse_ms": rmse(total(crf_held), measured_total(crf_held)),
                       "fit_rmse_ms": rmse(total(crf_fit), measured_total(crf_fit)),
                       "samples": {"fit": len(crf_fit), "heldout": len(crf_held)},
                       "what": "network + CRF per inference frame, settings with I >= 1"}
    return model, report


__all__ = ["CRF_TERMS", "FitError", "TimingModel", "TimingSample", "fit_network", "fit_timing", "is_heldout",
           "min_timing_samples", "net_terms"]
