"""Parameters: defaults of SPEC 2, TOML round trip, overrides, validation messages."""

from __future__ import annotations

import dataclasses
import math

import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.params import (
    DEFAULT_PARAMS,
    ARXParams,
    Geometry,
    SystemParams,
    ValveParams,
    ValveSet,
    field_info,
    load_params,
    params_from_dict,
    params_to_dict,
    save_params,
    with_overrides,
)

SOURCES = {"given", "assumed", "calibrated"}


# --------------------------------------------------------------------------
# defaults
# --------------------------------------------------------------------------


def test_defaults_are_spec_2_1():
    p = DEFAULT_PARAMS
    assert (p.gas.K, p.gas.R, p.gas.T, p.gas.P_atm, p.gas.rho0) == (1.4, 287.0, 293.15, 101325.0, 1.185)
    g = p.geometry
    assert g.A_a == math.pi * 0.012**2
    assert g.A_rod == math.pi * 0.003175**2
    assert (g.L, g.y_min, g.y_max, g.V_a0, g.V_b0, g.V_t, g.V_t0, g.M) == (
        0.127, 0.0, 0.12, 5e-6, 5e-6, 2.0e-3, 1e-5, 1.0)
    assert (p.timing.Ts, p.timing.d_sw, p.timing.d_hw, p.timing.delay) == (0.01, 1, 1, 2)
    assert (p.tank.precharge_Pa, p.tank.on_below_Pa, p.tank.off_at_Pa) == (200e3, 150e3, 200e3)
    assert p.pumps.A.arx.a == (1.7770, -0.7913) and p.pumps.A.arx.b == (0.0143,)
    assert p.pumps.B.arx.a == (1.7790, -0.7994) and p.pumps.B.arx.b == (0.0204,)
    assert (p.pumps.A.stall_pressure, p.pumps.B.stall_pressure) == (530e3, 480e3)
    for pp in (p.pumps.A, p.pumps.B):
        assert (pp.n_min, pp.n_max, pp.P_min, pp.P_max, pp.p_min) == (0.0, 4700.0, 101325.0, 500e3, 0.0)
        assert pp.p_max == pytest.approx(155.5348, rel=1e-6)  # the calibrated bound, 7 digits
    assert p.friction.static == (394.11, -1.08, 0.6)
    assert p.gas.n_tank == 1.0


# --------------------------------------------------------------------------
# TOML round trip
# --------------------------------------------------------------------------


def test_toml_round_trip_defaults(tmp_path):
    f = tmp_path / "p.toml"
    save_params(DEFAULT_PARAMS, f)
    # exact dataclass equality: TOML floats are written with repr() precision
    assert load_params(f) == DEFAULT_PARAMS


def test_toml_round_trip_modified(tmp_path):
    p = with_overrides(DEFAULT_PARAMS, {
        "geometry.M": 2.345678901234567, "gas.n_tank": 1.4, "valves.EV2.b": 0.61,
        "pumps.B.arx.a": [1.5, -0.6, 0.01], "pumps.B.arx.delay": 3, "timing.d_hw": 0,
        "friction.static": [1.0, 0.0, 0.5], "pumps.A.p_max": 152.8, "gas.T": 300.123456789012,
    })
    assert p != DEFAULT_PARAMS
    f = tmp_path / "mod.toml"
    save_params(p, f)
    q = load_params(f)
    assert q == p
    assert isinstance(q.pumps.B.arx.delay, int) and isinstance(q.pumps.B.arx.a, tuple)
    # a partial file keeps the base for the missing keys
    g = tmp_path / "partial.toml"
    g.write_text("[geometry]\nM = 3.0\n")
    assert load_params(g).geometry.M == 3.0
    assert load_params(g, base=p).valves.EV2.b == 0.61


def test_load_errors(tmp_path):
    with pytest.raises(PneumpcConfigError, match="does not exist"):
        load_params(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry\nM = 1")
    with pytest.raises(PneumpcConfigError, match="not valid TOML"):
        load_params(bad)


def test_dict_round_trip():
    assert params_from_dict(params_to_dict(DEFAULT_PARAMS)) == DEFAULT_PARAMS
    assert params_from_dict({}) == DEFAULT_PARAMS


# --------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------


def test_with_overrides_parses_strings():
    p = with_overrides(DEFAULT_PARAMS, {"geometry.M": "2.5", "pumps.A.arx.delay": "3",
                                        "friction.static": "[1, 2, 3]", "timing.Ts": "0.02"})
    assert p.geometry.M == 2.5
    assert p.pumps.A.arx.delay == 3 and isinstance(p.pumps.A.arx.delay, int)
    assert p.friction.static == (1.0, 2.0, 3.0)
    assert p.timing.Ts == 0.02
    # an integer literal for a float field becomes a float
    q = with_overrides(DEFAULT_PARAMS, {"geometry.M": "2"})
    assert q.geometry.M == 2.0 and isinstance(q.geometry.M, float)
    # untouched keys keep their values; the original is unchanged (frozen)
    assert p.valves == DEFAULT_PARAMS.valves
    assert DEFAULT_PARAMS.geometry.M == 1.0


def test_with_overrides_command_line_pairs():
    p = with_overrides(DEFAULT_PARAMS, ["geometry.M=2.5", "valves.CV1.b = 0.4", "gas.T=300"])
    assert (p.geometry.M, p.valves.CV1.b, p.gas.T) == (2.5, 0.4, 300.0)
    assert with_overrides(DEFAULT_PARAMS, "timing.Ts=0.005").timing.Ts == 0.005
    with pytest.raises(PneumpcConfigError, match="KEY=VALUE"):
        with_overrides(DEFAULT_PARAMS, ["geometry.M"])


# --------------------------------------------------------------------------
# validation: each bad value names its key and its value
# --------------------------------------------------------------------------

BAD = [
    ({"geometry.V_a0": "-1e-6"}, "V_a0", "-1e-06"),
    ({"geometry.V_t": "-0.002"}, "V_t", "-0.002"),
    ({"valves.CV1.b": "0"}, "b", "0.0"),
    ({"valves.EV2.b": "1"}, "b", "1.0"),
    ({"valves.CV2.b": "1.2"}, "b", "1.2"),
    ({"timing.Ts": "0"}, "Ts", "0.0"),
    ({"timing.Ts": "-0.01"}, "Ts", "-0.01"),
    ({"pumps.A.flow_coeffs": "[1, 2, 3]"}, "flow_coeffs", "(1, 2, 3)"),
    ({"friction.dynamic_neg": "[1, 2]"}, "dynamic_neg", "(1, 2)"),
    ({"geometry.M": "nan"}, "M", "nan"),
    ({"gas.T": "inf"}, "T", "inf"),
    ({"geometry.y_max": "0.127"}, "y_max", "0.127"),
    ({"geometry.y_max": "0.2"}, "y_max", "0.2"),
    ({"timing.d_sw": "1.5"}, "d_sw", "1.5"),
    ({"pumps.B.arx.delay": "2.5"}, "delay", "2.5"),
    ({"geometry.M": "heavy"}, "M", "'heavy'"),
    ({"gas.n_tank": "1.5"}, "n_tank", "1.5"),
]


@pytest.mark.parametrize("override,key,value", BAD)
def test_bad_values_name_key_and_value(override, key, value):
    with pytest.raises(PneumpcConfigError) as exc:
        with_overrides(DEFAULT_PARAMS, override)
    msg = str(exc.value)
    assert key in msg, msg
    assert value in msg, msg
    assert isinstance(exc.value, ValueError)


def test_nested_error_names_the_section():
    # "ValveParams.b" alone would not say which valve
    with pytest.raises(PneumpcConfigError, match=r"valves\.CV2: ValveParams\.b = 1\.2"):
        with_overrides(DEFAULT_PARAMS, {"valves.CV2.b": 1.2})
    with pytest.raises(PneumpcConfigError, match=r"pumps\.B\.arx: ARXParams\.delay = 2\.5"):
        with_overrides(DEFAULT_PARAMS, {"pumps.B.arx.delay": 2.5})


def test_unknown_keys_top_level_and_nested():
    with pytest.raises(PneumpcConfigError, match=r"'foo'.*top level.*geometry"):
        with_overrides(DEFAULT_PARAMS, {"foo": "1"})
    with pytest.raises(PneumpcConfigError, match=r"'mass'.*in geometry.*allowed keys.*\bM\b"):
        with_overrides(DEFAULT_PARAMS, {"geometry.mass": "1"})
    with pytest.raises(PneumpcConfigError, match=r"'Kp'.*pumps\.A\.arx"):
        params_from_dict({"pumps": {"A": {"arx": {"Kp": 0.3}}}})
    with pytest.raises(PneumpcConfigError, match="must be a table"):
        params_from_dict({"geometry": 3})


def test_direct_construction_validates():
    with pytest.raises(PneumpcConfigError, match=r"ValveParams\.b = 0\.0"):
        ValveParams(b=0.0)
    with pytest.raises(PneumpcConfigError, match="A_rod"):
        Geometry(A_rod=1.0)
    with pytest.raises(PneumpcConfigError, match=r"ARXParams\.delay = True"):
        ARXParams(delay=True)
    with pytest.raises(PneumpcConfigError, match="exactly 9 coefficients, got 8"):
        with_overrides(DEFAULT_PARAMS, {"pumps.B.power_coeffs": [0.0] * 8})
    with pytest.raises(PneumpcConfigError, match="p_max"):
        with_overrides(DEFAULT_PARAMS, {"pumps.A.p_max": -1.0})
    with pytest.raises(PneumpcConfigError, match="off_at_Pa"):
        with_overrides(DEFAULT_PARAMS, {"tank.off_at_Pa": 100e3})
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_PARAMS.geometry.M = 2.0  # type: ignore[misc]


# --------------------------------------------------------------------------
# field_info
# --------------------------------------------------------------------------


def test_field_info_unit_and_source_for_every_leaf():
    rows = field_info(DEFAULT_PARAMS)
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys))
    # every leaf of the nested dict form is listed
    def leaves(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}"
    assert set(keys) == set(leaves(params_to_dict(DEFAULT_PARAMS)))
    for r in rows:
        assert r["unit"], r["key"]
        assert r["source"] in SOURCES, r["key"]
        assert r["doc"], r["key"]
    by_key = {r["key"]: r for r in rows}
    assert by_key["geometry.V_a0"]["unit"] == "m^3"
    assert by_key["gas.n_tank"]["source"] == "calibrated"
    assert by_key["pumps.A.p_max"]["source"] == "calibrated"
    assert by_key["geometry.M"]["source"] == "assumed"
    assert by_key["valves.CV1.c_choked"]["source"] == "given"
    assert isinstance(SystemParams(), SystemParams)


# --- cross-section and physical-plausibility rules (review findings) -------------

@pytest.mark.parametrize(
    "override, key",
    [
        ({"tank.precharge_Pa": 900e3}, "precharge_Pa"),   # above pump A's 530 kPa stall
        ({"tank.precharge_Pa": 60e3}, "precharge_Pa"),    # below atmosphere: nothing to charge
        ({"tank.on_below_Pa": 90e3, "tank.off_at_Pa": 95e3}, "on_below_Pa"),
        ({"tank.off_at_Pa": 600e3}, "off_at_Pa"),         # the pump could never reach it
        ({"pumps.A.n_min": -500.0}, "n_min"),             # 0 RPM would then pump air
        ({"pumps.A.arx.a": [1.0]}, "a"),                  # pole at z = 1: no steady state
        ({"pumps.B.arx.a": [2.0, 0.5]}, "a"),             # unstable motor model
        ({"friction.static": [0.0, 0.0, -1.0]}, "static"),  # negative breakaway force
    ],
)
def test_physically_impossible_combinations_are_rejected(override, key):
    with pytest.raises(PneumpcConfigError) as err:
        with_overrides(DEFAULT_PARAMS, override)
    assert key in str(err.value)


def test_sections_must_have_their_types():
    with pytest.raises(PneumpcConfigError, match="gas"):
        SystemParams(gas=3)
    with pytest.raises(PneumpcConfigError, match="CV1"):
        SystemParams(valves=ValveSet(CV1="x"))


def test_saving_to_an_unwritable_path_is_a_config_error(tmp_path):
    with pytest.raises(PneumpcConfigError, match="cannot write"):
        save_params(DEFAULT_PARAMS, tmp_path / "missing" / "p.toml")
