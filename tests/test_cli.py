"""The command line: JSON-only stdout, exit codes, one-line errors."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "piezoctl", *args], capture_output=True,
                          text=True, timeout=300)


def test_nugap_json_only_on_stdout():
    p = run("nugap", "100/(2s+1)", "100/(2s-1)", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)  # stdout is exactly one JSON document
    assert doc["nugap"] == pytest.approx(200 / 10001, abs=1e-12)
    assert doc["winding_ok"] is True and doc["peak_frequency"] == 0.0


def test_nugap_table_goes_to_stderr():
    p = run("nugap", "1/s", "1/(s+0.1)")
    assert p.returncode == 0 and p.stdout == ""
    assert "0.0995037" in p.stderr


@pytest.mark.parametrize("args, fragment", [
    (("nugap", "100/(2s+1", "1/s"), "column 10"),
    (("nugap", "1/s", "1/(s+%)"), "unexpected character '%'"),
    (("nugap", "1/s"), "spec"),
    (("margin", "1/(s+1)", "exp(+s)"), "prediction"),
])
def test_bad_input_exit_2_no_traceback(args, fragment):
    p = run(*args)
    assert p.returncode == 2
    assert fragment in p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""


def test_traceback_flag_shows_it():
    p = run("--traceback", "nugap", "1/(s", "1/s")
    assert p.returncode != 0 and "Traceback" in p.stderr


def test_margin_json():
    p = run("margin", "exp(-0.0002*s)/((0.005/3)*s+1)", "3.82+4905/s", "-W",
            "(s+628)/(s+0.628)", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["stable"] is True and 0 < doc["b"] < 1 / (1 + 3.82 ** 2) ** 0.5
    assert doc["ws_norm"] > 1  # |W1| >= 1 everywhere: the constraint cannot hold


def test_help_is_fast_and_lists_commands():
    p = run("--help")
    assert p.returncode == 0 and "nugap" in p.stdout and "margin" in p.stdout
