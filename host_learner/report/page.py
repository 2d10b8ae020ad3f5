"""What a renderer returns, and the self-contained HTML page made of it (figures inlined as
base64 PNG, no external files or scripts)."""

from __future__ import annotations

import base64
import html
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.files import write_atomic

PAGE_NAME = "report.html"


@dataclass(frozen=True)
class Headline:
    """One row of a page's headline table: a label and its value in words, with units."""

    label: str
    value: str


@dataclass
class Rendered:
    """A report: its title, headline table, figure files, notes and the numbers for --json."""

    title: str
    kind: str
    partial: bool
    headline: list[Headline]
    figures: list[Path]
    videos: list[Path] = field(default_factory=list)  #: files beside the page, shown by name
    notes: list[str] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    def to_json(self, page: Path) -> dict[str, Any]:
        """The --json document of `g2p report`."""
        return {"kind": self.kind, "title": self.title, "partial": self.partial,
                "html": str(page), "figures": [str(p) for p in self.figures],
                "videos": [str(p) for p in self.videos], "notes": self.notes,
                "numbers": self.numbers}


def write_page(rendered: Rendered, path: Path) -> Path:
    """Write the HTML page of `rendered` to `path` (atomically)."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(rendered.title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 10px;"
        "text-align:left}img,video{max-width:100%;display:block;margin:1em 0}"
        ".partial{background:#fff3cd;padding:0.6em;border:1px solid #e0c060}</style>",
        "</head><body>",
        f"<h1>{html.escape(rendered.title)}</h1>",
        f"<p>Generated {html.escape(time.strftime('%Y-%m-%d %H:%M:%S %Z'))} by <code>g2p report</code>.</p>",
    ]
    if rendered.partial:
        parts.append('<p class="partial"><strong>Partial report.</strong></p>')
    parts += [f"<p>{html.escape(note)}</p>" for note in rendered.notes]
    parts.append("<table>")
    parts += [f"<tr><th>{html.escape(h.label)}</th><td>{html.escape(h.value)}</td></tr>"
              for h in rendered.headline]
    parts.append("</table>")
    for figure in rendered.figures:
        data = base64.b64encode(figure.read_bytes()).decode("ascii")
        parts.append(f'<figure><img alt="{html.escape(figure.stem)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{html.escape(figure.name)}</figcaption></figure>")
    for video in rendered.videos:  # beside the page: a video inlined would make it heavy
        name = html.escape(video.name)
        player = (f'<img alt="{html.escape(video.stem)}" src="{name}">' if video.suffix == ".gif" else
                  f'<video src="{name}" controls loop autoplay muted playsinline></video>')
        parts.append(f"<figure>{player}<figcaption>{name}</figcaption></figure>")
    if rendered.settings:
        parts.append("<h2>Settings</h2><pre>"
                     f"{html.escape(json.dumps(rendered.settings, indent=1, sort_keys=True))}</pre>")
    parts.append("</body></html>")
    write_atomic(path, "\n".join(parts) + "\n")
    return path
