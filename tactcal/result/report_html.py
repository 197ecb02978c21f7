"""``report.html``: the report's Markdown as one self-contained page, its plots inlined.

The page is made from ``report.md`` itself (the subset :mod:`tactcal.result.report` writes:
headings, paragraphs, bullet lists, pipe tables, bold, code, links and images of the plots),
so the two never say different things; each plot is embedded as a ``data:`` URI, so the page
can be mailed or attached to a ticket alone. Every text is HTML-escaped.
"""

from __future__ import annotations

import base64
import html
import re

_STYLE = ("body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;"
          "padding:0 1rem;color:#222}table{border-collapse:collapse;margin:1rem 0}"
          "td,th{border:1px solid #bbb;padding:.25rem .5rem}td.r{text-align:right}"
          "img{max-width:100%}code{background:#f3f3f3;padding:0 .2rem}")
_IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)]+)\)")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)]+)\)")


def _inline(text: str, images: dict[str, bytes]) -> str:
    """One line's text: escaped, then code, bold, images (inlined) and links."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)

    def image(m: re.Match) -> str:
        alt, name = m.group(1), html.unescape(m.group(2))
        if name in images:
            src = "data:image/png;base64," + base64.b64encode(images[name]).decode()
        else:
            src = html.escape(name)
        return f'<img alt="{alt}" src="{src}">'

    out = _IMAGE.sub(image, out)
    # a link to a plot points at its inlined image on this page
    out = _LINK.sub(lambda m: f'<a href="#{_anchor(html.unescape(m.group(2)))}">{m.group(1)}</a>'
                    if html.unescape(m.group(2)) in images else
                    f'<a href="{m.group(2)}">{m.group(1)}</a>', out)
    return out


def _anchor(name: str) -> str:
    return "plot-" + re.sub(r"[^A-Za-z0-9]+", "-", name)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def to_html(markdown: str, images: dict[str, bytes], title: str) -> str:
    """The page for ``markdown`` (report.md's text) with ``images`` (name -> PNG bytes)."""
    body: list[str] = []
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
        elif line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")), 6)
            body.append(f"<h{level}>{_inline(line[level:].strip(), images)}</h{level}>")
            i += 1
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            head, rest = rows[0], rows[2:] if len(rows) > 1 else []
            right = [c.endswith(":") for c in rows[1]] if len(rows) > 1 else []
            html_rows = ["<tr>" + "".join(f"<th>{_inline(c, images)}</th>" for c in head)
                         + "</tr>"]
            for r in rest:
                html_rows.append("<tr>" + "".join(
                    f'<td{" class=r" if k < len(right) and right[k] else ""}>'
                    f"{_inline(c, images)}</td>" for k, c in enumerate(r)) + "</tr>")
            body.append("<table>" + "".join(html_rows) + "</table>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:], images)}</li>")
                i += 1
            body.append("<ul>" + "".join(items) + "</ul>")
        elif _IMAGE.fullmatch(line.strip()):
            name = html.unescape(_IMAGE.fullmatch(line.strip()).group(2))
            body.append(f'<p id="{_anchor(name)}">{_inline(line.strip(), images)}</p>')
            i += 1
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].startswith(("#", "|", "- ")):
                para.append(_inline(lines[i], images))
                i += 1
            body.append("<p>" + " ".join(para) + "</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
