"""The layout of the kernels' vectors and their codes: plain constants, free of numba.

The kernels (:mod:`.dynamics`, :mod:`.core`) and the Python around them (:mod:`.model`) share
these; they live apart from the kernels so that a process running the ahead-of-time compiled
kernels (:mod:`.kernels`) reads them without importing numba.
"""
from . import _dop853_tableau as tab

# Phases of the hybrid model.
UNLOCKED = 0
"""Three-link phase: the swing knee is free."""
LOCKED = 1
"""Two-link phase: the swing knee is locked straight."""
FALLEN = 2
"""Terminal: the walker fell; the state is frozen."""
CAPPED = 3
"""Clutch mode only: the free swing knee rests against its knee cap (straight, pushing into it)."""

# Indices into the constants vector k (see constants()).
(K_H11, K_PL, K_SBL, K_H22U, K_SBLT, K_H33, K_G1, K_PG, K_SBG, K_P2L, K_H22L, K_P2G, K_L, K_LS, K_LT, K_SLOPE,
 K_CSLOPE) = range(17)
N_CONST = 17

# Hybrid state vector.
S_Y, S_T, S_PHASE, S_STANCE, S_STEP, S_FX, S_FY, S_ZPREV, S_ZCUR, S_H, S_TPH = 0, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15
N_STATE = 16

# Integer configuration.
C_METHOD, C_MODEL, C_SCUFF, C_KNEE, C_RECORD, C_CLUTCH0, C_CLUTCH1 = range(7)
N_CFGI = 7
METHOD_ACCURATE, METHOD_THESIS = 0, 1
MODEL_KNEED, MODEL_COMPASS = 0, 1
SCUFF_IGNORE, SCUFF_FALL = 0, 1
KNEE_PASSIVE, KNEE_CLUTCH = 0, 1

# Float configuration.
F_RTOL, F_ATOL, F_DT, F_DTMIN, F_TMAX = range(5)
N_CFGF = 5

# Events.
EV_KNEE_STRIKE, EV_KNEE_CAP, EV_HEEL_STRIKE, EV_FALL, EV_SCUFF = 1, 2, 3, 4, 5
R_NONE, R_BENT_KNEE, R_SCUFF, R_FORWARD, R_BACKWARD, R_TIMEOUT, R_BUCKLE = range(7)
E_TYPE, E_REASON, E_T, E_STANCE, E_STEP, E_YM, E_YP, E_LOSS, E_FX, E_FY, E_PHM, E_PHP = 0, 1, 2, 3, 4, 5, 11, 17, 18, 19, 20, 21
N_EV = 22

# Dense-output segments.
G_T0, G_H, G_TEND, G_FX, G_FY, G_STANCE, G_PHASE, G_Y0, G_F = 0, 1, 2, 3, 4, 5, 6, 7, 13
N_POW = tab.INTERPOLATOR_POWER
N_SEG = 13 + 6 * N_POW

# Return status of run().
ST_DONE, ST_HEELS, ST_SEGFULL, ST_EVFULL, ST_TERRAIN, ST_FALLEN = range(6)

# Guards: value >= 0 is fine, a crossing to < 0 is an event.
GU_FLEX, GU_NEXT, GU_SCUFF, GU_FWD, GU_BACK, GU_UNCAP = range(6)
N_GUARD = 6
