"""Bad input, as a demanding new user would try it: one clear error, never a traceback.

A table of command lines (run in process, so nothing is compiled before the error)
and of Python API calls. Each case must fail with a one-line ``towjax: error:`` that
names the offending field or option, the documented exit status (2: a bad
configuration, command line or output directory), before any computation, and
leave nothing behind in the output directory it named.
"""

import dataclasses
from pathlib import Path

import jax
import numpy as np
import pytest

import towjax as tj
from towjax.cli import main
from towjax.config import MAX_SEGMENTS, load_config
from towjax.errors import ConfigError
from towjax.solver import NewtonOptions

ROOT = Path(__file__).resolve().parents[1]
SPHERE = ROOT / "examples" / "sphere_tow.toml"
PAPER = ROOT / "examples" / "paper.toml"


def _with(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


#: name -> configuration text (written to ``<name>.toml``) or raw bytes.
CONFIGS = {
    "latin1": SPHERE.read_bytes().replace(b"# A sphere towed", b"# Caf\xe9: a sphere towed"),
    "binary": b"\x7fELF\x02\x01\x01\x00\x00\xff\xfe" * 8,
    "not_toml": "[cable\nlength = 600.0\n",
    "huge_segments": _with(SPHERE.read_text(), "n_segments = 100", "n_segments = "
                           + str(10**30)),
    "too_many_segments": _with(SPHERE.read_text(), "n_segments = 100",
                               f"n_segments = {MAX_SEGMENTS + 1}"),
    "one_segment": _with(SPHERE.read_text(), "n_segments = 100", "n_segments = 1"),
    "float_segments": _with(SPHERE.read_text(), "n_segments = 100", "n_segments = 10.5"),
    "negative_length": _with(SPHERE.read_text(), "length = 600.0", "length = -600.0"),
    "zero_EA": _with(SPHERE.read_text(), "EA = 1.0e7", "EA = 0.0"),
    "string_diameter": _with(SPHERE.read_text(), "diameter = 0.015", 'diameter = "thin"'),
    "nan_mass": _with(SPHERE.read_text(), "mass = 530.0", "mass = nan"),
    "negative_density": _with(SPHERE.read_text(), "density = 1025.0", "density = -1025.0"),
    "zero_dt": _with(SPHERE.read_text(), "dt = 0.1", "dt = 0.0"),
    "odd_t_end": _with(SPHERE.read_text(), "t_end = 400.0", "t_end = 400.05"),
    "tiny_dt": _with(_with(SPHERE.read_text(), "dt = 0.1", "dt = 1e-9"),
                     "output_interval = 1.0", "output_interval = 1.0"),
    "bad_scheme": _with(SPHERE.read_text(), 'scheme = "box"', 'scheme = "euler"'),
    "unknown_key": _with(SPHERE.read_text(), "[water]", "[water]\nsalinity = 35.0"),
    "unknown_section": SPHERE.read_text() + "\n[weather]\nwind = 10.0\n",
    "bad_schedule": _with(SPHERE.read_text(), "[[10.0, 3.14], [20.0, 2.0]]",
                          "[[20.0, 3.14], [10.0, 2.0]]"),
    "bad_interpolation": _with(SPHERE.read_text(), 'interpolation = "linear"',
                               'interpolation = "spline"'),
}


@pytest.fixture(scope="module")
def configs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("configs")
    for name, text in CONFIGS.items():
        path = d / f"{name}.toml"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
    (d / "a_directory.toml").mkdir()
    (d / "existing_file").write_text("keep me\n")
    return d


# (command line with {cfg}/{sphere}/{paper}/{out}/{file} placeholders, field named in the
# message). Exit status 2 for all of them.
CLI_CASES = [
    ("steady {cfg}/latin1.toml", "not UTF-8"),
    ("steady {cfg}/binary.toml", "not UTF-8"),
    ("montecarlo {cfg}/latin1.toml --n 2 --out {out}", "not UTF-8"),
    ("steady {cfg}/not_toml.toml", "not valid TOML"),
    ("steady {cfg}/missing.toml", "no such file"),
    ("steady {cfg}/a_directory.toml", "not a regular file"),
    ("steady {cfg}/huge_segments.toml", "cable.n_segments"),
    ("steady {cfg}/too_many_segments.toml", "cable.n_segments"),
    ("steady {cfg}/one_segment.toml", "cable.n_segments"),
    ("steady {cfg}/float_segments.toml", "cable.n_segments"),
    ("steady {cfg}/negative_length.toml", "cable.length"),
    ("steady {cfg}/zero_EA.toml", "cable.EA"),
    ("steady {cfg}/string_diameter.toml", "cable.diameter"),
    ("steady {cfg}/nan_mass.toml", "body.mass"),
    ("steady {cfg}/negative_density.toml", "water.density"),
    ("run {cfg}/zero_dt.toml --out {out}", "simulation.dt"),
    ("run {cfg}/odd_t_end.toml --out {out}", "simulation.t_end"),
    ("run {cfg}/tiny_dt.toml --out {out}", "TOWJAX_MAX_STEPS"),
    ("run {sphere} --out {out} --t-end 1e12", "TOWJAX_MAX_STEPS"),
    ("run {cfg}/bad_scheme.toml --out {out}", "simulation.scheme"),
    ("steady {cfg}/unknown_key.toml", "water.salinity"),
    ("steady {cfg}/unknown_section.toml", "weather"),
    ("steady {cfg}/bad_schedule.toml", "ship.speed_schedule"),
    ("steady {cfg}/bad_interpolation.toml", "ship.interpolation"),
    ("run {sphere} --out {file}", "--out"),
    ("run {sphere} --out {file}/sub", "--out"),
    ("run {sphere} --out {out} --t-end -5", "t_end"),
    ("run {sphere} --out {out} --gen-alpha 1.5", "--gen-alpha"),
    ("paper --out {out} --segments 0", "--segments"),
    ("paper --out {out} --segments 1", "--segments"),
    (f"paper --out {{out}} --segments {MAX_SEGMENTS + 1}", "--segments"),
    ("paper --out {out} --t-end 0", "--t-end"),
    ("paper --out {out} --t-end nan", "--t-end"),
    ("paper --out {out} --t-end 350", "--t-end"),
    ("paper --out {out} --t-end 450.5", "--t-end"),
    ("paper --out {file}", "--out"),
    ("paper --out {out} --config {paper} --segments 10", "--segments"),
    ("montecarlo {paper} --n 0 --out {out}", "--n"),
    ("calibrate --segments 0", "--segments"),
    ("bem --resolution 2 --out {out}/am.npz", "--resolution"),
    ("tune {paper} --out {file}", "--out"),
    ("montecarlo {paper} --n 2 --chunk 0 --out {out}", "--chunk"),
    ("montecarlo {paper} --n 2 --segments 1 --out {out}", "--segments"),
    ("montecarlo {paper} --n 2 --ship-speed 3 2 --out {out}", "--ship-speed"),
    ("montecarlo {paper} --n 2 --ship-speed 0 2 --out {out}", "--ship-speed"),
    ("montecarlo {paper} --n 2 --param system.terminal.mass=540,520 --out {out}", "--param"),
    ("montecarlo {paper} --n 2 --param mass --out {out}", "--param"),
    ("montecarlo {paper} --n 2 --out {file}", "--out"),
    ("montecarlo {paper} --n 2 --t-end inf --out {out}", "--t-end"),
    ("trim {paper} --depth 1e6", "cable's length"),
    ("trim {paper} --depth -5", "--depth"),
]


@pytest.mark.parametrize("line,field", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_bad_command_line_is_one_clear_error(line, field, configs, tmp_path, capsys):
    out = tmp_path / "out"
    argv = line.format(cfg=configs, sphere=SPHERE, paper=PAPER, out=out,
                       file=configs / "existing_file").split()
    rc = main(argv)
    captured = capsys.readouterr()
    assert rc == 2, (rc, captured.err)
    lines = [x for x in captured.err.splitlines() if x.strip()]
    errors = [x for x in lines if x.startswith("towjax: error:")]
    assert len(errors) == 1, captured.err
    assert field in errors[0], errors[0]
    assert "Traceback" not in captured.err
    assert not out.exists() or not any(out.iterdir()), "files left behind"
    assert (configs / "existing_file").read_text() == "keep me\n"


def test_results_in_the_configs_directory_are_replaced_only_when_asked(tmp_path, capsys):
    """``[output] directory`` of a config may point anywhere: an earlier run's files
    there are kept (exit 2, before any computation) unless ``--force``; where the
    files went is printed."""
    there = tmp_path / "elsewhere"
    there.mkdir()
    (there / "summary.json").write_text("{}\n")
    cfg = tmp_path / "c.toml"
    text = _with(SPHERE.read_text(), "n_segments = 100", "n_segments = 20")
    cfg.write_text(text + f'\n[output]\ndirectory = "{there}"\nplots = false\n')
    assert main(["run", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "output.directory" in err and "--force" in err and "summary.json" in err
    assert (there / "summary.json").read_text() == "{}\n"
    assert main(["run", str(cfg), "--force", "--t-end", "100", "--no-progress",
                 "--netcdf"]) == 0
    err = capsys.readouterr().err
    assert (f"wrote {there.resolve()}/ (timeseries.csv, summary.json, results.npz, "
            "results.nc)") in err
    assert (there / "summary.json").read_text() != "{}\n"
    # NetCDF (the towjax[netcdf] extra): the same results as the .npz, with units, the
    # configuration's text and the run's status as attributes
    xr = pytest.importorskip("xarray")
    from towjax import netcdf

    npz = tj.Results.load(there / "results.npz")
    back = netcdf.read(there / "results.nc")
    for f in dataclasses.fields(tj.Results):
        a, b = getattr(npz, f.name), getattr(back, f.name)
        if isinstance(a, dict):
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), f.name
        else:
            assert np.array_equal(a, b), f.name
    with xr.open_dataset(there / "results.nc") as ds:
        assert ds["tension"].dims == ("time", "node") and ds["tension"].attrs["units"] == "N"
        assert ds["depth"].attrs["units"] == "m" and ds["time"].attrs["units"] == "s"
        assert ds.attrs["config"] == cfg.read_text() and ds.attrs["status"] == 0
        assert ds.attrs["requested_t_end_s"] == 100.0
        np.testing.assert_array_equal(ds["layback"].values, npz.layback)


def test_netcdf_without_the_extra_is_refused_before_computing(tmp_path, capsys, monkeypatch):
    from towjax import netcdf

    monkeypatch.setattr(netcdf, "available", lambda: False)
    out = tmp_path / "out"
    assert main(["run", str(SPHERE), "--out", str(out), "--netcdf"]) == 2
    err = capsys.readouterr().err
    assert "--netcdf" in err and "towjax[netcdf]" in err and "Traceback" not in err
    assert not out.exists()


def test_a_byte_order_mark_is_accepted(tmp_path):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + SPHERE.read_bytes())
    a, b = load_config(bom), load_config(SPHERE)
    leaves_a, tree_a = jax.tree_util.tree_flatten(a.system)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b.system)
    assert tree_a == tree_b
    assert all(np.array_equal(x, y) for x, y in zip(leaves_a, leaves_b, strict=True))
    assert a.settings() == b.settings()


@pytest.mark.parametrize("kw,field", [
    (dict(tol=-1.0), "NewtonOptions.tol"), (dict(tol=float("nan")), "NewtonOptions.tol"),
    (dict(tol=0.0), "NewtonOptions.tol"), (dict(max_iterations=0), "max_iterations"),
    (dict(max_iterations=2.5), "max_iterations"), (dict(refresh_ratio=0.0), "refresh_ratio"),
    (dict(refresh_ratio=1.5), "refresh_ratio")])
def test_newton_options_are_checked(kw, field):
    with pytest.raises(ConfigError, match=field):
        NewtonOptions(**kw)


def test_steady_state_of_another_system_is_refused(sphere50):
    system, steady = sphere50
    other = dataclasses.replace(system, cable=dataclasses.replace(system.cable, n_segments=20))
    with pytest.raises(ConfigError, match="initial.*belongs to another system: this one has "
                                          "20 segments"):
        tj.simulate(other, steady, dt=0.1, t_end=1.0)
    with pytest.raises(ConfigError, match="initial"):
        tj.simulate(system, steady.state, dt=0.1, t_end=1.0)


def test_absurd_run_sizes_are_refused_before_compiling(sphere50):
    system, steady = sphere50
    with pytest.raises(ConfigError, match="dt.*30,000,000,000 steps.*TOWJAX_MAX_STEPS"):
        tj.simulate(system, steady, dt=1e-9, t_end=30.0)
    with pytest.raises(ConfigError, match="output_interval.*GB.*TOWJAX_MAX_OUTPUT_GB"):
        tj.simulate(system, steady, dt=1e-3, t_end=4e4)


def test_inputs_to_a_point_body_are_refused(sphere50):
    system, steady = sphere50
    with pytest.raises(ConfigError, match="controls.*PointBody takes none"):
        tj.simulate(system, steady, dt=0.1, t_end=1.0, inputs=np.array([0.1]))


def test_a_buoyant_body_above_the_surface_is_refused():
    """20 kg displacing 2 m^3: the steady equations have a solution with the body 217 m
    above the sea surface, outside the model (a submerged cable and body)."""
    from conftest import sphere_system

    system = sphere_system(20)
    light = dataclasses.replace(system.terminal, mass=20.0, volume=2.0)
    with pytest.raises(tj.OutOfWaterError, match="the body is above the sea surface"):
        tj.steady_state(dataclasses.replace(system, terminal=light))


def test_a_seabed_above_the_body_is_refused():
    from conftest import sphere_system

    current = tj.PowerLawCurrent(surface_velocity=np.array([0.3, 0.0]), seabed_depth=10.0)
    with pytest.raises(tj.OutOfWaterError, match="below the seabed"):
        tj.steady_state(sphere_system(20, current=current))


def test_loading_an_incomplete_results_file_names_what_is_missing(tmp_path):
    path = tmp_path / "partial.npz"
    np.savez(path, t=np.zeros(2), y=np.zeros((2, 3, 6)))
    with pytest.raises(ValueError, match="not a complete towjax results file.*status"):
        tj.Results.load(path)


def test_csv_files_read_back_exactly(tmp_path):
    """Every number written to CSV round-trips float64 (62/11 was written 5.636364)."""
    from towjax.files import control_surface_csv, write_csv

    rng = np.random.default_rng(1)
    values = np.concatenate([[62.0 / 11.0, 1.0 / 3.0, np.pi * 1e-300, 2.0**60 + 1.0],
                             rng.standard_normal(20) * 10.0 ** rng.integers(-8, 9, 20)])
    write_csv(tmp_path / "a.csv", {"x_m": values, "y_N": -values})
    back = np.loadtxt(tmp_path / "a.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 0], values)
    np.testing.assert_array_equal(back[:, 1], -values)
    z = np.full((19, 19), 62.0 / 11.0) * np.linspace(-1.0, 1.0, 19)[:, None]
    rows = control_surface_csv(z).strip().splitlines()[1:]
    np.testing.assert_array_equal(np.array([[float(v) for v in r.split(",")[1:]] for r in rows]), z)


def test_interrupted_before_any_output_leaves_no_directory(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the steady solve (here: raised by it): exit 130, and the output
    directory the command created is gone again (it would hold nothing)."""

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tj, "steady_state", ctrl_c)
    out = tmp_path / "new" / "out"
    assert main(["run", str(SPHERE), "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    assert main(["run", str(SPHERE), "--out", str(kept)]) == 130
    assert kept.is_dir()  # a directory that was there before stays
