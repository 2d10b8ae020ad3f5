"""docs/results.md can be traced: every file it links under results/ and figures/ exists,
and every commit recorded in a results file is one this checkout descends from."""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
COMMIT = re.compile(r"^[0-9a-f]{40}$")


def linked_files() -> list[str]:
    text = (DOCS / "results.md").read_text()
    return sorted(set(re.findall(r"\]\(((?:results|figures)/[^)#\s]+)\)", text)))


def recorded_commits(value: Any) -> Iterator[str]:
    """Every 40-hex string stored under a key named `commit`, at any depth."""
    if isinstance(value, dict):
        for key, inner in value.items():
            if key == "commit" and isinstance(inner, str) and COMMIT.match(inner):
                yield inner
            else:
                yield from recorded_commits(inner)
    elif isinstance(value, list):
        for inner in value:
            yield from recorded_commits(inner)


def test_every_file_results_md_links_exists() -> None:
    links = linked_files()
    assert links, "results.md links no results or figures"
    missing = [link for link in links if not (DOCS / link).is_file()]
    assert not missing, f"results.md links files that do not exist: {missing}"


def test_every_commit_a_results_file_records_is_an_ancestor_of_head() -> None:
    def git(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["git", "-C", str(DOCS), *args], capture_output=True, text=True)

    if git("rev-parse", "--is-shallow-repository").stdout.strip() != "false":
        pytest.skip("not a full git checkout: the history to check against is not here")
    commits: dict[str, list[str]] = {}
    for path in sorted((DOCS / "results").rglob("*.json")):
        data = json.loads(path.read_text())
        for commit in recorded_commits(data):
            commits.setdefault(commit, []).append(str(path.relative_to(DOCS)))
        for commit in data.get("commits", []) if isinstance(data, dict) else []:
            commits.setdefault(commit, []).append(str(path.relative_to(DOCS)))
    assert commits, "no results file records the commit it ran at"
    strangers = {c: files[:2] for c, files in commits.items()
                 if git("merge-base", "--is-ancestor", c, "HEAD").returncode != 0}
    assert not strangers, f"commits not in this checkout's history: {strangers}"
