"""Configuration files, validation, the ``towjax`` command line and the plots.

JAX compiles once per problem shape (~10 s), so the command-line runs share one
small configuration (20 segments, 30 s) through module-scoped fixtures; only the
``steady --json`` check runs the full example (in a subprocess, as a user would).
"""

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import towjax
from towjax.cli import main
from towjax.config import RunConfig, config_from_dict, load_config
from towjax.errors import ConfigError
from towjax.validation import validate_system

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "sphere_tow.toml"


def _towjax_command() -> list[str]:
    script = Path(sys.executable).parent / "towjax"
    return [str(script)] if script.exists() else [sys.executable, "-m", "towjax.cli"]


def _cli(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([*_towjax_command(), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def _base() -> dict:
    """A small valid configuration as a dict (no JAX compile needed to load it)."""
    return {"cable": {"length": 600.0, "n_segments": 20},
            "simulation": {"dt": 0.1, "t_end": 1.0, "output_interval": 0.5}}


@pytest.fixture(scope="module")
def small_config(tmp_path_factory) -> Path:
    """The example with 20 segments and 30 s."""
    text = EXAMPLE.read_text()
    text, n1 = re.subn(r"(?m)^n_segments = 100\b", "n_segments = 20", text)
    text, n2 = re.subn(r"(?m)^t_end = 400\.0\b", "t_end = 30.0", text)
    assert n1 == n2 == 1
    path = tmp_path_factory.mktemp("config") / "small.toml"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------
# Loading


def test_example_loads_with_exact_numbers():
    cfg = load_config(EXAMPLE)
    assert isinstance(cfg, RunConfig)
    c = cfg.system.cable
    assert (c.length, c.diameter, c.mass_per_length, c.EA) == (600.0, 0.015, 2.5, 1.0e7)
    assert (c.Cdn, c.Cdt, c.Ca_normal, c.Ca_tangential) == (1.5, 0.01, 1.0, 0.0)
    assert c.n_segments == 100 and c.grid_ratio == 1.0
    w = cfg.system.water
    assert (w.density, w.gravity) == (1025.0, 9.81)
    b = cfg.system.terminal
    assert isinstance(b, towjax.PointBody)
    assert b.mass == 530.0 and b.drag_coeff == 0.5 and b.added_mass_coeff == 0.5
    assert b.volume == pytest.approx(4.0 / 3.0 * math.pi * 0.4**3, rel=1e-15)
    assert b.ref_area == pytest.approx(math.pi * 0.4**2, rel=1e-15)
    s = cfg.system.ship
    assert s.shape == "linear"
    np.testing.assert_array_equal(s.speed_times, [10.0, 20.0])
    np.testing.assert_array_equal(s.speeds, [3.14, 2.0])
    np.testing.assert_array_equal(s.headings, [0.0])
    np.testing.assert_array_equal(s.start_position, [0.0, 0.0, 0.0])
    for t, speed in [(0.0, 3.14), (10.0, 3.14), (15.0, 2.57), (20.0, 2.0), (400.0, 2.0)]:
        np.testing.assert_allclose(s.velocity(t), [speed, 0.0, 0.0], rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(cfg.system.current.velocity_xyz, [0.0, 0.0, 0.0])
    assert (cfg.dt, cfg.t_end, cfg.output_interval) == (0.1, 400.0, 1.0)
    assert isinstance(cfg.scheme, towjax.BoxScheme)
    assert cfg.source == str(EXAMPLE)


def test_defaults_are_the_package_defaults():
    cfg = config_from_dict({})
    assert cfg.system.cable == towjax.Cable()
    assert cfg.system.water == towjax.Water()
    assert cfg.system.terminal == towjax.PointBody()
    np.testing.assert_array_equal(cfg.system.ship.speeds, towjax.ShipMotion().speeds)
    assert cfg.newton == towjax.solver.NewtonOptions()
    assert isinstance(cfg.scheme, towjax.BoxScheme)


def test_sphere_diameter_fills_what_is_missing():
    cfg = config_from_dict({"body": {"sphere_diameter": 1.0, "volume": 0.3}})
    assert cfg.system.terminal.volume == 0.3
    assert cfg.system.terminal.ref_area == pytest.approx(math.pi * 0.25)
    with pytest.raises(ConfigError) as e:
        config_from_dict({"body": {"sphere_diameter": 1.0, "volume": 0.3, "ref_area": 0.7}})
    assert e.value.field == "body.sphere_diameter"


def test_anchor_turn_current_and_generalized_alpha():
    cfg = config_from_dict({
        "body": {"type": "anchor", "tension": 500.0, "elevation_deg": 30.0},
        "ship": {"speed": 2.0, "heading_deg": 90.0, "turn_rate_deg_s": 1.0,
                 "turn_start_s": 10.0, "turn_end_s": 40.0, "start_position": [1.0, 2.0, 3.0]},
        "current": {"velocity": [0.5, -0.25, 0.0]},
        "simulation": {"scheme": "generalized_alpha", "rho_inf": 0.3, "newton_tol": 1e-8,
                       "max_newton_iterations": 20},
    })
    a = cfg.system.terminal
    assert isinstance(a, towjax.Anchor)
    assert a.tension == 500.0 and a.elevation == pytest.approx(math.radians(30.0))
    ship = cfg.system.ship
    assert float(ship.heading(25.0)) == pytest.approx(math.radians(105.0))
    assert float(ship.heading(100.0)) == pytest.approx(math.radians(120.0))
    np.testing.assert_allclose(ship.velocity(0.0), [0.0, 2.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(ship.start_position, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cfg.system.current.velocity_xyz, [0.5, -0.25, 0.0])
    assert isinstance(cfg.scheme, towjax.GeneralizedAlpha) and cfg.scheme.rho_inf == 0.3
    assert cfg.newton.tol == 1e-8 and cfg.newton.max_iterations == 20


# ---------------------------------------------------------------------------------------
# Bad input: every case names its field


@pytest.mark.parametrize("section, key, value, field", [
    ("cable", "length", 0.0, "cable.length"),
    ("cable", "length", -600.0, "cable.length"),
    ("cable", "n_segments", 1, "cable.n_segments"),
    ("simulation", "dt", 0.0, "simulation.dt"),
    ("simulation", "dt", -0.1, "simulation.dt"),
    ("cable", "EA", float("nan"), "cable.EA"),
    ("water", "density", float("inf"), "water.density"),
    ("simulation", "t_end", float("inf"), "simulation.t_end"),
    ("body", "mass", -1.0, "body.mass"),
    ("body", "drag_coeff", -0.5, "body.drag_coeff"),
    ("cable", "diameter", -0.015, "cable.diameter"),
    ("cable", "Cdn", -1.0, "cable.Cdn"),
    ("water", "gravity", 0.0, "water.gravity"),
    ("cable", "lenght", 600.0, "cable.lenght"),  # unknown key
    ("simulation", "tend", 10.0, "simulation.tend"),  # unknown key
    ("cable", "length", "600", "cable.length"),  # wrong types
    ("cable", "n_segments", 20.0, "cable.n_segments"),
    ("cable", "length", True, "cable.length"),
    ("simulation", "scheme", "euler", "simulation.scheme"),
    ("simulation", "rho_inf", 0.5, "simulation.rho_inf"),  # box scheme has none
    ("simulation", "output_interval", 0.25, "simulation.output_interval"),
    ("simulation", "t_end", 1.2, "simulation.t_end"),
    ("ship", "start_position", [0.0, 0.0], "ship.start_position"),
    ("ship", "speed_schedule", [[10.0, 3.0], [5.0, 2.0]], "ship.speed_schedule"),
    ("ship", "turn_end_s", 10.0, "ship.turn_end_s"),  # without a turn rate
    ("ship", "interpolation", "cubic", "ship.interpolation"),
    ("current", "velocity", [0.0, float("nan"), 0.0], "current.velocity[1]"),
    ("body", "type", "buoy", "body.type"),
])
def test_bad_values_name_the_field(section, key, value, field):
    d = _base()
    d.setdefault(section, {})[key] = value
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.field == field
    assert field in str(e.value)


def test_unknown_key_lists_allowed_keys():
    d = _base()
    d["cable"]["lenght"] = 1.0
    with pytest.raises(ConfigError, match="allowed keys: length, diameter"):
        config_from_dict(d)


def test_unknown_section():
    d = _base()
    d["vehicle"] = {"mass": 530.0}
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.field == "vehicle"
    assert "unknown section" in str(e.value) and "[cable]" in str(e.value)


def test_section_of_wrong_type():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"cable": 3.0})
    assert e.value.field == "cable"


def test_non_finite_number_in_a_toml_file(tmp_path):
    path = tmp_path / "nan.toml"
    path.write_text("[cable]\nEA = nan\n")
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert e.value.field == "cable.EA"
    path.write_text("[body]\nmass = -inf\n")
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert e.value.field == "body.mass"


def test_missing_and_malformed_files(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="nope.toml"):
        load_config(missing)
    bad = tmp_path / "bad.toml"
    bad.write_text("[cable\nlength = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_replace_revalidates_time_settings():
    cfg = config_from_dict(_base())
    with pytest.raises(ConfigError) as e:
        dataclasses.replace(cfg, t_end=1.25)
    assert e.value.field == "simulation.t_end"


# ---------------------------------------------------------------------------------------
# validate_system on objects


def test_validate_system_objects():
    ok = towjax.TowSystem()
    assert validate_system(ok) is ok
    cases = [
        (towjax.TowSystem(cable=towjax.Cable(length=-1.0)), "cable.length"),
        (towjax.TowSystem(cable=towjax.Cable(n_segments=1)), "cable.n_segments"),
        (towjax.TowSystem(cable=towjax.Cable(grid_ratio=0.0)), "cable.grid_ratio"),
        (towjax.TowSystem(water=towjax.Water(density=float("nan"))), "water.density"),
        (towjax.TowSystem(terminal=towjax.PointBody(volume=-1.0)), "body.volume"),
        (towjax.TowSystem(terminal=towjax.Anchor(tension=0.0)), "body.tension"),
        (towjax.TowSystem(ship=towjax.ShipMotion(speed_times=np.array([0.0, 0.0]),
                                                 speeds=np.array([1.0, 2.0]))),
         "ship.speed_times"),
        (towjax.TowSystem(ship=towjax.ShipMotion(speed_times=np.array([0.0, 1.0]),
                                                 speeds=np.array([1.0]))), "ship.speeds"),
        (towjax.TowSystem(ship=towjax.ShipMotion(headings=np.array([np.inf]))),
         "ship.headings"),
        (towjax.TowSystem(current=towjax.UniformCurrent(np.array([0.0, np.nan, 0.0]))),
         "current.velocity"),
    ]
    for system, field in cases:
        with pytest.raises(ConfigError) as e:
            validate_system(system)
        assert e.value.field == field


def test_validate_system_is_harmless_under_jit():
    system = towjax.TowSystem(cable=towjax.Cable(n_segments=4))

    @jax.jit
    def f(s):
        validate_system(s)
        return s.cable.length * 2.0

    assert float(f(system)) == 1200.0
    assert float(jax.grad(lambda L: f(towjax.TowSystem(
        cable=towjax.Cable(length=L, n_segments=4))))(600.0)) == 2.0


# ---------------------------------------------------------------------------------------
# Command line


def test_cli_steady_json_on_the_example():
    proc = _cli("steady", str(EXAMPLE), "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout
    out = json.loads(lines[0])
    assert isinstance(out, dict)
    for key in ("depth_m", "layback_m", "top_tension_N", "bottom_tension_N", "top_angle_deg",
                "bottom_angle_deg", "n_segments"):
        assert key in out
    assert out["n_segments"] == 100
    assert 200.0 < out["depth_m"] < 350.0
    assert 0.0 < out["layback_m"] < 600.0
    assert math.hypot(out["depth_m"], out["layback_m"]) < 600.0 * (1 + 1e-3)
    assert out["top_tension_N"] > out["bottom_tension_N"] > 0.0
    assert 0.0 < out["top_angle_deg"] < out["bottom_angle_deg"] < 90.0


@pytest.fixture(scope="module")
def steady_table(small_config, tmp_path_factory):
    """``towjax steady`` (table, CSV, PNG) on the small configuration, in process."""
    d = tmp_path_factory.mktemp("steady")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["steady", str(small_config), "--shape-csv", str(d / "shape.csv"),
                   "--png", str(d / "steady.png")])
    return rc, out.getvalue(), err.getvalue(), d


def test_cli_steady_table(steady_table):
    rc, out, err, d = steady_table
    assert rc == 0, err
    for label in ("body depth", "layback", "top tension", "bottom tension", "top angle",
                  "bottom angle", "segments"):
        assert label in out
    assert re.search(r"segments\s+20", out)
    with open(d / "shape.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 21
    assert float(rows[0]["depth_m"]) > 200.0 and float(rows[-1]["depth_m"]) == 0.0
    assert float(rows[-1]["tension_N"]) > float(rows[0]["tension_N"]) > 0.0
    assert (d / "steady.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def run_dir(small_config, tmp_path_factory):
    """``towjax run`` on the small configuration (20 segments, 30 s), in process."""
    d = tmp_path_factory.mktemp("run") / "out"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["run", str(small_config), "--out", str(d), "--no-progress"])
    assert rc == 0, err.getvalue()
    return d, out.getvalue(), err.getvalue()


def test_cli_run_writes_files(run_dir):
    d, out, err = run_dir
    for name in ("timeseries.csv", "summary.json", "results.npz", "time_histories.png",
                 "cable_snapshots.png"):
        assert (d / name).is_file(), name
    assert "final depth" in out
    assert "%" not in err  # --no-progress: no progress bar


def test_cli_run_timeseries(run_dir):
    d, _, _ = run_dir
    with open(d / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("t_s", "depth_m", "layback_m", "top_tension_N", "bottom_tension_N",
                "newton_iterations"):
        assert col in rows[0]
    assert len(rows) == 31
    assert float(rows[-1]["t_s"]) == pytest.approx(30.0)
    # The speed drops from t = 10 s: the body sinks and the layback shrinks.
    assert float(rows[-1]["depth_m"]) > float(rows[0]["depth_m"])
    assert float(rows[-1]["layback_m"]) < float(rows[0]["layback_m"])


def test_cli_run_summary(run_dir):
    d, _, _ = run_dir
    s = json.loads((d / "summary.json").read_text())
    for key in ("t_end_s", "n_steps", "n_segments", "final_depth_m", "final_layback_m",
                "max_top_tension_N", "newton_mean_iterations", "status", "compile_s", "run_s",
                "config", "steady"):
        assert key in s
    assert s["n_steps"] == 300 and s["n_segments"] == 20 and s["status"] == 0
    # compile_s is 0 when an earlier test of the same process compiled the program
    assert s["compile_s"] >= 0.0 and s["run_s"] > 0.0
    assert s["config"].endswith("small.toml")
    for key in ("depth_m", "layback_m", "top_tension_N", "bottom_tension_N"):
        assert key in s["steady"]
    res = towjax.Results.load(d / "results.npz")
    assert res.y.shape == (31, 21, 6)


def test_plotting_functions(run_dir, tmp_path):
    from towjax.plotting import plot_cable_snapshots, plot_time_histories, save_figure

    res = towjax.Results.load(run_dir[0] / "results.npz")
    fig = plot_cable_snapshots(res, times=[0.0, 15.0, 30.0])
    ax = fig.axes[0]
    assert len(ax.get_legend().get_texts()) == 3
    assert ax.yaxis_inverted()  # depth increases downward
    assert ax.get_xlabel().endswith("(m)") and ax.get_ylabel() == "depth (m)"
    path = save_figure(fig, tmp_path / "sub" / "snap.png", close=True)
    assert path.stat().st_size > 1000
    fig = plot_time_histories(res)
    assert len(fig.axes) == 4


def test_pyplot_imported_in_background():
    """The commands that draw start matplotlib's import in a thread; ``pyplot()`` waits
    for it and gives the headless Agg backend (fresh interpreter, no display)."""
    code = (
        "import sys, threading\n"
        "import towjax.plotting as p\n"
        "p.import_in_background(); first = p._IMPORTING; p.import_in_background()\n"
        "assert p._IMPORTING is first and first.name == 'towjax-import-pyplot'\n"
        "assert not first.daemon\n"
        "plt = p.pyplot()\n"
        "assert not first.is_alive() and plt is sys.modules['matplotlib.pyplot']\n"
        "import matplotlib; print(matplotlib.get_backend().lower())\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "agg"


def test_cli_bad_config_exits_cleanly(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[cable]\nlength = -5.0\n")
    proc = _cli("steady", str(bad), "--json")
    assert proc.returncode == 2
    assert "error" in proc.stderr and "cable.length" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    proc = _cli("run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "error" in proc.stderr and "missing.toml" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_failed_steady_state_exits_without_its_background_compile(small_config,
                                                                       tmp_path):
    """A buoyant sphere on a stopped ship: the steady state fails (slack cable) while
    the run's program compiles in the background; the command reports it and exits
    with status 1, not aborted by the compiling thread (towjax.cli.console does not
    wait for it)."""
    text = re.sub(r"(?m)^mass = 530\.0\b", "mass = 200.0", small_config.read_text())
    text = re.sub(r"(?m)^speed_schedule = .*$", "speed_schedule = [[0.0, 0.0]]", text)
    bad = tmp_path / "slack.toml"
    bad.write_text(text)
    env = {**os.environ, "TOWJAX_BACKGROUND_COMPILES": "1", "TOWJAX_CACHE_DIR": "off"}
    proc = subprocess.run([*_towjax_command(), "run", str(bad), "--out", str(tmp_path / "o"),
                           "--no-progress"], capture_output=True, text=True, timeout=300,
                          cwd=ROOT, env=env)
    assert proc.returncode == 1, proc.stderr
    assert "slack" in proc.stderr and "Traceback" not in proc.stderr
    assert "terminate" not in proc.stderr and "Abort" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_cli_in_process_error_and_version(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\ndt = 0.0\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "towjax: error: simulation.dt" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert towjax.__version__ in capsys.readouterr().out


def test_progress_bar_is_live_on_a_terminal_and_a_few_lines_in_a_log():
    import io

    from towjax.progress import ProgressBar

    log = io.StringIO()
    bar = ProgressBar(1000, stream=log)
    for k in range(1, 1001):
        bar.update(k, f"t = {k}")
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 11  # the start, then each tenth
    assert lines[-1].startswith("[" + "#" * 30 + "] 100.0% t = 1000")

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Terminal()
    bar = ProgressBar(1000, stream=tty)
    for k in range(1, 1001):
        bar.update(k)
    frames = tty.getvalue().split("\r")[1:]
    assert len(frames) == 101 and tty.getvalue().endswith("100.0% \n")  # 0 %, each percent


def test_config_reference_describes_every_key_the_reader_accepts():
    """docs/config-reference.md: generated from the reader's own key tables, each key
    described, nothing else, and the committed page up to date."""
    import subprocess
    import sys
    from pathlib import Path

    from towjax import config
    from towjax.config_reference import KEYS, TABLES

    accepted = {(heading, key) for heading, _, keys in TABLES for key in keys}
    assert set(KEYS) == accepted, (set(KEYS) ^ accepted)
    headings = {h.strip("[]").split(".")[0] for h, _, _ in TABLES}
    assert headings == set(config.SECTIONS)
    assert all(unit and meaning for unit, meaning in KEYS.values())
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, str(root / "docs" / "gen_config_reference.py"),
                        "--check"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr


def test_the_import_graph_has_no_circles():
    """towjax's and tuning's modules import one another without circles, function-local
    imports included (docs/architecture.md); the packages' __init__ re-exports aside."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    modules = {}
    for package in ("towjax", "tuning"):
        for path in (root / package).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                deps |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        graph[name] = {d for d in deps if d in modules and d not in (name, "towjax", "tuning")}
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(m, path):
        state[m] = 1
        for d in sorted(graph[m]):
            assert state.get(d) != 1, " -> ".join([*path, m, d])
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_no_module_imports_another_modules_private_names():
    """``from towjax.x import _name`` (or tuning's) only for private modules (``_xla``,
    ``_cache``): a name another module needs is public (docs/architecture.md)."""
    import ast

    root = Path(__file__).resolve().parents[1]
    modules = {".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__")
               for package in ("towjax", "tuning") for p in (root / package).rglob("*.py")}
    found = []
    for package in ("towjax", "tuning"):
        for path in (root / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if (isinstance(node, ast.ImportFrom) and node.module and not node.level
                        and node.module.split(".")[0] in ("towjax", "tuning")):
                    found += [f"{path.relative_to(root)}:{node.lineno} {node.module}.{a.name}"
                              for a in node.names if a.name.startswith("_")
                              and not a.name.endswith("__")  # __version__
                              and f"{node.module}.{a.name}" not in modules]
    assert not found, found


#: The layers of docs/architecture.md, bottom up: a module imports from its own layer and
#: the ones below only (names are module paths or package prefixes).
LAYERS = (
    ("base", ("towjax.errors", "towjax.status", "towjax.checks", "towjax.paths",
              "towjax.progress", "towjax._xla", "towjax._cache", "towjax._executables",
              "towjax._version")),
    ("numerics", ("towjax.linalg", "towjax.solver")),
    ("physics", ("towjax.frames", "towjax.water", "towjax.schedules", "towjax.cable",
                 "towjax.terminals", "towjax.hydrodynamics", "towjax.vehicle",
                 "towjax.controller", "towjax.closed_loop", "towjax.ship", "towjax.currents",
                 "towjax.schemes", "towjax.system", "towjax.presets", "towjax.bem")),
    ("outputs and checks", ("towjax.trajectory", "towjax.files", "towjax.validation")),
    ("pipeline", ("towjax.steady", "towjax.trim", "towjax.simulation", "towjax.problem",
                  "towjax.metrics", "towjax.montecarlo")),
    ("edges and studies", ("towjax.paper", "towjax.config", "towjax.config_reference",
                           "towjax.netcdf", "towjax.plotting", "towjax.postprocess",
                           "towjax.calibration", "tuning")),
    ("command line", ("towjax.cli",)),
)


def test_imports_go_down_the_layers_only():
    """No module imports from a layer above its own (docs/architecture.md's diagram; the
    solver and the block LU are generic numerics below the physics)."""
    import ast

    root = Path(__file__).resolve().parents[1]

    def layer(name: str) -> int:
        if name in ("towjax", "tuning"):  # the public API as a whole: for edges only
            return 5
        for k, (_, members) in enumerate(LAYERS):
            if any(name == m or name.startswith(m + ".") for m in members):
                return k
        raise AssertionError(f"{name} is in no layer of docs/architecture.md")

    upward = []
    for package in ("towjax", "tuning"):
        for path in (root / package).rglob("*.py"):
            name = ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(
                ".__init__")
            if name in ("towjax", "tuning"):  # the packages' re-exports
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                targets = []
                if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    targets = [node.module] if node.module not in ("towjax", "tuning") else [
                        f"{node.module}.{a.name}" for a in node.names]
                elif isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                for t in targets:
                    if t.split(".")[0] in ("towjax", "tuning") and layer(t) > layer(name):
                        upward.append(f"{name} ({LAYERS[layer(name)][0]}) imports {t} "
                                      f"({LAYERS[layer(t)][0]})")
    assert not upward, upward
