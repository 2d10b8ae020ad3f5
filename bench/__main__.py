"""`python -m bench [NAME ...]`: run the benchmarks, print one table, write bench/results.json.

Every bench/bench_*.py module exposes `run() -> list[dict]`. With no names all of them
run (what `make bench` does); `python -m bench loop stack` runs bench_loop and
bench_stack only. A module that raises (or fails to import) becomes a FAILED row and
the others still run. The machine description (platform, CPU model, cores, load
average at start and end) is printed and stored with the rows.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from bench.common import (
    RESULTS_PATH,
    cpu_times,
    cpu_usage,
    describe_machine,
    failed_row,
    format_floors,
    format_table,
    machine,
    write_results,
)
from protocol.memory import keep_freed_memory

BENCH_DIR = Path(__file__).resolve().parent


def available() -> list[str]:
    """Short names of the benchmark modules (bench_loop.py → loop), sorted."""
    return sorted(p.stem.removeprefix("bench_") for p in BENCH_DIR.glob("bench_*.py"))


def run_module(name: str) -> list[dict[str, Any]]:
    """The rows of bench_<name>.run(), or one FAILED row if importing or running raised."""
    try:
        module = importlib.import_module(f"bench.bench_{name}")
        rows = module.run()
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise TypeError(f"run() returned {type(rows).__name__}, not a list of dicts")
        return rows
    except Exception as exc:  # reported as a row; the other modules still run
        traceback.print_exc(file=sys.stderr)
        return [failed_row(name, exc)]


def main(argv: list[str] | None = None) -> int:
    names = available()
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("modules", nargs="*", metavar="NAME",
                        help=f"benchmarks to run (default all): {', '.join(names)}")
    parser.add_argument("--out", type=Path, default=RESULTS_PATH,
                        help="results file (default %(default)s)")
    args = parser.parse_args(argv)
    chosen = [m.removeprefix("bench_") for m in args.modules] or names
    unknown = [m for m in chosen if m not in names]
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)} (have: {', '.join(names)})")

    keep_freed_memory()  # as g2p and g2p-pi do (protocol/memory.py)
    info = machine()
    cpu_start = cpu_times()
    started = time.time()
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    module_wall: dict[str, float] = {}
    for name in chosen:
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        m0 = time.perf_counter()
        rows += run_module(name)
        module_wall[name] = round(time.perf_counter() - m0, 1)
        print(f"[bench] {name} done in {module_wall[name]:.0f} s", file=sys.stderr, flush=True)
    info["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    info["cpu_during_run"] = cpu_usage(cpu_start, cpu_times())
    info["module_wall_s"] = module_wall

    print(format_table(rows))
    floors = format_floors(rows)
    if floors:
        print(floors)
    print(describe_machine(info))
    write_results(args.out, rows, info, started=started, modules=chosen,
                  wall_s=time.perf_counter() - t0)
    print(f"results: {args.out} ({len(rows)} rows, {time.perf_counter() - t0:.0f} s)")
    return 1 if any(str(r["case"]).endswith("FAILED") for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
