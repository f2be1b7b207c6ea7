"""[controller] and [command] sections of vehicle configurations; ``towjax run`` closed loop.

Parsing tests build no simulation (no compile). One short closed-loop ``towjax run``
(30 segments, 60 s, controller on from t = 0, a 5 m deeper schedule command from
t = 5 s) runs in process and is shared through a module-scoped fixture.
"""

import contextlib
import csv
import io
import json
import math
import re
from pathlib import Path

import jax
import numpy as np
import pytest

from towjax import presets
from towjax.cli import main
from towjax.closed_loop import ControlLoop, SineDepthCommand
from towjax.config import config_from_dict, load_config
from towjax.controller import FuzzyParams, PIDParams
from towjax.errors import ConfigError
from towjax.paper import paper_metrics
from towjax.schedules import Schedule
from tuning import paths
from tuning.controller_tuning import gain_paths_for, gains_for_config

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper.toml"
METRIC_KEYS = ("depth_rms_error_m", "depth_max_error_m", "pitch_max_abs_deg",
               "delta_main_corr_with_cmd", "time_at_deflection_limit_frac",
               "newton_max_iterations")


def _cfg(controller=None, command=None, body=None):
    data = {"body": body or {"type": "vehicle"}, "cable": {"n_segments": 10}}
    if controller is not None:
        data["controller"] = controller
    if command is not None:
        data["command"] = command
    return config_from_dict(data)


def _same(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return (jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
            and all(np.allclose(np.asarray(x), np.asarray(y), rtol=1e-14, atol=0)
                    for x, y in zip(la, lb, strict=True)))


def test_no_section_is_open_loop_and_none_type():
    assert _cfg().loop is None
    assert _cfg({"type": "none"}).loop is None
    assert "controller" not in _cfg().settings()


def test_defaults_are_the_paper_loop():
    loop = _cfg({}).loop
    assert isinstance(loop, ControlLoop) and isinstance(loop.params, FuzzyParams)
    assert _same(loop.params, presets.paper_controller())
    assert loop.start_time == 300.0
    assert loop.commands == SineDepthCommand(253.6, 10.0, 600.0, 300.0, 0.0)


def test_example_is_the_paper_loop():
    cfg = load_config(EXAMPLE)
    ref = presets.paper_loop()
    assert cfg.t_end == 1500.0 and cfg.system.cable.n_segments == 100
    assert _same(cfg.loop.params, ref.params)
    assert cfg.loop.commands == ref.commands and cfg.loop.start_time == ref.start_time
    assert cfg.settings()["controller"]["type"] == "fuzzy"


def test_fuzzy_gains_and_limits_in_rad():
    loop = _cfg({"mode": "smooth", "table": "monotone", "output_form": "incremental",
                 "depth_gains": [2.0, 4.0, 1.5], "pitch_gains": [1.0, 2.0, 0.5],
                 "smoothing": 0.1, "start_s": 50.0, "delta_limit_deg": 20.0,
                 "rate_limit_deg_s": 5.0}).loop
    p = loop.params
    assert (p.mode, p.table, p.output_form, loop.start_time) == (
        "smooth", "monotone", "incremental", 50.0)
    d = math.radians(1.0)
    np.testing.assert_allclose([p.depth.K_E, p.depth.K_D, p.depth.K_U], [2.0, 4.0, 1.5 * d])
    np.testing.assert_allclose([p.pitch.K_E, p.pitch.K_D, p.pitch.K_U],
                               [1.0 / d, 2.0 / d, 0.5 * d])
    np.testing.assert_allclose(p.delta_max, [20 * d] * 2)
    np.testing.assert_allclose(p.delta_min, [-20 * d] * 2)
    np.testing.assert_allclose(p.rate_limit, [5 * d] * 2)
    assert float(p.smoothing) == pytest.approx(0.1)
    assert float(p.depth.K_I) == float(p.pitch.K_I) == 0.0  # the paper's: no integral
    p = _cfg({"integral_gains": [0.1, 0.02]}).loop.params
    np.testing.assert_allclose([p.depth.K_I, p.pitch.K_I], [0.1 * d, 0.02])
    gains = {k: float(paths.select(p, (k,))[k]) for k in gain_paths_for(p)}
    assert len(gains) == 8  # integral gains > 0 are tuned too
    np.testing.assert_allclose(gains_for_config(gains)["integral_gains"], [0.1, 0.02])


def test_pid_gains_in_rad_and_defaults():
    p = _cfg({"type": "pid"}).loop.params
    assert isinstance(p, PIDParams) and _same(p, presets.paper_pid())
    p = _cfg({"type": "pid", "depth": [2.0, 0.1, 1.0], "pitch": [0.5, 0.0, 0.3]}).loop.params
    d = math.radians(1.0)
    np.testing.assert_allclose(p.kp, [2.0 * d, 0.5])
    np.testing.assert_allclose(p.ki, [0.1 * d, 0.0])
    np.testing.assert_allclose(p.kd, [1.0 * d, 0.3])


def test_commands():
    c = _cfg({}, {"h0": 200.0, "amplitude_m": 5.0, "period_s": 100.0, "start_s": 10.0,
                  "pitch_deg": 2.0}).loop.commands
    assert c == SineDepthCommand(200.0, 5.0, 100.0, 10.0, math.radians(2.0))
    s = _cfg({}, {"type": "schedule", "points": [[0, 250, 0], [10, 260, 1.0]]}).loop.commands
    assert isinstance(s, Schedule) and s.shape == "linear"
    np.testing.assert_allclose(s.times, [0.0, 10.0])
    np.testing.assert_allclose(s.values, [[250.0, 0.0], [260.0, math.radians(1.0)]])
    np.testing.assert_allclose(s.at(5.0), [255.0, math.radians(0.5)])


@pytest.mark.parametrize("controller, command, field", [
    ({"depth_gains": [-1.0, 5.0, 1.0]}, None, "controller.depth_gains[0]"),
    ({"pitch_gains": [3.0, 0.0, 0.2]}, None, "controller.pitch_gains[1]"),
    ({"type": "pid", "depth": [6.0, -0.1, 3.0]}, None, "controller.depth[1]"),
    ({"depth_gains": [1.0, 2.0]}, None, "controller.depth_gains"),
    ({"type": "lqr"}, None, "controller.type"),
    ({"table": "inverted"}, None, "controller.table"),
    ({"mode": "fast"}, None, "controller.mode"),
    ({"output_form": "velocity"}, None, "controller.output_form"),
    ({"gain": 1.0}, None, "controller.gain"),
    ({"type": "pid", "depth_gains": [1.0, 1.0, 1.0]}, None, "controller.depth_gains"),
    ({"type": "none", "start_s": 0.0}, None, "controller.start_s"),
    ({"delta_limit_deg": -5.0}, None, "controller.delta_limit_deg"),
    ({"rate_limit_deg_s": 0.0}, None, "controller.rate_limit_deg_s"),
    ({"integral_gains": [0.1, -1.0]}, None, "controller.integral_gains[1]"),
    ({"integral_gains": [0.1]}, None, "controller.integral_gains"),
    ({"output_form": "incremental", "integral_gains": [0.1, 0.0]}, None,
     "controller.integral_gains"),
    ({"start_s": "soon"}, None, "controller.start_s"),
    ({}, {"type": "ramp"}, "command.type"),
    ({}, {"amplitude": 5.0}, "command.amplitude"),
    ({}, {"period_s": 0.0}, "command.period_s"),
    ({}, {"type": "schedule"}, "command.points"),
    ({}, {"type": "schedule", "points": [[0, 250, 0], [0, 260, 0]]}, "command.points"),
    ({}, {"type": "schedule", "points": [[5, 250, 0], [2, 260, 0]]}, "command.points"),
    ({}, {"type": "schedule", "points": [[0, 250]]}, "command.points[0]"),
    ({}, {"type": "schedule", "points": [[0, "deep", 0]]}, "command.points[0][1]"),
    (None, {"type": "sine"}, "command"),
    ({"type": "none"}, {}, "command"),
])
def test_bad_values_name_the_key(controller, command, field):
    with pytest.raises(ConfigError) as e:
        _cfg(controller, command)
    assert e.value.field == field, str(e.value)
    assert field in str(e.value)


def test_controller_needs_a_vehicle():
    with pytest.raises(ConfigError) as e:
        _cfg({}, body={"type": "point"})
    assert e.value.field == "controller"


# ----------------------------------------------------------------------------------------
# A short closed-loop ``towjax run``


def _main(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    text = EXAMPLE.read_text()
    subs = [(r"(?m)^n_segments = 100\b", "n_segments = 30"),
            (r"(?m)^t_end = 1500\.0\b", "t_end = 60.0"),
            (r"(?m)^start_s = 300\.0(\s+# switch-on)", r"start_s = 0.0\1")]
    for pattern, new in subs:
        text, n = re.subn(pattern, new, text)
        assert n == 1, pattern
    head, sep, tail = text.partition("\n[command]\n")
    assert sep
    tail = tail[tail.index("\n[simulation]\n"):]
    text = (head + "\n[command]\ntype = \"schedule\"\n"
            "points = [[0.0, 253.6, 0.0], [5.0, 253.6, 0.0], [6.0, 258.6, 0.0]]\n" + tail)
    d = tmp_path_factory.mktemp("ctl")
    path = d / "step.toml"
    path.write_text(text)
    cfg = load_config(path)
    assert cfg.loop.start_time == 0.0 and isinstance(cfg.loop.commands, Schedule)
    rc, out, err = _main("run", str(path), "--out", str(d / "out"), "--no-progress")
    assert rc == 0, err
    return d / "out", out


def test_run_writes_command_and_metrics(step_run):
    d, out = step_run
    with open(d / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 61
    names = list(rows[0])
    assert names[names.index("depth_m") + 1] == "depth_cmd_m"
    cmd = np.array([float(r["depth_cmd_m"]) for r in rows])
    t = np.array([float(r["t_s"]) for r in rows])
    np.testing.assert_allclose(cmd, np.interp(t, [0, 5, 6], [253.6, 253.6, 258.6]))
    depth = np.array([float(r["depth_m"]) for r in rows])
    dm = np.array([float(r["delta_main_deg"]) for r in rows])
    # The controller acts: the main wing moves away from its trim (less lift: deeper).
    assert np.max(np.abs(dm - 7.0)) > 0.5
    assert depth[-1] > depth[0] + 0.5
    s = json.loads((d / "summary.json").read_text())
    for key in METRIC_KEYS:
        assert key in s, key
    assert s["metrics_from_s"] == 0.0  # the run ends before start + 100 s
    assert s["settings"]["controller"]["type"] == "fuzzy"
    assert s["settings"]["controller"]["start_s"] == 0.0
    assert "depth RMS error" in out


def test_paper_metrics_window_must_hold_samples():
    class R:
        t = np.array([0.0, 1.0])

    with pytest.raises(ValueError, match="400"):
        paper_metrics(R())


def test_paper_config_flags_conflict(tmp_path):
    rc, _, err = _main("paper", "--config", str(EXAMPLE), "--out", str(tmp_path),
                       "--mode", "smooth")
    assert rc == 2 and "--mode" in err


def test_metrics_window():
    from towjax.paper import metrics_window_start

    loop = presets.paper_loop()
    assert metrics_window_start(loop, 1500.0) == 400.0
    assert metrics_window_start(loop, 350.0) == 300.0
    assert metrics_window_start(loop, 20.0) is None


def test_paper_tuned_example_holds_the_controller_demos_gains():
    """examples/paper_tuned.toml is examples/paper.toml with the gains the controller
    demo measured (benchmarks/results/tune_controller.json), to four digits: the
    co-design's documented starting point."""
    tuned = load_config(ROOT / "examples" / "paper_tuned.toml")
    paper = load_config(EXAMPLE)
    demo = json.loads((ROOT / "benchmarks" / "results" / "tune_controller.json").read_text())
    got = gains_for_config(paths.select(tuned.loop.params, gain_paths_for(tuned.loop.params)))
    for loop in ("depth_gains", "pitch_gains"):
        np.testing.assert_allclose(got[loop], demo["gains_after"][loop], rtol=2e-4)
    # everything else as in examples/paper.toml
    assert tuned.inputs == pytest.approx(paper.inputs)
    assert tuned.system.cable.n_segments == paper.system.cable.n_segments
    assert tuned.loop.params.mode == paper.loop.params.mode == "exact"
