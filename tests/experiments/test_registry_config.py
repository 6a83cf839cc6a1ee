"""Experiment registry and configuration overrides (SPEC 6.2, 6.3; issue #5 item 2)."""

import pytest

from pneumpc.errors import PneumpcConfigError, PneumpcInputError
from pneumpc.experiments.config import (
    allowed_keys,
    apply_overrides,
    config_to_toml,
    load_config_file,
    parse_set_options,
)
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.registry import EXPERIMENTS, FULL_SET, QUICK_SET, get_experiment

# SPEC 6.2 tables: name -> (Np, Nm, Ndelta, tracking weight, w_v, w_p or w_cv)
TABLE = {
    "PTest1": (6, 1, 6, 1.0, 0.0, 0.0),
    "PTest2": (6, 2, 3, 1.0, 0.0, 0.0),
    "PTest3": (6, 3, 2, 0.7, 0.0, 0.0),
    "PTest4": (9, 3, 3, 1.0, 0.0, 0.0),
    "PTest5": (6, 3, 2, 0.45, 1.7e-4, 9.0e-5),
    "PTest6": (9, 3, 3, 0.50, 1.8e-3, 1.3e-4),
    "VTest1": (6, 1, 6, 1.0, 0.0, 0.0),
    "VTest2": (6, 2, 3, 1.0, 0.0, 0.0),
    "VTest3": (6, 3, 2, 1.0, 0.0, 0.0),
    "VTest4": (9, 3, 3, 1.0, 0.0, 0.0),
    "VTest5": (6, 3, 2, 1.0, 1.0e-12, 4.0e-3),
    "VTest6": (9, 3, 3, 1.0, 0.0, 1.5e-3),
}


@pytest.mark.parametrize("name", list(TABLE))
def test_published_tables(name):
    c = get_experiment(name).controller
    Np, Nm, Nd, wt, wv, we = TABLE[name]
    dpc = name.startswith("P")
    assert (c.Np, c.Nm, c.Ndelta) == (Np, Nm, Nd)
    assert (c.w_bi if dpc else c.w_i) == wt
    assert c.w_v == wv
    assert (c.w_p if dpc else c.w_cv) == we
    cfg = get_experiment(name)
    assert cfg.circuit == ("DPC" if dpc else "VC")
    assert cfg.n_patterns == 2 and cfg.duration_s == pytest.approx(7.5)
    assert cfg.init_in_totals is (not dpc)  # SPEC 7: VC short tests count the pre-charge


def test_long_tests_and_variants():
    d, v = get_experiment("DPC-long"), get_experiment("VC-long")
    assert d.n_patterns == 29 and d.duration_s == pytest.approx(88.5) and d.long
    assert d.controller == get_experiment("PTest5").controller
    assert v.n_patterns == 40 and v.long and not v.init_in_totals
    assert v.controller == get_experiment("VTest6").controller
    for base, nm in (("PTest5", 5), ("PTest5", 6), ("VTest6", 5), ("VTest6", 6)):
        c = get_experiment(f"{base}-Nm{nm}").controller
        b = get_experiment(base).controller
        assert (c.Nm, c.Ndelta, c.Np) == (nm, 3, 3 * nm)
        assert (c.w_bi, c.w_i, c.w_v, c.w_p, c.w_cv) == (b.w_bi, b.w_i, b.w_v, b.w_p, b.w_cv)
    # 20 DVMPC experiments, the 4 SPEC 14 baselines and the 2 SPEC 19 ones (test_comparison.py)
    assert len(EXPERIMENTS) == 26 and set(QUICK_SET) <= set(FULL_SET)


def test_names_case_insensitive_and_unknown_lists_valid():
    assert get_experiment("ptest5").name == "PTest5"
    assert get_experiment("VC-LONG").name == "VC-long"
    with pytest.raises(PneumpcInputError) as e:
        get_experiment("PTest7")
    for n in ("PTest1", "VTest6", "DPC-long", "VC-long", "VTest6-Nm6"):
        assert n in str(e.value)


def test_overrides():
    cfg = get_experiment("PTest5")
    c2 = apply_overrides(cfg, {"controller.Nm": "5", "params.geometry.M": "2.0",
                               "plant.noise_y": "1e-6", "n_patterns": "3", "metrics.settle_samples": "20"})
    assert (c2.controller.Nm, c2.controller.Np) == (5, 10)  # Np follows Nm * Ndelta
    assert c2.params.geometry.M == 2.0 and c2.plant.noise_y == 1e-6
    assert c2.n_patterns == 3 and c2.metrics.settle_samples == 20
    assert len(c2.overrides) == 5
    assert cfg.controller.Nm == 3  # the registry entry is untouched (frozen)
    assert config_fingerprint(c2) != config_fingerprint(cfg)
    assert "params.geometry.M" in allowed_keys() and "plant.noise_y" in allowed_keys()


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("controller.Nx", "1", r"unknown key 'controller.Nx'.*Nm, Ndelta"),
        ("controller.Nm", "0", r"Nm"),
        ("controller.Nm", "abc", r"controller.Nm.*integer"),
        ("controller.solver", "fast", r"solver.*bnb"),
        ("plant.noise_y", "-1", r"noise_y.*>= 0"),
        ("plant.nois_y", "0", r"unknown key 'plant.nois_y'.*noise_y"),
        ("params.geometry.Q", "1", r"'Q'.*allowed keys are.*M"),
        ("params.geometry.M", "-2", r"M.*> 0"),
        ("n_patterns", "-1", r"n_patterns"),
        ("foo", "1", r"unknown key 'foo'.*n_patterns"),
        ("bogus.x", "1", r"controller, plant, params, model, metrics"),
        ("metrics.settle_samples", "1", r"settle_samples"),
    ],
)
def test_bad_overrides_name_the_key(key, value, match):
    with pytest.raises(PneumpcConfigError, match=match):
        apply_overrides(get_experiment("PTest5"), {key: value})


def test_parse_set_options():
    assert parse_set_options(["a.b=1", "c = x"]) == {"a.b": "1", "c": "x"}
    with pytest.raises(PneumpcConfigError, match="KEY=VALUE"):
        parse_set_options(["novalue"])


def test_toml_round_trip(tmp_path):
    cfg = apply_overrides(get_experiment("VTest6"), {"controller.Nm": "4", "plant.noise_p": "50.0"})
    f = tmp_path / "c.toml"
    f.write_text(config_to_toml(cfg))
    back = load_config_file(get_experiment("VTest6"), f)
    assert config_fingerprint(back) == config_fingerprint(cfg)
    assert back.controller.Nm == 4 and back.plant.noise_p == 50.0
    # an edited file: change Nm only (Np is derived, not in the file)
    f.write_text(f.read_text().replace("Nm = 4", "Nm = 5"))
    assert load_config_file(get_experiment("VTest6"), f).controller.Np == 15
    with pytest.raises(PneumpcConfigError, match="is for experiment"):
        load_config_file(get_experiment("PTest5"), f)
    f.write_text("[controller]\nNx = 1\n")
    with pytest.raises(PneumpcConfigError, match="Nx"):
        load_config_file(get_experiment("PTest5"), f)
    f.write_text("not = [valid")
    with pytest.raises(PneumpcConfigError, match="not valid TOML"):
        load_config_file(get_experiment("PTest5"), f)
    with pytest.raises(PneumpcConfigError, match="does not exist"):
        load_config_file(get_experiment("PTest5"), tmp_path / "missing.toml")


def test_fingerprint_includes_the_pneumpc_version(monkeypatch):
    # a run made by older code must not count as "the same configuration" (reproduce reuses those)
    import pneumpc._version

    cfg = get_experiment("PTest5")
    fp = config_fingerprint(cfg)
    monkeypatch.setattr(pneumpc._version, "__version__", "0.0.0-older")
    assert config_fingerprint(cfg) != fp
