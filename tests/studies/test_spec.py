"""Study and tune files: validation with clear errors, expansion (SPEC 12)."""

from __future__ import annotations

import textwrap

import pytest

from pneumpc.errors import PneumpcConfigError
from pneumpc.studies.spec import expand, load_study, load_tune


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_grid_times_lhs_expansion(tmp_path):
    p = _write(tmp_path, """
        experiment = "PTest5"
        [grid]
        "controller.w_p" = [0.0, 9e-5, 3e-4]
        "plant.mass_scale" = [0.8, 1.6]
        [sample]
        n = 4
        seed = 3
        "controller.w_bi" = [0.2, 1.0]
        "controller.Nm" = [2, 4]
    """)
    spec = load_study(p)
    pts = expand(spec)
    assert len(pts) == 3 * 2 * 4
    assert spec.keys == ("controller.w_p", "plant.mass_scale", "controller.w_bi", "controller.Nm")
    wbi = sorted({dict(pt.values)["controller.w_bi"] for pt in pts})
    assert len(wbi) == 4 and all(0.2 <= w <= 1.0 for w in wbi)
    # Latin hypercube: exactly one sample in each quarter of the range
    assert sorted(int((w - 0.2) / 0.2) for w in wbi) == [0, 1, 2, 3]
    nms = {dict(pt.values)["controller.Nm"] for pt in pts}
    assert all(isinstance(n, int) and 2 <= n <= 4 for n in nms)
    # the grid is crossed with every sample: each grid point carries the same 4 samples
    first = [dict(pt.values)["controller.w_bi"] for pt in pts[:4]]
    last = [dict(pt.values)["controller.w_bi"] for pt in pts[-4:]]
    assert first == last
    # deterministic
    assert expand(load_study(p)) == pts


def test_several_experiments_become_a_key(tmp_path):
    p = _write(tmp_path, """
        experiments = ["PTest5", "VTest6"]
        [grid]
        "plant.mass_scale" = [0.5, 2.0]
    """)
    spec = load_study(p)
    assert spec.keys[0] == "experiment"
    assert [pt.experiment for pt in expand(spec)] == ["PTest5", "PTest5", "VTest6", "VTest6"]


@pytest.mark.parametrize("body, words", [
    ('experiment = "PTest5"\n[grid]\n"controler.Nm" = [2]\n', ["controler.Nm", "controller"]),
    ('experiment = "PTest5"\n[grid]\n"plant.mas_scale" = [1.0]\n', ["mas_scale", "mass_scale"]),
    ('experiment = "PTest5"\n[grid]\n"controller.Nm" = []\n', ["non-empty list"]),
    ('experiment = "PTest5"\n', ["nothing to vary"]),
    ('experiment = "PTest5"\n[sample]\nn = 3\n"controller.w_bi" = [1.0, 0.2]\n', ["low > high"]),
    ('experiment = "PTest5"\n[sample]\nn = 3\n"controller.w_bi" = ["a", "b"]\n', ["two finite numbers"]),
    ('experiment = "PTest5"\n[sample]\n"controller.w_bi" = [0.2, 1.0]\n', ["needs n"]),
    ('experiment = "PTest5"\n[grid]\n"controller.w_bi" = [-1.0]\n', ["w_bi", ">= 0"]),
    ('experiment = "PTest9"\n[grid]\n"controller.Nm" = [2]\n', ["unknown experiment", "PTest5"]),
    ('experiment = "PTest5"\n[grd]\n"controller.Nm" = [2]\n', ["grd", "grid"]),
])
def test_bad_study_files(tmp_path, body, words):
    with pytest.raises(PneumpcConfigError) as e:
        load_study(_write(tmp_path, body))
    for w in words:
        assert w in str(e.value)


def test_tune_file_and_its_errors(tmp_path):
    good = """
        experiment = "VTest6"
        objectives = ["energy_system_J", "rmse_mm"]
        [search]
        "controller.w_i" = [0.2, 2.0]
        "controller.Nm" = [2, 4]
        [constraints]
        msse_mm = 1.0
    """
    spec = load_tune(_write(tmp_path, good))
    assert spec.integer_keys == {"controller.Nm"}
    assert spec.constraints == {"msse_mm": 1.0}
    for bad, word in [
        (good.replace('"rmse_mm"]', '"rmse"]'), "'rmse' is not a metric"),
        (good.replace("msse_mm = 1.0", "speed = 1.0"), "'speed' is not a metric"),
        (good.replace("[0.2, 2.0]", "[2.0, 0.2]"), "low > high"),
        (good.replace('[2, 4]', '[2.5, 4]'), "integer bounds"),
        (good.replace('"controller.w_i"', '"controller.wi"'), "controller.wi"),
    ]:
        with pytest.raises(PneumpcConfigError, match=word):
            load_tune(_write(tmp_path, bad, "bad.toml"))
