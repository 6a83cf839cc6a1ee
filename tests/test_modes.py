"""The five operating modes (SPEC 1.1)."""

from __future__ import annotations

import numpy as np
import pytest

from pneumpc.errors import PneumpcInputError
from pneumpc.modes import MODE_PUMP_A, MODE_PUMP_B, MODE_VALVES, MODES, N_MODES, mode_index
from pneumpc.params import VALVE_NAMES

CV1, CV2, EV1, EV2 = (VALVE_NAMES.index(n) for n in ("CV1", "CV2", "EV1", "EV2"))


@pytest.mark.parametrize("m", [1, 2, 3, 4, 5])
def test_mode_index_accepts_numbers_and_names(m):
    assert mode_index(m) == m - 1
    assert mode_index(np.int64(m)) == m - 1
    assert mode_index(f"M{m}") == m - 1
    assert mode_index(f"m{m}") == m - 1
    assert mode_index(f" M{m} ") == m - 1


@pytest.mark.parametrize("bad", [0, 6, -1, "M0", "M6", "M7", "7", "", "X2", 2.5, 2.0, True, False, None])
def test_mode_index_rejects(bad):
    with pytest.raises(PneumpcInputError, match=r"valid modes are 1\.\.5"):
        mode_index(bad)


def test_error_names_the_bad_value():
    with pytest.raises(PneumpcInputError, match="'M7'"):
        mode_index("M7")
    # and it is a ValueError, so generic handlers catch it
    with pytest.raises(ValueError):
        mode_index(6)


def test_mode_table_is_spec_1_1():
    assert MODES == (1, 2, 3, 4, 5) and N_MODES == 5
    expected = {  # CV1 CV2 EV1 EV2
        1: (0, 0, 0, 0),
        2: (1, 0, 0, 0),
        3: (0, 1, 0, 0),
        4: (0, 0, 1, 0),
        5: (0, 0, 0, 1),
    }
    for m, row in expected.items():
        assert tuple(MODE_VALVES[mode_index(m)]) == row
    # DPC: pump A with CV1 (M2), pump B with CV2 (M3)
    np.testing.assert_array_equal(MODE_PUMP_A, [0, 1, 0, 0, 0])
    np.testing.assert_array_equal(MODE_PUMP_B, [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(MODE_PUMP_A, MODE_VALVES[:, CV1])
    np.testing.assert_array_equal(MODE_PUMP_B, MODE_VALVES[:, CV2])


def test_no_mode_opens_charge_and_exhaust_of_one_chamber():
    for row in MODE_VALVES:
        assert not (row[CV1] and row[EV1]), "CV1 + EV1 open together"
        assert not (row[CV2] and row[EV2]), "CV2 + EV2 open together"
        # and never both charge valves (decisions D-F3 relies on it)
        assert not (row[CV1] and row[CV2])
        assert row.sum() <= 1


def test_tables_are_read_only():
    for arr in (MODE_VALVES, MODE_PUMP_A, MODE_PUMP_B):
        with pytest.raises(ValueError):
            arr[0] = 1.0
