"""Fuzzy and PID controllers: paper-exact against plain numpy, smooth limit, gradients, signs."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import towjax  # noqa: F401  (x64)
from towjax import controller as ctl
from towjax.cli import controller_surface_main
from towjax.errors import ConfigError

# ------------------------------------------------------------------ independent reference

# The paper's Table 2, transcribed label by label (rows dE NL..PL, columns E NL..PL).
PRINTED_TABLE_2 = """
PL PL PL PL PS PM ZO
PL PL PL PS PM ZO NM
PL PL PS PM ZO NM NS
PL PS PM ZO NM NS NL
PS PM ZO NM NS NL NL
PM ZO NM NS NL NL NL
ZO NM NS NL NL NL NL
"""
LABEL_INDEX = {"NL": 0, "NM": 1, "NS": 2, "ZO": 3, "PS": 4, "PM": 5, "PL": 6}


def printed_rules():
    return [[LABEL_INDEX[s] for s in line.split()] for line in PRINTED_TABLE_2.strip().splitlines()]


def monotone_rules():
    # Output set index decreasing by one per step in E or in dE, saturated.
    return [[min(6, max(0, 3 - (i - 3) - (j - 3))) for i in range(7)] for j in range(7)]


def ref_membership(k, u):
    """Isosceles triangle k (centre -9 + 3k, half-width 3) at grade u."""
    return max(0.0, 1.0 - abs(u - (-9.0 + 3.0 * k)) / 3.0)


def ref_mamdani(rules, e, de):
    """Plain-python Mamdani on the 19 grades: round, clip, min, min, max, centroid."""
    x = min(9.0, max(-9.0, float(np.round(e))))
    y = min(9.0, max(-9.0, float(np.round(de))))
    num = den = 0.0
    for g in range(-9, 10):
        mu = 0.0
        for j in range(7):          # dE set
            for i in range(7):      # E set
                w = min(ref_membership(i, x), ref_membership(j, y))
                mu = max(mu, min(w, ref_membership(rules[j][i], g)))
        num += g * mu
        den += mu
    return num / den


REF = {"printed": printed_rules, "monotone": monotone_rules}


@pytest.fixture(scope="module")
def surfaces():
    return {t: ctl.surface(t) for t in ctl.TABLES}


def test_rule_tables_match_transcription():
    assert ctl.rule_table("printed").tolist() == printed_rules()
    assert ctl.rule_table("monotone").tolist() == monotone_rules()
    assert ctl.rule_labels("printed")[3] == ["PB", "PS", "PM", "ZO", "NM", "NS", "NB"]
    # E = PB, dE = ZO -> NB (negative): too shallow gives a negative deflection.
    assert ctl.rule_labels("printed")[3][6] == "NB"


@pytest.mark.parametrize("table", ctl.TABLES)
def test_exact_surface_matches_numpy_reference(surfaces, table):
    rules = REF[table]()
    ref = np.array([[ref_mamdani(rules, e, d) for e in range(-9, 10)] for d in range(-9, 10)])
    np.testing.assert_allclose(surfaces[table], ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("table", ctl.TABLES)
def test_exact_random_inputs_scaled_by_gains(table):
    rng = np.random.default_rng(4)
    rules = REF[table]()
    k_e, k_d, k_u = 0.8, 2.5, math.radians(1.3)
    params = ctl.fuzzy_params(table=table, depth_gains=(k_e, k_d, k_u),
                              pitch_gains=(30.0, 12.0, math.radians(0.7)),
                              delta_min=-3.0, delta_max=3.0, rate_limit=1e3)
    f = jax.jit(lambda e, d: ctl.fuzzy_z(params.depth, k_e * e, k_d * d, "exact"))
    step = jax.jit(lambda s, c, m: ctl.step(params, s, 0.0, 0.1, c, m))
    for _ in range(60):
        e, de = rng.uniform(-14.0, 14.0), rng.uniform(-5.0, 5.0)
        zr = ref_mamdani(rules, k_e * e, k_d * de)
        assert abs(float(f(e, de)) - zr) < 1e-12
        # Through the step interface: positional, trim 0.1 rad, previous error chosen so
        # that (E - E_prev) / dt = de.
        meas = jnp.array([100.0, 0.0])
        cmd = meas + jnp.array([e, 0.0])
        state = ctl.init_state(params, jnp.array([0.1, 0.0]), meas)
        state = dataclasses.replace(state, prev_error=jnp.array([e - de * 0.1, 0.0]),
                                    started=jnp.asarray(1.0))
        _, delta = step(state, cmd, meas)
        assert abs(float(delta[0]) - (0.1 + k_u * zr)) < 1e-12


def test_odd_symmetry_and_corners(surfaces):
    for table, z in surfaces.items():
        # z(-E, -dE) = -z(E, dE): both tables are odd functions of the index sum.
        np.testing.assert_allclose(z[::-1, ::-1], -z, atol=1e-12, err_msg=table)
        # Saturation: the corners give the centroid of the clipped end set, 25/3.
        assert z[0, 0] == pytest.approx(25.0 / 3.0, abs=1e-12)
        assert z[-1, -1] == pytest.approx(-25.0 / 3.0, abs=1e-12)
        assert z.max() == pytest.approx(25.0 / 3.0) and z.min() == pytest.approx(-25.0 / 3.0)
        loop = ctl.default_loop(table)
        for far in (12.0, 40.0, 1e6):   # beyond the grid: clipped to the corner
            assert float(ctl.fuzzy_z(loop, far, far)) == pytest.approx(z[-1, -1], abs=1e-12)
            assert float(ctl.fuzzy_z(loop, -far, -far)) == pytest.approx(z[0, 0], abs=1e-12)
    # The monotone table's rules are non-increasing in E and dE, and so is z along the axes
    # (the centroid ripples slightly inside the saturated corners); the printed one is not.
    zm, zp = surfaces["monotone"], surfaces["printed"]
    rm = ctl.rule_table("monotone")
    assert np.all(np.diff(rm, axis=0) <= 0) and np.all(np.diff(rm, axis=1) <= 0)
    assert np.all(np.diff(zm[9]) < 0) and np.all(np.diff(zm[:, 9]) < 0)
    assert np.any(np.diff(zp[9]) > 0.1)
    assert np.abs(zp - zm).max() == pytest.approx(3.0, abs=1e-9)


@pytest.mark.parametrize("table", ctl.TABLES)
def test_smooth_converges_to_exact(surfaces, table):
    diffs = [np.abs(ctl.surface(table, "smooth", tau) - surfaces[table]).max()
             for tau in (0.3, 0.1, 0.01, 1e-3, 1e-5)]
    assert all(b < a for a, b in zip(diffs, diffs[1:], strict=False)), diffs
    assert diffs[-1] < 1e-3, diffs


def _smooth_params(table="printed"):
    return ctl.fuzzy_params(mode="smooth", table=table, smoothing=0.5,
                            depth_gains=(0.9, 2.2, 0.02), pitch_gains=(25.0, 8.0, 0.015),
                            delta_min=-2.0, delta_max=2.0, rate_limit=100.0)


def _smooth_objective(params):
    """Sum of deflections of two steps over a few non-integer operating points."""
    cmds = jnp.array([[103.7, 0.02], [96.1, -0.07], [100.4, 0.11], [111.0, -0.3]])
    meas = jnp.array([[100.0, -0.03], [101.2, 0.05], [99.0, 0.0], [100.0, 0.1]])

    def one(c, m):
        s = ctl.init_state(params, jnp.array([0.1, -0.05]), m - 0.3)
        s, d1 = ctl.step(params, s, 0.0, 0.1, c, m)
        _, d2 = ctl.step(params, s, 0.1, 0.1, c + 0.2, m + 0.1)
        return jnp.sum(d1 * jnp.array([1.0, 2.0])) + jnp.sum(d2)

    return jnp.sum(jax.vmap(one)(cmds, meas))


def test_smooth_gradients_match_finite_differences():
    params = _smooth_params()
    flat, unravel = ravel_pytree(params)
    f = jax.jit(lambda v: _smooth_objective(unravel(v)))
    g = np.asarray(jax.jit(jax.grad(f))(flat))
    assert np.all(np.isfinite(g))
    grads = unravel(g)
    for loop in (grads.depth, grads.pitch):   # every fuzzy parameter influences the output
        for name in ("K_E", "K_D", "K_U", "out_width"):
            assert float(jnp.abs(getattr(loop, name))) > 0, name
        for name in ("centres", "widths", "consequents"):
            assert float(jnp.max(jnp.abs(getattr(loop, name)))) > 0, name
    assert float(jnp.abs(grads.smoothing)) > 0
    h = 1e-6
    eye = h * jnp.eye(flat.size)
    fv = jax.jit(jax.vmap(f))
    fd = np.asarray(fv(flat + eye) - fv(flat - eye)) / (2 * h)
    scale = np.maximum(np.abs(g), 1e-3 * np.abs(g).max())
    rel = np.abs(g - fd) / scale
    assert rel.max() < 1e-5, (rel.max(), int(rel.argmax()))


def test_smooth_gradient_wrt_inputs_finite():
    params = _smooth_params("monotone")

    def out(cmd, meas):
        s = ctl.init_state(params, jnp.zeros(2), meas)
        return jnp.sum(ctl.step(params, s, 0.0, 0.1, cmd, meas)[1])

    grad = jax.jit(jax.grad(out, argnums=(0, 1)))
    for cmd in ([100.0, 0.0], [109.0, 0.3], [100.0 + 1e-9, 0.0]):   # incl. grade points
        gc, gm = grad(jnp.array(cmd), jnp.array([100.0, 0.0]))
        assert np.all(np.isfinite(gc)) and np.all(np.isfinite(gm))


ALL_CONTROLLERS = [
    *(ctl.fuzzy_params(mode=m, table=t, output_form=o)
      for m in ctl.MODES for t in ctl.TABLES for o in ctl.OUTPUT_FORMS),
    ctl.pid_params(),
    ctl.pid_params(ki=(0.01, 0.1)),
]


@pytest.mark.parametrize("params", ALL_CONTROLLERS)
def test_signs(params):
    trim = jnp.array([math.radians(7.0), math.radians(0.4)])
    meas = jnp.array([250.0, 0.0])
    # Too shallow (commanded depth 260 m > depth 250 m) -> main wing below trim (down force).
    s = ctl.init_state(params, trim, meas)
    s, d = ctl.step(params, s, 0.0, 0.1, jnp.array([260.0, 0.0]), meas)
    _, d = ctl.step(params, s, 0.1, 0.1, jnp.array([260.0, 0.0]), meas)
    assert float(d[0]) < float(trim[0])
    assert float(d[1]) == pytest.approx(float(trim[1]), abs=1e-9)
    # Nose down (pitch -2 deg < 0 commanded) -> tail below trim, which pitches the nose up.
    meas2 = jnp.array([250.0, math.radians(-2.0)])
    s = ctl.init_state(params, trim, meas2)
    s, d = ctl.step(params, s, 0.0, 0.1, jnp.array([250.0, 0.0]), meas2)
    _, d = ctl.step(params, s, 0.1, 0.1, jnp.array([250.0, 0.0]), meas2)
    assert float(d[1]) < float(trim[1])
    assert float(d[0]) == pytest.approx(float(trim[0]), abs=1e-9)
    # From zero trim the deflections are negative.
    s = ctl.init_state(params, jnp.zeros(2), jnp.array([250.0, -0.03]))
    _, d = ctl.step(params, s, 0.0, 0.1, jnp.array([255.0, 0.0]), jnp.array([250.0, -0.03]))
    assert float(d[0]) < 0 and float(d[1]) < 0


@pytest.mark.parametrize("params", [
    ctl.fuzzy_params(output_form="incremental", depth_gains=(1.0, 1.0, 0.2)),
    ctl.fuzzy_params(mode="smooth", depth_gains=(1.0, 1.0, 0.2), pitch_gains=(5.0, 1.0, 0.2)),
    ctl.fuzzy_params(delta_min=(-0.2, -0.3), delta_max=(0.1, 0.25), rate_limit=(0.05, 0.3),
                     depth_gains=(1.0, 1.0, 0.2), pitch_gains=(5.0, 1.0, 0.2)),
    ctl.fuzzy_params(mode="smooth", limit_smoothing=1e-3, depth_gains=(1.0, 1.0, 0.2)),
    ctl.pid_params(kp=(1.0, 5.0), ki=(0.5, 1.0)),
])
def test_rate_and_deflection_limits(params):
    dt = 0.1
    n = 200
    t = np.arange(n) * dt
    cmd = np.stack([100.0 + 30.0 * np.sign(np.sin(2 * np.pi * t / 12.0)),
                    0.5 * np.sign(np.cos(2 * np.pi * t / 10.0))], axis=1)
    meas = jnp.array([100.0, 0.0])

    def body(s, c):
        s, d = ctl.step(params, s, 0.0, dt, c, meas)
        return s, d

    s0 = ctl.init_state(params, jnp.zeros(2), meas)
    _, d = jax.lax.scan(body, s0, jnp.asarray(cmd))
    d = np.asarray(d)
    lo, hi = np.asarray(params.delta_min), np.asarray(params.delta_max)
    rate = np.asarray(params.rate_limit)
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)
    steps = np.abs(np.diff(np.vstack([np.zeros(2), d]), axis=0))
    assert np.all(steps <= rate * dt + 1e-12)
    assert np.any(steps > 0.9 * rate * dt)       # the rate limit is reached
    reach = np.isclose(d, lo, atol=2e-2 * (hi - lo)) | np.isclose(d, hi, atol=2e-2 * (hi - lo))
    assert np.any(reach)                          # and the deflection limit


def test_integral_action_of_the_positional_form_and_its_anti_windup():
    """With the fuzzy surface at zero (|K_E E| < 1/2 grade, exact mode), the deflection
    is delta_trim - K_I int E dt exactly; once the next step would pass the deflection
    limit the integral stops (conditional integration, as for the PID), so the output
    holds its last value inside the limit and leaves it as soon as the error reverses."""
    dt, error, k_i = 0.1, 0.05, 0.2  # s, m, rad/(m s): 1e-3 rad per step
    params = ctl.fuzzy_params(depth_gains=(1.0, 1.0, 0.02), pitch_gains=(1.0, 1.0, 0.02),
                              integral_gains=(k_i, 0.0), delta_min=-0.0505, delta_max=0.0505)
    meas = jnp.array([100.0, 0.0])
    s = ctl.init_state(params, jnp.zeros(2), meas)
    deflections, integrals = [], []
    for _ in range(80):
        s, d = ctl.step(params, s, 0.0, dt, meas + jnp.array([error, 0.0]), meas)
        deflections.append(float(d[0]))
        integrals.append(float(s.integral[0]))
    n = np.minimum(np.arange(1, 81), 50)  # step 51 would pass -0.0505 rad
    np.testing.assert_allclose(deflections, -k_i * error * dt * n, rtol=1e-12)
    np.testing.assert_allclose(integrals, error * dt * n, rtol=1e-12)
    # the error reverses: the deflection leaves the limit at once
    s, d = ctl.step(params, s, 0.0, dt, meas - jnp.array([error, 0.0]), meas)
    assert float(d[0]) > deflections[-1]
    # no integral gain: the paper's controller, the same deflections as before it existed
    p0 = ctl.fuzzy_params(depth_gains=(30.0, 1.0, 0.02))
    s0 = ctl.init_state(p0, jnp.zeros(2), meas)
    _, d0 = ctl.step(p0, s0, 0.0, dt, meas + jnp.array([error, 0.0]), meas)
    z = ctl.fuzzy_z(p0.depth, 30.0 * error, 0.0)  # first step: no error rate
    step_max = float(p0.rate_limit[0]) * dt
    assert float(d0[0]) == float(jnp.clip(0.02 * z, -step_max, step_max)) != 0.0


def test_default_limits():
    p = ctl.fuzzy_params()
    np.testing.assert_allclose(p.delta_max, [math.radians(25.0)] * 2)
    np.testing.assert_allclose(p.delta_min, [-math.radians(25.0)] * 2)
    np.testing.assert_allclose(p.rate_limit, [math.radians(10.0)] * 2)


def test_first_step_has_no_derivative_kick():
    p = ctl.fuzzy_params(depth_gains=(1.0, 10.0, 0.01))
    meas = jnp.array([253.6, 0.0])
    s = ctl.init_state(p, jnp.zeros(2), meas)
    # A command jump at switch-on: dE at the first step is from the measurement only (0).
    s, d = ctl.step(p, s, 300.0, 0.1, jnp.array([256.6, 0.0]), meas)
    z = float(ctl.fuzzy_z(p.depth, 3.0, 0.0))
    assert float(d[0]) == pytest.approx(max(-math.radians(1.0), 0.01 * z))
    assert float(s.started) == 1.0 and float(s.prev_error[0]) == pytest.approx(3.0)


@pytest.mark.parametrize("kwargs, field", [
    (dict(table="upside-down"), "controller.table"),
    (dict(mode="fast"), "controller.mode"),
    (dict(output_form="velocity"), "controller.output_form"),
    (dict(depth_gains=(0.0, 1.0, 1.0)), "controller.depth.K_E"),
    (dict(depth_gains=(1.0, -1.0, 1.0)), "controller.depth.K_D"),
    (dict(pitch_gains=(1.0, 1.0, -0.1)), "controller.pitch.K_U"),
    (dict(pitch_gains=(1.0, 1.0)), "controller.pitch_gains"),
    (dict(delta_min=0.3, delta_max=0.3), "controller.delta_min/delta_max"),
    (dict(delta_min=(-0.3, 0.5), delta_max=(0.3, 0.4)), "controller.delta_min/delta_max"),
    (dict(rate_limit=0.0), "controller.rate_limit"),
    (dict(mode="smooth", smoothing=0.0), "controller.smoothing"),
    (dict(limit_smoothing=-1.0), "controller.limit_smoothing"),
])
def test_bad_fuzzy_input(kwargs, field):
    with pytest.raises(ConfigError) as info:
        ctl.fuzzy_params(**kwargs)
    assert info.value.field == field


def test_bad_inputs_other():
    with pytest.raises(ConfigError, match="controller.table"):
        ctl.surface("upside-down")
    with pytest.raises(ConfigError, match="controller.table"):
        ctl.rule_table("Printed")
    with pytest.raises(ConfigError, match="controller.kp"):
        ctl.pid_params(kp=(-1.0, 1.0))
    with pytest.raises(ConfigError, match="delta_min/delta_max"):
        ctl.pid_params(delta_min=0.5, delta_max=-0.5)
    p = ctl.fuzzy_params()
    bad = dataclasses.replace(p, depth=dataclasses.replace(p.depth, widths=-p.depth.widths))
    with pytest.raises(ConfigError, match="controller.depth.widths"):
        ctl.validate_params(bad)


def test_params_are_pytrees_and_jit():
    p = ctl.fuzzy_params(mode="smooth")
    leaves = jax.tree_util.tree_leaves(p)
    assert all(jnp.asarray(x).dtype == jnp.float64 for x in leaves)
    f = jax.jit(lambda p, s: ctl.step(p, s, 0.0, 0.1, jnp.array([101.0, 0.0]),
                                      jnp.array([100.0, 0.0])))
    s, d = f(p, ctl.init_state(p, jnp.zeros(2), jnp.array([100.0, 0.0])))
    assert d.shape == (2,) and d.dtype == jnp.float64


def test_controller_surface_cli(tmp_path, surfaces):
    csv = tmp_path / "s.csv"
    assert controller_surface_main(["--table", "monotone", "--csv", str(csv)]) == 0
    lines = csv.read_text().splitlines()
    assert lines[0] == "dE\\E," + ",".join(str(g) for g in range(-9, 10))
    assert len(lines) == 20 and lines[1].startswith("-9,") and lines[-1].startswith("9,")
    z = np.array([[float(v) for v in line.split(",")[1:]] for line in lines[1:]])
    np.testing.assert_allclose(z, surfaces["monotone"], atol=1e-6)
    png = tmp_path / "s.png"
    assert controller_surface_main(["--csv", str(csv), "--png", str(png)]) == 0
    assert png.stat().st_size > 0
    z = np.array([[float(v) for v in line.split(",")[1:]]
                  for line in csv.read_text().splitlines()[1:]])
    np.testing.assert_allclose(z, surfaces["printed"], atol=1e-6)
    with pytest.raises(SystemExit):
        controller_surface_main(["--table", "nope", "--csv", str(csv)])
    assert controller_surface_main(["--mode", "smooth", "--smoothing", "0",
                                    "--csv", str(csv)]) == 2
