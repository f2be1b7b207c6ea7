"""Current models (towjax.currents): profiles, the Gauss-Markov generator, sinusoids,
validation, configuration and the physics of a towed sphere in a current.

The physics checks use the sphere tow of examples/sphere_tow.toml with 10-20
segments (compiles are shared: one cable size and current type per group).
"""

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax.config import config_from_dict, load_config
from towjax.currents import (
    GaussMarkovCurrent,
    LinearShearCurrent,
    PowerLawCurrent,
    SinusoidalCurrent,
    SumCurrent,
    TabulatedCurrent,
    UniformCurrent,
    gauss_markov_path,
    profile_factor,
)
from towjax.errors import ConfigError
from towjax.ship import Heave, HeavingShip, WaypointPath
from towjax.validation import validate_current

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import sphere_system  # noqa: E402


def _at(z: float) -> jax.Array:
    return jnp.array([12.0, -3.0, z])


# ---------------------------------------------------------------------------------------
# Depth profiles against hand-computed values


def test_uniform_current_unchanged():
    c = UniformCurrent(jnp.array([0.3, -0.1, 0.05]))
    np.testing.assert_array_equal(c.velocity(_at(100.0), 5.0), [0.3, -0.1, 0.05])
    np.testing.assert_array_equal(UniformCurrent().velocity(_at(1.0), 0.0), [0.0, 0.0, 0.0])


def test_linear_shear_profile():
    c = LinearShearCurrent(jnp.array([0.5, -0.2]), jnp.array([-0.01, 0.002]), depth_limit=40.0)
    for z, want in [(10.0, [0.4, -0.18]), (40.0, [0.1, -0.12]), (100.0, [0.1, -0.12]),
                    (-5.0, [0.5, -0.2]), (0.0, [0.5, -0.2])]:
        np.testing.assert_allclose(c.velocity(_at(z), 3.0), [*want, 0.0], atol=1e-15)
    unlimited = LinearShearCurrent(jnp.array([0.5, 0.0]), jnp.array([0.001, 0.0]))
    np.testing.assert_allclose(unlimited.velocity(_at(1000.0), 0.0), [1.5, 0.0, 0.0])


def test_power_law_profile():
    c = PowerLawCurrent(jnp.array([1.0, 0.5]), seabed_depth=200.0, exponent=7.0)
    f = 0.5 ** (1.0 / 7.0)  # (H - z) / H = 1/2 at z = 100 m
    np.testing.assert_allclose(c.velocity(_at(100.0), 0.0), [f, 0.5 * f, 0.0], rtol=1e-14)
    f4 = 0.25 ** (1.0 / 7.0)
    np.testing.assert_allclose(c.velocity(_at(150.0), 0.0), [f4, 0.5 * f4, 0.0], rtol=1e-14)
    np.testing.assert_array_equal(c.velocity(_at(200.0), 0.0), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(c.velocity(_at(250.0), 0.0), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(c.velocity(_at(-3.0), 0.0), [1.0, 0.5, 0.0])
    # derivative in depth: finite everywhere (safe branch at the seabed)
    dudz = jax.grad(lambda z: c.velocity(_at(z), 0.0)[0])
    assert float(dudz(200.0)) == 0.0
    assert float(dudz(100.0)) == pytest.approx(-f / (7.0 * 100.0), rel=1e-12)
    # differentiable in its parameters: d/dp 0.5^(1/p) = 0.5^(1/p) ln(0.5) (-1/p^2)
    g = jax.grad(lambda p: PowerLawCurrent(jnp.array([1.0, 0.0]), 200.0, p)
                 .velocity(_at(100.0), 0.0)[0])(7.0)
    assert float(g) == pytest.approx(f * math.log(0.5) * (-1.0 / 49.0), rel=1e-12)


def test_tabulated_profile_interpolates_linearly_and_holds_outside():
    c = TabulatedCurrent(jnp.array([0.0, 50.0, 150.0]),
                         jnp.array([[1.0, 0.0], [0.5, 0.5], [0.0, 0.0]]))
    for z, want in [(25.0, [0.75, 0.25]), (100.0, [0.25, 0.25]), (50.0, [0.5, 0.5]),
                    (-10.0, [1.0, 0.0]), (300.0, [0.0, 0.0]), (0.0, [1.0, 0.0])]:
        np.testing.assert_allclose(c.velocity(_at(z), 7.0), [*want, 0.0], atol=1e-15)
    single = TabulatedCurrent(jnp.array([10.0]), jnp.array([[0.2, 0.1]]))
    np.testing.assert_allclose(single.velocity(_at(500.0), 0.0), [0.2, 0.1, 0.0])


def test_profile_factor_and_sum():
    shear = LinearShearCurrent(jnp.array([2.0, 0.0]), jnp.array([-0.01, 0.0]))
    assert float(profile_factor(shear, 50.0)) == pytest.approx(0.75)
    assert float(profile_factor(shear, 300.0)) == pytest.approx(-0.5)  # reversed flow
    assert float(profile_factor(None, 50.0)) == 1.0
    assert float(profile_factor(UniformCurrent(jnp.array([1.0, 1.0, 0.0])), 80.0)) == 1.0
    assert float(profile_factor(LinearShearCurrent(), 10.0)) == 0.0  # no surface current
    total = SumCurrent((UniformCurrent(jnp.array([0.1, 0.0, 0.0])), shear))
    np.testing.assert_allclose(total.velocity(_at(50.0), 0.0), [1.6, 0.0, 0.0])


def test_sinusoidal_against_the_formula():
    amp = jnp.array([[0.3, 0.1], [0.0, -0.2]])
    periods, phases = jnp.array([44712.0, 600.0]), jnp.array([0.2, -1.0])
    base = UniformCurrent(jnp.array([0.05, 0.0, 0.0]))
    profile = PowerLawCurrent(jnp.array([1.0, 0.0]), 400.0, 7.0)
    c = SinusoidalCurrent(amp, periods, phases, base=base, profile=profile)
    for t, z in [(0.0, 0.0), (123.4, 100.0), (9000.0, 350.0)]:
        osc = sum(np.asarray(amp[i]) * math.cos(2 * math.pi * t / float(periods[i])
                                                + float(phases[i])) for i in range(2))
        f = ((400.0 - z) / 400.0) ** (1 / 7)
        want = np.array([*(f * osc), 0.0]) + [0.05, 0.0, 0.0]
        np.testing.assert_allclose(c.velocity(_at(z), t), want, rtol=1e-13, atol=1e-15)
    plain = SinusoidalCurrent(jnp.array([[0.5, 0.0]]), jnp.array([100.0]), jnp.array([0.0]))
    np.testing.assert_allclose(plain.velocity(_at(10.0), 25.0), [0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(plain.velocity(_at(10.0), 50.0), [-0.5, 0.0, 0.0], atol=1e-15)


# ---------------------------------------------------------------------------------------
# Gauss-Markov generator


def _ar1_checks(x: np.ndarray, mean: float, sigma: float, tau: float, h: float) -> None:
    """Sample mean, variance and autocorrelation of independent stationary AR(1)
    realisations (rows of ``x``, n points in all) against the analytic values, each
    within 4 standard errors. For x_{k+1} - m = phi (x_k - m) + e, phi = exp(-h/tau):

    - std of the sample mean: sigma sqrt((1 + phi) / (n (1 - phi)));
    - std of the sample variance about the known mean:
      sigma^2 sqrt(2 (1 + phi^2) / (n (1 - phi^2)));
    - std of the lag-k autocorrelation (Bartlett):
      sqrt(((1 + phi^2)(1 - phi^2k) / (1 - phi^2) - 2 k phi^2k) / n);
    - the correlation time -h / ln r_1 then has std tau^2 / (h phi) std(r_1).
    """
    n = x.size
    phi = math.exp(-h / tau)
    se_mean = sigma * math.sqrt((1 + phi) / (n * (1 - phi)))
    assert abs(x.mean() - mean) < 4 * se_mean, (x.mean(), mean, se_mean)
    d = x - mean
    var = float(np.mean(d * d))
    se_var = sigma**2 * math.sqrt(2 * (1 + phi**2) / (n * (1 - phi**2)))
    assert abs(var - sigma**2) < 4 * se_var, (var, sigma**2, se_var)
    for k in (1, int(round(tau / h))):
        r = float(np.sum(d[:, :-k] * d[:, k:]) / np.sum(d * d))
        p2k = phi ** (2 * k)
        se_r = math.sqrt(((1 + phi**2) * (1 - p2k) / (1 - phi**2) - 2 * k * p2k) / n)
        assert abs(r - phi**k) < 4 * se_r, (k, r, phi**k, se_r)
    r1 = float(np.sum(d[:, :-1] * d[:, 1:]) / np.sum(d * d))
    se_tau = tau**2 / (h * phi) * math.sqrt((1 - phi**2) / n)
    assert abs(-h / math.log(r1) - tau) < 4 * se_tau, (-h / math.log(r1), tau, se_tau)


def test_gauss_markov_statistics_match_the_analytic_values():
    """32 independent realisations of 4001 points each (vmap over keys)."""
    h, n_keys = 1.0, 32
    params = dict(t_end=4000.0, dt=h, mean_speed=0.6, speed_sigma=0.15, speed_tau=20.0,
                  mean_direction=0.4, direction_sigma=0.2, direction_tau=40.0)
    keys = jax.random.split(jax.random.PRNGKey(7), n_keys)
    batch = jax.jit(jax.vmap(lambda k: GaussMarkovCurrent.sample(k, **params)))(keys)
    speeds, dirs = np.asarray(batch.speeds), np.asarray(batch.directions)
    assert speeds.shape == dirs.shape == (n_keys, 4001)
    _ar1_checks(speeds, 0.6, 0.15, 20.0, h)
    _ar1_checks(dirs, 0.4, 0.2, 40.0, h)
    # speed and direction come from independent keys: correlation ~ 0 (the std of a
    # sample correlation of two AR(1) series is about sqrt((1 + p1 p2)/(n (1 - p1 p2))))
    p1, p2 = math.exp(-1 / 20), math.exp(-1 / 40)
    se = math.sqrt((1 + p1 * p2) / (speeds.size * (1 - p1 * p2)))
    assert abs(np.corrcoef(speeds.ravel(), dirs.ravel())[0, 1]) < 4 * se


def test_gauss_markov_is_deterministic_and_vmappable():
    kw = dict(t_end=50.0, dt=0.5, mean_speed=0.5, speed_sigma=0.1, speed_tau=10.0,
              mean_direction=1.0, direction_sigma=0.1, direction_tau=30.0)
    a = GaussMarkovCurrent.sample(jax.random.PRNGKey(3), **kw)
    b = GaussMarkovCurrent.sample(jax.random.PRNGKey(3), **kw)
    c = GaussMarkovCurrent.sample(jax.random.PRNGKey(4), **kw)
    np.testing.assert_array_equal(a.speeds, b.speeds)
    np.testing.assert_array_equal(a.directions, b.directions)
    assert a.speeds.shape == (101,)
    assert not np.allclose(a.speeds, c.speeds) and not np.allclose(a.directions, c.directions)
    # vmapped over keys = one by one; velocity under vmap
    keys = jnp.stack([jax.random.PRNGKey(3), jax.random.PRNGKey(4)])
    batch = jax.vmap(lambda k: GaussMarkovCurrent.sample(k, **kw))(keys)
    np.testing.assert_allclose(batch.speeds[0], a.speeds, rtol=1e-15)
    np.testing.assert_allclose(batch.speeds[1], c.speeds, rtol=1e-15)
    v = jax.vmap(lambda cur: cur.velocity(_at(5.0), 12.25))(batch)
    np.testing.assert_allclose(v[1], c.velocity(_at(5.0), 12.25), rtol=1e-14)
    # the realisation is differentiable in its statistics (linear in sigma)
    g = jax.grad(lambda s: GaussMarkovCurrent.sample(jax.random.PRNGKey(3), **{
        **kw, "speed_sigma": s}).speeds[40])(0.1)
    assert float(g) == pytest.approx((float(a.speeds[40]) - 0.5) / 0.1, rel=1e-10)


def test_gauss_markov_interpolation_limits_start_and_profile():
    kw = dict(t_end=20.0, dt=2.0, mean_speed=0.5, speed_sigma=0.3, speed_tau=5.0,
              mean_direction=0.0, direction_sigma=0.5, direction_tau=5.0)
    c = GaussMarkovCurrent.sample(jax.random.PRNGKey(0), **kw)
    s, b = np.asarray(c.speeds), np.asarray(c.directions)
    np.testing.assert_allclose(c.times, np.arange(11) * 2.0)
    # speed and direction are linear in time between grid points
    v = c.velocity(_at(30.0), 5.0)
    sp, di = 0.5 * (s[2] + s[3]), 0.5 * (b[2] + b[3])
    np.testing.assert_allclose(v, [sp * math.cos(di), sp * math.sin(di), 0.0], rtol=1e-14)
    np.testing.assert_allclose(c.velocity(_at(0.0), 4.0)[:2],
                               s[2] * np.array([math.cos(b[2]), math.sin(b[2])]), rtol=1e-14)
    # held after the grid and before it
    np.testing.assert_allclose(c.velocity(_at(0.0), 100.0), c.velocity(_at(0.0), 20.0))
    np.testing.assert_allclose(c.velocity(_at(0.0), -5.0), c.velocity(_at(0.0), 0.0))
    # limits clip every value; start at the mean
    lim = GaussMarkovCurrent.sample(jax.random.PRNGKey(0), **kw, speed_limits=(0.3, 0.7),
                                    stationary_start=False)
    assert np.all((np.asarray(lim.speeds) >= 0.3) & (np.asarray(lim.speeds) <= 0.7))
    assert float(lim.speeds[0]) == 0.5 and float(lim.directions[0]) == 0.0
    # a depth profile scales the whole vector
    prof = PowerLawCurrent(jnp.array([2.0, 0.0]), 100.0, 7.0)
    cp = GaussMarkovCurrent.sample(jax.random.PRNGKey(0), **kw, profile=prof)
    np.testing.assert_allclose(cp.velocity(_at(50.0), 5.0), 0.5 ** (1 / 7) * v, rtol=1e-14)
    np.testing.assert_array_equal(cp.velocity(_at(120.0), 5.0), [0.0, 0.0, 0.0])
    # a zero-variance process is its mean
    flat = gauss_markov_path(jax.random.PRNGKey(1), 5, 1.0, 0.7, 0.0, 3.0)
    np.testing.assert_array_equal(flat, np.full(5, 0.7))


# ---------------------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("current, field", [
    (LinearShearCurrent(jnp.array([0.0, np.nan]), jnp.zeros(2)), "current.surface_velocity"),
    (LinearShearCurrent(jnp.zeros(2), jnp.zeros(2), depth_limit=0.0), "current.depth_limit"),
    (LinearShearCurrent(jnp.zeros(2), jnp.zeros(3)), "current.shear"),
    (PowerLawCurrent(jnp.ones(2), seabed_depth=-5.0), "current.seabed_depth"),
    (PowerLawCurrent(jnp.ones(2), exponent=0.0), "current.exponent"),
    (TabulatedCurrent(jnp.array([0.0, 10.0, 10.0]), jnp.zeros((3, 2))), "current.depths"),
    (TabulatedCurrent(jnp.array([0.0, 10.0]), jnp.zeros((3, 2))), "current.velocities"),
    (TabulatedCurrent(jnp.array([0.0, 10.0]), jnp.array([[0.0, 0.0], [np.inf, 0.0]])),
     "current.velocities"),
    (SinusoidalCurrent(jnp.ones((1, 2)), jnp.array([0.0]), jnp.zeros(1)), "current.periods_s"),
    (SinusoidalCurrent(jnp.ones((2, 2)), jnp.ones(1), jnp.zeros(2)), "current.periods_s"),
    (SinusoidalCurrent(jnp.ones((1, 2)), jnp.ones(1), jnp.zeros(1),
                       base=UniformCurrent(jnp.array([np.nan, 0.0, 0.0]))),
     "current.base.velocity"),
    (GaussMarkovCurrent(dt=0.0), "current.dt_s"),
    (GaussMarkovCurrent(dt=1.0, speeds=jnp.zeros(3), directions=jnp.zeros(2)),
     "current.directions"),
    (GaussMarkovCurrent(profile=SinusoidalCurrent()), "current.profile.type"),
    (GaussMarkovCurrent(profile=PowerLawCurrent(seabed_depth=0.0)),
     "current.profile.seabed_depth"),
    (SumCurrent((UniformCurrent(), PowerLawCurrent(exponent=-1.0))),
     "current.components[1].exponent"),
])
def test_validation_names_the_field(current, field):
    with pytest.raises(ConfigError) as e:
        validate_current(current)
    assert e.value.field == field
    with pytest.raises(ConfigError):
        tj.validate_system(tj.TowSystem(cable=tj.Cable(n_segments=4), current=current))


def test_valid_currents_pass_and_inf_depth_limit_is_allowed():
    for c in (LinearShearCurrent(), PowerLawCurrent(), TabulatedCurrent(),
              SinusoidalCurrent(base=PowerLawCurrent()), SumCurrent((UniformCurrent(),)),
              GaussMarkovCurrent(profile=TabulatedCurrent())):
        validate_current(c)


@pytest.mark.parametrize("change, field", [
    (dict(speed_tau=0.0), "current.speed_tau"),
    (dict(direction_tau=-1.0), "current.direction_tau"),
    (dict(speed_sigma=-0.1), "current.speed_sigma"),
    (dict(direction_sigma=float("nan")), "current.direction_sigma"),
    (dict(mean_speed=float("inf")), "current.mean_speed"),
    (dict(dt=0.0), "current.dt"),
    (dict(speed_limits=(1.0, 0.5)), "current.speed_limits"),
])
def test_gauss_markov_sample_checks_its_arguments(change, field):
    kw = dict(t_end=10.0, dt=1.0, mean_speed=0.5, speed_sigma=0.1, speed_tau=5.0,
              mean_direction=0.0, direction_sigma=0.1, direction_tau=5.0)
    with pytest.raises(ConfigError) as e:
        GaussMarkovCurrent.sample(jax.random.PRNGKey(0), **{**kw, **change})
    assert e.value.field == field


# ---------------------------------------------------------------------------------------
# Configuration


def _cfg(current: dict, **sim) -> tj.RunConfig:
    return config_from_dict({"cable": {"n_segments": 10}, "current": current,
                             "simulation": {"dt": 0.5, "t_end": 20.0, **sim}})


def test_config_current_types():
    assert isinstance(_cfg({}).system.current, UniformCurrent)
    c = _cfg({"type": "uniform", "velocity": [0.1, 0.2, 0.0]}).system.current
    np.testing.assert_array_equal(c.velocity_xyz, [0.1, 0.2, 0.0])
    c = _cfg({"type": "shear", "surface_velocity": [0.5, -0.2], "shear": [-0.01, 0.002],
              "depth_limit": 40.0}).system.current
    assert isinstance(c, LinearShearCurrent)
    np.testing.assert_allclose(c.velocity(_at(10.0), 0.0), [0.4, -0.18, 0.0])
    c = _cfg({"type": "shear", "surface_velocity": [0.5, 0.0]}).system.current
    assert c.depth_limit == math.inf
    c = _cfg({"type": "power_law", "surface_velocity": [1.0, 0.5],
              "seabed_depth": 200.0}).system.current
    assert isinstance(c, PowerLawCurrent) and c.exponent == 7.0
    np.testing.assert_allclose(c.velocity(_at(100.0), 0.0)[0], 0.5 ** (1 / 7))
    c = _cfg({"type": "table", "depths": [0.0, 50.0, 150.0],
              "velocities": [[1.0, 0.0], [0.5, 0.5], [0.0, 0.0]]}).system.current
    np.testing.assert_allclose(c.velocity(_at(25.0), 0.0), [0.75, 0.25, 0.0])
    c = _cfg({"type": "sinusoidal", "amplitudes": [[0.3, 0.1], [0.0, -0.2]],
              "periods_s": [44712.0, 600.0], "phases_deg": [0.0, 90.0],
              "base": {"type": "uniform", "velocity": [0.05, 0.0, 0.0]},
              "profile": {"type": "power_law", "surface_velocity": [1.0, 0.0],
                          "seabed_depth": 400.0}}).system.current
    want = SinusoidalCurrent(jnp.array([[0.3, 0.1], [0.0, -0.2]]), jnp.array([44712.0, 600.0]),
                             jnp.array([0.0, math.pi / 2]),
                             base=UniformCurrent(jnp.array([0.05, 0.0, 0.0])),
                             profile=PowerLawCurrent(jnp.array([1.0, 0.0]), 400.0, 7.0))
    for t, z in [(0.0, 10.0), (321.0, 200.0)]:
        np.testing.assert_allclose(c.velocity(_at(z), t), want.velocity(_at(z), t), rtol=1e-14)


def test_config_gauss_markov_matches_sample_and_round_trips_through_toml(tmp_path):
    text = """
[cable]
n_segments = 10
[simulation]
dt = 0.5
t_end = 30.0
[current]
type = "gauss_markov"
seed = 11
mean_speed = 0.4
speed_sigma = 0.1
speed_tau_s = 60.0
mean_direction_deg = 90.0
direction_sigma_deg = 5.0
direction_tau_s = 120.0
speed_limits = [0.0, 1.0]
dt_s = 2.0
[current.profile]
type = "table"
depths = [0.0, 100.0]
velocities = [[1.0, 0.0], [0.2, 0.0]]
"""
    path = tmp_path / "gm.toml"
    path.write_text(text)
    c = load_config(path).system.current
    want = GaussMarkovCurrent.sample(
        jax.random.PRNGKey(11), t_end=30.0, dt=2.0, mean_speed=0.4, speed_sigma=0.1,
        speed_tau=60.0, mean_direction=math.pi / 2, direction_sigma=math.radians(5.0),
        direction_tau=120.0, speed_limits=(0.0, 1.0),
        profile=TabulatedCurrent(jnp.array([0.0, 100.0]), jnp.array([[1.0, 0.0], [0.2, 0.0]])))
    np.testing.assert_array_equal(c.speeds, want.speeds)  # the grid ends at simulation.t_end
    np.testing.assert_array_equal(c.directions, want.directions)
    for t, z in [(3.0, 50.0), (29.0, 0.0)]:
        np.testing.assert_allclose(c.velocity(_at(z), t), want.velocity(_at(z), t), rtol=1e-15)
    other = _cfg({"type": "gauss_markov", "seed": 12, "mean_speed": 0.4, "speed_sigma": 0.1,
                  "speed_tau_s": 60.0, "t_end_s": 100.0}).system.current
    assert other.speeds.shape == (101,) and not np.allclose(other.speeds[:16], c.speeds)


@pytest.mark.parametrize("current, field", [
    ({"type": "eddy"}, "current.type"),
    ({"type": "shear", "velocity": [0.0, 0.0, 0.0]}, "current.velocity"),  # unknown for shear
    ({"type": "shear", "surface_velocity": [0.5]}, "current.surface_velocity"),
    ({"type": "shear", "depth_limit": -3.0}, "current.depth_limit"),
    ({"type": "power_law", "surface_velocity": [1.0, 0.0]}, "current.seabed_depth"),
    ({"type": "power_law", "seabed_depth": 100.0, "exponent": 0.0}, "current.exponent"),
    ({"type": "table", "depths": [0.0, 10.0]}, "current.velocities"),
    ({"type": "table", "depths": [10.0, 0.0], "velocities": [[0, 0], [0, 0]]},
     "current.depths"),
    ({"type": "table", "depths": [0.0, 10.0], "velocities": [[0, 0]]}, "current.velocities"),
    ({"type": "table", "depths": [0.0], "velocities": [[0, float("nan")]]},
     "current.velocities[0][1]"),
    ({"type": "gauss_markov"}, "current.mean_speed"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "speed_sigma": 0.1}, "current.speed_tau_s"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "speed_sigma": 0.1, "speed_tau_s": 0.0},
     "current.speed_tau_s"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "speed_sigma": -0.1}, "current.speed_sigma"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "seed": -1}, "current.seed"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "speed_limits": [1.0, 0.0]},
     "current.speed_limits"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "tau": 3.0}, "current.tau"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "profile": {"type": "gauss_markov"}},
     "current.profile.type"),
    ({"type": "gauss_markov", "mean_speed": 0.5, "profile": {"type": "shear", "x": 1}},
     "current.profile.x"),
    ({"type": "sinusoidal", "amplitudes": [[0.1, 0.0]]}, "current.periods_s"),
    ({"type": "sinusoidal", "amplitudes": [[0.1, 0.0]], "periods_s": [0.0]},
     "current.periods_s[0]"),
    ({"type": "sinusoidal", "amplitudes": [[0.1, 0.0]], "periods_s": [10.0, 20.0]},
     "current.periods_s"),
    ({"type": "sinusoidal", "amplitudes": [[0.1]], "periods_s": [10.0]},
     "current.amplitudes[0]"),
    ({"type": "sinusoidal", "amplitudes": [[0.1, 0]], "periods_s": [10.0],
      "base": {"type": "sinusoidal"}}, "current.base.type"),
    ({"type": "uniform", "velocity": [0.0, float("nan"), 0.0]}, "current.velocity[1]"),
])
def test_config_errors_name_the_field(current, field):
    with pytest.raises(ConfigError) as e:
        _cfg(current)
    assert e.value.field == field, str(e.value)


# ---------------------------------------------------------------------------------------
# Physics: the towed sphere in a current


def _weights(system):
    cable, body, water = system.cable, system.terminal, system.water
    return float(body.wet_weight(water)), float(cable.wet_weight(water)), cable.length


def test_current_equal_to_ship_velocity_gives_a_hanging_cable():
    """U_c = S: no relative flow, so the cable hangs vertically under the weights.

    The cable frame has no singularity at vertical (vt = pi/2, vp = 0: t = -Z,
    n = +Y, b = +X); its singular directions are vp = +/- pi/2 (t = +/- Y).
    """
    S = 3.14  # 20 segments: the compiled steady solve is shared with the next test
    system = sphere_system(20, current=UniformCurrent(jnp.array([S, 0.0, 0.0])))
    st = tj.steady_state(system).state
    wb, wc, L = _weights(system)
    body = np.asarray(st.positions[0])
    assert np.max(np.abs(body[:2])) < 1e-9  # layback 0
    stretch = (wb * L + 0.5 * wc * L**2) / system.cable.EA  # int_0^L T / EA ds
    assert body[2] == pytest.approx(L + stretch, rel=1e-12)
    assert float(st.y[0, 0]) == pytest.approx(wb, rel=1e-12)  # bottom: body's wet weight
    assert float(st.y[-1, 0]) == pytest.approx(wb + wc * L, rel=1e-12)  # top: + cable's
    np.testing.assert_allclose(st.y[:, 4], math.pi / 2, atol=1e-12)
    np.testing.assert_allclose(st.z, [S, 0.0, 0.0], atol=1e-12)

    # Near-vertical: U_c = 0.999 S. With the horizontal force at arc length s from
    # the body H(s) = D_b + f s (body and normal cable drag at dU = 0.001 S) and the
    # tension T(s) = W_b + w_c s, the layback is int_0^L H / T ds.
    near = sphere_system(20, current=UniformCurrent(jnp.array([0.999 * S, 0.0, 0.0])))
    st = tj.steady_state(near).state
    du, rho = 0.001 * S, near.water.density
    b, c = near.terminal, near.cable
    db = 0.5 * rho * b.drag_coeff * b.ref_area * du**2
    f = 0.5 * rho * c.diameter * c.Cdn * du**2
    layback = f / wc * L + (db - f * wb / wc) / wc * math.log((wb + wc * L) / wb)
    body = np.asarray(st.positions[0])
    assert -body[0] == pytest.approx(layback, rel=0.01)  # trails behind the ship
    assert abs(body[1]) < 1e-12 and body[2] == pytest.approx(L + stretch, rel=1e-6)


def test_cross_current_deflects_the_cable_to_its_side():
    """A current V along +Y with the ship at U along +X.

    In the water's frame the ship tows at (U, -V): the steady shape is the still-water
    tow at sqrt(U^2 + V^2), in the vertical plane of the relative flow (-U, +V). So
    the body lies on the +Y side with Y / (-X) = V / U, at the still-water depth
    (the discrete shapes agree to O(ds^2): 0.3 m in 530 m at N = 20). At the body
    the cable's out-of-plane angle balances the body's drag and wet weight.
    """
    U, V, N = 3.14, 0.5, 20
    system = sphere_system(N, current=UniformCurrent(jnp.array([0.0, V, 0.0])))
    ss = tj.steady_state(system)
    still = tj.steady_state(sphere_system(N, ship=tj.ShipMotion.constant(math.hypot(U, V))))
    body, body0 = np.asarray(ss.state.positions[0]), np.asarray(still.state.positions[0])
    assert body[1] > 50.0  # deflected to the current's side (+Y)
    assert math.atan2(body[1], -body[0]) == pytest.approx(math.atan2(V, U), abs=2e-3)
    assert np.hypot(body[0], body[1]) == pytest.approx(-body0[0], rel=2e-3)
    assert body[2] == pytest.approx(body0[2], rel=1e-3)
    # every node on the +Y side; the tangent (toward the ship) points to -Y
    assert np.all(np.asarray(ss.state.positions[:-1, 1]) > 0.0)
    assert np.all(np.asarray(ss.state.y[:, 5]) < 0.0)
    # body force balance: T0 t0 = -(drag + wet weight), relative flow U_c - V_body
    b, w = system.terminal, system.water
    vr = np.array([0.0, V, 0.0]) - np.asarray(ss.state.z)
    drag = 0.5 * w.density * b.drag_coeff * b.ref_area * np.linalg.norm(vr) * vr
    pull = -(drag + np.array([0.0, 0.0, float(b.wet_weight(w))]))
    assert float(ss.state.y[0, 5]) == pytest.approx(math.asin(pull[1] / np.linalg.norm(pull)),
                                                    rel=1e-6)
    assert float(ss.state.y[0, 0]) == pytest.approx(np.linalg.norm(pull), rel=1e-6)


def test_gauss_markov_current_runs_in_simulate():
    """A Gauss-Markov current with a depth profile, under a ship on a waypoint path
    with heave (the system of test_manoeuvres' waypoint run, same shapes: the
    compiled run is shared when both files run in one session)."""
    current = GaussMarkovCurrent.sample(
        jax.random.PRNGKey(5), t_end=60.0, dt=1.0, mean_speed=0.3, speed_sigma=0.1,
        speed_tau=30.0, mean_direction=math.pi / 2, direction_sigma=0.2, direction_tau=60.0,
        profile=PowerLawCurrent(jnp.array([1.0, 0.0]), 800.0, 7.0))
    path = WaypointPath.build(jnp.array([[0.0, 0.0], [800.0, 0.0], [800.0, 700.0],
                                         [-100.0, 900.0]]), 3.0, t_end=60.0, dt=0.5,
                              turn_rate_max=math.radians(1.0), time_constant=10.0)
    heave = Heave(jnp.array([0.5]), jnp.array([8.0]), jnp.array([0.0]), start=5.0, ramp=8.0)
    system = sphere_system(20, ship=HeavingShip(path, heave), current=current)
    ss = tj.steady_state(system)
    r = tj.simulate(system, ss, dt=0.5, t_end=60.0, output_interval=1.0)
    assert r.status == 0 and np.all(np.isfinite(r.y))
    assert np.all(r.body_position[:, 1] > 0.0)  # the current flows toward +Y
    assert np.all(np.min(r.tension, axis=1) > 0.0)
    # the current seen by the body is the sampled one, scaled by the profile
    z = float(r.body_position[-1, 2])
    v = current.velocity(jnp.asarray(r.body_position[-1]), 60.0)
    assert float(jnp.linalg.norm(v)) == pytest.approx(
        float(current.speed(60.0)) * ((800.0 - z) / 800.0) ** (1 / 7), rel=1e-12)
