"""Flat-array layouts shared by every DVMPC prediction and solver (SPEC 5.2).

Compiled code cannot take dataclasses, so the prediction works on two flat
``float64`` arrays whose slots are named here, once:

* the **model array** ``mp`` -- every parameter the prediction needs, built
  by :func:`model_array` from :func:`pneumpc.models.packed.pack`;
* the **state vector** ``x`` -- the predicted state at one index ``j`` of
  the horizon (time ``t_k + j Ts``).

The exhaustive (NumPy), the compiled (numba) and the scalar oracle
predictions all read and write these same slots, which is what lets the
tests compare them number by number.

The mode table ``MODE_TABLE`` (rows M1..M5) has the valve commands of
:data:`pneumpc.modes.MODE_VALVES` in columns 0..3 (CV1, CV2, EV1, EV2) and
the DPC pump commands :data:`~pneumpc.modes.MODE_PUMP_A` /
:data:`~pneumpc.modes.MODE_PUMP_B` in columns 4, 5.
"""

from __future__ import annotations

import numpy as np

from pneumpc.errors import PneumpcConfigError
from pneumpc.models.packed import (
    G_K, G_NTANK, G_PATM, G_R, G_RHO0, G_T, G_T0, G_T1,
    GEO_AA, GEO_AB, GEO_L, GEO_M, GEO_VA0, GEO_VB0, GEO_VT, GEO_VT0, GEO_YMAX, GEO_YMIN,
    pack,
)
from pneumpc.modes import MODE_PUMP_A, MODE_PUMP_B, MODE_VALVES
from pneumpc.params import SystemParams

# ---------------------------------------------------------------- model array
M_K, M_R, M_T, M_T0, M_T1, M_PATM, M_RHO0, M_NTANK = range(8)
(M_AA, M_AB, M_L, M_YMIN, M_YMAX, M_VA0, M_VB0, M_VT, M_VT0, M_MASS) = range(8, 18)
M_TS, M_DECAY, M_SP_ON, M_SP_OFF = range(18, 22)
M_VALVE = 22            # 4 valves x (c_choked, c_unchoked, b, power_W)
M_PFLOW = 38            # 2 pumps x 9 flow coefficients
M_PPOW = 56             # 2 pumps x 9 power coefficients
M_PBND = 74             # 2 pumps x (n_min, n_max, P_min, P_max, p_min, p_max, setpoint)
NA_MAX = 4              # ARX autoregressive order, zero padded
NB_MAX = 4              # ARX input order, zero padded
M_ARXA = 88             # 2 pumps x NA_MAX
M_ARXB = 96             # 2 pumps x NB_MAX
M_ARXD = 104            # 2 pumps: input delay (stored as float, used as int)
M_FRS = 106             # friction static, 3
M_FRP = 109             # friction dynamic v > 0, 6
M_FRN = 115             # friction dynamic v < 0, 6
# prediction forms (DVMPCConfig, docs/fidelity.md): data, never module constants (numba
# freezes globals into its cache)
M_NSUB = 121            # explicit-Euler sub-steps of the pressures per Ts (1 = literal)
M_FRULE = 122           # friction rule: 0 literal (static only at v == 0), 1 breakaway
M_VSTICK = 123          # breakaway rule: |v| below this sticks while |F_p| < F_s [m/s]
M_SIZE = 124

# ---------------------------------------------------------------- state vector
X_PA, X_PB, X_PT, X_Y, X_V = range(5)     # [Pa], [Pa], [Pa], [m], [m/s]
X_ACC, X_ACCP = 5, 6                      # yddot[j], yddot[j-1] [m/s^2]
X_SP = 7                                  # VC pump switch S_p[j] (0/1)
X_PC = 8                                  # coil powers CV1, CV2, EV1, EV2 at j [W]
X_EV, X_ECV, X_EP = 12, 13, 14            # energies of the step into j [J]
UH_MAX = 8                                # ARX input history length
X_NA = 15                                 # n_a[j], n_a[j-1], ... (NA_MAX) [RPM]
X_NB = X_NA + NA_MAX                      # n_b history [RPM]
X_UA = X_NB + NA_MAX                      # u_a[j-1], u_a[j-2], ... (UH_MAX) [RPM]
X_UB = X_UA + UH_MAX                      # u_b history [RPM]
X_SIZE = X_UB + UH_MAX

#: circuit codes used by compiled code
DPC, VC = 0, 1

#: rows M1..M5: CV1, CV2, EV1, EV2, pump A (DPC), pump B (DPC)
MODE_TABLE = np.ascontiguousarray(
    np.column_stack([MODE_VALVES, MODE_PUMP_A, MODE_PUMP_B]).astype(np.float64)
)
MODE_TABLE.setflags(write=False)
T_CV1, T_CV2, T_EV1, T_EV2, T_PUMPA, T_PUMPB = range(6)


def model_array(params: SystemParams, *, substeps: int = 1, friction_rule: str = "literal",
                stick_velocity: float = 1e-3) -> np.ndarray:
    """All prediction parameters of ``params`` in one flat array (slots ``M_*``).

    ``substeps`` (>= 1), ``friction_rule`` (``"literal"`` or ``"breakaway"``)
    and ``stick_velocity`` [m/s] are the prediction forms of
    :class:`pneumpc.control.config.DVMPCConfig` (``predict_substeps``,
    ``friction_rule``, ``stick_velocity_m_s``); the defaults are the
    literal SPEC 5.2 reading.

    Raises
    ------
    PneumpcConfigError
        If a motor ARX does not fit the prediction's fixed history buffers
        (``na <= 4``, ``nb <= 4``, ``1 <= delay``, ``delay - 1 + nb <= 8``).
    """
    pk = pack(params)
    mp = np.zeros(M_SIZE, dtype=np.float64)
    g, geo = pk.gas, pk.geom
    mp[M_K], mp[M_R], mp[M_T], mp[M_T0], mp[M_T1] = g[G_K], g[G_R], g[G_T], g[G_T0], g[G_T1]
    mp[M_PATM], mp[M_RHO0], mp[M_NTANK] = g[G_PATM], g[G_RHO0], g[G_NTANK]
    mp[M_AA], mp[M_AB], mp[M_L] = geo[GEO_AA], geo[GEO_AB], geo[GEO_L]
    mp[M_YMIN], mp[M_YMAX] = geo[GEO_YMIN], geo[GEO_YMAX]
    mp[M_VA0], mp[M_VB0], mp[M_VT], mp[M_VT0] = geo[GEO_VA0], geo[GEO_VB0], geo[GEO_VT], geo[GEO_VT0]
    mp[M_MASS] = geo[GEO_M]
    mp[M_TS] = pk.Ts
    mp[M_DECAY] = pk.coil_decay
    mp[M_SP_ON] = params.tank.on_below_Pa
    mp[M_SP_OFF] = params.tank.off_at_Pa
    mp[M_VALVE:M_VALVE + 16] = pk.valves.reshape(-1)
    mp[M_PFLOW:M_PFLOW + 18] = pk.pump_flow.reshape(-1)
    mp[M_PPOW:M_PPOW + 18] = pk.pump_power.reshape(-1)
    mp[M_PBND:M_PBND + 14] = pk.pump_bounds.reshape(-1)
    for p, q in enumerate((params.pumps.A, params.pumps.B)):
        na, nb, d = len(q.arx.a), len(q.arx.b), q.arx.delay
        if na > NA_MAX or nb > NB_MAX or d < 1 or d - 1 + nb > UH_MAX:
            raise PneumpcConfigError(
                f"pump {'AB'[p]} ARX (na={na}, nb={nb}, delay={d}) does not fit the controller's "
                f"prediction: it needs na <= {NA_MAX}, nb <= {NB_MAX}, delay >= 1 and "
                f"delay - 1 + nb <= {UH_MAX}"
            )
        mp[M_ARXA + NA_MAX * p:M_ARXA + NA_MAX * p + na] = q.arx.a
        mp[M_ARXB + NB_MAX * p:M_ARXB + NB_MAX * p + nb] = q.arx.b
        mp[M_ARXD + p] = d
    mp[M_FRS:M_FRS + 3] = pk.fr_static
    mp[M_FRP:M_FRP + 6] = pk.fr_pos
    mp[M_FRN:M_FRN + 6] = pk.fr_neg
    if int(substeps) < 1 or friction_rule not in ("literal", "breakaway") or not stick_velocity >= 0:
        raise PneumpcConfigError(
            f"prediction forms substeps={substeps!r}, friction_rule={friction_rule!r}, "
            f"stick_velocity={stick_velocity!r}: need an integer >= 1, 'literal' or 'breakaway', "
            f"and a velocity >= 0 [m/s]")
    mp[M_NSUB] = int(substeps)
    mp[M_FRULE] = 1.0 if friction_rule == "breakaway" else 0.0
    mp[M_VSTICK] = float(stick_velocity)
    mp.setflags(write=False)
    return mp
