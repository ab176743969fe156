import logging
import os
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


def _paths_command(monkeypatch, run=lambda args: 0, *, paths=None, files=None):
    """``profilometry fake IN [--other IN2] [--plot PNG] -o OUT [--dir DIR] [--origin X,Y]`` with PATHS and FILES."""
    mod = types.ModuleType("profilometry_fake_paths")

    def add_arguments(p):
        p.add_argument("source")
        p.add_argument("--other")
        p.add_argument("--plot")
        p.add_argument("--dir")
        p.add_argument("--origin")
        p.add_argument("-o", "--output", required=True)

    mod.add_arguments, mod.run = add_arguments, run
    mod.PATHS = paths or {"inputs": ["source", "other"], "outputs": ["output", "plot"], "output_folders": ["dir"]}
    if files is not None:
        mod.FILES = files
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, ("fake", mod.__name__, "a command of the tests")])


@pytest.mark.parametrize("spelling", ["same", "dotdot", "symlink"])
def test_an_output_that_is_an_input_is_refused_before_run(monkeypatch, capsys, tmp_path, spelling):
    src = tmp_path / "in.h5"
    src.write_text("data")
    out = {"same": src, "dotdot": tmp_path / "sub" / ".." / "in.h5", "symlink": tmp_path / "link.h5"}[spelling]
    (tmp_path / "sub").mkdir()
    if spelling == "symlink":
        out.symlink_to(src)
    ran = []
    _paths_command(monkeypatch, lambda args: ran.append(1) or 0)
    assert main(["fake", str(src), "-o", str(out)]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"profilometry fake: error: -o/--output: {out} is the source input") and not ran
    assert src.read_text() == "data"


@pytest.mark.parametrize("argv,words", [
    (["--plot", "{out}"], "-o/--output and --plot: both write"),
    (["--dir", "{src}"], "--dir: {src} exists and is not a folder"),
    (["--other", "{folder}", "--dir", "{folder}/sub"], "--dir: {folder}/sub is in the --other input folder {folder}"),
    (["--other", "{folder}", "-o", "{folder}/x.h5"], "lies in the --other input folder"),
    (["-o", "{folder}"], "is a folder; give a file name"),
    (["--other", ""], "--other: an empty path"),
])
def test_paths_are_checked_by_the_dispatcher(monkeypatch, capsys, tmp_path, argv, words):
    src, folder = tmp_path / "in.h5", tmp_path / "f"
    src.write_text("data")
    folder.mkdir()
    _paths_command(monkeypatch)
    fmt = {"out": str(tmp_path / "o.h5"), "src": str(src), "folder": str(folder)}
    argv = [a.format(**fmt) for a in argv]
    extra = [] if "-o" in argv else ["-o", fmt["out"]]
    assert main(["fake", str(src), *argv, *extra]) == 2
    assert words.format(**fmt) in capsys.readouterr().err


def test_outputs_are_locked_for_the_whole_command(monkeypatch, capsys, tmp_path):
    out = tmp_path / "o.h5"
    seen = []

    def run(args):
        seen.append((tmp_path / ".o.h5.lock").read_text().strip())
        return 0

    _paths_command(monkeypatch, run)
    (tmp_path / "in.h5").write_text("x")
    assert main(["fake", str(tmp_path / "in.h5"), "-o", str(out)]) == 0
    assert seen == [str(os.getpid())] and not (tmp_path / ".o.h5.lock").exists()


def test_data_errors_name_the_file_they_came_from(monkeypatch, capsys, tmp_path):
    def run(args):
        raise ParameterError("ps", "no profile has a measurable depth")

    _paths_command(monkeypatch, run, files={"ps": "source"})
    (tmp_path / "p.h5").write_text("x")
    assert main(["fake", str(tmp_path / "p.h5"), "-o", str(tmp_path / "o.h5")]) == 2
    assert capsys.readouterr().err.strip() == f"profilometry fake: error: {tmp_path / 'p.h5'}: no profile has a measurable depth"


@pytest.mark.parametrize("value", ["-5,150", "-1e-3", "-.5", "-inf", "-5"])
def test_negative_numbers_and_pairs_are_values(monkeypatch, capsys, tmp_path, value):
    got = []
    _paths_command(monkeypatch, lambda args: got.append(args.origin) or 0)
    (tmp_path / "in.h5").write_text("x")
    assert main(["fake", str(tmp_path / "in.h5"), "--origin", value, "-o", str(tmp_path / "o.h5")]) == 0
    assert got == [value]


def test_a_double_dash_value_is_an_invalid_value_not_an_empty_list(monkeypatch, capsys):
    _fake_command(monkeypatch, lambda args: 0)
    assert main(["fake", "--dx=--"]) == 2
    assert capsys.readouterr().err.strip() == "profilometry fake: error: argument --dx: invalid float value: '--'"


def test_an_os_error_names_the_output_not_its_temporary_file(monkeypatch, capsys, tmp_path):
    from profilometry.core.files import atomic_path

    def run(args):
        with atomic_path(args.output) as tmp:
            raise OSError(28, "No space left on device", str(tmp))

    _paths_command(monkeypatch, run)
    (tmp_path / "in.h5").write_text("x")
    assert main(["fake", str(tmp_path / "in.h5"), "-o", str(tmp_path / "o.h5")]) == 2
    assert capsys.readouterr().err.strip() == f"profilometry fake: error: {tmp_path / 'o.h5'}: No space left on device (nothing written)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.h5"]
