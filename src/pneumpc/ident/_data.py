"""Reading and checking identification time series (SPEC 8).

Every identification procedure takes a table with one row per sample,
SI units, uniform sampling. The helpers here turn whatever the user hands
in (a CSV or Parquet file, or a :class:`pandas.DataFrame`) into checked
NumPy arrays, and raise :class:`~pneumpc.errors.PneumpcInputError` with a
message that says what is wrong, where, and how to fix it.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from pneumpc.errors import PneumpcInputError

__all__ = ["read_table", "as_frame", "columns", "sample_period", "write_table", "check_kappa",
           "check_volume"]

#: relative tolerance on the sample period before data count as non-uniform
UNIFORM_RTOL = 0.01


def read_table(path: str | Path) -> pd.DataFrame:
    """Read a CSV (``.csv``, ``.txt``) or Parquet (``.parquet``, ``.pq``) file."""
    p = Path(path)
    if not p.is_file():
        raise PneumpcInputError(f"data file {str(p)!r} does not exist (or is not a file)")
    suffix = p.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            return pd.read_parquet(p)
        if suffix in (".csv", ".txt"):
            return pd.read_csv(p)
    except Exception as exc:  # pandas/pyarrow raise many types for broken files
        raise PneumpcInputError(f"cannot read {str(p)!r}: {exc}") from None
    raise PneumpcInputError(
        f"cannot tell the format of {str(p)!r} from its extension {suffix!r}; "
        "use .csv or .parquet"
    )


def write_table(frame: pd.DataFrame, path: str | Path) -> None:
    """Write ``frame`` as CSV or Parquet, chosen by the extension of ``path``."""
    p = Path(path)
    if p.suffix.lower() in (".parquet", ".pq"):
        frame.to_parquet(p, index=False)
    elif p.suffix.lower() in (".csv", ".txt"):
        frame.to_csv(p, index=False)
    else:
        raise PneumpcInputError(f"output file {str(p)!r} must end in .csv or .parquet")


def as_frame(data: Any) -> pd.DataFrame:
    """A DataFrame from a path, a DataFrame or a mapping of column -> array."""
    if isinstance(data, pd.DataFrame):
        return data
    if isinstance(data, (str, Path)):
        return read_table(data)
    if isinstance(data, Mapping):
        return pd.DataFrame({k: np.asarray(v) for k, v in data.items()})
    raise PneumpcInputError(
        f"identification data must be a file path, a pandas DataFrame or a dict of "
        f"columns, got {type(data).__name__}"
    )


def columns(frame: pd.DataFrame, required: Sequence[str], procedure: str) -> dict[str, np.ndarray]:
    """The ``required`` columns of ``frame`` as finite float arrays.

    Raises
    ------
    PneumpcInputError
        Naming the missing columns (with close matches among the columns
        found) or the first non-finite value of each bad column.
    """
    found = [str(c) for c in frame.columns]
    missing = [c for c in required if c not in found]
    if missing:
        hints = []
        for m in missing:
            close = difflib.get_close_matches(m, found, n=1, cutoff=0.6)
            if close:
                hints.append(f"{m!r} (found {close[0]!r}: rename it)")
            else:
                hints.append(repr(m))
        raise PneumpcInputError(
            f"{procedure} data needs the columns {', '.join(required)} (SI units, one row "
            f"per sample); missing: {', '.join(hints)}; the file has: "
            f"{', '.join(found) if found else '(no columns)'}"
        )
    if len(frame) == 0:
        raise PneumpcInputError(f"{procedure} data has no rows")
    out: dict[str, np.ndarray] = {}
    problems = []
    for c in required:
        try:
            arr = pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=np.float64)
        except (TypeError, ValueError):  # pragma: no cover - to_numeric coerces
            arr = np.full(len(frame), np.nan)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            rows = ", ".join(str(int(i)) for i in bad[:5]) + (", ..." if bad.size > 5 else "")
            problems.append(
                f"column {c!r} has {bad.size} missing, non-numeric or non-finite value(s) "
                f"at data row(s) {rows} (0-based, header not counted)"
            )
        out[c] = arr
    if problems:
        raise PneumpcInputError(
            "; ".join(problems) + "; remove or interpolate those rows (keep the sampling uniform)"
        )
    return out


def sample_period(t: np.ndarray, procedure: str) -> float:
    """The uniform sample period of the time column ``t`` [s].

    Raises
    ------
    PneumpcInputError
        If ``t`` is not strictly increasing or its steps differ from the
        median step by more than 1 %.
    """
    if t.size < 2:
        raise PneumpcInputError(f"{procedure} data has {t.size} sample(s); a time series is needed")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise PneumpcInputError(
            f"{procedure} data: time_s must be strictly increasing; at data row {i} it goes from "
            f"{t[i - 1]!r} to {t[i]!r} s ({bad.size} such step(s)); sort the rows and drop duplicates"
        )
    ts = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - ts) > UNIFORM_RTOL * ts)
    if off.size:
        i = int(off[0]) + 1
        raise PneumpcInputError(
            f"{procedure} data: time_s is not uniformly sampled: the step before data row {i} is {dt[i - 1]:.6g} s "
            f"but the median step is {ts:.6g} s ({off.size} step(s) differ by more than "
            f"{UNIFORM_RTOL:.0%}); resample the data to a uniform grid"
        )
    return ts


def check_kappa(kappa: Any, K: float) -> float:
    """The index of the fixed-volume relation, checked: finite, in [1, K] [-].

    1 is an isothermal tank, ``K`` (1.4 for air) an adiabatic one; nothing
    outside that range describes air in a rigid tank.
    """
    try:
        k = float(kappa)
    except (TypeError, ValueError):
        k = float("nan")
    if not (np.isfinite(k) and 1.0 <= k <= K):
        raise PneumpcInputError(
            f"kappa (the polytropic index of the fixed-volume relation) must be a finite number in "
            f"[1, K = {K:g}] (1 isothermal, {K:g} adiabatic); got {kappa!r}"
        )
    return k


def check_volume(volume: Any, what: str) -> float:
    """A tank volume, checked: finite and > 0 [m^3]."""
    try:
        v = float(volume)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0.0):
        raise PneumpcInputError(f"the {what} volume must be a finite number > 0 m^3, got {volume!r}")
    return v
