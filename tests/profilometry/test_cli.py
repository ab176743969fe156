import logging
import pickle
import subprocess
import sys
import types

import pytest

from profilometry.app import cli
from profilometry.app.cli import main
from profilometry.core.errors import ParameterError, reword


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


def _fake_command(monkeypatch, run, *, flags=None):
    """Register ``profilometry fake --dx DX --origin X,Y`` running ``run(args)``."""
    mod = types.ModuleType("profilometry_fake_command")

    def add_arguments(p):
        p.add_argument("--dx", type=float)
        p.add_argument("--origin")
        p.add_argument("--threads", type=int)

    mod.add_arguments, mod.run = add_arguments, run
    if flags is not None:
        mod.FLAGS = flags
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, ("fake", mod.__name__, "a command of the tests")])


def test_library_logging_is_one_line_each_on_stderr_and_quiet_silences_it(monkeypatch, capsys):
    def run(args):
        logging.getLogger("profilometry.somewhere").info("[exp] step ...")
        logging.getLogger("calibration.driver").warning("a.png: no board found; skipped")
        logging.getLogger("models.x").debug("not shown")
        logging.getLogger("models.x").error("shown even with --quiet")
        return 0

    _fake_command(monkeypatch, run)
    before = {name: list(logging.getLogger(name).handlers) for name in cli.LOGGERS}
    assert main(["fake"]) == 0
    assert capsys.readouterr().err.splitlines() == ["[exp] step ...", "profilometry fake: warning: a.png: no board found; skipped",
                                                    "profilometry fake: error: shown even with --quiet"]
    assert main(["fake", "--quiet"]) == 0
    assert capsys.readouterr().err.splitlines() == ["profilometry fake: error: shown even with --quiet"]
    # the handler lives as long as the command
    assert {name: list(logging.getLogger(name).handlers) for name in cli.LOGGERS} == before


@pytest.mark.parametrize("param,line", [
    ("dx", "--dx: must be positive, got 0"),           # the option's dest
    ("dx_mm", "--dx: must be positive, got 0"),        # the same without its unit suffix
    ("origin_xy", "--origin: must be positive, got 0"),  # the module's FLAGS
    ("chunk", "chunk: must be positive, got 0"),       # no option sets it: the parameter's name
])
def test_parameter_errors_are_named_by_the_option(monkeypatch, capsys, param, line):
    def run(args):
        raise ParameterError(param, "must be positive, got 0")

    _fake_command(monkeypatch, run, flags={"origin_xy": "--origin"})
    assert main(["fake", "--dx", "0"]) == 2
    assert capsys.readouterr().err.splitlines() == [f"profilometry fake: error: {line}"]


def test_an_error_named_below_keeps_its_words(monkeypatch, capsys):
    def run(args):
        raise reword(ParameterError("dx", "must be positive"), {"dx": "e.toml: [video] dx_mm = 0"})

    _fake_command(monkeypatch, run)
    assert main(["fake"]) == 2
    assert capsys.readouterr().err.splitlines() == ["profilometry fake: error: e.toml: [video] dx_mm = 0: must be positive"]


def test_a_reworded_parameter_error_survives_a_process_pool():
    e = reword(ParameterError("dx", "must be positive"), {"dx": "--dx"})
    f = pickle.loads(pickle.dumps(e))
    assert type(f) is ParameterError and (str(f), f.param, f.problem) == ("--dx: must be positive", "dx", "must be positive")
