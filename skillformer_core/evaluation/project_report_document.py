"""The project report's document model and its two renderings, Markdown and self-contained HTML.

A :class:`Report` is a title and :class:`Section`\\ s of :class:`Text`, :class:`Table` and :class:`Figure`
blocks. :meth:`Report.to_markdown` links each figure as ``<image_dir>/<name>``; :meth:`Report.to_html`
embeds it as a base64 PNG, with an inline stylesheet and no script, so the page needs no other file.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

__all__ = ["Text", "Table", "Figure", "Block", "Section", "Report"]


@dataclass(frozen=True)
class Text:
    """A paragraph; inline ``code`` and **bold** are rendered in both formats."""

    text: str


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class Figure:
    """A PNG image (its bytes) with a file name for the Markdown copy and a caption."""

    name: str
    png: bytes = field(repr=False)
    caption: str = ""


Block = Union[Text, Table, Figure]


@dataclass
class Section:
    title: str
    blocks: list[Block] = field(default_factory=list)
    level: int = 2


@dataclass
class Report:
    title: str
    sections: list[Section]

    @property
    def figures(self) -> list[Figure]:
        return [b for s in self.sections for b in s.blocks if isinstance(b, Figure)]

    def to_markdown(self, image_dir: str = "img") -> str:
        lines = [f"# {self.title}", ""]
        for section in self.sections:
            lines += ["#" * section.level + " " + section.title, ""]
            for block in section.blocks:
                lines += _markdown_block(block, image_dir) + [""]
        return "\n".join(lines).rstrip("\n") + "\n"

    def to_html(self) -> str:
        body = [f"<h1>{_inline_html(self.title)}</h1>"]
        toc = [f'<li><a href="#s{i}">{_inline_html(s.title)}</a></li>'
               for i, s in enumerate(self.sections) if s.level == 2]
        if toc:
            body.append('<nav><ul>' + "".join(toc) + "</ul></nav>")
        for i, section in enumerate(self.sections):
            tag = f"h{min(max(section.level, 2), 6)}"
            body.append(f'<{tag} id="s{i}">{_inline_html(section.title)}</{tag}>')
            body += [_html_block(block) for block in section.blocks]
        return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
                f"<title>{html.escape(self.title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
                + "\n".join(body) + "\n</body>\n</html>\n")


_CSS = (
    "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1200px;margin:2em auto;"
    "padding:0 1em;color:#222;line-height:1.45}"
    "table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.86em}"
    "th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}"
    "th{background:#f2f2f2}tr:nth-child(even) td{background:#fafafa}"
    "code{background:#f4f4f4;padding:0 3px;border-radius:3px}"
    "figure{margin:0.8em 0 1.6em}figure img{max-width:100%;border:1px solid #ddd}"
    "figcaption{font-size:0.85em;color:#555}.missing{color:#a33;font-style:italic}"
    "nav ul{columns:2;font-size:0.9em}"
)

_INLINE = re.compile(r"`([^`]+)`|\*\*([^*]+)\*\*")


def _inline_html(text: str) -> str:
    out, last = [], 0
    for match in _INLINE.finditer(text):
        out.append(html.escape(text[last:match.start()]))
        if match.group(1) is not None:
            out.append(f"<code>{html.escape(match.group(1))}</code>")
        else:
            out.append(f"<strong>{html.escape(match.group(2))}</strong>")
        last = match.end()
    out.append(html.escape(text[last:]))
    return "".join(out)


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _markdown_block(block: Block, image_dir: str) -> list[str]:
    if isinstance(block, Text):
        return [block.text]
    if isinstance(block, Table):
        lines = ["| " + " | ".join(map(_markdown_cell, block.header)) + " |", "|" + "---|" * len(block.header)]
        return lines + ["| " + " | ".join(map(_markdown_cell, row)) + " |" for row in block.rows]
    return [f"![{Path(block.name).stem}]({image_dir}/{block.name})"] + ([f"*{block.caption}*"] if block.caption else [])


def _html_block(block: Block) -> str:
    if isinstance(block, Text):
        css = ' class="missing"' if block.text.startswith(("not run", "no ")) else ""
        return f"<p{css}>{_inline_html(block.text)}</p>"
    if isinstance(block, Table):
        head = "".join(f"<th>{_inline_html(h)}</th>" for h in block.header)
        rows = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in row) + "</tr>" for row in block.rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    data = base64.b64encode(block.png).decode("ascii")
    caption = f"<figcaption>{_inline_html(block.caption)}</figcaption>" if block.caption else ""
    return (f'<figure><img alt="{html.escape(block.caption or block.name)}" '
            f'src="data:image/png;base64,{data}">{caption}</figure>')
