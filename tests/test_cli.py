"""The command line's failure scheme: one line on stderr, a status per kind, --debug for the traceback."""

import errno
import subprocess
import sys

import pytest

from endolab.cli import main
from endolab.cli.failures import EXIT, exit_status, run_reporting
from endolab.errors import (
    ConvergenceError,
    DataError,
    DegenerateInputError,
    DetectionError,
    DeviceError,
    InputError,
)


@pytest.mark.parametrize(
    "exc, kind",
    [
        (InputError("x"), "input"),
        (DegenerateInputError("x"), "input"),
        (DataError("x"), "data"),
        (DeviceError("x"), "device"),
        (ConvergenceError("x"), "computation"),
        (DetectionError("x"), "computation"),
        (FileNotFoundError(errno.ENOENT, "No such file or directory", "a.json"), "input"),
        (ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused"), "device"),
        (KeyboardInterrupt(), "interrupted"),
        (IndexError("index 0 is out of bounds"), "bug"),
    ],
)
def test_each_kind_of_failure_has_its_status(exc, kind):
    assert exit_status(exc) == EXIT[kind]


def test_a_failure_is_one_line_and_debug_shows_the_traceback(capsys):
    def fail():
        raise InputError("speed must be > 0; got 0")

    assert run_reporting("endolab replay", fail) == EXIT["input"]
    assert capsys.readouterr().err == "endolab replay: error: speed must be > 0; got 0\n"
    with pytest.raises(InputError, match="speed must be"):
        run_reporting("endolab replay", fail, debug=True)

    def bug():
        raise IndexError("boom")

    assert run_reporting("endolab x", bug) == EXIT["bug"]
    err = capsys.readouterr().err
    assert "internal error IndexError: boom" in err and "--debug" in err and err.count("\n") == 1


def test_a_missing_session_is_one_line_in_a_real_process(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "endolab", "replay", str(tmp_path / "no-such-session")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == EXIT["input"], run.stderr
    assert run.stderr.startswith("endolab replay: error: ") and "Traceback" not in run.stderr
    assert run.stderr.count("\n") == 1


def test_version_is_one_line_with_the_distributions_version(capsys, monkeypatch):
    import importlib.metadata

    import endolab
    from endolab.cli import endolab_version

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out == f"endolab {importlib.metadata.version('endolab')}\n"

    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", not_installed)  # a source tree never installed
    assert endolab_version() == endolab.__version__


def test_usage_errors_keep_argparse_status(capsys):
    with pytest.raises(SystemExit) as info:
        main(["replay"])
    assert info.value.code == EXIT["usage"]
    assert main([]) == EXIT["usage"]


@pytest.mark.parametrize(
    "argv",
    [
        ["record", "--emulate", "vega", "--out", "x", "--duration", "-5"],
        ["record", "--emulate", "vega", "--out", "x", "--polls", "0"],
        ["devices", "--timeout", "-1"],
        ["replay", "s", "--speed", "0"],
    ],
)
def test_nonsense_numbers_are_usage_errors_before_anything_is_created(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == EXIT["usage"]
    assert "must be" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_bad_transport_and_scheduler_are_one_line_input_errors(tmp_path, capsys):
    assert main(["emulate", "--device", "vega", "--transport", "tcp:abc"]) == EXIT["input"]
    assert "transport must be 'pty' or 'tcp:PORT'" in capsys.readouterr().err
    assert main(["emulate", "--transport", "tcp:99999"]) == EXIT["input"]
    capsys.readouterr()
    argv = ["study", "run", "pivot-demo", "--fast", "--store", str(tmp_path), "--scheduler", "bogus"]
    assert main(argv) == EXIT["input"]
    assert "could not connect to the Dask scheduler 'bogus'" in capsys.readouterr().err


def test_exporting_an_unknown_camera_is_refused(tmp_path, capsys):
    from endolab.io.session import Recorder

    with Recorder(tmp_path, session_id="s") as rec:
        rec.add_tracker("ndi0", source="test")
    out = tmp_path / "x.seq.mha"
    assert main(["replay", str(tmp_path / "s"), "--cam", "nope", "--export-mha", str(out), "--quiet"]) != 0
    assert not out.exists()


def test_a_closed_pipe_ends_the_command_quietly(tmp_path):
    from endolab.io.session import Recorder

    with Recorder(tmp_path, session_id="s") as rec:
        rec.add_tracker("ndi0", source="test")
    code = "import sys; from endolab.cli import main; sys.exit(main(['verify', sys.argv[1]]))"
    run = subprocess.run(
        f'{sys.executable} -c "{code}" {tmp_path / "s"} | head -c 0',
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert "Broken pipe" not in run.stderr and "Traceback" not in run.stderr, run.stderr


def test_a_replayed_session_can_be_recorded_again(tmp_path):
    from endolab.acquire import EmulatedTrackerSource, ReplayTrackerSource, record_session
    from endolab.io.session import Session

    first = record_session(tmp_path / "a", EmulatedTrackerSource("vega"), n_polls=20)
    again = record_session(tmp_path / "b", ReplayTrackerSource(first.path), n_polls=20)
    assert again.n_polls == 20 and Session(again.path).manifest["devices"]["ndi0"]["source"] == "replay"


def test_record_refuses_a_rom_that_is_not_one_and_tool_with_the_emulator(tmp_path, capsys):
    """D4: a text file given as .rom, and --tool beside --emulate (silently ignored before)."""
    text = tmp_path / "tool.rom"
    text.write_text("not a tool definition\n")
    out = tmp_path / "out"
    args = ["record", "--url", "socket://127.0.0.1:9", "--out", str(out), "--duration", "1"]
    assert main([*args, "--tool", f"scope={text}"]) == 3
    assert "is not an NDI tool definition file (22 bytes beginning b'not'" in capsys.readouterr().err
    assert main([*args, "--tool", f"scope={tmp_path / 'none.rom'}"]) == 3
    assert "cannot read its tool definition file" in capsys.readouterr().err
    emulated = ["record", "--emulate", "vega", "--out", str(out), "--duration", "1", "--tool", "a=x.rom"]
    assert main(emulated) == 3
    assert "--tool loads tool definitions onto a tracker given by --url" in capsys.readouterr().err
    assert not out.exists()
