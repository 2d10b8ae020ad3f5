"""The inverse map's file: its tensors and one JSON document, written with torch.save and
read back with torch.load(weights_only=True), so no pickled objects are ever executed."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import torch

from host_learner.errors import DataError
from protocol.versions import software_versions

FILE_FORMAT = "g2p-inverse-map"
#: 2: linear output units (version 1 had tanh outputs, and is refused).
FILE_VERSION = 2
#: Distributions whose versions a map records (in each TrainingRecord and at saving).
RECORDED_VERSIONS = ("g2p-rig", "numpy", "torch")


def write_map_file(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """Write `tensors` and the JSON-able `meta` (plus the format, its version and the
    software versions) to `path`."""
    document = {"format": FILE_FORMAT, "version": FILE_VERSION, **meta,
                "saved_with": software_versions(RECORDED_VERSIONS)}
    content = {"meta_json": json.dumps(document), "tensors": {k: v.clone() for k, v in tensors.items()}}
    torch.save(content, Path(path))


def read_map_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors, meta) of a file written by `write_map_file`; DataError naming the file if
    it is not one, or of another format version."""
    try:
        content = torch.load(Path(path), weights_only=True, map_location="cpu")
        meta = json.loads(content["meta_json"])
        tensors = content["tensors"]
    except (OSError, RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as exc:
        raise DataError(f"{path}: not a readable inverse-map file ({exc})") from exc
    if meta.get("format") != FILE_FORMAT or meta.get("version") != FILE_VERSION:
        raise DataError(
            f"{path}: expected {FILE_FORMAT} version {FILE_VERSION}, "
            f"got {meta.get('format')} version {meta.get('version')}"
            + (" (tanh output units: train the map again)" if meta.get("version") == 1 else "")
        )
    return tensors, meta
