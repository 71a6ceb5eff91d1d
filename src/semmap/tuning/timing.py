"""The timing models of section 5.4: network time f_net(w, rc) and CRF time f_crf(I, rc), fitted by least squares on
x^i y^j, and checked on held-out settings.

w takes only the checkpoints' values: with two of them w^2 is an exact linear combination of 1 and w, so the
network basis keeps i in {0, 1} (six terms: the same span as one quadratic in rc per width); with one width it is
a quadratic in rc alone. The CRF basis is the full nine terms, fitted on settings with I >= 1; at I = 0 there is no
CRF and f_crf is 0 by definition. Both are fitted by Huber-weighted least squares (a timing disturbed by another
process does not bend the fit); the held-out RMSE is plain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semmap.tuning.polynomial import FitError, PolyFit, fit_polynomial, full_terms, rmse
from semmap.tuning.space import Setting

HOLDOUT_EVERY = 4  # every 4th timing sample is held out of the fit and measures its error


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


def min_timing_samples(widths) -> int:
    """The fewest timing samples whose fit part (all but every HOLDOUT_EVERY-th) covers the larger basis."""
    terms = max(len(net_terms(widths)), len(CRF_TERMS))
    n = terms
    while n - n // HOLDOUT_EVERY < terms or n // HOLDOUT_EVERY < 1:
        n += 1
    return n


@dataclass
class TimingModel:
    """f_net(w, rc) + f_crf(I, rc) in milliseconds per inference frame."""

    net: PolyFit
    crf: PolyFit

    def net_ms(self, w, rc) -> np.ndarray:
        return np.maximum(self.net(w, rc), 0.0)

    def crf_ms(self, I, rc) -> np.ndarray:  # noqa: E741
        I = np.atleast_1d(np.asarray(I, dtype=np.float64))  # noqa: E741
        return np.where(I > 0, np.maximum(self.crf(I, rc), 0.0), 0.0)

    def predict(self, settings: list[Setting]) -> np.ndarray:
        """Network + CRF milliseconds per inference frame, one per setting."""
        w = np.array([s.w for s in settings])
        rc = np.array([s.rc for s in settings])
        I = np.array([s.I for s in settings])  # noqa: E741
        return self.net_ms(w, rc) + self.crf_ms(I, rc)


def split(samples: list[TimingSample]) -> tuple[list[TimingSample], list[TimingSample]]:
    """(fit, held out): every HOLDOUT_EVERY-th sample is held out."""
    held = [s for k, s in enumerate(samples) if k % HOLDOUT_EVERY == HOLDOUT_EVERY - 1]
    fit = [s for k, s in enumerate(samples) if k % HOLDOUT_EVERY != HOLDOUT_EVERY - 1]
    return fit, held


def fit_timing(samples: list[TimingSample], widths) -> tuple[TimingModel, dict]:
    """Fit both models on the fit part of the samples; report (the shape of the paper's Table 2) per model:
    range_ms (of all measured times), rmse_ms (on the held-out samples), fit_rmse_ms, coef, samples, basis."""
    need = min_timing_samples(widths)
    if len(samples) < need:
        raise FitError(f"{len(samples)} timing samples are fewer than the {need} the fit needs "
                       f"({max(len(net_terms(widths)), len(CRF_TERMS))} polynomial terms, plus every "
                       f"{HOLDOUT_EVERY}th sample held out to measure the error): raise tune.timing_samples")
    fit, held = split(samples)

    def arrays(part, x):
        return (np.array([getattr(s.setting, x) for s in part], dtype=np.float64),
                np.array([s.setting.rc for s in part]))

    net = fit_polynomial(*arrays(fit, "w"), [s.net_ms for s in fit], net_terms(widths), "w", "rc", robust=True)
    crf_fit = [s for s in fit if s.setting.I > 0]
    crf = fit_polynomial(*arrays(crf_fit, "I"), [s.crf_ms for s in crf_fit], CRF_TERMS, "I", "rc", robust=True)
    model = TimingModel(net, crf)
    crf_held = [s for s in held if s.setting.I > 0]

    def block(name, f, part_fit, part_held, measured, x, basis):
        every = [measured(s) for s in samples if name == "net" or s.setting.I > 0]
        return {"range_ms": [float(min(every)), float(max(every))],
                "rmse_ms": rmse(f(*arrays(part_held, x)), [measured(s) for s in part_held]),
                "fit_rmse_ms": rmse(f(*arrays(part_fit, x)), [measured(s) for s in part_fit]),
                "coef": (net if name == "net" else crf).coefficients(),
                "samples": {"fit": len(part_fit), "heldout": len(part_held)}, "basis": basis, "fit": "Huber-weighted least squares"}

    report = {"net": block("net", model.net_ms, fit, held, lambda s: s.net_ms, "w",
                           "w^i rc^j, i <= 1, j <= 2 (w takes two values: w^2 is collinear with 1 and w)"
                           if len(set(widths)) > 1 else "rc^j, j <= 2 (one width)"),
              "crf": block("crf", model.crf_ms, crf_fit, crf_held, lambda s: s.crf_ms, "I",
                           "I^i rc^j, i, j <= 2, fitted on I >= 1; 0 at I = 0")}
    return model, report


__all__ = ["CRF_TERMS", "FitError", "TimingModel", "TimingSample", "fit_timing", "min_timing_samples", "net_terms"]
