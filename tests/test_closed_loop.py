"""The closed loop inside the scan: a shortened scenario on a coarse grid."""

import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax import presets
from towjax.closed_loop import ControlLoop


@pytest.fixture(scope="module")
def coarse():
    system = presets.paper(30)
    d = presets.paper_deflections()
    return system, d, tj.steady_state(system, inputs=d)


def test_depth_step_command_settles(coarse):
    """A 5 m deeper command at t = 5 s: the paper-exact controller brings the vehicle
    within 1 m of it by t = 80 s and keeps |pitch| < 2 deg, no limit reached."""
    system, d, ss = coarse
    h0 = float(system.terminal.measure(ss.state.z, ss.state.positions[0])[0])
    cmd = tj.Schedule(times=jnp.array([0.0, 5.0, 5.1]),
                      values=jnp.array([[h0, 0.0], [h0, 0.0], [h0 + 5.0, 0.0]]))
    loop = ControlLoop(presets.paper_controller(), cmd, 0.0)
    r = tj.simulate(system, ss, dt=0.1, t_end=120.0, output_interval=1.0, inputs=d, loop=loop)
    late = r.t >= 80.0
    assert np.max(np.abs(r.depth[late] - (h0 + 5.0))) < 1.0, r.depth[::10]
    assert np.max(np.abs(r.extra["pitch_deg"])) < 2.0
    assert np.max(np.abs(r.extra["delta_main_deg"])) < 24.9
    # the deflection moved the right way first: deeper command -> negative main wing change
    first = np.argmax(np.abs(r.extra["delta_main_deg"] - 7.0) > 1e-9)
    assert r.extra["delta_main_deg"][first] < 7.0


def test_controller_off_before_start_holds_trim(coarse):
    system, d, ss = coarse
    loop = presets.paper_loop()
    r = tj.simulate(system, ss, dt=0.1, t_end=20.0, output_interval=1.0, inputs=d, loop=loop)
    np.testing.assert_allclose(r.extra["delta_main_deg"], 7.0, atol=1e-12)
    np.testing.assert_allclose(r.extra["delta_tail_deg"], 0.4, atol=1e-12)


def test_towjax_paper_command_writes_figures_and_metrics(tmp_path):
    """`towjax paper` on a coarse grid and a short run: all files and metric keys."""
    import json

    from towjax.cli import main

    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--segments", "30", "--t-end", "450",
                 "--no-progress"]) == 0
    for name in ("fig5_depth.png", "fig6_pitch.png", "fig7_main_wing.png",
                 "fig8_tail_wing.png", "paper_figures.png", "timeseries.csv", "summary.json"):
        assert (out / name).stat().st_size > 100, name
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "depth_m", "depth_cmd_m", "pitch_deg", "delta_main_deg",
                "delta_tail_deg", "top_tension_N"):
        assert col in header
    s = json.loads((out / "summary.json").read_text())
    for key in ("depth_rms_error_m", "depth_max_error_m", "pitch_max_abs_deg",
                "delta_main_corr_with_cmd", "time_at_deflection_limit_frac",
                "newton_max_iterations", "compile_s", "run_s"):
        assert key in s
    assert s["depth_rms_error_m"] < 1.0 and s["pitch_max_abs_deg"] < 2.0


def test_paper_scenario_meets_the_papers_claims():
    """The default paper run (N = 100, 1500 s, exact controller, printed table)."""
    from towjax.paper import paper_metrics, run_paper

    res = run_paper()
    m = paper_metrics(res)
    assert m["depth_rms_error_m"] <= 0.5 and m["depth_max_error_m"] <= 1.5
    assert m["pitch_max_abs_deg"] <= 1.0
    assert m["time_at_deflection_limit_frac"] <= 0.05
    assert m["delta_main_corr_with_cmd"] < -0.3  # deeper command -> less lift


@pytest.mark.slow  # one compile of a 600 s closed loop, ~1 min
def test_integral_action_removes_the_steady_error_of_a_current():
    """A following current of 0.2 m/s moves the trim. With integral action the
    positional fuzzy controller (smooth mode, so no quantisation dead band) settles on
    the deflections of the trim solver (an independent Newton solve of the steady
    equations, towjax.trim) at the commanded depth and pitch; without it a steady
    depth error remains, where the fuzzy law's output K_U z(K_E E, 0) equals the
    deflection change the trim solver needs at the depth reached."""
    import dataclasses

    from towjax import controller as ctl
    from towjax.currents import UniformCurrent
    from towjax.trim import trim

    system = dataclasses.replace(presets.paper(12), current=UniformCurrent(
        velocity_xyz=jnp.array([0.2, 0.0, 0.0])))
    d0 = jnp.asarray(presets.paper_deflections())
    depth = 253.6
    expected, _ = trim(system, depth, 0.0, guess=d0)
    cmd = tj.Schedule(times=jnp.array([0.0, 1.0]), values=jnp.array([[depth, 0.0]] * 2))

    def final(integral_gains):
        params = presets.paper_controller(mode="smooth", integral_gains=integral_gains)
        r = tj.solve(tj.Problem(system, dt=0.1, t_end=600.0, output_interval=10.0,
                                inputs=d0, loop=ControlLoop(params, cmd, 0.0)))
        return params, r

    _, r = final((0.004, 0.01))
    assert abs(r.depth[-1] - depth) < 0.01, r.depth
    np.testing.assert_allclose(r.deflections[-1], expected, atol=2e-4)  # rad
    params, r = final((0.0, 0.0))
    error = depth - r.depth[-1]
    assert abs(error) > 0.1  # the positional form alone: a steady depth error
    z = ctl.fuzzy_z(params.depth, params.depth.K_E * error, 0.0, "smooth", params.smoothing)
    law = float(d0[0] + params.depth.K_U * z)
    assert float(r.deflections[-1, 0]) == pytest.approx(law, abs=1e-4)
    held, _ = trim(system, float(r.depth[-1]), float(r.pitch[-1]), guess=d0)
    assert float(r.deflections[-1, 0]) == pytest.approx(float(held[0]), abs=2e-4)
