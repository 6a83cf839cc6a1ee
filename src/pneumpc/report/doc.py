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
import re
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

__all__ = ["Table", "Doc", "fmt", "to_markdown", "to_html", "inline_html", "slug"]

#: heading levels listed in the table of contents
TOC_LEVELS: tuple[int, ...] = (2, 3)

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

    def toc(self) -> None:
        """Place the table of contents here: a link to every heading of level 2 and 3 after it."""
        self.blocks.append(("toc", None))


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


def _heading_slugs(doc: Doc) -> dict[int, str]:
    """Anchor of every heading block (block index -> slug), unique in the document (GitHub's rule:
    a repeated slug gets ``-1``, ``-2``, ...), so report.md's links work where GitHub renders it and
    report.html uses the same anchors."""
    seen: dict[str, int] = {}
    out: dict[int, str] = {}
    for i, (kind, x) in enumerate(doc.blocks):
        if kind != "h":
            continue
        base = slug(x[1])
        n = seen.get(base, 0)
        seen[base] = n + 1
        out[i] = base if n == 0 else f"{base}-{n}"
    return out


def _toc_entries(doc: Doc, slugs: dict[int, str], after: int) -> list[tuple[int, str, str]]:
    """``(level, text, slug)`` of the headings of :data:`TOC_LEVELS` after block ``after``."""
    return [(doc.blocks[i][1][0], doc.blocks[i][1][1], a) for i, a in slugs.items()
            if i > after and doc.blocks[i][1][0] in TOC_LEVELS]


def to_markdown(doc: Doc) -> str:
    """The document as Markdown (GitHub-flavoured tables; the contents link to GitHub's heading anchors)."""
    slugs = _heading_slugs(doc)
    out: list[str] = []
    for i, (kind, x) in enumerate(doc.blocks):
        if kind == "h":
            out.append("#" * x[0] + " " + x[1])
        elif kind == "toc":
            entries = _toc_entries(doc, slugs, i)
            if entries:
                top = min(lv for lv, _, _ in entries)
                out.append("**Contents**\n\n" + "\n".join(
                    "  " * (lv - top) + f"- [{_md_label(text)}](#{a})" for lv, text, a in entries))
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


def _md_label(text: str) -> str:
    """Heading text as a Markdown link label (brackets escaped)."""
    return text.replace("[", "\\[").replace("]", "\\]")


def slug(text: str) -> str:
    """GitHub's anchor of a heading: the rendered text (markup removed) in lower case, every
    character other than a letter, digit, mark, ``_``, ``-`` or space dropped, spaces as ``-``.

    >>> slug("Long-duration comparison (SPEC 6.3)")
    'long-duration-comparison-spec-63'
    """
    plain = _LINK.sub(lambda m: m.group(1), text).replace("`", "").replace("**", "")
    keep = "".join(c for c in plain.lower()
                   if c.isalnum() or c in "-_ " or unicodedata.category(c).startswith("M"))
    return keep.replace(" ", "-")


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
table{border-collapse:collapse;margin:.5em 0 1.2em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}figcaption{font-style:italic;color:#555}
code{background:#f4f4f4;padding:0 .2em}.note{color:#555;font-size:.9em}
.toc{border:1px solid #ddd;background:#fafafa;padding:.4em 1em;margin:1em 0}.toc ul{margin:.2em 0}
.over{color:#b00}
"""


def to_html(doc: Doc, title: str) -> str:
    """The document as one self-contained HTML page (figures embedded as base64 PNG).

    Inline Markdown in paragraphs, list items, headings, table titles, notes and table cells
    (`code`, **bold**, [links](url)) is rendered by :func:`inline_html`; everything else is
    escaped. Headings carry the anchors of :func:`slug`, which the contents link to.
    """
    slugs = _heading_slugs(doc)
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           f"<style>{_CSS}</style></head><body>"]
    for i, (kind, x) in enumerate(doc.blocks):
        if kind == "h":
            out.append(f"<h{x[0]} id='{slugs[i]}'>{inline_html(x[1])}</h{x[0]}>")
        elif kind == "toc":
            entries = _toc_entries(doc, slugs, i)
            if entries:
                out.append("<nav class='toc'><b>Contents</b>" + _toc_html(entries) + "</nav>")
        elif kind == "p":
            out.append(f"<p>{inline_html(x)}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{inline_html(i)}</li>" for i in x) + "</ul>")
        elif kind == "table":
            t: Table = x
            rows = ["<tr>" + "".join(f"<th>{inline_html(str(c))}</th>" for c in t.frame.columns) + "</tr>"]
            for row in t.frame.itertuples(index=False):
                rows.append("<tr>" + "".join(f"<td>{inline_html(fmt(v))}</td>" for v in row) + "</tr>")
            note = f"<p class='note'>{inline_html(t.note)}</p>" if t.note else ""
            out.append(f"<p><b>{inline_html(t.title)}</b> <span class='note'>(tables/{html.escape(t.name)}.csv)"
                       f"</span></p><table>{''.join(rows)}</table>{note}")
        elif kind == "img":
            path, _, cap = x
            try:
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                src = f"data:image/png;base64,{data}"
                out.append(f"<figure><img src='{src}' alt='{html.escape(cap)}'>"
                           f"<figcaption>{inline_html(cap)}</figcaption></figure>")
            except OSError:
                out.append(f"<p class='note'>(figure missing: {html.escape(str(path))})</p>")
    out.append("</body></html>")
    return "\n".join(out)


def _toc_html(entries: list[tuple[int, str, str]]) -> str:
    """Nested ``<ul>`` of the contents (a level-3 heading under the level-2 one before it)."""
    top = min(lv for lv, _, _ in entries)
    parts, depth = [], 0
    for lv, text, a in entries:
        d = lv - top + 1
        if d > depth:
            parts.append("<ul>" * (d - depth))
        else:
            parts.append("</li>" + "</ul></li>" * (depth - d))
        depth = d
        parts.append(f"<li><a href='#{a}'>{inline_html(text)}</a>")
    parts.append("</li>" + "</ul></li>" * (depth - 1) + "</ul>")
    return "".join(parts)


#: `code` spans (rendered first: nothing inside them is markup)
_CODE = re.compile(r"`([^`]+)`")
#: [text](url)
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
#: **bold**: opens before and closes after a non-space, so a lone flag such as ``0.123**`` stays text
_BOLD = re.compile(r"\*\*(?=\S)(.+?)(?<=\S)\*\*")
#: link targets rendered as links: web and mail addresses, anchors and relative paths (no ``javascript:``)
_SAFE_URL = re.compile(r"^(?:https?://|mailto:|#|(?![a-zA-Z][a-zA-Z0-9+.-]*:))")


def inline_html(text: str) -> str:
    """The HTML of one line of inline Markdown: `code`, **bold** and [text](url), all else escaped.

    Code spans are taken out first (their content is shown as written, ``**`` included); the rest
    is HTML-escaped before bold and links are rendered, so no input can inject markup. A link whose
    target has a scheme other than http(s) or mailto is left as text.

    >>> inline_html("**not met** (`a < b`)")
    '<strong>not met</strong> (<code>a &lt; b</code>)'
    """
    codes: list[str] = []

    def _stash(m: re.Match) -> str:
        codes.append(m.group(1))
        return f"\x00{len(codes) - 1}\x00"

    s = html.escape(_CODE.sub(_stash, str(text).replace("\x00", "")), quote=True)

    def _link(m: re.Match) -> str:
        target = html.unescape(m.group(2))
        if not _SAFE_URL.match(target):
            return m.group(0)
        return f"<a href=\"{m.group(2)}\">{m.group(1)}</a>"

    s = _LINK.sub(_link, s)
    s = _BOLD.sub(r"<strong>\1</strong>", s)
    return re.sub("\x00(\\d+)\x00", lambda m: f"<code>{html.escape(codes[int(m.group(1))])}</code>", s)
