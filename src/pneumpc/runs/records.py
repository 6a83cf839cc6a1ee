"""Run records that survive failures (issue #5, item 5).

A run folder holds:

* ``status.json`` -- ``{"status": "running" | "complete" | "incomplete" |
  "failed", ...}``, written first and updated at every flush, so a folder
  always says what it holds;
* ``config.toml`` -- the resolved configuration (``--config`` reads it back);
* ``timeseries.parts/part-NNNNN.parquet`` -- the time series, written while
  the run goes, one complete Parquet file every ``chunk_rows`` samples, so
  even a killed process (``kill -9``, power loss) keeps all but the last
  chunk;
* ``timeseries.parquet`` (and ``.csv``) -- the parts joined, written when
  the run ends, whether it finished or was interrupted;
* ``metrics.json`` and figures, written by the runner.

A folder that already holds a run (finished or not) is never overwritten
unless ``force`` is given. :func:`check_writable` reports an output folder
that cannot be written before any simulation starts.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import socket
from pathlib import Path
from typing import Any

import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pneumpc._version import __version__
from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.config import config_to_dict
from pneumpc.experiments.fingerprint import config_fingerprint

__all__ = ["RunRecorder", "check_writable", "read_status", "prepare_run_dir", "live_writer", "move_aside",
           "RUN_FILES", "write_run", "read_run", "finished_run", "write_json", "jsonable",
           "METRICS_FILE"]

STATUS_FILE = "status.json"
METRICS_FILE = "metrics.json"
PARTS_DIR = "timeseries.parts"
#: files and folders a run writes (and ``--force`` removes before a re-run, with ``NAME.png``)
RUN_FILES = (
    STATUS_FILE, "config.toml", "metrics.json", "timeseries.parquet", "timeseries.csv", PARTS_DIR,
    STATUS_FILE + ".tmp", "metrics.json.tmp",
)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def check_writable(path: str | Path) -> Path:
    """Create ``path`` if needed and prove a file can be written there.

    Raises
    ------
    PneumpcInputError
        Naming the folder and the operating system's reason.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".pneumpc-write-test-{os.getpid()}"
        probe.write_bytes(b"ok")
        probe.unlink()
    except OSError as exc:
        raise PneumpcInputError(
            f"cannot write to output folder {str(p)!r} ({exc.strerror or exc}); "
            "choose another --out or fix its permissions"
        ) from None
    return p


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def read_status(run_dir: str | Path) -> dict[str, Any] | None:
    """The run's status record, or None if the folder holds no run.

    A record still saying ``"running"`` whose process no longer exists on
    this host is reported as ``"incomplete"`` (the process was killed).
    """
    f = Path(run_dir) / STATUS_FILE
    if not f.exists():
        return None
    try:
        st = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return {"status": "incomplete", "reason": "status.json unreadable"}
    if st.get("status") == "running" and st.get("host") == socket.gethostname():
        pid = st.get("pid")
        if isinstance(pid, int) and pid != os.getpid() and not _pid_alive(pid):
            st = dict(st, status="incomplete", reason=f"process {pid} ended without finishing the run")
    return st


def live_writer(st: dict[str, Any] | None) -> int | None:
    """The pid of another live process on this host still writing the run ``st``, else None."""
    if not st or st.get("status") != "running" or st.get("host") != socket.gethostname():
        return None
    pid = st.get("pid")
    if isinstance(pid, int) and pid != os.getpid() and _pid_alive(pid):
        return pid
    return None


def move_aside(run_dir: str | Path, tag: str = "failed") -> Path:
    """Rename ``run_dir`` to ``run_dir.TAG-<UTC timestamp>`` (kept as evidence) and return the new path."""
    p = Path(run_dir)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    dest = p.with_name(f"{p.name}.{tag}-{stamp}")
    k = 1
    while dest.exists():
        dest = p.with_name(f"{p.name}.{tag}-{stamp}-{k}")
        k += 1
    p.rename(dest)
    return dest


def prepare_run_dir(run_dir: str | Path, *, force: bool, fingerprint: str | None = None) -> Path:
    """Make ``run_dir`` ready for a new run: writable, and not holding a run unless ``force``.

    With ``force`` the files of the previous run (:data:`RUN_FILES` and its
    figure ``NAME.png``, NAME from its status) are removed; other files,
    other PNGs included, are left alone. A run still being written by a
    live process on this host is never touched, even with ``force``.
    """
    p = check_writable(run_dir)
    st = read_status(p)
    pid = live_writer(st)
    if pid is not None:
        raise PneumpcInputError(
            f"{str(p)!r} holds a run of {st.get('experiment', '?')} that process {pid} is still writing; "
            "wait for it to finish or stop it, or choose another --out"
        )
    has_data = st is not None or (p / "timeseries.parquet").exists() or (p / "metrics.json").exists()
    if has_data and not force:
        what = (st or {}).get("status", "unknown")
        exp = (st or {}).get("experiment", "?")
        raise PneumpcInputError(
            f"{str(p)!r} already holds a run of {exp} (status: {what}); "
            "pass --force to overwrite it, or choose another --out"
        )
    if has_data:
        for name in RUN_FILES:
            q = p / name
            if q.is_dir():
                shutil.rmtree(q)
            elif q.exists():
                q.unlink()
        exp = (st or {}).get("experiment")
        if isinstance(exp, str) and exp and "/" not in exp and "\\" not in exp:
            fig = p / f"{exp}.png"
            if fig.is_file():
                fig.unlink()
    return p


class RunRecorder:
    """Writes one run's time series incrementally and keeps its status current.

    Use as the closed loop's ``on_sample`` hook::

        rec = RunRecorder(run_dir, experiment="PTest5", fingerprint=fp)
        rec.start(config_toml)
        try:
            result = simulate_closed_loop(..., on_sample=rec.on_sample)
        except BaseException as exc:
            rec.close("incomplete", reason=repr(exc)); raise
        rec.close("complete")

    Parameters
    ----------
    run_dir : path
        The run folder (prepared with :func:`prepare_run_dir`).
    experiment : str
        Experiment name, recorded in the status.
    fingerprint : str
        Configuration hash, recorded in the status.
    chunk_rows : int
        Samples per Parquet part (500 = 5 s of a 100 Hz run).
    """

    def __init__(self, run_dir: str | Path, *, experiment: str, fingerprint: str = "",
                 chunk_rows: int = 500) -> None:
        self.dir = Path(run_dir)
        self.experiment = experiment
        self.fingerprint = fingerprint
        self.chunk_rows = int(chunk_rows)
        self._rows: list[dict[str, Any]] = []
        self._parts = 0
        self._n = 0
        self._schema: pa.Schema | None = None
        self._status: dict[str, Any] = {}
        self.closed = False

    # -- status ---------------------------------------------------------
    def _write_status(self, **changes: Any) -> None:
        self._status.update(changes, updated_utc=_now(), samples=self._n)
        tmp = self.dir / (STATUS_FILE + ".tmp")
        tmp.write_text(json.dumps(self._status, indent=2))
        os.replace(tmp, self.dir / STATUS_FILE)

    def start(self, config_toml: str, **info: Any) -> None:
        """Write ``status.json`` ("running") and ``config.toml``."""
        (self.dir / PARTS_DIR).mkdir(parents=True, exist_ok=True)
        (self.dir / "config.toml").write_text(config_toml)
        self._status = {
            "status": "running",
            "experiment": self.experiment,
            "fingerprint": self.fingerprint,
            "pneumpc_version": __version__,
            "started_utc": _now(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            **info,
        }
        self._write_status()

    # -- data -----------------------------------------------------------
    @property
    def samples(self) -> int:
        """Samples received so far."""
        return self._n + len(self._rows)

    def on_sample(self, row: dict[str, Any]) -> None:
        """Buffer one sample; write a Parquet part every ``chunk_rows`` samples."""
        self._rows.append(dict(row))
        if len(self._rows) >= self.chunk_rows:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples as the next Parquet part."""
        if not self._rows:
            return
        table = pa.Table.from_pandas(pd.DataFrame(self._rows), preserve_index=False)
        if self._schema is None:
            self._schema = table.schema
        else:
            table = table.cast(self._schema)
        name = self.dir / PARTS_DIR / f"part-{self._parts:05d}.parquet"
        pq.write_table(table, name.with_suffix(".tmp"))
        os.replace(name.with_suffix(".tmp"), name)
        self._parts += 1
        self._n += len(self._rows)
        self._rows = []
        self._write_status()

    def assemble(self, csv: bool = False) -> pd.DataFrame:
        """Join the parts into ``timeseries.parquet`` (and ``.csv``) and return the frame."""
        df = assemble_parts(self.dir)
        df.to_parquet(self.dir / "timeseries.parquet", index=False)
        if csv:
            df.to_csv(self.dir / "timeseries.csv", index=False)
        return df

    def close(self, status: str, *, reason: str = "", csv: bool = False, **info: Any) -> pd.DataFrame:
        """Flush, join the parts, record the final ``status`` and return the time series."""
        self.flush()
        df = self.assemble(csv=csv)
        shutil.rmtree(self.dir / PARTS_DIR, ignore_errors=True)
        self._write_status(status=status, reason=reason, finished_utc=_now(), **info)
        self.closed = True
        return df

    def update(self, **info: Any) -> None:
        """Add fields to the status record."""
        self._write_status(**info)


def assemble_parts(run_dir: str | Path) -> pd.DataFrame:
    """All Parquet parts of a run folder as one frame (empty if there are none)."""
    parts = sorted((Path(run_dir) / PARTS_DIR).glob("part-*.parquet"))
    if not parts:
        return pd.DataFrame()
    return pa.concat_tables([pq.read_table(p) for p in parts]).to_pandas()


# --------------------------------------------------------------------------
# metrics.json: the one envelope writer and reader (DESIGN 3)
# --------------------------------------------------------------------------


def jsonable(obj: Any) -> Any:
    """``obj`` with NaN/inf floats as None and numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as strict JSON (no NaN) atomically."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False))
    tmp.replace(path)


def write_run(run_dir: str | Path, cfg: Any, metrics: dict[str, Any], *, status: str,
              reason: str | None = None, **extra: Any) -> dict[str, Any]:
    """Write a run's ``metrics.json`` (atomically) with the one envelope; return what was written.

    The envelope (SPEC 10.3 plus the run keys): ``experiment`` and ``circuit``
    (when ``metrics`` lacks them), ``complete`` (``status == "complete"``),
    ``status``, ``reason`` (when given), ``extra`` keys (e.g. ``wall_time_s`` [s],
    ``loop``), ``fingerprint`` (:func:`~pneumpc.experiments.fingerprint.config_fingerprint`),
    ``pneumpc_version`` and the resolved ``config``. Used by ``pneumpc run``
    (finished and interrupted runs), the rig loop and the study engine.

    Parameters
    ----------
    run_dir : path
        The run folder (must exist).
    cfg : ExperimentConfig
        The run's configuration.
    metrics : dict
        The metrics (:func:`pneumpc.runs.runner.run_metrics`), or ``{}`` for
        a run that has none (failed before recording).
    status : str
        ``"complete"``, ``"incomplete"`` or ``"failed"``.
    """
    m = dict(metrics)
    m.setdefault("experiment", cfg.name)
    m.setdefault("circuit", cfg.circuit)
    m.update(complete=status == "complete", status=status)
    if reason is not None:
        m["reason"] = reason
    m.update(extra)
    m.update(fingerprint=config_fingerprint(cfg), pneumpc_version=__version__,
             config=config_to_dict(cfg))
    write_json(Path(run_dir) / METRICS_FILE, m)
    return m


def read_run(run_dir: str | Path, fingerprint: str | None = None) -> dict[str, Any] | None:
    """A run's ``metrics.json``; None when absent or unreadable, or (``fingerprint``
    given) made with another configuration or source."""
    try:
        m = json.loads((Path(run_dir) / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict):
        return None
    if fingerprint is not None and m.get("fingerprint") != fingerprint:
        return None
    return m


def finished_run(run_dir: str | Path, fingerprint: str) -> dict[str, Any] | None:
    """The metrics of a complete run made with ``fingerprint``, else None: the one reuse
    check of ``pneumpc reproduce`` and the study engine (a run is reused only then)."""
    m = read_run(run_dir, fingerprint)
    return m if m is not None and m.get("status") == "complete" else None
