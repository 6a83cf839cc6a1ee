"""The logs of the twin-calibration tests (SPEC 15): a hidden rig, its closed-loop logs, checks.

The logs are made by the twin itself (the closed loop of ``pneumpc run``)
with hidden payload, friction scale and dead volume; the fit starts at the
defaults. The logs carry the experiments' seeded sensor noise (100 Pa on
the pressures in the rig reading) and the encoder's quantisation; the
replay has both off.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pneumpc.experiments.config import apply_overrides
from pneumpc.experiments.registry import get_experiment
from pneumpc.ident.twin import read_log
from pneumpc.runs.runner import simulate_experiment

#: the "true" rig of the tests: the default reading's values moved by +30 %, +20 % and x1.6
#: (relative, so they stay a perturbation of whatever the default reading is)
_D = get_experiment("PTest1")
HIDDEN = {"params.geometry.M": round(1.3 * _D.params.geometry.M, 6),
          "plant.friction_scale": 1.2,
          "params.geometry.V_a0": round(1.6 * _D.params.geometry.V_a0, 12)}
KEYS = ",".join(HIDDEN)


def _log(name: str, extra: dict | None = None) -> pd.DataFrame:
    cfg = apply_overrides(get_experiment(name), {**HIDDEN, **(extra or {})})
    res = simulate_experiment(cfg)
    df = res.to_pandas()
    df.attrs["init_time_s"] = res.init_time_s  # VC pre-charge, as metrics.json holds it
    return df


NOISE_OFF = {"plant.noise_p": 0.0, "plant.noise_y": 0.0, "plant.noise_n": 0.0}


@pytest.fixture(scope="module")
def dpc_log():
    """PTest5-Nm5, 7.5 s, hidden M, friction scale, V_a0 (the experiment's sensor noise, seeded)."""
    return _log("PTest5-Nm5")


def _check_recovered(fit, rtol):
    for k, truth in HIDDEN.items():
        assert fit.fitted[k] == pytest.approx(truth, rel=rtol), k
        assert fit.start[k] != pytest.approx(truth, rel=rtol)  # the fit moved, from the default
        assert np.isfinite(fit.std[k]) and fit.std[k] > 0


def _jittered_log(late: np.ndarray, rig: dict | None = None) -> pd.DataFrame:
    """PTest5-Nm5's logged commands played on the nominal rig (or the one of ``rig``'s
    overrides) with ``late`` commands one sample late, with the experiment's sensor noise (what
    a rig sampling its outputs at its own phase records; the Modbus test's situation without
    its timing)."""
    from pneumpc.ident.twin import fed_commands
    from pneumpc.plant import make_plant

    src = _log("PTest5-Nm5")
    cfg = apply_overrides(get_experiment("PTest5-Nm5"), rig or {})
    plant = make_plant("DPC", cfg.params, cfg.plant)
    plant.reset(seed=11)
    modes, _ = fed_commands(read_log(src, "DPC"), "DPC", late)
    rows = [plant.measure()] + [plant.step(m) for m in modes[:-1]]
    return pd.DataFrame({"t_s": src["t_s"], "y_m": [r.y for r in rows], "pa_Pa": [r.pa for r in rows],
                         "pb_Pa": [r.pb for r in rows], "mode": src["mode"]})
