"""Measurement files: formats, columns by name or index, and every bad-data error."""

import subprocess
import sys

import numpy as np
import pytest

from piezoctl.data import load_experiment
from piezoctl.errors import DataError

GOOD = "time,u,y\n" + "".join(f"{i * 1e-3},{1.0 if i > 10 else 0.0},{0.5 * i}\n"
                              for i in range(100))


def write(tmp_path, text, name="d.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_header_names_and_offsets(tmp_path):
    e = load_experiment(write(tmp_path, GOOD), time_col="time", input_col="u", output_col="y")
    assert e.n == 100 and e.dt == pytest.approx(1e-3)
    assert e.u_offset == 0.0 and e.y[0] == 0.0 and e.y[-1] == pytest.approx(49.5)


def test_tsv_without_header_and_sample_rate(tmp_path):
    text = "".join(f"{i % 7}\t{2 * (i % 7)}\n" for i in range(60))
    e = load_experiment(write(tmp_path, text, "d.tsv"), input_col=0, output_col=1,
                        sample_rate=200)
    assert e.dt == pytest.approx(1 / 200) and e.n == 60
    np.testing.assert_allclose(e.y, 2 * e.u)


@pytest.mark.parametrize("mutate, kwargs, fragment", [
    (lambda t: t, {"input_col": "volts"}, "no column named 'volts'"),
    (lambda t: t, {"output_col": 9}, "out of range"),
    (lambda t: t.replace("0.0,5.0", "0.0,abc", 1), {}, ":12: column 2 (output): 'abc' is not a "
                                                        "number"),
    (lambda t: t.replace("0.0,5.0", "0.0,nan", 1), {}, ":12: column 2 (output): 'nan' is not a "
                                                        "finite"),
    (lambda t: t.replace("0.011,", "0.009,", 1), {}, ":13: time does not increase"),
    (lambda t: "\n".join(t.splitlines()[:20]), {}, "only 19 samples"),
    (lambda t: t.replace(",1.0,", ",0.0,"), {}, "input (column 1) is constant"),
    (lambda t: "time,u,y\n" + "".join(f"{i},{i % 2},3\n" for i in range(60)), {},
     "output (column 2) is constant"),
    (lambda t: t.replace("0.05,1.0,25.0\n", "0.05,1.0\n"), {}, ":52: missing column 2"),
])
def test_bad_data_errors_name_file_and_line(tmp_path, mutate, kwargs, fragment):
    p = write(tmp_path, mutate(GOOD))
    args = {"time_col": "time", "input_col": "u", "output_col": "y", **kwargs}
    with pytest.raises(DataError) as ei:
        load_experiment(p, **args)
    assert str(p) in str(ei.value) and fragment in str(ei.value)


def test_cli_bad_data_exit_2(tmp_path):
    p = write(tmp_path, GOOD.replace("0.0,5.0", "0.0,abc", 1))
    r = subprocess.run([sys.executable, "-m", "piezoctl", "identify", str(p), "--time-col",
                        "time", "--input-col", "u", "--output-col", "y"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and "is not a number" in r.stderr and "Traceback" not in r.stderr
