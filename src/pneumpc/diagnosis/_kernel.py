"""Compiled model rates for the residual generator (SPEC 20, from the prediction model of SPEC 5.2).

One call per sample evaluates the controller's own model -- the same
``_pressure_step`` of :mod:`pneumpc.control.predict_nb` the DVMPC solvers
use -- at the measured state for every mode (and, VC, both pump switches),
so the residual generator can compare the measured change with the change
the model expects for each command that may be in force.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneumpc.control.layout import MODE_TABLE, X_PA, X_PB, X_PT, X_SIZE
from pneumpc.control.predict_nb import _pressure_step, acceleration_at_nb

__all__ = ["model_rates", "model_acceleration"]


@njit(cache=True)
def model_rates(pa, pb, pt, y, v, na, nb, circuit, mp, tab, out):  # pragma: no cover - compiled
    """``out[m, s, c]``: dP/dt [Pa/s] of chamber A (c=0), B (1), tank (2) in mode ``m``
    (0..4 = M1..M5) with the VC pump switch ``s`` (0/1), at the given state (SPEC 2.2-2.4)."""
    buf = np.empty(X_SIZE)
    for m in range(5):
        for s in range(2):
            _pressure_step(pa, pb, pt, y, v, float(s), na, nb, m, circuit, mp, tab, 1.0, buf)
            out[m, s, 0] = buf[X_PA] - pa
            out[m, s, 1] = buf[X_PB] - pb
            out[m, s, 2] = buf[X_PT] - pt


@njit(cache=True)
def model_acceleration(pa, pb, y, v, mp):  # pragma: no cover - compiled
    """Acceleration [m/s^2] of the prediction model at a state (SPEC 2.2, 2.7)."""
    return acceleration_at_nb(pa, pb, y, v, mp)


TABLE = MODE_TABLE


# --------------------------------------------------------------------------------------------
# The residual generator's and the detector's per-sample work, compiled (issue 19: <= 0.1 ms per
# sample, SPEC 20). Each is a port of the Python reference (residuals._PythonResidualGenerator,
# detector._PythonFaultDetector), operation for operation in the same order, so that its results
# are bit-identical to it (tests/diagnosis/test_compiled.py; D-DG10). The state lives in flat
# arrays the Python classes own; the offsets below name their slots.

# generator configuration, int64 array ``C``
C_D, C_EXTRA, C_CODE, C_H, C_NPUMP = 0, 1, 2, 3, 4
C_NA, C_NB, C_DEL, C_AMAX, C_BMAX = 5, 7, 9, 11, 12   # per pump: len(a), len(b), delay
C_SIZE = 13
# generator configuration, float64 array ``P`` (ARX coefficients from P_ARX: a[p] then b[p])
P_TS, P_LAG, P_GAIN, P_YMIN, P_YMAX, P_TWO, P_ARX = 0, 1, 2, 3, 4, 5, 6
# generator state, float64 array ``F`` (the motor-input ring, 2 x H, from F_U)
F_PREV = 0        # y, pa, pb, pt, n_a, n_b at k-1 (the generator's reading order)
F_PINV = 6        # lag-inverted pressures at k-1
F_ACC = 9         # model acceleration at k-1 [m/s^2]
F_Y2 = 10         # y at k-2 [m]
F_TPREV = 11      # the previous reading's clock [s]
F_ESTY = 12       # the velocity estimator's last valid position [m]
F_PEST = 13       # the model's estimate of pa, pb, pt [Pa]
F_EXF = 16        # exhaust fraction, pa and pb [-]
F_VR = 18         # valve rates, pa and pb: measured, hold, charge, exhaust [Pa/s]
F_NPRED = 26      # one-step ARX prediction per motor [RPM]
F_RP = 28         # model rates at k-1, [mode 5][switch 2][p 3] [Pa/s]
F_NOBS = 58       # motor observers, [pump 2][alignment 3][history 4] [RPM]
F_U = 82          # motor input of each command issued, ring [pump 2][H] [RPM]
# generator state, int64 array ``I`` (the command ring, mode then switch, 2 x H, from I_CMD)
I_HASPREV, I_HASRATES, I_SAMEPREV, I_NINIT, I_SP, I_INF, I_UNAMB, I_TRUST = 0, 1, 2, 3, 5, 6, 9, 12
I_GAPS, I_HEAD, I_ESTGAP, I_CMD = 15, 16, 17, 18

# detector configuration, float64 ``DP``: scale, h, spike, flat (-1: no test) per channel, nu, 2.0
DP_SCALE, DP_H, DP_SPIKE, DP_FLAT, DP_NU, DP_TWO, DP_SIZE = 0, 6, 12, 18, 24, 25, 26
# detector state, float64 ``DF``
DF_GP, DF_GM, DF_EV, DF_HYP, DF_YLAST, DF_LAST, DF_MLOW, DF_PEND, DF_GMAX, DF_Z = (
    0, 6, 12, 72, 192, 193, 199, 201, 207, 213)
DF_SIZE = 219
# detector state, int64 ``DI``: evidence contexts in insertion order, hypotheses present, ...
DI_EVN, DI_EVORD, DI_HYPSET, DI_SINCE, DI_YSAME, DI_SAME, DI_QUIET, DI_K, DI_DEG = (
    0, 12, 72, 132, 144, 145, 151, 152, 153)
# would an alarm be new, would it degrade: [test 3 (missing, flat, spike)][channel 6]; live channels
DI_EMIT, DI_DEGR, DI_LIVE = 159, 177, 195
# 1 if the pressures were not judged at this sample (a position jump, see ``detector_step``)
DI_MUTED = 201
DI_SIZE = 202
# events, float64 ``EV`` [n][E_SIZE]; a CUSUM event of a chamber also carries its context's two
# valve-hypothesis misfits and whether any sample weighed them (E_E0, E_E1, E_HAS; D-DG11)
(E_TEST, E_CH, E_S, E_STAT, E_CTX, E_LOW, E_OTHER, E_FROZEN, E_FRAC, E_E0, E_E1, E_HAS,
 E_SIZE) = range(13)
EV_MAX = 64
T_MISSING, T_FLAT, T_SPIKE, T_CUSUM = 0, 1, 2, 3
#: context codes (the strings of the Python reference)
CTX_NAMES = ("-", "charge", "exhaust", "hold", "pump")


@njit(cache=True)
def generator_step(x, F, I, P, C, mp, tab, r):  # pragma: no cover - compiled
    """One update of the residual generator (``ResidualGenerator.update``, SPEC 20).

    ``x``: the reading y, pa, pb, pt, n_a, n_b, t (non-finite allowed); ``r``: the residuals out,
    in ``CHANNELS`` order (pa, pb, pt, n_a, n_b, y). State in ``F``/``I`` (offsets above)."""
    nan = np.nan
    inf = np.inf
    Ts = P[P_TS]
    d = C[C_D]
    H = C[C_H]
    code = C[C_CODE]
    z = np.empty(6)
    for j in range(6):
        v = x[j]
        z[j] = v if (v == v and v != inf and v != -inf) else nan
    t = x[6]
    if not (t == t and t != inf and t != -inf):
        t = nan
    tp = F[F_TPREV]
    gap = t == t and tp == tp and abs(t - tp - Ts) > 0.5 * Ts
    F[F_TPREV] = t
    if gap:
        _drop_previous(F, I)
    if code == 0:
        z[3] = nan
    for j in range(6):
        r[j] = nan
    a = P[P_LAG]
    hasprev = I[I_HASPREV] != 0
    pinv = np.empty(3)
    if hasprev:
        for i in range(3):
            pinv[i] = (z[1 + i] - a * F[F_PREV + 1 + i]) / (1.0 - a)
    else:
        for i in range(3):
            pinv[i] = z[1 + i]
    head = I[I_HEAD]
    if I[I_HASRATES] != 0:
        ncand = C[C_EXTRA] + 1
        cm = np.empty(ncand, np.int64)
        cs = np.empty(ncand, np.int64)
        same = True
        for jj in range(ncand):
            pos = (head - 1 - (d + jj)) % H
            cm[jj] = I[I_CMD + pos]
            cs[jj] = I[I_CMD + H + pos]
            if cm[jj] != cm[0] or cs[jj] != cs[0]:
                same = False
        same_prev = I[I_SAMEPREV] != 0
        for ci in range(3):
            meas_rate = (pinv[ci] - F[F_PINV + ci]) / Ts
            if meas_rate != meas_rate or meas_rate == inf or meas_rate == -inf:
                continue
            best = inf
            bm = 0
            bs = 0
            for jj in range(ncand):
                res = meas_rate - F[F_RP + cm[jj] * 6 + cs[jj] * 3 + ci]
                if abs(res) < abs(best):
                    best = res
                    bm = cm[jj]
                    bs = cs[jj]
            if ci == 2:
                I[I_SP] = bs
            r[ci] = best if (same and same_prev) else nan
            I[I_INF + ci] = bm
            I[I_UNAMB + ci] = 1 if same else 0
            if ci < 2:
                hold = F[F_RP + ci]
                chg = F[F_RP + (1 + ci) * 6 + bs * 3 + ci]        # M2 / M3
                exh = F[F_RP + (3 + ci) * 6 + ci]                 # M4 / M5
                F[F_EXF + ci] = best / (exh - hold) if exh != hold else nan
                o = F_VR + 4 * ci
                F[o] = meas_rate
                F[o + 1] = hold
                F[o + 2] = chg
                F[o + 3] = exh
        I[I_SAMEPREV] = 1 if same else 0
    else:
        I[I_SAMEPREV] = 0
    # motors: one ARX observer per input alignment (SPEC 2.6)
    g = P[P_GAIN]
    amax = C[C_AMAX]
    bmax = C[C_BMAX]
    for p in range(C[C_NPUMP]):
        n = z[4 + p]
        if n != n:
            continue
        ob = F_NOBS + 12 * p
        if I[I_NINIT + p] == 0:
            for q in range(12):
                F[ob + q] = n
            I[I_NINIT + p] = 1
            continue
        na = C[C_NA + p]
        nb = C[C_NB + p]
        base = C[C_DEL + p] + d
        oa = P_ARX + p * amax
        obb = P_ARX + 2 * amax + p * bmax
        best = inf
        pred = nan
        for q in range(3):
            sh = q - 1
            oq = ob + 4 * q
            acc = 0.0
            for i in range(na):
                acc += P[oa + i] * F[oq + i]
            for j in range(nb):
                idx = base + j + sh
                back = idx if idx > 1 else 1
                acc += P[obb + j] * F[F_U + p * H + (head - back) % H]
            res = n - acc
            F[oq + 3] = F[oq + 2]
            F[oq + 2] = F[oq + 1]
            F[oq + 1] = F[oq]
            F[oq] = acc + g * res
            if abs(res) < abs(best):
                best = res
                pred = acc
        r[3 + p] = best
        F[F_NPRED + p] = pred
    if gap:
        r[3] = nan
        r[4] = nan
    # position: second difference against the model's acceleration at k-1
    hasprev = I[I_HASPREV] != 0
    y = z[0]
    if hasprev:
        v = (y - 2.0 * F[F_PREV] + F[F_Y2]) / (Ts * Ts) - F[F_ACC]
        if v == v:
            r[5] = v
    _advance(z, pinv, F, I, P, C, mp, tab)


@njit(cache=True)
def _drop_previous(F, I):  # pragma: no cover - compiled
    I[I_HASPREV] = 0
    I[I_HASRATES] = 0
    F[F_ACC] = np.nan
    F[F_Y2] = np.nan
    I[I_SAMEPREV] = 0
    I[I_GAPS] += 1


@njit(cache=True)
def _advance(z, pinv, F, I, P, C, mp, tab):  # pragma: no cover - compiled
    """The model at this sample's state, for the next update (``_advance`` of the reference)."""
    nan = np.nan
    Ts = P[P_TS]
    H = C[C_H]
    code = C[C_CODE]
    pe = np.empty(3)
    if I[I_HASRATES] != 0:
        pos = (I[I_HEAD] - 1 - C[C_D]) % H
        o = F_RP + I[I_CMD + pos] * 6 + I[I_CMD + H + pos] * 3
        for i in range(3):
            pe[i] = F[F_PEST + i] + Ts * F[o + i]
    else:
        for i in range(3):
            pe[i] = F[F_PEST + i]
    for ci in range(3):
        if pinv[ci] == pinv[ci] and I[I_TRUST + ci] != 0:
            pe[ci] = pinv[ci]
    for i in range(3):
        F[F_PEST + i] = pe[i]
    y_raw = z[0]
    if y_raw == y_raw:
        # VelocityEstimator(zero_into_stops=True): clamp, velocity, accept (SPEC 3, D-C3)
        ymin = P[P_YMIN]
        ymax = P[P_YMAX]
        y = ymin if ymin > y_raw else y_raw
        y = ymax if ymax < y else y
        yp = F[F_ESTY]
        v = 0.0 if math.isnan(yp) else (y - yp) / (I[I_ESTGAP] * Ts)
        if (y <= ymin and v < 0.0) or (y >= ymax and v > 0.0):
            v = 0.0
        F[F_ESTY] = y
        I[I_ESTGAP] = 1
    else:
        I[I_ESTGAP] += 1                 # reject(NaN): the gap to the last valid one grows
        y = nan
        v = 0.0
    pa = pe[0]
    pb = pe[1]
    pt = pe[2] if code == 1 else 0.0
    na = z[4] if z[4] == z[4] else 0.0
    nb = z[5] if z[5] == z[5] else 0.0
    if pa == pa and pb == pb and y == y and pt == pt:
        model_rates(pa, pb, pt, y, v, na, nb, code, mp, tab, F[F_RP:F_RP + 30].reshape((5, 2, 3)))
        I[I_HASRATES] = 1
        F[F_ACC] = acceleration_at_nb(pa, pb, y, v, mp)
    else:
        I[I_HASRATES] = 0
        F[F_ACC] = nan
    F[F_Y2] = F[F_PREV] if I[I_HASPREV] != 0 else nan
    for j in range(6):
        F[F_PREV + j] = z[j]
    I[I_HASPREV] = 1
    for i in range(3):
        F[F_PINV + i] = pinv[i]


@njit(cache=True)
def detector_step(x, F, I, P, C, mp, tab, r, DP, DF, DI, EV):  # pragma: no cover - compiled
    """One update of the fault detector (``FaultDetector.update``, SPEC 20): the generator's step,
    then the flat-line / missing tests, the spike rule and the CUSUMs; returns the number of
    events written to ``EV`` (the tests that fired, with what isolation needs). ``x``: the reading
    y, pa, pb, pt, n_a, n_b, t as the detector reads it (non-finite kept)."""
    generator_step(x, F, I, P, C, mp, tab, r)
    n_ev = 0
    k = DI[DI_K]
    for i in range(6):
        DF[DF_Z + i] = r[i] / DP[DP_SCALE + i]
    # raw readings in CHANNELS order (pa, pb, pt, n_a, n_b, y) from the reading order
    yv = x[0]
    DI[DI_YSAME] = DI[DI_YSAME] + 1 if yv == DF[DF_YLAST] else 0
    DF[DF_YLAST] = yv
    for i in range(6):
        if DI[DI_LIVE + i] == 0:
            continue
        v = x[0] if i == 5 else x[1 + i]
        if not (v == v and v != np.inf and v != -np.inf):
            if DI[DI_DEG + i] == 0 and DI[DI_EMIT + T_MISSING * 6 + i] != 0:
                n_ev = _event(EV, n_ev, T_MISSING, i, 0, 1.0, 0, False, False, False, np.nan,
                              np.nan, np.nan, False)
                if DI[DI_DEGR + T_MISSING * 6 + i] != 0:
                    DI[DI_DEG + i] = 1
            DI[DI_SAME + i] = 0
            continue
        lim = DP[DP_FLAT + i]
        if lim >= 0.0:
            DI[DI_SAME + i] = DI[DI_SAME + i] + 1 if v == DF[DF_LAST + i] else 0
            if DI[DI_SAME + i] + 1 > lim and DI[DI_DEG + i] == 0 \
                    and DI[DI_EMIT + T_FLAT * 6 + i] != 0:
                n_ev = _event(EV, n_ev, T_FLAT, i, 0, float(DI[DI_SAME + i] + 1), 0, False,
                              False, False, np.nan, np.nan, np.nan, False)
                if DI[DI_DEGR + T_FLAT * 6 + i] != 0:
                    DI[DI_DEG + i] = 1
        DF[DF_LAST + i] = v
    # the position first: a jump of it mutes the pressures for this sample and the next two
    zy = DF[DF_Z + 5]
    if zy == zy and abs(zy) > DP[DP_SPIKE + 5]:
        DI[DI_QUIET] = 3
    feed = np.empty(2)
    DI[DI_MUTED] = 1 if DI[DI_QUIET] > 0 else 0
    for oi in range(6):
        i = 5 if oi == 0 else oi - 1
        zi = DF[DF_Z + i]
        if i < 3 and DI[DI_QUIET] > 0:
            DF[DF_PEND + i] = 0.0
            continue
        if zi != zi or DI[DI_DEG + i] != 0:
            DF[DF_PEND + i] = 0.0
            continue
        motor = i == 3 or i == 4
        if motor:
            p = i - 3
            DF[DF_MLOW + p] = 0.9 * DF[DF_MLOW + p] + 0.1 * (0.0 if 0.0 < zi else zi)
            nfeed = 1
            feed[0] = zi
        else:
            pend = DF[DF_PEND + i]
            spk = DP[DP_SPIKE + i]
            if pend != 0.0 and zi * pend < 0.0 and abs(zi) > 0.5 * spk:
                DF[DF_PEND + i] = 0.0
                if DI[DI_EMIT + T_SPIKE * 6 + i] != 0:
                    n_ev = _event(EV, n_ev, T_SPIKE, i, 0, abs(pend), 0, False, False, False,
                                  np.nan, np.nan, np.nan, False)
                continue
            nfeed = 0
            if abs(zi) > spk:
                if pend != 0.0:
                    feed[0] = pend
                    nfeed = 1
                DF[DF_PEND + i] = zi
            else:
                if pend != 0.0:
                    feed[0] = pend
                    nfeed = 1
                feed[nfeed] = zi
                nfeed += 1
                DF[DF_PEND + i] = 0.0
        for f in range(nfeed):
            n_ev = _cusum(i, feed[f], k, F, I, DP, DF, DI, EV, n_ev)
    if DI[DI_QUIET] > 0:
        DI[DI_QUIET] -= 1
    DI[DI_K] = k + 1
    return n_ev


@njit(cache=True)
def _event(EV, n, test, i, s, stat, ctx, low, other, frozen, frac, e0, e1,
           has):  # pragma: no cover - compiled
    if n < EV.shape[0]:
        EV[n, E_TEST] = test
        EV[n, E_CH] = i
        EV[n, E_S] = s
        EV[n, E_STAT] = stat
        EV[n, E_CTX] = ctx
        EV[n, E_LOW] = 1.0 if low else 0.0
        EV[n, E_OTHER] = 1.0 if other else 0.0
        EV[n, E_FROZEN] = 1.0 if frozen else 0.0
        EV[n, E_FRAC] = frac
        EV[n, E_E0] = e0
        EV[n, E_E1] = e1
        EV[n, E_HAS] = 1.0 if has else 0.0
    return n + 1


@njit(cache=True)
def _context(i, I):  # pragma: no cover - compiled
    """The command in force for channel ``i``: 0 "-", 1 charge, 2 exhaust, 3 hold, 4 pump."""
    if i >= 3:
        return 0
    if i == 2:
        return 4 if I[I_SP] != 0 else 3
    m = I[I_INF + i]
    if m == 1 + i:
        return 1
    if m == 3 + i:
        return 2
    return 3


@njit(cache=True)
def _cusum(i, zi, k, F, I, DP, DF, DI, EV, n_ev):  # pragma: no cover - compiled
    """One step of channel ``i``'s two-sided CUSUM (``FaultDetector._cusum`` of the reference)."""
    nu = DP[DP_NU]
    if DF[DF_GP + i] == 0.0 and DF[DF_GM + i] == 0.0 and -nu <= zi <= nu:
        return n_ev
    ctx = _context(i, I)
    chamber = i < 2
    for s in range(2):
        go = (DF_GP if s == 0 else DF_GM) + i
        inc = (zi if s == 0 else -zi) - nu
        if DF[go] == 0.0 and inc > 0:
            DI[DI_SINCE + 2 * i + s] = k
        gv = DF[go] + inc
        DF[go] = gv if gv > 0.0 else 0.0
        en = DI_EVN + 2 * i + s                  # contexts with evidence, in insertion order
        eo = DI_EVORD + 10 * i + 5 * s
        ev = DF_EV + 10 * i + 5 * s
        hs = DI_HYPSET + 10 * i + 5 * s
        if DF[go] == 0.0:
            DI[en] = 0
            if chamber:
                for c in range(5):
                    DI[hs + c] = 0
        elif inc > 0:
            found = False
            for j in range(DI[en]):
                if DI[eo + j] == ctx:
                    found = True
            if found:
                DF[ev + ctx] = DF[ev + ctx] + inc
            else:
                DI[eo + DI[en]] = ctx
                DI[en] += 1
                DF[ev + ctx] = 0.0 + inc
            if chamber:
                _weigh(i, s, ctx, F, DP, DF, DI)
        if DF[go] > DF[DF_GMAX + i]:
            DF[DF_GMAX + i] = DF[go]
        if DF[go] > DP[DP_H + i]:
            # the context that built most of the statistic (the first such, as max() over a dict)
            if DI[en] > 0:
                context = DI[eo]
                for j in range(1, DI[en]):
                    if DF[ev + DI[eo + j]] > DF[ev + context]:
                        context = DI[eo + j]
            else:
                context = ctx
            low = False
            other = False
            frozen = False
            frac = np.nan
            e0 = np.nan
            e1 = np.nan
            has = False
            if chamber:
                low = DF[DF_MLOW + i] < -0.5
                ho = DF_HYP + 20 * i + 10 * s + 2 * context
                has = DI[hs + context] != 0
                if has:
                    e0 = DF[ho]
                    e1 = DF[ho + 1]
                other = has and DF[ho] - DF[ho + 1] > DP[DP_H + i]
                jo = 1 - i
                g_other = DF[DF_GM + jo] if s == 0 else DF[DF_GP + jo]
                frozen = DI[DI_YSAME] >= k - DI[DI_SINCE + 2 * i + s] and g_other > 0.0
                frac = F[F_EXF + i]
            n_ev = _event(EV, n_ev, T_CUSUM, i, s, DF[go], context, low, other, frozen, frac,
                          e0, e1, has)
            DF[go] = 0.0
            DI[en] = 0
            if chamber:
                for c in range(5):
                    DI[hs + c] = 0
    return n_ev


@njit(cache=True)
def _weigh(i, s, ctx, F, DP, DF, DI):  # pragma: no cover - compiled
    """The valve hypotheses' misfit of this sample (``FaultDetector._weigh`` of the reference)."""
    o = F_VR + 4 * i
    mr = F[o]
    hold = F[o + 1]
    chg = F[o + 2]
    exh = F[o + 3]
    sc = DP[DP_SCALE + i]
    if not abs(chg + exh - 2.0 * hold) > DP[DP_NU] * sc:
        return
    hs = DI_HYPSET + 10 * i + 5 * s + ctx
    ho = DF_HYP + 20 * i + 10 * s + 2 * ctx
    if DI[hs] == 0:
        DI[hs] = 1
        DF[ho] = 0.0
        DF[ho + 1] = 0.0
    # ``** 2`` of the reference is libm's pow(x, 2.0), which differs from x * x in the last bit for
    # ~0.1 % of arguments; the exponent comes from the array so that the compiler cannot fold the
    # call into x * x
    two = DP[DP_TWO]
    DF[ho] += ((mr - hold) / sc) ** two
    DF[ho + 1] += ((mr - (chg + exh - hold)) / sc) ** two
