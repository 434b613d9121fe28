"""Identification: recovery of known parameters, standard errors, delay, real data, CLI, spec."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import lsim

from piezoctl.bimorph import Bimorph, step_input
from piezoctl.data import Experiment, load_experiment
from piezoctl.identify import Structure, fit_experiment, simulate

TRUE = {"k": 430.0, "a1": 52.0, "a0": 2.12e7}
EQ10 = Structure(zeros=(39850.0,))
REAL = "tests/data/yan9a/Model_Vi_Do.dat"


def linear_experiment(delay=2.3e-4, noise=0.0, seed=0, u=None):
    b = Bimorph(k=TRUE["k"], a0=TRUE["a0"], a1=TRUE["a1"], hysteresis=False, creep=False,
                noise=noise, delay=delay)
    u = step_input(0, 20) if u is None else u
    y = b.response(u, seed)
    return Experiment("sim", np.arange(len(u)) / b.fs, u - u[0], y)


def test_simulation_is_exact_for_piecewise_linear_inputs():
    # independent: scipy lsim (first-order hold) on a 10x finer grid where the delayed input's
    # breakpoints fall on grid points
    dt, n = 5e-5, 1500
    t = np.arange(n) * dt
    u = np.cumsum(np.random.default_rng(0).standard_normal(n)) * 0.1
    u[:5] = 0.0  # at rest at the start (see simulate's convention before t = 0)
    num, den = [410.0, 410 * 39850.0], [1.0, 57.5, 2.08e7]
    for t0 in (0.0, 2e-4, 2.3e-4, 0.7 * dt):
        tf = np.arange(n * 10) * dt / 10
        _, yf, _ = lsim((num, den), np.interp(tf - t0, t, u, left=0.0), tf, interp=True)
        y = simulate(num, den, t0, u, dt)
        assert np.abs(y - yf[::10]).max() <= 1e-12 * np.abs(yf).max()


@pytest.mark.parametrize("structure, names", [(EQ10, ["k", "a1", "a0"]),
                                               (Structure(), ["b1", "b0", "a1", "a0"])])
def test_noiseless_recovery_to_a_thousandth(structure, names):
    f = fit_experiment(linear_experiment(), structure)
    truth = dict(TRUE, b1=TRUE["k"], b0=TRUE["k"] * 39850.0, t0=2.3e-4)
    for n in names + ["t0"]:
        assert f.params[n].value == pytest.approx(truth[n], rel=1e-3), n
        assert f.params[n].determined
    assert f.fit_percent > 99.99 and f.dynamics_determined and not f.notes


def test_noisy_recovery_within_standard_errors_and_delay_to_a_fraction_of_a_sample():
    z = []
    for seed in range(4):
        e = linear_experiment(noise=0.01, seed=seed)  # 10 nm sensor noise
        f = fit_experiment(e, EQ10)
        for n, v in TRUE.items():
            z.append((f.params[n].value - v) / f.params[n].se)
        assert abs(f.params["t0"].value - 2.3e-4) < 0.05 * e.dt  # 4.6 samples, exact to 1/20
    z = np.array(z)
    assert np.all(np.abs(z) < 4)       # every estimate within 4 reported standard errors
    assert 0.1 < np.mean(z ** 2) < 3   # and the errors are calibrated (ideal: 1)


def test_real_data_static_gain_determined_dynamics_flagged():
    e = load_experiment(REAL, input_col=0, output_col=4, sample_rate=200, header=False,
                        u_offset="mean", y_offset="mean")
    assert e.n == 8027 and e.dt == pytest.approx(5e-3)
    f = fit_experiment(e)
    assert f.static_gain.determined and not f.dynamics_determined
    for n in ("b1", "b0", "a1", "a0"):
        assert not f.params[n].determined
    assert any("excites frequencies up to" in n for n in f.notes)
    # independent: least-squares slope of y(t) against u(t - t0) with the static model's delay
    x = np.interp(e.t - f.static_delay, e.t, e.u, left=0.0)
    slope = np.polyfit(x, e.y, 1)[0]
    assert f.static_gain.value == pytest.approx(slope, rel=1e-6)


def test_cli_identify_real_file_json(tmp_path):
    r = subprocess.run([sys.executable, "-m", "piezoctl", "identify", REAL, "--no-header",
                        "--sample-rate", "200", "--input-col", "0", "--output-col", "4",
                        "--u-offset", "mean", "--y-offset", "mean", "--out", str(tmp_path),
                        "--json", "--no-plots"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    e = doc["experiments"][0]
    assert e["static_gain"]["determined"] and not e["dynamics_determined"]
    assert (tmp_path / "identify.json").is_file()
    assert (tmp_path / "identify_Model_Vi_Do.csv").is_file()


def test_identify_spec_feeds_the_design_box(tmp_path):
    r = subprocess.run([sys.executable, "-m", "piezoctl", "identify", "specs/paper-identify.yaml",
                        "--out", str(tmp_path), "--json", "--no-plots"], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["box"]) == {"k", "a0", "a1"}
    for e in doc["experiments"]:
        assert e["params"]["t0"]["value"] == pytest.approx(2e-4, abs=5e-6)  # sensor delay
    from piezoctl import pipeline

    ctx = pipeline.open_context("specs/paper-identify.yaml", out=tmp_path)
    box = ctx.problem.box
    for i, n in enumerate(box.names):
        assert [box.lower[i], box.upper[i]] == doc["box"][n]


@pytest.mark.parametrize("signal", ["prbs", "chirp"])
def test_any_input_signal(signal):
    # the output-error fit does not assume steps: PRBS and a 10 Hz - 3 kHz chirp (2 V)
    fs, n = 20000.0, 4000
    t = np.arange(n) / fs
    rng = np.random.default_rng(4)
    if signal == "prbs":
        u = 2.0 * np.repeat(rng.choice([-1.0, 1.0], n // 8), 8)
    else:
        u = 2.0 * np.sin(2 * np.pi * (10 * t + (3000 - 10) / (2 * t[-1]) * t ** 2))
    u[:10] = 0.0
    e = linear_experiment(noise=0.01, seed=2, u=u)
    f = fit_experiment(e, EQ10)
    for n_, v in TRUE.items():
        assert abs(f.params[n_].value - v) < 4 * f.params[n_].se, n_
    assert f.dynamics_determined


def test_units_are_recorded(tmp_path):
    p = tmp_path / "d.csv"
    rows = "".join(f"{i / 20000},{0.0 if i < 20 else 1.0},{0.0 if i < 25 else 0.8}\n"
                   for i in range(200))
    p.write_text("time,u,y\n" + rows)
    e = load_experiment(p, time_col="time", input_col="u", output_col="y",
                        units={"u": "V", "y": "um"})
    f = fit_experiment(e, EQ10)
    assert f.to_dict()["units"] == {"u": "V", "y": "um"}
