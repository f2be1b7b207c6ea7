"""Time integration: the whole run as jitted ``lax.scan`` segments (docs/model.md:
discretisation, Newton step).

Each step (paper's flow chart, steps 3-5): ship motion at t^{i+1} -> currents at
the previous positions -> predictor -> Newton on the step equations with the
structured solve -> rates, positions. A step that fails (no convergence, slack
cable, non-finite values) freezes the state and is reported with its time;
:func:`towjax.solve` (the Python entry point, :mod:`towjax.problem`) raises unless asked
not to.
"""

import dataclasses
import time as _time

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax import _executables, linalg
from towjax._xla import RUN_COMPILE_OPTIONS, outer_loop_boundary
from towjax.errors import RunInterrupted
from towjax.linalg import BlockFactor
from towjax.progress import ProgressBar
from towjax.schedules import Schedule
from towjax.schemes import Scheme
from towjax.solver import NewtonOptions, implicit_solve
from towjax.status import INTERRUPTED, NON_FINITE, NOT_CONVERGED, OK, OUT_OF_WATER, SLACK
from towjax.system import (
    SOLVER_LAYOUT,
    Scales,
    State,
    StepContext,
    TowSystem,
    known_levels,
    node_positions,
    prepared,
    step_equations,
)


def _step_context(system: TowSystem, scheme: Scheme, old: State, dt: Array,
                  inputs: Schedule) -> StepContext:
    offsets = scheme.time_offsets()
    times = jnp.stack([old.time + off * dt for off in offsets])
    currents = jax.vmap(lambda t: jax.vmap(lambda r: system.current.velocity(r, t))(
        old.positions))(times)
    body = system.terminal.body_position(old.z, old.positions[0])
    body_currents = jax.vmap(lambda t: system.current.velocity(body, t))(times)
    u = jax.vmap(inputs.at)(times)
    return StepContext(old=old, inv_dt=1.0 / dt, ship_velocity=system.ship.velocity(old.time + dt),
                       currents=currents, body_currents=body_currents, inputs=u,
                       known=known_levels(system, scheme, old, currents, body_currents, u))


def _finish(scheme: Scheme, system: TowSystem, old: State, dt: Array, ship_velocity: Array,
            y: Array, z: Array, converged: Array) -> tuple[State, dict]:
    """The new state from the solved unknowns (rates, positions) and the step's status."""
    S_old, S_new = system.ship.velocity(old.time), ship_velocity
    ship_pos = old.ship_position + 0.5 * dt * (S_old + S_new)
    new = State(time=old.time + dt, y=y, ydot=scheme.new_rate(old.y, old.ydot, y, 1.0 / dt),
                z=z, zdot=scheme.new_rate(old.z, old.zdot, z, 1.0 / dt),
                positions=node_positions(system.cable, y, ship_pos), ship_position=ship_pos)
    finite = jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(z))
    t_min = jnp.min(y[:, 0])
    # Under water: the body and every node but the tow point (on the ship) at Z >= 0
    # (Z down), or no higher than a tow point set above the surface.
    body_depth = system.terminal.body_position(z, new.positions[0])[2]
    node_depths = new.positions[:-1, 2]
    surface = jnp.minimum(0.0, ship_pos[2]) - 1e-6 * system.cable.length
    shallowest = jnp.argmin(node_depths)
    body_out = body_depth < surface
    out = body_out | (node_depths[shallowest] < surface)
    # A slack cable is the usual reason a step fails: report it as such.
    status = jnp.where(~finite, NON_FINITE,
                       jnp.where(t_min <= 0.0, SLACK,
                                 jnp.where(out, OUT_OF_WATER,
                                           jnp.where(~converged, NOT_CONVERGED, OK))))
    node = jnp.where(status == OUT_OF_WATER, jnp.where(body_out, -1, shallowest),
                     jnp.argmin(y[:, 0]))
    return new, dict(status=status, min_tension=t_min, node=node.astype(jnp.int32),
                     min_depth=jnp.where(body_out, body_depth, node_depths[shallowest]))


def step(system: TowSystem, scheme: Scheme, options: NewtonOptions, scales: Scales,
         old: State, dt: Array, inputs: Schedule, factor: BlockFactor | None = None,
         have_factor: Array | bool = False) -> tuple[State, dict, BlockFactor]:
    """Advance one time step of size dt (s).

    Returns the new state, step statistics and the Newton factorisation (to be
    passed to the next step when Jacobians are reused).
    """
    y_sc = scales.y()
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)

    ctx = _step_context(system, scheme, old, dt, inputs)
    # Predictor: linear extrapolation with the carried rates.
    res = implicit_solve(*step_equations(scheme), (system, ctx, scales),
                         (old.y + dt * old.ydot) / y_sc, (old.z + dt * old.zdot) / z_sc, options,
                         factor, have_factor, layout=SOLVER_LAYOUT)
    new, stats = _finish(scheme, system, old, dt, ctx.ship_velocity, res.y * y_sc,
                         res.z * z_sc, res.converged)
    stats.update(iterations=res.iterations.astype(jnp.int32), residual=res.residual,
                 factorizations=res.factorizations)
    return new, stats, res.factor


def _first_factor(system: TowSystem, scheme: Scheme, scales: Scales, state0: State, dt: Array,
                  inputs: Schedule, loop) -> BlockFactor:
    """The factored Jacobian of the first step at its predictor, formed once per run.

    A run that starts at its steady state converges from the predictor, without a
    Jacobian, for as long as nothing changes; the first step that needs Newton updates
    then starts from this factor, and the implicit derivatives of those early steps
    refine against it (:func:`towjax.solver.implicit_solve`) instead of forming a
    Jacobian each. No derivatives flow through it (it only steers the solves).
    """
    y_sc = scales.y()
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    u0 = inputs if loop is None else Schedule.constant(inputs.at(state0.time))
    ctx = _step_context(system, scheme, state0, dt, u0)
    _, jacobian = step_equations(scheme)
    mat = jacobian((state0.y + dt * state0.ydot) / y_sc, (state0.z + dt * state0.zdot) / z_sc,
                   (system, ctx, scales))
    return lax.stop_gradient(linalg.factor(mat))


def _start(system: TowSystem, state0: State, scales: Scales, dt: Array, inputs: Schedule,
           loop, scheme: Scheme) -> tuple:
    """The carry of a run at its start: (state, factor, have-factor flag, status, first
    failure, controller memory and deflections)."""
    fail0 = dict(time=jnp.zeros(()), residual=jnp.zeros(()), iterations=jnp.int32(0),
                 depth=jnp.zeros(()), node=jnp.int32(0), tension=jnp.zeros(()))
    fac0 = _first_factor(system, scheme, scales, state0, dt, inputs, loop)
    if loop is None:
        ctrl0 = (jnp.zeros(0), inputs.at(state0.time))
    else:
        ctrl0 = loop.init(inputs.at(state0.time),
                          system.terminal.measure(state0.z, state0.positions[0]), state0.time)
    return (state0, fac0, jnp.bool_(True), jnp.int32(OK), fail0, ctrl0)


def _advance(system: TowSystem, t0: Array, scales: Scales, dt: Array, inputs: Schedule,
             options: NewtonOptions, loop, scheme: Scheme, carry: tuple, k0, n_out: int,
             every: int, checkpoint: bool = False, n_valid=None):
    """``n_out`` output intervals of ``every`` steps from the carry at output ``k0``
    (only the first ``n_valid`` of them when given, a traced count: the outputs of the
    others are zeros, to be dropped). Returns the carry and (states, per-step
    statistics)."""

    def one(carry, k):
        old, fac, have_fac, status, fail, ctrl = carry
        if loop is None:
            step_inputs = inputs
        else:  # closed loop: the deflections decided after the previous step
            step_inputs = Schedule.constant(ctrl[1])
        new, st, fac = step(system, scheme, options, scales, old, dt, step_inputs, fac,
                            have_fac)
        status, fail, new, ctrl = _record(k, status, fail, old, new, st, ctrl)
        # The run starts with a factor (_first_factor); after a failure none is reused.
        have_fac = jnp.logical_and(status == OK, options.reuse_jacobian)
        return (new, fac, have_fac, status, fail, ctrl), (st["iterations"], st["residual"],
                                                           st["factorizations"], ctrl[1])

    def _record(k, status, fail, old, new, st, ctrl):
        """The run's status and first failure, the state frozen after a failure, and
        (closed loop: the paper's flow chart, steps 6-8) measure, errors, deflections."""
        bad = (status == OK) & (st["status"] != OK)
        fail = jax.tree_util.tree_map(
            lambda f, v: jnp.where(bad, v, f), fail,
            dict(time=new.time, residual=st["residual"], iterations=st["iterations"],
                 depth=st["min_depth"], node=st["node"], tension=st["min_tension"]))
        status = jnp.where(status == OK, st["status"], status)
        # After a failure the state is frozen (outputs stay finite and flagged).
        keep = status != OK
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), old, new)
        new = dataclasses.replace(new, time=t0 + (k + 1) * dt)  # no round-off drift
        if loop is not None:
            meas = system.terminal.measure(new.z, new.positions[0])
            ctrl = loop.update(ctrl[0], new.time, dt, meas)
        return status, fail, new, ctrl

    def interval(carry, k):
        # Keeps this loop (over output intervals) out of XLA's loop fusion: see
        # towjax._xla.outer_loop_boundary (compile time of gradients).
        old = carry[0]
        carry = (dataclasses.replace(old, time=outer_loop_boundary(old.time)), *carry[1:])
        carry, stats = lax.scan(one, carry, k * every + jnp.arange(every))
        return carry, (carry[0], stats)

    if checkpoint:
        interval = jax.checkpoint(interval)
    if n_valid is None:
        return lax.scan(interval, carry, k0 + jnp.arange(n_out))
    # A segment of simulate: n_valid (traced) intervals written into buffers of n_out,
    # so one program serves runs of any length (a loop with a traced count: forward
    # only, which is all simulate needs).
    shapes = jax.eval_shape(lambda c, k: interval(c, k)[1], carry, k0)
    buffers = jax.tree_util.tree_map(lambda a: jnp.zeros((n_out, *a.shape), a.dtype), shapes)

    def write(i, carry_buffers):
        carry, buffers = carry_buffers
        carry, out = interval(carry, k0 + i)
        buffers = jax.tree_util.tree_map(
            lambda b, v: lax.dynamic_update_index_in_dim(b, v, i, 0), buffers, out)
        return carry, buffers

    return lax.fori_loop(0, jnp.minimum(n_valid, n_out), write, (carry, buffers))


def rollout(system: TowSystem, state0: State, scales: Scales, dt: Array, inputs: Schedule,
            options: NewtonOptions, loop, scheme: Scheme, n_out: int, every: int,
            checkpoint: bool = False):
    """The whole run as a traceable function (no Python checks): ``n_out`` outputs, one
    every ``every`` steps of ``dt`` (s) from ``state0``.

    This is what objectives differentiate (and, in segments, what :func:`simulate`
    runs): with ``checkpoint=True`` every output interval is a ``jax.checkpoint``
    segment (only the carry at output times is stored by reverse mode; the steps are
    recomputed in the backward pass), so the memory of ``jax.grad`` grows with
    ``n_out``, not with the number of steps. Each Newton solve is differentiated
    implicitly (:func:`towjax.solver.implicit_solve`).

    Returns ``(states, stats, status, failure)``: the :class:`State` at each output
    time (leading axis ``n_out``); per-step (iterations, residual, factorizations,
    deflections) with shape (n_out, every, ...); the run's status code and the first
    failure's data.
    """
    system = prepared(system)
    carry0 = _start(system, state0, scales, dt, inputs, loop, scheme)
    carry, (states, stats) = _advance(system, state0.time, scales, dt, inputs, options, loop,
                                      scheme, carry0, 0, n_out, every, checkpoint)
    return states, stats, carry[3], carry[4]


def _run_segment(system: TowSystem, state0: State, scales: Scales, dt: Array,
                 inputs: Schedule, options: NewtonOptions, loop, carry: tuple, k0: Array,
                 n_valid: Array, *, scheme: Scheme, n_out: int, every: int):
    """One segment of :func:`simulate`'s run: outputs ``k0 .. k0 + n_valid - 1`` (of a
    compiled size ``n_out``) from ``carry`` (ignored at ``k0 = 0``: the run's start)."""
    system = prepared(system)
    carry = lax.cond(k0 == 0, lambda c: _start(system, state0, scales, dt, inputs, loop, scheme),
                     lambda c: c, carry)
    return _advance(system, state0.time, scales, dt, inputs, options, loop, scheme, carry, k0,
                    n_out, every, n_valid=n_valid)


# compiled with RUN_COMPILE_OPTIONS by _compiled_run
_run = jax.jit(_run_segment, static_argnames=("scheme", "n_out", "every"))

#: Steps in one compiled segment of a :func:`simulate` run. Between segments Python
#: draws the progress bar and sees Ctrl-C, so this bounds how long an interrupt
#: waits (about a second of a closed-loop run at N = 100).
SEGMENT_STEPS = 1000

def segment_outputs(n_out: int, every: int) -> int:
    """Outputs per compiled segment of a run of ``n_out`` outputs of ``every`` steps:
    about :data:`SEGMENT_STEPS` steps (whole output intervals). The segment computes
    only the intervals a run still needs (a traced count), so one program serves runs
    of any length with the same ``every``; ``n_out`` does not change it."""
    del n_out
    return max(1, SEGMENT_STEPS // every)


def _compiled_run(args: tuple, kw: dict):
    """The compiled segment (:func:`_run_segment`) for ``args``, a placeholder carry for
    its first call, and the seconds its compilation (or loading) took here (0 when
    reused). Compiled once per process for each structure and set of shapes, and kept
    on disk under a key of those (:mod:`towjax._executables`: a second process loads
    it, and the carry's shapes, without tracing)."""
    t0 = _time.perf_counter()

    def build():
        system, state0, scales, dt, inputs, _, loop = args
        shapes = jax.eval_shape(lambda s, x0, sc, h, u, lp: _start(prepared(s), x0, sc, h, u,
                                                                   lp, kw["scheme"]),
                                system, state0, scales, dt, inputs, loop)
        leaves, treedef = jax.tree_util.tree_flatten(shapes)
        carry = (treedef, [(a.shape, np.dtype(a.dtype).str) for a in leaves])
        return _run.lower(*args, _zeros(carry), jnp.int32(0), jnp.int32(1), **kw), carry

    compiled, carry, how = _executables.compiled_call(
        "towjax.simulation._run_segment", args, kw, build, compiler_options=RUN_COMPILE_OPTIONS)
    return compiled, _zeros(carry), 0.0 if how == "memory" else _time.perf_counter() - t0


def _zeros(carry: tuple):
    treedef, leaves = carry
    return treedef.unflatten([jnp.zeros(shape, dtype) for shape, dtype in leaves])


def _frozen(last: tuple, n: int, every: int, dt: float) -> tuple:
    """``n`` more outputs after a run stopped (failed or interrupted): the last state
    frozen at the later output times, zero step statistics, the last deflections."""
    states, stats = last
    t_last = states.time[-1]
    times = t_last + every * dt * np.arange(1, n + 1)
    frozen = jax.tree_util.tree_map(lambda a: np.repeat(a[-1:], n, axis=0), states)
    frozen = dataclasses.replace(frozen, time=times)
    zeros = [np.zeros((n, every), s.dtype) for s in stats[:3]]
    deflections = np.repeat(stats[3][-1:, -1:], n, axis=0).repeat(every, axis=1)
    return frozen, (*zeros, deflections)


def run_segments(system: TowSystem, state0: State, scales: Scales, dt: float,
                 inputs: Schedule, options: NewtonOptions, loop, scheme: Scheme, n_out: int,
                 every: int, progress: bool = False) -> tuple:
    """The run of :func:`towjax.solve` on concrete values: ``n_out`` outputs of
    ``every`` steps in segments of one compiled program (:func:`segment_outputs`).

    Between segments Python draws the progress bar and sees Ctrl-C; after a failure
    the rest of the run is not computed (the state frozen to the end, :func:`_frozen`).
    Returns NumPy ``(states, stats, status, failure, compile_s, run_s)`` as
    :func:`rollout` does (``failure`` empty when the run succeeded; after Ctrl-C the
    status is ``INTERRUPTED`` and the failure's time that of the first step not
    computed). Raises :class:`RunInterrupted` when interrupted before the first output.
    """
    args = (system, state0, scales, jnp.asarray(dt), inputs, options, loop)
    seg = segment_outputs(n_out, every)
    compiled, carry, compile_s = _compiled_run(args, dict(scheme=scheme, n_out=seg,
                                                          every=every))
    bar = ProgressBar(n_out) if progress else None
    t1 = _time.perf_counter()
    pieces, done, status = [], 0, OK
    try:
        while done < n_out and status == OK:
            n_valid = min(seg, n_out - done)
            new_carry, out = compiled(*args, carry, jnp.int32(done), jnp.int32(n_valid))
            pieces.append(jax.tree_util.tree_map(lambda a, m=n_valid: np.asarray(a)[:m], out))
            carry, done = new_carry, done + n_valid
            status = int(carry[3])
            if bar is not None:
                bar.update(done, f"t = {float(pieces[-1][0].time[-1]):9.2f} s")
        interrupted = False
    except KeyboardInterrupt:
        interrupted = True
        done = sum(len(p[0].time) for p in pieces)
        status = int(carry[3]) if pieces else OK
    run_s = _time.perf_counter() - t1
    if not pieces:  # interrupted before the first output
        raise RunInterrupted(float(state0.time))
    if done < n_out:  # after a failure or an interrupt: the state frozen to the end
        pieces.append(_frozen(pieces[-1], n_out - done, every, dt))
    states, stats = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *pieces)
    if interrupted and status == OK:
        status = INTERRUPTED
        failure = dict(time=float(state0.time) + done * every * dt + dt, residual=0.0,
                       iterations=0, depth=0.0, node=0, tension=0.0)
    elif status != OK:
        failure = {k: float(v) if k in ("time", "residual", "tension", "depth") else int(v)
                   for k, v in carry[4].items()}
    else:
        failure = {}
    return states, stats, status, failure, compile_s, run_s
