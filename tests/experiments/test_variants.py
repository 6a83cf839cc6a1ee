"""Readings of the source (SPEC 5.3 [revised], 10.2): the literal reading is exactly
pneumpc 0.1.0, the variant key is applied first, ``model.*`` reaches only the
controller's prediction."""

from __future__ import annotations


import numpy as np
import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import apply_overrides, config_to_toml
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.runner import run_metrics, simulate_experiment
from pneumpc.experiments.config import variant_values
from pneumpc.experiments.variants import VARIANT_KEYS, VARIANTS

#: metrics of pneumpc 0.1.0 (`make reproduce` on main before the variants existed):
#: rmse_mm, energy_J.system, stalled
OLD = {
    "PTest1": (42.9546135914933, 11.487300587295952, True),
    "PTest5": (66.1085524848784, 0.0, True),
    "PTest4": (9.212964545464605, 90.71799119194041, False),
    "VTest1": (2.856449167308298, 437.13012581373744, False),
}


@pytest.mark.parametrize("name", list(OLD))
def test_literal_reading_is_exactly_the_old_one(name):
    cfg = apply_overrides(get_experiment(name), {"variant": "literal"})
    res = simulate_experiment(cfg)
    m = run_metrics(cfg, res.to_pandas(), res)
    rmse, energy, stalled = OLD[name]
    assert m["rmse_mm"] == pytest.approx(rmse, rel=1e-12, abs=1e-12)
    assert m["energy_J"]["system"] == pytest.approx(energy, rel=1e-12, abs=1e-12)
    assert m["stalled"] is stalled


def test_literal_ptest5_stalls_and_the_default_does_not():
    """The regression the issue asks for: with the printed reading PTest5 never moves."""
    lit = apply_overrides(get_experiment("PTest5"), {"variant": "literal"})
    res = simulate_experiment(lit)
    assert run_metrics(lit, res.to_pandas(), res)["stalled"] is True
    rig = get_experiment("PTest5")
    assert rig.variant == "rig"
    res = simulate_experiment(rig)
    assert run_metrics(rig, res.to_pandas(), res)["stalled"] is False


def test_variant_is_applied_first_and_sets_every_key():
    base = get_experiment("PTest3")
    a = apply_overrides(base, {"controller.pump_tau_s": 0.2, "variant": "literal"})
    assert a.variant == "literal"
    assert a.controller.pump_tau_s == 0.2        # set after the variant, so it stays
    assert a.controller.pump_model == variant_values("literal")["controller.pump_model"]
    for name in VARIANTS:
        vals = variant_values(name)
        assert set(vals) == set(VARIANT_KEYS)
        cfg = apply_overrides(base, {"variant": name})
        from pneumpc.experiments.config import get_key

        for k, v in vals.items():
            assert get_key(cfg, k) == v
    # the published weights and horizons are never touched by a variant
    lit = apply_overrides(base, {"variant": "literal"})
    for f in ("Nm", "Ndelta", "Np", "w_bi", "w_v", "w_p"):
        assert getattr(lit.controller, f) == getattr(base.controller, f)
    assert config_fingerprint(lit) != config_fingerprint(base)
    with pytest.raises(PneumpcConfigError, match="'rig', 'rig-0.2', 'literal'"):
        apply_overrides(base, {"variant": "rigg"})


def test_model_overrides_reach_only_the_controller(tmp_path):
    from pneumpc.experiments.build import make_parts
    from pneumpc.experiments.config import load_config_file

    cfg = apply_overrides(get_experiment("PTest5"), {
        "variant": "literal", "model.pumps.A.arx.a": "[0.2]", "model.pumps.A.arx.b": "[0.8]",
        "model.geometry.M": "1.3"})
    assert cfg.params.geometry.M == 1.0 and cfg.model_params.geometry.M == 1.3
    plant, ctrl, _sup, _sp = make_parts(cfg)
    assert plant.params.pumps.A.arx.a == (1.7770, -0.7913)
    assert ctrl.params.pumps.A.arx.a == (0.2,) and ctrl.params.geometry.M == 1.3
    # a TOML round trip keeps the model section
    p = tmp_path / "c.toml"
    p.write_text(config_to_toml(cfg))
    back = load_config_file(get_experiment("PTest5"), p)
    assert back.variant == "literal" and dict(back.model) == dict(cfg.model)
    assert config_fingerprint(back) == config_fingerprint(cfg)
    with pytest.raises(PneumpcConfigError, match="model.geometry.M"):
        apply_overrides(cfg, {"model.geometry.M": "-1"})


def test_pump_models_are_arx_forms():
    from pneumpc.control.pump_model import prediction_arx
    from pneumpc.params import DEFAULT_PARAMS

    arx = DEFAULT_PARAMS.pumps.A.arx
    assert prediction_arx(arx, "arx", 2, 0.01, 0.05, 1) is arx
    assert prediction_arx(arx, "arx-command", 2, 0.01, 0.05, 1).delay == 1
    assert prediction_arx(arx, "arx-command", 1, 0.01, 0.05, 1).delay == 1
    lag = prediction_arx(arx, "lag", 2, 0.01, 0.05, 3)
    assert lag.a[0] == pytest.approx(np.exp(-0.2)) and lag.dc_gain == pytest.approx(1.0)
    assert lag.delay == 3
    sp = prediction_arx(arx, "setpoint", 2, 0.01, 0.05, 1)
    assert sp.a == (0.0,) and sp.b == (1.0,)


def test_direct_pump_path_moves_the_pump_two_samples_earlier():
    """D-V1: with the pump command outside the valves' delay line, the speed first
    responds ARX-delay samples after the command instead of d + ARX-delay."""
    from pneumpc.plant import DPCPlant, PlantOptions

    first = {}
    for path in ("stacked", "direct"):
        plant = DPCPlant(options=PlantOptions(pump_command_path=path))
        plant.reset()
        for k in range(1, 12):
            m = plant.step(2)
            if m.n_a > 0.0:
                first[path] = k
                break
    assert first["direct"] == 2 and first["stacked"] == 4
    with pytest.raises(PneumpcConfigError, match="pump_command_path"):
        PlantOptions(pump_command_path="sideways")
