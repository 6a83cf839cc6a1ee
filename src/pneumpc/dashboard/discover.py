"""Find the runs, reproductions and studies under result folders (SPEC 18).

Only files are read (``metrics.json``, ``status.json``, ``study.json``,
``results.parquet`` / ``trials.parquet``, ``timeseries.parquet`` or the
parts of a run still being written), so the dashboard works on folders made
by any pneumpc version and never imports the code that made them.

* a **run** is a folder holding ``metrics.json`` or ``status.json``;
* a **reproduction** is a folder whose child folders are runs (the report
  of ``pneumpc reproduce``); its runs are listed with ``group`` = its name;
* a **study** is a folder holding ``study.json``; its runs
  (``runs/<fingerprint>/``) are reached from its page, not listed in the
  runs table (a study can hold thousands).

Names are the folder's path relative to its root, prefixed with the root's
label when several roots are served; :meth:`Catalog.resolve` maps a name
back to a folder and refuses anything outside the roots.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd

from pneumpc.errors import PneumpcInputError

__all__ = ["Catalog", "run_summary", "read_json", "load_series", "study_table", "SERIES_COLUMNS"]

#: folders never searched
_SKIP = {"timeseries.parts", "figures", "tables", "__pycache__", "node_modules", ".venv", ".git"}
#: deepest folder level searched below a root
MAX_DEPTH = 4
#: time-series columns sent to the browser (those present)
SERIES_COLUMNS = (
    "t_s", "yd_m", "y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm", "mode", "pump_on",
    "e_system_J", "e_pump_J", "e_valve_J", "period_ms", "compute_ms", "io_ms", "overrun",
)


def read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None if it is missing or unreadable."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _is_run(d: Path) -> bool:
    return (d / "metrics.json").is_file() or (d / "status.json").is_file()


def run_summary(d: Path) -> dict[str, Any]:
    """The runs-table row of run folder ``d``: experiment, status and key metrics [mm, J]."""
    m = read_json(d / "metrics.json") or {}
    st = read_json(d / "status.json") or {}
    status = m.get("status") or st.get("status") or "unknown"
    if st.get("status") == "running" and not m:
        status = "running"
    energy = m.get("energy_J") if isinstance(m.get("energy_J"), dict) else {}
    return {
        "experiment": m.get("experiment") or st.get("experiment") or d.name,
        "circuit": m.get("circuit") or st.get("circuit"),
        "status": status,
        "rmse_mm": _num(m.get("rmse_mm")),
        "msse_mm": _num(m.get("msse_mm")),
        "energy_J": _num(energy.get("system")),
        "stalled": bool(m.get("stalled", False)),
        "rig": "loop" in m or bool(st.get("rig")),
        "timeseries": (d / "timeseries.parquet").is_file() or (d / "timeseries.parts").is_dir(),
    }


@dataclass(frozen=True)
class Root:
    """A served folder and its label (the name prefix)."""

    path: Path
    label: str


class Catalog:
    """The runs, reproductions and studies under some folders (read again at each call).

    Parameters
    ----------
    roots : sequence of path
        Folders to serve; each must exist.

    Raises
    ------
    PneumpcInputError
        A root that is not a folder.
    """

    def __init__(self, roots: Sequence[str | Path]) -> None:
        rs: list[Root] = []
        labels: set[str] = set()
        for r in roots:
            p = Path(r).expanduser().resolve()
            if not p.is_dir():
                raise PneumpcInputError(f"results folder {str(r)!r} is not a folder; give folders that "
                                        "hold runs (e.g. results/ of pneumpc reproduce)")
            label = p.name or "root"
            k = 2
            while label in labels:
                label = f"{p.name}-{k}"
                k += 1
            labels.add(label)
            rs.append(Root(p, label))
        self.roots = rs

    # -- names ------------------------------------------------------------
    def _name(self, root: Root, d: Path) -> str:
        rel = d.relative_to(root.path).as_posix()
        if len(self.roots) == 1:
            return rel if rel != "." else root.label
        return root.label if rel == "." else f"{root.label}/{rel}"

    def resolve(self, name: str) -> Path:
        """The folder of ``name`` (a run, study or reproduction name from :meth:`entries`).

        Raises
        ------
        KeyError
            A name outside every root, or naming no folder.
        """
        parts = [p for p in name.split("/") if p]
        if any(p in ("..", ".") or "\\" in p for p in parts):
            raise KeyError(name)
        candidates: list[tuple[Root, list[str]]] = []
        if len(self.roots) == 1:
            root = self.roots[0]
            candidates.append((root, [] if parts == [root.label] else parts))
        else:
            for root in self.roots:
                if parts and parts[0] == root.label:
                    candidates.append((root, parts[1:]))
        for root, rest in candidates:
            d = root.path.joinpath(*rest).resolve() if rest else root.path
            if d.is_dir() and (d == root.path or root.path in d.parents):
                return d
        raise KeyError(name)

    # -- the walk ---------------------------------------------------------
    def _walk(self, root: Root) -> Iterable[tuple[str, Path]]:
        """(kind, folder) of every run / study below ``root``, parents before children."""
        stack: list[tuple[Path, int]] = [(root.path, 0)]
        while stack:
            d, depth = stack.pop()
            if (d / "study.json").is_file():
                yield "study", d
                continue                      # its runs are reached from the study
            if _is_run(d):
                yield "run", d
                continue
            if depth >= MAX_DEPTH:
                continue
            try:
                subs = sorted((e for e in os.scandir(d) if e.is_dir(follow_symlinks=False)),
                              key=lambda e: e.name, reverse=True)
            except OSError:
                continue
            for e in subs:
                if e.name.startswith(".") or e.name in _SKIP:
                    continue
                stack.append((Path(e.path), depth + 1))

    def entries(self) -> list[dict[str, Any]]:
        """Every run and study: ``name``, ``path``, ``kind`` (run / study), ``group`` and the summary."""
        out: list[dict[str, Any]] = []
        for root in self.roots:
            for kind, d in self._walk(root):
                name = self._name(root, d)
                group = self._name(root, d.parent) if kind == "run" and d != root.path else None
                if kind == "run":
                    row = {"name": name, "path": str(d), "kind": "run", "group": group, **run_summary(d)}
                else:
                    s = read_json(d / "study.json") or {}
                    ident = s.get("identity") if isinstance(s.get("identity"), dict) else {}
                    row = {"name": name, "path": str(d), "kind": "study", "group": None,
                           "experiment": ident.get("base") or ident.get("experiment") or d.name,
                           "circuit": ident.get("circuit"), "status": s.get("status", "unknown"),
                           "runs": s.get("runs"), "rmse_mm": None, "msse_mm": None, "energy_J": None,
                           "stalled": False, "rig": False, "timeseries": False}
                out.append(row)
        return out


# --------------------------------------------------------------------------
# time series and study tables
# --------------------------------------------------------------------------


def _read_series(d: Path) -> pd.DataFrame:
    f = d / "timeseries.parquet"
    if f.is_file():
        cols = None
        try:
            import pyarrow.parquet as pq

            names = set(pq.read_schema(f).names)
            cols = [c for c in SERIES_COLUMNS if c in names]
        except Exception:  # noqa: BLE001 - read everything then
            cols = None
        return pd.read_parquet(f, columns=cols)
    parts = sorted((d / "timeseries.parts").glob("part-*.parquet"))
    frames = []
    for p in parts:                     # a run being written: its complete parts
        try:
            frames.append(pd.read_parquet(p))
        except Exception:  # noqa: BLE001 - a part being renamed; the next call has it
            continue
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def load_series(d: Path, max_points: int = 3000) -> dict[str, Any]:
    """The run's time series for plotting: SI columns, down-sampled by a stride to ``max_points``.

    Parameters
    ----------
    d : Path
        The run folder.
    max_points : int
        Most samples returned per column (0: all). The stride is returned
        as ``stride`` (every ``stride``-th sample; the last one is kept).

    Returns
    -------
    dict
        ``columns`` (name -> list, NaN as None), ``samples`` (before
        down-sampling), ``stride``.
    """
    if not isinstance(max_points, int) or max_points < 0:
        raise PneumpcInputError(f"max_points={max_points!r} must be an integer >= 0 (0: every sample)")
    df = _read_series(d)
    n = len(df)
    if n == 0:
        return {"columns": {}, "samples": 0, "stride": 1}
    stride = 1 if max_points == 0 or n <= max_points else int(math.ceil(n / max_points))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    cols: dict[str, list] = {}
    for c in SERIES_COLUMNS:
        if c not in df:
            continue
        v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)[idx]
        if np.all(np.isnan(v)):
            continue
        cols[c] = [None if not math.isfinite(x) else float(x) for x in v]
    return {"columns": cols, "samples": n, "stride": stride}


def study_table(d: Path) -> dict[str, Any]:
    """A study's table for its page: the keys, one row per run (keys, metrics, ``run``), Pareto flags.

    The front is over (``rmse_mm``, ``energy_system_J``), both minimised,
    among complete, not stalled runs (as the study report's).
    """
    s = read_json(d / "study.json") or {}
    ident = s.get("identity") if isinstance(s.get("identity"), dict) else {}
    keys = list(ident.get("keys") or [])
    table = None
    for fname in ("results.parquet", "trials.parquet"):
        f = d / fname
        if f.is_file():
            table = pd.read_parquet(f)
            break
    if table is None:
        return {"study": s, "keys": keys, "rows": [], "objectives": []}
    if not keys:
        keys = [c for c in table.columns if "." in c]
    objectives = [c for c in ("rmse_mm", "energy_system_J") if c in table]
    front = np.zeros(len(table), dtype=bool)
    if len(objectives) == 2:
        ok = np.ones(len(table), dtype=bool)
        if "status" in table:
            ok &= (table["status"] == "complete").to_numpy()
        if "stalled" in table:
            ok &= ~table["stalled"].astype(bool).to_numpy()
        v = table[objectives].to_numpy(dtype=float)
        ok &= np.all(np.isfinite(v), axis=1)
        idx = np.flatnonzero(ok)
        for i in idx:
            le = np.all(v[idx] <= v[i], axis=1)
            lt = np.any(v[idx] < v[i], axis=1)
            front[i] = not np.any(le & lt)
    rows = []
    for i, rec in enumerate(table.to_dict(orient="records")):
        row = {}
        for k, v in rec.items():
            if isinstance(v, (float, np.floating)):
                row[k] = float(v) if math.isfinite(v) else None
            elif isinstance(v, (np.integer,)):
                row[k] = int(v)
            elif isinstance(v, (np.bool_,)):
                row[k] = bool(v)
            else:
                row[k] = v if isinstance(v, (int, str, bool)) or v is None else str(v)
        rd = rec.get("run_dir")
        row["run_folder"] = rd if isinstance(rd, str) and (d / rd).is_dir() else None
        row["pareto"] = bool(front[i])
        rows.append(row)
    return {"study": s, "keys": keys, "rows": rows, "objectives": objectives}
