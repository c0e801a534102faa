"""Pages: Markdown text turned into one self-contained HTML template.

Every page xval writes (``report``, ``identification``, ``sweep``) is built as
Markdown, rendered to HTML by markdown-it-py (CommonMark with tables) inside
the template below, with one stylesheet, and written atomically as
``<stem>.md`` and ``<stem>.html``.  In the HTML, images named in the
Markdown are embedded as base64 ``data:`` URIs, tables scroll inside their
own box, right-aligned (numeric) cells never wrap (their headers may), and a table row holding a
failure mark ``✗`` is highlighted.

The helpers :func:`cell`, :func:`code`, :func:`num` and :func:`table` build
the Markdown.  Output depends only on the inputs: rendering twice gives
byte-identical files.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

from markdown_it import MarkdownIt

from xval.harness.atomic import write_bytes

#: Marks a failure in a table cell; its row is highlighted in the HTML.
BAD = "✗"
OK = "✓"

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;max-width:1100px;margin:1.5em auto;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{font-size:1.3em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}h3{font-size:1.1em}
.table-box{overflow-x:auto;max-width:100%;margin:.6em 0}
table{border-collapse:collapse;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#f2f2f2}
td[style*="right"]{white-space:nowrap;font-variant-numeric:tabular-nums}
th[style*="right"]{font-variant-numeric:tabular-nums}
td[style*="right"]{font-family:ui-monospace,Menlo,Consolas,monospace}
code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.92em}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto}
tr.bad td{background:#fde2e2}
blockquote{border-left:4px solid #c62828;margin:.6em 0;padding:.2em .8em;background:#fdf0f0}
em{color:#555}
img{max-width:100%;height:auto;display:block;margin:.5em 0}
""".strip()

_TEMPLATE = '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{title}</title>\n<style>\n{style}\n</style>\n</head>\n<body>\n{body}</body>\n</html>\n'


# --------------------------------------------------------------------------- Markdown building


def cell(text: Any) -> str:
    """``text`` made safe for one Markdown table cell (pipes escaped, one line)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def plain(text: Any) -> str:
    """``text`` shown as written: Markdown's emphasis, link and code characters escaped (formulas like ``a2**2`` stay intact)."""
    out = str(text).replace("\\", "\\\\")
    for ch in "`*_[]<>#":
        out = out.replace(ch, "\\" + ch)
    return cell(out)


def code(text: Any) -> str:
    """A code span (empty text gives an empty cell)."""
    s = cell(text)
    if not s:
        return ""
    fence = "``" if "`" in s else "`"
    return f"{fence}{s}{fence}" if fence == "`" else f"{fence} {s} {fence}"


def num(v: Any, digits: int = 3) -> str:
    """A compact number: ``—`` for None/NaN, scientific for very small or large."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return OK if v else BAD
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        if v == 0.0:
            return "0"
        if abs(v) < 1e-3 or abs(v) >= 1e5:
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits + 1}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(num(x, digits) for x in v) + "]"
    return str(v)


def table(header: list[str], rows: list[list[str]], num_cols: set[int] | frozenset[int] = frozenset()) -> str:
    """A Markdown pipe table; columns in ``num_cols`` are right-aligned (and do not wrap in HTML)."""
    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join(" ---: " if i in num_cols else " --- " for i in range(len(header))) + "|"]
    out += ["| " + " | ".join(c if c else " " for c in row) + " |" for row in rows]
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- rendering


def _renderer(images: dict[str, bytes]) -> MarkdownIt:
    md = MarkdownIt("commonmark", {"html": False}).enable("table")

    def table_open(renderer, tokens, idx, options, env):  # noqa: ANN001
        return '<div class="table-box">\n' + renderer.renderToken(tokens, idx, options, env)

    def table_close(renderer, tokens, idx, options, env):  # noqa: ANN001
        return renderer.renderToken(tokens, idx, options, env) + "</div>\n"

    def image(renderer, tokens, idx, options, env):  # noqa: ANN001
        tok = tokens[idx]
        src = str(tok.attrGet("src") or "")
        if src in images:
            tok.attrSet("src", "data:image/png;base64," + base64.b64encode(images[src]).decode("ascii"))
        return _img(tok)

    def mark_bad_rows(state) -> None:  # noqa: ANN001
        toks = state.tokens
        for i, tok in enumerate(toks):
            if tok.type != "tr_open":
                continue
            j = i + 1
            while toks[j].type != "tr_close":
                if toks[j].type == "inline" and BAD in toks[j].content:
                    tok.attrSet("class", "bad")
                    break
                j += 1

    md.add_render_rule("table_open", table_open)
    md.add_render_rule("table_close", table_close)
    md.add_render_rule("image", image)
    md.core.ruler.push("xval_bad_rows", mark_bad_rows)
    return md


def _img(tok) -> str:  # noqa: ANN001
    alt = "".join(c.content for c in (tok.children or []))
    return f'<img src="{html.escape(str(tok.attrGet("src")))}" alt="{html.escape(alt)}">'


def to_html(title: str, markdown: str, images: dict[str, bytes] | None = None) -> str:
    """The complete HTML page of ``markdown``; ``images`` maps each image path used in it to its PNG bytes."""
    body = _renderer(images or {}).render(markdown)
    return _TEMPLATE.format(title=html.escape(title), style=STYLE, body=body)


def write_page(folder: Path, stem: str, title: str, markdown: str, images: dict[str, bytes] | None = None) -> list[Path]:
    """Write ``<stem>.md`` and the self-contained ``<stem>.html`` into ``folder`` atomically; returns both paths."""
    md_path = write_bytes(Path(folder) / f"{stem}.md", markdown.encode("utf-8"))
    html_path = write_bytes(Path(folder) / f"{stem}.html", to_html(title, markdown, images).encode("utf-8"))
    return [md_path, html_path]
