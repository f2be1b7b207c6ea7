"""Dynamic runs: steady start stays put, time-convergence order, a 3-D turn, failures."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import sphere_system

import towjax as tj
from towjax import postprocess


@pytest.mark.parametrize("scheme", [tj.BoxScheme(), tj.GeneralizedAlpha(0.5)],
                         ids=["box", "genalpha"])
def test_steady_start_stays_put(sphere50, scheme):
    system, ss = sphere50
    r = tj.simulate(system, ss, dt=0.1, t_end=300.0, output_interval=10.0, scheme=scheme)
    assert np.max(np.abs(r.depth - r.depth[0])) < 1e-6
    assert np.max(np.abs(r.layback - r.layback[0])) < 1e-6
    assert np.max(np.abs(r.top_tension - r.top_tension[0])) < 1e-6 * r.top_tension[0]
    assert r.status == 0
    # layback: positive astern (equal to the steady summary's), negative ahead
    steady = postprocess.steady_summary(ss, system)
    np.testing.assert_allclose(r.layback[0], steady["layback_m"], rtol=1e-12)
    ahead = r.body_position.copy()
    ahead[:, 0] = 2.0 * r.ship_position[:, 0] - ahead[:, 0]
    np.testing.assert_allclose(dataclasses.replace(r, body_position=ahead).layback, -r.layback)


@pytest.mark.parametrize("scheme", [tj.BoxScheme(), tj.GeneralizedAlpha(0.5)],
                         ids=["box", "genalpha"])
def test_time_convergence_order(scheme):
    """Response to a smooth (cosine) speed change, 3.14 -> 2.5 m/s over 2..12 s:
    the body depth and layback at t = 24 s converge at order ~2 in dt.

    (Tension also carries the ringing of axial modes, c = sqrt(EA/m) ~ 2000 m/s, which
    dt >= 0.1 s does not resolve on 30 m segments; it converges only once dt < ds/c.
    That ringing is what generalized-alpha damps, see test_waves.py.)"""
    ship = tj.ShipMotion(speed_times=jnp.array([2.0, 12.0]), speeds=jnp.array([3.14, 2.5]),
                         shape="cosine")
    system = sphere_system(20, ship=ship)
    ss = tj.steady_state(system)
    opts = tj.solver.NewtonOptions(tol=1e-12, max_iterations=30)
    out = []
    for dt in (0.4, 0.2, 0.1):
        r = tj.simulate(system, ss, dt=dt, t_end=24.0, output_interval=2.0, scheme=scheme,
                        options=opts)
        out.append(np.array([r.depth[-1], r.layback[-1]]))
    out = np.array(out)
    orders = np.log2(np.abs(out[0] - out[1]) / np.abs(out[1] - out[2]))
    assert np.all((orders > 1.8) & (orders < 2.2)), (out, orders)
    # the response is not trivially small
    assert abs(out[-1, 0] - float(ss.state.positions[0, 2])) > 5.0


def test_turning_circle_is_three_dimensional():
    """Ship on a starboard circle of radius 400 m at 3.14 m/s."""
    radius, speed = 400.0, 3.14
    ship = tj.ShipMotion.turn(speed, turn_rate=speed / radius, start=0.0, end=2000.0)
    system = sphere_system(30, ship=ship)
    ss = tj.steady_state(system)
    r = tj.simulate(system, ss, dt=0.5, t_end=1200.0, output_interval=10.0)
    # ship's circle: centre (0, R) for a starboard turn from heading 0 at the origin
    centre = np.array([0.0, radius])
    ship_r = np.hypot(*(r.ship_position[:, :2] - centre).T)
    assert np.allclose(ship_r, radius, rtol=1e-3)
    late = r.t > 800.0
    body_r = np.hypot(*(r.body_position[late, :2] - centre).T)
    assert np.all(body_r < radius - 50.0), body_r  # the body cuts inside the ship's circle
    vp = r.y[late][..., 5]
    assert np.max(np.abs(vp)) > 0.05  # the cable leaves the X-Z plane
    # the body moves more slowly on the smaller circle: less drag, it sinks deeper
    assert np.all(r.depth[late] > r.depth[0] + 5.0)
    assert r.status == 0


def test_nonconvergence_raises_with_time_and_residual(sphere50, monkeypatch):
    system, ss = sphere50
    ship = tj.ShipMotion(speed_times=jnp.array([1.0, 2.0]), speeds=jnp.array([3.14, 2.0]))
    system = tj.TowSystem(system.cable, system.terminal, ship, system.water, system.current)
    opts = tj.solver.NewtonOptions(tol=1e-12, max_iterations=1, reuse_jacobian=False)
    with pytest.raises(tj.ConvergenceError) as err:
        tj.simulate(system, ss, dt=0.1, t_end=5.0, options=opts)
    assert 1.0 < err.value.time <= 2.1 and err.value.residual > 1e-12
    assert "t = " in str(err.value)
    # asked not to raise: flagged, frozen, finite
    r = tj.simulate(system, ss, dt=0.1, t_end=5.0, options=opts, raise_on_failure=False)
    assert r.status != 0 and np.isfinite(r.y).all()
    assert r.failure["time"] == pytest.approx(err.value.time)
    # what was computed: the outputs before the failure, their steps, nothing frozen
    part = r.until_failure()
    assert part.t[-1] < r.failure["time"] <= part.t[-1] + 0.1 + 1e-9
    assert len(part.step_t) == len(part.t) - 1 and part.step_t[-1] == pytest.approx(part.t[-1])
    assert part.y.shape[0] == part.body_position.shape[0] == len(part.t)
    np.testing.assert_array_equal(part.y, r.y[:len(part.t)])
    assert part.summary()["t_end_s"] == part.t[-1]
    assert len(part.timeseries()["t_s"]) == len(part.t)
    assert np.all(np.diff(part.t) > 0)
    # In segments of 10 steps: the same outputs, but the steps after the failing
    # segment are not computed (the state frozen, zero statistics).
    monkeypatch.setattr(tj.simulation, "SEGMENT_STEPS", 10)
    r10 = tj.simulate(system, ss, dt=0.1, t_end=5.0, options=opts, raise_on_failure=False)
    assert r10.status == r.status and r10.failure == r.failure
    np.testing.assert_array_equal(r10.y, r.y)
    np.testing.assert_allclose(r10.t, r.t, rtol=0, atol=1e-12)
    failed_segment_end = 10 * int(np.ceil(r.failure["time"] / 1.0 - 1e-9))
    assert np.all(r10.newton_iterations[failed_segment_end:] == 0)
    assert np.any(r.newton_iterations[failed_segment_end:] > 0)
    # Ctrl-C (here: raised where the progress bar is drawn, after the first segment):
    # RunInterrupted, a KeyboardInterrupt, with the outputs computed until then.

    def ctrl_c(self, k, text=""):
        raise KeyboardInterrupt

    monkeypatch.setattr(tj.progress.ProgressBar, "update", ctrl_c)
    with pytest.raises(tj.RunInterrupted) as stop:
        tj.simulate(system, ss, dt=0.1, t_end=5.0, options=opts, progress=True)
    assert isinstance(stop.value, KeyboardInterrupt)
    got = stop.value.results
    assert got.status == tj.status.INTERRUPTED and stop.value.time == pytest.approx(1.1)
    np.testing.assert_array_equal(got.y, r.y[:11])
    assert len(got.t) == 11 and len(got.step_t) == 10
    with pytest.raises(tj.RunInterrupted):
        got.raise_for_status()


def test_slack_cable_raises_not_nan():
    """A light body and a ship that backs up: the cable goes slack."""
    system = sphere_system(20)
    body = tj.PointBody(mass=60.0, volume=0.05, added_mass_coeff=0.5, drag_coeff=0.5,
                        ref_area=0.2)
    ship = tj.ShipMotion(speed_times=jnp.array([1.0, 3.0]), speeds=jnp.array([3.14, -3.0]))
    system = tj.TowSystem(system.cable, body, ship, system.water, system.current)
    ss = tj.steady_state(system)
    with pytest.raises(tj.SlackCableError) as err:
        tj.simulate(system, ss, dt=0.1, t_end=30.0)
    assert err.value.tension <= 0.0 and err.value.time > 1.0


def test_slack_steady_state_raises():
    """A neutrally buoyant body towed at zero speed pulls on nothing."""
    system = sphere_system(20, ship=tj.ShipMotion.constant(0.0))
    body = tj.PointBody(mass=1025.0 * 0.5, volume=0.5)
    system = tj.TowSystem(system.cable, body, system.ship, system.water, system.current)
    with pytest.raises(tj.SlackCableError):
        tj.steady_state(system)


def test_a_tow_out_of_the_water_is_flagged(sphere50):
    """The step's status check: the cable mirrored to rise from the tow point (its nodes
    and the body above the surface) is OUT_OF_WATER, the steady state itself is OK."""
    from towjax.schemes import BoxScheme
    from towjax.simulation import _finish
    from towjax.status import OUT_OF_WATER

    system, ss = sphere50
    st = ss.state
    dt = jnp.asarray(0.1)

    def status(y):
        _, stats = _finish(BoxScheme(), system, st, dt, system.ship.velocity(dt), y, st.z,
                           jnp.bool_(True))
        return int(stats["status"]), int(stats["node"]), float(stats["min_depth"])

    assert status(st.y)[0] == 0
    code, node, depth = status(st.y.at[:, 4].multiply(-1.0))
    assert code == OUT_OF_WATER and node == -1  # the body is the highest point
    assert depth == pytest.approx(-float(st.positions[0, 2]), rel=1e-3)


def test_ctrl_c_stops_a_run_and_keeps_what_was_computed(tmp_path):
    """SIGINT during ``towjax run`` with the progress bar on: the run stops within a few
    seconds (at the end of a segment), the files hold the outputs computed until then,
    the summary says so, and the exit status is 130."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cfg = (root / "examples" / "sphere_tow.toml").read_text()
    cfg = cfg.replace("n_segments = 100", "n_segments = 20").replace(
        "t_end = 400.0", "t_end = 100000.0")  # a million steps: minutes, not seconds
    (tmp_path / "long.toml").write_text(cfg)
    out = tmp_path / "out"
    # A child of a non-interactive shell may inherit SIGINT ignored: restore Python's
    # handler, as an interactive terminal has it.
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from towjax.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "run", str(tmp_path / "long.toml"),
                             "--out", str(out)], stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())
    lines = []
    for line in proc.stderr:  # off a terminal the bar writes a line per tenth
        lines.append(line)
        if line.startswith("["):
            break
    time.sleep(1.0)
    t_sent = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    rc = proc.wait(timeout=120)
    waited = time.perf_counter() - t_sent
    err = "".join(lines) + rest
    assert rc == 130, err
    assert waited < 10.0, waited
    assert "interrupted" in rest and "Traceback" not in err, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == tj.status.INTERRUPTED
    assert summary["requested_t_end_s"] == 100000.0
    assert 0.0 < summary["t_end_s"] < 100000.0
    res = tj.Results.load(out / "results.npz")
    assert res.t[-1] == summary["t_end_s"] and len(res.t) == int(res.t[-1]) + 1
    # The computed steps only (the last one solved, not padding), all finite.
    assert len(res.step_t) == 10 * (len(res.t) - 1) and res.newton_iterations[-1] >= 1
    assert np.all(np.isfinite(res.y))
    rows = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == len(res.t) and rows[-1, 0] == res.t[-1]
