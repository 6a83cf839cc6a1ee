"""Random DVMPC horizon problems for the solver and prediction tests."""

from __future__ import annotations

import numpy as np

from pneumpc.control import layout as L
from pneumpc.control.predict_nb import acceleration_at
from pneumpc.control.solvers import HorizonProblem
from pneumpc.params import DEFAULT_PARAMS

MP = L.model_array(DEFAULT_PARAMS)


def random_state(rng: np.random.Generator, circuit: int) -> np.ndarray:
    """A plausible predicted-state vector at t_k: pressures, position, velocity (sometimes
    exactly 0, the static-friction branch), motor speeds, ARX inputs, coil powers."""
    x = np.zeros(L.X_SIZE)
    x[L.X_PA] = rng.uniform(101325.0, 3.5e5)
    x[L.X_PB] = rng.uniform(101325.0, 3.5e5)
    x[L.X_PT] = rng.uniform(1.3e5, 2.2e5) if circuit == L.VC else 0.0
    x[L.X_Y] = rng.choice([0.0, 0.12, rng.uniform(0.0, 0.12)], p=[0.1, 0.05, 0.85])
    x[L.X_V] = 0.0 if rng.random() < 0.4 else rng.uniform(-0.5, 0.5)
    x[L.X_ACCP] = 0.0 if rng.random() < 0.3 else rng.uniform(-20.0, 20.0)
    x[L.X_SP] = float(rng.random() < 0.5) if circuit == L.VC else 0.0
    x[L.X_PC:L.X_PC + 4] = rng.uniform(0.0, 4.0, 4) * (rng.random(4) < 0.4)
    for off, pump in ((L.X_NA, 0), (L.X_NB, 1)):
        if circuit == L.VC and pump == 1:
            continue
        n0 = rng.choice([0.0, rng.uniform(0.0, 4300.0)])
        x[off] = n0
        x[off + 1] = max(0.0, n0 + rng.uniform(-200.0, 200.0)) if n0 else 0.0
    for off, pump in ((L.X_UA, 0), (L.X_UB, 1)):
        if circuit == L.VC and pump == 1:
            continue
        x[off:off + L.UH_MAX] = 4300.0 * (rng.random(L.UH_MAX) < 0.3)
    x[L.X_ACC] = acceleration_at(x[L.X_PA], x[L.X_PB], x[L.X_Y], x[L.X_V], MP)
    return x


def random_problem(rng: np.random.Generator, circuit: int, nm: int, ndelta: int,
                   d: int | None = None, weights: tuple | None = None) -> HorizonProblem:
    """A random horizon problem (state, committed modes, setpoints, weights, incumbents)."""
    x0 = random_state(rng, circuit)
    d = int(rng.integers(0, 3)) if d is None else d
    Np = nm * ndelta
    committed = rng.integers(0, 5, d).astype(np.int64)
    csp = np.concatenate([[x0[L.X_SP]], (rng.random(d) < 0.5).astype(float)]) \
        if circuit == L.VC else np.zeros(d + 1)
    y_target = rng.uniform(0.0, 0.12)
    yd = np.clip(y_target + np.cumsum(rng.normal(0.0, 0.002, Np)), 0.0, 0.12)
    Ts = DEFAULT_PARAMS.timing.Ts
    i = np.arange(1, Np + 1, dtype=np.float64)
    if weights is None:
        w_abs = rng.choice([0.0, rng.uniform(0.1, 1.0)])
        wE = np.array([rng.choice([0.0, 1.7e-4, 1.8e-3]), rng.choice([0.0, 9e-5, 1.3e-4]),
                       rng.choice([0.0, 1.5e-3, 4e-3])])
    else:
        w_abs, wE = weights[0], np.asarray(weights[1:], dtype=np.float64)
    wabs = w_abs * ((Np - i + 1.0) if circuit == L.DPC else i) * Ts
    inc = rng.integers(0, 5, (2, nm)).astype(np.int64)
    return HorizonProblem(x0=x0, committed=committed, committed_sp=csp, yd=yd, wabs=wabs,
                          wE=wE, nm=nm, ndelta=ndelta, circuit=circuit, incumbents=inc)
