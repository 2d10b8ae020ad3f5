"""Our babble against the authors' babbling code (issue #31, the coverage question): the
statistics of the activations each seed's five-minute babble sends, beside what the
authors' generator (physical_generate_babbling_csv.m: a jump with chance 1/fs each tick to
a level uniform in [150, 1000] of 1000, the first level the lowest) gives in expectation.

    python -m bench.babble_statistics [--seeds 3401-3405] [--out FILE]

Hold: the time between two jumps of one motor, s. The expectation of the authors'
generator: a geometric hold with mean fs/fs = 1 s (median ln 2 / −ln(1 − 1/fs) ticks,
0.69 s); levels uniform on [0.15, 1] (mean 0.575, quartiles 0.3625 and 0.7875).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.babble import BABBLE_S, LOW, babble_sequence
from host_learner.seeds import BABBLE_KEY, generator
from protocol.versions import code_commit

RATE_HZ = 78.0


def statistics_of(acts: np.ndarray, rate_hz: float) -> dict[str, Any]:
    """Per motor: hold times (s), level quartiles, the share of ticks at the lowest level."""
    out: dict[str, Any] = {}
    for m in range(acts.shape[1]):
        column = acts[:, m]
        jumps = np.flatnonzero(np.diff(column) != 0) + 1
        holds = np.diff(np.concatenate([[0], jumps, [len(column)]]))[1:-1] / rate_hz
        out[f"m{m}"] = {"holds": len(holds), "mean_hold_s": float(holds.mean()),
                        "median_hold_s": float(np.median(holds)),
                        "level_mean": float(column.mean()),
                        "level_quartiles": np.percentile(column, [25, 50, 75]).tolist(),
                        "share_below_0_2": float(np.mean(column < 0.2))}
    return out


def expected(rate_hz: float, low: float) -> dict[str, Any]:
    """The authors' generator in expectation (module docstring)."""
    p = 1 / rate_hz
    return {"mean_hold_s": 1 / (p * rate_hz),
            "median_hold_s": math.log(2) / -math.log(1 - p) / rate_hz,
            "level_mean": (low + 1) / 2,
            "level_quartiles": [low + (1 - low) * q for q in (0.25, 0.5, 0.75)],
            "share_below_0_2": (0.2 - low) / (1 - low)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="3401-3405", help="first-last seeds (inclusive)")
    parser.add_argument("--out", type=Path, help="write the JSON here too")
    args = parser.parse_args()
    first, last = (int(s) for s in args.seeds.split("-"))
    seeds = {str(seed): statistics_of(babble_sequence(generator(seed, BABBLE_KEY), duration_s=BABBLE_S,
                                                      rate_hz=RATE_HZ), RATE_HZ)
             for seed in range(first, last + 1)}
    result = {"code": code_commit(), "rate_hz": RATE_HZ, "duration_s": BABBLE_S,
              "authors_expected": expected(RATE_HZ, LOW), "seeds": seeds}
    print(f"{'seed':>6} {'motor':>5} {'holds':>6} {'mean hold s':>11} {'median s':>8} "
          f"{'mean level':>10} {'quartiles':>20} {'< 0.2':>6}")
    for seed, motors in seeds.items():
        for motor, s in motors.items():
            q = " ".join(f"{v:.3f}" for v in s["level_quartiles"])
            print(f"{seed:>6} {motor:>5} {s['holds']:>6} {s['mean_hold_s']:>11.3f} "
                  f"{s['median_hold_s']:>8.3f} {s['level_mean']:>10.3f} {q:>20} {s['share_below_0_2']:>6.3f}")
    e = result["authors_expected"]
    print(f"{'authors, expected':>13} {'':>6} {e['mean_hold_s']:>11.3f} {e['median_hold_s']:>8.3f} "
          f"{e['level_mean']:>10.3f} {' '.join(f'{v:.3f}' for v in e['level_quartiles']):>20} "
          f"{e['share_below_0_2']:>6.3f}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
