"""The report as a document: a small Markdown / HTML writer (:class:`Doc`) and its images."""

import base64
import html
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass


@dataclass
class Image:
    rel: str          # path relative to out_dir
    png: bytes
    caption: str
    embed: bool = True



class Doc:
    """A list of blocks rendered both to Markdown and to HTML."""

    def __init__(self):
        self.blocks: list[tuple] = []

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def ul(self, items: list[str]):
        self.blocks.append(("ul", items))

    def table(self, header: list[str], rows: list[list[str]]):
        self.blocks.append(("table", header, rows))

    def images(self, images: list[Image]):
        if images:
            self.blocks.append(("img", images))

    @contextmanager
    def details(self, summary: str) -> Iterator[None]:
        """Blocks added inside are folded under ``summary`` (``<details>``, in the HTML and in the Markdown)."""
        self.blocks.append(("details", summary))
        yield
        self.blocks.append(("/details",))

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "ul":
                out.append("\n".join(f"- {it}" for it in b[1]))
            elif b[0] == "table":
                def line(cells):
                    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
                out.append("\n".join([line(b[1]), line(["---"] * len(b[1])), *map(line, b[2])]))
            elif b[0] == "img":
                out.append("\n\n".join(f"![{im.caption}]({im.rel})" for im in b[1]))
            elif b[0] == "details":
                out.append(f"<details><summary>{html.escape(b[1])}</summary>")
            elif b[0] == "/details":
                out.append("</details>")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        body = []
        for b in self.blocks:
            if b[0] == "h":
                body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif b[0] == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in b[1]) + "</ul>")
            elif b[0] == "table":
                head = "".join(f"<th>{_inline(c)}</th>" for c in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif b[0] == "img":
                for im in b[1]:
                    src = ("data:image/png;base64," + base64.b64encode(im.png).decode()) if im.embed else im.rel
                    body.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(im.caption)}">'
                                f"<figcaption>{_inline(im.caption)}</figcaption></figure>")
            elif b[0] == "details":
                body.append(f"<details><summary>{_inline(b[1])}</summary>")
            elif b[0] == "/details":
                body.append("</details>")
        return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
                f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")



_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:1em 0;font-size:90%}th,td{border:1px solid #bbb;padding:3px 8px;"
        "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
        "code{background:#f3f3f3;padding:0 3px}figure{display:inline-block;margin:0.5em}"
        "img{max-width:100%}figcaption{font-size:85%;color:#555}summary{cursor:pointer;font-weight:bold}")



def _inline(text: str) -> str:
    """The Markdown inline subset we write (``code``, **bold**, [text](link)) -> HTML."""
    s = html.escape(text, quote=False)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', s)
