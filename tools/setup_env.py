"""Create the project's virtual environment and install one set of extras into it.

    python3 tools/setup_env.py .venv host,sim     what `make demo` needs
    python3 tools/setup_env.py .venv dev          what `make test` needs (everything)

Runs on a bare Python ≥ 3.11 (standard library only). Steps, each announced on stdout
with its duration:

1. `python -m venv` (with pip), unless the environment already exists;
2. uv into that environment from the package registry (`pip install uv`, at the version
   constraints.txt pins), unless it is there already;
3. the project, editable, with the extras and the exact pins of constraints.txt: by uv
   (seconds with a warm cache), or by pip if uv cannot be had or fails (minutes). uv is
   given pip's own index settings (`pip config list`: find-links, index-url,
   extra-index-url, constraint) and pip's rule of choosing the best version across all
   indexes, so both installers pick the same wheels (e.g. a local CPU build of torch).

A stamp file in the environment records what was installed and a hash of
pyproject.toml and constraints.txt: asking again for extras already installed from the
same files does nothing. G2P_SETUP_INSTALLER=pip forces the pip path.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAMP_NAME = ".installed.json"
#: The files whose content decides what gets installed.
INPUTS = ("pyproject.toml", "constraints.txt")
#: pip settings that choose where packages come from → the uv flag of the same meaning.
PIP_TO_UV = {
    "find-links": "--find-links",
    "index-url": "--default-index",
    "extra-index-url": "--index",
    "constraint": "--constraint",
}


def say(message: str) -> None:
    """One progress line on stdout, flushed so `make` shows it at once."""
    print(f"setup: {message}", flush=True)


def run_step(title: str, argv: Sequence[str], *, quiet_ok: bool = False) -> bool:
    """Run `argv`, announcing `title` and how long it took; True if it exited 0.

    With `quiet_ok` a failure is reported in one line (the caller falls back); otherwise
    the command's output is shown and the process exits with its status.
    """
    say(f"{title} …")
    start = time.monotonic()
    done = subprocess.run(list(argv), cwd=ROOT, capture_output=True, text=True)
    elapsed = time.monotonic() - start
    if done.returncode == 0:
        say(f"{title}: done in {elapsed:.1f} s")
        return True
    last = (done.stderr.strip() or done.stdout.strip()).splitlines()[-1:] or ["no output"]
    if quiet_ok:
        say(f"{title}: failed after {elapsed:.1f} s ({last[0]})")
        return False
    sys.stdout.write(done.stdout)
    sys.stderr.write(done.stderr)
    say(f"{title}: failed (exit {done.returncode}): {shlex.join(argv)}")
    raise SystemExit(done.returncode)


def inputs_hash() -> str:
    """sha256 over the files that decide the installation."""
    digest = hashlib.sha256()
    for name in INPUTS:
        digest.update((ROOT / name).read_bytes())
    return digest.hexdigest()


def installed_extras(venv: Path) -> set[str]:
    """Extras the stamp says are installed from today's inputs (empty if stale or none)."""
    try:
        stamp = json.loads((venv / STAMP_NAME).read_text())
    except (OSError, ValueError):
        return set()
    if not isinstance(stamp, dict) or stamp.get("inputs") != inputs_hash():
        return set()
    return set(stamp.get("extras", []))


def pip_index_flags(python: Path) -> list[str]:
    """uv flags carrying pip's own index configuration (files and PIP_* variables)."""
    done = subprocess.run([str(python), "-m", "pip", "config", "list"],
                          capture_output=True, text=True)
    return uv_flags(done.stdout)


def uv_flags(pip_config: str) -> list[str]:
    """The uv flags of the lines of `pip config list` (`scope.setting='value'`; a value may
    hold several space-separated items)."""
    flags: list[str] = []
    for line in pip_config.splitlines():
        key, _, value = line.partition("=")
        setting = key.rpartition(".")[2]
        if setting in PIP_TO_UV:
            for item in value.strip().strip("'\"").split():
                flags += [PIP_TO_UV[setting], item]
    return flags


def install_with_uv(python: Path, uv: Path, spec: str) -> bool:
    # --compile-bytecode, as pip does by default: otherwise every interpreter compiles the
    # modules it imports, and where .pyc files are not written (PYTHONDONTWRITEBYTECODE,
    # set on the development VM) each start of g2p or the daemon pays it again (torch,
    # scipy and mujoco imported in 3.2 s instead of 1.6 s; `make test` took 14 min, not 8).
    argv = [str(uv), "pip", "install", "--quiet", "--python", str(python), "--compile-bytecode",
            "--index-strategy", "unsafe-best-match", *pip_index_flags(python),
            "--constraint", "constraints.txt", "--editable", spec]
    return run_step(f"installing {spec} with uv", argv, quiet_ok=True)


def install_with_pip(python: Path, spec: str) -> None:
    say("pip installs one package at a time: this takes a few minutes")
    run_step(f"installing {spec} with pip",
             [str(python), "-m", "pip", "install", "--quiet", "--constraint", "constraints.txt",
              "--editable", spec])


def main(argv: Sequence[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    venv, extras = ROOT / argv[0], {e for e in argv[1].split(",") if e}
    already = installed_extras(venv)
    if extras <= already:
        say(f"{venv.name} is up to date ({', '.join(sorted(already))})")
        return 0
    start = time.monotonic()
    python = venv / "bin" / "python"
    if not python.exists():
        run_step(f"creating {venv.name} ({sys.executable} -m venv)",
                 [sys.executable, "-m", "venv", str(venv)])
    wanted = sorted(extras | already)
    spec = f".[{','.join(wanted)}]"
    uv = venv / "bin" / "uv"
    use_uv = os.environ.get("G2P_SETUP_INSTALLER", "uv") != "pip"
    if use_uv and not uv.exists():
        use_uv = run_step("fetching uv (a fast installer) with pip",
                          [str(python), "-m", "pip", "install", "--quiet", "--constraint",
                           "constraints.txt", "uv"], quiet_ok=True)
    if not (use_uv and install_with_uv(python, uv, spec)):
        install_with_pip(python, spec)
    (venv / STAMP_NAME).write_text(json.dumps({"extras": wanted, "inputs": inputs_hash()}) + "\n")
    say(f"{venv.name} ready with {spec} in {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
