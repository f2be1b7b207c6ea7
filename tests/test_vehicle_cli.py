"""Vehicle configurations and the vehicle commands of the ``towjax`` command line.

JAX compiles once per problem shape (~10-25 s each), so the commands run in
process and share their compiles through module-scoped fixtures: ``steady`` and
``trim`` on examples/paper.toml (100 segments) share one, ``run`` and a
Newton-iterating ``trim`` on a 30-segment copy another. Everything else only
parses configurations (no compile).
"""

import contextlib
import csv
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import towjax
from towjax import presets
from towjax.cli import main
from towjax.config import config_from_dict, load_config
from towjax.errors import ConfigError
from towjax.hydrodynamics import lift_slope
from towjax.schedules import Schedule
from towjax.validation import validate_inputs, validate_system

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper.toml"
VEHICLE_COLUMNS = ("pitch_deg", "roll_deg", "yaw_deg", "delta_main_deg", "delta_tail_deg")


def _main(*args: str) -> tuple[int, str, str]:
    """``towjax ARGS`` in process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return rc, out.getvalue(), err.getvalue()


def _one_json(stdout: str) -> dict:
    lines = stdout.strip().splitlines()
    assert len(lines) == 1, stdout
    out = json.loads(lines[0])
    assert isinstance(out, dict)
    return out


def _same_tree(a, b) -> bool:
    """Same PyTree structure (static fields included) and equal leaves."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(np.array_equal(np.asarray(x), np.asarray(y))
                            for x, y in zip(la, lb, strict=True))


def _vehicle(**body) -> dict:
    """A vehicle configuration as a dict (parsing it compiles nothing)."""
    return {"cable": {"n_segments": 20}, "body": {"type": "vehicle", **body}}


FIN = {"name": "wing", "chord": 0.5, "span": 1.5, "position": [0.0, 0.0, 0.0]}


# ---------------------------------------------------------------------------------------
# Configuration


def test_example_is_the_paper_system():
    cfg = load_config(EXAMPLE)
    c = cfg.system.cable
    assert (c.length, c.diameter, c.mass_per_length, c.EA) == (600.0, 0.015, 2.5, 1.0e7)
    assert (c.Cdn, c.Cdt, c.Ca_normal, c.n_segments) == (1.5, 0.01, 1.0, 100)
    assert c.grid_ratio == presets.paper_grid_ratio(100)
    assert (cfg.system.water.density, cfg.system.water.gravity) == (1025.0, 9.81)
    assert _same_tree(cfg.system.terminal, presets.paper_vehicle())
    np.testing.assert_allclose(cfg.system.ship.velocity(0.0), [3.14, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cfg.inputs, presets.paper_deflections(), rtol=1e-15)
    assert (cfg.dt, cfg.t_end, cfg.output_interval) == (0.1, 1500.0, 1.0)
    assert isinstance(cfg.scheme, towjax.BoxScheme)
    assert cfg.settings()["inputs_deg"] == pytest.approx([7.0, 0.4], rel=1e-14)


def test_paper_preset_defaults_and_overrides():
    cfg = config_from_dict(_vehicle())
    assert _same_tree(cfg.system.terminal, presets.paper_vehicle())
    np.testing.assert_allclose(np.degrees(cfg.inputs), [7.0, 0.4], rtol=1e-14)
    assert cfg.system.cable.grid_ratio == presets.paper_grid_ratio(20)
    inertia = [[12.0, 0.0, 0.5], [0.0, 300.0, 0.0], [0.5, 0.0, 290.0]]
    cfg = config_from_dict({"cable": {"n_segments": 20, "grid_ratio": 1.0},
                            "body": {"type": "vehicle", "mass": 600.0, "cg": [0.1, 0.0, 0.04],
                                     "inertia": inertia, "tow_point": [0.4, 0.0, -0.25],
                                     "hull_axial_cd": 0.5},
                            "controls": {"delta_tail_deg": -1.0}})
    v = cfg.system.terminal
    assert v.mass == 600.0 and v.hull_axial_cd == 0.5 and v.hull_length == 2.5
    np.testing.assert_array_equal(v.cg, [0.1, 0.0, 0.04])
    np.testing.assert_array_equal(v.inertia_cg(), inertia)
    np.testing.assert_array_equal(v.tow_point, [0.4, 0.0, -0.25])
    assert _same_tree(v.fins, presets.paper_fins())
    assert cfg.system.cable.grid_ratio == 1.0
    np.testing.assert_allclose(np.degrees(cfg.inputs), [7.0, -1.0], rtol=1e-14)


def test_fins_replace_the_preset_and_preset_none():
    fins = [{"name": "main", "chord": 0.6, "span": 2.0, "position": [0.4, 0.0, 0.0],
             "movable": True, "stall_angle_deg": 15.0, "cd0": 0.02},
            {"name": "tail", "chord": 0.4, "span": 1.2, "position": [-1.0, 0.0, 0.0],
             "movable": True},
            {"name": "fin", "chord": 0.4, "span": 1.0, "position": [-1.0, 0.0, -0.3],
             "orientation": "vertical"}]
    cfg = config_from_dict(_vehicle(fin=fins))
    v = cfg.system.terminal
    assert [f.name for f in v.fins] == ["main", "tail", "fin"]
    assert v.control_names == ("main", "tail")
    assert v.fins[0].stall_angle == pytest.approx(math.radians(15.0))
    default = towjax.Fin(chord=1.0, span=1.0, position=jnp.zeros(3))
    assert v.fins[0].cd0 == 0.02 and v.fins[1].cd0 == default.cd0
    assert v.fins[2].orientation == "vertical" and not v.fins[2].movable
    assert v.mass == 530.0  # the rest of the preset stays

    none = {"preset": "none", "mass": 100.0, "hull_length": 2.0, "hull_diameter": 0.3,
            "tow_point": [0.3, 0.0, -0.2], "fin": fins[:2]}
    cfg = config_from_dict(_vehicle(**none))
    v = cfg.system.terminal
    assert v.volume is None and v.cg is None and v.added_mass is None
    assert float(v.displaced_volume()) > math.pi * 0.15**2 * 2.0  # hull plus fins
    np.testing.assert_array_equal(cfg.inputs, [0.0, 0.0])  # no paper defaults
    for key in ("mass", "hull_length", "hull_diameter", "tow_point", "fin"):
        body = {k: v for k, v in none.items() if k != key}
        with pytest.raises(ConfigError) as e:
            config_from_dict(_vehicle(**body))
        assert e.value.field == f"body.{key}" and "required" in str(e.value)


def test_added_mass_inline_and_from_file(tmp_path):
    m = np.diag([20.0, 600.0, 1500.0, 500.0, 700.0, 450.0])
    m[2, 4] = m[4, 2] = -130.0
    cfg = config_from_dict(_vehicle(added_mass=m.tolist()))
    np.testing.assert_array_equal(cfg.system.terminal.added_mass_matrix(cfg.system.water), m)
    (tmp_path / "data").mkdir()
    np.savez(tmp_path / "data" / "ma.npz", added_mass=2.0 * m)
    config = tmp_path / "veh.toml"
    config.write_text('[body]\ntype = "vehicle"\nadded_mass_file = "data/ma.npz"\n')
    cfg = load_config(config)  # relative to the configuration file, not the cwd
    np.testing.assert_array_equal(cfg.system.terminal.added_mass, 2.0 * m)
    np.savez(tmp_path / "data" / "other.npz", M=m)
    for name, match in (("data/other.npz", "no array"), ("data/none.npz", "no such file")):
        config.write_text(f'[body]\ntype = "vehicle"\nadded_mass_file = "{name}"\n')
        with pytest.raises(ConfigError, match=match) as e:
            load_config(config)
        assert e.value.field == "body.added_mass_file"


def test_controls_schedule():
    cfg = config_from_dict({**_vehicle(), "ship": {"interpolation": "cosine"},
                            "controls": {"schedule": [[0.0, 7.0, 0.4], [10.0, 5.0, 1.0]]}})
    s = cfg.inputs
    assert isinstance(s, Schedule) and s.shape == "cosine"
    np.testing.assert_array_equal(s.times, [0.0, 10.0])
    np.testing.assert_allclose(np.degrees(s.at(5.0)), [6.0, 0.7], rtol=1e-14)
    np.testing.assert_allclose(np.degrees(s.at(20.0)), [5.0, 1.0], rtol=1e-14)
    assert cfg.settings()["inputs_deg"]["times_s"] == [0.0, 10.0]


@pytest.mark.parametrize("body, controls, field", [
    ({"fin": [FIN, {**FIN, "chord": -0.5}]}, None, "body.fin[1].chord"),
    ({"fin": [{**FIN, "span": 0.0}]}, None, "body.fin[0].span"),
    ({"tow_point": [0.5, 0.0, -3.0]}, None, "body.tow_point"),  # 3 m from a 2.5 m hull
    ({"fin": [{**FIN, "chrod": 0.5}]}, None, "body.fin[0].chrod"),  # unknown key
    ({"fin": [{**FIN, "orientation": "diagonal"}]}, None, "body.fin[0].orientation"),
    ({"fin": [FIN, FIN]}, None, "body.fin[1].name"),  # duplicate name
    ({"fin": [{k: v for k, v in FIN.items() if k != "chord"}]}, None, "body.fin[0].chord"),
    ({"fin": [{**FIN, "stall_angle_deg": 0.0}]}, None, "body.fin[0].stall_angle_deg"),
    ({"fin": {"chord": 1.0}}, None, "body.fin"),
    ({"mass": 0.0}, None, "body.mass"),
    ({"hull_length": -2.5}, None, "body.hull_length"),
    ({"hull_diameter": 0.0}, None, "body.hull_diameter"),
    ({"volume": -0.1}, None, "body.volume"),
    ({"cg": [0.0, 0.0]}, None, "body.cg"),
    ({"inertia": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, None, "body.inertia"),
    ({"added_mass": (np.eye(6) + np.eye(6, k=1)).tolist()}, None, "body.added_mass"),
    ({"added_mass": np.eye(5).tolist()}, None, "body.added_mass"),
    ({"added_mass": (-1e4 * np.eye(6)).tolist()}, None, "body.added_mass"),  # M not > 0
    ({"preset": "paper2"}, None, "body.preset"),
    ({"fin": [FIN]}, {"delta_main_deg": 2.0}, "controls"),  # no movable fin
    ({}, {"schedule": [[0.0, 7.0, 0.4], [0.0, 6.0, 0.4]]}, "controls.schedule"),
    ({}, {"schedule": [[0.0, 7.0]]}, "controls.schedule[0]"),
    ({}, {"schedule": [[0.0, 7.0, 0.4]], "delta_main_deg": 7.0}, "controls.delta_main_deg"),
    ({}, {"delta_main": 7.0}, "controls.delta_main"),
])
def test_bad_vehicle_values_name_the_field(body, controls, field):
    d = _vehicle(**body)
    if controls is not None:
        d["controls"] = controls
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.field == field
    assert field in str(e.value)


def test_controls_need_a_vehicle():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"controls": {"delta_main_deg": 7.0}})
    assert e.value.field == "controls"


def test_validate_system_on_vehicle_objects():
    v = presets.paper_vehicle()
    fins = list(v.fins)
    fins[1] = towjax.Fin(chord=-0.5, span=1.6, position=jnp.zeros(3), name="tail_wing",
                         movable=True)
    cases = [
        (towjax.Vehicle(**{**vars(v), "fins": tuple(fins)}), "body.fin[1].chord"),
        (towjax.Vehicle(**{**vars(v), "tow_point": jnp.array([0.0, 0.0, 2.6])}),
         "body.tow_point"),
        (towjax.Vehicle(**{**vars(v), "added_mass": jnp.eye(6).at[0, 1].set(1.0)}),
         "body.added_mass"),
        (towjax.Vehicle(**{**vars(v), "fins": (towjax.Fin(
            chord=0.5, span=1.0, position=jnp.zeros(3), orientation="up"),)}),
         "body.fin[0].orientation"),
        (towjax.Vehicle(**{**vars(v), "mass": -1.0}), "body.mass"),
    ]
    for vehicle, field in cases:
        with pytest.raises(ConfigError) as e:
            validate_system(towjax.TowSystem(terminal=vehicle))
        assert e.value.field == field
    system = presets.paper(10)
    assert validate_system(system) is system
    assert validate_inputs(v, presets.paper_deflections()) is not None
    with pytest.raises(ConfigError) as e:
        validate_inputs(v, jnp.zeros(3))
    assert e.value.field == "controls"


# ---------------------------------------------------------------------------------------
# towjax vehicle


@pytest.fixture(scope="module")
def vehicle_json() -> dict:
    rc, out, err = _main("vehicle", str(EXAMPLE), "--json")
    assert rc == 0, err
    return _one_json(out)


def test_cli_vehicle_json(vehicle_json):
    v = vehicle_json
    for key in ("mass_kg", "displaced_volume_m3", "cg_m", "cb_m", "inertia_kg_m2",
                "added_mass", "rigid_body_mass", "fins", "tow_point_m"):
        assert key in v
    assert v["mass_kg"] == 530.0
    assert v["displaced_volume_m3"] == pytest.approx(presets.CALIBRATED["volume"], rel=1e-12)
    assert v["cg_m"] == pytest.approx([presets.CALIBRATED["cg_x"], 0.0, 0.05], abs=1e-12)
    assert v["cb_m"] == [0.0, 0.0, 0.0] and v["tow_point_m"] == [0.5, 0.0, -0.3]
    assert v["dof_order"] == ["surge", "sway", "heave", "roll", "pitch", "yaw"]
    m_a, m_rb = np.array(v["added_mass"]), np.array(v["rigid_body_mass"])
    assert m_a.shape == m_rb.shape == (6, 6)
    np.testing.assert_array_equal(m_rb[:3, :3], 530.0 * np.eye(3))
    total = m_rb + m_a
    np.testing.assert_allclose(total, total.T, rtol=0, atol=1e-9 * np.abs(total).max())
    assert np.linalg.eigvalsh(total).min() > 0.0
    assert np.array(v["inertia_kg_m2"]).shape == (3, 3)
    fins = {f["name"]: f for f in v["fins"]}
    assert list(fins) == ["main_wing", "tail_wing", "vertical_tail"]
    for name, chord, span in (("main_wing", 0.7, 2.3), ("tail_wing", 0.5, 1.6),
                              ("vertical_tail", 0.5, 1.4)):
        f = fins[name]
        assert f["area_m2"] == pytest.approx(chord * span, rel=1e-14)
        assert f["aspect_ratio"] == pytest.approx(span / chord, rel=1e-14)
        assert f["lift_slope_per_rad"] == pytest.approx(float(lift_slope(span / chord)),
                                                        rel=1e-14)
    assert v["control_names"] == ["main_wing", "tail_wing"]


def test_cli_vehicle_table():
    rc, out, err = _main("vehicle", str(EXAMPLE))
    assert rc == 0, err
    for text in ("mass", "displaced volume", "centre of gravity", "inertia", "added mass",
                 "rigid-body mass", "main_wing", "vertical_tail", "CL_a"):
        assert text in out


# ---------------------------------------------------------------------------------------
# towjax steady and trim on the example (100 segments, one compile)


@pytest.fixture(scope="module")
def steady_json() -> dict:
    rc, out, err = _main("steady", str(EXAMPLE), "--json")
    assert rc == 0, err
    return _one_json(out)


def test_cli_steady_vehicle(steady_json):
    s = steady_json
    assert s["depth_m"] == pytest.approx(presets.PAPER_DEPTH, abs=0.2)
    assert s["depth_m"] == pytest.approx(s["body_position_m"][2], abs=1e-12)
    assert abs(s["pitch_deg"]) <= 0.1
    assert abs(s["roll_deg"]) <= 1e-6
    assert s["delta_main_deg"] == pytest.approx(7.0, abs=1e-12)
    assert s["delta_tail_deg"] == pytest.approx(0.4, abs=1e-12)
    assert s["top_tension_N"] > s["bottom_tension_N"] > 0.0
    assert s["n_segments"] == 100


def test_cli_trim_example(steady_json):
    rc, out, err = _main("trim", str(EXAMPLE), "--depth", "253.6", "--json")
    assert rc == 0, err
    t = _one_json(out)
    assert t["delta_main_deg"] == pytest.approx(7.0, abs=0.05)
    assert t["delta_tail_deg"] == pytest.approx(0.4, abs=0.05)
    assert t["depth_m"] == pytest.approx(253.6, abs=1e-3)
    assert abs(t["pitch_deg"]) < 1e-4
    assert t["control_names"] == ["main_wing", "tail_wing"]


# ---------------------------------------------------------------------------------------
# A 30-segment copy: towjax run, and trim with Newton iterations


@pytest.fixture(scope="module")
def small_config(tmp_path_factory) -> Path:
    text = EXAMPLE.read_text()
    text, n1 = re.subn(r"(?m)^n_segments = 100\b", "n_segments = 30", text)
    text, n2 = re.subn(r"(?m)^t_end = 1500\.0\b", "t_end = 20.0", text)
    assert n1 == n2 == 1
    path = tmp_path_factory.mktemp("vehicle") / "paper30.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def run_dir(small_config, tmp_path_factory):
    d = tmp_path_factory.mktemp("vehicle_run") / "out"
    rc, out, err = _main("run", str(small_config), "--out", str(d), "--no-progress")
    assert rc == 0, err
    return d, out


def test_cli_run_vehicle_columns(run_dir):
    d, out = run_dir
    with open(d / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 21
    for col in VEHICLE_COLUMNS:
        assert col in rows[0], col
    assert all(float(r["delta_main_deg"]) == pytest.approx(7.0, abs=1e-9) for r in rows)
    assert all(float(r["delta_tail_deg"]) == pytest.approx(0.4, abs=1e-9) for r in rows)
    # A steady start with fixed deflections stays (nearly) steady.
    assert max(abs(float(r["pitch_deg"])) for r in rows) < 0.1
    assert abs(float(rows[-1]["depth_m"]) - float(rows[0]["depth_m"])) < 0.1
    s = json.loads((d / "summary.json").read_text())
    for col in VEHICLE_COLUMNS:
        assert f"final_{col}" in s and f"max_abs_{col}" in s
        assert col in s["steady"]
    assert s["status"] == 0 and s["n_segments"] == 30
    assert s["settings"]["inputs_deg"] == pytest.approx([7.0, 0.4])
    assert "final pitch" in out and "final deflection main" in out
    assert (d / "time_histories.png").stat().st_size > 1000
    res = towjax.Results.load(d / "results.npz")
    assert set(VEHICLE_COLUMNS) <= set(res.extra)


def test_cli_trim_newton_from_a_guess(run_dir, small_config):
    rc, out, err = _main("trim", str(small_config), "--depth", "253.6", "--guess-deg", "6.0",
                         "0.2", "--json")
    assert rc == 0, err
    t = _one_json(out)
    assert t["delta_main_deg"] == pytest.approx(7.0, abs=0.05)
    assert t["delta_tail_deg"] == pytest.approx(0.4, abs=0.05)
    assert t["depth_m"] == pytest.approx(253.6, abs=1e-3)
    assert abs(t["pitch_deg"]) < 1e-4


# ---------------------------------------------------------------------------------------
# Errors on the command line: exit 2 naming the field, no traceback


def _bad_copy(tmp_path: Path, body_extra: str) -> Path:
    text = EXAMPLE.read_text().replace('preset = "paper"', 'preset = "paper"\n' + body_extra)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


FIN_TOML = ('[[body.fin]]\nname = "main_wing"\nchord = 0.7\nspan = 2.3\n'
            "position = [0.5, 0.0, 0.0]\nmovable = true\n")


@pytest.mark.parametrize("command", ["steady", "vehicle", "trim", "run"])
@pytest.mark.parametrize("extra, field", [
    (FIN_TOML.replace("chord = 0.7", "chord = -0.7"), "body.fin[0].chord"),
    ("tow_point = [0.5, 0.0, -4.0]", "body.tow_point"),
    (FIN_TOML.replace("span = 2.3", "span = 2.3\nsweep_deg = 10.0"), "body.fin[0].sweep_deg"),
])
def test_cli_bad_vehicle_exits_2(tmp_path, command, extra, field):
    path = _bad_copy(tmp_path, extra)
    args = {"steady": ["--json"], "vehicle": ["--json"], "trim": ["--depth", "250"],
            "run": ["--out", str(tmp_path / "o")]}[command]
    rc, out, err = _main(command, str(path), *args)
    assert rc == 2
    assert f"towjax: error: {field}" in err
    assert out == ""


def test_cli_vehicle_errors_in_a_subprocess(tmp_path):
    script = Path(sys.executable).parent / "towjax"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "towjax.cli"]
    path = _bad_copy(tmp_path, "tow_point = [3.0, 0.0, 0.0]")
    proc = subprocess.run([*cmd, "vehicle", str(path), "--json"], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2
    assert "body.tow_point" in proc.stderr and "hull length" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_cli_vehicle_commands_need_a_vehicle(tmp_path):
    point = ROOT / "examples" / "sphere_tow.toml"
    for args in (["vehicle", str(point)], ["trim", str(point), "--depth", "250"]):
        rc, out, err = _main(*args)
        assert rc == 2 and "body.type" in err and out == ""
    for bad in (["--depth", "-5"], ["--depth", "nan"], ["--depth", "250", "--pitch-deg", "inf"]):
        rc, _, err = _main("trim", str(EXAMPLE), *bad)
        assert rc == 2 and "--" in err and "Traceback" not in err
