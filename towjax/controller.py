"""Depth and pitch controllers of the towed vehicle: the paper's fuzzy controller and a PID.

Two loops (``docs/controller.md``):

* depth loop: E_h = h_d - h (m, depth positive down) drives the main wing delta_m;
* pitch loop: E_theta = theta_d - theta (rad, nose up positive) drives the tail delta_t.

Both loops use dE(i) = (E(i) - E(i-1)) / dt (the paper's Eqs. 18-19 are misprinted).

Fuzzy controller (Mamdani, the paper's Table 2 and Eq. 20), in one of two modes:

* ``"exact"`` (paper-exact): x = clip(round(K_E E), -9, 9), y = clip(round(K_D dE), -9, 9);
  seven isosceles triangles NB..PB centred at -9, -6, ..., 9 with half-width 3; rule
  strength min(mu_E, mu_dE); min implication; max aggregation; centroid over the 19
  grades -9..9 -> z in [-9, 9].
* ``"smooth"``: the same structure with every non-smooth operation replaced by a smooth
  one of temperature ``smoothing`` (grades): no rounding, softplus clipping, smoothed
  triangles, softmax-weighted smooth min / max. As ``smoothing -> 0`` it reproduces the
  exact mode on the 19 x 19 integer grid. Input-set centres and widths and the rule
  consequents (output-set centres, one per rule) are parameters.

The exact mode evaluates the same parameters with hard operations, so with the default
parameters it is the paper's controller.

Rule tables (rows dE = NB..PB, columns E = NB..PB; both are functions of the sum of the
two set indices s = i_E + i_dE, each index in -3..3):

* ``"printed"``: Table 2 as printed; output index -3 (NB) for s >= 3, NS for s = 2, NM for
  s = 1, ZO for s = 0 and the mirror images for s < 0. Compared with a monotone table the
  labels PS/PM and NS/NM are swapped. It is still odd (f(-s) = -f(s)), so the controller
  output is odd-symmetric, z(-E, -dE) = -z(E, dE), but not monotone in E.
* ``"monotone"``: output index clip(-s, -3, 3).

Sign: a positive depth error (vehicle too shallow) gives a negative z and, with positive
K_U, a negative main-wing deflection (positive deflection lifts: ``docs/model.md``,
the towed vehicle).
A positive pitch error (nose below the command) gives a negative tail deflection, which
pushes the tail down and pitches the nose up.

Output forms: ``"positional"`` delta = delta_trim + K_U z (K_U in rad per grade) or
``"incremental"`` delta_i = delta_{i-1} + K_U z dt (K_U in rad/s per grade); then a deflection
limit delta_min <= delta <= delta_max and a rate limit |delta_i - delta_{i-1}| <=
rate_limit dt (defaults +-25 deg and 10 deg/s).

Both are :class:`AbstractController` subclasses (their control law in
``raw_deflection``, their checks in ``check``); the step interface they share::

    state = init_state(params, delta_trim, measurement)
    state, deflections = step(params, state, t, dt, command, measurement)

with command and measurement = (depth m, pitch rad) and deflections = (main wing, tail)
in rad. Everything is pure JAX and traceable inside ``lax.scan``; validation
(:func:`validate_params`) runs at the Python entry points only.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.checks import is_traced
from towjax.errors import ConfigError

#: The 19 grades of the universe of discourse, -9..9.
GRADES = np.arange(-9.0, 10.0)
#: Centres of the seven fuzzy sets NB, NM, NS, ZO, PS, PM, PB on the grade universe.
SET_CENTRES = np.array([-9.0, -6.0, -3.0, 0.0, 3.0, 6.0, 9.0])
#: Half-width of the isosceles triangles, grades.
SET_HALF_WIDTH = 3.0
#: Labels of the seven sets (the paper prints NL/PL for NB/PB).
SET_LABELS = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")
#: Clipping bound of the scaled inputs, grades.
GRADE_LIMIT = 9.0

TABLES = ("printed", "monotone")
MODES = ("exact", "smooth")
OUTPUT_FORMS = ("positional", "incremental")

DEFAULT_DEFLECTION_LIMIT = math.radians(25.0)
DEFAULT_RATE_LIMIT = math.radians(10.0)
DEFAULT_SMOOTHING = 0.05


def _index_sum() -> np.ndarray:
    """s[j, i] = (i - 3) + (j - 3): row j = dE set, column i = E set."""
    idx = np.arange(7) - 3
    return idx[None, :] + idx[:, None]


def rule_table(table: str) -> np.ndarray:
    """Output set index (0..6 = NB..PB) of each rule; (7, 7), rows dE NB..PB, columns E.

    Args:
        table: ``"printed"`` (the paper's Table 2 as printed) or ``"monotone"``.
    """
    if table not in TABLES:
        raise ConfigError("controller.table", table, f"one of {', '.join(TABLES)}")
    s = _index_sum()
    out = np.clip(-s, -3, 3)
    if table == "printed":
        swap = {1: 2, 2: 1, -1: -2, -2: -1}
        out = np.vectorize(lambda o: swap.get(int(o), int(o)))(out)
    return (out + 3).astype(int)


def rule_labels(table: str) -> list[list[str]]:
    """The rule table as labels (rows dE NB..PB, columns E NB..PB)."""
    return [[SET_LABELS[k] for k in row] for row in rule_table(table)]


def table_consequents(table: str) -> np.ndarray:
    """Output-set centres (grades) of the 49 rules, (7, 7), rows dE, columns E."""
    return SET_CENTRES[rule_table(table)]


# --------------------------------------------------------------------------- parameters


class AbstractController(abc.ABC):
    """A depth and attitude controller of the two movable surfaces (main wing, tail):
    a frozen dataclass registered as a PyTree, its parameters the leaves.

    Subclasses hold ``delta_min``, ``delta_max`` ((2,) deflection limits, rad),
    ``rate_limit`` ((2,) rad/s) and the static ``limit_smoothing`` (rad; 0 for hard
    limits), and provide :meth:`raw_deflection` (the control law before the limits)
    and :meth:`check`; :func:`step` applies the limits and carries the state.
    """

    @abc.abstractmethod
    def raw_deflection(self, state: ControllerState, error: Array, d_error: Array,
                       dt: Array) -> tuple[Array, Array]:
        """(deflections before the limits (2,) rad, new integral (2,)) for the error
        E = command - measurement (2,) (m, rad) and its rate dE (2,) (m/s, rad/s)."""

    @abc.abstractmethod
    def check(self) -> None:
        """ConfigError naming the first invalid parameter (``controller.<key>``); call
        it on concrete parameters at a Python entry point."""

    def integrate(self, base: Array, k_i: Array, state: ControllerState, error: Array,
                  dt: Array) -> tuple[Array, Array]:
        """``(base - k_i int E dt, new integral)`` with conditional integration (the
        anti-windup of every controller with integral action): the integral is frozen
        while the output would be beyond a deflection limit in the direction the
        integral term pushes."""
        new_integral = state.integral + error * dt
        raw = base - k_i * new_integral
        pushes = -k_i * error
        saturated = ((raw > self.delta_max) & (pushes > 0)) | (
            (raw < self.delta_min) & (pushes < 0))
        integral = jnp.where(saturated, state.integral, new_integral)
        return base - k_i * integral, integral

    def limit(self, delta: Array, prev: Array, dt: Array) -> Array:
        """Deflection limit, then rate limit: with prev inside the limits the result
        lies between prev and the limited target, so both limits hold (also for soft
        limits)."""
        step_max = self.rate_limit * dt
        ls = self.limit_smoothing
        if ls > 0:
            delta = _sclip(delta, self.delta_min, self.delta_max, ls)
            return _sclip(delta, prev - step_max, prev + step_max, ls)
        delta = jnp.clip(delta, self.delta_min, self.delta_max)
        return jnp.clip(delta, prev - step_max, prev + step_max)

    def check_limits(self) -> None:
        """The deflection and rate limits (shared by every controller)."""
        lo, hi = np.asarray(self.delta_min), np.asarray(self.delta_max)
        _check("controller.delta_min", lo, lo.shape == (2,) and bool(np.all(np.isfinite(lo))),
               "two finite deflection limits, rad")
        _check("controller.delta_max", hi, hi.shape == (2,) and bool(np.all(np.isfinite(hi))),
               "two finite deflection limits, rad")
        if not np.all(lo < hi):
            raise ConfigError("controller.delta_min/delta_max", (lo.tolist(), hi.tolist()),
                              "delta_min < delta_max for both surfaces")
        rate = np.asarray(self.rate_limit)
        _check("controller.rate_limit", rate, rate.shape == (2,) and bool(np.all(rate > 0)),
               "two positive rate limits, rad/s")
        _check("controller.limit_smoothing", self.limit_smoothing,
               self.limit_smoothing >= 0 and math.isfinite(self.limit_smoothing),
               "a number >= 0 (rad; 0 = hard limits)")



@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FuzzyLoop:
    """Gains and fuzzy sets of one loop (depth -> main wing or pitch -> tail).

    Attributes:
        K_E: error gain, grades per unit of error (1/m for depth, 1/rad for pitch), > 0.
        K_D: error-rate gain, grades per unit of error rate (s/m or s/rad), >= 0.
        K_U: output gain, rad per grade (positional) or rad/s per grade (incremental), > 0.
        centres: (2, 7) input-set centres, grades; row 0 for E, row 1 for dE.
        widths: (2, 7) input-set half-widths, grades, > 0.
        consequents: (7, 7) output-set centre of each rule, grades (rows dE, columns E).
        out_width: half-width of the output sets, grades, > 0.
        K_I: integral gain of the positional form, >= 0, rad per unit of error and s
            (rad/(m s) depth, rad/(rad s) pitch): delta = delta_trim + K_U z - K_I int E
            dt, the integral frozen while the output is beyond a deflection limit in the
            direction it pushes (anti-windup, as for :class:`PIDParams`). 0 (the
            default): the paper's controller. Must be 0 for the incremental form, which
            integrates already.
    """

    K_E: Array
    K_D: Array
    K_U: Array
    centres: Array
    widths: Array
    consequents: Array
    out_width: Array
    K_I: Array = dataclasses.field(default_factory=lambda: jnp.zeros((), jnp.float64))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FuzzyParams(AbstractController):
    """All parameters of the two-loop fuzzy controller (one PyTree for ``jax.grad``).

    Attributes:
        depth: :class:`FuzzyLoop` of the depth loop (main wing).
        pitch: :class:`FuzzyLoop` of the pitch loop (tail).
        delta_min, delta_max: (2,) deflection limits (main wing, tail), rad.
        rate_limit: (2,) deflection-rate limits, rad/s, > 0.
        smoothing: temperature of the smooth mode, grades, > 0 (unused in exact mode).
        mode: (static) ``"exact"`` or ``"smooth"``.
        table: (static) rule-table name the consequents were initialised from.
        output_form: (static) ``"positional"`` or ``"incremental"``.
        limit_smoothing: (static) 0 for hard deflection limits; > 0 (rad) for softplus
            limits (smooth, strictly inside the limits).
    """

    depth: FuzzyLoop
    pitch: FuzzyLoop
    delta_min: Array
    delta_max: Array
    rate_limit: Array
    smoothing: Array
    mode: str = dataclasses.field(default="exact", metadata=dict(static=True))
    table: str = dataclasses.field(default="printed", metadata=dict(static=True))
    output_form: str = dataclasses.field(default="positional", metadata=dict(static=True))
    limit_smoothing: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    def raw_deflection(self, state: ControllerState, error: Array, d_error: Array,
                       dt: Array) -> tuple[Array, Array]:
        """The fuzzy law per loop: z from the scaled inputs (K_E E, K_D dE), then
        delta_trim + K_U z - K_I int E dt (positional; anti-windup as for the PID) or
        delta(i-1) + K_U z dt (incremental)."""
        loops = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), self.depth, self.pitch)
        z = jax.vmap(lambda lp, e, de: fuzzy_z(lp, lp.K_E * e, lp.K_D * de, self.mode,
                                               self.smoothing))(loops, error, d_error)
        if self.output_form == "positional":
            return self.integrate(state.delta_trim + loops.K_U * z, loops.K_I, state, error,
                                  dt)
        if self.output_form == "incremental":
            return state.prev_deflection + loops.K_U * z * dt, state.integral
        raise ConfigError("controller.output_form", self.output_form,
                          f"one of {', '.join(OUTPUT_FORMS)}")

    def check(self) -> None:
        """Names (mode, table, output_form), gains (K_E, K_U > 0, K_D >= 0), sets
        ((2, 7) centres, positive widths, (7, 7) consequents, positive out_width), the
        smooth mode's temperature and the limits."""
        _check_name("controller.mode", self.mode, MODES)
        _check_name("controller.table", self.table, TABLES)
        _check_name("controller.output_form", self.output_form, OUTPUT_FORMS)
        for loop_name in ("depth", "pitch"):
            loop = getattr(self, loop_name)
            f = f"controller.{loop_name}"
            for name, strict in (("K_E", True), ("K_D", False), ("K_U", True)):
                g = np.asarray(getattr(loop, name))
                ok = g.shape == () and bool(np.isfinite(g)) and (g > 0 if strict else g >= 0)
                _check(f"{f}.{name}", g, ok, "a finite gain > 0" if strict else
                       "a finite gain >= 0")
            c, w = np.asarray(loop.centres), np.asarray(loop.widths)
            _check(f"{f}.centres", c, c.shape == (2, 7) and bool(np.all(np.isfinite(c))),
                   "a (2, 7) array of finite set centres, grades")
            _check(f"{f}.widths", w, w.shape == (2, 7) and bool(np.all(w > 0)),
                   "a (2, 7) array of positive half-widths, grades")
            q = np.asarray(loop.consequents)
            _check(f"{f}.consequents", q, q.shape == (7, 7) and bool(np.all(np.isfinite(q))),
                   "a (7, 7) array of finite output-set centres, grades")
            ow = np.asarray(loop.out_width)
            _check(f"{f}.out_width", ow, ow.shape == () and bool(ow > 0),
                   "a positive half-width, grades")
        ki = np.array([np.asarray(self.depth.K_I), np.asarray(self.pitch.K_I)])
        _check("controller.integral_gains", ki, ki.shape == (2,) and bool(np.all(ki >= 0))
               and bool(np.all(np.isfinite(ki))), "two finite gains >= 0 (depth, pitch)")
        _check("controller.integral_gains", ki, self.output_form == "positional"
               or not np.any(ki > 0), "zero for the incremental output form (it integrates "
               "already)")
        sm = np.asarray(self.smoothing)
        _check("controller.smoothing", sm, sm.shape == () and bool(np.isfinite(sm)) and
               (bool(sm > 0) or self.mode == "exact"), "a finite temperature > 0, grades")
        self.check_limits()


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PIDParams(AbstractController):
    """A PID baseline with the fuzzy controller's interface and sign convention.

    delta = delta_trim - (kp E + ki int E dt + kd dE), per loop, then the same rate and
    deflection limits. Positive gains give the fuzzy controller's signs (too shallow ->
    negative main wing; nose down -> negative tail). The integral is frozen while the
    output is saturated in the direction of the error (anti-windup).

    Attributes:
        kp: (2,) rad per unit error (rad/m depth, rad/rad pitch), >= 0.
        ki: (2,) rad per unit error per s, >= 0.
        kd: (2,) rad per unit error rate (rad s/m, rad s/rad), >= 0.
        delta_min, delta_max: (2,) deflection limits, rad.
        rate_limit: (2,) rad/s, > 0.
        limit_smoothing: (static) as for :class:`FuzzyParams`.
    """

    kp: Array
    ki: Array
    kd: Array
    delta_min: Array
    delta_max: Array
    rate_limit: Array
    limit_smoothing: float = dataclasses.field(default=0.0, metadata=dict(static=True))

    def raw_deflection(self, state: ControllerState, error: Array, d_error: Array,
                       dt: Array) -> tuple[Array, Array]:
        """delta_trim - (kp E + ki int E dt + kd dE), the integral frozen while the
        output is saturated in the direction it pushes (anti-windup)."""
        return self.integrate(state.delta_trim - (self.kp * error + self.kd * d_error),
                              self.ki, state, error, dt)

    def check(self) -> None:
        """kp, ki, kd two finite gains >= 0 each (depth, pitch); the limits."""
        for name in ("kp", "ki", "kd"):
            g = np.asarray(getattr(self, name))
            _check(f"controller.{name}", g, g.shape == (2,) and bool(np.all(g >= 0))
                   and bool(np.all(np.isfinite(g))), "two finite gains >= 0 (depth, pitch)")
        self.check_limits()


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerState:
    """Controller memory carried through the scan.

    Attributes:
        prev_error: (2,) E(i-1), (m, rad).
        prev_measurement: (2,) measurement of the previous step, (m, rad).
        prev_deflection: (2,) delta(i-1), rad.
        delta_trim: (2,) trim deflections of the positional form, rad.
        integral: (2,) int E dt (PID only), (m s, rad s).
        started: 0.0 before the first step, 1.0 after. At the first step the previous
            error is unknown and dE = -(meas(i) - meas(i-1)) / dt (command held).
    """

    prev_error: Array
    prev_measurement: Array
    prev_deflection: Array
    delta_trim: Array
    integral: Array
    started: Array


def _f64(x: object, shape: tuple[int, ...] | None = None) -> Array:
    a = jnp.asarray(x, dtype=jnp.float64)
    if shape is not None:
        a = jnp.broadcast_to(a, shape)
    return a


def default_loop(table: str = "printed", K_E: float = 1.0, K_D: float = 1.0,
                 K_U: float = math.radians(1.0)) -> FuzzyLoop:
    """A loop with the paper's sets and the consequents of ``table``."""
    return FuzzyLoop(
        K_E=_f64(K_E), K_D=_f64(K_D), K_U=_f64(K_U),
        centres=_f64(np.stack([SET_CENTRES, SET_CENTRES])),
        widths=_f64(np.full((2, 7), SET_HALF_WIDTH)),
        consequents=_f64(table_consequents(table)),
        out_width=_f64(SET_HALF_WIDTH),
    )


#: The gains' units in configurations and presets (``[controller] depth_gains``,
#: ``pitch_gains``): depth K_E grades/m, K_D grades/(m/s), K_U deg/grade; pitch K_E
#: grades/deg, K_D grades/(deg/s), K_U deg/grade. :class:`FuzzyLoop` holds them per m
#: and per rad, and K_U in rad/grade; :func:`gains_from_config_units` and
#: :func:`gains_to_config_units` are the one conversion between the two.
CONFIG_GAIN_UNITS = {"depth": ("grades/m", "grades/(m/s)", "deg/grade"),
                     "pitch": ("grades/deg", "grades/(deg/s)", "deg/grade")}


def gains_from_config_units(depth: Sequence[float], pitch: Sequence[float]
                            ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(depth_gains, pitch_gains)`` for :func:`fuzzy_params` (K_E, K_D per m or per
    rad, K_U rad/grade) from (K_E, K_D, K_U) in :data:`CONFIG_GAIN_UNITS`."""
    per_rad = 1.0 / math.radians(1.0)
    (dke, dkd, dku), (pke, pkd, pku) = depth, pitch
    return ((float(dke), float(dkd), math.radians(dku)),
            (float(pke) * per_rad, float(pkd) * per_rad, math.radians(pku)))


def gains_to_config_units(depth: Sequence[float], pitch: Sequence[float]
                          ) -> tuple[list[float], list[float]]:
    """The inverse of :func:`gains_from_config_units`: (K_E, K_D, K_U) of each loop in
    :data:`CONFIG_GAIN_UNITS` from :class:`FuzzyLoop`'s units."""
    per_deg = math.radians(1.0)
    (dke, dkd, dku), (pke, pkd, pku) = depth, pitch
    return ([float(dke), float(dkd), math.degrees(dku)],
            [float(pke) * per_deg, float(pkd) * per_deg, math.degrees(pku)])


def integral_gains_from_config_units(gains: Sequence[float]) -> tuple[float, float]:
    """(K_I depth rad/(m s), K_I pitch rad/(rad s)) from ``[controller] integral_gains``
    (deg/(m s), deg/(deg s))."""
    depth, pitch = (float(v) for v in gains)
    return math.radians(depth), pitch


def integral_gains_to_config_units(gains: Sequence[float]) -> list[float]:
    """The inverse of :func:`integral_gains_from_config_units`."""
    depth, pitch = (float(v) for v in np.asarray(gains, dtype=float).ravel())
    return [math.degrees(depth), pitch]


def fuzzy_params(
    *,
    mode: str = "exact",
    table: str = "printed",
    output_form: str = "positional",
    depth_gains: Sequence[float] = (1.0, 3.0, math.radians(1.5)),
    pitch_gains: Sequence[float] = (9.0 / math.radians(3.0), 9.0 / math.radians(3.0),
                                    math.radians(1.0)),
    delta_min: float | Sequence[float] = -DEFAULT_DEFLECTION_LIMIT,
    delta_max: float | Sequence[float] = DEFAULT_DEFLECTION_LIMIT,
    rate_limit: float | Sequence[float] = DEFAULT_RATE_LIMIT,
    smoothing: float = DEFAULT_SMOOTHING,
    limit_smoothing: float = 0.0,
    integral_gains: Sequence[float] = (0.0, 0.0),
) -> FuzzyParams:
    """Validated :class:`FuzzyParams` with the paper's sets and the rules of ``table``.

    Args:
        mode: ``"exact"`` or ``"smooth"``.
        table: ``"printed"`` or ``"monotone"``.
        output_form: ``"positional"`` or ``"incremental"``.
        depth_gains: (K_E 1/m, K_D s/m, K_U rad or rad/s) of the depth loop.
        pitch_gains: (K_E 1/rad, K_D s/rad, K_U rad or rad/s) of the pitch loop.
            The defaults are placeholders (9 grades at 9 m / 3 deg of error); the paper
            gives no gains, so a scenario should choose its own.
        delta_min, delta_max: deflection limits, rad (scalar or (main, tail)).
        rate_limit: deflection-rate limits, rad/s (scalar or (main, tail)).
        smoothing: temperature of the smooth mode, grades.
        limit_smoothing: 0 (hard limits) or the softplus width of the limits, rad.
        integral_gains: (K_I depth rad/(m s), K_I pitch rad/(rad s)) >= 0 of the
            positional form (:class:`FuzzyParams`); (0, 0) is the paper's controller.

    Raises:
        ConfigError: on unknown names, non-positive gains, or limits with min >= max.
    """
    _check_name("controller.table", table, TABLES)
    dg, pg = _gains3("controller.depth_gains", depth_gains), _gains3(
        "controller.pitch_gains", pitch_gains)
    ki = tuple(float(v) for v in np.asarray(integral_gains, dtype=float).ravel())
    if len(ki) != 2:
        raise ConfigError("controller.integral_gains", list(ki), "two gains (depth, pitch)")
    params = FuzzyParams(
        depth=dataclasses.replace(default_loop(table, *dg), K_I=_f64(ki[0])),
        pitch=dataclasses.replace(default_loop(table, *pg), K_I=_f64(ki[1])),
        delta_min=_f64(delta_min, (2,)), delta_max=_f64(delta_max, (2,)),
        rate_limit=_f64(rate_limit, (2,)), smoothing=_f64(smoothing),
        mode=mode, table=table, output_form=output_form,
        limit_smoothing=float(limit_smoothing),
    )
    validate_params(params)
    return params


def pid_params(
    *,
    kp: Sequence[float] = (math.radians(1.5), 1.0),
    ki: Sequence[float] = (0.0, 0.0),
    kd: Sequence[float] = (math.radians(4.5), 0.5),
    delta_min: float | Sequence[float] = -DEFAULT_DEFLECTION_LIMIT,
    delta_max: float | Sequence[float] = DEFAULT_DEFLECTION_LIMIT,
    rate_limit: float | Sequence[float] = DEFAULT_RATE_LIMIT,
    limit_smoothing: float = 0.0,
) -> PIDParams:
    """Validated :class:`PIDParams` (gains per loop (depth, pitch), units as in the class).

    The default gains are placeholders of the same order as the fuzzy defaults.

    Raises:
        ConfigError: on negative gains or limits with min >= max.
    """
    params = PIDParams(kp=_f64(kp, (2,)), ki=_f64(ki, (2,)), kd=_f64(kd, (2,)),
                       delta_min=_f64(delta_min, (2,)), delta_max=_f64(delta_max, (2,)),
                       rate_limit=_f64(rate_limit, (2,)),
                       limit_smoothing=float(limit_smoothing))
    validate_params(params)
    return params


def _gains3(field: str, gains: Sequence[float]) -> tuple[float, float, float]:
    g = tuple(float(v) for v in np.asarray(gains, dtype=float).ravel())
    if len(g) != 3:
        raise ConfigError(field, gains, "three numbers (K_E, K_D, K_U)")
    return g  # type: ignore[return-value]


def _check_name(field: str, value: object, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ConfigError(field, value, f"one of {', '.join(allowed)}")


def _check(field: str, value: object, ok: bool, allowed: str) -> None:
    if not ok:
        raise ConfigError(field, _plain(value), allowed)


def _plain(value: object) -> object:
    a = np.asarray(value)
    return a.item() if a.size == 1 else a.tolist()


def validate_params(params: AbstractController) -> None:
    """Check a controller's parameters at a Python entry point: its own
    :meth:`~AbstractController.check` (skipped when any parameter is traced, e.g. a
    controller built inside ``jax.jit``: there is nothing concrete to check).

    Raises:
        ConfigError: naming the offending field.
    """
    if not isinstance(params, AbstractController):
        raise ConfigError("controller", type(params).__name__,
                          "a controller (FuzzyParams, PIDParams: an AbstractController)")
    if not is_traced(params):
        params.check()


# --------------------------------------------------------------------------- inference


def _tri(x: Array, c: Array, w: Array) -> Array:
    return jnp.maximum(0.0, 1.0 - jnp.abs(x - c) / w)


def _smooth_tri(x: Array, c: Array, w: Array, tau: Array) -> Array:
    # |d| ~ sqrt(d^2 + tau^2) - tau (exact at 0); max(0, a) ~ tau softplus(a / tau).
    d = jnp.sqrt((x - c) ** 2 + tau**2) - tau
    return tau * jax.nn.softplus((1.0 - d / w) / tau)


def _smin(a: Array, b: Array, tau: Array) -> Array:
    """Softmax-weighted smooth min of a and b (lies between min and max)."""
    wa = jax.nn.sigmoid((b - a) / tau)
    return wa * a + (1.0 - wa) * b


def _smax(a: Array, tau: Array, axis: int) -> Array:
    """Softmax-weighted smooth max over ``axis`` (lies between mean and max)."""
    return jnp.sum(a * jax.nn.softmax(a / tau, axis=axis), axis=axis)


def _sclip(x: Array, lo: Array, hi: Array, tau: Array) -> Array:
    """Softplus clip to [lo, hi] of width tau (-> hard clip as tau -> 0)."""
    return x - tau * jax.nn.softplus((x - hi) / tau) + tau * jax.nn.softplus((lo - x) / tau)


def fuzzy_z(loop: FuzzyLoop, x: Array, y: Array, mode: str = "exact",
            smoothing: Array | float = DEFAULT_SMOOTHING) -> Array:
    """The fuzzy inference on *scaled* inputs (grades): z in [-9, 9] grades.

    Args:
        loop: the loop's sets and consequents (gains unused here).
        x: K_E E, grades (scalar).
        y: K_D dE, grades (scalar).
        mode: ``"exact"`` (round, clip, min / max) or ``"smooth"``.
        smoothing: temperature of the smooth mode, grades.
    """
    grades = jnp.asarray(GRADES)
    x, y = jnp.asarray(x, jnp.float64), jnp.asarray(y, jnp.float64)
    if mode == "exact":
        x = jnp.clip(jnp.round(x), -GRADE_LIMIT, GRADE_LIMIT)
        y = jnp.clip(jnp.round(y), -GRADE_LIMIT, GRADE_LIMIT)
        mu_e = _tri(x, loop.centres[0], loop.widths[0])                 # (7,) E sets
        mu_d = _tri(y, loop.centres[1], loop.widths[1])                 # (7,) dE sets
        w = jnp.minimum(mu_d[:, None], mu_e[None, :])                   # (7, 7)
        mu_out = _tri(grades, loop.consequents[..., None], loop.out_width)  # (7, 7, 19)
        agg = jnp.max(jnp.minimum(w[..., None], mu_out), axis=(0, 1))   # (19,)
    elif mode == "smooth":
        tau = jnp.asarray(smoothing, jnp.float64)
        x = _sclip(x, -GRADE_LIMIT, GRADE_LIMIT, tau)
        y = _sclip(y, -GRADE_LIMIT, GRADE_LIMIT, tau)
        mu_e = _smooth_tri(x, loop.centres[0], loop.widths[0], tau)
        mu_d = _smooth_tri(y, loop.centres[1], loop.widths[1], tau)
        w = _smin(mu_d[:, None], mu_e[None, :], tau)
        mu_out = _smooth_tri(grades, loop.consequents[..., None], loop.out_width, tau)
        fired = _smin(w[..., None], mu_out, tau).reshape(49, grades.size)
        agg = _smax(fired, tau, axis=0)
    else:
        raise ConfigError("controller.mode", mode, f"one of {', '.join(MODES)}")
    return jnp.sum(grades * agg) / jnp.sum(agg)


def surface(table: str = "printed", mode: str = "exact",
            smoothing: float = DEFAULT_SMOOTHING) -> np.ndarray:
    """Controller output z (grades) on the 19 x 19 integer grid of scaled inputs (no gains).

    Args:
        table: ``"printed"`` or ``"monotone"``.
        mode: ``"exact"`` (the paper's controller) or ``"smooth"``.
        smoothing: temperature of the smooth mode, grades.

    Returns:
        (19, 19) array, row j for dE = GRADES[j], column i for E = GRADES[i].
    """
    _check_name("controller.table", table, TABLES)
    _check_name("controller.mode", mode, MODES)
    loop = default_loop(table)
    g = jnp.asarray(GRADES)
    f = jax.vmap(jax.vmap(lambda e, d: fuzzy_z(loop, e, d, mode, smoothing),
                          in_axes=(0, None)), in_axes=(None, 0))
    return np.asarray(f(g, g))


# --------------------------------------------------------------------------- step interface


def init_state(params: AbstractController, delta_trim: Array,
               measurement: Array) -> ControllerState:
    """The controller state at switch-on.

    Args:
        params: :class:`FuzzyParams` or :class:`PIDParams`.
        delta_trim: (2,) deflections (main wing, tail) at switch-on, rad; the positional
            form's trim and the starting point of the rate limit.
        measurement: (2,) (depth m, pitch rad) at switch-on.
    """
    del params
    z2 = jnp.zeros(2, jnp.float64)
    trim = _f64(delta_trim, (2,))
    return ControllerState(prev_error=z2, prev_measurement=_f64(measurement, (2,)),
                           prev_deflection=trim, delta_trim=trim, integral=z2,
                           started=jnp.asarray(0.0, jnp.float64))


def step(params: AbstractController, state: ControllerState, t: Array, dt: Array,
         command: Array, measurement: Array) -> tuple[ControllerState, Array]:
    """One control update.

    Args:
        params: :class:`FuzzyParams` or :class:`PIDParams`.
        state: from :func:`init_state` or the previous step.
        t: time, s (unused by these controllers; part of the interface).
        dt: control interval, s (the paper: 0.1 s).
        command: (2,) (commanded depth m, commanded pitch rad).
        measurement: (2,) (depth m, pitch rad).

    Returns:
        (new state, deflections (2,) = (main wing, tail) in rad, within the limits).
    """
    del t
    dt = jnp.asarray(dt, jnp.float64)
    command, measurement = _f64(command, (2,)), _f64(measurement, (2,))
    error = command - measurement
    de_regular = (error - state.prev_error) / dt
    de_first = -(measurement - state.prev_measurement) / dt
    d_error = jnp.where(state.started > 0.5, de_regular, de_first)
    raw, integral = params.raw_deflection(state, error, d_error, dt)
    delta = params.limit(raw, state.prev_deflection, dt)
    new_state = ControllerState(prev_error=error, prev_measurement=measurement,
                                prev_deflection=delta, delta_trim=state.delta_trim,
                                integral=integral, started=jnp.ones_like(state.started))
    return new_state, delta
