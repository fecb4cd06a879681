"""The command line as a user meets it: --version, --quiet/--verbose on every command,
flags (not Python argument names) in messages, paths of the wrong kind, a closed pipe,
and one validator of the run options for ``qlqg cosim`` and ``qlqg sweep``."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim_support import built

ROOT = Path(__file__).resolve().parent.parent


def qlqg(*args, timeout=300, **kw):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "qlqg.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=env, **kw)


def _subparsers():
    from qlqg.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_version():
    p = qlqg("--version")
    assert p.returncode == 0 and p.stdout.startswith("qlqg ") and p.stdout.split()[1][0].isdigit()


def test_quiet_and_verbose_on_every_subcommand():
    subs = _subparsers()
    assert {"design", "build", "cosim", "run", "sweep", "bench"} <= set(subs)
    for name, sub in subs.items():
        flags = {s for a in sub._actions for s in a.option_strings}
        assert {"--quiet", "-q", "--verbose", "-v"} <= flags, name
        # the command's own required options (qlqg ssp has some), with placeholder values
        required = [x for a in sub._actions if a.required and a.option_strings
                    for x in (a.option_strings[-1], a.choices[0] if a.choices else "x")]
        assert sub.parse_args(required + ["--quiet"]).quiet
        assert sub.parse_args(required + ["--verbose"]).verbose
        with pytest.raises(SystemExit):        # one or the other
            sub.parse_args(required + ["-q", "-v"])


def test_quiet_prints_nothing_and_verbose_shows_the_traceback(tmp_path):
    p = qlqg("design", "--quiet", "--out", tmp_path / "d.json")
    assert p.returncode == 0 and p.stdout == "" and (tmp_path / "d.json").is_file()
    bad = tmp_path / "bad.json"
    bad.write_text('{"J_L": -1}')
    p = qlqg("design", "--plant", bad, "--out", tmp_path / "e.json")
    assert p.returncode == 1 and "Traceback" not in p.stderr
    p = qlqg("design", "--verbose", "--plant", bad, "--out", tmp_path / "e.json")
    assert p.returncode == 1 and "Traceback" in p.stderr and "J_L" in p.stderr


def test_flag_names_rewrites_api_arguments():
    from qlqg.cli import flag_names

    flags = {"step_size": "--step-size", "stop_time": "--stop-time", "out": "--out"}
    assert (flag_names("not a multiple of step_size=10.0 (stop_time 2)", flags)
            == "not a multiple of --step-size 10.0 (--stop-time 2)")
    assert flag_names("timed out", flags) == "timed out"          # one-word names stay prose
    assert flag_names("my_step_size=1", flags) == "my_step_size=1"


def test_flag_names_keeps_port_names_and_the_fmus_own_words():
    """The loop role / Plant input tau_d is also the dest of --tau-d: a quoted port, the ROLE of
    --map ROLE=PORT and the FMU's log (its variables, not the API's arguments) keep it."""
    from qlqg.cli import flag_names

    flags = {"tau_d": "--tau-d", "step_size": "--step-size"}
    assert flag_names("has no Real input 'tau_d'; name it with --map tau_d=PORT", flags) == \
        "has no Real input 'tau_d'; name it with --map tau_d=PORT"
    assert flag_names("tau_d must be finite, got tau_d=nan; FMU log: [Error] (u = 0.0, tau_d = 0.0, "
                      "h = 0.001)", flags) == \
        "--tau-d must be finite, got --tau-d nan; FMU log: [Error] (u = 0.0, tau_d = 0.0, h = 0.001)"


@pytest.mark.parametrize("h,needle", [("10", "--step-size 10 is longer than --stop-time 2"),
                                      ("0.003", "--step-size 0.003 does not divide --stop-time 2")])
def test_cosim_errors_name_the_flag(tmp_path_factory, tmp_path, h, needle):
    b = built(tmp_path_factory)
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--step-size", h, "--out", tmp_path / "c.csv")
    assert p.returncode == 1 and needle in p.stderr, p.stderr
    assert "step_size" not in p.stderr and "stop_time" not in p.stderr


def test_sweep_uses_the_validator_of_cosim(tmp_path_factory, tmp_path, capsys):
    from qlqg.cli import main

    b = built(tmp_path_factory)
    msgs = []
    for cmd in (["cosim", "--ssp", str(b / "ServoLoop.ssp"), "--out", str(tmp_path / "c.csv")],
                ["sweep", "--build", str(b), "--out", str(tmp_path / "s.csv")]):
        assert main([*cmd, "--step-size", "0.003"]) == 1
        msgs.append(capsys.readouterr().err.split("error:", 1)[1])
    assert msgs[0] == msgs[1] and "--step-size 0.003" in msgs[0]
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "figures").exists()


def test_out_of_the_wrong_kind_names_the_flag(tmp_path):
    from qlqg.cli import main

    a_file = tmp_path / "f.txt"
    a_file.write_text("keep")
    for argv, needle in ((["design", "--out", str(tmp_path)], "is a directory"),
                         (["cosim", "--ssp", "x.ssp", "--out", str(tmp_path)], "is a directory"),
                         (["build", "--out", str(a_file)], "is a file"),
                         (["run", "--out", str(a_file)], "is a file"),
                         (["sweep", "--build", str(a_file)], "is a file"),
                         (["build", "--design", str(tmp_path)], "is a directory"),
                         (["cosim", "--ssp", str(tmp_path)], "is a directory"),
                         (["bench", "--json", str(tmp_path)], "is a directory")):
        p = qlqg(*argv)
        assert p.returncode == 1, argv
        line = p.stderr.strip()
        assert "\n" not in line and needle in line, line
        flag = next(a for a in argv if a.startswith("--") and argv[argv.index(a) + 1] in
                    (str(tmp_path), str(a_file)))
        assert flag in line, line
    assert a_file.read_text() == "keep"


def test_closed_stdout_is_not_an_error(tmp_path):
    """``qlqg design ... | head -1``: no 'Broken pipe' message when the reader has gone."""
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.Popen([sys.executable, "-m", "qlqg.cli", "design", "--out", str(tmp_path / "d.json")],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    p.stdout.close()                      # the reader goes away before the summary is printed
    err = p.stderr.read().decode()
    code = p.wait(timeout=300)
    assert "Broken pipe" not in err and "Traceback" not in err and "Exception ignored" not in err, err
    assert code == 141 and (tmp_path / "d.json").is_file()


def test_failed_cosim_keeps_the_earlier_result(tmp_path_factory, tmp_path):
    b = built(tmp_path_factory)
    out = tmp_path / "c.csv"
    assert qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--stop-time", "0.2", "--out", out).returncode == 0
    before = out.read_bytes(), (tmp_path / "c.meta.json").read_bytes()
    # refused before the run (qlqg cosim checks the system first): nothing written at all
    for bad in (["--ssp", tmp_path / "missing.ssp"],
                ["--controller", b / "Plant.fmu", "--plant", b / "Controller.fmu"]):
        p = qlqg("cosim", *bad, "--stop-time", "0.2", "--out", out)
        assert p.returncode == 1 and "Traceback" not in p.stderr
        assert (out.read_bytes(), (tmp_path / "c.meta.json").read_bytes()) == before
        assert not (tmp_path / "c.partial.meta.json").exists()
    # failing in the middle (a command the compensator refuses at t = 0.1 s): the rows so
    # far go beside the earlier result, which stays
    ref = tmp_path / "ref.csv"
    ref.write_text("time,r\n0,0.01\n0.1,0.01\n0.1,1e300\n0.2,1e300\n")
    p = qlqg("cosim", "--ssp", b / "ServoLoop.ssp", "--reference", ref, "--stop-time", "0.2", "--out", out)
    assert p.returncode == 1 and "Traceback" not in p.stderr and "Controller" in p.stderr
    assert (out.read_bytes(), (tmp_path / "c.meta.json").read_bytes()) == before
    meta = json.loads((tmp_path / "c.partial.meta.json").read_text())
    assert meta["complete"] is False and "fmi2Discard" in meta["error"]
    rows = (tmp_path / "c.partial.csv").read_text().splitlines()
    assert len(rows) - 1 == 101         # t = 0 ... 0.1 s at h = 1 ms


@pytest.mark.parametrize("sig_name, code, word", [("SIGTERM", 143, "terminated"),
                                                   ("SIGINT", 130, "interrupted")])
def test_a_signal_ends_a_command_cleanly(tmp_path_factory, tmp_path, sig_name, code, word):
    """SIGTERM or Ctrl-C in the middle of a co-simulation (in-process pythonfmu FMUs): one line,
    the FMUs' extracted files and the temporaries removed (the finally blocks ran, no
    crash), an earlier result kept."""
    import signal
    import time

    b = built(tmp_path_factory)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "c.csv"
    out.write_text("earlier result\n")
    env = dict(os.environ, MPLBACKEND="Agg", TMPDIR=str(tmp))
    p = subprocess.Popen([sys.executable, "-m", "qlqg.cli", "cosim", "--ssp", str(b / "ServoLoop.ssp"),
                          "--stop-time", "200", "--out", str(out)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list(tmp.glob("qlqg-cosim-*")):
        time.sleep(0.05)                      # the run has started: its FMUs are extracted
    time.sleep(0.5)
    p.send_signal(getattr(signal, sig_name))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert err.strip() == f"qlqg cosim: {word}", err
    assert list(tmp.iterdir()) == [] and out.read_text() == "earlier result\n"
