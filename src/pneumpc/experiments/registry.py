"""The published experiments, by name (SPEC 6.2, 6.3, 5.3).

=================  =======  ==============================================================
name               circuit  what
=================  =======  ==============================================================
PTest1..PTest6     DPC      parameter studies, 7.5 s (SPEC 6.2, DVMPC3P table)
VTest1..VTest6     VC       parameter studies, 7.5 s, tank pre-charged, pre-charge counted
DPC-long           DPC      29 patterns (88.5 s), PTest5 parameters (SPEC 6.3)
VC-long            VC       pre-charge, then 40 patterns, VTest6 parameters (SPEC 6.3)
DPC-long-Nm5       DPC      DPC-long with the PTest5-Nm5 horizon (pneumpc addition, docs/decisions.md D-E)
VC-long-Nm5        VC       VC-long with the VTest6-Nm5 horizon (pneumpc addition)
PTest5-Nm5/-Nm6    DPC      PTest5 weights, Nm = 5 / 6, Ndelta = 3 (long horizon, SPEC 5.3)
VTest6-Nm5/-Nm6    VC       VTest6 weights, Nm = 5 / 6, Ndelta = 3
DPC-SMC, VC-SMC    both     sliding-mode baseline, 7.5 s (SPEC 14; gains: BASELINE_GAINS)
DPC-PID, VC-PID    both     PID-PWM baseline, 7.5 s (SPEC 14; gains: BASELINE_GAINS)
DPC-MPC, VC-MPC    both     conventional linear MPC baseline, 7.5 s (SPEC 19; BASELINE_GAINS)
=================  =======  ==============================================================

Names are case-insensitive. :func:`get_experiment` returns a frozen
:class:`~pneumpc.experiments.config.ExperimentConfig`; change it with
:func:`~pneumpc.experiments.config.apply_overrides`.
"""

from __future__ import annotations

import dataclasses

from pneumpc.errors import PneumpcInputError
from pneumpc.control.config import preset
from pneumpc.control.mpc import MPCConfig
from pneumpc.control.pid import PIDConfig
from pneumpc.control.smc import SMCConfig
from pneumpc.experiments.config import ExperimentConfig
from pneumpc.experiments.config import apply_variant
from pneumpc.experiments.variants import DEFAULT_VARIANT

__all__ = ["EXPERIMENTS", "get_experiment", "experiment_names", "QUICK_SET", "FULL_SET",
           "QUICK_OVERRIDES", "LONG_PAIRS", "BASELINE_GAINS", "BASELINES"]


def _describe(circuit: str, c) -> str:
    """The SPEC 6.2 row of a controller config, as text (made from the config, so it cannot drift)."""
    w = ("w_bi", "w_v", "w_p") if circuit == "DPC" else ("w_i", "w_v", "w_cv")
    energy = [k for k in w[1:] if getattr(c, k) != 0.0]
    weights = (f"tracking terms only, {w[0]}={getattr(c, w[0]):g}" if not energy
               else ", ".join(f"{k}={getattr(c, k):g}" for k in w))
    return f"{circuit}, Np={c.Np} Nm={c.Nm} Ndelta={c.Ndelta}, {weights} (SPEC 6.2)"


def _entry(name: str, circuit: str) -> ExperimentConfig:
    vc = circuit == "VC"
    # the published table, SPEC 6.2 (pneumpc.control.config); the reading is applied after
    controller = preset(name, variant="literal")
    return ExperimentConfig(
        name=name,
        circuit=circuit,
        description=_describe(circuit, controller),
        n_patterns=2,
        controller=controller,
        init_in_totals=vc,
    )


_TABLE = [
    # DVMPC3P on DPC, SPEC 6.2: Np, Nm, Ndelta, w_bi, w_v, w_p
    _entry("PTest1", "DPC"),
    _entry("PTest2", "DPC"),
    _entry("PTest3", "DPC"),
    _entry("PTest4", "DPC"),
    _entry("PTest5", "DPC"),
    _entry("PTest6", "DPC"),
    # DVMPC3V on VC, SPEC 6.2: Np, Nm, Ndelta, w_i, w_v, w_cv; tank pre-charged, pre-charge counted
    _entry("VTest1", "VC"),
    _entry("VTest2", "VC"),
    _entry("VTest3", "VC"),
    _entry("VTest4", "VC"),
    _entry("VTest5", "VC"),
    _entry("VTest6", "VC"),
]

_BY = {c.name: c for c in _TABLE}


def _variant(base: str, name: str, what: str, **changes) -> ExperimentConfig:
    b = _BY[base]
    ctrl = b.controller.replace(**changes.pop("controller", {})) if "controller" in changes else b.controller
    return dataclasses.replace(b, name=name, description=what, controller=ctrl, **changes)


_TABLE += [
    _variant(
        "PTest5", "DPC-long",
        "DPC long-duration test: PTest5 parameters, 29 patterns, 88.5 s (SPEC 6.3)",
        n_patterns=29, long=True,
    ),
    _variant(
        "VTest6", "VC-long",
        "VC long-duration test: tank pre-charged to 200 kPa (reported separately as "
        "initialisation), then 40 patterns with 150/200 kPa replenishment, VTest6 parameters (SPEC 6.3)",
        n_patterns=40, long=True, init_in_totals=False,
    ),
    _variant(
        "PTest5", "DPC-long-Nm5",
        "DPC long-duration test with the long horizon of PTest5-Nm5 (Nm=5, Ndelta=3, Np=15), "
        "29 patterns: the DPC-vs-VC energy comparison where the source's Np=6 stalls (SPEC 5.3)",
        n_patterns=29, long=True, controller={"Nm": 5, "Ndelta": 3},
    ),
    _variant(
        "VTest6", "VC-long-Nm5",
        "VC long-duration test with the long horizon of VTest6-Nm5 (Nm=5, Ndelta=3, Np=15): "
        "pre-charge, then 40 patterns (SPEC 5.3, 6.3)",
        n_patterns=40, long=True, init_in_totals=False, controller={"Nm": 5, "Ndelta": 3},
    ),
    _variant("PTest5", "PTest5-Nm5", "PTest5 weights with a long horizon: Nm=5, Ndelta=3, Np=15 (SPEC 5.3)",
             controller={"Nm": 5, "Ndelta": 3}),
    _variant("PTest5", "PTest5-Nm6", "PTest5 weights with a long horizon: Nm=6, Ndelta=3, Np=18 (SPEC 5.3)",
             controller={"Nm": 6, "Ndelta": 3}),
    _variant("VTest6", "VTest6-Nm5", "VTest6 weights with a long horizon: Nm=5, Ndelta=3, Np=15 (SPEC 5.3)",
             controller={"Nm": 5, "Ndelta": 3}),
    _variant("VTest6", "VTest6-Nm6", "VTest6 weights with a long horizon: Nm=6, Ndelta=3, Np=18 (SPEC 5.3)",
             controller={"Nm": 6, "Ndelta": 3}),
]

#: gains of the baseline controllers (SPEC 14), chosen by the tuning studies
#: studies/tune-*.toml with one rule for all four (docs/baselines.md); every other
#: field keeps its SMCConfig / PIDConfig default
BASELINE_GAINS: dict[str, dict[str, object]] = {
    # studies/tune-dpc-smc.toml on the 0.2 twin (1080 runs), then studies/retune-dpc-smc.toml on
    # the calibrated one (72 runs, D-K8); 0.2 gains: boundary_out=0.03, rest_samples=8
    "DPC-SMC": dict(lam=20.0, boundary_out=0.045, rest_samples=12, strong_above=0.5),
    # studies/tune-vc-smc.toml: 1080 runs, 65 feasible
    "VC-SMC": dict(lam=60.0, boundary_out=0.35, rest_samples=4, strong_above=2.0),
    # studies/tune-dpc-pid.toml on the 0.2 twin (1512 runs), then studies/retune-dpc-pid.toml on
    # the calibrated one (108 runs, D-K8); 0.2 gains: Kp=300, pwm_period_s=0.02
    "DPC-PID": dict(Kp=200.0, Kd=10.0, Ki=20.0, pwm_period_s=0.03, exhaust_above_Pa=130e3),
    # studies/tune-vc-pid.toml: 1512 runs, 93 feasible
    "VC-PID": dict(Kp=100.0, Kd=0.0, Ki=20.0, pwm_period_s=0.03, exhaust_above_Pa=130e3),
    # conventional MPC (SPEC 19, issue 20), horizon 20 (docs/baselines.md section 6):
    # studies/tune-dpc-mpc.toml, 64 runs (+12 of a first grid with w_u = 10), 32 feasible;
    # studies/tune-vc-mpc.toml, a 48-run first grid + 6 runs at its edges, 21 feasible;
    # w_e (chosen at the grid's edge, 3) widened by studies/mpc-energy.toml
    "DPC-MPC": dict(w_u=30.0, pwm_period_s=0.05, w_du=0.1, w_e=30.0),
    "VC-MPC": dict(w_u=300.0, pwm_period_s=0.03, w_du=0.1, w_e=100.0),
}
#: baseline name -> (circuit, kind)
BASELINES: dict[str, tuple[str, str]] = {
    "DPC-SMC": ("DPC", "smc"), "VC-SMC": ("VC", "smc"), "DPC-PID": ("DPC", "pid"), "VC-PID": ("VC", "pid"),
    "DPC-MPC": ("DPC", "mpc"), "VC-MPC": ("VC", "mpc"),  # SPEC 19, issue 20
}
#: baseline kind -> (settings class, what it is)
_KINDS: dict[str, tuple[type, str]] = {
    "smc": (SMCConfig, "sliding-mode control with discrete modes"),
    "pid": (PIDConfig, "PID with PWM valve switching"),
    "mpc": (MPCConfig, "conventional linear MPC (OSQP) with PWM modulation"),
}


def _baseline(name: str) -> ExperimentConfig:
    circuit, kind = BASELINES[name]
    cls, what = _KINDS[kind]
    ctrl = cls(**BASELINE_GAINS[name])
    gains = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in BASELINE_GAINS[name].items())
    return ExperimentConfig(
        name=name, circuit=circuit, n_patterns=2, controller=ctrl, init_in_totals=circuit == "VC",
        description=f"{circuit}, baseline {what}, {gains} "
                    f"({'SPEC 19' if kind == 'mpc' else 'SPEC 14'}, docs/baselines.md)",
    )


_TABLE += [_baseline(n) for n in BASELINES]

#: every registered experiment, by canonical name, in report order, in the default
#: reading of the source (``variant = "rig"``, :mod:`pneumpc.experiments.variants`)
EXPERIMENTS: dict[str, ExperimentConfig] = {
    c.name: apply_variant(c, DEFAULT_VARIANT) for c in _TABLE}

#: what ``pneumpc reproduce`` runs
FULL_SET: tuple[str, ...] = tuple(EXPERIMENTS)
#: what ``pneumpc reproduce --quick`` runs (long tests shortened, see QUICK_OVERRIDES)
QUICK_SET: tuple[str, ...] = ("PTest5", "VTest6", "DPC-long", "VC-long", "DPC-long-Nm5", "VC-long-Nm5")
#: overrides ``--quick`` applies to shorten the long tests
QUICK_OVERRIDES: dict[str, dict[str, str]] = {
    "DPC-long": {"n_patterns": "4"},
    "VC-long": {"n_patterns": "4"},
    "DPC-long-Nm5": {"n_patterns": "4"},
    "VC-long-Nm5": {"n_patterns": "4"},
}
#: long-duration pairs compared in the report: (label, DPC test, VC test)
LONG_PAIRS: tuple[tuple[str, str, str], ...] = (
    ("source settings (PTest5 / VTest6)", "DPC-long", "VC-long"),
    ("long horizon, Nm=5 Ndelta=3 (PTest5-Nm5 / VTest6-Nm5)", "DPC-long-Nm5", "VC-long-Nm5"),
)


def experiment_names() -> list[str]:
    """The canonical names, in report order."""
    return list(EXPERIMENTS)


def get_experiment(name: str) -> ExperimentConfig:
    """The registered experiment called ``name`` (case-insensitive).

    Raises
    ------
    PneumpcInputError
        For an unknown name; the message lists the valid ones.
    """
    key = str(name).strip().lower()
    for canon, cfg in EXPERIMENTS.items():
        if canon.lower() == key:
            return cfg
    raise PneumpcInputError(
        f"unknown experiment {name!r}; valid names (case-insensitive): {', '.join(EXPERIMENTS)}"
    )
