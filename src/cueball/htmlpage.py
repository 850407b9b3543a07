"""Markdown reports as self-contained HTML pages, videos inline.

One renderer for both uses: ``cueball demo`` and ``cueball reproduce`` write ``index.html``
beside their ``summary.md`` / ``report.md`` (viewable without a server), and ``cueball serve``'s
results view shows the same pages. Links to ``.mp4`` / ``.webm`` files become ``<video>``
players; images (PNG, GIF) stay ``<img>``. Nothing is fetched from the internet: the style is
inline and the page has no script.
"""

from __future__ import annotations

import html
import re
from pathlib import Path

from cueball.fileio import atomic_write

__all__ = ["INDEX_NAME", "STYLE", "VIDEO_LINK", "markdown_html", "write_index"]

VIDEO_LINK = re.compile(r'<a href="([^"]+\.(?:mp4|webm))">([^<]*)</a>', re.IGNORECASE)
"""A rendered link to a video file (the markdown ``[text](file.mp4)``)."""
INDEX_NAME = "index.html"
STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       color: #222; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: left; }
th { background: #f3f3f3; }
code { background: #f3f3f3; padding: 0 0.2em; }
pre { background: #f3f3f3; padding: 0.6em; overflow-x: auto; }
img, video { max-width: 100%; vertical-align: top; }
video { display: block; margin: 0.4em 0; }
"""


def markdown_html(text: str, title: str, sanitise: bool = False) -> str:
    """A whole HTML page of the markdown ``text`` (tables and fenced code understood).
    ``sanitise``: the text is someone else's (a results folder ``cueball serve`` shows): raw
    HTML in it is cleaned by nh3 -- no script, no event handler, no ``javascript:`` link."""
    import markdown

    body = markdown.markdown(text, extensions=["tables", "fenced_code"], output_format="html")
    if sanitise:
        import nh3

        body = nh3.clean(body, link_rel=None)  # (links stay as the markdown wrote them)
    body = VIDEO_LINK.sub(lambda m: (f'<video controls preload="metadata" src="{m.group(1)}">'
                                     f'{m.group(2)}</video>'), body)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>"
            f"<body>\n{body}\n</body></html>\n")


def write_index(markdown_file: str | Path, title: str | None = None) -> Path:
    """Write ``index.html`` beside ``markdown_file`` (its links stay relative), atomically."""
    src = Path(markdown_file)
    page = markdown_html(src.read_text(), title or f"cueball: {src.parent.name}/{src.name}")
    return atomic_write(src.parent / INDEX_NAME, lambda tmp: tmp.write_text(page))
