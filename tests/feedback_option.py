"""A small feedback run's option (docs/protocol.md §8.1): a seeded 6 → 4 → 3 map and a
desired trajectory well inside the default soft limits."""

from __future__ import annotations

from typing import Any

import numpy as np

RATE_HZ = 78.0


def desired_rows(n: int) -> np.ndarray:
    """N×6 rows (q1, q̇1, q̈1, q2, q̇2, q̈2; deg, deg/s, deg/s²) of a slow ellipse."""
    w = 2 * np.pi * 1.0  # rad/s
    t = np.arange(n) / RATE_HZ
    hip, knee = 20 * np.sin(w * t), 15 + 10 * np.cos(w * t)
    return np.stack([hip, 20 * w * np.cos(w * t), -20 * w * w * np.sin(w * t),
                     knee, -10 * w * np.sin(w * t), -10 * w * w * np.cos(w * t)], axis=1)


def map_arrays(seed: int = 0, hidden: int = 4) -> dict[str, np.ndarray]:
    """The arrays of an inverse map as `g2p export --format npz` writes them."""
    rng = np.random.default_rng(seed)
    rows = desired_rows(200)
    return {"w1": rng.normal(0, 0.5, (hidden, 7)), "w2": rng.normal(0, 0.3, (3, hidden + 1)),
            "x_min": rows.min(axis=0) - 1.0, "x_max": rows.max(axis=0) + 1.0,
            "y_min": np.full(3, 0.2), "y_max": np.full(3, 0.8)}


def feedback_option(n: int, **settings: Any) -> dict[str, Any]:
    """`options.feedback` for a run of n ticks; `settings` adds p, i, d, delay_ticks."""
    return {"map": map_arrays(), "desired": desired_rows(n), **settings}


def open_loop(n: int) -> np.ndarray:
    """The open-loop activations of that map on the desired rows, clipped into [0, 1]: what
    a client sends as a feedback run's `activations`."""
    m = map_arrays()
    x = desired_rows(n)
    u = 2 * (x - m["x_min"]) / (m["x_max"] - m["x_min"]) - 1
    h = np.tanh(u @ m["w1"][:, :-1].T + m["w1"][:, -1])
    v = h @ m["w2"][:, :-1].T + m["w2"][:, -1]
    return np.clip((v + 1) * (m["y_max"] - m["y_min"]) / 2 + m["y_min"], 0.0, 1.0)
