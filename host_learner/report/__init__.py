"""`g2p report`: figures, one self-contained HTML page and the numbers of a session or sweep.

Every experiment writes a folder with `summary.json` (its `kind`) and its PNG figures in
`figures/`. A small registry maps each kind to the function that renders its figures and
headline numbers; a kind without one still gets a page with the summary's numbers and
every PNG found in `figures/`. Treadmill sessions recorded before summary.json existed
count as kind "treadmill". Matplotlib (Agg) is imported only when a report is drawn.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from host_learner.errors import LearnerError
from host_learner.report.page import PAGE_NAME, Headline, Rendered, write_page
from host_learner.report.summary import FIGURES_DIR, read_summary
from host_learner.session import SESSION_NAME

Renderer = Callable[[Path, "dict[str, Any] | None"], Rendered]


def _treadmill(root: Path, summary: dict[str, Any] | None) -> Rendered:
    from host_learner.report.session_report import render_treadmill_session

    return render_treadmill_session(root, summary)


def _sweep(root: Path, summary: dict[str, Any] | None) -> Rendered:
    from host_learner.report.sweep_report import render_sweep

    return render_sweep(root, summary)


#: kind → renderer; other experiments register theirs here.
RENDERERS: dict[str, Renderer] = {"treadmill": _treadmill, "sweep": _sweep}


def report_kind(root: Path) -> tuple[str, dict[str, Any] | None]:
    """The kind of the folder `root` and its summary (None if it has none). Raises a
    LearnerError naming the folder if it is neither a session nor a sweep."""
    if not root.is_dir():
        raise LearnerError(f"{root} does not exist or is not a folder (give a session or sweep folder)")
    summary = read_summary(root)
    if (root / "sweep.json").is_file():
        return "sweep", summary
    if summary is not None:
        kind = summary.get("kind")
        if not isinstance(kind, str):
            raise LearnerError(f"{root / 'summary.json'} has no 'kind' (a string naming the experiment)")
        return kind, summary
    if (root / SESSION_NAME).is_file():
        return "treadmill", None  # recorded before summary.json existed
    raise LearnerError(f"{root} is neither a session (session.json) nor a sweep (sweep.json)")


def render_generic(root: Path, summary: dict[str, Any] | None) -> Rendered:
    """A page for a kind without a renderer: the summary's scalar numbers and every PNG."""
    summary = summary or {}
    headline = [Headline(str(k), str(v)) for k, v in sorted(summary.items())
                if isinstance(v, (int, float, str, bool)) or v is None]
    figures = sorted((root / FIGURES_DIR).glob("*.png"))
    partial = summary.get("status") not in (None, "finished")
    return Rendered(title=f"{summary.get('kind', 'experiment')} {root.name}",
                    kind=str(summary.get("kind")), partial=partial, headline=headline,
                    figures=figures, numbers=summary,
                    notes=[] if figures else [f"No figures in {root / FIGURES_DIR}."])


def write_report(root: Path) -> tuple[Rendered, Path]:
    """Render the folder `root` (figures into `root/figures/`) and write `root/report.html`."""
    kind, summary = report_kind(root)
    rendered = RENDERERS.get(kind, render_generic)(root, summary)
    return rendered, write_page(rendered, root / PAGE_NAME)
