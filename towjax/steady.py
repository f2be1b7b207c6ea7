"""Steady towing: the initial condition of every run (docs/model.md: steady state).

1. The terminal's equilibrium gives the cable-end tension and angles (and Z).
2. Shooting: with every cable point moving at the ship velocity S and no
   acceleration, the momentum equations are an ODE in s for (T, vt, vp) (and the
   position), integrated from the body to the ship with RK4. The ODE's right side
   is not written again: it is solved from the same residual F of
   :mod:`towjax.cable` (affine in Y_s) with Y_t = 0.
3. Newton on the discrete equations of the step with Y^i = Y^{i+1} (the same
   :func:`towjax.system.step_residual` with ``steady=True``), so a dynamic run
   started here with nothing changing stays put to round-off.

Currents that vary in space are evaluated at the positions of the previous
pass; the passes repeat until the positions stop changing.
"""

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax._executables import kept
from towjax._xla import ONCE_COMPILE_OPTIONS
from towjax.cable import cable_residual
from towjax.checks import as_array, must_trace
from towjax.errors import ConvergenceError, OutOfWaterError, SlackCableError, TowjaxError
from towjax.frames import cable_frame
from towjax.linalg import solve_small
from towjax.schedules import Schedule, as_schedule
from towjax.schemes import BoxScheme, Scheme
from towjax.solver import NewtonOptions, implicit_solve
from towjax.system import (
    SOLVER_LAYOUT,
    Scales,
    State,
    StepContext,
    TowSystem,
    no_known_levels,
    node_positions,
    prepared,
    step_equations,
)
from towjax.validation import validate_inputs, validate_system


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SteadyState:
    """A steady towed configuration.

    Attributes:
        state: the :class:`~towjax.system.State` at t = 0 (rates zero).
        scales: reference magnitudes used by the Newton solves.
        newton_iterations: Newton updates of the discrete polish (all its passes).
        newton_residual: final max |scaled residual|.
        ok: () bool, the polish converged and every tension is positive (always True
            for a steady state returned by a concrete call that raises on failure).
    """

    state: State
    scales: Scales
    newton_iterations: Array
    newton_residual: Array
    ok: Array


def _ode_rhs(s, x, system: TowSystem, ship_velocity: Array):
    """d/ds of (T, vt, vp, R) in steady towing, from the momentum rows of F."""
    del s
    T, vt, vp, R = x[0], x[1], x[2], x[3:6]
    D = cable_frame(vt, vp)
    y = jnp.concatenate([T[None], D.T @ ship_velocity, jnp.stack([vt, vp])])
    current = system.current.velocity(R, jnp.zeros(()))

    def momentum(d):  # d = (T_s, vt_s, vp_s); the rows are affine in it
        y_s = jnp.concatenate([d[:1], jnp.zeros(3), d[1:]])
        return cable_residual(y, y_s, jnp.zeros(6), current, system.cable, system.water)[3:6]

    base = momentum(jnp.zeros(3))
    K = jax.jacfwd(momentum)(jnp.zeros(3))
    d = solve_small(K, -base)
    stretch = 1.0 + system.cable.strain(T)
    return jnp.concatenate([d, stretch * D[:, 0]])


@partial(jax.jit, static_argnames=("substeps",))
def shoot(system: TowSystem, end: Array, body_position: Array, ship_velocity: Array,
          substeps: int = 8) -> Array:
    """RK4 from the body (s = 0) to the ship; returns (N+1, 6) rows (T, vt, vp, R)."""
    ds = system.cable.segment_lengths()
    x0 = jnp.concatenate([end, body_position])

    def segment(x, dsj):
        h = dsj / substeps

        def rk4(_, x):
            k1 = _ode_rhs(0.0, x, system, ship_velocity)
            k2 = _ode_rhs(0.0, x + 0.5 * h * k1, system, ship_velocity)
            k3 = _ode_rhs(0.0, x + 0.5 * h * k2, system, ship_velocity)
            k4 = _ode_rhs(0.0, x + h * k3, system, ship_velocity)
            return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

        x = lax.fori_loop(0, substeps, rk4, x)
        return x, x

    _, xs = lax.scan(segment, x0, ds)
    return jnp.concatenate([x0[None], xs], axis=0)


def _context(system: TowSystem, scheme: Scheme, old: State, inputs: Array) -> StepContext:
    """Step context of the steady equations (time differences zero, 1/dt = 0)."""
    n_lev = len(scheme.weights())
    t = old.time
    currents = jax.vmap(lambda r: system.current.velocity(r, t))(old.positions)
    body = system.terminal.body_position(old.z, old.positions[0])
    body_current = system.current.velocity(body, t)
    return StepContext(
        old=old, inv_dt=jnp.zeros(()), ship_velocity=system.ship.velocity(t),
        currents=jnp.broadcast_to(currents, (n_lev, *currents.shape)),
        body_currents=jnp.broadcast_to(body_current, (n_lev, 3)),
        inputs=jnp.broadcast_to(inputs, (n_lev, *inputs.shape)),
        known=no_known_levels(system, old))


@kept(static_argnames=("scheme",), compiler_options=ONCE_COMPILE_OPTIONS)
def polish(system: TowSystem, guess: State, scales: Scales, inputs: Array, scheme: Scheme,
           options: NewtonOptions):
    """Newton on the discrete steady equations from ``guess``; returns (state, result)."""
    system = prepared(system)
    ctx = _context(system, scheme, guess, inputs)
    z_scale, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)

    res = implicit_solve(*step_equations(scheme, steady=True), (system, ctx, scales),
                         guess.y / scales.y(), guess.z / z_scale, options, layout=SOLVER_LAYOUT)
    y, z = res.y * scales.y(), res.z * z_scale
    state = dataclasses.replace(guess, y=y, z=z,
                                positions=node_positions(system.cable, y, guess.ship_position))
    return state, res


def _shooting_pass(system: TowSystem, body_position: Array, inputs: Array):
    """The terminal's equilibrium in the current at ``body_position`` (m, earth frame),
    then shooting from the body to the ship; returns (T0, z, rows (N+1, 6) of
    (T, vt, vp, R relative to the body), the body position this puts under the ship)."""
    t0 = jnp.zeros(())
    S = system.ship.velocity(t0)
    T0, vt0, vp0, z = system.terminal.steady_end(
        S, system.current.velocity(body_position, t0), inputs, system.water)
    rel = shoot(system, jnp.stack([T0, vt0, vp0]), jnp.zeros(3), S)
    ship_pos = jnp.asarray(system.ship.start_position, dtype=float)
    return T0, z, rel, ship_pos - rel[-1, 3:6]


def _guess(system: TowSystem, rel: Array, z: Array) -> tuple[State, Scales]:
    """The polish's first guess from the shooting rows, and the Newton scales."""
    t0 = jnp.zeros(())
    S = system.ship.velocity(t0)
    nodes = rel[:, :3]
    D = jax.vmap(cable_frame)(nodes[:, 1], nodes[:, 2])
    vel = jnp.einsum("nij,i->nj", D, S)
    y = jnp.concatenate([nodes[:, :1], vel, nodes[:, 1:3]], axis=1)
    # The scales only condition Newton: no derivatives through them.
    scales = Scales(tension_ref=lax.stop_gradient(jnp.max(nodes[:, 0])),
                    speed_ref=lax.stop_gradient(jnp.maximum(jnp.linalg.norm(S), 1.0)))
    ship_pos = jnp.asarray(system.ship.start_position, dtype=float)
    state = State(time=t0, y=y, ydot=jnp.zeros_like(y), z=z, zdot=jnp.zeros_like(z),
                  positions=node_positions(system.cable, y, ship_pos), ship_position=ship_pos)
    return state, scales


def _result(state: State, scales: Scales, iterations, residual, ok) -> SteadyState:
    """The :class:`SteadyState`, its counters with fixed dtypes (strongly typed: what
    :func:`steady_shapes` says a program is compiled for)."""
    return SteadyState(state=state, scales=scales,
                       newton_iterations=jnp.asarray(iterations, dtype=jnp.int32),
                       newton_residual=jnp.asarray(residual, dtype=jnp.float64),
                       ok=jnp.asarray(ok, dtype=bool))


def steady_shapes(system: TowSystem) -> SteadyState:
    """The shapes and dtypes (``jax.ShapeDtypeStruct`` leaves) of the steady state of
    ``system``, without solving it: what a program that starts from it is compiled
    for, so that it can compile while the steady state is solved (the run's program in
    the background: :func:`towjax.simulation.prefetch_run`)."""
    def f64(*shape):
        return jax.ShapeDtypeStruct(shape, jnp.float64)

    # Written out (tracing _guess costs ~0.15 s of a cached command); what the guess
    # and the polish give (tests/test_steady.py compares the two).
    nodes, n_z = system.cable.n_segments + 1, system.terminal.n_unknowns
    state = State(time=f64(), y=f64(nodes, 6), ydot=f64(nodes, 6), z=f64(n_z), zdot=f64(n_z),
                  positions=f64(nodes, 3), ship_position=f64(3))
    return SteadyState(state=state, scales=Scales(tension_ref=f64(), speed_ref=f64()),
                       newton_iterations=jax.ShapeDtypeStruct((), jnp.int32),
                       newton_residual=f64(), ok=jax.ShapeDtypeStruct((), bool))


@kept(compiler_options=ONCE_COMPILE_OPTIONS)
def _first_guess(system: TowSystem, body_position: Array, schedule: Schedule):
    """One shooting pass and the guess it gives, as one compiled program; also how far
    the body moved (m), the smallest tension on the way (N) and the inputs (the
    ``schedule`` at t = 0)."""
    inputs = schedule.at(jnp.zeros(()))
    T0, z, rel, new_body = _shooting_pass(system, body_position, inputs)
    state, scales = _guess(system, rel, z)
    moved = jnp.max(jnp.abs(new_body - body_position))
    tension = rel[:, 0]
    j = jnp.argmin(jnp.where(jnp.isfinite(tension), tension, -jnp.inf))
    t_min = jnp.where(jnp.all(jnp.isfinite(rel[:, :3])), tension[j], jnp.nan)
    return state, scales, new_body, moved, T0, j, t_min, inputs


@kept(compiler_options=ONCE_COMPILE_OPTIONS)
def _current_change(system: TowSystem, a: Array, b: Array) -> Array:
    """max |current(a) - current(b)| over node positions a, b (N+1, 3), m/s, at t = 0."""
    def at(p):
        return jax.vmap(lambda r: system.current.velocity(r, jnp.zeros(())))(p)
    return jnp.max(jnp.abs(at(a) - at(b)))


def steady_state(system: TowSystem, *, scheme: Scheme | None = None,
                 options: NewtonOptions | None = None, inputs: Array | None = None,
                 passes: int | None = None, raise_on_failure: bool = True) -> SteadyState:
    """Steady towing at t = 0 with the ship velocity S(0) (docs/model.md: steady state).

    The terminal's equilibrium in the current, RK4 shooting of the cable from the body
    to the ship, then Newton on the discrete steady equations of ``scheme`` (the
    "polish", differentiated implicitly: :func:`towjax.solver.implicit_solve`), so
    derivatives with respect to any parameter of ``system`` are those of the discrete
    solution. One function for both uses:

    - called on concrete values: the system and inputs are checked first
      (ConfigError names the field) and failures raise (unless ``raise_on_failure``
      is False: then ``ok`` says);
    - inside ``jit``, ``vmap`` or ``grad`` (traced values): no checks, nothing raised;
      ``ok`` is False when the polish did not converge or a tension is not positive.

    Args:
        system: the towed system.
        scheme: time scheme whose discrete steady equations are solved (the box
            scheme and generalized-alpha have the same steady solutions).
        options: Newton options of the discrete polish.
        inputs: terminal inputs (e.g. control deflections, rad), an array or a
            :class:`~towjax.schedules.Schedule` (evaluated at t = 0); none for a point body.
        passes: shooting/polish passes, for currents that vary in space (each pass
            samples the current where the previous one put the cable; 1 is exact for a
            current uniform in space). None: until the body and the currents the
            polish sees stop changing (at most 8) on concrete values, 1 when traced.
            An int (static): exactly that many.
        raise_on_failure: concrete calls only.

    Raises:
        ConfigError: an invalid system description (names the field).
        SlackCableError: the steady tension is not positive somewhere.
        ConvergenceError: the discrete polish did not converge.
        OutOfWaterError: the body or cable above the surface, or the body below the
            seabed of a current that has one.
    """
    traced = must_trace((system, inputs))
    if not traced:
        validate_system(system)
        validate_inputs(system.terminal, inputs)
    scheme = BoxScheme() if scheme is None else scheme
    options = (NewtonOptions(tol=1e-11, max_iterations=30, reuse_jacobian=False)
               if options is None else options)
    schedule = as_schedule(inputs)
    if traced:
        return _steady_traced(system, schedule.at(jnp.zeros(())), scheme, options,
                              1 if passes is None else passes)
    return _steady_concrete(system, schedule, scheme, options, passes, raise_on_failure)


def _steady_traced(system: TowSystem, inputs: Array, scheme: Scheme, options: NewtonOptions,
                   passes: int) -> SteadyState:
    """The steady state as traced operations (a fixed number of passes)."""
    body_pos = jnp.asarray(system.ship.start_position, dtype=float)
    for _ in range(passes):
        T0, z, rel, body_pos = _shooting_pass(system, body_pos, inputs)
    state, scales = _guess(system, rel, z)
    # The guess only steers Newton (and, for currents varying in space, sets where they
    # are sampled): no derivatives through the shooting.
    state = lax.stop_gradient(state)
    iterations = jnp.int32(0)
    for _ in range(passes):
        state, res = polish(system, state, scales, inputs, scheme, options)
        iterations = iterations + res.iterations
    ok = res.converged & (jnp.min(state.y[:, 0]) > 0.0) & (T0 > 0.0)
    return _result(state, scales, iterations, res.residual, ok)


def _steady_concrete(system: TowSystem, schedule: Schedule, scheme: Scheme,
                     options: NewtonOptions, passes: int | None,
                     raise_on_failure: bool) -> SteadyState:
    """The steady state from Python: compiled pieces, checks between them, errors (the
    inputs' ``schedule`` evaluated at t = 0 in the first compiled piece, and the checks
    on NumPy copies: not as a few dozen small programs of eager operations)."""
    failure: TowjaxError | None = None
    n_passes = 8 if passes is None else passes
    # The polish compiles in the background while the first guess compiles and runs
    # (when a core is free for it: not while a run's program compiles, towjax.problem);
    # traced first, alone: its XLA compilation is the longer one.
    shapes = steady_shapes(system)
    inputs = jax.eval_shape(lambda s: s.at(jnp.zeros(())), schedule)
    polish.prefetch(system, shapes.state, shapes.scales, inputs, scheme, options,
                    wait_traced=True)
    body_pos = jnp.asarray(system.ship.start_position, dtype=float)
    for _ in range(n_passes):  # fixed point on the body position (currents vary in space)
        state, scales, body_pos, moved, T0, j, t_min, inputs = _first_guess(system, body_pos,
                                                                            schedule)
        if not float(T0) > 0.0:
            failure = SlackCableError(0.0, 0, float(T0))
            break
        if passes is None and float(moved) < 1e-9:
            break
    if failure is None and (not np.isfinite(float(t_min)) or float(t_min) <= 0.0):
        failure = SlackCableError(0.0, int(j), float(t_min))
    iterations, residual = 0, as_array(np.inf)  # Newton updates of every polish pass
    for _ in range(n_passes if failure is None else 0):
        new, res = polish(system, state, scales, inputs, scheme, options)
        iterations += int(res.iterations)
        residual = res.residual
        if not bool(res.converged):
            failure = ConvergenceError(0.0, float(res.residual), int(res.iterations),
                                       what="steady state")
            break
        change = float(_current_change(system, new.positions, state.positions))
        state = new
        if passes is None and change < 1e-13:  # the currents the polish saw are its result's
            break
    if failure is None:
        tension = np.asarray(state.y)[:, 0]
        if tension.min() <= 0.0:
            j = int(np.argmin(tension))
            failure = SlackCableError(0.0, j, float(tension[j]))
    if failure is None:
        failure = _out_of_water(system, state)
    if failure is not None and raise_on_failure:
        raise failure
    # NumPy scalars: transferred, not converted by a program of eager operations
    return _result(state, scales, as_array(iterations, np.int32), residual,
                   as_array(failure is None, bool))


@jax.jit
def _body_position(terminal, z: Array, positions: Array) -> Array:
    """The terminal's body position (m) from its unknowns and the node positions, in
    one compiled program (not as eager operations, a program each)."""
    return terminal.body_position(z, positions[0])


def _out_of_water(system: TowSystem, state: State) -> OutOfWaterError | None:
    """An OutOfWaterError unless the body and the cable below the tow point are under
    water (Z >= 0, Z down) and above the seabed of a current that has one."""
    body = np.asarray(_body_position(system.terminal, state.z, state.positions))
    depths = np.asarray(state.positions)[:-1, 2]  # without the tow point (on the ship)
    surface = min(0.0, float(np.asarray(state.ship_position)[2]))
    tol = 1e-6 * float(system.cable.length)
    if body[2] < -tol:
        return OutOfWaterError(float(state.time), "the body", float(body[2]),
                              "above the sea surface")
    if depths.min() < surface - tol:
        j = int(np.argmin(depths))
        return OutOfWaterError(float(state.time), f"cable node {j}", float(depths[j]),
                              "above the sea surface")
    seabed = getattr(system.current, "seabed_depth", None)
    if seabed is not None and body[2] > float(seabed):
        return OutOfWaterError(float(state.time), "the body", float(body[2]),
                              f"below the seabed (current.seabed_depth = {float(seabed):g} m)")
    return None
