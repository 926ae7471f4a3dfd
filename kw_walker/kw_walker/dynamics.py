"""Compiled (numba) kernels of the model: equations of motion, collision maps, guards, energies.

The closed forms below are the ones :mod:`.derivation` produces (tests compare them at random
states). Conventions: ``y = (q1, q2, q3, dq1, dq2, dq3)``; in a locked phase ``q3 = q2`` and
``dq3 = dq2``; ``p`` is ``WalkerParams.as_array()`` = (a1, b1, a2, b2, mH, mt, ms, g, slope);
positions are relative to the stance foot, x horizontal towards downhill, y up.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._layout import (
    CAPPED, FALLEN, K_CSLOPE, K_G1, K_H11, K_H22L, K_H22U, K_H33, K_L, K_LS, K_LT, K_P2G, K_P2L, K_PG, K_PL, K_SBG,
    K_SBL, K_SBLT, K_SLOPE, LOCKED, N_CONST, UNLOCKED,
)

__all__ = [
    "UNLOCKED", "LOCKED", "FALLEN", "CAPPED",
    "constants", "accel_unlocked", "accel_locked", "rhs", "mass_matrix", "bias_unlocked",
    "bias_locked", "point_kinematics", "kinetic_energy", "potential_energy", "knee_strike",
    "heel_strike", "foot_height", "foot_height_rate", "foot_state", "foot_ahead", "angular_momenta_knee",
    "angular_momenta_heel",
]


@njit(cache=True)
def constants(p: np.ndarray) -> np.ndarray:
    """The parameter groups the kernels use (a 16-vector, see the K_* indices)."""
    a1, b1, a2, b2, mH, mt, ms, g, slope = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    ls = a1 + b1
    lt = a2 + b2
    L = ls + lt
    M = mH + ms + mt
    P = mt * b2 + ms * lt  # first moment of the swing leg's thigh and shank masses about the hip (knee free)
    P2 = mt * b2 + ms * (lt + b1)  # the same with the knee locked
    k = np.empty(N_CONST)
    k[K_H11] = ms * a1 * a1 + mt * (ls + a2) ** 2 + M * L * L
    k[K_PL] = P * L
    k[K_SBL] = ms * b1 * L
    k[K_H22U] = mt * b2 * b2 + ms * lt * lt
    k[K_SBLT] = ms * b1 * lt
    k[K_H33] = ms * b1 * b1
    k[K_G1] = (ms * a1 + mt * (ls + a2) + M * L) * g
    k[K_PG] = P * g
    k[K_SBG] = ms * b1 * g
    k[K_P2L] = P2 * L
    k[K_H22L] = mt * b2 * b2 + ms * (lt + b1) ** 2
    k[K_P2G] = P2 * g
    k[K_L] = L
    k[K_LS] = ls
    k[K_LT] = lt
    k[K_SLOPE] = slope
    k[K_CSLOPE] = math.cos(slope)
    return k


@njit(cache=True)
def mass_matrix(phase: int, q: np.ndarray, k: np.ndarray) -> np.ndarray:
    """H(q): 3x3 (unlocked) or 2x2 (locked)."""
    c12 = math.cos(q[0] - q[1])
    if phase == UNLOCKED:
        c13 = math.cos(q[0] - q[2])
        c23 = math.cos(q[1] - q[2])
        H = np.empty((3, 3))
        H[0, 0] = k[K_H11]
        H[0, 1] = H[1, 0] = -k[K_PL] * c12
        H[0, 2] = H[2, 0] = -k[K_SBL] * c13
        H[1, 1] = k[K_H22U]
        H[1, 2] = H[2, 1] = k[K_SBLT] * c23
        H[2, 2] = k[K_H33]
        return H
    H = np.empty((2, 2))
    H[0, 0] = k[K_H11]
    H[0, 1] = H[1, 0] = -k[K_P2L] * c12
    H[1, 1] = k[K_H22L]
    return H


@njit(cache=True)
def bias_unlocked(q: np.ndarray, dq: np.ndarray, k: np.ndarray) -> np.ndarray:
    """C(q, dq) + G(q) of the unlocked phase (3-vector)."""
    s12 = math.sin(q[0] - q[1])
    s13 = math.sin(q[0] - q[2])
    s23 = math.sin(q[1] - q[2])
    w1, w2, w3 = dq[0] * dq[0], dq[1] * dq[1], dq[2] * dq[2]
    out = np.empty(3)
    out[0] = -k[K_PL] * s12 * w2 - k[K_SBL] * s13 * w3 - k[K_G1] * math.sin(q[0])
    out[1] = k[K_PL] * s12 * w1 + k[K_SBLT] * s23 * w3 + k[K_PG] * math.sin(q[1])
    out[2] = k[K_SBL] * s13 * w1 - k[K_SBLT] * s23 * w2 + k[K_SBG] * math.sin(q[2])
    return out


@njit(cache=True)
def bias_locked(q: np.ndarray, dq: np.ndarray, k: np.ndarray) -> np.ndarray:
    """C(q, dq) + G(q) of the locked phase (2-vector)."""
    s12 = math.sin(q[0] - q[1])
    out = np.empty(2)
    out[0] = -k[K_P2L] * s12 * dq[1] * dq[1] - k[K_G1] * math.sin(q[0])
    out[1] = k[K_P2L] * s12 * dq[0] * dq[0] + k[K_P2G] * math.sin(q[1])
    return out


@njit(cache=True)
def accel_unlocked(y: np.ndarray, k: np.ndarray, out: np.ndarray) -> None:
    """ddq of the unlocked phase into out[0:3] (H ddq = -(C + G), solved by Cramer's rule).

    The sines and cosines of the differences come from those of the angles: three sincos calls
    (LLVM pairs a sine and cosine of one argument) instead of three sincos and three sines, the
    evaluation's largest cost.
    """
    d1, d2, d3 = y[3], y[4], y[5]
    sn1, cs1 = math.sin(y[0]), math.cos(y[0])
    sn2, cs2 = math.sin(y[1]), math.cos(y[1])
    sn3, cs3 = math.sin(y[2]), math.cos(y[2])
    s12, c12 = sn1 * cs2 - cs1 * sn2, cs1 * cs2 + sn1 * sn2
    s13, c13 = sn1 * cs3 - cs1 * sn3, cs1 * cs3 + sn1 * sn3
    s23, c23 = sn2 * cs3 - cs2 * sn3, cs2 * cs3 + sn2 * sn3
    h11 = k[K_H11]
    h12 = -k[K_PL] * c12
    h13 = -k[K_SBL] * c13
    h22 = k[K_H22U]
    h23 = k[K_SBLT] * c23
    h33 = k[K_H33]
    w1, w2, w3 = d1 * d1, d2 * d2, d3 * d3
    r1 = k[K_PL] * s12 * w2 + k[K_SBL] * s13 * w3 + k[K_G1] * sn1
    r2 = -k[K_PL] * s12 * w1 - k[K_SBLT] * s23 * w3 - k[K_PG] * sn2
    r3 = -k[K_SBL] * s13 * w1 + k[K_SBLT] * s23 * w2 - k[K_SBG] * sn3
    m11 = h22 * h33 - h23 * h23
    m12 = h13 * h23 - h12 * h33
    m13 = h12 * h23 - h13 * h22
    m22 = h11 * h33 - h13 * h13
    m23 = h12 * h13 - h11 * h23
    m33 = h11 * h22 - h12 * h12
    inv = 1.0 / (h11 * m11 + h12 * m12 + h13 * m13)
    out[0] = (m11 * r1 + m12 * r2 + m13 * r3) * inv
    out[1] = (m12 * r1 + m22 * r2 + m23 * r3) * inv
    out[2] = (m13 * r1 + m23 * r2 + m33 * r3) * inv


@njit(cache=True)
def accel_locked(y: np.ndarray, k: np.ndarray, out: np.ndarray) -> None:
    """ddq of the locked phase into out[0:3] (ddq3 = ddq2); the difference's sine and cosine from
    the angles' (two sincos calls instead of three)."""
    d1, d2 = y[3], y[4]
    sn1, cs1 = math.sin(y[0]), math.cos(y[0])
    sn2, cs2 = math.sin(y[1]), math.cos(y[1])
    s12, c12 = sn1 * cs2 - cs1 * sn2, cs1 * cs2 + sn1 * sn2
    h11 = k[K_H11]
    h12 = -k[K_P2L] * c12
    h22 = k[K_H22L]
    r1 = k[K_P2L] * s12 * d2 * d2 + k[K_G1] * sn1
    r2 = -k[K_P2L] * s12 * d1 * d1 - k[K_P2G] * sn2
    inv = 1.0 / (h11 * h22 - h12 * h12)
    out[0] = (h22 * r1 - h12 * r2) * inv
    out[1] = (h11 * r2 - h12 * r1) * inv
    out[2] = out[1]


@njit(cache=True)
def rhs(phase: int, y: np.ndarray, k: np.ndarray, dy: np.ndarray) -> None:
    """dy/dt of the state y in the given phase (CAPPED moves like LOCKED)."""
    dy[0] = y[3]
    dy[1] = y[4]
    if phase == UNLOCKED:
        dy[2] = y[5]
        accel_unlocked(y, k, dy[3:])
    else:
        dy[2] = y[4]
        accel_locked(y, k, dy[3:])


@njit(cache=True)
def point_kinematics(q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions r (7, 2) and Jacobians J (7, 2, 3) of the points, stance foot at the origin.

    Rows: 0 stance shank mass, 1 stance thigh mass, 2 hip, 3 swing thigh mass, 4 swing shank
    mass, 5 knee, 6 swing foot. The first five carry the masses (ms, mt, mH, mt, ms).
    """
    a1, b1, a2, b2 = p[0], p[1], p[2], p[3]
    ls, lt = a1 + b1, a2 + b2
    L = ls + lt
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    r = np.zeros((7, 2))
    J = np.zeros((7, 2, 3))
    for i, d in ((0, a1), (1, ls + a2), (2, L)):
        r[i, 0], r[i, 1] = -d * s1, d * c1
        J[i, 0, 0], J[i, 1, 0] = -d * c1, -d * s1
    # swing thigh mass, knee: hip + d (sin q2, -cos q2)
    for i, d in ((3, b2), (5, lt)):
        r[i, 0], r[i, 1] = r[2, 0] + d * s2, r[2, 1] - d * c2
        J[i, :, 0] = J[2, :, 0]
        J[i, 0, 1], J[i, 1, 1] = d * c2, d * s2
    # swing shank mass, foot: knee + d (sin q3, -cos q3)
    for i, d in ((4, b1), (6, ls)):
        r[i, 0], r[i, 1] = r[5, 0] + d * s3, r[5, 1] - d * c3
        J[i, :, 0] = J[5, :, 0]
        J[i, :, 1] = J[5, :, 1]
        J[i, 0, 2], J[i, 1, 2] = d * c3, d * s3
    return r, J


@njit(cache=True)
def _point_masses(p: np.ndarray) -> np.ndarray:
    return np.array([p[6], p[5], p[4], p[5], p[6]])


@njit(cache=True)
def kinetic_energy(q: np.ndarray, dq: np.ndarray, p: np.ndarray) -> float:
    """Kinetic energy (J) of the five point masses."""
    r, J = point_kinematics(q, p)
    m = _point_masses(p)
    e = 0.0
    for i in range(5):
        vx = J[i, 0, 0] * dq[0] + J[i, 0, 1] * dq[1] + J[i, 0, 2] * dq[2]
        vy = J[i, 1, 0] * dq[0] + J[i, 1, 1] * dq[1] + J[i, 1, 2] * dq[2]
        e += 0.5 * m[i] * (vx * vx + vy * vy)
    return e


@njit(cache=True)
def potential_energy(q: np.ndarray, p: np.ndarray, foot_y: float) -> float:
    """Potential energy (J) with the stance foot at height foot_y above the datum."""
    a1, b1, a2, b2, mH, mt, ms, g = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    ls, lt = a1 + b1, a2 + b2
    L = ls + lt
    c1, c2, c3 = math.cos(q[0]), math.cos(q[1]), math.cos(q[2])
    y_rel = (ms * a1 + mt * (ls + a2) + (mH + mt + ms) * L) * c1 - (mt * b2 + ms * lt) * c2 - ms * b1 * c3
    return g * (y_rel + (mH + 2.0 * mt + 2.0 * ms) * foot_y)


@njit(cache=True)
def foot_height(q: np.ndarray, k: np.ndarray) -> tuple[float, float]:
    """(d, ahead) of the swing foot relative to the stance foot, m.

    d: distance above the slope line through the stance foot, perpendicular to the slope,
    L cos(q1+s) - lt cos(q2+s) - ls cos(q3+s); ahead: distance along the slope, downhill positive.
    """
    s = k[K_SLOPE]
    d = k[K_L] * math.cos(q[0] + s) - k[K_LT] * math.cos(q[1] + s) - k[K_LS] * math.cos(q[2] + s)
    along = -k[K_L] * math.sin(q[0] + s) + k[K_LT] * math.sin(q[1] + s) + k[K_LS] * math.sin(q[2] + s)
    return d, along


@njit(cache=True)
def foot_height_rate(q: np.ndarray, dq: np.ndarray, k: np.ndarray) -> float:
    """d/dt of foot_height's d."""
    s = k[K_SLOPE]
    return (-k[K_L] * math.sin(q[0] + s) * dq[0] + k[K_LT] * math.sin(q[1] + s) * dq[1]
            + k[K_LS] * math.sin(q[2] + s) * dq[2])


@njit(cache=True)
def foot_state(y: np.ndarray, k: np.ndarray) -> tuple[float, float, float]:
    """(d, d/dt d, ahead) of :func:`foot_height` and :func:`foot_height_rate` at the state y, from
    one sine and one cosine per angle (the guards' form)."""
    s = k[K_SLOPE]
    s1, c1 = math.sin(y[0] + s), math.cos(y[0] + s)
    s2, c2 = math.sin(y[1] + s), math.cos(y[1] + s)
    s3, c3 = math.sin(y[2] + s), math.cos(y[2] + s)
    d = k[K_L] * c1 - k[K_LT] * c2 - k[K_LS] * c3
    rate = -k[K_L] * s1 * y[3] + k[K_LT] * s2 * y[4] + k[K_LS] * s3 * y[5]
    ahead = -k[K_L] * s1 + k[K_LT] * s2 + k[K_LS] * s3
    return d, rate, ahead


@njit(cache=True)
def foot_ahead(q: np.ndarray, k: np.ndarray) -> float:
    """Swing foot's distance ahead of the stance foot along the slope (m; > 0 = downhill)."""
    return foot_height(q, k)[1]


@njit(cache=True)
def _cross_rows(r: np.ndarray, J: np.ndarray, m: np.ndarray, idx: np.ndarray, about: np.ndarray) -> np.ndarray:
    """Coefficients c (3,) with sum_i m_i (r_i - about) x (J_i dq) = c . dq."""
    c = np.zeros(3)
    for i in idx:
        rx, ry = r[i, 0] - about[0], r[i, 1] - about[1]
        for j in range(3):
            c[j] += m[i] * (rx * J[i, 1, j] - ry * J[i, 0, j])
    return c


_ALL = np.array([0, 1, 2, 3, 4])
_SWING = np.array([3, 4])
_STANCE = np.array([0, 1])


@njit(cache=True)
def angular_momenta_knee(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """2x3 Q with Q dq = (momentum of the walker about the stance foot, of the swing leg about the hip)."""
    r, J = point_kinematics(q, p)
    m = _point_masses(p)
    Q = np.empty((2, 3))
    Q[0] = _cross_rows(r, J, m, _ALL, np.zeros(2))
    Q[1] = _cross_rows(r, J, m, _SWING, r[2])
    return Q


@njit(cache=True)
def angular_momenta_heel(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """2x3 Q with Q dq = (momentum of the walker about the swing foot, of the stance leg about the hip)."""
    r, J = point_kinematics(q, p)
    m = _point_masses(p)
    Q = np.empty((2, 3))
    Q[0] = _cross_rows(r, J, m, _ALL, r[6])
    Q[1] = _cross_rows(r, J, m, _STANCE, r[2])
    return Q


@njit(cache=True)
def _solve_locked(Qp: np.ndarray, rhs_: np.ndarray) -> tuple[float, float]:
    """Solve Qp[:, :2]-collapsed (dq3 = dq2) system Qp' x = rhs_ for (dq1, dq2)."""
    a, b = Qp[0, 0], Qp[0, 1] + Qp[0, 2]
    c, d = Qp[1, 0], Qp[1, 1] + Qp[1, 2]
    det = a * d - b * c
    return (d * rhs_[0] - b * rhs_[1]) / det, (a * rhs_[1] - c * rhs_[0]) / det


@njit(cache=True)
def _momenta(Q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Q dq for a 2x3 Q of angular momenta, summed in order (numba's ``@`` calls BLAS through
    scipy, whose import alone costs a process 0.3 s)."""
    out = np.empty(2)
    for i in range(2):
        out[i] = Q[i, 0] * dq[0] + Q[i, 1] * dq[1] + Q[i, 2] * dq[2]
    return out


@njit(cache=True)
def knee_strike(y: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Post-impact state of a knee strike (Eq. 3.4 from A.4/A.5): q unchanged, dq3+ = dq2+."""
    Q = angular_momenta_knee(y[:3], p)
    rhs_ = _momenta(Q, y[3:])
    d1, d2 = _solve_locked(Q, rhs_)
    out = y.copy()
    out[3], out[4], out[5] = d1, d2, d2
    return out


@njit(cache=True)
def heel_strike(y: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Post-impact state of a heel strike with the leg swap (Eq. 3.5): q+ = (q2, q1, q1), dq3+ = dq2+.

    Momentum about the impact foot (whole walker) and of the old stance leg about the hip are
    conserved; the pre-impact walker is straight-legged (q3 = q2, dq3 = dq2).
    """
    Qm = angular_momenta_heel(y[:3], p)
    rhs_ = _momenta(Qm, y[3:])
    qp = np.array([y[1], y[0], y[0]])
    Qp = angular_momenta_knee(qp, p)  # about the new stance foot, new swing leg about the hip
    d1, d2 = _solve_locked(Qp, rhs_)
    out = np.empty(6)
    out[0], out[1], out[2] = qp[0], qp[1], qp[2]
    out[3], out[4], out[5] = d1, d2, d2
    return out
