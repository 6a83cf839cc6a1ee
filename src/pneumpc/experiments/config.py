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

* top level: ``variant`` (``"rig"``, the default, or ``"literal"``: see
  :mod:`pneumpc.experiments.variants`; applied before every other key),
  ``n_patterns``, ``idle_s`` (idle gap after each pattern [s], SPEC 9;
  :mod:`pneumpc.experiments.trajectory`), ``seed`` (measurement noise),
  ``init_in_totals`` (VC: count the tank pre-charge in the energy totals);
* ``controller.*``: the fields of whichever controller the experiment has
  (a tagged choice, :data:`CONTROLLER_KINDS`): ``controller.kind`` is
  ``"dvmpc"`` (:class:`pneumpc.control.config.DVMPCConfig`: ``Nm``,
  ``Ndelta``, the weights, ``solver``; ``Np`` follows ``Nm * Ndelta``),
  ``"smc"`` (:class:`pneumpc.control.smc.SMCConfig`), ``"pid"``
  (:class:`pneumpc.control.pid.PIDConfig`), SPEC 14, or ``"mpc"``
  (:class:`pneumpc.control.mpc.MPCConfig`: ``horizon``, the weights, the
  modulator, SPEC 19). Setting
  ``controller.kind`` to another kind starts from that kind's defaults; it
  is applied before the other ``controller.*`` keys;
* ``plant.*``: :class:`pneumpc.plant.options.PlantOptions` fields;
* ``params.*``: :class:`pneumpc.params.SystemParams`, dotted
  (``params.geometry.M``): the rig, i.e. the plant and, by default, the
  controller's model of it;
* ``model.*``: the same dotted keys as ``params.*``, applied to the
  controller's prediction model only (SPEC 10.2): ``model.pumps.A.arx.a``
  changes what the controller predicts, not the rig;
* ``metrics.*``: :class:`pneumpc.experiments.metrics.MetricRules` fields;
* ``trajectory.file``: a setpoint profile (CSV ``t_s,y_m`` or TOML
  ``[trajectory]``, SPEC 17.1; :mod:`pneumpc.experiments.profile`) instead
  of the standard setpoint; the duration follows the file. A relative path
  resolves against the folder of the configuration file that sets it, else
  the working directory; the configuration records the absolute path and
  ``trajectory.sha256``, the hash of the file's content (a recorded hash
  that no longer matches the file is an error).
* ``rig.*``: :class:`pneumpc.experiments.rig_options.RigOptions` fields, a
  real rig's safety settings (``rig.soft_limits_m``, the start check; SPEC
  17.2), used by ``pneumpc rig run`` only.

Values are TOML literals (``2.0``, ``true``, ``"hold"``, ``[1, 2]``). An
unknown key or an impossible value raises
:class:`~pneumpc.errors.PneumpcConfigError` naming the key and what is
allowed.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import tomli_w

from pneumpc.control.config import DVMPCConfig
from pneumpc.control.pid import PIDConfig
from pneumpc.control.smc import SMCConfig
from pneumpc.control.mpc import MPCConfig  # SPEC 19 (issue 20)
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.metrics import MetricRules
from pneumpc.experiments.profile import Profile, check_trajectory, load_profile, resolve_trajectory_path
from pneumpc.experiments.rig_options import RigOptions  # SPEC 17.2
from pneumpc.experiments.trajectory import trajectory_duration
from pneumpc.experiments.variants import READINGS, VARIANT_KEYS, VARIANTS
from pneumpc.loop import n_samples
from pneumpc.params import DEFAULT_PARAMS, SystemParams, params_to_dict, with_overrides
from pneumpc.plant.options import PlantOptions

__all__ = [
    "ExperimentConfig",
    "apply_overrides",
    "parse_set_options",
    "load_config_file",
    "config_to_dict",
    "config_to_toml",
    "config_fingerprint",
    "apply_variant",
    "variant_values",
    "get_key",
    "source_fingerprint",
    "read_toml",
    "allowed_keys",
    "CONTROLLER_KINDS",
    "controller_kind",
    "TrajectoryOptions",
    "apply_params_files",
]

TOP_LEVEL_KEYS = ("variant", "n_patterns", "idle_s", "seed", "init_in_totals")
#: the trajectory keys, applied after every other key of one call (the stroke check needs the params)
TRAJECTORY_KEYS = ("trajectory.file", "trajectory.sha256")
SECTIONS = ("controller", "plant", "params", "model", "metrics", "rig", "trajectory")


#: the controller kinds of ``controller.kind`` and their settings classes (SPEC 5, 14)
CONTROLLER_KINDS: dict[str, type] = {"dvmpc": DVMPCConfig, "smc": SMCConfig, "pid": PIDConfig,
                                     "mpc": MPCConfig}  # "mpc": SPEC 19, issue 20


def controller_kind(controller: Any) -> str:
    """``"dvmpc"``, ``"smc"``, ``"pid"`` or ``"mpc"`` for a controller settings object."""
    for kind, cls in CONTROLLER_KINDS.items():
        if isinstance(controller, cls):
            return kind
    raise PneumpcConfigError(
        f"controller must be one of {', '.join(c.__name__ for c in CONTROLLER_KINDS.values())}, "
        f"got {type(controller).__name__}")


@dataclass(frozen=True)
class TrajectoryOptions:
    """A user setpoint trajectory (SPEC 17.1); the default (no file) is the standard one of SPEC 6.1.

    Attributes
    ----------
    file : str or None
        Absolute path of a CSV (``t_s,y_m``) or TOML (``[trajectory]``)
        setpoint profile [-]; None: the standard trajectory (``n_patterns``,
        ``idle_s``). Set with ``--trajectory FILE`` or ``trajectory.file``; a
        relative path resolves against the configuration file's folder, else
        the working directory; a bare name (``pick-and-place``) finds a
        packaged example. With a file, ``n_patterns`` and ``idle_s`` do not
        apply: the duration is the file's.
    sha256 : str or None
        SHA-256 of the file's content [-], recorded when the file is read; it
        enters the run fingerprint, so a changed file is a different run.
        Setting it checks the file still has that content.
    """

    file: str | None = None
    sha256: str | None = None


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
        Cycloidal patterns of the setpoint (2 for the 7.5 s tests) [-], 0..1000
        (0: the first step and its dwell only, 1.5 s).
    controller : DVMPCConfig, SMCConfig or PIDConfig
        DVMPC settings (Nm, Ndelta, weights, solver).
    plant : PlantOptions
        Simulator options (noise, leakage, mismatch knobs).
    params : SystemParams
        Model parameters of the rig (plant and controller share them).
    metrics : MetricRules
        Thresholds of the SSE flags and settling rules.
    seed : int
        Seed of the measurement noise [-], >= 0.
    variant : {"rig", "rig-0.2", "literal"}
        The reading of the source this configuration started from
        (:mod:`pneumpc.experiments.variants`); setting it sets every key of
        that reading, before any other key. The registry's experiments use
        ``"rig"`` (the default reading, calibrated, SPEC 16).
    model : tuple of (str, value)
        Overrides of the controller's copy of ``params`` (dotted
        :class:`~pneumpc.params.SystemParams` keys, in order); the plant
        keeps ``params``.
    init_in_totals : bool
        VC: count the pre-charge energy in the pump/system totals (short
        tests, SPEC 7) or report it only separately (the long test).
    long : bool
        A long-duration comparison test (SPEC 6.3).
    idle_s : float
        Idle gap after each pattern [s], 0..3600: the setpoint holding 30 mm
        (SPEC 9, duty cycles; 0 = the standard trajectory).
    overrides : tuple of str
        The ``KEY=VALUE`` changes applied to the registry entry, in order.
    trajectory : TrajectoryOptions
        A user setpoint profile (``trajectory.file``, SPEC 17.1); by default
        none: the standard trajectory.
    rig : RigOptions
        A real rig's safety settings for ``pneumpc rig run`` (SPEC 17.2):
        ``soft_limits_m`` [m], ``start_check``, ``start_tolerance_m`` [m],
        ``move_speed_m_s`` [m/s], ``move_timeout_s`` [s]. The defaults (no
        soft limits) change no run.
    """

    name: str
    circuit: str
    description: str
    n_patterns: int
    controller: DVMPCConfig | SMCConfig | PIDConfig | MPCConfig
    plant: PlantOptions = field(default_factory=PlantOptions)
    params: SystemParams = DEFAULT_PARAMS
    metrics: MetricRules = field(default_factory=MetricRules)
    seed: int = 0
    variant: str = "literal"
    model: tuple[tuple[str, Any], ...] = ()
    init_in_totals: bool = True
    long: bool = False
    idle_s: float = 0.0
    overrides: tuple[str, ...] = ()
    trajectory: TrajectoryOptions = field(default_factory=TrajectoryOptions)
    rig: RigOptions = field(default_factory=RigOptions)

    def __post_init__(self) -> None:
        if self.circuit not in ("DPC", "VC"):
            raise PneumpcConfigError(f"circuit = {self.circuit!r} must be 'DPC' or 'VC'")
        n = self.n_patterns
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 1000:
            raise PneumpcConfigError(f"n_patterns = {n!r} is not allowed: it must be an integer in 0..1000")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PneumpcConfigError(f"seed = {self.seed!r} is not allowed: it must be an integer >= 0")
        idle = self.idle_s
        if (isinstance(idle, bool) or not isinstance(idle, (int, float)) or not idle == idle
                or not 0.0 <= idle <= 3600.0):
            raise PneumpcConfigError(
                f"idle_s = {idle!r} is not allowed: it must be a number of seconds in 0..3600")
        if self.variant not in VARIANTS:
            raise PneumpcConfigError(
                f"variant = {self.variant!r} is unknown; choose one of "
                f"{', '.join(map(repr, VARIANTS))} (SPEC 10.2)")
        for name in ("init_in_totals", "long"):
            if not isinstance(getattr(self, name), bool):
                raise PneumpcConfigError(f"{name} = {getattr(self, name)!r} must be true or false")
        controller_kind(self.controller)  # a known controller kind
        check = getattr(self.controller, "check_timing", None)
        if check is not None:  # e.g. a PWM period that is not a whole number of samples
            check(self.params.timing.Ts)
        if self.trajectory.file is not None:  # SPEC 17.1: every setpoint inside the stroke
            # (less rig.soft_limits_m where set, SPEC 17.1/17.2)
            if self.idle_s:
                raise PneumpcConfigError(
                    f"idle_s = {self.idle_s!r} applies to the standard trajectory only; with "
                    f"trajectory.file = {self.trajectory.file!r} put the idle time in the file "
                    "(a hold segment) and leave idle_s = 0")
            g = self.params.geometry
            check_trajectory(self.profile, g.y_min, g.y_max, self.rig.soft_limits_m or None)

    @property
    def model_params(self) -> SystemParams:
        """The controller's prediction-model parameters: ``params`` with ``model`` applied."""
        return with_overrides(self.params, dict(self.model)) if self.model else self.params

    @property
    def profile(self) -> Profile | None:
        """The user setpoint profile of ``trajectory.file`` (SPEC 17.1), None for the standard one.

        Read from the recorded path and checked against the recorded hash (a changed file raises
        :class:`~pneumpc.errors.PneumpcConfigError`); parsed once per process and content.
        """
        if self.trajectory.file is None:
            return None
        return load_profile(self.trajectory.file, self.trajectory.sha256)

    @property
    def duration_s(self) -> float:
        """Tracking duration [s]: the standard trajectory's, or the profile's (``trajectory.file``)."""
        if self.trajectory.file is not None:
            return self.profile.duration_s
        return trajectory_duration(self.n_patterns, self.idle_s)

    @property
    def n_steps(self) -> int:
        """Number of control samples of the tracking phase."""
        return n_samples(self.duration_s, self.params.timing.Ts)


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
        # an optional key (default None, e.g. controller.delay) can be set back to None
        optional = value is None and next(f for f in fields(obj) if f.name == name).default is None
        value = value if optional else _coerce(current, value, key)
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
    keys += ["controller.kind"] + [f"controller.{f.name}" for f in fields(cfg.controller)]
    for section in SECTIONS:  # every one-level section (plant, metrics, and any added later)
        if section not in ("controller", "params", "model"):
            keys += [f"{section}.{f.name}" for f in fields(getattr(cfg, section))]
    from pneumpc.params import field_info

    keys += [f"params.{r['key']}" for r in field_info(cfg.params)]
    keys += [f"model.{r['key']}" for r in field_info(cfg.params)]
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
    if head == "model":
        sub = ".".join(parts[1:])
        model = tuple((k, v) for k, v in cfg.model if k != sub) + ((sub, _freeze(value)),)
        try:  # validated against the rig's parameters, as the controller will see them
            with_overrides(cfg.params, dict(model))
        except PneumpcConfigError as exc:
            raise PneumpcConfigError(f"{key}: {exc}") from None
        return dataclasses.replace(cfg, model=model)
    if len(parts) != 2:
        raise PneumpcConfigError(f"unknown key {key!r}; {head} keys have one level: {head}.NAME")
    if head == "trajectory":
        return _apply_trajectory(cfg, parts[1], value, key)
    if head == "controller" and parts[1] == "kind":
        if not isinstance(value, str) or value not in CONTROLLER_KINDS:
            raise PneumpcConfigError(
                f"{key} = {value!r} is not allowed: choose one of "
                f"{', '.join(map(repr, CONTROLLER_KINDS))} (SPEC 5, 14)")
        if value == controller_kind(cfg.controller):
            return cfg
        return dataclasses.replace(cfg, controller=CONTROLLER_KINDS[value]())
    new = _replace_leaf(getattr(cfg, head), parts[1], value, key, head)
    return dataclasses.replace(cfg, **{head: new})


def _apply_trajectory(cfg: ExperimentConfig, name: str, value: Any, key: str) -> ExperimentConfig:
    """``trajectory.file`` (read, hashed, checked) or ``trajectory.sha256`` (checked), SPEC 17.1."""
    if name == "file":
        if value is None or value == "":
            return dataclasses.replace(cfg, trajectory=TrajectoryOptions())
        if not isinstance(value, str):
            raise PneumpcConfigError(f"{key} = {value!r} must be a path string, e.g. "
                                     "trajectory.file = \"trajectories/steps.csv\"")
        path = resolve_trajectory_path(value)
        prof = load_profile(path)
        return dataclasses.replace(cfg, trajectory=TrajectoryOptions(str(path), prof.sha256))
    if name == "sha256":
        cur = cfg.trajectory
        if value is None or value == "":
            return cfg
        if cur.file is None:
            raise PneumpcConfigError(f"{key} = {value!r} needs trajectory.file: set the file first")
        if not isinstance(value, str) or value != cur.sha256:
            raise PneumpcConfigError(
                f"trajectory file {cur.file!r} has changed since this configuration was written "
                f"(recorded sha256 {str(value)[:12]}..., the file now has {str(cur.sha256)[:12]}...); "
                "restore the file, or remove the trajectory.sha256 line to use the new content")
        return cfg
    raise PneumpcConfigError(f"unknown key {key!r}; allowed keys under 'trajectory': file, sha256")


def _freeze(value: Any) -> Any:
    """Lists as tuples, so a configuration stays hashable and comparable."""
    return tuple(_freeze(v) for v in value) if isinstance(value, (list, tuple)) else value


def apply_overrides(cfg: ExperimentConfig, overrides: Mapping[str, Any]) -> ExperimentConfig:
    """Return ``cfg`` with dotted-key overrides applied in order.

    String values are parsed as TOML literals (so ``"5"`` becomes 5 and
    ``"true"`` becomes True); a string that is not a TOML literal stays a
    string. A ``variant`` key is applied first, wherever it stands: it sets
    every key of that reading (:mod:`pneumpc.experiments.variants`), and the
    other keys then change the result.
    """
    done = list(cfg.overrides)
    items = list(overrides.items())
    items.sort(key=lambda kv: str(kv[0]).strip() != "variant")  # stable: variant first
    # then the controller kind, so its fields validate against the chosen kind's dataclass
    items.sort(key=lambda kv: str(kv[0]).strip() not in ("variant", "controller.kind"))
    # the trajectory last (its stroke check needs the final params), the file before its hash
    items.sort(key=lambda kv: (TRAJECTORY_KEYS.index(str(kv[0]).strip()) + 1
                               if str(kv[0]).strip() in TRAJECTORY_KEYS else 0))
    for key, raw in items:
        if str(key).strip() == "variant":
            value = _parse_literal(raw) if isinstance(raw, str) else raw
            new = apply_variant(cfg, value)
            if new != cfg:
                done.append(f"variant={value}")
            cfg = new
            continue
        value = _parse_literal(raw) if isinstance(raw, str) else raw
        new = _apply_one(cfg, str(key), value)
        if new != cfg:  # record only what changed (a full config file repeats every default)
            done.append(f"{key}={raw if isinstance(raw, str) else json.dumps(raw)}")
        cfg = new
    return dataclasses.replace(cfg, overrides=tuple(done))


# --------------------------------------------------------------------------
# variants (the data: pneumpc.experiments.variants)
# --------------------------------------------------------------------------


def get_key(cfg: Any, key: str) -> Any:
    """The value of the dotted configuration ``key`` in ``cfg`` (an ExperimentConfig)."""
    parts = key.split(".")
    if parts[0] in ("params", "model"):
        node: Any = cfg.params
        if parts[0] == "model":
            node = cfg.model_params
        for p in parts[1:]:
            node = getattr(node, p)
        return node
    node = cfg
    for p in parts:
        node = getattr(node, p)
    return node


def variant_values(name: str) -> dict[str, Any]:
    """The keys a variant sets and their values (SPEC 10.2, 16): every key of
    :data:`~pneumpc.experiments.variants.VARIANT_KEYS`, at the reading's value or, where the
    reading lists none, at the literal (pneumpc 0.1.0 default) value."""
    if name not in VARIANTS:
        raise PneumpcConfigError(
            f"variant = {name!r} is unknown; choose one of {', '.join(map(repr, VARIANTS))} "
            "(SPEC 10.2, 16: 'rig' is the twin calibrated on the published short tests, "
            "'rig-0.2' the 0.2 reading, 'literal' the printed reading)")
    base = ExperimentConfig("literal", "DPC", "", 2, DVMPCConfig())
    literal = {k: get_key(base, k) for k in VARIANT_KEYS}
    return {**literal, **READINGS.get(name, {})}


def apply_variant(cfg: Any, name: Any) -> Any:
    """``cfg`` with every key of variant ``name`` set, and ``cfg.variant = name``."""
    if not isinstance(name, str):
        raise PneumpcConfigError(f"variant = {name!r} must be a string: 'rig', 'rig-0.2' or "
                                 "'literal'")
    for key, value in variant_values(name).items():
        if key.startswith("controller.") and not hasattr(cfg.controller, key.split(".", 1)[1]):
            continue  # a prediction-model key; the baselines (SPEC 14) predict nothing
        cfg = _apply_one(cfg, key, value)
    return dataclasses.replace(cfg, variant=name)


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


def read_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The TOML file at ``path`` as a dict; a missing or malformed file raises
    :class:`~pneumpc.errors.PneumpcConfigError` naming ``what`` and the path."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise PneumpcConfigError(f"{what} {str(p)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PneumpcConfigError(f"{what} {str(p)!r} is not valid TOML: {exc}") from None


def load_config_file(cfg: ExperimentConfig, path: str | Path) -> ExperimentConfig:
    """Apply a TOML configuration file (the format :func:`config_to_toml` writes) to ``cfg``.

    The informational keys ``experiment``, ``circuit``, ``description``,
    ``long`` and ``overrides`` are checked or ignored; every other key is an
    override.
    """
    p = Path(path)
    data = read_toml(p)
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
    tf = flat.get("trajectory.file")
    if isinstance(tf, str) and tf and not Path(tf).expanduser().is_absolute():
        flat["trajectory.file"] = str(resolve_trajectory_path(tf, p.parent))  # SPEC 17.1: the file's folder
    return apply_overrides(cfg, flat)


def apply_params_files(cfg: ExperimentConfig,
                       paths: str | Path | Sequence[str | Path] | None) -> ExperimentConfig:
    """``cfg`` with the parameter files ``paths`` (TOML, ``--params``) merged left to right.

    Each file changes the keys it holds (a later file's keys win; the keys no file
    holds keep ``cfg``'s value) and is recorded in ``cfg.overrides`` as
    ``--params=PATH``, so ``config.toml`` and the report list every file
    (SPEC 17.3).
    """
    from pneumpc.params import load_params

    if paths is None:
        return cfg
    if isinstance(paths, (str, Path)):
        paths = [paths]
    for p in paths:
        cfg = dataclasses.replace(cfg, params=load_params(p, base=cfg.params),
                                  overrides=(*cfg.overrides, f"--params={p}"))
    return cfg


def config_to_dict(cfg: ExperimentConfig) -> dict[str, Any]:
    """Nested plain form of ``cfg`` (what the TOML file and metrics.json hold)."""
    return {
        "experiment": cfg.name,
        "circuit": cfg.circuit,
        "description": cfg.description,
        "long": cfg.long,
        "overrides": list(cfg.overrides),
        "n_patterns": cfg.n_patterns,
        "idle_s": cfg.idle_s,
        "seed": cfg.seed,
        "init_in_totals": cfg.init_in_totals,
        "variant": cfg.variant,
        "controller": {"kind": controller_kind(cfg.controller), **params_to_dict(cfg.controller)},
        "plant": params_to_dict(cfg.plant),
        "metrics": params_to_dict(cfg.metrics),
        "rig": params_to_dict(cfg.rig),
        "params": params_to_dict(cfg.params),
        "model": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.model},
        # only with a user trajectory: the standard runs' records stay as they were
        **({"trajectory": {"file": cfg.trajectory.file, "sha256": cfg.trajectory.sha256}}
           if cfg.trajectory.file is not None else {}),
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
        + (f"# controller Np = Nm * Ndelta = {cfg.controller.Np}\n"
           if isinstance(cfg.controller, DVMPCConfig) else "")
    )
    return head + tomli_w.dumps(d)
