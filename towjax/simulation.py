"""Time integration: the whole run as one jitted ``lax.scan`` (MODEL.md sections 3, 6).

Each step (paper's flow chart, steps 3-5): ship motion at t^{i+1} -> currents at
the previous positions -> predictor -> Newton on the step equations with the
structured solve -> rates, positions. A step that fails (no convergence, slack
cable, non-finite values) freezes the state and is reported with its time; the
Python entry point raises unless asked not to.
"""

import dataclasses
import sys
import time as _time

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax.errors import ConfigError
from towjax.linalg import BlockFactor, factor
from towjax.results import NON_FINITE, NOT_CONVERGED, OK, SLACK, Results  # noqa: F401
from towjax.schedules import Schedule, as_schedule
from towjax.schemes import BoxScheme, Scheme
from towjax.solver import NewtonOptions, implicit_solve
from towjax.steady import SteadyState
from towjax.system import (
    Scales,
    State,
    StepContext,
    TowSystem,
    node_positions,
    step_equations,
    step_jacobian,
)
from towjax.validation import validate_inputs, validate_system


def _step_context(system: TowSystem, scheme: Scheme, old: State, dt: Array,
                  inputs: Schedule) -> StepContext:
    offsets = scheme.time_offsets()
    times = jnp.stack([old.time + off * dt for off in offsets])
    currents = jax.vmap(lambda t: jax.vmap(lambda r: system.current.velocity(r, t))(
        old.positions))(times)
    body = system.terminal.body_position(old.z, old.positions[0])
    body_currents = jax.vmap(lambda t: system.current.velocity(body, t))(times)
    return StepContext(old=old, inv_dt=1.0 / dt, ship_velocity=system.ship.velocity(old.time + dt),
                       currents=currents, body_currents=body_currents,
                       inputs=jax.vmap(inputs.at)(times))


def step(system: TowSystem, scheme: Scheme, options: NewtonOptions, scales: Scales,
         old: State, dt: Array, inputs: Schedule, factor: BlockFactor | None = None,
         have_factor: Array | bool = False) -> tuple[State, dict, BlockFactor]:
    """Advance one time step of size dt (s).

    Returns the new state, step statistics and the Newton factorisation (to be
    passed to the next step when Jacobians are reused).
    """
    ctx = _step_context(system, scheme, old, dt, inputs)
    y_sc = scales.y()
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    # Predictor: linear extrapolation with the carried rates.
    res = implicit_solve(*step_equations(scheme), (system, ctx, scales),
                         (old.y + dt * old.ydot) / y_sc, (old.z + dt * old.zdot) / z_sc, options,
                         factor, have_factor)
    y, z = res.y * y_sc, res.z * z_sc
    S_old, S_new = system.ship.velocity(old.time), ctx.ship_velocity
    ship_pos = old.ship_position + 0.5 * dt * (S_old + S_new)
    new = State(time=old.time + dt, y=y, ydot=scheme.new_rate(old.y, old.ydot, y, 1.0 / dt),
                z=z, zdot=scheme.new_rate(old.z, old.zdot, z, 1.0 / dt),
                positions=node_positions(system.cable, y, ship_pos), ship_position=ship_pos)
    finite = jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(z))
    t_min = jnp.min(y[:, 0])
    # A slack cable is the usual reason a step fails: report it as such.
    status = jnp.where(~finite, NON_FINITE,
                       jnp.where(t_min <= 0.0, SLACK,
                                 jnp.where(~res.converged, NOT_CONVERGED, OK)))
    stats = dict(iterations=res.iterations.astype(jnp.int32), residual=res.residual,
                 factorizations=res.factorizations, status=status, min_tension=t_min,
                 min_tension_node=jnp.argmin(y[:, 0]).astype(jnp.int32))
    return new, stats, res.factor


def rollout(system: TowSystem, state0: State, scales: Scales, dt: Array, inputs: Schedule,
            options: NewtonOptions, loop, scheme: Scheme, n_out: int, every: int,
            progress: bool = False, checkpoint: bool = False):
    """The whole run as a traceable function (no Python checks): ``n_out`` outputs, one
    every ``every`` steps of ``dt`` (s) from ``state0``.

    This is what :func:`simulate` compiles, and what objectives differentiate: with
    ``checkpoint=True`` every output interval is a ``jax.checkpoint`` segment (only the
    carry at output times is stored by reverse mode; the steps are recomputed in the
    backward pass), so the memory of ``jax.grad`` grows with ``n_out``, not with the
    number of steps. Each Newton solve is differentiated implicitly
    (:func:`towjax.solver.implicit_solve`).

    Returns ``(states, stats, status, failure)``: the :class:`State` at each output
    time (leading axis ``n_out``); per-step (iterations, residual, factorizations,
    deflections) with shape (n_out, every, ...); the run's status code and the first
    failure's data.
    """
    def one(carry, k):
        old, fac, have_fac, status, fail, ctrl = carry
        if loop is None:
            step_inputs = inputs
        else:  # closed loop: the deflections decided after the previous step
            step_inputs = Schedule.constant(ctrl[1])
        new, st, fac = step(system, scheme, options, scales, old, dt, step_inputs, fac,
                            have_fac)
        bad = (status == OK) & (st["status"] != OK)
        fail = jax.tree_util.tree_map(
            lambda f, v: jnp.where(bad, v, f), fail,
            dict(time=new.time, residual=st["residual"], iterations=st["iterations"],
                 node=st["min_tension_node"], tension=st["min_tension"]))
        status = jnp.where(status == OK, st["status"], status)
        # After a failure the state is frozen (outputs stay finite and flagged).
        keep = status != OK
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), old, new)
        new = dataclasses.replace(new, time=state0.time + (k + 1) * dt)  # no round-off drift
        have_fac = jnp.logical_and(status == OK, options.reuse_jacobian)
        if loop is not None:  # paper's flow chart, steps 6-8: measure, errors, deflections
            meas = system.terminal.measure(new.z, new.positions[0])
            ctrl = loop.update(ctrl[0], new.time, dt, meas)
        return (new, fac, have_fac, status, fail, ctrl), (st["iterations"], st["residual"],
                                                           st["factorizations"], ctrl[1])

    def chunk(carry, k):
        carry, stats = lax.scan(one, carry, k * every + jnp.arange(every))
        if progress:
            jax.debug.callback(_progress_print, k + 1, n_out, carry[0].time)
        return carry, (carry[0], stats)

    if checkpoint:
        chunk = jax.checkpoint(chunk)
    fail0 = dict(time=jnp.zeros(()), residual=jnp.zeros(()), iterations=jnp.int32(0),
                 node=jnp.int32(0), tension=jnp.zeros(()))
    fac0 = jax.eval_shape(lambda: factor_of(system, scheme, scales, state0, dt, inputs))
    fac0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), fac0)
    if loop is None:
        ctrl0 = (jnp.zeros(0), inputs.at(state0.time))
    else:
        ctrl0 = loop.init(inputs.at(state0.time),
                          system.terminal.measure(state0.z, state0.positions[0]), state0.time)
    carry0 = (state0, fac0, jnp.bool_(False), jnp.int32(OK), fail0, ctrl0)
    (final, _, _, status, fail, _), (states, stats) = lax.scan(chunk, carry0, jnp.arange(n_out))
    return states, stats, status, fail


_run = jax.jit(rollout, static_argnames=("scheme", "n_out", "every", "progress", "checkpoint"))


def factor_of(system: TowSystem, scheme: Scheme, scales: Scales, old: State, dt: Array,
              inputs: Schedule) -> BlockFactor:
    """Factorised step Jacobian at the predictor of the step from ``old`` (shape template)."""
    ctx = _step_context(system, scheme, old, dt, inputs)
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    return factor(step_jacobian(old.y / scales.y(), old.z / z_sc, system, scheme, ctx, scales))


def progress_bar(k: int, n: int, text: str) -> None:
    """Draw ``[####....]  pp.p% text`` for k of n done on stderr (a newline at k = n)."""
    width = 30
    filled = int(width * k / n)
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {100 * k / n:5.1f}% {text}")
    if k == n:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _progress_print(k, n, t):
    k, n = int(k), int(n)
    if k != n and (100 * k) // n == (100 * (k - 1)) // n:
        return  # redraw once per percent
    progress_bar(k, n, f"t = {float(t):9.2f} s")


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ConfigError(name, value, "must be a finite number > 0")
    return v


def simulate(system: TowSystem, initial: SteadyState, *, dt: float, t_end: float,
             output_interval: float | None = None, scheme: Scheme | None = None,
             options: NewtonOptions | None = None, inputs=None,
             raise_on_failure: bool = True, progress: bool = False, loop=None) -> Results:
    """Run the dynamic simulation from ``initial`` (usually :func:`steady_state`'s result).

    Args:
        system: the towed system (ship motion, currents, ...).
        initial: starting configuration.
        dt: time step, s.
        t_end: duration, s (a whole number of output intervals).
        output_interval: spacing of stored snapshots, s (a multiple of dt; default dt).
        scheme: :class:`BoxScheme` (default) or :class:`GeneralizedAlpha`.
        options: Newton options.
        inputs: terminal inputs (e.g. control deflections in rad, in the order of
            ``Vehicle.control_names``): an array (constant) or a
            :class:`~towjax.schedules.Schedule` (a function of time).
        raise_on_failure: raise :class:`ConvergenceError` / :class:`SlackCableError` on
            the first failed step (else return the results, flagged, state frozen).
        progress: print a progress bar to stderr.
        loop: a closed control loop (see :mod:`towjax.closed_loop`): after every step it
            measures the solved state (``terminal.measure``) and sets the deflections of
            the next step (the paper's flow chart, steps 3-9); ``inputs`` then gives the
            deflections before the first decision (the trim).
    """
    validate_system(system)
    validate_inputs(system.terminal, inputs)
    dt = _check_positive("dt", dt)
    t_end = _check_positive("t_end", t_end)
    output_interval = dt if output_interval is None else _check_positive(
        "output_interval", output_interval)
    every = int(round(output_interval / dt))
    if every < 1 or abs(every * dt - output_interval) > 1e-9 * output_interval:
        raise ConfigError("output_interval", output_interval, f"must be a multiple of dt = {dt}")
    n_out = int(round(t_end / output_interval))
    if n_out < 1 or abs(n_out * output_interval - t_end) > 1e-9 * t_end:
        raise ConfigError("t_end", t_end,
                          f"must be a whole multiple of output_interval = {output_interval}")
    scheme = BoxScheme() if scheme is None else scheme
    options = NewtonOptions() if options is None else options
    inputs = as_schedule(inputs)
    state0 = initial.state
    args = (system, state0, initial.scales, jnp.asarray(dt), inputs, options, loop)
    kw = dict(scheme=scheme, n_out=n_out, every=every, progress=progress)

    t0 = _time.perf_counter()
    compiled = _run.lower(*args, **kw).compile()
    t1 = _time.perf_counter()
    states, stats, status, fail = compiled(*args)
    jax.block_until_ready(states)
    t2 = _time.perf_counter()

    def with_initial(a0, a):
        return np.concatenate([np.asarray(a0)[None], np.asarray(a)], axis=0)

    body = jax.vmap(system.terminal.body_position)(states.z, states.positions[:, 0])
    body0 = system.terminal.body_position(state0.z, state0.positions[0])
    times = with_initial(state0.time, states.time)
    z_all = with_initial(state0.z, states.z)
    if loop is None:
        u_all = np.asarray(jax.vmap(inputs.at)(jnp.asarray(times)))
    else:  # the deflections decided at each output time (applied over the next step)
        u_all = with_initial(inputs.at(state0.time), np.asarray(stats[3])[:, -1])
    describe = getattr(system.terminal, "describe", None)
    extra = ({k: np.asarray(v) for k, v in describe(jnp.asarray(z_all), jnp.asarray(u_all)).items()}
             if describe is not None else {})
    status = int(status)
    failure = {k: float(v) if k in ("time", "residual", "tension") else int(v)
               for k, v in fail.items()} if status != OK else {}
    res = Results(
        t=times, y=with_initial(state0.y, states.y),
        positions=with_initial(state0.positions, states.positions),
        z=z_all, body_position=with_initial(body0, body), inputs=u_all, extra=extra,
        ship_position=with_initial(state0.ship_position, states.ship_position),
        step_t=np.arange(1, n_out * every + 1) * dt,
        newton_iterations=np.asarray(stats[0]).reshape(-1),
        newton_residual=np.asarray(stats[1]).reshape(-1),
        factorizations=np.asarray(stats[2]).reshape(-1),
        status=status, failure=failure, compile_s=t1 - t0, run_s=t2 - t1)
    if raise_on_failure:
        res.raise_for_status()
    return res
