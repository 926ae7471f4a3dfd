"""The compiled hybrid simulator: integrators, event location and the phase/collision logic.

One function, :func:`run`, advances a hybrid state (a flat float vector, ``S_*`` indices) until a
stop time, a number of heel strikes, or a full output buffer; every caller (the live
:class:`~.model.Walker`, the step map, the analyses) goes through it.

Integrators:

- ``METHOD_ACCURATE``: DOP853 (8th order, error-controlled, 7th-order dense output). Guards
  are checked at every step for a sign change and, from their rates at both ends, for an
  interior minimum (a grazing contact that touches zero and turns back) that could reach zero;
  a flagged step is searched on its dense output (8 sub-intervals, then Illinois root finding)
  to machine precision in time.
- ``METHOD_THESIS``: explicit Euler at a fixed step; a step across a guard is halved
  repeatedly (bisection of the last step) down to a minimum step (1e-20 s in the thesis), or
  to the resolution of the time (a step h with t + h == t), whichever comes first.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, types

# Explicit signatures for the internal helpers: without them numba compiles one version per
# combination of literal arguments (about 40 of them, 20 s of compile time).
_f8 = types.float64
_i8 = types.int64
_b1 = types.boolean
_V = types.float64[::1]
_M = types.float64[:, ::1]
_IV = types.int64[::1]

from . import _dop853_tableau as tab
from ._layout import (
    C_CLUTCH0, C_KNEE, C_METHOD, C_MODEL, C_RECORD, C_SCUFF, CAPPED, E_FX, E_FY, E_LOSS, E_PHM, E_PHP, E_REASON,
    E_STANCE, E_STEP, E_T, E_TYPE, E_YM, E_YP, EV_FALL, EV_HEEL_STRIKE, EV_KNEE_CAP, EV_KNEE_STRIKE, EV_SCUFF, F_ATOL,
    F_DT, F_DTMIN, F_RTOL, F_TMAX, FALLEN, G_F, G_FX, G_FY, G_H, G_PHASE, G_STANCE, G_T0, G_TEND, G_Y0, GU_BACK,
    GU_FLEX, GU_FWD, GU_NEXT, GU_SCUFF, GU_UNCAP, K_CSLOPE, K_SLOPE, KNEE_CLUTCH, LOCKED, METHOD_ACCURATE,
    MODEL_COMPASS, N_GUARD, N_POW, R_BACKWARD, R_BENT_KNEE, R_BUCKLE, R_FORWARD, R_NONE, R_SCUFF, R_TIMEOUT,
    S_FX, S_FY, S_H, S_PHASE, S_STANCE, S_STEP, S_T, S_TPH, S_Y, S_ZCUR, S_ZPREV, SCUFF_FALL, SCUFF_IGNORE, ST_DONE,
    ST_EVFULL, ST_FALLEN, ST_HEELS, ST_SEGFULL, ST_TERRAIN, UNLOCKED,
)
from .dynamics import (
    accel_unlocked, foot_state, heel_strike, kinetic_energy, knee_strike, point_kinematics, rhs,
)

_A = tab.A
_B = tab.B
_C = tab.C
_D = tab.D
_E3 = tab.E3
_E5 = tab.E5
_NS = tab.N_STAGES
_NSE = tab.N_STAGES_EXTENDED
_INF = np.inf
_N_SUB = 8


@njit(_f8(_V, _V), cache=True)
def flex_acceleration(y: np.ndarray, k: np.ndarray) -> float:
    """d^2/dt^2 (q2 - q3) of the free-knee dynamics at state y (< 0: the knee pushes into its cap)."""
    a = np.empty(3)
    accel_unlocked(y, k, a)
    return a[1] - a[2]


@njit(_f8(_i8, _V, _V, _f8, _f8, _V, _V), cache=True)
def guards(phase: int, y: np.ndarray, k: np.ndarray, dz_next: float, dz_low: float,
           g: np.ndarray, dg: np.ndarray) -> float:
    """Guard values g and rates dg at y (inactive guards = +inf); returns the foot's distance ahead."""
    cs = k[K_CSLOPE]
    d, dd, ahead = foot_state(y, k)
    for i in range(N_GUARD):
        g[i] = _INF
        dg[i] = 0.0
    if phase == UNLOCKED:
        g[GU_FLEX] = y[1] - y[2]
        dg[GU_FLEX] = y[4] - y[5]
    if phase == CAPPED:
        g[GU_UNCAP] = -flex_acceleration(y, k)
    g[GU_NEXT] = d - dz_next * cs
    dg[GU_NEXT] = dd
    g[GU_SCUFF] = d - dz_low * cs
    dg[GU_SCUFF] = dd
    g[GU_FWD] = y[0] + 0.5 * math.pi
    dg[GU_FWD] = y[3]
    g[GU_BACK] = 0.5 * math.pi - k[K_SLOPE] - y[0]
    dg[GU_BACK] = -y[3]
    return ahead


@njit(types.UniTuple(_f8, 3)(_i8, _V, _V, _f8, _f8), cache=True)
def _guard(i: int, y: np.ndarray, k: np.ndarray, dz_next: float, dz_low: float) -> tuple[float, float, float]:
    """(value, rate) of the active guard i at y, as :func:`guards` gives them, and the foot's
    distance ahead (0.0 for the guards that do not need it): only what guard i needs is computed."""
    if i == GU_FLEX:
        return y[1] - y[2], y[4] - y[5], 0.0
    if i == GU_FWD:
        return y[0] + 0.5 * math.pi, y[3], 0.0
    if i == GU_BACK:
        return 0.5 * math.pi - k[K_SLOPE] - y[0], -y[3], 0.0
    if i == GU_UNCAP:
        return -flex_acceleration(y, k), 0.0, 0.0
    d, dd, ahead = foot_state(y, k)
    return d - (dz_next if i == GU_NEXT else dz_low) * k[K_CSLOPE], dd, ahead


@njit(_b1(_i8, _f8), cache=True)
def _valid(i: int, ahead: float) -> bool:
    """Side conditions of a guard's zero: the next footstep is hit ahead, a scuff happens behind."""
    if i == GU_NEXT:
        return ahead > 0.0
    if i == GU_SCUFF:
        return ahead <= 0.0
    return True


@njit(_i8(_f8, _f8, _f8, _f8, _f8), cache=True)
def _flagged(ga: float, gb: float, dga: float, dgb: float, span: float) -> int:
    """1: sign change; 2: interior minimum with both ends positive that may reach zero; 0: nothing.

    ``span`` is the interval's length in time. The minimum's search assumes the rate increases
    through the interval; so does this bound: the guard falls at most at rate -dga from the left
    end and rises at most at rate dgb to the right end, so it stays above
    max(ga + dga span, gb - dgb span), and a positive bound rules the zero out unsearched.
    """
    if ga == _INF or gb == _INF:
        return 0
    if ga >= 0.0 and gb < 0.0:
        return 1
    if ga > 0.0 and gb > 0.0 and dga < 0.0 and dgb > 0.0 and max(ga + dga * span, gb - dgb * span) <= 0.0:
        return 2
    return 0


# ----------------------------------------------------------------------------- DOP853

@njit(cache=True)
def _dop853_step(phase: int, y: np.ndarray, h: float, k: np.ndarray, K: np.ndarray, tmp: np.ndarray,
                 ynew: np.ndarray, rtol: float, atol: float) -> float:
    """One DOP853 step from y (K[0] must hold f(y)); fills K[1..12], ynew; returns the error norm."""
    for s in range(1, _NS):
        for j in range(6):
            acc = 0.0
            for m in range(s):
                acc += _A[s, m] * K[m, j]
            tmp[j] = y[j] + h * acc
        rhs(phase, tmp, k, K[s])
    for j in range(6):
        acc = 0.0
        for m in range(_NS):
            acc += _B[m] * K[m, j]
        ynew[j] = y[j] + h * acc
    rhs(phase, ynew, k, K[_NS])
    e5 = 0.0
    e3 = 0.0
    for j in range(6):
        sc = atol + rtol * max(abs(y[j]), abs(ynew[j]))
        a5 = 0.0
        a3 = 0.0
        for m in range(_NS + 1):
            a5 += _E5[m] * K[m, j]
            a3 += _E3[m] * K[m, j]
        e5 += (a5 / sc) ** 2
        e3 += (a3 / sc) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * 6.0)


@njit(cache=True)
def _dop853_dense(phase: int, y: np.ndarray, ynew: np.ndarray, h: float, k: np.ndarray, K: np.ndarray,
                  tmp: np.ndarray, F: np.ndarray) -> None:
    """The 7th-order dense output coefficients F (7, 6) of the step just taken."""
    for s in range(_NS + 1, _NSE):
        for j in range(6):
            acc = 0.0
            for m in range(s):
                acc += _A[s, m] * K[m, j]
            tmp[j] = y[j] + h * acc
        rhs(phase, tmp, k, K[s])
    for j in range(6):
        dy = ynew[j] - y[j]
        F[0, j] = dy
        F[1, j] = h * K[0, j] - dy
        F[2, j] = 2.0 * dy - h * (K[_NS, j] + K[0, j])
        for r in range(4):
            acc = 0.0
            for m in range(_NSE):
                acc += _D[r, m] * K[m, j]
            F[3 + r, j] = h * acc


@njit(cache=True)
def dense_eval(y0: np.ndarray, F: np.ndarray, x: float, out: np.ndarray) -> None:
    """State at fraction x of a step from its dense output (y0, F); linear if F[1:] = 0."""
    for j in range(6):
        acc = 0.0
        for i in range(N_POW - 1, -1, -1):
            acc += F[i, j]
            if (N_POW - 1 - i) % 2 == 0:
                acc *= x
            else:
                acc *= 1.0 - x
        out[j] = y0[j] + acc


@njit(types.UniTuple(_f8, 3)(_i8, _V, _M, _f8, _V, _f8, _f8, _V), cache=True)
def _guard_at(i: int, y0: np.ndarray, F: np.ndarray, x: float, k: np.ndarray, dzn: float, dzl: float,
              ys: np.ndarray) -> tuple[float, float, float]:
    dense_eval(y0, F, x, ys)
    return _guard(i, ys, k, dzn, dzl)


@njit(_f8(_i8, _i8, _V, _M, _f8, _f8, _f8, _f8, _f8, _V, _f8, _f8, _V), cache=True)
def _illinois(i: int, which: int, y0: np.ndarray, F: np.ndarray, xa: float, xb: float, fa: float, fb: float,
              h: float, k: np.ndarray, dzn: float, dzl: float, ys: np.ndarray) -> float:
    """Root in x of the guard (which=0) or its rate (which=1) on [xa, xb] with fa, fb of opposite sign.

    Stops when the bracket is below machine precision in time; returns the bracket end on the
    far side of the zero (guard already negative, or rate already positive).
    """
    side = 0
    for _ in range(200):
        if (xb - xa) * abs(h) <= 1e-16 * max(1.0, abs(h)):
            break
        xm = (xa * fb - xb * fa) / (fb - fa)
        if not (xa < xm < xb):
            xm = 0.5 * (xa + xb)
        v, r, _a = _guard_at(i, y0, F, xm, k, dzn, dzl, ys)
        fm = v if which == 0 else r
        if fm == 0.0:
            return xm
        if (fm < 0.0) == (fa < 0.0):
            xa, fa = xm, fm
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            xb, fb = xm, fm
            if side == 1:
                fa *= 0.5
            side = 1
        if xb - xa < 2.2e-16:
            break
    return xb


@njit(types.UniTuple(_f8, 2)(_i8, _V, _M, _f8, _V, _f8, _f8, _V), cache=True)
def _search_step(i: int, y0: np.ndarray, F: np.ndarray, h: float, k: np.ndarray, dzn: float, dzl: float,
                 ys: np.ndarray) -> tuple[float, float]:
    """(x, ahead): the fraction x in (0, 1] of the first zero of guard i in a step (-1.0: none) and
    the foot's distance ahead there, which says whether the zero is an event (:func:`_valid`)."""
    ga, dga, _a = _guard_at(i, y0, F, 0.0, k, dzn, dzl, ys)
    for s in range(1, _N_SUB + 1):
        xa = (s - 1) / _N_SUB
        xb = s / _N_SUB
        gb, dgb, _b = _guard_at(i, y0, F, xb, k, dzn, dzl, ys)
        kind = _flagged(ga, gb, dga, dgb, abs(h) / _N_SUB)
        if kind == 2:
            # Grazing: find the minimum (zero of the rate); a crossing exists if the minimum is <= 0.
            xm = _illinois(i, 1, y0, F, xa, xb, dga, dgb, h, k, dzn, dzl, ys)
            gm, dgm, _m = _guard_at(i, y0, F, xm, k, dzn, dzl, ys)
            if gm <= 0.0:
                if gm == 0.0:
                    xr = xm
                else:
                    xr = _illinois(i, 0, y0, F, xa, xm, ga, gm, h, k, dzn, dzl, ys)
                _v, _r, ahead = _guard_at(i, y0, F, xr, k, dzn, dzl, ys)
                return xr, ahead
        elif kind == 1:
            xr = _illinois(i, 0, y0, F, xa, xb, ga, gb, h, k, dzn, dzl, ys)
            _v, _r, ahead = _guard_at(i, y0, F, xr, k, dzn, dzl, ys)
            return xr, ahead
        ga, dga = gb, dgb
    return -1.0, 0.0


# ----------------------------------------------------------------------------- hybrid logic

@njit(_b1(_i8, _IV), cache=True)
def _terminal(i: int, cfgi: np.ndarray) -> bool:
    return not (i == GU_SCUFF and cfgi[C_SCUFF] == SCUFF_IGNORE)


@njit(_i8(_M, _i8, _i8, _i8, _f8, _V, _V, _V, _f8, _i8, _i8), cache=True)
def _record_event(evs: np.ndarray, n_ev: int, typ: int, reason: int, t: float, st: np.ndarray, ym: np.ndarray,
                  yp: np.ndarray, loss: float, ph_m: int, ph_p: int) -> int:
    row = evs[n_ev]
    row[E_TYPE] = typ
    row[E_REASON] = reason
    row[E_T] = t
    row[E_STANCE] = st[S_STANCE]
    row[E_STEP] = st[S_STEP]
    row[E_YM:E_YM + 6] = ym
    row[E_YP:E_YP + 6] = yp
    row[E_LOSS] = loss
    row[E_FX] = st[S_FX]
    row[E_FY] = st[S_FY]
    row[E_PHM] = ph_m
    row[E_PHP] = ph_p
    return n_ev + 1


@njit(_i8(_M, _i8, _V, _i8, _f8, _f8, _f8, _V, _M), cache=True)
def _record_segment(segs: np.ndarray, n_seg: int, st: np.ndarray, phase: int, t0: float, h: float, tend: float,
                    y0: np.ndarray, F: np.ndarray) -> int:
    row = segs[n_seg]
    row[G_T0] = t0
    row[G_H] = h
    row[G_TEND] = tend
    row[G_FX] = st[S_FX]
    row[G_FY] = st[S_FY]
    row[G_STANCE] = st[S_STANCE]
    row[G_PHASE] = phase
    row[G_Y0:G_Y0 + 6] = y0
    for r in range(N_POW):
        row[G_F + 6 * r:G_F + 6 * r + 6] = F[r]
    return n_seg + 1


@njit(_i8(_V, _M, _i8, _i8, _f8, _V), cache=True)
def _fall(st: np.ndarray, evs: np.ndarray, n_ev: int, reason: int, t: float, y: np.ndarray) -> int:
    ph = int(st[S_PHASE])
    st[S_PHASE] = FALLEN
    st[S_T] = t
    st[S_Y:S_Y + 6] = y
    return _record_event(evs, n_ev, EV_FALL, reason, t, st, y, y, 0.0, ph, FALLEN)


@njit(_i8(_IV, _V, _V, _i8), cache=True)
def _phase_after_heel_strike(cfgi: np.ndarray, y: np.ndarray, k: np.ndarray, swing_pair: int) -> int:
    if cfgi[C_MODEL] == MODEL_COMPASS:
        return LOCKED
    if cfgi[C_KNEE] == KNEE_CLUTCH:
        if cfgi[C_CLUTCH0 + swing_pair] != 0:
            return LOCKED
        return CAPPED if flex_acceleration(y, k) < 0.0 else UNLOCKED
    return UNLOCKED


@njit(types.UniTuple(_i8, 3)(_i8, _f8, _V, _V, _IV, _V, _V, _V, _i8, _M, _i8), cache=True)
def _apply(i: int, t: float, y: np.ndarray, st: np.ndarray, cfgi: np.ndarray, p: np.ndarray, k: np.ndarray,
           terrain: np.ndarray, used: int, evs: np.ndarray, n_ev: int) -> tuple[int, int, int]:
    """Apply the event of guard i at (t, y); returns (n_ev, used, heel strikes done)."""
    phase = int(st[S_PHASE])
    if i == GU_FLEX:
        st[S_TPH] = t
        yp = knee_strike(y, p)
        loss = kinetic_energy(y[:3], y[3:], p) - kinetic_energy(yp[:3], yp[3:], p)
        swing = 1 - int(st[S_STANCE])
        if cfgi[C_KNEE] == KNEE_CLUTCH and cfgi[C_CLUTCH0 + swing] == 0:
            newph = CAPPED if flex_acceleration(yp, k) < 0.0 else UNLOCKED
            n_ev = _record_event(evs, n_ev, EV_KNEE_CAP, R_NONE, t, st, y, yp, loss, phase, newph)
        else:
            newph = LOCKED
            n_ev = _record_event(evs, n_ev, EV_KNEE_STRIKE, R_NONE, t, st, y, yp, loss, phase, newph)
        st[S_Y:S_Y + 6] = yp
        st[S_PHASE] = newph
        st[S_T] = t
        return n_ev, used, 0
    if i == GU_NEXT:
        if phase == UNLOCKED:
            return _fall(st, evs, n_ev, R_BENT_KNEE, t, y), used, 0
        r, _J = point_kinematics(y[:3], p)
        yp = heel_strike(y, p)
        loss = kinetic_energy(y[:3], y[3:], p) - kinetic_energy(yp[:3], yp[3:], p)
        new_stance = 1 - int(st[S_STANCE])
        newph = _phase_after_heel_strike(cfgi, yp, k, 1 - new_stance)
        n_ev = _record_event(evs, n_ev, EV_HEEL_STRIKE, R_NONE, t, st, y, yp, loss, phase, newph)
        st[S_FX] += r[6, 0]
        st[S_FY] += r[6, 1]
        st[S_ZPREV] = st[S_ZCUR]
        st[S_ZCUR] = terrain[used]
        st[S_STANCE] = new_stance
        st[S_STEP] += 1
        st[S_Y:S_Y + 6] = yp
        st[S_PHASE] = newph
        st[S_T] = t
        st[S_TPH] = t
        if cfgi[C_KNEE] == KNEE_CLUTCH and cfgi[C_CLUTCH0 + new_stance] == 0:
            n_ev = _fall(st, evs, n_ev, R_BUCKLE, t, yp)
        return n_ev, used + 1, 1
    if i == GU_SCUFF:
        if cfgi[C_SCUFF] == SCUFF_FALL:
            return _fall(st, evs, n_ev, R_SCUFF, t, y), used, 0
        return _record_event(evs, n_ev, EV_SCUFF, R_NONE, t, st, y, y, 0.0, phase, phase), used, 0
    if i == GU_FWD:
        return _fall(st, evs, n_ev, R_FORWARD, t, y), used, 0
    if i == GU_BACK:
        return _fall(st, evs, n_ev, R_BACKWARD, t, y), used, 0
    # GU_UNCAP: the free knee leaves its cap.
    st[S_TPH] = t
    st[S_Y:S_Y + 6] = y
    st[S_PHASE] = UNLOCKED
    st[S_T] = t
    return n_ev, used, 0


@njit(cache=True)
def run(st: np.ndarray, cfgi: np.ndarray, cfgf: np.ndarray, p: np.ndarray, k: np.ndarray, terrain: np.ndarray,
        t_stop: float, max_heel: int, segs: np.ndarray, evs: np.ndarray) -> tuple[int, int, int, int]:
    """Advance the hybrid state st in place.

    Stops at t_stop (the accurate integrator lands on it exactly, the thesis integrator on the
    first grid point at or after it), after max_heel heel strikes (< 0: no limit), when the
    walker has fallen, when the segment or event buffer is nearly full (only if recording), or
    when the terrain heights are used up (terrain[i] = height of the i-th next footstep).
    Returns (status, segments written, events written, terrain entries used).
    """
    method = cfgi[C_METHOD]
    record = cfgi[C_RECORD] != 0
    rtol, atol = cfgf[F_RTOL], cfgf[F_ATOL]
    n_seg = 0
    n_ev = 0
    used = 0
    heels = 0
    y = st[S_Y:S_Y + 6].copy()
    ynew = np.empty(6)
    tmp = np.empty(6)
    ys = np.empty(6)
    K = np.empty((_NSE, 6))
    F = np.zeros((N_POW, 6))
    ga = np.empty(N_GUARD)
    dga = np.empty(N_GUARD)
    gb = np.empty(N_GUARD)
    dgb = np.empty(N_GUARD)
    f_valid = False
    phase_prev = -1
    while True:
        phase = int(st[S_PHASE])
        t = st[S_T]
        if phase == FALLEN:
            return ST_FALLEN, n_seg, n_ev, used
        if max_heel >= 0 and heels >= max_heel:
            return ST_HEELS, n_seg, n_ev, used
        if t >= t_stop:
            return ST_DONE, n_seg, n_ev, used
        if used >= terrain.shape[0]:
            return ST_TERRAIN, n_seg, n_ev, used
        if record and (n_seg + 2 > segs.shape[0]):
            return ST_SEGFULL, n_seg, n_ev, used
        if n_ev + 3 > evs.shape[0]:
            return ST_EVFULL, n_seg, n_ev, used
        if phase != phase_prev:
            y[:] = st[S_Y:S_Y + 6]
            f_valid = False
            phase_prev = phase
        if t - st[S_TPH] >= cfgf[F_TMAX]:
            n_ev = _fall(st, evs, n_ev, R_TIMEOUT, t, y)
            continue
        dzn = terrain[used] - st[S_ZCUR]
        dzl = min(0.0, st[S_ZPREV] - st[S_ZCUR], dzn)
        if not (method == METHOD_ACCURATE and f_valid):  # else ga, dga hold them from the last step
            guards(phase, y, k, dzn, dzl, ga, dga)
        t_lim = min(t_stop, st[S_TPH] + cfgf[F_TMAX])

        if method == METHOD_ACCURATE:
            if not f_valid:
                rhs(phase, y, k, K[0])
            h_prop = st[S_H]
            h = min(h_prop, t_lim - t)
            clamped = h < h_prop
            while True:
                err = _dop853_step(phase, y, h, k, K, tmp, ynew, rtol, atol)
                if not math.isfinite(err):
                    return ST_FALLEN, n_seg, _fall(st, evs, n_ev, R_TIMEOUT, t, y), used
                if err <= 1.0:
                    fac = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** (-1.0 / 8.0))
                    if not clamped:
                        st[S_H] = h * max(0.2, fac)
                    break
                h *= max(0.2, 0.9 * err ** (-1.0 / 8.0))
                clamped = False
                if h < 1e-14:
                    # The dynamics blew up (a singular configuration): treat as a fall.
                    return ST_FALLEN, n_seg, _fall(st, evs, n_ev, R_TIMEOUT, t, y), used
            guards(phase, ynew, k, dzn, dzl, gb, dgb)
            dense_done = False
            if record:
                _dop853_dense(phase, y, ynew, h, k, K, tmp, F)
                dense_done = True
            x_term = 2.0
            i_term = -1
            n_info = 0
            x_info = 2.0
            x_next = -1.0
            ahead_next = 0.0
            for i in range(N_GUARD):
                if _flagged(ga[i], gb[i], dga[i], dgb[i], abs(h)) == 0:
                    continue
                if not dense_done:
                    _dop853_dense(phase, y, ynew, h, k, K, tmp, F)
                    dense_done = True
                if i == GU_SCUFF and dzl == dzn:
                    # The same function as the next footstep's guard (flat ground), flagged the same:
                    # its first zero, already found, is a scuff where it is no heel strike.
                    x, ahead = x_next, ahead_next
                else:
                    x, ahead = _search_step(i, y, F, h, k, dzn, dzl, ys)
                    if i == GU_NEXT:
                        x_next, ahead_next = x, ahead
                if x < 0.0 or not _valid(i, ahead):
                    continue
                if _terminal(i, cfgi):
                    if x < x_term:
                        x_term, i_term = x, i
                else:
                    n_info += 1
                    x_info = x
            if n_info > 0 and x_info < x_term:
                dense_eval(y, F, x_info, ys)
                n_ev, used, _h = _apply(GU_SCUFF, t + x_info * h, ys, st, cfgi, p, k, terrain, used, evs, n_ev)
            if i_term >= 0:
                te = t + x_term * h
                if record:
                    n_seg = _record_segment(segs, n_seg, st, phase, t, h, te, y, F)
                dense_eval(y, F, x_term, ys)
                n_ev, used, hs = _apply(i_term, te, ys, st, cfgi, p, k, terrain, used, evs, n_ev)
                heels += hs
                phase_prev = -1
                continue
            if record:
                n_seg = _record_segment(segs, n_seg, st, phase, t, h, t + h, y, F)
            y[:] = ynew
            K[0, :] = K[_NS, :]
            ga, gb = gb, ga
            dga, dgb = dgb, dga
            f_valid = True
            st[S_T] = t + h if not clamped else t_lim
            st[S_Y:S_Y + 6] = y
            continue

        # METHOD_THESIS: explicit Euler, bisection of the last step at a guard crossing.
        h = cfgf[F_DT]
        dy = K[0]
        hit_i = -1
        t_hit = t
        while True:
            rhs(phase, y, k, dy)
            moved = False
            for j in range(6):
                ynew[j] = y[j] + h * dy[j]
                moved = moved or ynew[j] != y[j]
            ahead = guards(phase, ynew, k, dzn, dzl, gb, dgb)
            hit = -1
            for i in range(N_GUARD):
                if _terminal(i, cfgi) and ga[i] != _INF and ga[i] >= 0.0 and gb[i] < 0.0 and _valid(i, ahead):
                    hit = i
                    break
            if hit >= 0:
                # Keep the crossing state; halve and retry from the state before it.
                hit_i = hit
                t_hit = t + h
                ys[:] = ynew
                # Below the resolution of t (t + h == t) halving would move the state without the
                # time: the crossing is located as finely as t can say.
                if h > cfgf[F_DTMIN] and t + h != t:
                    h *= 0.5
                    continue
            elif hit_i >= 0 and (h <= cfgf[F_DTMIN] or not moved or t + h == t):
                # The step no longer moves the state (or the time): the crossing is located.
                hit = hit_i
            if hit >= 0:
                F[:, :] = 0.0
                for j in range(6):
                    F[0, j] = ys[j] - y[j]
                if record:
                    n_seg = _record_segment(segs, n_seg, st, phase, t, t_hit - t, t_hit, y, F)
                n_ev, used, hs = _apply(hit, t_hit, ys.copy(), st, cfgi, p, k, terrain, used, evs, n_ev)
                heels += hs
                phase_prev = -1
                break
            F[:, :] = 0.0
            for j in range(6):
                F[0, j] = ynew[j] - y[j]
            if record:
                n_seg = _record_segment(segs, n_seg, st, phase, t, h, t + h, y, F)
            for i in range(N_GUARD):
                if (not _terminal(i, cfgi)) and ga[i] != _INF and ga[i] >= 0.0 and gb[i] < 0.0 and _valid(i, ahead):
                    n_ev, used, _h = _apply(i, t + h, ynew.copy(), st, cfgi, p, k, terrain, used, evs, n_ev)
            y[:] = ynew
            t += h
            st[S_T] = t
            st[S_Y:S_Y + 6] = y
            for i in range(N_GUARD):
                ga[i] = gb[i]
                dga[i] = dgb[i]
            if t >= t_lim or (record and n_seg + 2 > segs.shape[0]) or n_ev + 3 > evs.shape[0]:
                break
        continue
