"""An inverse map as `.npz`, readable with numpy alone (`numpy.load(path)`, no pickle).

Arrays: `format` ("g2p-map-npz") and `version` (1), `w1` (hidden × 7: six input weights,
then the bias), `w2` (3 × hidden+1), the scalers `x_min`, `x_max` (6) and `y_min`,
`y_max` (3), and `config_json` (a 0-d string: the map file's own JSON document: its
format version, shape, training settings, joint range and training history). The map is

    u = 2 (x − x_min) / (x_max − x_min) − 1          x: q1, q̇1, q̈1, q2, q̇2, q̈2 (deg, deg/s, deg/s²)
    h = tanh(w1 · [u; 1]),   v = w2 · [h; 1]         (tanh hidden units, linear outputs)
    activations = (v + 1) (y_max − y_min) / 2 + y_min
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

NPZ_FORMAT = "g2p-map-npz"
NPZ_VERSION = 1


def map_arrays(map_path: Path) -> dict[str, np.ndarray]:
    """The arrays of the `.npz` of the map file at `map_path` (a DataError if unreadable)."""
    from host_learner.inverse_map.files import read_map_file  # torch
    from host_learner.inverse_map.network import NetShape, unpack

    tensors, meta = read_map_file(map_path)
    w1, w2 = unpack(tensors["theta"], NetShape(*meta["shape"]))
    scalers = {name: tensors[name].numpy().copy() for name in ("x_min", "x_max", "y_min", "y_max")}
    return {"format": np.array(NPZ_FORMAT), "version": np.array(NPZ_VERSION),
            "w1": w1.numpy().copy(), "w2": w2.numpy().copy(), **scalers,
            "config_json": np.array(json.dumps(meta, sort_keys=True))}


def write_map_npz(path: Path, map_path: Path) -> None:
    """Write the map at `map_path` as an `.npz` at `path`."""
    with open(path, "wb") as out:
        np.savez(out, **map_arrays(map_path))  # type: ignore[arg-type]  # numpy's stub: allow_pickle
