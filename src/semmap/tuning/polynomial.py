"""Least squares on the polynomial basis x^i y^j (the timing models of section 5.4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Terms = list[tuple[int, int]]


def full_terms(x_degree: int = 2, y_degree: int = 2) -> Terms:
    """(i, j) for i in 0..x_degree, j in 0..y_degree: the basis x^i y^j."""
    return [(i, j) for i in range(x_degree + 1) for j in range(y_degree + 1)]


def design(x: np.ndarray, y: np.ndarray, terms: Terms) -> np.ndarray:
    """The design matrix (N, len(terms)) of x^i y^j."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return np.stack([x ** i * y ** j for i, j in terms], axis=1)


def term_name(term: tuple[int, int], x: str, y: str) -> str:
    i, j = term
    parts = [f"{v}^{p}" if p > 1 else v for v, p in ((x, i), (y, j)) if p]
    return " ".join(parts) or "1"


class FitError(ValueError):
    """The samples cannot determine the polynomial (too few, or not spanning its terms)."""


@dataclass
class PolyFit:
    """z ~ sum_k coef[k] x^i_k y^j_k; x_name, y_name name the variables in reports."""

    terms: Terms
    coef: np.ndarray
    x_name: str = "x"
    y_name: str = "y"

    def __call__(self, x, y) -> np.ndarray:
        return design(np.atleast_1d(x), np.atleast_1d(y), self.terms) @ self.coef

    def coefficients(self) -> dict[str, float]:
        return {term_name(t, self.x_name, self.y_name): float(c) for t, c in zip(self.terms, self.coef)}


HUBER_K = 1.345  # Huber's constant: 95% efficiency on Gaussian noise


def fit_polynomial(x, y, z, terms: Terms, x_name: str = "x", y_name: str = "y", robust: bool = False,
                   iterations: int = 50) -> PolyFit:
    """Least-squares coefficients of z on the basis; FitError when the samples are fewer than the terms or do not
    span them (for example a variable that takes fewer distinct values than its degree + 1).

    robust: Huber-weighted least squares (iteratively reweighted, the residuals' scale from their median absolute
    deviation), so a sample disturbed by another process on the machine does not bend the fit; on clean samples
    it equals plain least squares."""
    A = design(x, y, terms)
    z = np.asarray(z, dtype=np.float64)
    if A.shape[0] < len(terms):
        raise FitError(f"{A.shape[0]} samples cannot fit {len(terms)} polynomial terms")
    scale = np.abs(A).max(axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    coef, _, rank, _ = np.linalg.lstsq(As, z, rcond=None)
    if rank < len(terms):
        raise FitError(f"the samples span only {rank} of the {len(terms)} polynomial terms "
                       f"({', '.join(term_name(t, x_name, y_name) for t in terms)})")
    for _ in range(iterations if robust else 0):
        r = z - As @ coef
        sigma = 1.4826 * np.median(np.abs(r - np.median(r)))
        if sigma <= 1e-12 * max(1.0, float(np.abs(z).max())):
            break
        a = np.abs(r)
        w = np.where(a <= HUBER_K * sigma, 1.0, HUBER_K * sigma / np.maximum(a, 1e-300))
        sw = np.sqrt(w)
        new = np.linalg.lstsq(As * sw[:, None], z * sw, rcond=None)[0]
        if np.allclose(new, coef, rtol=1e-10, atol=1e-12):
            coef = new
            break
        coef = new
    return PolyFit(list(terms), coef / scale, x_name, y_name)


def rmse(predicted, measured) -> float:
    d = np.asarray(predicted, dtype=np.float64) - np.asarray(measured, dtype=np.float64)
    return float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan")
