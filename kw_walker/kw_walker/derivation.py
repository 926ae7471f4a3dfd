"""Symbolic derivation of the kneed walker's equations (sympy): the one source of truth.

Everything follows from the positions of the five point masses (thesis Fig. 3-1) with the
stance foot at the origin, x pointing downhill-horizontal and y up; every angle is measured from
the true vertical, positive when the link's lower end is ahead (+x) of its upper end:

- stance shank mass ``(-a1 sin q1, a1 cos q1)``, stance thigh mass at ``ls + a2`` along the same
  line, hip ``H = (-L sin q1, L cos q1)``;
- swing thigh mass ``H + b2 (sin q2, -cos q2)``, knee ``K = H + lt (sin q2, -cos q2)``, swing
  shank mass ``K + b1 (sin q3, -cos q3)``, swing foot ``K + ls (sin q3, -cos q3)``.

From them: the unlocked (three-link) and locked (two-link, q3 = q2) Lagrangian dynamics
``H(q) ddq + C(q, dq) + G(q) = 0`` (``C = B(q, dq) dq``), the knee-strike and heel-strike maps
from conservation of angular momentum (thesis Eqs. A.4, A.5), the energies, and the estimator's
linear regressor (thesis Eq. 4.2/4.4). The runtime kernels in :mod:`.dynamics` are tested
against these expressions.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Callable

import sympy as sp

__all__ = ["Symbols", "Derivation", "derive", "numeric"]


@dataclass(frozen=True)
class Symbols:
    """The sympy symbols of the model."""

    a1: sp.Symbol
    b1: sp.Symbol
    a2: sp.Symbol
    b2: sp.Symbol
    mH: sp.Symbol
    mt: sp.Symbol
    ms: sp.Symbol
    g: sp.Symbol
    slope: sp.Symbol
    q: tuple[sp.Symbol, sp.Symbol, sp.Symbol]
    dq: tuple[sp.Symbol, sp.Symbol, sp.Symbol]
    ddq: tuple[sp.Symbol, sp.Symbol, sp.Symbol]

    @property
    def params(self) -> tuple[sp.Symbol, ...]:
        """The nine parameters in WalkerParams field order."""
        return (self.a1, self.b1, self.a2, self.b2, self.mH, self.mt, self.ms, self.g, self.slope)


@dataclass(frozen=True)
class Derivation:
    """All derived expressions (sympy Matrices in the symbols of ``sym``)."""

    sym: Symbols
    positions: dict[str, sp.Matrix]
    """Point positions relative to the stance foot: st_s, st_t, hip, sw_t, knee, sw_s, foot."""
    H3: sp.Matrix
    C3: sp.Matrix
    B3: sp.Matrix
    G3: sp.Matrix
    H2: sp.Matrix
    C2: sp.Matrix
    B2: sp.Matrix
    G2: sp.Matrix
    kinetic3: sp.Expr
    potential3: sp.Expr
    knee_Qm: sp.Matrix
    """2x3: rows = angular momentum of the whole walker about the stance foot, of the swing leg about the hip."""
    knee_Qp: sp.Matrix
    heel_Qm: sp.Matrix
    """2x2 on the pre-impact (dq1, dq2) at pre-impact q (q3 = q2): about the impact foot; old stance leg about the hip."""
    heel_Qp: sp.Matrix
    """2x2 on the post-impact (dq1, dq2) at post-impact q (after the swap)."""
    regressor: sp.Matrix
    """3x9 W(q, dq, ddq) with W a = H ddq + C + G (unlocked)."""
    base_parameters: sp.Matrix
    """9-vector a(params)."""


def _symbols() -> Symbols:
    a1, b1, a2, b2 = sp.symbols("a1 b1 a2 b2", positive=True)
    mH, mt, ms, g = sp.symbols("mH mt ms g", positive=True)
    slope = sp.Symbol("slope", positive=True)
    q = sp.symbols("q1 q2 q3", real=True)
    dq = sp.symbols("dq1 dq2 dq3", real=True)
    ddq = sp.symbols("ddq1 ddq2 ddq3", real=True)
    return Symbols(a1, b1, a2, b2, mH, mt, ms, g, slope, q, dq, ddq)


def _positions(s: Symbols, q: tuple) -> dict[str, sp.Matrix]:
    q1, q2, q3 = q
    ls, lt = s.a1 + s.b1, s.a2 + s.b2
    L = ls + lt
    up1 = sp.Matrix([-sp.sin(q1), sp.cos(q1)])  # foot -> hip direction of the stance leg
    down2 = sp.Matrix([sp.sin(q2), -sp.cos(q2)])  # hip -> knee
    down3 = sp.Matrix([sp.sin(q3), -sp.cos(q3)])  # knee -> foot
    hip = L * up1
    knee = hip + lt * down2
    return {
        "st_s": s.a1 * up1,
        "st_t": (ls + s.a2) * up1,
        "hip": hip,
        "sw_t": hip + s.b2 * down2,
        "knee": knee,
        "sw_s": knee + s.b1 * down3,
        "foot": knee + ls * down3,
    }


def _masses(s: Symbols) -> dict[str, sp.Symbol]:
    return {"st_s": s.ms, "st_t": s.mt, "hip": s.mH, "sw_t": s.mt, "sw_s": s.ms}


def _velocity(r: sp.Matrix, q: tuple, dq: tuple) -> sp.Matrix:
    return r.jacobian(sp.Matrix(q)) * sp.Matrix(dq)


def _cross(r: sp.Matrix, v: sp.Matrix) -> sp.Expr:
    return r[0] * v[1] - r[1] * v[0]


def _reduce(e: sp.Expr) -> sp.Expr:
    """Expand trig functions of sums and remove sin^2 + cos^2 (a cheap canonical form)."""
    e = sp.expand(sp.expand_trig(e))
    q = [a for a in e.atoms(sp.Symbol) if a.name in ("q1", "q2", "q3")]
    return sp.expand(e.subs({sp.sin(a) ** 2: 1 - sp.cos(a) ** 2 for a in q}))


def _dynamics(pos: dict[str, sp.Matrix], masses: dict[str, sp.Symbol], g: sp.Symbol, q: tuple, dq: tuple
              ) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix, sp.Expr, sp.Expr]:
    """H, C, G, T, V of the Lagrangian equations d/dt dT/d(dq) - dT/dq + dV/dq = H ddq + C + G.

    H = sum m J^T J over the point masses; C from the Christoffel symbols of H. Expressions are
    left unsimplified (they are only ever evaluated or expanded), which keeps the derivation fast.
    """
    n = len(q)
    qv = sp.Matrix(q)
    H = sp.zeros(n, n)
    for k, m in masses.items():
        J = pos[k].jacobian(qv)
        H += m * (J.T * J)
    H = H.applyfunc(_reduce)
    C = sp.zeros(n, 1)
    for i in range(n):
        total = 0
        for j in range(n):
            for k in range(n):
                gamma = (sp.diff(H[i, j], q[k]) + sp.diff(H[i, k], q[j]) - sp.diff(H[j, k], q[i])) / 2
                total += gamma * dq[j] * dq[k]
        C[i] = sp.expand(total)
    V = sp.expand(sum(m * g * pos[k][1] for k, m in masses.items()))
    G = sp.Matrix([sp.diff(V, qi) for qi in q])
    T = sp.expand((sp.Matrix(dq).T * H * sp.Matrix(dq))[0, 0] / 2)
    return H, C, G, T, V


def _b_matrix(C: sp.Matrix, dq: tuple) -> sp.Matrix:
    """B with B dq = C and a zero diagonal (C has only squared rates here)."""
    n = len(dq)
    B = sp.zeros(n, n)
    for i in range(n):
        poly = sp.Poly(sp.expand(C[i]), *dq)
        for monom, coeff in poly.terms():
            j = [k for k in range(n) if monom[k]]
            if len(j) != 1 or monom[j[0]] != 2:
                raise AssertionError(f"unexpected Coriolis monomial {monom} in row {i}")
            B[i, j[0]] += coeff * dq[j[0]]
    return B


@cache
def derive() -> Derivation:
    """Derive every expression of the model (cached; about a few seconds the first time)."""
    s = _symbols()
    q1, q2, q3 = s.q
    dq1, dq2, dq3 = s.dq
    pos = _positions(s, s.q)
    masses = _masses(s)

    vel = {k: _velocity(r, s.q, s.dq) for k, r in pos.items()}
    H3, C3, G3, T3, V3 = _dynamics(pos, masses, s.g, s.q, s.dq)
    B3 = _b_matrix(C3, s.dq)

    # Locked knee: q3 = q2 (two generalised coordinates q1, q2).
    lock = {q3: q2, dq3: dq2}
    pos_l = {k: r.subs(lock) for k, r in pos.items()}
    H2, C2, G2, _, _ = _dynamics(pos_l, masses, s.g, (q1, q2), (dq1, dq2))
    B2 = _b_matrix(C2, (dq1, dq2))

    # Knee strike (A.4, A.5): about the stance foot (whole walker) and the hip (swing leg).
    def momenta(p: dict, v: dict, about_whole: sp.Matrix, leg: tuple[str, str], about_leg: sp.Matrix) -> sp.Matrix:
        whole = sum(masses[k] * _cross(p[k] - about_whole, v[k]) for k in masses)
        part = sum(masses[k] * _cross(p[k] - about_leg, v[k]) for k in leg)
        return sp.Matrix([sp.expand(whole), sp.expand(part)])

    origin = sp.zeros(2, 1)
    m_knee = momenta(pos, vel, origin, ("sw_t", "sw_s"), pos["hip"])
    knee_Qm = m_knee.jacobian(sp.Matrix(s.dq))
    knee_Qp = m_knee.subs({dq3: dq2}).jacobian(sp.Matrix([dq1, dq2]))

    # Heel strike: pre-impact locked walker (q3 = q2) about its swing foot, the old stance leg
    # about the hip; post-impact walker (new q, after the swap) about its stance foot (the same
    # point), its swing leg (the same leg) about the hip.
    vel_l = {k: v.subs(lock) for k, v in vel.items()}
    m_pre = momenta(pos_l, vel_l, pos_l["foot"], ("st_s", "st_t"), pos_l["hip"])
    heel_Qm = m_pre.jacobian(sp.Matrix([dq1, dq2]))
    m_post = momenta(pos_l, vel_l, origin, ("sw_t", "sw_s"), pos_l["hip"])
    heel_Qp = m_post.jacobian(sp.Matrix([dq1, dq2]))

    W, a = _regressor(s, H3, C3, G3)
    return Derivation(
        sym=s, positions=pos, H3=H3, C3=C3, B3=B3, G3=G3, H2=H2, C2=C2, B2=B2, G2=G2,
        kinetic3=T3, potential3=V3, knee_Qm=knee_Qm, knee_Qp=knee_Qp, heel_Qm=heel_Qm, heel_Qp=heel_Qp,
        regressor=W, base_parameters=a,
    )


def _regressor(s: Symbols, H: sp.Matrix, C: sp.Matrix, G: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """The thesis's 9-parameter regressor (Eq. 4.2), re-derived: W a = H ddq + C + G.

    The parameter order is the thesis's a1..a9 (see :mod:`.regressor`); W's columns are found by
    collecting the equations of motion on these nine parameter groups, and the identity is
    checked symbolically.
    """
    ls, lt = s.a1 + s.b1, s.a2 + s.b2
    L = ls + lt
    M = s.mH + s.ms + s.mt
    a = sp.Matrix([
        s.ms * s.a1**2 + s.mt * (ls + s.a2) ** 2 + M * L**2,
        -(s.mt * s.b2 + s.ms * lt) * L,
        -s.ms * s.b1 * L,
        -(s.ms * s.a1 + s.mt * (ls + s.a2) + M * L) * s.g,
        s.mt * s.b2**2 + s.ms * lt**2,
        s.ms * lt * s.b1,
        (s.mt * s.b2 + s.ms * lt) * s.g,
        s.ms * s.b1**2,
        s.ms * s.b1 * s.g,
    ])
    q1, q2, q3 = s.q
    dq1, dq2, dq3 = s.dq
    ddq1, ddq2, ddq3 = s.ddq
    c12, s12 = sp.cos(q1 - q2), sp.sin(q1 - q2)
    c13, s13 = sp.cos(q1 - q3), sp.sin(q1 - q3)
    c23, s23 = sp.cos(q2 - q3), sp.sin(q2 - q3)
    W = sp.Matrix([
        [ddq1, c12 * ddq2 + s12 * dq2**2, c13 * ddq3 + s13 * dq3**2, sp.sin(q1), 0, 0, 0, 0, 0],
        [0, c12 * ddq1 - s12 * dq1**2, 0, 0, ddq2, c23 * ddq3 + s23 * dq3**2, sp.sin(q2), 0, 0],
        [0, 0, c13 * ddq1 - s13 * dq1**2, 0, 0, c23 * ddq2 - s23 * dq2**2, 0, ddq3, sp.sin(q3)],
    ])
    eom = H * sp.Matrix(s.ddq) + C + G
    residual = (W * a - eom).applyfunc(_reduce)
    if residual != sp.zeros(3, 1):
        raise AssertionError(f"regressor does not reproduce the equations of motion: {residual}")
    return W, a


def numeric(expr: sp.Matrix | sp.Expr, extra: tuple = ()) -> Callable:
    """A numpy function f(q, dq, params_array, *extra) of a derived expression (for tests).

    ``q`` and ``dq`` are 3-vectors (q3, dq3 are ignored by locked-phase expressions) and
    ``params_array`` is WalkerParams.as_array().
    """
    s = derive().sym
    f = sp.lambdify((s.q, s.dq, s.params, *extra), expr, modules="numpy")
    return f
