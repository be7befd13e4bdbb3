"""Closed-form 2×2 linear algebra for the filters and the sensing model.

Every covariance and information matrix in this system is 2×2 (the target moves in the plane). NumPy's general
``linalg`` routines spend ~5 µs per call on dispatch for such a matrix, several times the whole arithmetic; these
closed forms do the same operations in well under a microsecond, which matters at a dozen calls per step.
"""

from __future__ import annotations

import math

import numpy as np


def inv2(M: np.ndarray) -> np.ndarray:
    """Inverse of a 2×2 matrix (raises ZeroDivisionError if singular)."""
    a, b, c, d = M.ravel().tolist()
    det = a * d - b * c
    return np.array([[d / det, -b / det], [-c / det, a / det]])


def solve2(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """x with M x = v for a 2×2 M."""
    a, b, c, d = M.ravel().tolist()
    v0, v1 = v.tolist()
    det = a * d - b * c
    return np.array([(d * v0 - b * v1) / det, (a * v1 - c * v0) / det])


def cholesky2(M: np.ndarray) -> np.ndarray:
    """Lower-triangular L with L Lᵀ = M for a symmetric positive-definite 2×2 M."""
    a, b, _, d = M.ravel().tolist()
    l00 = math.sqrt(a)
    l10 = b / l00
    return np.array([[l00, 0.0], [l10, math.sqrt(d - l10 * l10)]])


def largest_eigenvalue(pxx, pxy, pyy):
    """The larger eigenvalue of the symmetric 2×2 matrix [[pxx, pxy], [pxy, pyy]] (scalars or arrays alike): the
    variance along a covariance ellipse's major axis."""
    return 0.5 * (pxx + pyy) + np.sqrt(0.25 * (pxx - pyy) ** 2 + pxy * pxy)
