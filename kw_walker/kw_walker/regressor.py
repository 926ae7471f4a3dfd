"""The estimator's linear regressor of the unlocked dynamics (thesis Eq. 4.2 and 4.4), re-derived.

``W(q, dq, ddq) a = H ddq + C + G``, which is 0 along any unlocked (three-link) motion. The
parameter vector ``a`` (order as the thesis's a1..a9, with L = ls + lt, ls = a1 + b1,
lt = a2 + b2, M = mH + ms + mt)::

    a[0] = ms a1^2 + mt (ls + a2)^2 + M L^2          (H11)
    a[1] = -(mt b2 + ms lt) L                         (H12 / cos(q1 - q2))
    a[2] = -ms b1 L                                   (H13 / cos(q1 - q3))
    a[3] = -(ms a1 + mt (ls + a2) + M L) g            (G1 / sin q1)
    a[4] = mt b2^2 + ms lt^2                          (H22)
    a[5] = ms lt b1                                   (H23 / cos(q2 - q3))
    a[6] = (mt b2 + ms lt) g                          (G2 / sin q2)
    a[7] = ms b1^2                                    (H33)
    a[8] = ms b1 g                                    (G3 / sin q3)

and W's rows, with c_ij = cos(q_i - q_j), s_ij = sin(q_i - q_j) (note the order: the thesis
prints s_ij = sin(q_j - q_i), which flips every velocity-squared sign)::

    [ddq1, c12 ddq2 + s12 dq2^2, c13 ddq3 + s13 dq3^2, sin q1, 0, 0, 0, 0, 0]
    [0, c12 ddq1 - s12 dq1^2, 0, 0, ddq2, c23 ddq3 + s23 dq3^2, sin q2, 0, 0]
    [0, 0, c13 ddq1 - s13 dq1^2, 0, 0, c23 ddq2 - s23 dq2^2, 0, ddq3, sin q3]

The reduced form (Eq. 4.4) fixes ms and b1 so that a[7] and a[8] are known: then
``W[:, :, :7] a[:7] = y`` with ``y = -(W[:, :, 7] a[7] + W[:, :, 8] a[8])`` (only the third row
is non-zero). Symbolic check: :func:`.derivation.derive` asserts ``W a = H ddq + C + G``.
"""
from __future__ import annotations

import numpy as np

from .params import WalkerParams

__all__ = ["PARAMETER_NAMES", "regressor_matrix", "base_parameters", "reduced_regressor", "reduced_parameters"]

PARAMETER_NAMES: tuple[str, ...] = ("H11", "H12", "H13", "G1", "H22", "H23", "G2", "H33", "G3")
"""Short names of the entries of the parameter vector, in order."""


def _as_rows(name: str, v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.ndim == 1:
        v = v[None, :]
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"regressor: {name} must have shape (N, 3) or (3,), got {v.shape}")
    return v


def regressor_matrix(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """W of shape (N, 3, 9) for N samples of angles, rates and accelerations ((N, 3) each)."""
    q, dq, ddq = _as_rows("q", q), _as_rows("dq", dq), _as_rows("ddq", ddq)
    if not (q.shape == dq.shape == ddq.shape):
        raise ValueError(f"regressor: q, dq, ddq must have the same shape, got {q.shape}, {dq.shape}, {ddq.shape}")
    q1, q2, q3 = q.T
    d1, d2, d3 = dq.T
    a1, a2, a3 = ddq.T
    c12, s12 = np.cos(q1 - q2), np.sin(q1 - q2)
    c13, s13 = np.cos(q1 - q3), np.sin(q1 - q3)
    c23, s23 = np.cos(q2 - q3), np.sin(q2 - q3)
    W = np.zeros((q.shape[0], 3, 9))
    W[:, 0, 0] = a1
    W[:, 0, 1] = c12 * a2 + s12 * d2**2
    W[:, 0, 2] = c13 * a3 + s13 * d3**2
    W[:, 0, 3] = np.sin(q1)
    W[:, 1, 1] = c12 * a1 - s12 * d1**2
    W[:, 1, 4] = a2
    W[:, 1, 5] = c23 * a3 + s23 * d3**2
    W[:, 1, 6] = np.sin(q2)
    W[:, 2, 2] = c13 * a1 - s13 * d1**2
    W[:, 2, 5] = c23 * a2 - s23 * d2**2
    W[:, 2, 7] = a3
    W[:, 2, 8] = np.sin(q3)
    return W


def base_parameters(params: WalkerParams) -> np.ndarray:
    """The parameter vector a (9,) of ``params`` (order in the module docstring)."""
    p = params
    ls, lt, L = p.ls, p.lt, p.L
    M = p.mH + p.ms + p.mt
    P = p.mt * p.b2 + p.ms * lt
    return np.array([
        p.ms * p.a1**2 + p.mt * (ls + p.a2) ** 2 + M * L**2,
        -P * L,
        -p.ms * p.b1 * L,
        -(p.ms * p.a1 + p.mt * (ls + p.a2) + M * L) * p.g,
        p.mt * p.b2**2 + p.ms * lt**2,
        p.ms * lt * p.b1,
        P * p.g,
        p.ms * p.b1**2,
        p.ms * p.b1 * p.g,
    ])


def reduced_regressor(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, ms: float, b1: float, g: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4.4: (W7 of shape (N, 3, 7), y of shape (N, 3)) with W7 a[:7] = y, given ms, b1 and g."""
    W = regressor_matrix(q, dq, ddq)
    known = np.array([ms * b1**2, ms * b1 * g])
    y = -(W[:, :, 7:] @ known)
    return W[:, :, :7], y


def reduced_parameters(params: WalkerParams) -> np.ndarray:
    """The unknowns a[:7] of the reduced form."""
    return base_parameters(params)[:7]
