"""Report documents: blocks (:class:`Doc`, :class:`Table`) rendered to Markdown and
self-contained HTML, and the number format of every report cell (SPEC 6, 7).

The assembler (:mod:`pneumpc.report.build`) and its sections
(:mod:`~pneumpc.report.tables`, :mod:`~pneumpc.report.comparison`,
:mod:`~pneumpc.report.fidelity`) write into one :class:`Doc`; both documents
are rendered from its list of blocks, so they always say the same thing.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

__all__ = ["Table", "Doc", "fmt", "to_markdown", "to_html"]




@dataclass
class Table:
    name: str  # CSV file stem
    title: str
    frame: pd.DataFrame
    note: str = ""


@dataclass
class Doc:
    blocks: list[tuple[str, Any]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", (level, text)))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Iterable[str]) -> None:
        items = list(items)
        if items:
            self.blocks.append(("ul", items))

    def table(self, t: Table) -> None:
        self.blocks.append(("table", t))

    def img(self, path: Path, rel: str, caption: str) -> None:
        self.blocks.append(("img", (path, rel, caption)))


def fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if v != v:
            return "—"
        a = abs(v)
        if a != 0 and (a < 1e-3 or a >= 1e5):
            return f"{v:.3g}"
        return f"{v:.3f}" if a < 100 else f"{v:.1f}"
    return str(v)


def to_markdown(doc: Doc) -> str:
    out: list[str] = []
    for kind, x in doc.blocks:
        if kind == "h":
            out.append("#" * x[0] + " " + x[1])
        elif kind == "p":
            out.append(x)
        elif kind == "ul":
            out.append("\n".join(f"- {i}" for i in x))
        elif kind == "table":
            t: Table = x
            df = t.frame
            lines = [f"**{t.title}** (`tables/{t.name}.csv`)", ""]
            cols = [str(c) for c in df.columns]
            lines.append("| " + " | ".join(cols) + " |")
            lines.append("|" + "|".join("---" for _ in cols) + "|")
            for row in df.itertuples(index=False):
                lines.append("| " + " | ".join(fmt(v).replace("|", "\\|") for v in row) + " |")
            if t.note:
                lines += ["", t.note]
            out.append("\n".join(lines))
        elif kind == "img":
            _, rel, cap = x
            out.append(f"![{cap}]({rel})\n\n*{cap}*")
    return "\n\n".join(out) + "\n"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:.5em 0 1.2em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-style:italic;color:#555}
code{background:#f4f4f4;padding:0 .2em}.note{color:#555;font-size:.9em}
"""


def to_html(doc: Doc, title: str) -> str:
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           f"<style>{_CSS}</style></head><body>"]
    for kind, x in doc.blocks:
        if kind == "h":
            out.append(f"<h{x[0]}>{html.escape(x[1])}</h{x[0]}>")
        elif kind == "p":
            out.append(f"<p>{_inline(x)}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in x) + "</ul>")
        elif kind == "table":
            t: Table = x
            rows = ["<tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in t.frame.columns) + "</tr>"]
            for row in t.frame.itertuples(index=False):
                rows.append("<tr>" + "".join(f"<td>{html.escape(fmt(v))}</td>" for v in row) + "</tr>")
            note = f"<p class='note'>{_inline(t.note)}</p>" if t.note else ""
            out.append(f"<p><b>{html.escape(t.title)}</b> <span class='note'>(tables/{t.name}.csv)</span></p>"
                       f"<table>{''.join(rows)}</table>{note}")
        elif kind == "img":
            path, _, cap = x
            try:
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                src = f"data:image/png;base64,{data}"
                out.append(f"<figure><img src='{src}' alt='{html.escape(cap)}'>"
                           f"<figcaption>{html.escape(cap)}</figcaption></figure>")
            except OSError:
                out.append(f"<p class='note'>(figure missing: {html.escape(str(path))})</p>")
    out.append("</body></html>")
    return "\n".join(out)


def _inline(text: str) -> str:
    """Escape, then render `code` and **bold** spans."""
    import re

    s = html.escape(text)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
    return s
