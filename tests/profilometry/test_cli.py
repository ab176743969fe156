import subprocess
import sys

from profilometry.app.cli import main


def test_unknown_command_is_exit_2(capsys):
    assert main(["frobnicate"]) == 2
    err = capsys.readouterr().err
    assert "frobnicate" in err and len(err.strip().splitlines()) == 1


def test_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("calibrate", "extract", "master-curve", "lateral", "model", "dem", "compare", "run", "demo", "acquire"):
        assert name in out


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "profilometry.app.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("profilometry ")
