"""Ship manoeuvres (towjax.ship): turns of given radius, zig-zags, speed changes,
waypoint paths, heave of the tow point; their configuration and validation; runs of
the sphere tow and (slow) of the paper's vehicle.
"""

import dataclasses
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import towjax as tj
from towjax.config import config_from_dict, load_config
from towjax.currents import GaussMarkovCurrent, PowerLawCurrent
from towjax.errors import ConfigError
from towjax.ship import (
    Heave,
    HeavingShip,
    ShipMotion,
    WaypointPath,
    jonswap_spectrum,
    pierson_moskowitz_spectrum,
    with_heave,
)
from towjax.validation import validate_ship

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import sphere_system  # noqa: E402


def _track(ship, t_end: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and tow-point positions from the trapezoid rule on S(t) with step h."""
    t = np.arange(int(round(t_end / h)) + 1) * h
    v = np.asarray(jax.jit(jax.vmap(ship.velocity))(jnp.asarray(t)))
    steps = 0.5 * h * (v[1:] + v[:-1])
    pos = np.asarray(ship.start_position) + np.concatenate([np.zeros((1, 3)),
                                                            np.cumsum(steps, axis=0)])
    return t, pos


# ---------------------------------------------------------------------------------------
# Turns, zig-zags, speed changes


@pytest.mark.parametrize("change", [math.pi / 2, -2.5])
def test_turn_by_follows_a_circle_of_the_given_radius(change):
    speed, radius, start, psi0 = 3.0, 200.0, 10.0, 0.3
    ship = ShipMotion.turn_by(speed, radius, change, start=start, heading=psi0)
    duration = abs(change) * radius / speed
    t, pos = _track(ship, start + duration + 20.0, 0.01)
    side = math.copysign(1.0, change)  # + : starboard, the centre to the right (+90 deg)
    p0 = pos[np.searchsorted(t, start)]
    centre = p0[:2] + side * radius * np.array([-math.sin(psi0), math.cos(psi0)])
    during = (t >= start) & (t <= start + duration)
    r = np.hypot(*(pos[during, :2] - centre).T)
    np.testing.assert_allclose(r, radius, rtol=1e-6)
    assert float(ship.heading(start + duration + 5.0)) == pytest.approx(psi0 + change)
    assert float(ship.heading(start - 1.0)) == pytest.approx(psi0)
    rate = np.gradient(np.asarray(jax.vmap(ship.heading)(jnp.asarray(t[during]))), t[during])
    np.testing.assert_allclose(np.abs(rate[1:-1]), speed / radius, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(jax.vmap(ship.velocity)(
        jnp.asarray(t))), axis=1), speed, rtol=1e-14)
    with pytest.raises(ValueError, match="radius"):
        ShipMotion.turn_by(speed, 0.0, change)


def test_zigzag_heading_is_bounded_and_alternates():
    psi, rate, legs, leg, start, h0 = math.radians(10.0), math.radians(1.0), 4, 60.0, 20.0, 0.2
    ship = ShipMotion.zigzag(3.0, psi, rate, legs, leg, start=start, heading=h0)
    t = np.linspace(0.0, start + legs * leg + 40.0, 20001)
    head = np.asarray(jax.vmap(ship.heading)(jnp.asarray(t)))
    assert np.all(np.abs(head - h0) <= psi + 1e-12)
    for k in range(legs):  # mid-leg: +psi, -psi, +psi, ...
        mid = start + (k + 0.5) * leg
        assert float(ship.heading(mid)) == pytest.approx(h0 + (-1) ** k * psi, abs=1e-12)
    assert float(ship.heading(start + legs * leg + psi / rate + 1.0)) == pytest.approx(h0)
    assert float(ship.heading(start - 1.0)) == pytest.approx(h0)
    dpsi = np.diff(head) / np.diff(t)
    assert np.max(np.abs(dpsi)) <= rate * (1 + 1e-9)
    dev = np.sign(np.round(head - h0, 12))
    nz = dev[dev != 0]
    assert int(np.sum(nz[1:] != nz[:-1])) == legs - 1  # sign changes between legs
    port = ShipMotion.zigzag(3.0, -psi, rate, 2, leg, start=start)
    assert float(port.heading(start + 0.5 * leg)) == pytest.approx(-psi)
    with pytest.raises(ValueError, match="leg_duration"):
        ShipMotion.zigzag(3.0, psi, rate, 2, 1.9 * psi / rate)
    tight = ShipMotion.zigzag(3.0, psi, rate, 3, 2 * psi / rate)  # no hold: knots merged
    assert np.all(np.diff(np.asarray(tight.heading_times)) > 0)


def test_speed_change():
    ship = ShipMotion.speed_change(3.14, 2.0, start=10.0, duration=10.0, heading=0.5)
    assert float(ship.speed(0.0)) == 3.14 and float(ship.speed(30.0)) == 2.0
    assert float(ship.speed(15.0)) == pytest.approx(2.57)
    np.testing.assert_allclose(ship.velocity(30.0), [2 * math.cos(0.5), 2 * math.sin(0.5), 0])
    cos = ShipMotion.speed_change(3.0, 2.0, 0.0, 10.0, shape="cosine")
    assert float(cos.speed(2.5)) == pytest.approx(3.0 - 0.5 * (1 - math.cos(math.pi / 4)))


# ---------------------------------------------------------------------------------------
# Waypoints


WAYPOINTS = np.array([[0.0, 0.0], [800.0, 0.0], [800.0, 700.0], [-100.0, 900.0]])


def test_waypoint_path_passes_each_waypoint():
    speed, rate, tc, radius, dt = 3.0, math.radians(1.0), 10.0, 40.0, 0.5
    path = WaypointPath.build(WAYPOINTS, speed, t_end=1400.0, dt=dt, turn_rate_max=rate,
                              time_constant=tc, acceptance_radius=radius, depth=2.0)
    np.testing.assert_array_equal(path.start_position, [0.0, 0.0, 2.0])
    passed = np.asarray(path.passed)
    assert np.all(np.isfinite(passed)) and np.all(np.diff(passed) > 0)
    t, pos = _track(path, 1400.0, 0.1)  # the track from S(t), as the simulator gets it
    for k, wp in enumerate(WAYPOINTS):
        miss = np.min(np.hypot(*(pos[:, :2] - wp).T))
        assert miss <= radius + speed * dt, (k, miss)
    # the precomputed track is the trapezoid rule on the same grid
    _, grid = _track(path, 1400.0, dt)
    np.testing.assert_allclose(np.asarray(path.track), grid[:, :2], atol=1e-8)
    head = np.asarray(path.headings)
    assert np.max(np.abs(np.diff(head))) <= rate * dt * (1 + 1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(jax.vmap(path.velocity)(
        jnp.asarray(t))), axis=1), speed, rtol=1e-14)
    # after the last waypoint the heading is held (straight on)
    assert float(path.heading(passed[-1] + 10.0)) == pytest.approx(float(path.heading(1400.0)))
    # default acceptance radius: twice the pursuit's orbit radius V max(2T/pi, 1/r_max)
    default = WaypointPath.build(WAYPOINTS, speed, t_end=1400.0, dt=dt, turn_rate_max=rate,
                                 time_constant=tc)
    assert np.all(np.isfinite(np.asarray(default.passed)))
    with pytest.raises(ValueError, match="waypoints"):
        WaypointPath.build(WAYPOINTS[:1], speed, t_end=10.0, dt=1.0, turn_rate_max=rate,
                           time_constant=tc)


def test_waypoint_path_is_traceable():
    def passed(speed):
        return WaypointPath.build(WAYPOINTS, speed, t_end=1400.0, dt=1.0,
                                  turn_rate_max=math.radians(1.0), time_constant=10.0,
                                  acceptance_radius=40.0).passed

    times = jax.jit(jax.vmap(passed))(jnp.array([3.0, 4.0]))
    np.testing.assert_allclose(times[0], passed(3.0))
    assert np.all(times[1, 1:] < times[0, 1:])  # faster ship, earlier arrivals
    # a derivative through the scan: final position with respect to the speed
    g = jax.grad(lambda u: WaypointPath.build(WAYPOINTS[:2], u, t_end=100.0, dt=1.0,
                                              turn_rate_max=0.02, time_constant=10.0
                                              ).track[-1, 0])(3.0)
    assert float(g) == pytest.approx(100.0, rel=1e-12)  # straight along +X for 100 s


# ---------------------------------------------------------------------------------------
# Heave


def test_heave_velocity_integrates_to_the_displacement():
    heave = Heave(jnp.array([0.5, 0.2]), jnp.array([8.0, 5.0]), jnp.array([0.3, 1.0]),
                  start=5.0, ramp=10.0)
    h = 1e-3
    t = np.arange(60001) * h
    w = np.asarray(jax.jit(jax.vmap(heave.velocity))(jnp.asarray(t)))
    z = np.concatenate([[0.0], np.cumsum(0.5 * h * (w[1:] + w[:-1]))])
    zeta = np.asarray(jax.vmap(heave.displacement)(jnp.asarray(t)))
    np.testing.assert_allclose(z, zeta, atol=1e-6)
    assert np.all(w[t < 5.0] == 0.0) and np.max(np.abs(np.diff(w))) < 1e-3  # smooth fade-in
    # after the ramp: the plain sum of sinusoids
    tt = 40.0
    want = sum(a * math.sin(2 * math.pi * (tt - 5.0) / p + f)
               for a, p, f in [(0.5, 8.0, 0.3), (0.2, 5.0, 1.0)])
    assert float(heave.displacement(tt)) == pytest.approx(want, rel=1e-13)
    # without a ramp the heave starts with a step in velocity; its integral is the
    # displacement less its value at the start
    step = Heave(jnp.array([0.5]), jnp.array([8.0]), jnp.array([0.3]), start=0.0)
    w = np.asarray(jax.vmap(step.velocity)(jnp.asarray(t[:20001])))
    z = np.cumsum(np.concatenate([[0.0], 0.5 * h * (w[1:] + w[:-1])]))
    np.testing.assert_allclose(z, np.asarray(jax.vmap(step.displacement)(
        jnp.asarray(t[:20001]))) - 0.5 * math.sin(0.3), atol=1e-6)


def test_heave_from_spectrum():
    hs, tp = 2.0, 8.0
    pm = Heave.from_spectrum(jax.random.PRNGKey(0), hs=hs, tp=tp, spectrum="pierson_moskowitz",
                             n_components=64)
    var = float(jnp.sum(pm.amplitudes**2) / 2)
    wp = 2 * math.pi / tp
    omega = np.linspace(0.5 * wp, 4.0 * wp, 20001)
    band = np.trapezoid(np.asarray(pierson_moskowitz_spectrum(omega, hs, tp)), omega)
    assert var == pytest.approx(band, rel=2e-3)  # midpoint sum of the band
    assert var == pytest.approx(hs**2 / 16, rel=0.01)  # the band holds 99.5 % of m0
    js = Heave.from_spectrum(jax.random.PRNGKey(0), hs=hs, tp=tp, gamma=3.3, n_components=64)
    assert float(jnp.sum(js.amplitudes**2) / 2) == pytest.approx(hs**2 / 16, rel=0.03)
    peak = np.asarray(jonswap_spectrum(jnp.array([wp]), hs, tp, 3.3))[0]
    assert peak == pytest.approx(3.3 * (1 - 0.287 * math.log(3.3))
                                 * float(pierson_moskowitz_spectrum(wp, hs, tp)), rel=1e-12)
    np.testing.assert_allclose(jonswap_spectrum(omega, hs, tp, 1.0),
                               pierson_moskowitz_spectrum(omega, hs, tp), rtol=1e-14)
    again = Heave.from_spectrum(jax.random.PRNGKey(0), hs=hs, tp=tp, gamma=3.3, n_components=64)
    other = Heave.from_spectrum(jax.random.PRNGKey(1), hs=hs, tp=tp, gamma=3.3, n_components=64)
    np.testing.assert_array_equal(js.phases, again.phases)
    assert not np.allclose(js.phases, other.phases)
    batch = jax.vmap(lambda k: Heave.from_spectrum(k, hs=hs, tp=tp))(
        jax.random.split(jax.random.PRNGKey(2), 3))
    assert batch.phases.shape == (3, 32)


def test_heaving_ship_wraps_any_ship():
    heave = Heave(jnp.array([0.5]), jnp.array([8.0]), jnp.array([0.0]), start=2.0)
    ship = ShipMotion.turn_by(3.0, 300.0, 1.0, start=5.0)
    both = ship.with_heave(heave)
    assert isinstance(both, HeavingShip) and both.shape == "linear"
    np.testing.assert_array_equal(both.start_position, ship.start_position)
    v = both.velocity(7.0)
    np.testing.assert_allclose(v[:2], ship.velocity(7.0)[:2])
    assert float(v[2]) == pytest.approx(float(heave.velocity(7.0)))
    assert with_heave(ship, None) is ship
    assert float(both.heading(200.0)) == pytest.approx(1.0)


def test_sphere_tow_on_a_waypoint_path_with_heave():
    """The simulator integrates the tow point from S(t): its X, Y follow the path's
    track and its Z the heave displacement (trapezoid rule, dt = 0.5 s).

    Same shapes as test_currents' Gauss-Markov run (a current of the same kind, with
    another key): the compiled run is shared when both files run in one session.
    """
    path = WaypointPath.build(WAYPOINTS, 3.0, t_end=60.0, dt=0.5,
                              turn_rate_max=math.radians(1.0), time_constant=10.0)
    heave = Heave(jnp.array([0.5]), jnp.array([8.0]), jnp.array([0.0]), start=5.0, ramp=8.0)
    current = GaussMarkovCurrent.sample(
        jax.random.PRNGKey(6), t_end=60.0, dt=1.0, mean_speed=0.2, speed_sigma=0.05,
        speed_tau=30.0, mean_direction=0.0, direction_sigma=0.2, direction_tau=60.0,
        profile=PowerLawCurrent(jnp.array([1.0, 0.0]), 800.0, 7.0))
    system = sphere_system(20, ship=HeavingShip(path, heave), current=current)
    ss = tj.steady_state(system)
    r = tj.simulate(system, ss, dt=0.5, t_end=60.0, output_interval=1.0)
    assert r.status == 0 and np.all(np.isfinite(r.y))
    np.testing.assert_allclose(r.ship_position[:, :2], np.asarray(path.track)[::2], atol=1e-8)
    zeta = np.asarray(jax.vmap(heave.displacement)(jnp.asarray(r.t)))
    np.testing.assert_allclose(r.ship_position[:, 2], zeta, atol=0.01)
    assert np.max(np.abs(zeta)) > 0.4
    assert np.all(np.min(r.tension, axis=1) > 0.0)


# ---------------------------------------------------------------------------------------
# The paper's vehicle: a turn and a zig-zag (slow)


@pytest.fixture(scope="module")
def paper20():
    system = tj.presets.paper(20)
    d = tj.presets.paper_deflections()
    return system, d, tj.steady_state(system, inputs=d)


def _padded(ship: ShipMotion, n: int) -> ShipMotion:
    """The same heading schedule with n knots (extra knots hold the last heading), so
    that runs of different manoeuvres share one compiled simulation."""
    t, h = np.asarray(ship.heading_times), np.asarray(ship.headings)
    extra = t[-1] + 1.0 + np.arange(n - t.size)
    return dataclasses.replace(ship, heading_times=jnp.asarray(np.concatenate([t, extra])),
                               headings=jnp.asarray(np.concatenate([h, np.full(extra.size,
                                                                                h[-1])])))


@pytest.mark.slow
@pytest.mark.parametrize("manoeuvre", ["turn", "zigzag"])
def test_paper_vehicle_turn_and_zigzag(paper20, manoeuvre):
    system, d, ss = paper20
    U, R, t_end = 3.14, 500.0, 300.0
    zigzag = ShipMotion.zigzag(U, math.radians(10.0), math.radians(0.5), 3, 80.0, start=20.0)
    if manoeuvre == "turn":
        ship = _padded(ShipMotion.turn_by(U, R, math.pi / 2, start=20.0),
                       zigzag.heading_times.size)
    else:
        ship = zigzag
    system = dataclasses.replace(system, ship=ship)
    r = tj.simulate(system, ss, dt=0.5, t_end=t_end, output_interval=5.0, inputs=d)
    assert r.status == 0 and np.all(np.isfinite(r.y))
    assert np.all(np.min(r.tension, axis=1) > 0.0)
    if manoeuvre == "turn":  # starboard: the vehicle ends on the +Y side, following
        assert r.body_position[-1, 1] > 50.0
        # quarter circle from (20 U, 0) to (20 U + R, R), then straight on along +Y
        straight = t_end - 20.0 - 0.5 * math.pi * R / U
        np.testing.assert_allclose(r.ship_position[-1, :2], [20 * U + R, R + U * straight],
                                   rtol=1e-4)
    else:  # the vehicle's sideways excursion stays well inside the ship's
        y_ship = np.max(np.abs(r.ship_position[:, 1]))
        assert 0.0 < np.max(np.abs(r.body_position[:, 1])) < y_ship
    assert np.max(np.abs(r.depth - r.depth[0])) < 30.0


# ---------------------------------------------------------------------------------------
# Configuration and validation


def _ship_cfg(ship: dict, **sim) -> tj.RunConfig:
    return config_from_dict({"cable": {"n_segments": 10}, "ship": ship,
                             "simulation": {"dt": 0.5, "t_end": 20.0, **sim}})


def _same_schedule(a: ShipMotion, b: ShipMotion) -> None:
    for name in ("speed_times", "speeds", "heading_times", "headings", "start_position"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-14,
                                   err_msg=name)
    assert a.shape == b.shape


def test_config_manoeuvres():
    s = _ship_cfg({"manoeuvre": "turn", "speed": 2.0, "turn_radius_m": 200.0,
                   "turn_angle_deg": 90.0, "turn_start_s": 10.0}).system.ship
    _same_schedule(s, ShipMotion.turn_by(2.0, 200.0, math.pi / 2, start=10.0))
    inferred = _ship_cfg({"speed": 2.0, "turn_radius_m": 200.0, "turn_angle_deg": 90.0,
                          "turn_start_s": 10.0}).system.ship
    _same_schedule(inferred, s)
    legacy = _ship_cfg({"speed": 2.0, "turn_rate_deg_s": 1.0, "turn_start_s": 5.0,
                        "turn_end_s": 15.0}).system.ship
    assert float(legacy.heading(20.0)) == pytest.approx(math.radians(10.0))
    s = _ship_cfg({"manoeuvre": "zigzag", "speed": 3.0, "heading_deg": 30.0,
                   "zigzag_amplitude_deg": 10.0, "turn_rate_deg_s": 1.0, "zigzag_legs": 3,
                   "zigzag_leg_s": 60.0, "turn_start_s": 5.0,
                   "speed_schedule": [[0.0, 3.0], [100.0, 2.0]]}).system.ship
    want = ShipMotion.zigzag(3.0, math.radians(10.0), math.radians(1.0), 3, 60.0, start=5.0,
                             heading=math.radians(30.0))
    np.testing.assert_allclose(s.heading_times, want.heading_times, rtol=1e-14)
    np.testing.assert_allclose(s.headings, want.headings, rtol=1e-14)
    np.testing.assert_array_equal(s.speeds, [3.0, 2.0])
    s = _ship_cfg({"manoeuvre": "straight", "speed": 2.5, "heading_deg": 45.0}).system.ship
    np.testing.assert_allclose(s.velocity(0.0), [2.5 / math.sqrt(2), 2.5 / math.sqrt(2), 0.0])


def test_config_waypoints_and_heave_round_trip_through_toml(tmp_path):
    text = """
[cable]
n_segments = 10
[simulation]
dt = 0.5
t_end = 50.0
[ship]
manoeuvre = "waypoints"
speed = 3.0
waypoints = [[0.0, 0.0], [800.0, 0.0], [800.0, 700.0]]
turn_rate_deg_s = 1.0
heading_time_constant_s = 15.0
acceptance_radius_m = 40.0
heave_amplitude = [0.5, 0.2]
heave_period_s = [8.0, 5.0]
heave_phase_deg = [0.0, 90.0]
heave_start_s = 5.0
heave_ramp_s = 10.0
"""
    path = tmp_path / "wp.toml"
    path.write_text(text)
    ship = load_config(path).system.ship
    assert isinstance(ship, HeavingShip) and isinstance(ship.ship, WaypointPath)
    want = WaypointPath.build(WAYPOINTS[:3], 3.0, t_end=50.0, dt=0.5,
                              turn_rate_max=math.radians(1.0), time_constant=15.0,
                              acceptance_radius=40.0)
    np.testing.assert_allclose(ship.ship.headings, want.headings, rtol=1e-14)
    assert ship.ship.headings.shape == (101,)  # grid to simulation.t_end, path_dt_s = 0.5
    heave = Heave(jnp.array([0.5, 0.2]), jnp.array([8.0, 5.0]), jnp.array([0.0, math.pi / 2]),
                  start=5.0, ramp=10.0)
    for t in (3.0, 9.0, 30.0):
        np.testing.assert_allclose(ship.velocity(t), HeavingShip(want, heave).velocity(t),
                                   rtol=1e-13, atol=1e-15)
    s = _ship_cfg({"heave_spectrum": "jonswap", "heave_hs": 2.0, "heave_tp_s": 8.0,
                   "heave_seed": 3, "heave_components": 16, "heave_start_s": 10.0}).system.ship
    want = Heave.from_spectrum(jax.random.PRNGKey(3), hs=2.0, tp=8.0, n_components=16,
                               start=10.0)
    np.testing.assert_array_equal(s.heave.phases, want.phases)
    np.testing.assert_allclose(s.heave.amplitudes, want.amplitudes, rtol=1e-15)
    s = _ship_cfg({"heave_amplitude": 0.3, "heave_period_s": 6.0}).system.ship
    np.testing.assert_array_equal(s.heave.amplitudes, [0.3])
    assert isinstance(s.ship, ShipMotion)


@pytest.mark.parametrize("ship, field", [
    ({"manoeuvre": "loop"}, "ship.manoeuvre"),
    ({"bogus": 1.0}, "ship.bogus"),
    ({"manoeuvre": "zigzag", "zigzag_amplitude_deg": 10.0, "turn_rate_deg_s": 1.0,
      "zigzag_leg_s": 60.0}, "ship.zigzag_legs"),
    ({"manoeuvre": "zigzag", "zigzag_amplitude_deg": 10.0, "turn_rate_deg_s": 1.0,
      "zigzag_legs": 0, "zigzag_leg_s": 60.0}, "ship.zigzag_legs"),
    ({"manoeuvre": "zigzag", "zigzag_amplitude_deg": 10.0, "turn_rate_deg_s": 1.0,
      "zigzag_legs": 2, "zigzag_leg_s": 15.0}, "ship.zigzag_leg_s"),
    ({"manoeuvre": "zigzag", "zigzag_amplitude_deg": 10.0, "turn_rate_deg_s": 0.0,
      "zigzag_legs": 2, "zigzag_leg_s": 15.0}, "ship.turn_rate_deg_s"),
    ({"zigzag_legs": 3}, "ship.zigzag_legs"),  # a straight tow has no legs
    ({"manoeuvre": "straight", "turn_end_s": 10.0}, "ship.turn_end_s"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [100, 0]], "turn_rate_deg_s": 1.0,
      "heading_deg": 10.0}, "ship.heading_deg"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [100, 0]]}, "ship.turn_rate_deg_s"),
    ({"manoeuvre": "waypoints", "turn_rate_deg_s": 1.0}, "ship.waypoints"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0]], "turn_rate_deg_s": 1.0},
     "ship.waypoints"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [0, 0]], "turn_rate_deg_s": 1.0},
     "ship.waypoints"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [1, 2, 3]], "turn_rate_deg_s": 1.0},
     "ship.waypoints[1]"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [100, 0]], "turn_rate_deg_s": 1.0,
      "speed": 0.0}, "ship.speed"),
    ({"manoeuvre": "waypoints", "waypoints": [[0, 0], [100, 0]], "turn_rate_deg_s": 1.0,
      "heading_time_constant_s": 0.0}, "ship.heading_time_constant_s"),
    ({"turn_radius_m": 100.0, "turn_angle_deg": 90.0, "turn_rate_deg_s": 1.0},
     "ship.turn_rate_deg_s"),
    ({"turn_radius_m": 100.0}, "ship.turn_angle_deg"),
    ({"turn_radius_m": 0.0, "turn_angle_deg": 90.0}, "ship.turn_radius_m"),
    ({"turn_radius_m": 100.0, "turn_angle_deg": 90.0,
      "speed_schedule": [[0.0, 3.0], [10.0, 2.0]]}, "ship.speed_schedule"),
    ({"manoeuvre": "turn"}, "ship.turn_rate_deg_s"),
    ({"turn_rate_deg_s": 1.0, "interpolation": "cosine"}, "ship.turn_end_s"),
    ({"heave_amplitude": 0.5}, "ship.heave_period_s"),
    ({"heave_amplitude": [0.5, 0.2], "heave_period_s": [8.0]}, "ship.heave_period_s"),
    ({"heave_amplitude": 0.5, "heave_period_s": 0.0}, "ship.heave_period_s"),
    ({"heave_amplitude": [0.5], "heave_period_s": [-1.0]}, "ship.heave_period_s[0]"),
    ({"heave_amplitude": 0.5, "heave_period_s": 8.0, "heave_hs": 2.0}, "ship.heave_hs"),
    ({"heave_hs": 2.0, "heave_tp_s": 8.0}, "ship.heave_spectrum"),
    ({"heave_spectrum": "bretschneider", "heave_hs": 2.0}, "ship.heave_spectrum"),
    ({"heave_spectrum": "jonswap", "heave_tp_s": 8.0}, "ship.heave_hs"),
    ({"heave_spectrum": "pierson_moskowitz", "heave_hs": 2.0, "heave_tp_s": 8.0,
      "heave_gamma": 3.3}, "ship.heave_gamma"),
    ({"heave_amplitude": 0.5, "heave_period_s": 8.0, "heave_ramp_s": -1.0}, "ship.heave_ramp_s"),
])
def test_config_errors_name_the_field(ship, field):
    with pytest.raises(ConfigError) as e:
        _ship_cfg(ship)
    assert e.value.field == field, str(e.value)


def test_validate_ship_objects():
    path = WaypointPath.build(WAYPOINTS, 3.0, t_end=10.0, dt=1.0, turn_rate_max=0.02,
                              time_constant=10.0)
    validate_ship(path)
    validate_ship(HeavingShip(path, Heave()))
    cases = [
        (dataclasses.replace(path, waypoints=jnp.array([[0.0, 0.0], [np.nan, 1.0]])),
         "ship.waypoints"),
        (dataclasses.replace(path, waypoints=jnp.array([[0.0, 0.0], [0.0, 0.0]])),
         "ship.waypoints"),
        (dataclasses.replace(path, speed=0.0), "ship.speed"),
        (dataclasses.replace(path, dt=-1.0), "ship.dt"),
        (HeavingShip(path, Heave(periods=jnp.array([0.0]))), "ship.heave_period_s"),
        (HeavingShip(path, Heave(amplitudes=jnp.ones(2))), "ship.heave_period_s"),
        (HeavingShip(path, Heave(ramp=-2.0)), "ship.heave_ramp_s"),
        (HeavingShip(ShipMotion(headings=jnp.array([np.inf])), Heave()), "ship.headings"),
    ]
    for ship, field in cases:
        with pytest.raises(ConfigError) as e:
            tj.validate_system(tj.TowSystem(cable=tj.Cable(n_segments=4), ship=ship))
        assert e.value.field == field, str(e.value)
