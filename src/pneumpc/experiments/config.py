"""Experiment configurations: frozen, documented, and changeable key by key.

An :class:`ExperimentConfig` says everything a run needs: the circuit, the
number of cycloidal patterns, the controller settings, the plant options,
the model parameters and the metric thresholds. The registry
(:mod:`pneumpc.experiments.registry`) holds the published ones; a user
copies one and changes it with dotted keys, exactly what
``pneumpc run NAME --set KEY=VALUE`` and ``--config FILE`` do::

    cfg = get_experiment("PTest5")
    cfg = apply_overrides(cfg, {"controller.Nm": "5", "params.geometry.M": "2.0"})

Keys (see :func:`allowed_keys`):

* top level: ``n_patterns``, ``seed`` (measurement noise), ``init_in_totals``
  (VC: count the tank pre-charge in the energy totals);
* ``controller.*``: :class:`pneumpc.control.config.DVMPCConfig` fields
  (``Nm``, ``Ndelta``, the weights, ``solver``; ``Np`` follows ``Nm * Ndelta``);
* ``plant.*``: :class:`pneumpc.plant.options.PlantOptions` fields;
* ``params.*``: :class:`pneumpc.params.SystemParams`, dotted
  (``params.geometry.M``);
* ``metrics.*``: :class:`pneumpc.experiments.metrics.MetricRules` fields.

Values are TOML literals (``2.0``, ``true``, ``"hold"``, ``[1, 2]``). An
unknown key or an impossible value raises
:class:`~pneumpc.errors.PneumpcConfigError` naming the key and what is
allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import tomli_w

from pneumpc.control.config import DVMPCConfig
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.metrics import MetricRules
from pneumpc.experiments.trajectory import trajectory_duration
from pneumpc.params import DEFAULT_PARAMS, SystemParams, params_to_dict, with_overrides
from pneumpc.plant.options import PlantOptions

__all__ = [
    "ControllerSettings",
    "ExperimentConfig",
    "apply_overrides",
    "parse_set_options",
    "load_config_file",
    "config_to_dict",
    "config_to_toml",
    "config_fingerprint",
    "allowed_keys",
]

TOP_LEVEL_KEYS = ("n_patterns", "seed", "init_in_totals")
SECTIONS = ("controller", "plant", "params", "metrics")


#: The controller section is the controllers' own validated dataclass
#: (:class:`pneumpc.control.config.DVMPCConfig`); ``Np`` is re-derived from
#: ``Nm * Ndelta`` whenever either changes.
ControllerSettings = DVMPCConfig


@dataclass(frozen=True)
class ExperimentConfig:
    """One named, documented experiment (SPEC 6).

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"PTest5"``.
    circuit : str
        ``"DPC"`` or ``"VC"``.
    description : str
        What the experiment is and where it comes from.
    n_patterns : int
        Cycloidal patterns of the setpoint (2 for the 7.5 s tests).
    controller : DVMPCConfig
        DVMPC settings (Nm, Ndelta, weights, solver).
    plant : PlantOptions
        Simulator options (noise, leakage, mismatch knobs).
    params : SystemParams
        Model parameters of the rig (plant and controller share them).
    metrics : MetricRules
        Thresholds of the SSE flags and settling rules.
    seed : int
        Seed of the measurement noise.
    init_in_totals : bool
        VC: count the pre-charge energy in the pump/system totals (short
        tests, SPEC 7) or report it only separately (the long test).
    long : bool
        A long-duration comparison test (SPEC 6.3).
    overrides : tuple of str
        The ``KEY=VALUE`` changes applied to the registry entry, in order.
    """

    name: str
    circuit: str
    description: str
    n_patterns: int
    controller: DVMPCConfig
    plant: PlantOptions = field(default_factory=PlantOptions)
    params: SystemParams = DEFAULT_PARAMS
    metrics: MetricRules = field(default_factory=MetricRules)
    seed: int = 0
    init_in_totals: bool = True
    long: bool = False
    overrides: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.circuit not in ("DPC", "VC"):
            raise PneumpcConfigError(f"circuit = {self.circuit!r} must be 'DPC' or 'VC'")
        n = self.n_patterns
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 1000:
            raise PneumpcConfigError(f"n_patterns = {n!r} is not allowed: it must be an integer in 0..1000")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PneumpcConfigError(f"seed = {self.seed!r} is not allowed: it must be an integer >= 0")
        for name in ("init_in_totals", "long"):
            if not isinstance(getattr(self, name), bool):
                raise PneumpcConfigError(f"{name} = {getattr(self, name)!r} must be true or false")

    @property
    def duration_s(self) -> float:
        """Tracking duration [s]."""
        return trajectory_duration(self.n_patterns)

    @property
    def n_steps(self) -> int:
        """Number of control samples of the tracking phase."""
        return int(round(self.duration_s / self.params.timing.Ts)) + 1


# --------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------


def _parse_literal(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _coerce(current: Any, value: Any, key: str) -> Any:
    """``value`` converted to the type of ``current``, or an error naming ``key``."""
    if isinstance(current, bool):
        if isinstance(value, bool):
            return value
        raise PneumpcConfigError(f"{key} = {value!r} is not allowed: it must be true or false")
    if isinstance(current, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise PneumpcConfigError(f"{key} = {value!r} is not allowed: it must be an integer")
    if isinstance(current, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise PneumpcConfigError(f"{key} = {value!r} is not allowed: it must be a number")
    if isinstance(current, str):
        if isinstance(value, str):
            return value
        raise PneumpcConfigError(f"{key} = {value!r} is not allowed: it must be a string")
    if isinstance(current, tuple):
        if isinstance(value, (list, tuple)):
            return tuple(value)
        raise PneumpcConfigError(f"{key} = {value!r} is not allowed: it must be a list")
    return value


def _replace_leaf(obj: Any, name: str, value: Any, key: str, section: str) -> Any:
    known = [f.name for f in fields(obj)]
    if name not in known:
        raise PneumpcConfigError(
            f"unknown key {key!r}; allowed keys under {section!r}: {', '.join(known)}"
        )
    current = getattr(obj, name)
    if dataclasses.is_dataclass(current):
        raise PneumpcConfigError(f"{key!r} is a section, not a value; set one of its keys")
    try:
        value = _coerce(current, value, key)
        if hasattr(obj, "replace"):  # DVMPCConfig re-derives Np; PlantOptions validates
            return obj.replace(**{name: value})
        return dataclasses.replace(obj, **{name: value})
    except PneumpcConfigError as exc:
        msg = str(exc)
        raise PneumpcConfigError(msg if key in msg else f"{key}: {msg}") from None


def allowed_keys(cfg: ExperimentConfig | None = None) -> list[str]:
    """Every key ``--set`` accepts, dotted (``params`` keys listed by section)."""
    cfg = cfg or ExperimentConfig("x", "DPC", "", 2, DVMPCConfig())
    keys = list(TOP_LEVEL_KEYS)
    keys += [f"controller.{f.name}" for f in fields(cfg.controller)]
    keys += [f"plant.{f.name}" for f in fields(cfg.plant)]
    keys += [f"metrics.{f.name}" for f in fields(cfg.metrics)]
    from pneumpc.params import field_info

    keys += [f"params.{r['key']}" for r in field_info(cfg.params)]
    return keys


def _apply_one(cfg: ExperimentConfig, key: str, value: Any) -> ExperimentConfig:
    parts = key.strip().split(".")
    head = parts[0]
    if len(parts) == 1:
        if head not in TOP_LEVEL_KEYS:
            raise PneumpcConfigError(
                f"unknown key {key!r}; allowed top-level keys: {', '.join(TOP_LEVEL_KEYS)}, "
                f"or a dotted key under {', '.join(s + '.' for s in SECTIONS)} "
                "(e.g. controller.Nm, plant.noise_y, params.geometry.M, metrics.settle_samples)"
            )
        return _replace_leaf(cfg, head, value, key, "the top level")
    if head not in SECTIONS:
        raise PneumpcConfigError(
            f"unknown key {key!r}; a dotted key starts with one of {', '.join(SECTIONS)}"
        )
    if head == "params":
        try:
            params = with_overrides(cfg.params, {".".join(parts[1:]): value})
        except PneumpcConfigError as exc:
            raise PneumpcConfigError(f"{key}: {exc}") from None
        return dataclasses.replace(cfg, params=params)
    if len(parts) != 2:
        raise PneumpcConfigError(f"unknown key {key!r}; {head} keys have one level: {head}.NAME")
    new = _replace_leaf(getattr(cfg, head), parts[1], value, key, head)
    return dataclasses.replace(cfg, **{head: new})


def apply_overrides(cfg: ExperimentConfig, overrides: Mapping[str, Any]) -> ExperimentConfig:
    """Return ``cfg`` with dotted-key overrides applied in order.

    String values are parsed as TOML literals (so ``"5"`` becomes 5 and
    ``"true"`` becomes True); a string that is not a TOML literal stays a
    string.
    """
    done = list(cfg.overrides)
    for key, raw in overrides.items():
        value = _parse_literal(raw) if isinstance(raw, str) else raw
        new = _apply_one(cfg, str(key), value)
        if new != cfg:  # record only what changed (a full config file repeats every default)
            done.append(f"{key}={raw if isinstance(raw, str) else json.dumps(raw)}")
        cfg = new
    return dataclasses.replace(cfg, overrides=tuple(done))


def parse_set_options(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` as an ordered dict; a malformed item raises PneumpcConfigError."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise PneumpcConfigError(
                f"--set {item!r} is not KEY=VALUE; e.g. --set controller.Nm=5 or --set params.geometry.M=2.0"
            )
        out[key.strip()] = value.strip()
    return out


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


_INFO_KEYS = ("experiment", "circuit", "description", "long", "overrides")


def load_config_file(cfg: ExperimentConfig, path: str | Path) -> ExperimentConfig:
    """Apply a TOML configuration file (the format :func:`config_to_toml` writes) to ``cfg``.

    The informational keys ``experiment``, ``circuit``, ``description``,
    ``long`` and ``overrides`` are checked or ignored; every other key is an
    override.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise PneumpcConfigError(f"config file {str(p)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PneumpcConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
    exp = data.get("experiment")
    if exp is not None and str(exp).lower() != cfg.name.lower():
        raise PneumpcConfigError(
            f"config file {str(p)!r} is for experiment {exp!r}, not {cfg.name!r}; "
            f"run `pneumpc run {exp} --config {p}` or remove the 'experiment' key"
        )
    circuit = data.get("circuit")
    if circuit is not None and str(circuit).upper() != cfg.circuit:
        raise PneumpcConfigError(f"config file {str(p)!r} is for circuit {circuit!r}, {cfg.name} is {cfg.circuit}")
    flat = {k: v for k, v in _flatten({k: v for k, v in data.items() if k not in _INFO_KEYS}).items()}
    return apply_overrides(cfg, flat)


def config_to_dict(cfg: ExperimentConfig) -> dict[str, Any]:
    """Nested plain form of ``cfg`` (what the TOML file and metrics.json hold)."""
    return {
        "experiment": cfg.name,
        "circuit": cfg.circuit,
        "description": cfg.description,
        "long": cfg.long,
        "overrides": list(cfg.overrides),
        "n_patterns": cfg.n_patterns,
        "seed": cfg.seed,
        "init_in_totals": cfg.init_in_totals,
        "controller": params_to_dict(cfg.controller),
        "plant": params_to_dict(cfg.plant),
        "metrics": params_to_dict(cfg.metrics),
        "params": params_to_dict(cfg.params),
    }


def config_to_toml(cfg: ExperimentConfig) -> str:
    """``cfg`` as a TOML file that ``--config`` reads back to the same configuration."""
    d = config_to_dict(cfg)
    # Np is derived from Nm * Ndelta (a stale Np in an edited file would be an error);
    # TOML has no null: unset options (None) are left out and keep their defaults
    d["controller"] = {k: v for k, v in d["controller"].items() if k != "Np" and v is not None}
    head = (
        f"# pneumpc experiment {cfg.name} ({cfg.circuit}): {cfg.description}\n"
        f"# Edit and run with: pneumpc run {cfg.name} --config THIS_FILE --out DIR\n"
        f"# controller Np = Nm * Ndelta = {cfg.controller.Np}\n"
    )
    return head + tomli_w.dumps(d)


def config_fingerprint(cfg: ExperimentConfig) -> str:
    """Short hash of everything that changes the run's result (not name/description).

    Includes ``pneumpc.__version__``: a run made by another version of the
    code is not "the same configuration", so ``reproduce`` never reuses it.
    """
    from pneumpc._version import __version__

    d = config_to_dict(cfg)
    for k in ("description", "overrides"):
        d.pop(k)
    d["pneumpc_version"] = __version__
    blob = json.dumps(d, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
