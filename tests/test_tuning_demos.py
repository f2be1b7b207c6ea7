"""The design-study machinery: leaf paths, TOML output, the differentiable
trim, system identification and the ``towjax tune`` command (tiny settings)."""

import dataclasses
import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomllib

from towjax import presets
from towjax.cli import main
from towjax.config import config_from_dict, dump_toml, read_toml
from tuning import paths
from tuning.iterations import REASONS


def test_paths_select_and_assign():
    system = presets.paper(4)
    names = ["terminal.fins[0].chord", "cable.Cdn", "terminal.tow_point"]
    x = paths.select(system, names)
    assert float(x["terminal.fins[0].chord"]) == 0.7 and float(x["cable.Cdn"]) == 1.5
    new = paths.assign(system, {"terminal.fins[0].chord": 0.5, "cable.Cdn": 1.2})
    assert float(new.terminal.fins[0].chord) == 0.5 and float(new.cable.Cdn) == 1.2
    assert float(new.terminal.fins[1].chord) == 0.5 and float(system.terminal.fins[0].chord) == 0.7
    tree = {"system": system, "controller": presets.paper_controller(mode="smooth")}
    assert float(paths.select(tree, ["controller.depth.K_E"])["controller.depth.K_E"]) == 6.0
    # jit-traceable: the objective's parameters are the dict's values
    f = jax.jit(lambda c: paths.assign(system, {"terminal.fins[0].chord": c}).terminal.fins[0]
                .area())
    assert abs(float(f(0.5)) - 0.5 * 2.3) < 1e-12


@pytest.mark.parametrize("path, message", [
    ("terminal.fins[7].chord", "no item 7"), ("cable.colour", "no field 'colour'"),
    ("cable.n_segments", "not a differentiable field"), ("cable..Cdn", "malformed"),
])
def test_paths_errors(path, message):
    system = presets.paper(4)
    with pytest.raises(ValueError, match=message):
        paths.assign(system, {path: 1.0})


def test_paths_shape_mismatch():
    with pytest.raises(ValueError, match="shape"):
        paths.assign(presets.paper(4), {"terminal.tow_point": 1.0})


def test_dump_toml_round_trip(tmp_path):
    data = read_toml("examples/paper.toml")
    from towjax.config import fin_tables

    fins = fin_tables(presets.paper_vehicle())
    fins[0]["chord"] = 0.6
    data["body"]["fin"] = fins
    text = dump_toml(data)
    assert tomllib.loads(text) == data
    cfg = config_from_dict(tomllib.loads(text))
    assert abs(float(cfg.system.terminal.fins[0].chord) - 0.6) < 1e-15


@pytest.mark.slow
def test_trim_traced_matches_trim_and_finite_differences():
    """trim inside jit: the same deflections as at the Python edge; its derivative with
    respect to the main-wing chord (implicit) agrees with central differences."""
    from towjax.trim import trim

    system = presets.paper(10)

    def f(c):
        return trim(paths.assign(system, {"terminal.fins[0].chord": c}), 253.6)[0]

    f_jit = jax.jit(f)
    d_ref, _ = trim(system, 253.6)
    np.testing.assert_allclose(np.asarray(f_jit(0.7)), np.asarray(d_ref), atol=1e-8)
    grad = np.asarray(jax.jit(jax.jacrev(f))(0.7))
    h = 1e-5
    fd = (np.asarray(f_jit(0.7 + h)) - np.asarray(f_jit(0.7 - h))) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-10)
    assert grad[0] < 0  # a larger wing needs less deflection for the same lift


@pytest.mark.slow
def test_system_identification_recovers_parameters_noise_free():
    """Gauss-Newton through the simulator recovers Cdn and V from noise-free outputs."""
    from tuning.system_id import ID_PATHS, Experiment, identify, outputs

    exp = Experiment(n_segments=4, t_end=120.0, output_interval=2.0)
    nominal = paths.select(presets.paper(4), ID_PATHS)
    truth = {"cable.Cdn": nominal["cable.Cdn"] * 1.1,
             "terminal.volume": nominal["terminal.volume"] * 0.99}
    measured = jax.jit(lambda s: outputs(exp.run(s)))(paths.assign(presets.paper(4), truth))
    est, _, res = identify(exp, measured, maxiter=12, progress=False)
    for k in ID_PATHS:
        assert abs(est[k] / float(truth[k]) - 1) < 1e-6, (k, est[k], float(truth[k]))


@pytest.mark.slow
def test_tune_cli_controller_demo(tmp_path):
    """towjax tune on a tiny version of the paper scenario: files, keys, a valid TOML."""
    out = tmp_path / "tune"
    rc = main(["tune", "examples/paper.toml", "--out", str(out), "--segments", "4",
               "--t-end", "330", "--maxiter", "1", "--no-progress"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    paper_keys = {"depth_rms_error_m", "depth_max_error_m", "pitch_max_abs_deg",
                  "delta_main_corr_with_cmd", "time_at_deflection_limit_frac",
                  "newton_max_iterations", "compile_s", "run_s"}
    assert paper_keys <= set(summary["before"]) and paper_keys <= set(summary["after"])
    assert summary["wall_s"] > 0 and len(summary["loss_history"]) >= 1
    assert summary["stop_reason"] in REASONS.values() and summary["skipped_iterations"] == 0
    assert summary["loss_history"][-1] <= summary["loss_history"][0]
    for name in ("tuned.toml", "loss_history.png", "before_after.png"):
        assert (out / name).stat().st_size > 0
    cfg = config_from_dict(read_toml(out / "tuned.toml"))
    assert cfg.loop is not None and cfg.loop.params.mode == "exact"
    np.testing.assert_allclose(float(cfg.loop.params.depth.K_E),
                               summary["gains_after"]["depth_gains"][0], rtol=1e-12)


def test_tune_cli_errors(tmp_path, capsys):
    assert main(["tune", "examples/sphere_tow.toml", "--out", str(tmp_path)]) == 2
    assert "controller" in capsys.readouterr().err
    assert main(["tune", "examples/paper.toml", "--out", str(tmp_path), "--maxiter", "0"]) == 2
    assert "--maxiter" in capsys.readouterr().err
    assert main(["tune", "nonexistent.toml", "--out", str(tmp_path)]) == 2


def test_metrics_against_numpy():
    """towjax.metrics on a hand-made trajectory equals the numpy formulas."""
    from towjax.metrics import depth_rms, metrics
    from towjax.trajectory import Trajectory

    t = jnp.arange(0.0, 11.0)
    rng = np.random.default_rng(1)
    depth = 250 + rng.standard_normal(11)
    pitch = jnp.asarray(0.01 * rng.standard_normal(11))
    y = jnp.zeros((11, 4, 6)).at[:, -1, 0].set(jnp.linspace(1e3, 2e3, 11)).at[:, 0, 0].set(1.0)
    body = jnp.zeros((11, 3)).at[:, 2].set(jnp.asarray(depth))
    traj = Trajectory(t=t, y=y, positions=jnp.zeros((11, 4, 3)), z=jnp.zeros((11, 9)),
                      body_position=body, ship_position=jnp.zeros((11, 3)),
                      deflections=jnp.zeros((11, 2)), depth_command=jnp.full(11, 250.0),
                      pitch_command=jnp.zeros(11), pitch=pitch, roll=jnp.zeros(11), extra={},
                      step_deflections=jnp.zeros((10, 2)),
                      newton_iterations=jnp.ones(10, jnp.int32), newton_residual=jnp.zeros(10),
                      factorizations=jnp.zeros(10, jnp.int32), dt=jnp.asarray(1.0),
                      status=jnp.int32(0), steady_ok=jnp.bool_(True))
    m = metrics(traj, t_from=4.0, limit=0.4, seabed_depth=300.0)
    e = depth[4:] - 250
    assert abs(float(m["depth_rms_error_m"]) - np.sqrt(np.mean(e**2))) < 1e-12
    assert abs(float(m["depth_max_error_m"]) - np.max(np.abs(e))) < 1e-12
    assert abs(float(depth_rms(traj, 4.0)) - np.sqrt(np.mean(e**2) + 1e-12)) < 1e-12
    assert abs(float(m["min_seabed_clearance_m"]) - np.min(300 - depth)) < 1e-12
    assert float(m["top_tension_max_N"]) == 2e3 and not bool(m["failed"])


def test_smooth_max_ignores_large_values_outside_the_window():
    """A sample outside the window far above the in-window max (a transient before the
    metrics start) must not overflow exp: it made the whole tracking cost NaN."""
    from towjax.metrics import smooth_max_abs

    x = jnp.array([80.0, -50.0, 0.3, -0.5, 0.4])
    w = jnp.array([0.0, 0.0, 1.0, 1.0, 1.0])
    v, g = jax.value_and_grad(lambda x: smooth_max_abs(x, w, 50.0))(x)
    # the reference: log-sum-exp of the in-window samples only
    ref = np.log(np.sum(np.exp(50.0 * np.sqrt(np.array([0.3, 0.5, 0.4]) ** 2 + 1e-12)))) / 50
    assert float(v) == pytest.approx(ref, rel=1e-12)
    assert np.all(np.isfinite(np.asarray(g))) and float(g[0]) == float(g[1]) == 0.0


def test_gain_space_bounds_hold_and_round_trip():
    """Log-gains, and the bounded gains inside their interval for any u."""
    import math

    from towjax.errors import ConfigError
    from tuning.controller_tuning import GAIN_BOUNDS, GainSpace, default_bounds

    space = GainSpace.from_dict(GAIN_BOUNDS)
    assert hash(space) == hash(GainSpace.from_dict(dict(GAIN_BOUNDS)))  # jit-static
    x = {"depth.K_D": 5.0, "depth.K_U": math.radians(0.5), "pitch.K_U": math.radians(0.2)}
    u = space.to_u(x)
    assert float(u["depth.K_D"]) == pytest.approx(math.log(5.0), rel=1e-15)
    for k, v in space.from_u(u).items():
        assert float(v) == pytest.approx(x[k], rel=1e-13)
    for far in (-1e3, -30.0, 30.0, 1e3):
        for k, (lo, hi) in GAIN_BOUNDS.items():
            v = float(space.from_u({k: jnp.asarray(far)})[k])
            assert lo <= v <= hi and min(v - lo, hi - v) < 1e-9 * hi
    g = jax.grad(lambda u: space.from_u({"depth.K_U": u})["depth.K_U"])(u["depth.K_U"])
    assert 0.0 < float(g) < math.radians(0.9)
    # a start outside (or on) a bound is moved inside, with a warning naming the gain
    with pytest.warns(UserWarning, match="depth.K_U"):
        x1 = space.start({"depth.K_U": math.radians(1.0), "depth.K_D": 5.0})
    lo, hi = GAIN_BOUNDS["depth.K_U"]
    assert lo < float(x1["depth.K_U"]) < hi and x1["depth.K_D"] == 5.0
    assert float(x1["depth.K_U"]) == pytest.approx(hi * (lo / hi) ** 0.05, rel=1e-12)
    # a start inside but near a bound (tuned gains) is kept; one on the edge is moved
    near = hi * (lo / hi) ** 0.02
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert float(space.start({"depth.K_U": near})["depth.K_U"]) == near
    with pytest.warns(UserWarning, match="depth.K_U"):
        x2 = space.start({"depth.K_U": hi * (lo / hi) ** 0.005})
    assert float(x2["depth.K_U"]) == pytest.approx(float(x1["depth.K_U"]), rel=1e-12)
    with pytest.raises(ConfigError, match="0 < lo < hi"):
        GainSpace.from_dict({"depth.K_U": (1.0, 0.5)}).start({})
    p = presets.paper_controller(mode="smooth")
    assert default_bounds(p) == GAIN_BOUNDS
    assert default_bounds(dataclasses.replace(p, output_form="incremental")) == {}


def test_codesign_requirement_penalty_is_zero_inside_and_bounds_the_rate():
    """The co-design's penalty: zero for tracking inside the requirement with ordinary
    deflection rates (0.3 deg/s: what a small wing needs), the quadratic of the rate's
    relative excess for a limit cycle at the 10 deg/s rate limit (hand-made runs)."""
    import math

    from towjax.trajectory import Trajectory
    from tuning.codesign import Requirement, requirement_penalty

    n = 201
    t = jnp.arange(float(n))
    req = Requirement()

    def run(rate_deg_s):
        # deflections alternating at the given rate (a square wave of one-step ramps)
        k = np.arange(n - 1)
        d = np.deg2rad(7.0 + rate_deg_s * (k % 2))
        step = jnp.asarray(np.stack([d, np.full(n - 1, 0.007)], axis=1))
        return Trajectory(t=t, y=jnp.zeros((n, 4, 6)), positions=jnp.zeros((n, 4, 3)),
                          z=jnp.zeros((n, 9)),
                          body_position=jnp.zeros((n, 3)).at[:, 2].set(250.1),
                          ship_position=jnp.zeros((n, 3)), deflections=step[:1].repeat(n, 0),
                          depth_command=jnp.full(n, 250.0), pitch_command=jnp.zeros(n),
                          pitch=jnp.full(n, math.radians(0.2)), roll=jnp.zeros(n), extra={},
                          step_deflections=step, newton_iterations=jnp.ones(n - 1, jnp.int32),
                          newton_residual=jnp.zeros(n - 1),
                          factorizations=jnp.zeros(n - 1, jnp.int32), dt=jnp.asarray(1.0),
                          status=jnp.int32(0), steady_ok=jnp.bool_(True))

    assert float(requirement_penalty(run(0.3), req, 100.0)) == 0.0
    # the rate's RMS is the step of the square wave (every step a jump of rate * dt)
    rms = math.radians(10.0)
    expected = req.weight * (rms / req.rate_rms - 1.0 + req.margin) ** 2
    assert float(requirement_penalty(run(10.0), req, 100.0)) == pytest.approx(expected,
                                                                               rel=1e-9)


def test_size_wing_brackets_and_bisects_the_smallest_scale(monkeypatch):
    """size_wing's search on a stand-in for the exact run (depth RMS = 0.1 m / area
    factor^4, a trim that fails below 0.5): from a wing that meets it shrinks until a
    run fails, from one that fails it grows until one meets, then bisects to rtol; a
    failed trim counts as failing."""
    import tuning.codesign as cdm
    from towjax.errors import ConvergenceError

    values = {"wing:terminal.fins[0].chord": 0.7, "wing:terminal.fins[0].span": 2.3,
              "gain:depth.K_E": 6.0}
    area0 = 0.7 * 2.3

    def fake(scenario, vals, gains=None):
        f = vals["wing:terminal.fins[0].chord"] * vals["wing:terminal.fins[0].span"] / area0
        assert vals["gain:depth.K_E"] == 6.0  # gains held
        if f < 0.5:
            raise ConvergenceError(0.0, float("inf"), 3, what="trim")
        return {"depth_rms_error_m": 0.1 / f**4, "pitch_max_abs_deg": 0.5,
                "time_at_deflection_limit_frac": 0.0}

    monkeypatch.setattr(cdm, "exact_report", fake)
    sc = cdm.Scenario.paper(n_segments=4, t_end=400.0)
    edge = 0.2 ** 0.25  # depth RMS = 0.5 m
    for start in (1.0, 0.8 * edge):  # meets / fails at the start
        vals = cdm.scaled_wing(sc, values, start)
        out = cdm.size_wing(sc, vals, rtol=0.002, progress=False)
        f = out["factor"] * start
        assert out["met"] and edge <= f <= edge * 1.002 + 1e-12
        assert out["report"]["depth_rms_error_m"] <= 0.5
        assert any(not e["met"] for e in out["evaluations"])
    # nothing meets it within max_steps: reported as not met
    big = cdm.scaled_wing(sc, values, 0.51)
    out = cdm.size_wing(sc, big, max_steps=2, progress=False)
    assert not out["met"]
    # bad settings are refused before any run, naming the argument
    from towjax.errors import ConfigError
    for bad, name in ((dict(shrink=1.0), "shrink"), (dict(rtol=0.0), "rtol"),
                      (dict(max_steps=0), "max_steps")):
        with pytest.raises(ConfigError, match=name):
            cdm.size_wing(sc, values, progress=False, **bad)
