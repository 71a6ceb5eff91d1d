"""The accuracy model of section 5.3: the mean overall and per-class accuracy of the single-view map per (w, I),
with standard errors, and how much r and c tell about accuracy once (w, I) is known (conditional mutual
information, scikit-learn's nearest-neighbour estimator).

The paper found r and c uninformative given (w, I) on ScanNet and used the per-cell mean (`mean`). Where they do
tell (smaller inputs, crops that keep the harder centre of a room), `additive` adds one shared linear term in r and
one in c to the cell means. `auto` takes the additive model only when those terms explain significantly more
(the F-test of the nested models at p < 0.05)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from semmap.tuning.space import Setting, cells

TARGETS = {"overall": "overall_acc", "per_class": "class_acc"}


@dataclass
class AccuracySample:
    """One setting scored on random frames: the single-view map's overall and mean per-class accuracy there."""

    index: int
    setting: Setting
    overall_acc: float
    class_acc: float
    frames: list[str] = field(default_factory=list)
    points: int = 0

    def as_dict(self) -> dict:
        return {"index": self.index, **self.setting.as_dict(), "overall_acc": self.overall_acc,
                "class_acc": self.class_acc, "frames": list(self.frames), "points": self.points}

    @classmethod
    def of(cls, d: dict) -> "AccuracySample":
        return cls(int(d["index"]), Setting.of(d), float(d["overall_acc"]), float(d["class_acc"]),
                   list(d.get("frames", [])), int(d.get("points", 0)))


def mean_se(values) -> tuple[float, float]:
    """Mean and standard error (sample std / sqrt n) of the finite values; SE NaN with fewer than two."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan


@dataclass
class AccuracyModel:
    """cell (w, I) -> {'overall', 'overall_se', 'per_class', 'per_class_se', 'n'} (fractions)."""

    table: dict

    def predict(self, setting: Setting, target: str = "overall") -> float:
        cell = self.table.get((float(setting.w), int(setting.I)))
        return math.nan if cell is None else cell[target]

    def se(self, setting: Setting, target: str = "overall") -> float:
        cell = self.table.get((float(setting.w), int(setting.I)))
        return math.nan if cell is None else cell[f"{target}_se"]

    def rows(self) -> list[dict]:
        return [{"w": w, "I": i, **cell} for (w, i), cell in sorted(self.table.items())]


def fit_accuracy(samples: list[AccuracySample], widths) -> AccuracyModel:
    """The empirical mean and standard error per (w, I) cell (cells without samples are left out)."""
    table = {}
    for w, i in cells(widths):
        mine = [s for s in samples if s.setting.w == w and s.setting.I == i]
        if not mine:
            continue
        entry = {"n": len(mine)}
        for target, attr in TARGETS.items():
            entry[target], entry[f"{target}_se"] = mean_se(getattr(s, attr) for s in mine)
        table[(w, i)] = entry
    return AccuracyModel(table)


KINDS = ("mean", "additive")


@dataclass
class AdditiveModel:
    """acc ~ m(w, I) + b_r (r - r0) + b_c (c - c0), least squares over all samples, per target; se() is the
    standard error of the fitted mean at a setting (sigma sqrt(x' (X'X)^-1 x))."""

    keys: list
    r0: float
    c0: float
    beta: dict
    cov: dict

    def row(self, setting: Setting) -> np.ndarray | None:
        key = (float(setting.w), int(setting.I))
        if key not in self.keys:
            return None
        x = np.zeros(len(self.keys) + 2)
        x[self.keys.index(key)] = 1.0
        x[-2:] = (setting.r - self.r0, setting.c - self.c0)
        return x

    def predict(self, setting: Setting, target: str = "overall") -> float:
        x = self.row(setting)
        return math.nan if x is None else float(x @ self.beta[target])

    def se(self, setting: Setting, target: str = "overall") -> float:
        x = self.row(setting)
        return math.nan if x is None else float(math.sqrt(max(x @ self.cov[target] @ x, 0.0)))

    def slopes(self) -> dict:
        return {t: {"r": float(b[-2]), "c": float(b[-1])} for t, b in self.beta.items()}


def design(samples: list[AccuracySample], keys: list, kind: str, r0: float = 0.0, c0: float = 0.0) -> np.ndarray:
    """Cell indicators (and for `additive` r - r0, c - c0), one row per sample."""
    X = np.zeros((len(samples), len(keys) + (2 if kind == "additive" else 0)))
    for n, s in enumerate(samples):
        X[n, keys.index((s.setting.w, s.setting.I))] = 1.0
        if kind == "additive":
            X[n, -2:] = (s.setting.r - r0, s.setting.c - c0)
    return X


def fit_additive(samples: list[AccuracySample]) -> AdditiveModel | None:
    """The additive model, or None when the samples cannot determine it (no more samples than parameters)."""
    keys = sorted({(s.setting.w, s.setting.I) for s in samples})
    r0 = float(np.mean([s.setting.r for s in samples])) if samples else 0.0
    c0 = float(np.mean([s.setting.c for s in samples])) if samples else 0.0
    X = design(samples, keys, "additive", r0, c0)
    if X.shape[0] <= X.shape[1] or np.linalg.matrix_rank(X) < X.shape[1]:
        return None
    inv = np.linalg.inv(X.T @ X)
    beta, cov = {}, {}
    for target, attr in TARGETS.items():
        y = np.array([getattr(s, attr) for s in samples])
        b = inv @ X.T @ y
        sigma2 = float(((y - X @ b) ** 2).sum() / (X.shape[0] - X.shape[1]))
        beta[target], cov[target] = b, inv * sigma2
    return AdditiveModel(keys, r0, c0, beta, cov)


def loo_rmse(samples: list[AccuracySample], kind: str, target: str) -> float:
    """Leave-one-out RMSE of a model on the samples (closed form for least squares: e_i / (1 - h_ii)); samples
    alone in their cell cannot be left out and are skipped."""
    keys = sorted({(s.setting.w, s.setting.I) for s in samples})
    if not samples:
        return math.nan
    r0 = float(np.mean([s.setting.r for s in samples]))
    c0 = float(np.mean([s.setting.c for s in samples]))
    X = design(samples, keys, kind, r0, c0)
    y = np.array([getattr(s, TARGETS[target]) for s in samples])
    inv = np.linalg.pinv(X.T @ X)
    h = np.einsum("ij,jk,ik->i", X, inv, X)
    e = y - X @ (inv @ X.T @ y)
    ok = h < 1 - 1e-9
    return float(np.sqrt(np.mean((e[ok] / (1 - h[ok])) ** 2))) if ok.any() else math.nan


def residual_sum(samples: list[AccuracySample], kind: str, target: str) -> tuple[float, int]:
    """(residual sum of squares, parameters) of a model's least-squares fit to the samples."""
    keys = sorted({(s.setting.w, s.setting.I) for s in samples})
    r0 = float(np.mean([s.setting.r for s in samples]))
    c0 = float(np.mean([s.setting.c for s in samples]))
    X = design(samples, keys, kind, r0, c0)
    y = np.array([getattr(s, TARGETS[target]) for s in samples])
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    return float(((y - X @ beta) ** 2).sum()), X.shape[1]


def f_test(samples: list[AccuracySample], target: str) -> dict:
    """Does adding r and c to the cell means explain significantly more (the F-test of the nested linear models)?"""
    from scipy.stats import f as f_distribution

    if not samples:
        return {"F": math.nan, "p": math.nan}
    rss_mean, p_mean = residual_sum(samples, "mean", target)
    rss_add, p_add = residual_sum(samples, "additive", target)
    dof = len(samples) - p_add
    if dof <= 0 or rss_add <= 0:
        return {"F": math.nan, "p": math.nan}
    F = ((rss_mean - rss_add) / (p_add - p_mean)) / (rss_add / dof)
    return {"F": float(F), "p": float(f_distribution.sf(F, p_add - p_mean, dof))}


SIGNIFICANCE = 0.05  # auto keeps the paper's per-cell means unless r and c add significantly more (F-test)


def choose_accuracy_model(samples: list[AccuracySample], widths, kind: str, objective: str):
    """(the model used for predictions, what was compared): `mean` (the paper's), `additive`, or `auto`: additive
    when r and c explain significantly more of the objective's variance within the cells (F-test at p < 0.05),
    else the paper's means. Leave-one-out errors of both are reported beside."""
    mean = fit_accuracy(samples, widths)
    additive = fit_additive(samples)
    loo = {k: {t: loo_rmse(samples, k, t) for t in TARGETS} for k in KINDS}
    tests = {t: f_test(samples, t) for t in TARGETS}
    if kind == "auto":
        p = tests[objective]["p"]
        kind = "additive" if additive is not None and math.isfinite(p) and p < SIGNIFICANCE else "mean"
    if kind == "additive" and additive is None:
        raise ValueError(f"the additive accuracy model needs more samples than its {len(cells(widths)) + 2} "
                         "parameters: raise tune.accuracy_samples or use tune.accuracy_model=mean")
    model = additive if kind == "additive" else mean
    info = {"kind": kind, "loo_rmse": loo, "f_test": tests, "significance": SIGNIFICANCE,
            "slopes": additive.slopes() if additive is not None else None}
    return model, info


def conditional_mi(samples: list[AccuracySample], seed: int = 0, neighbours: int = 3) -> dict:
    """I(accuracy; x | w, I) for x in r, c, rc (keys 'r', 'c', 'rc'): scikit-learn's mutual_info_regression (nats)
    within each (w, I) cell of at least neighbours + 2 samples, averaged with the cells' sample counts as weights.
    For scale, the same estimator's I(accuracy; I | w) ('I_given_w': the CRF iterations, which the model uses)."""
    from sklearn.feature_selection import mutual_info_regression

    groups: dict = {}
    for s in samples:
        groups.setdefault((s.setting.w, s.setting.I), []).append(s)
    usable = {k: g for k, g in groups.items() if len(g) >= neighbours + 2}
    out = {"method": "sklearn mutual_info_regression (k-NN, k=%d), nats, per (w, I) cell, weighted by its "
                     "samples" % neighbours, "cells": len(usable), "samples": sum(len(g) for g in usable.values())}
    for target, attr in TARGETS.items():
        y_all = {k: np.array([getattr(s, attr) for s in g]) for k, g in usable.items()}
        block = {}
        for feature in ("r", "c", "rc"):
            total, weight = 0.0, 0
            for k, g in usable.items():
                X = np.array([[getattr(s.setting, feature)] for s in g])
                y = y_all[k]
                if np.ptp(y) == 0:
                    mi = 0.0
                else:
                    mi = float(mutual_info_regression(X, y, n_neighbors=neighbours, random_state=seed)[0])
                total += mi * len(g)
                weight += len(g)
            block[feature] = total / weight if weight else math.nan
        ref_total, ref_weight = 0.0, 0
        for w in sorted({s.setting.w for s in samples}):
            mine = [s for s in samples if s.setting.w == w]
            counts = [sum(s.setting.I == i for s in mine) for i in {s.setting.I for s in mine}]
            if len(counts) < 2 or min(counts) < 2 or len(mine) < neighbours + 2:
                continue  # the estimator needs two or more samples of each value of I
            X = np.array([[s.setting.I] for s in mine])
            y = np.array([getattr(s, attr) for s in mine])
            mi = 0.0 if np.ptp(y) == 0 else float(mutual_info_regression(X, y, discrete_features=True,
                                                                          n_neighbors=neighbours, random_state=seed)[0])
            ref_total += mi * len(mine)
            ref_weight += len(mine)
        block["I_given_w"] = ref_total / ref_weight if ref_weight else math.nan
        out[target] = block
    return out
