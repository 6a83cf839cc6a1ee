"""Every configuration key, documented from the dataclasses themselves (SPEC 17.3).

:func:`key_table` walks :class:`~pneumpc.experiments.config.ExperimentConfig`:
its scalar fields are the top-level keys, each field holding a settings
dataclass is a section (``plant.*``, ``metrics.*``, and any section added
later, e.g. ``trajectory.*`` or ``rig.*``), ``controller.*`` are the fields of
the chosen controller kind, ``params.*`` and ``model.*`` the leaves of
:class:`~pneumpc.params.SystemParams`. For every key it reads:

* **type** -- the field's annotation;
* **unit** -- the field's ``unit`` metadata (``params.*``, ``plant.*``), else
  the first ``[...]`` of its entry in the class docstring's numpydoc
  ``Attributes`` section; text and true/false keys are ``-``;
* **default** -- the field's default (the literal reading's value, pneumpc
  0.1.0); **rig** -- the value the default reading ``rig`` sets, where it sets one;
* **range** -- the allowed values written in the entry (``>= 0``, ``1..50``,
  ``in [0, 1]``, ``plausible 0.5-3``, ``{"a", "b"}``);
* **meaning** -- the entry's text (or the ``doc`` metadata).

So a key added with a documented field appears in ``pneumpc keys`` and
``docs/keys.md`` by itself; a test checks that the list equals what ``--set``
accepts (:func:`~pneumpc.experiments.config.allowed_keys`) and that every key
has a unit and a meaning. Not imported by :mod:`pneumpc.experiments.config`
(no import circle): ``--print-config`` comments its TOML with
:func:`commented_toml`.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from dataclasses import dataclass, fields
from typing import Any, Sequence

from pneumpc.experiments.config import (
    CONTROLLER_KINDS, ExperimentConfig, config_to_toml, controller_kind,
)
from pneumpc.experiments.variants import DEFAULT_VARIANT, READINGS

__all__ = ["KeyInfo", "key_table", "keys_markdown", "commented_toml", "attribute_docs", "NOT_KEYS"]

#: fields of ExperimentConfig that are not ``--set`` keys: what the registry entry is (name,
#: circuit, description, long), the record of changes, and ``model`` (its keys mirror ``params``)
NOT_KEYS = ("name", "circuit", "description", "long", "overrides", "model")

_SECTION_HEADER = re.compile(r"^([A-Z][A-Za-z ]+)\n-{3,}$", re.M)


@dataclass(frozen=True)
class KeyInfo:
    """One configuration key: what ``pneumpc keys`` prints."""

    key: str
    type: str
    unit: str
    default: Any
    range: str
    meaning: str
    rig: Any = None


def attribute_docs(cls: type) -> dict[str, tuple[str, str]]:
    """``{name: (type text, description)}`` of the numpydoc ``Attributes`` section of ``cls``."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    m = re.search(r"^Attributes\n-{3,}\n", doc, re.M)
    if not m:
        return {}
    body = doc[m.end():]
    nxt = _SECTION_HEADER.search(body)
    if nxt:
        body = body[:nxt.start()]
    out: dict[str, tuple[str, str]] = {}
    name, typ, lines = None, "", []
    for line in body.splitlines():
        head = re.match(r"^(\w+) : (.*)$", line)
        if head and not line.startswith(" "):
            if name:
                out[name] = (typ, " ".join(lines).strip())
            name, typ, lines = head.group(1), head.group(2).strip(), []
        elif name and line.strip():
            lines.append(line.strip())
        elif name and not line.strip() and lines:
            out[name] = (typ, " ".join(lines).strip())
            name, lines = None, []
    if name:
        out[name] = (typ, " ".join(lines).strip())
    return out


#: bracketed text that is not a unit: "[resolved]", "[revised]", an interval "[0, 1]", an index "[k]"
_NOT_UNIT = re.compile(r"^(resolved|revised|SPEC|-?[\d.]+\s*,\s*-?[\d.]+$|[ijk](?:[-+]\d)?$)")
_NUM = r"-?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"


def _unit_match(text: str) -> re.Match | None:
    for m in re.finditer(r"\[([^\[\]]+)\]", text):
        if m.start() > 0 and text[m.start() - 1] == "`":  # ``[lo, hi]``: code, not a unit
            continue
        if not _NOT_UNIT.match(m.group(1).strip()):
            return m
    return None


def _unit_of(text: str) -> str:
    m = _unit_match(text)
    return m.group(1).strip() if m else ""


def _range_text(text: str) -> str:
    """Where an entry states its range: the clause right after its unit (``[m/s], >= 0.``),
    or the whole text when it has no unit in brackets."""
    m = _unit_match(text)
    if m is None:
        return text
    rest = text[m.end():]
    end = re.search(r"\.\s|;|\(|:\s|\.$", rest)
    return rest[:end.start()] if end else rest


def _range_of(typ: str, text: str, value: Any) -> str:
    if isinstance(value, bool) or typ.strip() == "bool":
        return "true, false"
    choice = re.search(r"\{[^{}]+\}", typ)
    if choice:
        return choice.group(0)
    found: list[str] = []
    pats = (rf"(?<![-\w])(?:>=|<=|>|<)\s*(?:{_NUM}|``\w+``)", rf"\bin \[{_NUM}, {_NUM}\]", rf"\b{_NUM}\.\.{_NUM}\b",
            rf"plausible {_NUM}\s*-\s*{_NUM}")
    for pat in pats:
        found += [f.replace("``", "") for f in re.findall(pat, text)]
    return ", ".join(dict.fromkeys(found)) or "-"


def _clean(text: str) -> str:
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)  # Sphinx roles as plain code
    return re.sub(r"\s+", " ", text.replace("``", "`")).strip()


def _type_text(f: dataclasses.Field) -> str:
    t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    return t.replace("tuple[float, ...]", "list of float")


def _leaf(key: str, f: dataclasses.Field, value: Any, docs: dict[str, tuple[str, str]],
          prefix_meaning: str = "") -> KeyInfo:
    typ_doc, text = docs.get(f.name, ("", ""))
    meaning = _clean(f.metadata.get("doc") or text)
    typ = _type_text(f)
    if isinstance(value, (bool, str)) or typ in ("bool", "str"):
        unit = f.metadata.get("unit") or "-"  # text or true/false: no unit
    else:
        unit = f.metadata.get("unit") or _unit_of(text)
    rng = _range_of(typ_doc, _range_text(f.metadata.get("doc") or text), value)
    default = list(value) if isinstance(value, tuple) else value
    return KeyInfo(key, typ, unit, default, rng, prefix_meaning + meaning)


def _walk(obj: Any, prefix: str, prefix_meaning: str = "") -> list[KeyInfo]:
    """Leaves of the settings dataclass ``obj``, keys ``prefix + name`` (nested dataclasses dotted)."""
    docs = attribute_docs(type(obj))
    rows: list[KeyInfo] = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            rows += _walk(v, f"{prefix}{f.name}.", prefix_meaning)
        else:
            rows.append(_leaf(f"{prefix}{f.name}", f, v, docs, prefix_meaning))
    return rows


def _base(kind: str = "dvmpc") -> ExperimentConfig:
    """The configuration whose defaults the table shows: every field at its dataclass default."""
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"unknown controller kind {kind!r}; choose one of {', '.join(CONTROLLER_KINDS)}")
    return ExperimentConfig("x", "DPC", "", 2, CONTROLLER_KINDS[kind]())


def key_table(cfg: ExperimentConfig | None = None, *, kind: str | None = None) -> list[KeyInfo]:
    """Every key ``--set`` accepts for ``cfg`` (default: a DVMPC experiment; ``kind`` picks the
    controller kind), with type, unit, default, range and meaning (see the module docstring)."""
    if cfg is None:
        cfg = _base(kind or "dvmpc")
    elif kind is not None and kind != controller_kind(cfg.controller):
        cfg = dataclasses.replace(cfg, controller=CONTROLLER_KINDS[kind]())
    # defaults: the dataclass defaults (a registry entry's values are shown by --print-config)
    base = dataclasses.replace(_base(controller_kind(cfg.controller)), circuit=cfg.circuit)
    top_docs = attribute_docs(ExperimentConfig)
    top: list[KeyInfo] = []
    sections: list[KeyInfo] = []
    for f in fields(ExperimentConfig):
        if f.name in NOT_KEYS:
            continue
        v = getattr(base, f.name)
        if f.name == "controller":
            kd = controller_kind(v)
            sections.append(KeyInfo(
                "controller.kind", "str", "-", kd, "{" + ", ".join(f'"{k}"' for k in CONTROLLER_KINDS) + "}",
                "the controller (SPEC 5, 14, 19): " + ", ".join(
                    f"{k} = {c.__name__}" for k, c in CONTROLLER_KINDS.items())
                + "; set first, it starts from that kind's defaults"))
            sections += _walk(v, "controller.", f"({kd}) ")
        elif f.name == "params":
            sections += _walk(v, "params.")
        elif dataclasses.is_dataclass(v):
            sections += _walk(v, f"{f.name}.")
        else:
            top.append(_leaf(f.name, f, v, top_docs))
    rows = top + sections
    rows += [dataclasses.replace(r, key="model." + r.key[len("params."):],
                                 meaning="the controller's prediction model only (the rig keeps "
                                         "params.*): " + r.meaning)
             for r in rows if r.key.startswith("params.")]
    rig = {**READINGS.get(DEFAULT_VARIANT, {}), "variant": DEFAULT_VARIANT}  # what the registry uses
    return [dataclasses.replace(r, rig=rig[r.key]) if r.key in rig else r for r in rows]


def _fmt(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.10g}"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


def keys_markdown() -> str:
    """``docs/keys.md``: the common keys, then the ``controller.*`` keys of every controller kind."""
    common = [r for r in key_table() if not r.key.startswith("controller.") or r.key == "controller.kind"]
    out = [
        "# Configuration keys",
        "",
        "<!-- generated by `pneumpc keys --markdown > docs/keys.md`; do not edit by hand -->",
        "",
        "Every key `pneumpc run NAME --set KEY=VALUE` and `--config FILE` accept (SPEC 10.2, 17.3),",
        "derived from the configuration dataclasses' documentation (`pneumpc keys` prints the same",
        "list; `pneumpc keys --controller smc` shows another controller kind's keys). *default* is",
        "the field's default (the literal reading); *rig* is the value the default reading (`rig`,",
        "calibrated, SPEC 16) sets, where it sets one. Values are TOML literals. `model.*` keys",
        "take the same values as `params.*` but change only the controller's prediction model.",
        "",
    ]

    def table(rows: Sequence[KeyInfo]) -> list[str]:
        lines = ["| key | type | unit | default | rig | range | meaning |",
                 "|---|---|---|---|---|---|---|"]
        for r in rows:
            cells = [f"`{r.key}`", r.type, r.unit, _fmt(r.default),
                     "" if r.rig is None else _fmt(r.rig), r.range, r.meaning]
            lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
        return lines

    out += ["## Experiment, plant, metrics, parameters", ""] + table(common) + [""]
    for kind, cls in CONTROLLER_KINDS.items():
        rows = [r for r in key_table(kind=kind) if r.key.startswith("controller.") and r.key != "controller.kind"]
        out += [f"## `controller.*` with `controller.kind = \"{kind}\"` ({cls.__name__})", ""]
        out += table(rows) + [""]
    return "\n".join(out)


def commented_toml(cfg: ExperimentConfig) -> str:
    """:func:`~pneumpc.experiments.config.config_to_toml` of ``cfg`` with each key's unit (and
    range, where one is documented) as a trailing comment; reads back to the same configuration."""
    info = {r.key: r for r in key_table(cfg)}
    out: list[str] = []
    section = ""
    for line in config_to_toml(cfg).splitlines():
        s = line.strip()
        head = re.match(r"^\[(.+)\]$", s)
        if head:
            section = head.group(1).strip('"') + "."
            if section == "model.":
                section = "model."
            out.append(line)
            continue
        kv = re.match(r'^("?)([^"=]+)\1\s*=', s)
        if kv and not s.startswith("#"):
            key = (section + kv.group(2).strip()) if section else kv.group(2).strip()
            r = info.get(key)
            if r is not None:
                note = f"[{r.unit}]" + (f" {r.range}" if r.range not in ("-", "true, false") else "")
                line = f"{line}  # {note}"
        out.append(line)
    return "\n".join(out) + "\n"
