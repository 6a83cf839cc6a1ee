"""Published facts shipped with the package (SPEC 11.1).

``short_tests.csv`` holds every number the source published for its twelve
short tests (PTest1-6 on the DPC circuit, VTest1-6 on the VC circuit): the
horizons and weights, the per-dwell steady-state errors SSE1-5 with their
flags, the overshoots OS1-5, MSSE, MOS, RMSE, MAE, the start and settling
times and the pump / valve / system energies. They are rig measurements of
one run each, restated from the source thesis (see ``docs/reference.md``).
Units are in the column names (mm, s, J); a blank cell is a value the
source did not publish (a ``#`` dwell never reached steady state).

Read them with :func:`short_tests`; nothing here reads outside the package.
"""

from __future__ import annotations

import csv
import functools
from importlib import resources
from typing import Any

__all__ = ["short_tests", "short_test", "SHORT_TESTS_FILE"]

#: the file name inside this package
SHORT_TESTS_FILE = "short_tests.csv"

_TEXT_COLUMNS = frozenset({"test", "circuit", "weights"})


def _value(column: str, text: str) -> Any:
    if column in _TEXT_COLUMNS or column.endswith("_flag"):
        return text
    if text == "":
        return None
    number = float(text)
    return int(number) if column in ("Np", "Nm", "Ndelta") else number


@functools.lru_cache(maxsize=None)
def _rows() -> tuple[dict[str, Any], ...]:
    with resources.files(__package__).joinpath(SHORT_TESTS_FILE).open("r", encoding="utf-8") as fh:
        return tuple({k: _value(k, v) for k, v in row.items()} for row in csv.DictReader(fh))


def short_tests() -> list[dict[str, Any]]:
    """Every published short-test row (SPEC 11.1), in the source's order.

    Returns
    -------
    list of dict
        One dict per test, keyed by the CSV's columns: ``test`` (``"PTest1"``
        ..), ``circuit`` (``"DPC"`` / ``"VC"``), ``Np``, ``Nm``, ``Ndelta``
        (int), the weights, ``sse1_mm`` .. ``sse5_mm`` [mm] (None where the
        dwell never settled), ``sse1_flag`` .. (``""``, ``"*"``, ``"**"``,
        ``"+"``, ``"#"``), ``msse_mm``, ``os1_mm`` .. ``os5_mm``, ``mos_mm``,
        ``rmse_mm``, ``mae_mm`` [mm], ``start_s``, ``settling_s`` [s] (None
        where not published), ``pump_J``, ``valve_J``, ``system_J`` [J].
        Fresh copies: changing them changes nothing here.
    """
    return [dict(r) for r in _rows()]


def short_test(name: str) -> dict[str, Any]:
    """The published row of one short test (``"PTest1"`` .. ``"VTest6"``, case-insensitive)."""
    for row in _rows():
        if row["test"].lower() == name.lower():
            return dict(row)
    names = ", ".join(r["test"] for r in _rows())
    raise KeyError(f"no published short test named {name!r}; the published ones are {names}")
