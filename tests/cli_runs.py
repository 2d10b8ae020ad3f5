"""Run `g2p` or `g2p-pi` inside the test process, for tests that are about what a command
says and does rather than about the process (those start a real one). Same answer shape
as `subprocess.run(..., capture_output=True, text=True)`."""

from __future__ import annotations

import contextlib
import io
import logging
import os
import subprocess
from collections.abc import Sequence
from pathlib import Path

from host_learner.cli import main as g2p_main
from pi_controller.cli import main as g2p_pi_main

MAINS = {"g2p": g2p_main, "g2p-pi": g2p_pi_main}


def run_cli(prog: str, args: Sequence[str | Path], cwd: Path | None = None
            ) -> subprocess.CompletedProcess[str]:
    """`prog args` through its `main`, in `cwd` (default: stay), with stdout, stderr and the
    exit status as a process would have them (argparse's SystemExit included). The root
    logger (which `g2p-pi` points at stderr) is put back afterwards."""
    words = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    here = Path.cwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = MAINS[prog](words)
            except SystemExit as exc:
                status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if isinstance(exc.code, str):
                    print(exc.code, file=err)
    finally:
        os.chdir(here)
        root.handlers[:] = handlers
        root.setLevel(level)
    return subprocess.CompletedProcess([prog, *words], status, out.getvalue(), err.getvalue())
