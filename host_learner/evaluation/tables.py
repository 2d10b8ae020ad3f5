"""An evaluation's summary as Markdown tables (`g2p sweep all --markdown`): per kind of
experiment one table, a row per number and a column per arm, each cell the median with its
95 % bootstrap interval and n (counts as "k of n"); and the plant grid's claims, in how
many cells each holds."""

from __future__ import annotations

from typing import Any

#: Per command: (number, label) rows of its table, in order.
ROWS: dict[str, list[tuple[str, str]]] = {
    "treadmill": [
        ("crossed", "runs that crossed 64 mm"),
        ("attempts_to_cross", "attempts to cross (runs that crossed)"),
        ("best_attempt", "attempt of the best reward"),
        ("exploit_gain_mm", "exploitation gain, mm"),
        ("best_reward_mm", "final best reward, mm"),
        ("best_within_default_budget_mm", "best within the default run's attempts (same seed), mm"),
        ("seeds_above_default_within_budget", "seeds on which that beats the default run's best"),
        ("replay_final_map_mm", "best features through the final map, mm"),
        ("reward_power_spearman", "rank correlation of reward with mean power, every attempt"),
        ("reward_power_spearman_above", "the same, attempts ≥ 64 mm (Fig. 4b)"),
    ],
    "air generalize": [
        ("median_babble_mse_deg2", "babble map: median m.s.e. on unseen trajectories, deg²"),
        ("median_refined_mse_deg2", "refined map: median m.s.e. on unseen trajectories, deg²"),
        ("median_percent_difference", "median change, refined over babble map, %"),
        ("share_refined_better", "share of unseen trajectories tracked better"),
    ],
    "air coverage": [
        ("share_near_limits", "share of babbling samples within 5 % of a limit"),
        ("share_near_limits/hip", "hip"),
        ("share_near_limits/knee", "knee"),
    ],
    "perturb": [
        ("median_return_cycles", "return time to within 1°, median over the runs that returned, cycles"),
        ("share_returned", "share of struck runs that returned"),
        ("cycles_to_half", "cycles after the strike until the median deviation halves"),
        ("pre_strike_deviation_deg", "deviation from the steady cycle before the strike, deg"),
        ("max_multiplier", "largest Floquet multiplier"),
        ("stable", "sessions with every multiplier below 1"),
    ],
}


def cell(number: dict[str, Any] | None, digits: int = 3) -> str:
    """`median [low, high] (n)`, `k of n` for a count, `–` for nothing."""
    if not number or not number.get("n"):
        return "–"
    if "above" in number:
        return f"{number['above']} above, {number['equal']} equal, {number['below']} below"
    if "true" in number:
        return f"{number['true']} of {number['n']}"
    if number["ci95"] is None:
        return f"{number['median']:.{digits}g} ({number['n']})"
    low, high = number["ci95"]
    return f"{number['median']:.{digits}g} [{low:.{digits}g}, {high:.{digits}g}] ({number['n']})"


def table(entries: dict[str, Any], names: list[str], rows: list[tuple[str, str]]) -> str:
    arms = [name.split("/", 1)[-1] for name in names]
    lines = [f"| | {' | '.join(arms)} |", f"|---|{'---|' * len(arms)}"]
    lines.append("| sessions finished (failed) | "
                 + " | ".join(f"{entries[n]['finished']} of {len(entries[n]['seeds'])} "
                              f"({len(entries[n]['failed'])})" for n in names) + " |")
    for key, label in rows:
        lines.append(f"| {label} | " + " | ".join(cell(entries[n]["numbers"].get(key)) for n in names) + " |")
    return "\n".join(lines)


def task_a_rows(entries: dict[str, Any], names: list[str]) -> list[tuple[str, str]]:
    keys = sorted({k for n in names for k in entries[n]["numbers"]})
    attempts = sorted((k for k in keys if k.startswith("mse_deg2_attempt_")),
                      key=lambda k: int(k.rsplit("_", 1)[1]))
    epochs = [k for k in keys if k.startswith("epochs_")]
    epochs.sort(key=lambda k: -1 if k == "epochs_babble" else int(k.rsplit("_", 1)[1]))
    return ([(k, f"m.s.e. of attempt {k.rsplit('_', 1)[1]}, deg²") for k in attempts]
            + [("mse_change_pct", "change from the first attempt to the last, %"),
               ("last_below_first", "replicates whose last attempt beat their first")]
            + [(k, f"LM epochs, {k.removeprefix('epochs_').replace('_', ' ')}") for k in epochs])


def track_rows(entries: dict[str, Any], names: list[str]) -> list[tuple[str, str]]:
    keys = sorted({k for n in names for k in entries[n]["numbers"]})
    return [(k, f"RMSE {k.split('/', 1)[1].replace('/', ', ')}, deg") for k in keys]


def grid_claims(entries: dict[str, Any], grid: str = "grid") -> str:
    """In how many cells of a treadmill grid each claim holds: every run crossed;
    exploitation improved (median gain > 0); refinement helped (median final best above
    the cell's `no-refine` arm's). Cells are `<grid>/<arm>/<cell>`."""
    cells = sorted({name.split("/", 2)[2] for name in entries
                    if name.startswith(f"{grid}/") and name.count("/") >= 2})
    counts = {"every run crossed 64 mm": [0, 0], "exploitation improved the best (median gain > 0)": [0, 0],
              "refinement helped (median final best above no-refine's)": [0, 0]}
    for c in cells:
        default, plain = entries.get(f"{grid}/default/{c}"), entries.get(f"{grid}/no-refine/{c}")
        if default and default["finished"] == len(default["seeds"]):
            n = default["numbers"]
            counts["every run crossed 64 mm"][1] += 1
            counts["every run crossed 64 mm"][0] += n["crossed"]["true"] == n["crossed"]["n"]
            gain = n["exploit_gain_mm"]["median"]
            counts["exploitation improved the best (median gain > 0)"][1] += 1
            counts["exploitation improved the best (median gain > 0)"][0] += gain is not None and gain > 0
            if plain and plain["finished"] == len(plain["seeds"]):
                key = "refinement helped (median final best above no-refine's)"
                counts[key][1] += 1
                counts[key][0] += (n["best_reward_mm"]["median"] >
                                   plain["numbers"]["best_reward_mm"]["median"])
    lines = [f"| claim | cells where it holds, of those whose runs all finished ({len(cells)} cells) |",
             "|---|---|"]
    lines += [f"| {claim} | {held} of {total} |" for claim, (held, total) in counts.items()]
    return "\n".join(lines)


def markdown(summary: dict[str, Any]) -> str:
    """Every table of the module docstring, headed by its command."""
    entries = summary["entries"]
    by_command: dict[str, list[str]] = {}
    grids: dict[str, str] = {}
    for name, entry in entries.items():
        if entry.get("grid"):
            grids[entry["grid"]] = " ".join(entry["command"])
        else:
            by_command.setdefault(" ".join(entry["command"]), []).append(name)
    parts = []
    for command, names in by_command.items():
        if command == "air single":
            rows = task_a_rows(entries, names)
        elif command == "air track":
            rows = track_rows(entries, names)
        else:
            rows = ROWS[command]
        parts.append(f"### {command}\n\n{table(entries, names, rows)}")
    for grid, command in grids.items():
        if command == "treadmill":
            parts.append(f"### {grid} (a grid of treadmill rigs)\n\n{grid_claims(entries, grid)}")
        else:
            parts.append(f"### {grid}\n\nA grid of `{command}`: its cells are in evaluation.json "
                         "(a claims table is drawn for treadmill grids).")
    return "\n\n".join(parts) + "\n"
