"""``pneumpc study export``: a study's or tune's chosen row as a runnable configuration (SPEC 17.3).

A study folder (``pneumpc study run``) has ``results.parquet``, a tune folder
(``pneumpc study tune``) ``trials.parquet``; both have a ``run_dir`` and a
``fingerprint`` column, and every run folder's ``metrics.json`` holds the
run's resolved configuration. :func:`export_row` picks a row (by its trial
number, or the best complete -- and, in a tune, feasible -- row of one metric),
rebuilds the configuration from that ``metrics.json`` and checks that its
fingerprint is the row's before writing it: the file ``pneumpc run --config
FILE --out DIR`` runs is exactly the configuration that was simulated, so it
reproduces the row's metrics (with the same pneumpc source; D-WF4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from pneumpc.errors import PneumpcInputError
from pneumpc.experiments.config import (
    ExperimentConfig, _INFO_KEYS, _flatten, apply_overrides, config_to_toml,
)
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.registry import get_experiment
from pneumpc.runs.records import read_run

__all__ = ["ChosenRow", "study_table", "choose_row", "config_from_dict", "export_row"]

#: table files of a study folder and a tune folder
TABLES = ("results.parquet", "trials.parquet")


@dataclass(frozen=True)
class ChosenRow:
    """The row :func:`export_row` exported: its number, metrics and configuration."""

    trial: int
    row: dict[str, Any]
    cfg: ExperimentConfig
    metrics: dict[str, Any]
    path: Path


def study_table(study_dir: str | Path) -> tuple[pd.DataFrame, str]:
    """The results table of a study or tune folder, with a ``trial`` column, and its kind.

    A study's rows are numbered in table order (``trial`` = row index, as
    ``results.parquet`` lists the runs); a tune's rows carry Optuna's trial number.

    Raises
    ------
    PneumpcInputError
        The folder holds neither table.
    """
    d = Path(study_dir)
    for name in TABLES:
        p = d / name
        if p.is_file():
            df = pd.read_parquet(p)
            kind = "tune" if name == "trials.parquet" else "study"
            if "trial" not in df.columns:
                df = df.assign(trial=range(len(df)))
            return df, kind
    raise PneumpcInputError(
        f"{str(d)!r} is not a study or tune folder: it has neither results.parquet (`pneumpc study "
        "run`) nor trials.parquet (`pneumpc study tune`); give the --out folder of one of them")


def choose_row(df: pd.DataFrame, kind: str, *, trial: int | None = None,
               best: str | None = None) -> dict[str, Any]:
    """The row of trial number ``trial``, or the complete (tune: feasible) row with the smallest
    ``best`` metric (every objective is minimised, as in the tune; ties: the lower trial number).

    Raises
    ------
    PneumpcInputError
        Neither or both given, an unknown trial or metric, or no row that qualifies.
    """
    if (trial is None) == (best is None):
        raise PneumpcInputError("give exactly one of --trial N or --best METRIC (e.g. --best rmse_mm)")
    if trial is not None:
        hit = df[df["trial"] == trial]
        if hit.empty:
            raise PneumpcInputError(
                f"--trial {trial} is not in this {kind}: its trials are "
                f"{int(df['trial'].min())}..{int(df['trial'].max())}" if len(df) else
                f"--trial {trial}: this {kind} has no rows yet")
        row = hit.iloc[0].to_dict()
        if row.get("status") != "complete":
            raise PneumpcInputError(
                f"trial {trial} did not finish (status {row.get('status')!r}); choose a complete one")
        return row
    metrics = [c for c in df.columns if df[c].dtype.kind == "f"]
    if best not in df.columns or best not in metrics:
        raise PneumpcInputError(f"--best {best!r} is not a metric column of this {kind}; choose one of "
                                f"{', '.join(metrics)}")
    ok = df["status"] == "complete"
    if "feasible" in df.columns:
        ok &= df["feasible"].astype(bool)
    if "stalled" in df.columns:
        ok &= ~df["stalled"].astype(bool)
    cand = df[ok & df[best].notna()]
    if cand.empty:
        raise PneumpcInputError(f"no complete{' feasible' if kind == 'tune' else ''}, non-stalled row "
                                f"of this {kind} has a value of {best}")
    return cand.sort_values([best, "trial"], kind="stable").iloc[0].to_dict()


def config_from_dict(data: dict[str, Any]) -> ExperimentConfig:
    """The configuration of a ``metrics.json`` ``config`` entry (:func:`config_to_dict`'s form):
    the registry entry ``experiment`` with every other key applied as an override."""
    name = data.get("experiment")
    if not isinstance(name, str):
        raise PneumpcInputError("the run's metrics.json has no configuration ('config.experiment')")
    base = get_experiment(name)
    flat = _flatten({k: v for k, v in data.items() if k not in _INFO_KEYS})
    flat = {k: v for k, v in flat.items() if k != "controller.Np"}  # derived from Nm * Ndelta
    cfg = apply_overrides(base, flat)
    return cfg


def export_row(study_dir: str | Path, out: str | Path, *, trial: int | None = None,
               best: str | None = None) -> ChosenRow:
    """Write the chosen row's configuration to ``out`` (TOML, ``pneumpc run --config`` reads it).

    Raises
    ------
    PneumpcInputError
        Bad folder or choice; a run folder without its ``metrics.json``; a
        configuration that does not rebuild to the row's fingerprint (the
        study was made by other pneumpc source: re-run the study first).
    """
    d = Path(study_dir)
    df, kind = study_table(d)
    row = choose_row(df, kind, trial=trial, best=best)
    n = int(row["trial"])
    run_dir = d / str(row.get("run_dir") or "")
    m = read_run(run_dir)
    if m is None or not isinstance(m.get("config"), dict):
        raise PneumpcInputError(f"trial {n}: its run folder {str(run_dir)!r} has no readable "
                                "metrics.json; re-run the study to rebuild it")
    cfg = config_from_dict(m["config"])
    fp = config_fingerprint(cfg)
    for where, recorded in ((f"the {kind}'s table", row.get("fingerprint")),
                            (f"{run_dir / 'metrics.json'}", m.get("fingerprint"))):
        if fp != recorded:
            raise PneumpcInputError(
                f"trial {n}: its configuration rebuilds to fingerprint {fp}, not the {recorded} "
                f"recorded in {where} (the {kind} was made by another pneumpc version or source); "
                "re-run the study with this pneumpc, then export")
    p = Path(out)
    if p.suffix.lower() != ".toml":
        raise PneumpcInputError(f"--out {str(p)!r} must be a .toml file")
    shown = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}
    metric = (f"best {best} = {shown.get(best)}" if best else f"trial {n}")
    head = (f"# exported by `pneumpc study export` from {d} ({kind}), {metric}\n"
            f"# trial {n}, fingerprint {fp}; rmse_mm = {shown.get('rmse_mm')}, "
            f"energy_system_J = {shown.get('energy_system_J')}\n"
            f"# run it: pneumpc run --config {p.name} --out DIR\n")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(head + config_to_toml(cfg))
    except OSError as exc:
        raise PneumpcInputError(f"cannot write {str(p)!r}: {exc.strerror or exc}") from None
    return ChosenRow(n, row, cfg, m, p)
