"""Study and tuning files (SPEC 12): parsing, validation, expansion into runs.

A study file names a registry experiment (the base configuration) and the
keys to vary; every key is one that ``pneumpc run --set`` accepts::

    experiment = "PTest5-Nm5"
    [set]                                # optional: fixed overrides of the base
    n_patterns = 1
    [grid]                               # full factorial
    "controller.w_p" = [0.0, 9e-5, 3e-4]
    "plant.mass_scale" = [0.8, 1.0, 1.6]
    [sample]                             # optional Latin hypercube, crossed with the grid
    n = 8
    seed = 1
    "controller.w_bi" = [0.2, 1.0]

A file may instead hold several base experiments (``experiments = [...]``);
the experiment then becomes a study key of its own (column ``experiment``).

Every key and value is checked against the base configuration before
anything runs: a misspelt key, an empty grid, ``low > high``, a non-numeric
range or a value the key's validator rejects raises
:class:`~pneumpc.errors.PneumpcConfigError` naming the key and the fix.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pneumpc.errors import PneumpcConfigError

__all__ = ["StudySpec", "TuneSpec", "RunPoint", "load_study", "load_tune", "METRIC_COLUMNS",
           "expand"]

#: metric columns of every results table (SPEC 12), then the extra ones pneumpc adds
METRIC_COLUMNS: tuple[str, ...] = (
    "rmse_mm", "mae_mm", "msse_mm", "mos_mm", "energy_system_J", "stalled", "status",
    "energy_pump_J", "energy_valve_J", "start_time_s", "settling_time_s", "mode_switches",
    "switches_per_s", "unsettled_dwells", "solve_p99_ms", "init_energy_J",
)
#: the metric columns a tuning objective or constraint may name (numeric ones)
NUMERIC_METRICS: tuple[str, ...] = tuple(c for c in METRIC_COLUMNS if c not in ("stalled", "status"))


@dataclass(frozen=True)
class RunPoint:
    """One run of a study: the base experiment and the study keys' values (in order)."""

    experiment: str
    values: tuple[tuple[str, Any], ...]

    def overrides(self) -> dict[str, Any]:
        """The ``--set`` overrides of this point, as a dict."""
        return dict(self.values)


@dataclass(frozen=True)
class StudySpec:
    """A parsed ``STUDY.toml``.

    Attributes
    ----------
    experiments : tuple of str
        Base registry experiments (one, or several crossed with the keys).
    fixed : dict
        ``[set]``: overrides applied to every run before the study keys.
    grid : dict of str -> tuple
        Full-factorial keys and their values.
    sample_n : int
        Latin-hypercube samples (0 = none), crossed with every grid point.
    sample_seed : int
        Seed of the Latin hypercube.
    sample : dict of str -> (low, high)
        Ranges of the sampled keys (uniform in ``[low, high]``).
    timeseries : bool
        Keep each run's ``timeseries.parquet`` (``[output] timeseries``).
    path : Path or None
        The file it was read from.
    """

    experiments: tuple[str, ...]
    fixed: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    sample_n: int = 0
    sample_seed: int = 0
    sample: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    timeseries: bool = False
    path: Path | None = None

    @property
    def keys(self) -> tuple[str, ...]:
        """The study keys (result columns), in order: grid, then sampled."""
        ks = tuple(self.grid) + tuple(self.sample)
        return (("experiment",) + ks) if len(self.experiments) > 1 else ks

    def identity(self) -> dict[str, Any]:
        """What makes two files 'the same study' (its folder may be resumed and extended)."""
        return {"kind": "run", "experiments": list(self.experiments), "keys": list(self.keys)}


@dataclass(frozen=True)
class TuneSpec:
    """A parsed ``TUNE.toml`` (all objectives minimised, SPEC 12)."""

    experiment: str
    objectives: tuple[str, ...]
    search: Mapping[str, tuple[float, float]]
    constraints: Mapping[str, float] = field(default_factory=dict)
    fixed: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0
    integer_keys: frozenset[str] = frozenset()
    path: Path | None = None

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.search)

    def identity(self) -> dict[str, Any]:
        return {"kind": "tune", "experiments": [self.experiment], "keys": list(self.keys),
                "objectives": list(self.objectives), "constraints": dict(self.constraints)}


# --------------------------------------------------------------------------- parsing


def _read(path: str | Path) -> dict[str, Any]:
    from pneumpc.experiments.config import read_toml

    return read_toml(path, "study file")


def _check_keys(data: Mapping[str, Any], allowed: set[str], where: str) -> None:
    bad = sorted(set(data) - allowed)
    if bad:
        raise PneumpcConfigError(
            f"{where}: unknown entr{'y' if len(bad) == 1 else 'ies'} {', '.join(map(repr, bad))}; "
            f"allowed: {', '.join(sorted(allowed))}")


def _base(name: Any, where: str):
    from pneumpc.experiments.registry import get_experiment

    if not isinstance(name, str):
        raise PneumpcConfigError(f"{where}: experiment = {name!r} must be a registry name string, "
                                 "e.g. \"PTest5\" (see `pneumpc experiments`)")
    try:
        return get_experiment(name)
    except Exception as exc:  # PneumpcInputError lists the names
        raise PneumpcConfigError(f"{where}: {exc}") from None


def _try(cfg: Any, overrides: Mapping[str, Any], where: str) -> Any:
    """``cfg`` with ``overrides`` applied, or an error saying where the bad key is."""
    from pneumpc.experiments.config import apply_overrides

    try:
        return apply_overrides(cfg, dict(overrides))
    except PneumpcConfigError as exc:
        raise PneumpcConfigError(f"{where}: {exc}") from None


def _trajectory_paths(section: Mapping[str, Any], base: Path) -> dict[str, Any]:
    """``section`` with a relative ``trajectory.file`` (a value or a grid's list of values)
    resolved against the study file's folder ``base`` (SPEC 17.1), as ``--config`` does."""
    from pneumpc.experiments.profile import resolve_trajectory_path

    out = dict(section)
    v = out.get("trajectory.file")

    def one(x: Any) -> Any:
        return str(resolve_trajectory_path(x, base)) if isinstance(x, str) and x else x

    if isinstance(v, list):
        out["trajectory.file"] = [one(x) for x in v]
    elif v is not None:
        out["trajectory.file"] = one(v)
    return out


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _range(key: str, v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2 or not all(_number(x) for x in v):
        raise PneumpcConfigError(
            f"{where}: {key!r} = {v!r} must be a range [low, high] of two finite numbers, "
            f"e.g. \"{key}\" = [0.2, 1.0]")
    lo, hi = float(v[0]), float(v[1])
    if lo > hi:
        raise PneumpcConfigError(f"{where}: {key!r} = {v!r} has low > high; write [{hi:g}, {lo:g}]")
    return lo, hi


def _int_key(cfg: Any, key: str) -> bool:
    from pneumpc.experiments.config import get_key

    try:
        cur = get_key(cfg, key)
    except AttributeError:
        return False
    return isinstance(cur, int) and not isinstance(cur, bool)


def load_study(path: str | Path) -> StudySpec:
    """Parse and validate ``STUDY.toml`` (see the module docstring)."""
    data = _read(path)
    where = f"study file {str(path)!r}"
    _check_keys(data, {"experiment", "experiments", "set", "grid", "sample", "output",
                       "description"}, where)
    if ("experiment" in data) == ("experiments" in data):
        raise PneumpcConfigError(f"{where}: give exactly one of 'experiment = \"NAME\"' or "
                                 "'experiments = [\"NAME\", ...]'")
    names = data.get("experiments", [data.get("experiment")])
    if not isinstance(names, list) or not names:
        raise PneumpcConfigError(f"{where}: experiments = {names!r} must be a non-empty list of names")
    bases = [_base(n, where) for n in names]
    fixed = data.get("set", {})
    grid = data.get("grid", {})
    sample = dict(data.get("sample", {}))
    for sec, val in (("set", fixed), ("grid", grid), ("sample", sample)):
        if not isinstance(val, dict):
            raise PneumpcConfigError(f"{where}: [{sec}] must be a table of \"KEY\" = VALUE")
    base_dir = Path(path).resolve().parent  # a relative trajectory file is the study file's
    fixed, grid = _trajectory_paths(fixed, base_dir), _trajectory_paths(grid, base_dir)
    n = sample.pop("n", 0 if not sample else None)
    seed = sample.pop("seed", 0)
    if sample and n is None:
        raise PneumpcConfigError(f"{where}: [sample] needs n = NUMBER_OF_SAMPLES (an integer >= 1)")
    if isinstance(n, bool) or not isinstance(n, int) or n < 0 or (sample and n < 1):
        raise PneumpcConfigError(f"{where}: [sample] n = {n!r} must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PneumpcConfigError(f"{where}: [sample] seed = {seed!r} must be an integer >= 0")
    if not grid and not sample and len(bases) == 1:
        raise PneumpcConfigError(f"{where}: nothing to vary: add a [grid] or a [sample] section "
                                 "with at least one key")
    both = sorted(set(grid) & set(sample))
    if both:
        raise PneumpcConfigError(f"{where}: {', '.join(both)} is in both [grid] and [sample]; "
                                 "vary each key in one place")
    out_grid: dict[str, tuple[Any, ...]] = {}
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise PneumpcConfigError(
                f"{where}: [grid] {key!r} = {values!r} must be a non-empty list of values, "
                f"e.g. \"{key}\" = [1, 2]")
        out_grid[key] = tuple(values)
    ranges = {k: _range(k, v, f"{where}: [sample]") for k, v in sample.items()}
    for base in bases:
        cfg = _try(base, fixed, f"{where}: [set]")
        for key, values in out_grid.items():
            for v in values:
                _try(cfg, {key: v}, f"{where}: [grid]")
        for key, (lo, hi) in ranges.items():
            _try(cfg, {key: lo}, f"{where}: [sample]")
            _try(cfg, {key: hi}, f"{where}: [sample]")
    output = data.get("output", {})
    if not isinstance(output, dict):
        raise PneumpcConfigError(f"{where}: [output] must be a table")
    _check_keys(output, {"timeseries"}, f"{where}: [output]")
    ts = output.get("timeseries", False)
    if not isinstance(ts, bool):
        raise PneumpcConfigError(f"{where}: [output] timeseries = {ts!r} must be true or false")
    return StudySpec(experiments=tuple(b.name for b in bases), fixed=dict(fixed), grid=out_grid,
                     sample_n=int(n or 0), sample_seed=int(seed), sample=ranges, timeseries=ts,
                     path=Path(path))


def load_tune(path: str | Path) -> TuneSpec:
    """Parse and validate ``TUNE.toml`` (SPEC 12)."""
    data = _read(path)
    where = f"tune file {str(path)!r}"
    _check_keys(data, {"experiment", "objectives", "search", "constraints", "set", "seed",
                       "description"}, where)
    base = _base(data.get("experiment"), where)
    objectives = data.get("objectives")
    if (not isinstance(objectives, list) or not objectives
            or not all(isinstance(o, str) for o in objectives)):
        raise PneumpcConfigError(f"{where}: objectives = {objectives!r} must be a non-empty list of "
                                 f"metric names, e.g. [\"energy_system_J\", \"rmse_mm\"]")
    for o in objectives:
        if o not in NUMERIC_METRICS:
            raise PneumpcConfigError(f"{where}: objective {o!r} is not a metric; choose from "
                                     f"{', '.join(NUMERIC_METRICS)}")
    if len(set(objectives)) != len(objectives):
        raise PneumpcConfigError(f"{where}: objectives {objectives!r} repeat a metric")
    search = data.get("search", {})
    if not isinstance(search, dict) or not search:
        raise PneumpcConfigError(f"{where}: [search] must hold at least one \"KEY\" = [low, high]")
    constraints = data.get("constraints", {})
    if not isinstance(constraints, dict):
        raise PneumpcConfigError(f"{where}: [constraints] must be a table of METRIC = UPPER_BOUND")
    for m, v in constraints.items():
        if m not in NUMERIC_METRICS:
            raise PneumpcConfigError(f"{where}: constraint {m!r} is not a metric; choose from "
                                     f"{', '.join(NUMERIC_METRICS)}")
        if not _number(v):
            raise PneumpcConfigError(f"{where}: constraint {m} = {v!r} must be a finite number "
                                     "(an upper bound)")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise PneumpcConfigError(f"{where}: [set] must be a table of \"KEY\" = VALUE")
    fixed = _trajectory_paths(fixed, Path(path).resolve().parent)  # SPEC 17.1
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PneumpcConfigError(f"{where}: seed = {seed!r} must be an integer >= 0")
    cfg = _try(base, fixed, f"{where}: [set]")
    ranges = {k: _range(k, v, f"{where}: [search]") for k, v in search.items()}
    ints = set()
    for key, (lo, hi) in ranges.items():
        if _int_key(cfg, key):
            if not (float(lo).is_integer() and float(hi).is_integer()):
                raise PneumpcConfigError(f"{where}: [search] {key!r} is an integer key; give "
                                         f"integer bounds, not {[lo, hi]}")
            ints.add(key)
        _try(cfg, {key: int(lo) if key in ints else lo}, f"{where}: [search]")
        _try(cfg, {key: int(hi) if key in ints else hi}, f"{where}: [search]")
    return TuneSpec(experiment=base.name, objectives=tuple(objectives), search=ranges,
                    constraints={k: float(v) for k, v in constraints.items()}, fixed=dict(fixed),
                    seed=int(seed), integer_keys=frozenset(ints), path=Path(path))


# --------------------------------------------------------------------------- expansion


def _lhs(ranges: Mapping[str, tuple[float, float]], n: int, seed: int) -> list[tuple[float, ...]]:
    """``n`` Latin-hypercube points, uniform in the ranges (scipy.stats.qmc)."""
    from scipy.stats import qmc

    d = len(ranges)
    u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    lo = [r[0] for r in ranges.values()]
    hi = [r[1] for r in ranges.values()]
    return [tuple(float(x) for x in row) for row in qmc.scale(u, lo, hi)] if d else [()] * n


def expand(spec: StudySpec) -> list[RunPoint]:
    """Every run of ``spec``: experiments x grid (full factorial) x Latin-hypercube samples.

    Integer keys (``controller.Nm``) sampled from a range are rounded to the
    nearest integer. The order is deterministic: experiments, then the grid
    in file order (last key fastest), then the samples.
    """
    from pneumpc.experiments.registry import get_experiment

    grid_pts = list(itertools.product(*spec.grid.values())) if spec.grid else [()]
    samples = _lhs(spec.sample, spec.sample_n, spec.sample_seed) if spec.sample else [()]
    out: list[RunPoint] = []
    for name in spec.experiments:
        ints = {k for k in spec.sample if _int_key(get_experiment(name), k)}
        for g in grid_pts:
            for s in samples:
                vals = list(zip(spec.grid, g))
                vals += [(k, int(round(v)) if k in ints else v) for k, v in zip(spec.sample, s)]
                out.append(RunPoint(name, tuple(vals)))
    return out
