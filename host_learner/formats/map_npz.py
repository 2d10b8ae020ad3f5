"""An inverse map as `.npz`, readable with numpy alone (`numpy.load(path)`, no pickle).

Arrays: `w1` (hidden × 7: six input weights, then the bias), `w2` (3 × hidden+1), the
scalers `x_min`, `x_max` (6) and `y_min`, `y_max` (3), and `config_json` (a 0-d string:
the map's file document: shape, training settings, joint range, training history).
The map is

    u = 2 (x − x_min) / (x_max − x_min) − 1          x: q1, q̇1, q̈1, q2, q̇2, q̈2 (deg, deg/s, deg/s²)
    h = tanh(w1 · [u; 1]),   v = tanh(w2 · [h; 1])
    activations = (v + 1) (y_max − y_min) / 2 + y_min
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

NPZ_FORMAT = "g2p-map-npz"
NPZ_VERSION = 1


def map_arrays(map_path: Path) -> dict[str, np.ndarray]:
    """The arrays of the `.npz` of the map file at `map_path` (a DataError if unreadable)."""
    from host_learner.inverse_map import InverseMap  # torch

    inverse_map = InverseMap.load(map_path)
    document = {
        "format": NPZ_FORMAT,
        "version": NPZ_VERSION,
        "shape": list(inverse_map.shape),
        "config": asdict(inverse_map.config),
        "joint_range": None if inverse_map.joint_range is None else inverse_map.joint_range.to_dict(),
        "history": [record.to_dict() for record in inverse_map.history],
    }
    arrays = {"w1": inverse_map.w1.numpy().copy(), "w2": inverse_map.w2.numpy().copy(),
              **{name: t.numpy().copy() for name, t in inverse_map.scalers.items()}}
    return {**arrays, "config_json": np.array(json.dumps(document, sort_keys=True))}


def write_map_npz(path: Path, map_path: Path) -> None:
    """Write the map at `map_path` as an `.npz` at `path`."""
    with open(path, "wb") as out:
        np.savez(out, **map_arrays(map_path))  # type: ignore[arg-type]  # numpy's stub: allow_pickle

