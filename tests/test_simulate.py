"""Exact-delay simulation: closed forms, convergence order, step_info cross-check."""

import control
import numpy as np
import pytest

from piezoctl.simulate import simulate_step, simulate_step_converged, step_metrics

T = 2e-4
PI = control.ss(control.tf([3.82, 4905], [1, 0]))


def test_first_delay_intervals_match_closed_form():
    # loop 600/(s+600) e^{-sT} with PI 3.82 + 4905/s: y = 0 on [0, T]; on (T, 2T] the plant
    # sees u(t-T) = 3.82 + 4905 (t-T) (e = 1 until y moves), so y has a closed form
    r = simulate_step([[600.0]], [[1, 600.0]], [T], PI, 0.001, 1e-5)
    t = r.t
    assert np.all(r.y[0][t <= T + 1e-12] == 0)
    sel = (t > T) & (t <= 2 * T + 1e-12)
    tau = t[sel] - T
    a = 600.0
    exact = 3.82 * (1 - np.exp(-a * tau)) + 4905 * (tau - (1 - np.exp(-a * tau)) / a)
    np.testing.assert_allclose(r.y[0][sel], exact, atol=1e-13)


def test_fourth_order_convergence_and_fractional_delays():
    ys = {dt: simulate_step([[600.0]], [[1, 600.0]], [T], PI, 0.01, dt).y[0][::int(round(
        1e-5 / dt))] for dt in (1e-5, 5e-6, 1e-6)}
    assert np.abs(ys[1e-5] - ys[1e-6]).max() < 1e-8
    # fractional delay (20.5 steps; linear interpolation path): the jump of the delayed control
    # falls inside a step, so the error is first order; it shrinks in proportion to the step
    Tf = 2.05e-4
    ref = simulate_step([[600.0]], [[1, 600.0]], [Tf], PI, 0.01, 5e-7).y[0][::20]  # 410 steps
    e1 = np.abs(simulate_step([[600.0]], [[1, 600.0]], [Tf], PI, 0.01, 1e-5).y[0] - ref).max()
    e2 = np.abs(simulate_step([[600.0]], [[1, 600.0]], [Tf], PI, 0.01, 2e-6).y[0][::5]
                - ref).max()  # 102.5 steps: 5x smaller step, about 5x smaller error
    assert e1 < 0.02 and 0.1 < e2 / e1 < 0.3
    # the refining wrapper picks a step dividing the delay (4th-order path) instead
    r, acc = simulate_step_converged([[600.0]], [[1, 600.0]], [Tf], PI, 0.01, 1e-5)
    assert acc["converged"]
    assert abs(Tf / acc["dt"] - round(Tf / acc["dt"])) < 1e-9


def test_metrics_match_control_step_info():
    r = simulate_step([[600.0]], [[1, 600.0]], [T], PI, 0.02, 1e-5)
    m = step_metrics(r, 0.02)
    info = control.step_info(r.y[0], r.t, SettlingTimeThreshold=0.02, yfinal=1.0)
    assert m.settling_time[0] == pytest.approx(info["SettlingTime"], abs=1e-5)
    assert m.overshoot[0] == pytest.approx(info["Overshoot"], rel=1e-9)
    assert m.peak_control[0] == pytest.approx(np.abs(r.u[0]).max())


def test_step_refinement_reports_accuracy():
    r, acc = simulate_step_converged([[600.0]], [[1, 600.0]], [T], PI, 0.005, 1e-5)
    assert acc["converged"] and acc["difference"] < 5e-4 and acc["halvings"] == 1
