"""Suite-wide test set-up: which tests must run alone on the machine.

``make test`` runs the suite in two parts: everything not marked ``serial`` on two worker
processes (pytest-xdist, ``--dist loadfile``: a file's tests share one worker, so a module's
expensive fixture is built once), then the ``serial`` tests in one process with the machine to
themselves. ``serial`` tests keep a real-time deadline or measure a latency (the rig's Modbus
loop and its watchdog, the dashboard's live page in a browser, Dask clusters started as
processes, a run killed mid-way): a test of the other worker beside them would load the 2-core
machine they judge.

A file belongs to the serial part when it is listed in :data:`SERIAL_FILES` (every test in it)
or a test carries ``@pytest.mark.serial`` itself.
"""

from __future__ import annotations

from pathlib import Path

import pytest

_TESTS = Path(__file__).resolve().parent

#: files (or folders) under tests/ all of whose tests are serial
SERIAL_FILES = (
    "rig/",                                 # Modbus TCP server and client loops in real time (SPEC 13)
    "dashboard/",                           # the live dashboard, a browser, UDP (SPEC 18)
    "studies/test_engine.py",               # Dask schedulers and workers as processes, SIGTERM, timeouts
    "studies/test_builtin_studies.py",      # a Dask cluster of two workers
    "experiments/test_cli_end_to_end.py",   # a run killed with SIGKILL while it writes
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        rel = Path(str(item.fspath)).resolve().relative_to(_TESTS).as_posix()
        if any(rel == s or (s.endswith("/") and rel.startswith(s)) for s in SERIAL_FILES):
            item.add_marker(pytest.mark.serial)
