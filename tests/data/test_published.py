"""The published short-test table ships in the package and reads back as the source printed it."""

import pytest

from pneumpc.data import short_test, short_tests


def test_twelve_tests_in_the_source_order():
    rows = short_tests()
    assert [r["test"] for r in rows] == [f"PTest{i}" for i in range(1, 7)] + [f"VTest{i}" for i in range(1, 7)]
    assert {r["circuit"] for r in rows[:6]} == {"DPC"} and {r["circuit"] for r in rows[6:]} == {"VC"}


def test_values_as_printed():
    # SPEC 11: PTest1 on the rig, RMSE 5.24, MAE 2.08, MSSE 0.49, MOS 2.37, 63.13 J
    p1 = short_test("ptest1")
    assert (p1["rmse_mm"], p1["mae_mm"], p1["msse_mm"], p1["mos_mm"], p1["system_J"]) == (5.24, 2.08, 0.49, 2.37, 63.13)
    assert (p1["Np"], p1["Nm"], p1["Ndelta"]) == (6, 1, 6)
    # VTest3 chattered at its 30 mm dwells: '#' and no value in dwells 1, 3, 5 (SPEC 11)
    v3 = short_test("VTest3")
    assert [v3[f"sse{j}_flag"] for j in range(1, 6)] == ["#", "**", "#", "", "#"]
    assert v3["sse1_mm"] is None and v3["sse4_mm"] == 0.27 and v3["settling_s"] is None


def test_energy_columns_add_up():
    # pump + valve = system in every published row (to the source's rounding)
    for r in short_tests():
        assert r["pump_J"] + r["valve_J"] == pytest.approx(r["system_J"], abs=0.011), r["test"]


def test_unknown_name_says_which_exist():
    with pytest.raises(KeyError, match="PTest1, PTest2"):
        short_test("PTest7")
