"""docs/reference.md is the repository's own statement of the system (issue 22).

* Every "SPEC n.m" / "SPEC n" cited in src/, tests/, docs/, README.md, studies/,
  benchmarks/ and the Makefile resolves to a numbered heading of docs/reference.md
  ("SPEC n.m in the code means section n.m of this page").
* Nothing in those places points outside the repository (``../shared``, ``SPEC.md``).
* The published short-test tables restated in docs/reference.md section 11.1 are
  exactly the packaged ``pneumpc/data/short_tests.csv`` (SPEC 11.1).

Run ``python tests/test_docs_reference.py`` to print the section 11.1 tables as they
should read after the CSV changes.
"""

from __future__ import annotations

import csv
import re
import sys
from importlib import resources
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "docs" / "reference.md"

#: the places whose citations must resolve (issue 22)
CITING = ("src", "tests", "docs", "studies", "benchmarks", "README.md", "Makefile", "pyproject.toml")
SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".sh", ".yml", ".yaml", ""}
SKIP_DIRS = {".venv", "__pycache__", ".git", ".pytest_cache", ".hypothesis", "build", "dist"}

# ---------------------------------------------------------------- citation parsing

_NUM = r"\d+(?:\.\d+)*"
# "SPEC" (or "SPEC.md"), an optional line break with a comment leader, an optional
# "section(s)" / "§", then the first number
_CITE_START = re.compile(
    r"\bSPEC(?:\.md)?(?![-\w'])"  # not "SPEC-conformant", "SPEC's", "SPECS"
    r"(?:[ \t]*\n[ \t]*(?:#+|//|\*|>)?)?[ \t]*"
    r"(?:(?:sections?|§)[ \t]*)?"
    rf"(?={_NUM})"
)
# one item of a list: a number, or a range "a-b" / "a–b" / "a to b"
_ITEM = re.compile(rf"({_NUM})(?:[ \t]*(?:-|–|—|to)[ \t]*({_NUM}))?")
# between two items of one list: ", " / " and " / " & " / "/" (a line break may follow)
_SEP = re.compile(r"[ \t]*(?:,|\band\b|&|/)[ \t]*(?:\n[ \t]*(?:#+|//|\*|>)?[ \t]*)?")


#: what may stand between a listed section and the separator of the next one
_TRAIL = re.compile(r"(?:[ \t]+steps?[ \t]+\d+|[ \t]*\[[a-z]+\])+")
#: words that may follow a listed section number
_LIST_WORDS = frozenset({"and", "or", "to", "step", "steps", "item", "items"})


def _expand(first: str, last: str | None) -> list[str]:
    """One cited item: "2.6", or every section of a range "5.1-5.3" / "1-2" / "2.1-2.6"."""
    first = first.rstrip(".")
    if last is None:
        return [first]
    last = last.rstrip(".")
    a, b = first.split("."), last.split(".")
    if len(a) == len(b) and a[:-1] == b[:-1] and int(a[-1]) <= int(b[-1]):
        prefix = ".".join(a[:-1])
        return [f"{prefix}.{i}" if prefix else str(i) for i in range(int(a[-1]), int(b[-1]) + 1)]
    return [first, last]  # a range across levels: both ends must exist


def citations(text: str) -> list[tuple[int, str, str]]:
    """Every SPEC citation in ``text``: (line number, cited section, the citation as written).

    Parses single numbers ("SPEC 2.6"), lists ("SPEC 2.6, 5.3", "SPEC 4, 9; issue 10"
    stops at the ";"), ranges ("SPEC 5.1-5.3"), "SPEC section 2", "SPEC.md sections 1–2"
    and citations broken over a line ("SPEC\\n    13)"). A number after other words
    ("SPEC 5.2 step 4") is not a section: only the first number and those after a list
    separator are.
    """
    out = []
    for m in _CITE_START.finditer(text):
        pos = m.end()
        line = text.count("\n", 0, m.start()) + 1
        while True:
            item = _ITEM.match(text, pos)
            if item is None:
                break
            # "SPEC 2.6." ends a sentence: the trailing dot is not part of the number
            raw = text[m.start() : item.end()]
            for section in _expand(item.group(1), item.group(2)):
                out.append((line, section, " ".join(raw.split())))
            pos = item.end()
            trail = _TRAIL.match(text, pos)  # "5.2 step 4", "2.7 [resolved]" before the next item
            if trail and _SEP.match(text, trail.end()) and _ITEM.match(text, _SEP.match(text, trail.end()).end()):
                pos = trail.end()
            sep = _SEP.match(text, pos)
            if sep is None or not _ITEM.match(text, sep.end()):
                break
            # "SPEC 13, 2 workers" is no list: a listed section is followed by a
            # boundary, "[resolved]" or a few words ("5.2 step 4"), never a unit
            nxt = _ITEM.match(text, sep.end())
            word = re.match(r"[ \t]+([A-Za-z]+)", text[nxt.end() :])
            if word and word.group(1) not in _LIST_WORDS:
                break
            pos = sep.end()
    return out


def headings(text: str) -> dict[str, str]:
    """The numbered headings of a Markdown page: {"2.6": "2.6 Pump (...)"}."""
    found = {}
    for m in re.finditer(rf"^#{{1,6}}[ \t]+({_NUM})\.?[ \t]+(.+?)[ \t]*$", text, flags=re.M):
        found[m.group(1)] = f"{m.group(1)} {m.group(2)}"
    return found


def _files():
    for entry in CITING:
        path = ROOT / entry
        if path.is_file():
            yield path
        elif path.is_dir():
            for p in sorted(path.rglob("*")):
                if p.is_file() and p.suffix in SUFFIXES and not _skipped(p):
                    yield p


def _skipped(p: Path) -> bool:
    """Build products and environments, not the repository's own text."""
    parts = p.relative_to(ROOT).parts
    return bool(SKIP_DIRS & set(parts)) or any(part.endswith(".egg-info") for part in parts)


def _read(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return ""


# ---------------------------------------------------------------- the parser itself


@pytest.mark.parametrize(
    "text, sections",
    [
        ("pump model (SPEC 2.6).", ["2.6"]),
        ("see SPEC 2.6, 5.3 [revised] and", ["2.6", "5.3"]),
        ("(SPEC 4, 9; issue 10)", ["4", "9"]),
        ("(SPEC 2.6, 5.2 step 4, 5.3 [revised])", ["2.6", "5.2", "5.3"]),
        ("One DVMPC solve (SPEC 5.1-5.3), everything", ["5.1", "5.2", "5.3"]),
        ("literal SPEC numbers (SPEC 2.1-2.6),", ["2.1", "2.2", "2.3", "2.4", "2.5", "2.6"]),
        ("Every default of SPEC section 2 lives here", ["2"]),
        ("Every symbol of SPEC.md sections 1–2, the", ["1", "2"]),
        ("the budget (``controller.time_budget_ms``, SPEC\n    13): it stops", ["13"]),
        ("# the calibrated twin, SPEC\n# 16.1 levers", ["16.1"]),
        ("SPEC 16.1 and 16.3", ["16.1", "16.3"]),
        ("SPEC 13, 2 workers", ["13"]),
        ("SPEC 6, 7, 10.2, 10.3):", ["6", "7", "10.2", "10.3"]),
        ("SPEC-conformant, SPEC's own rule, the SPEC formula", []),
        ("SPEC 2.7 [resolved]", ["2.7"]),
    ],
)
def test_citation_parser(text, sections):
    assert [s for _, s, _ in citations(text)] == sections


# ---------------------------------------------------------------- the checks


def test_reference_has_the_spec_sections():
    found = headings(_read(REFERENCE))
    for section in ["1", "1.1"] + [f"2.{i}" for i in range(1, 8)] + ["3", "4"] + [f"5.{i}" for i in range(1, 5)]:
        assert section in found, section
    for top in range(1, 21):
        assert str(top) in found, f"docs/reference.md has no heading '## {top} ...'"
    for section in ["6.1", "6.2", "6.3", "6.4", "10.1", "10.2", "10.3", "11.1"] + [f"16.{i}" for i in range(1, 6)]:
        assert section in found, section
    assert "SPEC n.m in the code means section n.m of this page" in _read(REFERENCE)


def test_every_heading_has_its_anchor_and_a_contents_entry():
    # docs/reference.md#spec-2.6 is section 2.6: the anchor just above the heading,
    # and the contents list links to it
    text = _read(REFERENCE)
    for section, title in headings(text).items():
        assert re.search(rf'<a id="spec-{re.escape(section)}"></a>\s*\n#+ {re.escape(section)} ', text), section
        assert f"[{title}](#spec-{section})" in text, f"no contents entry for {title}"


def test_every_spec_citation_resolves_to_a_heading():
    found = headings(_read(REFERENCE))
    cited = 0
    unresolved = []
    for path in _files():
        for line, section, raw in citations(_read(path)):
            cited += 1
            if section not in found:
                unresolved.append(f"{path.relative_to(ROOT)}:{line}: {raw!r} -> no heading {section} in docs/reference.md")
    assert cited > 400, f"only {cited} citations found: is the parser broken?"
    assert not unresolved, "unresolved SPEC citations:\n" + "\n".join(unresolved)


# the places issue 22 names, and the spellings of the outside specification
_OUTSIDE = re.compile(r"\.\./shared|shared/SPEC\.md|/work/shared|SPEC\.md")


def test_nothing_points_outside_the_repository():
    hits = []
    for entry in ("src", "docs", "studies", "benchmarks", "README.md", "Makefile", "pyproject.toml"):
        path = ROOT / entry
        for p in [path] if path.is_file() else sorted(path.rglob("*")) if path.is_dir() else []:
            if not p.is_file() or _skipped(p):
                continue
            for i, text in enumerate(_read(p).splitlines(), 1):
                if _OUTSIDE.search(text):
                    hits.append(f"{p.relative_to(ROOT)}:{i}: {text.strip()}")
    assert not hits, "references to files outside the repository:\n" + "\n".join(hits)


# ---------------------------------------------------------------- the published tables


def _csv_rows() -> list[dict[str, str]]:
    with resources.files("pneumpc.data").joinpath("short_tests.csv").open("r", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _cell(row: dict[str, str], key: str) -> str:
    value = row[key]
    flag = row.get(key[: -len("_mm")] + "_flag", "") if key.endswith("_mm") else ""  # sse1_flag, os1_flag
    if value == "" and flag == "":
        return "–"
    return f"{value}{flag}" if value else flag


def render_short_test_tables() -> str:
    """The two Markdown tables of docs/reference.md section 11.1, written from the packaged CSV."""
    rows = _csv_rows()
    lines = [
        "| test | circuit | Np | Nm | Ndelta | weights | RMSE | MAE | MSSE | MOS | start [s] | settling [s] | pump [J] | valve [J] | system [J] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        names = r["weights"].split()
        weights = ", ".join(f"{n} {r[f'weight{i}']}" for i, n in enumerate(names, 1))
        cells = [r["test"], r["circuit"], r["Np"], r["Nm"], r["Ndelta"], weights]
        cells += [_cell(r, k) for k in ("rmse_mm", "mae_mm", "msse_mm", "mos_mm", "start_s", "settling_s")]
        cells += [_cell(r, k) for k in ("pump_J", "valve_J", "system_J")]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "| test | SSE1 | SSE2 | SSE3 | SSE4 | SSE5 | OS1 | OS2 | OS3 | OS4 | OS5 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [r["test"]] + [_cell(r, f"sse{j}_mm") for j in range(1, 6)] + [_cell(r, f"os{j}_mm") for j in range(1, 6)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def test_section_11_1_restates_the_packaged_table():
    text = _read(REFERENCE)
    assert render_short_test_tables() in text, (
        "docs/reference.md section 11.1 differs from src/pneumpc/data/short_tests.csv; "
        "print the tables with `python tests/test_docs_reference.py` and paste them"
    )


if __name__ == "__main__":
    sys.stdout.write(render_short_test_tables() + "\n")


def test_decision_ids_are_unique():
    """Every ``## D-...`` entry of docs/decisions.md has its own ID: code and docs cite them."""
    ids = re.findall(r"^## (D-[A-Z]+\d+)\b", (ROOT / "docs" / "decisions.md").read_text(encoding="utf-8"),
                     flags=re.M)
    assert len(ids) > 50  # the parser found the entries
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    assert not repeated, f"decision IDs used twice in docs/decisions.md: {repeated}; give the later one a new number"
