"""Self-contained HTML report: inline CSS, figures as base64 PNG, no scripts, no external resources.

A report is a list of :class:`Section` objects, each with paragraphs, tables and figures; the
demo (:mod:`hyperdrive.demo.run`) fills them. The page needs nothing but itself: open it from
a USB stick on a machine without network.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hyperdrive._util import atomic_path
from hyperdrive.errors import InputError

__all__ = ["Figure", "Section", "Table", "render_report", "write_report"]

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; line-height: 1.45; padding: 0 1em; }
h1 { border-bottom: 2px solid #446; padding-bottom: .2em; }
h2 { margin-top: 2em; color: #335; }
table { border-collapse: collapse; margin: 1em 0; font-size: .9em; }
th, td { border: 1px solid #bbb; padding: .25em .6em; text-align: right; }
th { background: #eef; }
td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .85em; color: #555; }
.note { color: #a40; }
.summary td { text-align: left; }
"""


@dataclass(frozen=True)
class Table:
    """A table: ``header`` (n_cols,) strings, ``rows`` of n_cols cells (str or number)."""

    header: Sequence[str]
    rows: Sequence[Sequence[object]]
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    """A PNG figure (bytes from :mod:`hyperdrive.report.figures`) with a caption."""

    png: bytes
    caption: str = ""


@dataclass(frozen=True)
class Section:
    """One report section: title, paragraphs (plain text), tables, figures and notes (warnings)."""

    title: str
    paragraphs: Sequence[str] = ()
    tables: Sequence[Table] = ()
    figures: Sequence[Figure] = ()
    notes: Sequence[str] = field(default_factory=tuple)


def _cell(v: object) -> str:
    if isinstance(v, float):
        if v != v:  # NaN
            return "–"
        text = f"{v:.3e}" if (v != 0 and (abs(v) < 1e-2 or abs(v) >= 1e4)) else f"{v:.4g}"
        return html.escape(text)
    return html.escape(str(v))


def _table(t: Table) -> str:
    for row in t.rows:
        if len(row) != len(t.header):
            raise InputError(f"table {t.caption!r}: a row has {len(row)} cells for {len(t.header)} columns")
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in t.rows)
    cap = f"<caption>{html.escape(t.caption)}</caption>" if t.caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _figure(f: Figure) -> str:
    if not f.png.startswith(_PNG_MAGIC):
        raise InputError(f"figure {f.caption!r} is not PNG data")
    data = base64.b64encode(f.png).decode("ascii")
    alt = html.escape(f.caption or "figure", quote=True)
    return (
        f'<figure><img alt="{alt}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(f.caption)}</figcaption></figure>"
    )


def render_report(title: str, sections: Sequence[Section], *, summary: Sequence[tuple[str, str]] = ()) -> str:
    """Render the whole report as one HTML string.

    Parameters
    ----------
    title : str
        Page title and heading.
    sections : sequence of Section
    summary : sequence of (label, value)
        Key numbers shown first.

    Returns
    -------
    str
        A complete HTML5 document with no external references and no scripts.
    """
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        # no network, no scripts: a strict policy makes any accidental external reference fail loudly
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; style-src 'unsafe-inline'\">",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if summary:
        rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in summary)
        parts.append(f'<table class="summary"><tbody>{rows}</tbody></table>')
    if sections:
        toc = "".join(f'<li><a href="#s{i}">{html.escape(s.title)}</a></li>' for i, s in enumerate(sections))
        parts.append(f"<nav><ol>{toc}</ol></nav>")
    for i, s in enumerate(sections):
        parts.append(f'<section id="s{i}"><h2>{html.escape(s.title)}</h2>')
        parts.extend(f"<p>{html.escape(p)}</p>" for p in s.paragraphs)
        parts.extend(f'<p class="note">{html.escape(n)}</p>' for n in s.notes)
        parts.extend(_table(t) for t in s.tables)
        parts.extend(_figure(f) for f in s.figures)
        parts.append("</section>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(
    path: str | Path, title: str, sections: Sequence[Section], *, summary: Sequence[tuple[str, str]] = ()
) -> Path:
    """Write :func:`render_report` to ``path`` atomically and return the path."""
    target = Path(path)
    text = render_report(title, sections, summary=summary)
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return target
