"""Bad input to `g2p air …` and `g2p track`: one line on stderr naming the culprit, exit 1,
nothing created. Every check comes before the daemon is contacted."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli_runs import run_cli

NOWHERE = ["--pi", "tcp://127.0.0.1:9", "--insecure", "--timeout", "1"]


def refused(tmp_path: Path, *args: str, status: int = 1) -> str:
    """The one line of a refusal: status 1 for a rule the settings check, 2 for a value
    the option's type refuses while parsing (`g2p air single: error: argument …`)."""
    session = tmp_path / "never"
    out = run_cli("g2p", [*args, *NOWHERE, "--session", str(session)])
    assert out.returncode == status, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("g2p") and ": error: " in lines[0], out.stderr
    assert not session.exists()
    return lines[0]


@pytest.mark.parametrize(("bounds", "words", "status"), [
    (("0", "0.8"), "must be in (0, 1]", 2),
    (("0.2", "1.5"), "must be in (0, 1]", 2),
    (("0.8", "0.2"), "inverted", 1),
])
def test_feature_bounds(tmp_path: Path, bounds: tuple[str, str], words: str, status: int) -> None:
    for task in ("single", "generalize"):
        message = refused(tmp_path, "air", task, "--feature-bounds", *bounds, status=status)
        assert "--feature-bounds" in message and words in message


@pytest.mark.parametrize("count", ["2", "4"])
def test_too_few_replicates_for_a_boxplot(tmp_path: Path, count: str) -> None:
    message = refused(tmp_path, "air", "single", "--replicates", count)
    assert f"--replicates {count}" in message and "at least 5" in message


def test_no_replicates(tmp_path: Path) -> None:
    message = refused(tmp_path, "air", "single", "--replicates", "0", status=2)
    assert "argument --replicates: 0 is too small: must be ≥ 1" in message


def test_a_malformed_trajectory_file_names_line_and_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.g2pt"
    path.write_text("start 0 -40\nhold 1\nramp 10 abc 1\n")
    message = refused(tmp_path, "track", "--trajectory", str(path))
    assert f"{path}:3: field 3 (knee_deg): 'abc' is not a number" in message


def test_a_posture_outside_the_joint_limits_says_by_how_much(tmp_path: Path) -> None:
    path = tmp_path / "far.g2pt"
    path.write_text("start 0 -40\nramp 72.5 -40 1\nhold 1\n")
    message = refused(tmp_path, "track", "--trajectory", str(path),
                      "--joint-limits", "-60", "60", "-110", "10")  # given: refused offline
    assert f"{path}:2: hip 72.5° is 12.5° above outside the joint limits" in message


def test_a_missing_trajectory_file(tmp_path: Path) -> None:
    message = refused(tmp_path, "track", "--trajectory", str(tmp_path / "none.g2pt"))
    assert "none.g2pt" in message and "cannot read" in message


def test_other_counts(tmp_path: Path) -> None:
    assert "argument --test: 1 is too small: must be ≥ 2" in refused(
        tmp_path, "air", "generalize", "--test", "1", status=2)
    assert "argument --babble-s: 0 is too small: must be > 0" in refused(
        tmp_path, "air", "coverage", "--babble-s", "0", status=2)
    assert "argument --repeats: 0 is too small: must be ≥ 1" in refused(
        tmp_path, "track", "--repeats", "0", status=2)
    assert "--joint-limits: the hip's lower limit 10 must be below its upper limit -10" in refused(
        tmp_path, "air", "coverage", "--joint-limits", "10", "-10", "-110", "10")


def test_the_air_commands_import_neither_torch_nor_matplotlib_to_start() -> None:
    code = ("import sys\nimport host_learner.cli\nhost_learner.cli.build_parser()\n"
            "import host_learner.air.runner, host_learner.air.task_a, host_learner.air.task_b\n"
            "import host_learner.air.tracking, host_learner.air.coverage\n"
            "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=True)
    assert out.stdout.strip() == "[]"



#: (arguments, status, what the one line says): --feedback and --delay-ms, refused by the
#: option's type while parsing (2) or by the settings' rules (1).
FEEDBACK_CASES = [
    (["--feedback", "pi"], 2, "argument --feedback: 'pi': the controller must be pid"),
    (["--feedback", "pid:4,5"], 2, "argument --feedback: 'pid:4,5': pid: takes three gains P,I,D, got 2"),
    (["--feedback", "pid:4,5,0.05,1"], 2, "takes three gains P,I,D, got 4"),
    (["--feedback", "pid:4,five,0.05"], 2, "'pid:4,five,0.05': the gains P,I,D must be numbers"),
    (["--feedback", "pid:51,5,0.05"], 2, "'pid:51,5,0.05': P 51 is outside the protocol's 0..50"),
    (["--feedback", "pid:4,-1,0.05"], 2, "I -1 is outside the protocol's 0..100"),
    (["--feedback", "pid:4,5,nan"], 2, "D nan is outside the protocol's 0..5"),
    (["--feedback", "pid", "--delay-ms", "-5"], 2, "argument --delay-ms: -5 is too small: must be ≥ 0"),
    (["--feedback", "pid", "--delay-ms", "12830"], 1,
     "--delay-ms 12830: is 1001 ticks at 78 Hz, over the protocol's 1000 (at most 12827 ms)"),
    (["--delay-ms", "50"], 1, "--delay-ms 50: delays the feedback: give --feedback too"),
]


@pytest.mark.parametrize(("args", "status", "words"), FEEDBACK_CASES)
@pytest.mark.parametrize("command", [["air", "single"], ["air", "generalize"], ["air", "perturb"],
                                     ["air", "track"], ["track"], ["perturb"]])
def test_feedback_options(tmp_path: Path, command: list[str], args: list[str], status: int,
                          words: str) -> None:
    message = refused(tmp_path, *command, *args, status=status)
    assert words in message
