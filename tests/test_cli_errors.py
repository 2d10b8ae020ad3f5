"""Every mistake gets one clear line: a table of bad inputs to `g2p` and `g2p-pi`, each run
through the CLI's `main` in this process (tests/cli_runs.py; one case of each CLI also as a
real process). Each must exit non-zero with exactly one line on stderr naming the culprit,
no traceback, and nothing created in the working directory. A new case is a line in a table."""

from __future__ import annotations

import argparse
import importlib
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from protocol.keys import DAEMON_KEY, HOST_KEY, init_keys
from tests.cli_runs import run_cli

pytestmark = pytest.mark.timeout(60)

UNREACHABLE = "tcp://127.0.0.1:9"  # discard port: nothing listens there
NO_KEYS = ["--insecure"]

#: (case id, g2p arguments, text the one stderr line must contain). {files} is a folder of
#: prepared inputs; {busy} a port that is in use.
G2P_CASES: list[tuple[str, list[str], str]] = [
    ("endpoint-no-scheme", ["status", "--pi", "127.0.0.1:5555", *NO_KEYS], "no scheme"),
    ("endpoint-no-port", ["status", "--pi", "tcp://127.0.0.1", *NO_KEYS], "no port"),
    ("endpoint-unknown-scheme", ["status", "--pi", "udp://127.0.0.1:5555", *NO_KEYS], "unknown scheme"),
    ("endpoint-port-range", ["status", "--pi", "tcp://127.0.0.1:99999", *NO_KEYS], "99999"),
    ("endpoint-port-zero", ["status", "--pi", "tcp://127.0.0.1:0", *NO_KEYS], "port '0'"),
    ("endpoint-unresolvable", ["status", "--pi", "tcp://no-such-host.invalid:5555", *NO_KEYS],
     "does not resolve"),
    ("endpoint-ipv6-unbracketed", ["status", "--pi", "tcp://::1:5555", *NO_KEYS], "brackets"),
    ("unreachable", ["status", "--pi", UNREACHABLE, *NO_KEYS], "cannot reach the daemon"),
    ("babble-negative-duration", ["babble", "--pi", UNREACHABLE, *NO_KEYS, "--babble-s", "-5"],
     "--babble-s"),
    ("babble-nan-duration", ["babble", "--pi", UNREACHABLE, *NO_KEYS, "--babble-s", "nan"], "--babble-s"),
    ("negative-seed", ["babble", "--pi", UNREACHABLE, *NO_KEYS, "--seed", "-1"], "--seed"),
    ("seed-not-a-number", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--seed", "x1"], "--seed"),
    ("negative-lag", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--lag-ticks", "-1"], "--lag-ticks"),
    ("zero-explore", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--max-explore", "0"], "--max-explore"),
    ("negative-exploit", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--exploit", "-2"], "--exploit"),
    ("search-option-on-babble", ["babble", "--pi", UNREACHABLE, *NO_KEYS, "--exploit", "3"], "--exploit"),
    ("feedback-not-pid", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--feedback", "pd"],
     "argument --feedback: 'pd': the controller must be pid"),
    ("feedback-gain-bound", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--feedback", "pid:4,5,9"],
     "argument --feedback: 'pid:4,5,9': D 9 is outside the protocol's 0..5"),
    ("delay-too-long", ["treadmill", "--pi", UNREACHABLE, *NO_KEYS, "--feedback", "pid",
                        "--delay-ms", "20000"], "--delay-ms 20000: is 1560 ticks at 78 Hz"),
    ("feedback-option-on-babble", ["babble", "--pi", UNREACHABLE, *NO_KEYS, "--feedback", "pid"],
     "--feedback"),
    ("zero-timeout", ["status", "--pi", UNREACHABLE, *NO_KEYS, "--timeout", "0"], "--timeout"),
    ("demo-zero-babble", ["demo", "--babble-s", "0"], "--babble-s"),
    ("survey-zero-attempts", ["reward-survey", "--pi", UNREACHABLE, *NO_KEYS, "--session", "s",
                              "--attempts", "0"], "--attempts"),
    ("monitor-negative-duration", ["monitor", "--pi", UNREACHABLE, *NO_KEYS, "--duration-s", "-1"],
     "--duration-s"),
    ("mistyped-command", ["treadmil", "--pi", UNREACHABLE], "did you mean 'treadmill'?"),
    ("mistyped-air-task", ["air", "singel"], "did you mean 'single'?"),
    ("unknown-command", ["fly"], "invalid choice: 'fly'"),
    ("unknown-option", ["status", "--pi", UNREACHABLE, "--bogus"], "--bogus"),
    ("no-command", [], "COMMAND"),
    ("train-map-directory", ["train-map", "{files}"], "is a directory"),
    ("train-map-out-exists", ["train-map", "{files}/good.npz", "--out", "{files}/garbage.npz"],
     "garbage.npz exists (give --force to replace it)"),
    ("survey-out-folder", ["reward-survey", "--pi", UNREACHABLE, *NO_KEYS, "--session", "s",
                           "--out", "{files}/empty"], "is a folder"),
    ("train-map-missing", ["train-map", "{files}/nothing.csv"], "no such file"),
    ("train-map-not-zip", ["train-map", "{files}/garbage.npz"], "not an .npz"),
    ("train-map-truncated-npz", ["train-map", "{files}/truncated.npz"], "not an .npz"),
    ("train-map-truncated-csv", ["train-map", "{files}/truncated.csv"], "line 4"),
    ("train-map-bad-number", ["train-map", "{files}/bad-number.csv"], "line 3, column hip_deg"),
    ("train-map-missing-columns", ["train-map", "{files}/columns.csv"], "columns found: a, b"),
    ("train-map-zero-hidden", ["train-map", "{files}/good.npz", "--hidden", "0"], "--hidden"),
    ("lag-scan-negative", ["lag-scan", "{files}", "--max-lag", "-3"], "--max-lag"),
    ("lag-scan-not-a-session", ["lag-scan", "{files}"], "session.json"),
    ("no-host-keys", ["status", "--pi", UNREACHABLE, "--keys", "{files}/empty"], "g2p keys init"),
    ("no-daemon-key", ["status", "--pi", UNREACHABLE, "--keys", "{files}/host-only"], "--pi-key"),
]

#: The same for `g2p-pi`; serve cases get `--journal j` so that "nothing created" is checked.
PI_CASES: list[tuple[str, list[str], str]] = [
    ("bind-port-range", ["--rig", "fake", "--bind", "tcp://127.0.0.1:99999"], "--bind"),
    ("bind-no-scheme", ["--rig", "fake", "--bind", "127.0.0.1:5555"], "--bind"),
    ("bind-no-port", ["--rig", "fake", "--bind", "tcp://127.0.0.1"], "--bind"),
    ("telemetry-bind-blamed", ["--rig", "fake", "--bind", "tcp://127.0.0.1:0",
                               "--telemetry-bind", "tcp://127.0.0.1:70000"], "--telemetry-bind"),
    ("bind-in-use", ["--rig", "fake", "--bind", "tcp://127.0.0.1:{busy}",
                     "--telemetry-bind", "tcp://127.0.0.1:0"], "address in use"),
    ("bind-not-ours", ["--rig", "fake", "--insecure", "--bind", "tcp://10.255.255.1:5555",
                       "--telemetry-bind", "tcp://127.0.0.1:0"], "cannot assign"),
    ("negative-seed", ["--rig", "fake", "--seed", "-4"], "--seed"),
    ("bad-clock", ["--rig", "fake", "--clock", "warp"], "--clock"),
    ("unknown-rig", ["--rig", "warp"], "unknown rig"),
    ("no-rig", ["serve"], "no rig named"),
    ("config-directory", ["--config", "{files}"], "is a directory"),
    ("config-not-toml", ["--config", "{files}/bad.toml"], "not valid TOML"),
    ("empty-keys-folder", ["--rig", "fake", "--keys", "{files}/empty"], "g2p-pi keys init"),
    ("selftest-config-directory", ["selftest", "--config", "{files}"], "is a directory"),
    ("selftest-zero-reads", ["selftest", "--config", "{files}/bad.toml", "--reads", "0"], "--reads"),
    ("safe-off-no-rig", ["safe-off"], "no rig named"),
    ("allow-missing-key", ["keys", "allow", "--keys", "k", "{files}/nothing.key"], "nothing.key"),
    ("allow-secret-key", ["keys", "allow", "--keys", "k", "{files}/host-only/host.key_secret"], "secret"),
    ("keys-init-unwritable", ["keys", "init", "--keys", "/proc/g2p-keys"], "/proc/g2p-keys"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("inputs")
    (root / "garbage.npz").write_text("not a zip\n")
    np.savez(root / "good.npz", kinematics=np.zeros((50, 6)), activations=np.zeros((50, 3)))
    whole = (root / "good.npz").read_bytes()
    (root / "truncated.npz").write_bytes(whole[: len(whole) // 2])
    header = "t_start_s,hip_deg,knee_deg,act_m0,act_m1,act_m2\n"
    (root / "truncated.csv").write_text(header + "0,1,2,0.2,0.2,0.2\n0.1,1,2,0.2,0.2,0.2\n0.2,1")
    (root / "bad-number.csv").write_text(header + "0,1,2,0.2,0.2,0.2\n0.1,x,2,0.2,0.2,0.2\n")
    (root / "columns.csv").write_text("a,b\n1,2\n")
    (root / "bad.toml").write_text("[rig\nname = 'hardware'\n")
    (root / "empty").mkdir()
    init_keys(root / "host-only", HOST_KEY)
    assert not (root / "host-only" / f"{DAEMON_KEY}.key").exists()
    return root


@pytest.fixture(scope="module")
def busy() -> Iterator[int]:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


def run_case(prog: str, args: list[str], cwd: Path, files: Path,
             busy: int) -> subprocess.CompletedProcess[str]:
    return run_cli(prog, [a.format(files=files, busy=busy) for a in args], cwd)


def assert_one_clear_line(result: subprocess.CompletedProcess[str], prog: str, needle: str,
                          cwd: Path) -> None:
    assert result.returncode != 0, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"{prog}") and "error: " in lines[0], lines[0]
    assert needle in lines[0], lines[0]
    assert list(cwd.iterdir()) == [], f"created {list(cwd.iterdir())}"


@pytest.mark.parametrize("args,needle", [c[1:] for c in G2P_CASES], ids=[c[0] for c in G2P_CASES])
def test_g2p_mistakes_get_one_clear_line(tmp_path: Path, files: Path, busy: int, args: list[str],
                                         needle: str) -> None:
    result = run_case("g2p", args, tmp_path, files, busy)
    assert_one_clear_line(result, "g2p", needle, tmp_path)


def serve_args(args: list[str]) -> list[str]:
    serving = args[:1] not in (["keys"], ["selftest"], ["safe-off"])
    return [*args, "--journal", "j"] if serving else args


@pytest.mark.parametrize("args,needle", [c[1:] for c in PI_CASES], ids=[c[0] for c in PI_CASES])
def test_g2p_pi_mistakes_get_one_clear_line(tmp_path: Path, files: Path, busy: int, args: list[str],
                                            needle: str) -> None:
    result = run_case("g2p-pi", serve_args(args), tmp_path, files, busy)
    assert_one_clear_line(result, "g2p-pi", needle, tmp_path)


@pytest.mark.parametrize("module,prog,args,needle", [
    ("host_learner", "g2p", *next(c[1:] for c in G2P_CASES if c[0] == "unreachable")),
    ("pi_controller", "g2p-pi", *next(c[1:] for c in PI_CASES if c[0] == "bind-in-use")),
], ids=["g2p", "g2p-pi"])
def test_a_real_process_exits_with_the_same_one_line(tmp_path: Path, files: Path, busy: int,
                                                     module: str, prog: str, args: list[str],
                                                     needle: str) -> None:
    words = [a.format(files=files, busy=busy) for a in (serve_args(args) if prog == "g2p-pi" else args)]
    result = subprocess.run([sys.executable, "-m", module, *words], cwd=tmp_path,
                            capture_output=True, text=True, timeout=50)
    assert result.returncode == 1
    assert_one_clear_line(result, prog, needle, tmp_path)


def every_option(parser: argparse.ArgumentParser,
                 path: tuple[str, ...] = ()) -> Iterator[tuple[str, argparse.Action]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from every_option(sub, (*path, name))
        elif not isinstance(action, argparse._HelpAction | argparse._VersionAction):
            yield " ".join(path), action


@pytest.mark.parametrize("module", ["host_learner.cli", "pi_controller.cli"])
def test_every_option_has_help(module: str) -> None:
    build = importlib.import_module(module).build_parser
    missing = [f"{cmd} {action.option_strings or action.dest}"
               for cmd, action in every_option(build()) if not action.help]
    assert missing == []


@pytest.mark.parametrize("module,prog", [("host_learner", "g2p"), ("pi_controller", "g2p-pi")])
def test_version_and_python_dash_m(module: str, prog: str) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 0 and out.stdout.startswith(f"{prog} 0.") and "wire protocol 1" in out.stdout


def modules_after_help(runs: str, wanted: str) -> str:
    """In a fresh interpreter, `--help` to each (main, words) of the expression `runs`
    (`main` is g2p's, `pi_main` g2p-pi's), then the sorted module names for which the
    expression `wanted` (over a module name `m`) holds, as printed."""
    probe = ("import sys, contextlib, io\n"
             "from host_learner.cli import COMMANDS, main\n"
             "from pi_controller.cli import main as pi_main\n"
             f"for run, words in {runs}:\n"
             "    with contextlib.redirect_stdout(io.StringIO()):\n"
             "        try: run([*words, '--help'])\n"
             "        except SystemExit: pass\n"
             f"print(sorted(m for m in sys.modules if {wanted}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_no_help_imports_scipy_torch_matplotlib_or_mujoco() -> None:
    """`g2p --help`, `g2p-pi --help` and every `g2p COMMAND --help`."""
    runs = "[(main, []), (pi_main, []), *((main, [c.name]) for c in COMMANDS)]"
    assert modules_after_help(runs, "m in ('scipy', 'torch', 'matplotlib', 'mujoco')") == "[]"


def test_top_level_help_imports_no_command_module() -> None:
    wanted = "m.startswith('host_learner.commands.') or m.split('.')[0] in ('numpy', 'zmq')"
    assert modules_after_help("[(main, []), (pi_main, [])]", wanted) == "[]"


def test_debug_after_the_command_shows_the_traceback(tmp_path: Path) -> None:
    """`--debug` works wherever it is given: after the command, the mistake re-raises."""
    quiet = run_cli("g2p", ["status", "--pi", UNREACHABLE, *NO_KEYS, "--timeout-s", "0.3"],
                    cwd=tmp_path)
    assert quiet.returncode == 1 and "Traceback" not in quiet.stderr
    from host_learner.client import RigUnavailable

    with pytest.raises(RigUnavailable):
        run_cli("g2p", ["status", "--pi", UNREACHABLE, *NO_KEYS, "--timeout-s", "0.3", "--debug"],
                cwd=tmp_path)


def test_help_lists_the_commands_under_their_groups() -> None:
    """`g2p --help` shows each listed command once, under its group's heading in GROUPS'
    order; an old name (`track`) is not listed but still parses, as `air track` does."""
    from host_learner.cli import COMMANDS, GROUPS, build_parser

    text = build_parser().format_help()
    starts = [text.index(f"\n{group}:\n") for group in GROUPS]
    assert starts == sorted(starts)
    for c in COMMANDS:
        shown = [line for line in text.splitlines()
                 if line.startswith("  ") and line.split()[:1] == [c.name]]
        if not c.listed:
            assert shown == [], c.name
            continue
        assert len(shown) == 1, c.name
        group = GROUPS.index(c.group)
        after = text.index(shown[0])
        assert starts[group] < after < (starts[group + 1] if group + 1 < len(GROUPS) else len(text))
    for words in (["track"], ["air", "track"], ["perturb"], ["air", "perturb"]):
        args = build_parser(words[0]).parse_args([*words, "--pi", UNREACHABLE])
        assert args.func.__module__ == f"host_learner.commands.{words[-1]}"


@pytest.mark.parametrize("words,old,new,dest", [
    (["treadmill"], "--threshold", "--threshold-mm", "threshold_mm"),
    (["air", "perturb"], "--impulse", "--impulse-ns", "impulse_ns"),
    (["air", "perturb"], "--strike-window", "--strike-window-ticks", "strike_window_ticks"),
])
def test_an_option_s_older_name_still_parses_and_is_not_listed(words: list[str], old: str, new: str,
                                                               dest: str) -> None:
    """Units went into option names (`--threshold` → `--threshold-mm`); the old spelling
    gives the same value and is left out of --help."""
    from host_learner.cli import build_parser

    parser = build_parser(words[0])
    given = {vars(parser.parse_args([*words, flag, "3"]))[dest] for flag in (old, new)}
    assert given == {3} or given == {3.0}
    sub = parser._subparsers._group_actions[0].choices[words[0]]  # type: ignore[union-attr]
    if len(words) > 1:
        sub = next(a for a in sub._actions if isinstance(a, argparse._SubParsersAction)).choices[words[1]]
    shown = sub.format_help()
    assert new in shown and f"{old} " not in shown and f"{old}," not in shown


def test_the_command_table_is_what_the_modules_register() -> None:
    """Each module adds exactly its COMMANDS entries, and a parser built for one command lists
    every command with the same help line as the full parser does."""
    from host_learner.cli import COMMANDS, build_parser

    def listing(parser: argparse.ArgumentParser) -> list[tuple[str, str | None]]:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return [(c.dest, c.help) for c in action._choices_actions]

    full = listing(build_parser())
    assert full == [(c.name, c.help) for c in COMMANDS]
    for command in ("status", "babble", "estop", "nonsense", ""):
        assert listing(build_parser(command)) == full


def test_a_reader_that_stops_early_gets_no_traceback(tmp_path: Path) -> None:
    """`g2p sessions DIR | head -1`: once the reader has gone, g2p exits 141 (SIGPIPE's
    status) and says nothing, rather than printing a BrokenPipeError."""
    for i in range(1500):  # more rows than a pipe buffers
        (tmp_path / f"s{i:04d}").mkdir()
        (tmp_path / f"s{i:04d}" / "session.json").write_text("not json")
    proc = subprocess.Popen([sys.executable, "-m", "host_learner.cli", "sessions", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    assert proc.stdout.readline().startswith("session")
    proc.stdout.close()
    status = proc.wait(timeout=60)
    assert proc.stderr.read() == ""
    assert status == 141
