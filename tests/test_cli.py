"""Every command exists, has --help with an example, and bad input exits 2 with one line."""

import subprocess
import sys

import pytest

from weldsense.cli import COMMANDS, _load, main


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_help_with_an_example(name, capsys):
    mod = _load(name)
    assert mod is not None, f"command module weldsense.cli.{name} is missing"
    with pytest.raises(SystemExit) as exc:
        main([mod.NAME, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "example:" in out
    assert f"weldsense {mod.NAME}" in out


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "weldsense.cli", "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for name in ("demo", "simulate", "process", "calibrate", "live", "report"):
        assert name in r.stdout


def test_missing_session_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["process", str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
