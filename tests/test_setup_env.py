"""tools/setup_env.py, the installer behind `make setup`: what it hands uv from pip's
configuration, and when its stamp says there is nothing to do."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "setup_env.py"
spec = importlib.util.spec_from_file_location("setup_env", TOOL)
assert spec is not None and spec.loader is not None
setup_env = importlib.util.module_from_spec(spec)
spec.loader.exec_module(setup_env)


def test_pip_settings_become_the_uv_flags_of_the_same_meaning() -> None:
    config = ("global.find-links='/opt/wheels'\n"
              "global.extra-index-url='file:///a/simple file:///b/simple'\n"
              ":env:.index-url='https://mirror.example/simple'\n"
              "global.constraint='/etc/pip-constraints.txt'\n"
              "global.cert='/etc/ssl/certs/ca.crt'\n"
              ":env:.default-timeout='180'\n")
    assert setup_env.uv_flags(config) == [
        "--find-links", "/opt/wheels",
        "--index", "file:///a/simple", "--index", "file:///b/simple",
        "--default-index", "https://mirror.example/simple",
        "--constraint", "/etc/pip-constraints.txt",
    ]
    assert setup_env.uv_flags("") == []


def test_the_stamp_counts_only_for_the_same_pyproject_and_constraints(tmp_path: Path) -> None:
    venv = tmp_path / ".venv"
    venv.mkdir()
    assert setup_env.installed_extras(venv) == set()
    stamp = venv / setup_env.STAMP_NAME
    stamp.write_text(json.dumps({"extras": ["host", "sim"], "inputs": setup_env.inputs_hash()}))
    assert setup_env.installed_extras(venv) == {"host", "sim"}
    stamp.write_text(json.dumps({"extras": ["dev"], "inputs": "an older pyproject.toml"}))
    assert setup_env.installed_extras(venv) == set()
    stamp.write_text("not json")
    assert setup_env.installed_extras(venv) == set()


def test_extras_already_installed_need_no_installer(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(setup_env, "ROOT", tmp_path)
    for name in setup_env.INPUTS:
        (tmp_path / name).write_text(f"{name}\n")
    (tmp_path / ".venv").mkdir()
    (tmp_path / ".venv" / setup_env.STAMP_NAME).write_text(
        json.dumps({"extras": ["dev", "host", "sim"], "inputs": setup_env.inputs_hash()}))
    monkeypatch.setattr(setup_env.subprocess, "run", lambda *a, **k: pytest.fail("ran a command"))
    assert setup_env.main([".venv", "host,sim"]) == 0
    assert "up to date" in capsys.readouterr().out
