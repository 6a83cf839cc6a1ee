"""The five operating modes, the controller's only decision (SPEC 1.1).

Modes are numbered 1..5 (M1..M5) in the public API and stored as indices
0..4 in arrays. Valve columns are in the canonical order CV1, CV2, EV1, EV2
(:data:`pneumpc.params.VALVE_NAMES`).
"""

from __future__ import annotations

import numpy as np

from pneumpc.errors import PneumpcInputError

__all__ = ["MODES", "N_MODES", "MODE_VALVES", "MODE_PUMP_A", "MODE_PUMP_B", "mode_index", "MODE_NAMES"]

N_MODES = 5
MODES: tuple[int, ...] = (1, 2, 3, 4, 5)
MODE_NAMES: dict[int, str] = {
    1: "all closed / off",
    2: "charge A",
    3: "charge B",
    4: "exhaust A",
    5: "exhaust B",
}

#: valve commands per mode index (rows M1..M5), columns CV1, CV2, EV1, EV2 (SPEC 1.1)
MODE_VALVES = np.array(
    [
        [0, 0, 0, 0],  # M1 everything closed / off
        [1, 0, 0, 0],  # M2 charge A
        [0, 1, 0, 0],  # M3 charge B
        [0, 0, 1, 0],  # M4 exhaust A
        [0, 0, 0, 1],  # M5 exhaust B
    ],
    dtype=np.float64,
)
MODE_VALVES.setflags(write=False)

#: DPC: pump A runs with CV1 (M2), pump B with CV2 (M3) (SPEC 1.1)
MODE_PUMP_A = np.array([0, 1, 0, 0, 0], dtype=np.float64)
MODE_PUMP_B = np.array([0, 0, 1, 0, 0], dtype=np.float64)
MODE_PUMP_A.setflags(write=False)
MODE_PUMP_B.setflags(write=False)


def mode_index(mode: object) -> int:
    """Array index 0..4 of a mode given as 1..5 or "M1".."M5".

    Raises
    ------
    PneumpcInputError
        For anything that is not one of the five modes.
    """
    m = mode
    if isinstance(m, str):
        s = m.strip().upper()
        m = int(s[1:]) if s.startswith("M") and s[1:].isdigit() else s
    if isinstance(m, (int, np.integer)) and not isinstance(m, bool) and 1 <= int(m) <= N_MODES:
        return int(m) - 1
    raise PneumpcInputError(f"unknown mode {mode!r}; valid modes are 1..5 (or 'M1'..'M5')")
