"""`--out` and `--force`, one meaning everywhere: `--out` is the file or folder a command
writes, and one that exists is replaced only with `--force` (checked before any work)."""

from __future__ import annotations

from pathlib import Path

from host_learner.errors import DataError


def refuse_existing(path: Path | None, force: bool) -> None:
    """A DataError naming `path` when it is a folder, or a file there without `force`."""
    if path is None:
        return
    if path.is_dir():
        raise DataError(f"--out: {path} is a folder; give the file to write")
    if path.exists() and not force:
        raise DataError(f"--out: {path} exists (give --force to replace it)")
