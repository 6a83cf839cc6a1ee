"""A finished run folder, read back; ``pneumpc export`` to MATLAB or CSV (SPEC 17.3).

:func:`load_finished_run` is the one check that a folder holds a finished
run (``status.json`` "complete", ``metrics.json`` and ``timeseries.parquet``):
``pneumpc compare`` and ``pneumpc export`` use it, and a folder that is not
one gets an error naming what is missing and how to fix it.

MATLAB (:func:`export_mat`, ``scipy.io.savemat``): one variable per time-series
column (a column vector of doubles, SI units as the column names say: ``t_s``,
``y_m``, ``pa_Pa``, ...; a text column such as ``fallback`` a cell array), ``metrics`` (a struct of ``metrics.json`` without its
``config``; ``null`` as NaN, lists of numbers as vectors, lists of text as
cell arrays, nested objects as structs) and ``config`` (the run's
``config.toml`` as text). CSV (:func:`export_csv`): the time series as one
file and the metrics, flattened to ``key,value`` rows, beside it.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pneumpc.errors import PneumpcInputError
from pneumpc.runs.records import METRICS_FILE, read_run, read_status

__all__ = ["FinishedRun", "load_finished_run", "export_mat", "export_csv", "export_run",
           "matlab_name", "EXPORT_FORMATS"]

EXPORT_FORMATS = ("mat", "csv")


@dataclass(frozen=True)
class FinishedRun:
    """A finished run folder: its metrics (``metrics.json``) and time series."""

    path: Path
    metrics: dict[str, Any]
    timeseries: pd.DataFrame

    @property
    def name(self) -> str:
        """The folder's name (how ``compare`` labels the run)."""
        return self.path.name


def load_finished_run(run_dir: str | Path) -> FinishedRun:
    """Read a finished run folder (``pneumpc run --out DIR``, a rig run, ``reproduce``'s NAME/).

    Raises
    ------
    PneumpcInputError
        The folder does not exist, holds no run, holds an unfinished or failed
        run, or lacks ``metrics.json`` / ``timeseries.parquet`` (a study's run
        folders keep the time series only with ``timeseries = true``).
    """
    p = Path(run_dir)
    if not p.is_dir():
        raise PneumpcInputError(f"{str(p)!r} is not a folder; give a run folder (the --out of "
                                "`pneumpc run` or `pneumpc rig run`)")
    st = read_status(p)
    m = read_run(p)
    if st is None and m is None:
        raise PneumpcInputError(f"{str(p)!r} holds no run (no status.json or metrics.json); give the "
                                "--out folder of `pneumpc run` or `pneumpc rig run`")
    status = (st or {}).get("status") or (m or {}).get("status")
    if status != "complete":
        why = (st or m or {}).get("reason") or ""
        raise PneumpcInputError(
            f"{str(p)!r} holds a run that did not finish (status {status!r}"
            + (f": {why}" if why else "") + "); re-run it (`pneumpc run NAME --out DIR --force`)")
    if m is None:
        raise PneumpcInputError(f"{str(p)!r} has no readable {METRICS_FILE}; re-run it")
    ts = p / "timeseries.parquet"
    if not ts.is_file():
        raise PneumpcInputError(
            f"{str(p)!r} has no timeseries.parquet (a study keeps it only with `timeseries = true` "
            "in the study file); re-run the configuration with `pneumpc run`")
    return FinishedRun(p, m, pd.read_parquet(ts))


def matlab_name(name: str) -> str:
    """``name`` as a MATLAB variable / field name: letters, digits and ``_``, starting with a letter,
    at most 63 characters (``pumps.A.arx.a`` -> ``pumps_A_arx_a``)."""
    s = re.sub(r"[^0-9A-Za-z_]", "_", str(name))
    if not s or not s[0].isalpha():
        s = "x" + s
    return s[:63]


def _mat_value(v: Any) -> Any:
    """A JSON value in the form ``savemat`` writes as MATLAB types (see the module docstring)."""
    if v is None:
        return np.nan
    if isinstance(v, bool):
        return v
    if isinstance(v, dict):
        return {matlab_name(k): _mat_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        if all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)) for x in v):
            return np.array([np.nan if x is None else float(x) for x in v], dtype=float)
        cell = np.empty((len(v),), dtype=object)
        for i, x in enumerate(v):
            cell[i] = _mat_value(x)
        return cell
    return v


def export_mat(run: FinishedRun, path: str | Path) -> Path:
    """Write ``run`` as a MATLAB ``.mat`` file (``scipy.io.savemat``, format 5) at ``path``."""
    from scipy.io import savemat

    data: dict[str, Any] = {}
    for col in run.timeseries.columns:
        name = matlab_name(col)
        if name in data:
            raise PneumpcInputError(f"columns {col!r} and another both become MATLAB variable {name!r}")
        series = run.timeseries[col]
        if pd.api.types.is_numeric_dtype(series) or pd.api.types.is_bool_dtype(series):
            data[name] = np.asarray(series, dtype=float).reshape(-1, 1)
        else:  # text (e.g. ``fallback``, the reason a solve fell back): a cell array of char
            cell = np.empty((len(series), 1), dtype=object)
            for i, v in enumerate(series):
                cell[i, 0] = "" if v is None or (isinstance(v, float) and v != v) else str(v)
            data[name] = cell
    for reserved in ("metrics", "config"):
        if reserved in data:
            raise PneumpcInputError(f"the time series has a column named {reserved!r}; rename it")
    data["metrics"] = _mat_value({k: v for k, v in run.metrics.items() if k != "config"})
    cfg = run.path / "config.toml"
    data["config"] = cfg.read_text() if cfg.is_file() else json.dumps(run.metrics.get("config", {}))
    p = Path(path)
    savemat(p, data, long_field_names=True, do_compression=True, oned_as="column")
    return p


def _flat(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    if isinstance(d, dict):
        return [kv for k, v in d.items() for kv in _flat(v, f"{prefix}{k}.")]
    if isinstance(d, (list, tuple)):
        if all(not isinstance(x, (dict, list, tuple)) for x in d):
            return [(prefix[:-1], json.dumps(list(d)))]
        return [kv for i, v in enumerate(d) for kv in _flat(v, f"{prefix}{i}.")]
    return [(prefix[:-1], d)]


def export_csv(run: FinishedRun, path: str | Path) -> tuple[Path, Path]:
    """Write the time series to ``path`` (CSV, the columns of ``timeseries.parquet``) and the
    metrics, flattened to ``key,value`` rows (lists as JSON), to ``<stem>.metrics.csv`` beside it."""
    p = Path(path)
    run.timeseries.to_csv(p, index=False)
    mp = p.with_name(p.stem + ".metrics.csv")
    rows = _flat({k: v for k, v in run.metrics.items() if k != "config"})
    pd.DataFrame(rows, columns=["key", "value"]).to_csv(mp, index=False)
    return p, mp


def export_run(run_dir: str | Path, fmt: str, out: str | Path) -> list[Path]:
    """``pneumpc export``: the finished run in ``run_dir`` as ``fmt`` (``"mat"`` or ``"csv"``) at ``out``."""
    if fmt not in EXPORT_FORMATS:
        raise PneumpcInputError(f"--format {fmt!r} is unknown; choose one of {', '.join(EXPORT_FORMATS)}")
    p = Path(out)
    want = "." + fmt
    if p.suffix.lower() != want:
        raise PneumpcInputError(f"--out {str(p)!r} must end in {want} for --format {fmt}")
    if not p.parent.exists():
        raise PneumpcInputError(f"--out {str(p)!r}: folder {str(p.parent)!r} does not exist")
    run = load_finished_run(run_dir)
    try:
        if fmt == "mat":
            return [export_mat(run, p)]
        return list(export_csv(run, p))
    except OSError as exc:
        raise PneumpcInputError(f"cannot write {str(p)!r}: {exc.strerror or exc}") from None
