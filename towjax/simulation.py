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
from functools import partial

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
from towjax.solver import NewtonOptions, adjoint_solve, implicit_solve, zero_tangent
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


def _solve_step(system: TowSystem, scheme: Scheme, options: NewtonOptions, scales: Scales,
                old: State, dt: Array, inputs: Schedule, factor: BlockFactor | None,
                have_factor: Array | bool):
    """The step's context and its Newton solve (scaled unknowns)."""
    y_sc = scales.y()
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    ctx = _step_context(system, scheme, old, dt, inputs)
    # Predictor: linear extrapolation with the carried rates.
    res = implicit_solve(*step_equations(scheme), (system, ctx, scales),
                         (old.y + dt * old.ydot) / y_sc, (old.z + dt * old.zdot) / z_sc, options,
                         factor, have_factor, layout=SOLVER_LAYOUT)
    return ctx, res


def _unscaled(system: TowSystem, scales: Scales, y: Array, z: Array) -> tuple[Array, Array]:
    """The solver's scaled unknowns in physical units."""
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    return y * scales.y(), z * z_sc


def step(system: TowSystem, scheme: Scheme, options: NewtonOptions, scales: Scales,
         old: State, dt: Array, inputs: Schedule, factor: BlockFactor | None = None,
         have_factor: Array | bool = False) -> tuple[State, dict, BlockFactor]:
    """Advance one time step of size dt (s).

    Returns the new state, step statistics and the Newton factorisation (to be
    passed to the next step when Jacobians are reused).
    """
    ctx, res = _solve_step(system, scheme, options, scales, old, dt, inputs, factor,
                           have_factor)
    new, stats = _finish(scheme, system, old, dt, ctx.ship_velocity,
                         *_unscaled(system, scales, res.y, res.z), res.converged)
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


# Traced once for a compiled segment: its carry's shapes (``_run_program``) and the
# segment's own start are the same trace (JAX caches a jitted function's trace).
_start_traced = jax.jit(_start, static_argnames=("scheme",))


def _settle(system: TowSystem, loop, t0: Array, dt: Array, k: Array, keep: Array,
            old: State, new: State, ctrl: tuple) -> tuple[State, tuple]:
    """The step's end (the paper's flow chart, steps 6-8): the state frozen after a
    failure (outputs stay finite and flagged), its time without round-off drift, and
    in closed loop the measurement and the controller's deflections for the next step."""
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), old, new)
    new = dataclasses.replace(new, time=t0 + (k + 1) * dt)
    if loop is not None:
        meas = system.terminal.measure(new.z, new.positions[0])
        ctrl = loop.update(ctrl[0], new.time, dt, meas)
    return new, ctrl


def _step_inputs(inputs: Schedule, loop, ctrl: tuple) -> Schedule:
    # closed loop: the deflections decided after the previous step
    return inputs if loop is None else Schedule.constant(ctrl[1])


def _interval(theta: tuple, scheme: Scheme, every: int, save: bool = False):
    """One output interval (``every`` steps) as a scan body over the run's carry
    (state, factor, have-factor flag, status, first failure, controller memory and
    deflections). With ``save`` its outputs also hold what the backward sweep of
    :func:`_run_ad` needs of every step: the state and controller before it, its
    solution (scaled) and whether it was frozen."""
    system, t0, scales, dt, inputs, options, loop = theta

    def one(carry, k):
        old, fac, have_fac, status, fail, ctrl = carry
        ctx, res = _solve_step(system, scheme, options, scales, old, dt,
                               _step_inputs(inputs, loop, ctrl), fac, have_fac)
        new, st = _finish(scheme, system, old, dt, ctx.ship_velocity,
                          *_unscaled(system, scales, res.y, res.z), res.converged)
        bad = (status == OK) & (st["status"] != OK)
        fail = jax.tree_util.tree_map(
            lambda f, v: jnp.where(bad, v, f), fail,
            dict(time=t0 + (k + 1) * dt, residual=res.residual,
                 iterations=res.iterations.astype(jnp.int32), depth=st["min_depth"],
                 node=st["node"], tension=st["min_tension"]))
        status = jnp.where(status == OK, st["status"], status)
        keep = status != OK
        new, ctrl_new = _settle(system, loop, t0, dt, k, keep, old, new, ctrl)
        # The run starts with a factor (_first_factor); after a failure none is reused.
        have_fac = jnp.logical_and(status == OK, options.reuse_jacobian)
        out = (res.iterations.astype(jnp.int32), res.residual, res.factorizations,
               ctrl_new[1])
        if save:
            out = (out, (old, ctrl, res.y, res.z, keep))
        return (new, res.factor, have_fac, status, fail, ctrl_new), out

    def interval(carry, k):
        # Keeps this loop (over output intervals) out of XLA's loop fusion: see
        # towjax._xla.outer_loop_boundary (compile time of gradients).
        old = carry[0]
        carry = (dataclasses.replace(old, time=outer_loop_boundary(old.time)), *carry[1:])
        carry, out = lax.scan(one, carry, k * every + jnp.arange(every))
        if save:
            return carry, (carry[0], *out)
        return carry, (carry[0], out)

    return interval


def _advance(system: TowSystem, t0: Array, scales: Scales, dt: Array, inputs: Schedule,
             options: NewtonOptions, loop, scheme: Scheme, carry: tuple, k0, n_out: int,
             every: int, checkpoint: bool = False, n_valid=None, forward_mode: bool = True):
    """``n_out`` output intervals of ``every`` steps from the carry at output ``k0``
    (only the first ``n_valid`` of them when given, a traced count: the outputs of the
    others are zeros, to be dropped). Returns the carry and (states, per-step
    statistics)."""
    theta = (system, t0, scales, dt, inputs, options, loop)
    if n_valid is None:
        run = _run_ad if forward_mode else _run_reverse
        return run((scheme, n_out, every, not checkpoint), theta, carry, k0)
    # A segment of simulate: n_valid (traced) intervals written into buffers of n_out,
    # so one program serves runs of any length (a loop with a traced count: forward
    # only, which is all simulate needs).
    interval = _interval(theta, scheme, every)
    shapes = jax.eval_shape(lambda c, k: interval(c, k)[1], carry, k0)
    buffers = jax.tree_util.tree_map(lambda a: jnp.zeros((n_out, *a.shape), a.dtype), shapes)

    def write(i, carry_buffers):
        carry, buffers = carry_buffers
        carry, out = interval(carry, k0 + i)
        buffers = jax.tree_util.tree_map(
            lambda b, v: lax.dynamic_update_index_in_dim(b, v, i, 0), buffers, out)
        return carry, buffers

    return lax.fori_loop(0, jnp.minimum(n_valid, n_out), write, (carry, buffers))


# ------------------------------------------------------------ derivatives of a run


def _float_index(tree) -> list[int]:
    """Positions of the floating-point leaves of ``tree`` (what carries derivatives)."""
    return [i for i, a in enumerate(jax.tree_util.tree_leaves(tree))
            if jnp.issubdtype(jnp.result_type(a), jnp.inexact)]


def _floats(tree, index: list[int]) -> list:
    leaves = jax.tree_util.tree_leaves(tree)
    return [leaves[i] for i in index]


def _with_floats(tree, index: list[int], values: list):
    """``tree`` with its floating-point leaves (at ``index``) replaced by ``values``."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    for i, v in zip(index, values, strict=True):
        leaves[i] = v
    return treedef.unflatten(leaves)


def _flat(values: list) -> Array:
    return jnp.concatenate([jnp.ravel(v) for v in values]) if values else jnp.zeros(0)


def _unflat(vec: Array, like: list) -> list:
    out, at = [], 0
    for a in like:
        n = int(np.prod(jnp.shape(a)))
        out.append(jnp.reshape(vec[at:at + n], jnp.shape(a)).astype(jnp.result_type(a)))
        at += n
    return out


def _differentiable(carry: tuple) -> tuple:
    """What of a run's carry carries derivatives: the state and the controller's
    memory and deflections (the factor, flags and failure record do not)."""
    return carry[0], carry[5]


def _outputs(out: tuple) -> tuple:
    """What of a run's outputs carries derivatives: the final state and controller,
    the states at the output times and the per-step deflections."""
    carry, (states, stats) = out
    return _differentiable(carry), states, stats[3]


def _run_plain(spec: tuple, theta: tuple, carry: tuple, k0):
    scheme, n_out, every, _ = spec
    return lax.scan(_interval(theta, scheme, every), carry, k0 + jnp.arange(n_out))


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _run_ad(spec: tuple, theta: tuple, carry: tuple, k0):
    """The run's ``n_out`` output intervals from ``carry`` (``spec``: scheme, n_out,
    every, and whether the backward sweep keeps every step's state or recomputes each
    interval). Its derivatives (docs/model.md, gradients of whole runs) are the
    discrete tangent and adjoint equations of the time-stepping: forward mode propagates
    tangents through the steps (the implicit derivative of each Newton solve), reverse
    mode runs the adjoint sweep of :func:`_adjoint`."""
    return _run_plain(spec, theta, carry, k0)


def _perturbed(primal, tangent) -> list[int]:
    """Positions of the floating-point leaves of ``primal`` whose tangent is not a
    symbolic zero: what the derivative is taken with respect to (a gain, a wing's
    chord), so that the sweeps leave every other parameter of the system alone."""
    leaves, treedef = jax.tree_util.tree_flatten(primal)
    tangents = treedef.flatten_up_to(tangent)
    return [i for i in _float_index(primal)
            if not isinstance(tangents[i], jax.custom_derivatives.SymbolicZero)]


def _run_ad_jvp(spec, primals, tangents):
    theta, carry, k0 = primals
    out, saved = _forward_saving(spec, theta, carry, k0)
    i_theta = _perturbed(theta, tangents[0])
    i_carry = _perturbed(_differentiable(carry), _differentiable(tangents[1]))
    inputs_like = _floats(theta, i_theta) + _floats(_differentiable(carry), i_carry)
    i_out = _float_index(_outputs(out))
    outputs_like = _floats(_outputs(out), i_out)
    n_in = sum(int(np.prod(jnp.shape(a))) for a in inputs_like)
    up_to = lambda tree, t: jax.tree_util.tree_structure(tree).flatten_up_to(t)  # noqa: E731
    t_in = ([up_to(theta, tangents[0])[i] for i in i_theta]
            + [up_to(_differentiable(carry), _differentiable(tangents[1]))[i] for i in i_carry])
    zeros_like = partial(jax.tree_util.tree_map, zero_tangent)

    def tangent(_, b):
        """Forward mode: the tangent run (``jax.jvp`` of the steps, with respect to the
        perturbed leaves only)."""
        def run(th_f, d_f):
            state, ctrl = _with_floats(_differentiable(carry), i_carry, d_f)
            return _outputs(_run_plain(spec, _with_floats(theta, i_theta, th_f),
                                       (state, *carry[1:5], ctrl), k0))

        t = _unflat(b[:n_in], inputs_like)
        _, t_out = jax.jvp(run, (inputs_like[:len(i_theta)], inputs_like[len(i_theta):]),
                           (t[:len(i_theta)], t[len(i_theta):]))
        return jnp.concatenate([jnp.zeros(n_in), _flat(_floats(t_out, i_out))])

    def adjoint(_, c):
        """Reverse mode: the adjoint sweep."""
        ct = _with_floats(zeros_like(_outputs(out)), i_out, _unflat(c[n_in:], outputs_like))
        ct_theta, ct_carry = _adjoint(spec, theta, carry, k0, out, saved, ct, i_theta, i_carry)
        return jnp.concatenate([_flat(ct_theta + ct_carry), jnp.zeros(c.size - n_in)])

    if not t_in:  # nothing perturbed
        return out, zeros_like(out)
    # A linear map with a transpose of its own (custom_linear_solve of the identity):
    # jax.jvp evaluates ``tangent``, reverse mode transposes into ``adjoint``. It maps
    # (inputs, outputs) to (0, outputs): custom_linear_solve keeps one vector space.
    b = jnp.concatenate([_flat(t_in), jnp.zeros(sum(int(np.prod(jnp.shape(a)))
                                                    for a in outputs_like))])
    x = lax.custom_linear_solve(lambda v: v, b, solve=tangent, transpose_solve=adjoint)
    t_out = _with_floats(zeros_like(_outputs(out)), i_out, _unflat(x[n_in:], outputs_like))
    (t_state, t_ctrl), t_states, t_defl = t_out
    t_carry, (_, t_stats) = zeros_like(out)
    t_carry = (t_state, *t_carry[1:5], t_ctrl)
    return out, (t_carry, (t_states, (*t_stats[:3], t_defl)))


_run_ad.defjvp(_run_ad_jvp, symbolic_zeros=True)


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class _Perturbed:
    """Positions of the perturbed floating-point leaves of theta and of the carry's
    differentiable part (carried from the forward rule to the backward one)."""

    theta: tuple[int, ...]
    carry: tuple[int, ...]


@partial(jax.custom_vjp, nondiff_argnums=(0,))
def _run_reverse(spec: tuple, theta: tuple, carry: tuple, k0):
    """:func:`_run_ad` for reverse mode only: the same forward pass and adjoint sweep,
    without the tangent run that :func:`_run_ad`'s rule traces for forward mode (~3 s
    of a whole-run gradient's trace; docs/performance.md). ``jax.jvp`` of it raises
    JAX's error for forward mode of a ``custom_vjp`` function."""
    return _run_plain(spec, theta, carry, k0)


def _run_reverse_fwd(spec, theta, carry, k0):
    def perturbed(tree) -> tuple[int, ...]:
        flags = [p.perturbed for p in jax.tree_util.tree_leaves(
            tree, is_leaf=lambda x: isinstance(x, jax.custom_derivatives.CustomVJPPrimal))]
        return tuple(i for i in _float_index(value(tree)) if flags[i])

    def value(tree):
        return jax.tree_util.tree_map(
            lambda p: p.value, tree,
            is_leaf=lambda x: isinstance(x, jax.custom_derivatives.CustomVJPPrimal))

    which = _Perturbed(perturbed(theta), perturbed(_differentiable(carry)))
    theta, carry, k0 = value(theta), value(carry), value(k0)
    out, saved = _forward_saving(spec, theta, carry, k0)
    return out, (theta, carry, k0, out, saved, which)


def _run_reverse_bwd(spec, res, ct_out):
    theta, carry, k0, out, saved, which = res

    def dense(c, o):  # a symbolic zero (or an integer leaf's) as zeros
        keep = (not isinstance(c, jax.custom_derivatives.SymbolicZero) and c is not None
                and jnp.issubdtype(jnp.result_type(o), jnp.inexact))
        return c if keep else zero_tangent(o)

    ct = jax.tree_util.tree_map(
        dense, _outputs(ct_out), _outputs(out),
        is_leaf=lambda x: isinstance(x, jax.custom_derivatives.SymbolicZero) or x is None)
    ct_theta, ct_carry = _adjoint(spec, theta, carry, k0, out, saved, ct, list(which.theta),
                                  list(which.carry))

    def placed(tree, index, values):  # None (zero) for every other leaf
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        full = [None] * len(leaves)
        for i, v in zip(index, values, strict=True):
            full[i] = v
        return treedef.unflatten(full)

    ct_state, ct_ctrl = placed(_differentiable(carry), which.carry, ct_carry)
    return (placed(theta, which.theta, ct_theta),
            (ct_state, None, None, None, None, ct_ctrl), None)


_run_reverse.defvjp(_run_reverse_fwd, _run_reverse_bwd, symbolic_zeros=True)


def _forward_saving(spec: tuple, theta: tuple, carry: tuple, k0):
    """The run, and what its backward sweep needs: every step's state, controller,
    solution and freeze flag (``(n_out, every, ...)``), or, checkpointed, the carry at
    the start of every output interval."""
    scheme, n_out, every, store = spec
    ks = k0 + jnp.arange(n_out)
    if store:
        carry_f, (states, stats, saved) = lax.scan(_interval(theta, scheme, every, True),
                                                   carry, ks)
        return (carry_f, (states, stats)), saved
    plain = _interval(theta, scheme, every)

    def interval(c, k):
        c1, out = plain(c, k)
        return c1, (out, c)

    carry_f, ((states, stats), starts) = lax.scan(interval, carry, ks)
    return (carry_f, (states, stats)), starts


def _adjoint(spec: tuple, theta: tuple, carry0: tuple, k0, out: tuple, saved, ct: tuple,
             i_theta: list[int], i_carry: list[int]) -> tuple[list, list]:
    """The discrete adjoint of the run (docs/model.md, gradients of whole runs): a
    backward sweep over the steps from the output cotangents ``ct`` (final state and
    controller, states at the outputs, per-step deflections) to the cotangents of the
    floating-point leaves of ``theta`` and of the initial state and controller.

    At each step (the step map: old level -> context P -> Newton solution s with
    R(s, P) = 0 -> new level) the cotangent of the new level goes back through the
    explicit part, the solution's cotangent through the transposed Jacobian,
    J^T lam = s_bar (:func:`towjax.solver.adjoint_solve`: refinement with a factor
    carried from step to step, like the forward chord Newton, started from the later
    step's lam), and P_bar -= R_P^T lam
    through the context to the old level and the parameters. Nothing of the forward
    solve's iterations is differentiated or stored.
    """
    scheme, n_out, every, store = spec
    system = theta[0]
    residual, jacobian = step_equations(scheme)
    to_blocks, from_blocks = SOLVER_LAYOUT
    th_f = _floats(theta, i_theta)
    carry_f = out[0]
    ct_final, ct_states, ct_defl = ct

    def rebuild(f):
        return _with_floats(theta, i_theta, f)

    def context(old, ctrl, f):
        system, t0, scales, dt, inputs, options, loop = rebuild(f)
        ctx = _step_context(system, scheme, old, dt, _step_inputs(inputs, loop, ctrl))
        return system, ctx, scales

    # The residual's parameters P as a list of their floating-point leaves; the rest of P
    # (structure, integer leaves: the system's, the same at every step) from the start.
    p_template = context(carry0[0], carry0[5], th_f)
    i_p = _float_index(p_template)

    def params_of(old, ctrl, f):
        return _floats(context(old, ctrl, f), i_p)

    def split_blocks(v):
        blocks, last = to_blocks(carry0[0].y, carry0[0].z)
        return v[:blocks.size].reshape(blocks.shape), v[blocks.size:]

    def unknowns(v):
        return from_blocks(*split_blocks(v))

    def residual_of(v, p, p_full):
        y, z = unknowns(v)
        return _flat(list(residual(y, z, _with_floats(p_full, i_p, p))))

    def back_step(c, xs):
        ct_d, ct_th, fac, have, lam_later = c
        (old, ctrl, sol_y, sol_z, keep), ct_u, k = xs
        p, pre_vjp = jax.vjp(params_of, old, ctrl, th_f)
        p_full = _with_floats(p_template, i_p, p)  # the step's P, evaluated once
        scales = theta[2]
        y_sc = scales.y()
        z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
        # A frozen step's solution may be anything (NaN): linearise at the old level.
        v = jnp.where(keep, _flat(list(to_blocks(old.y / y_sc, old.z / z_sc))),
                      _flat(list(to_blocks(sol_y, sol_z))))

        def explicit(old, ctrl, f, p, v):
            system, t0, scales, dt, inputs, options, loop = rebuild(f)
            ctx = _with_floats(p_full, i_p, p)[1]
            new, _ = _finish(scheme, system, old, dt, ctx.ship_velocity,
                             *_unscaled(system, scales, *unknowns(v)), jnp.bool_(True))
            return _settle(system, loop, t0, dt, k, keep, old, new, ctrl)

        _, post_vjp = jax.vjp(explicit, old, ctrl, th_f, p, v)
        ct_state, ct_ctrl = ct_d
        ct_old, ct_ctrl_old, ct_th1, ct_p, ct_v = post_vjp(
            (ct_state, (ct_ctrl[0], ct_ctrl[1] + ct_u)))
        # J at the solution, formed (its cable blocks are written out: ~7 residual
        # evaluations) and applied transposed in the refinement, a few multiplications a
        # block where the residual's pullback costs ~2.3 evaluations a correction. The
        # refinement starts from the later step's lam when that is closer.
        mat = jacobian(*unknowns(v), p_full)
        lam, fac = adjoint_solve(
            lambda x: _flat(list(linalg.apply_transposed(mat, *split_blocks(x)))), ct_v, fac,
            have, lambda: linalg.factor(mat), split_blocks, guess=lam_later)
        _, pull_p = jax.vjp(lambda p_: residual_of(v, p_, p_full), p)
        ct_p = [a - b for a, b in zip(ct_p, pull_p(lam)[0], strict=True)]
        ct_old2, ct_ctrl2, ct_th2 = pre_vjp(ct_p)
        add = partial(jax.tree_util.tree_map, jnp.add)
        ct_th = add(ct_th, add(ct_th1, ct_th2))
        return ((add(ct_old, ct_old2), add(ct_ctrl_old, ct_ctrl2)), ct_th, fac, jnp.bool_(True),
                lam)

    def back_interval(c, xs):
        ct_d, ct_th, fac, have, lam_later = c
        k, ct_state_k, ct_u_k, saved_k = xs
        ct_state = jax.tree_util.tree_map(jnp.add, ct_d[0], ct_state_k)
        # Not one loop kernel with the steps inside (as in _interval): compile time.
        ct_d = (dataclasses.replace(ct_state, time=outer_loop_boundary(ct_state.time)), ct_d[1])
        if not store:  # checkpointed: this interval's steps again, forward
            saved_k = _interval(theta, scheme, every, True)(saved_k, k)[1][2]
        c = (ct_d, ct_th, fac, have, lam_later)
        c, _ = lax.scan(lambda c, xs: (back_step(c, xs), None), c,
                        (saved_k, ct_u_k, k * every + jnp.arange(every)), reverse=True)
        return c, None

    lam0 = jnp.zeros_like(_flat(list(to_blocks(carry0[0].y, carry0[0].z))))
    init = (ct_final, [jnp.zeros_like(a) for a in th_f], carry_f[1], carry_f[2], lam0)
    (ct_d, ct_th, *_), _ = lax.scan(
        back_interval, init, (k0 + jnp.arange(n_out), ct_states, ct_defl, saved),
        reverse=True)
    return ct_th, _floats(ct_d, i_carry)


def rollout(system: TowSystem, state0: State, scales: Scales, dt: Array, inputs: Schedule,
            options: NewtonOptions, loop, scheme: Scheme, n_out: int, every: int,
            checkpoint: bool = False, forward_mode: bool = True):
    """The whole run as a traceable function (no Python checks): ``n_out`` outputs, one
    every ``every`` steps of ``dt`` (s) from ``state0``.

    This is what objectives differentiate (and, in segments, what :func:`simulate`
    runs). Its derivatives are those of the discrete time-stepping (docs/model.md,
    gradients of whole runs): forward mode carries tangents through the steps (each
    Newton solve differentiated implicitly, :func:`towjax.solver.implicit_solve`),
    reverse mode runs the adjoint sweep. With ``checkpoint=True`` the sweep keeps the
    carry at output times only and recomputes each interval's steps (memory grows
    with ``n_out``, one more forward pass); with ``checkpoint=False`` it keeps every
    step's state and solution (~17 kB a step at N = 100). ``forward_mode=False``: for
    reverse mode only (``jax.grad``, ``jax.vjp``; a program that traces in ~3 s less),
    ``jax.jvp`` then raises.

    Returns ``(states, stats, status, failure)``: the :class:`State` at each output
    time (leading axis ``n_out``); per-step (iterations, residual, factorizations,
    deflections) with shape (n_out, every, ...); the run's status code and the first
    failure's data.
    """
    system = prepared(system)
    carry0 = _start(system, state0, scales, dt, inputs, loop, scheme)
    carry, (states, stats) = _advance(system, state0.time, scales, dt, inputs, options, loop,
                                      scheme, carry0, 0, n_out, every, checkpoint,
                                      forward_mode=forward_mode)
    return states, stats, carry[3], carry[4]


def _run_segment(system: TowSystem, state0: State, scales: Scales, dt: Array,
                 inputs: Schedule, options: NewtonOptions, loop, carry: tuple, k0: Array,
                 n_valid: Array, *, scheme: Scheme, n_out: int, every: int):
    """One segment of :func:`simulate`'s run: outputs ``k0 .. k0 + n_valid - 1`` (of a
    compiled size ``n_out``) from ``carry`` (ignored at ``k0 = 0``: the run's start)."""
    system = prepared(system)
    carry = lax.cond(k0 == 0,
                     lambda c: _start_traced(system, state0, scales, dt, inputs, loop, scheme),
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


def _run_program(args: tuple, kw: dict) -> tuple:
    """The :func:`towjax._executables.compiled_call` arguments of the compiled segment
    for ``args`` (its leaves arrays or ``jax.ShapeDtypeStruct``): name, key, static
    arguments and the build (lowering), which keeps the carry's shapes with it."""
    def build():
        system, state0, scales, dt, inputs, _, loop = args
        shapes = jax.eval_shape(lambda s, x0, sc, h, u, lp: _start_traced(
            prepared(s), x0, sc, h, u, lp, kw["scheme"]), system, state0, scales, dt, inputs, loop)
        leaves, treedef = jax.tree_util.tree_flatten(shapes)
        carry = (treedef, [(a.shape, np.dtype(a.dtype).str) for a in leaves])
        return _run.lower(*args, _zeros(carry), jnp.int32(0), jnp.int32(1), **kw), carry

    return "towjax.simulation._run_segment", args, kw, build


def _compiled_run(args: tuple, kw: dict):
    """The compiled segment (:func:`_run_segment`) for ``args``, a placeholder carry for
    its first call, and the seconds its compilation (or loading) took here (0 when
    reused; the wait when it was compiling in the background, :func:`prefetch_run`).
    Compiled once per process for each structure and set of shapes, and kept on disk
    under a key of those (:mod:`towjax._executables`: a second process loads it, and
    the carry's shapes, without tracing)."""
    t0 = _time.perf_counter()
    compiled, carry, how = _executables.compiled_call(
        *_run_program(args, kw), compiler_options=RUN_COMPILE_OPTIONS)
    return compiled, _zeros(carry), 0.0 if how == "memory" else _time.perf_counter() - t0


def _segment_args(system: TowSystem, state0: State, scales: Scales, dt: float,
                  inputs: Schedule, options: NewtonOptions, loop, scheme: Scheme, n_out: int,
                  every: int) -> tuple[tuple, dict]:
    """The compiled segment's dynamic and static arguments for a run."""
    return ((system, state0, scales, jnp.asarray(dt), inputs, options, loop),
            dict(scheme=scheme, n_out=segment_outputs(n_out, every), every=every))


def prefetch_run(system: TowSystem, state0: State, scales: Scales, dt: float,
                 inputs: Schedule, options: NewtonOptions, loop, scheme: Scheme, n_out: int,
                 every: int) -> bool:
    """Start compiling the program of :func:`run_segments` with these arguments in a
    background thread (:func:`towjax._executables.prefetch`), while the caller solves
    the steady state: ``state0`` and ``scales`` may be ``jax.ShapeDtypeStruct`` PyTrees
    (:func:`towjax.steady.steady_shapes`). Returns once the program is traced and
    lowered (XLA compiles it while the caller goes on), and whether it started one."""
    args, kw = _segment_args(system, state0, scales, dt, inputs, options, loop, scheme, n_out,
                             every)
    return _executables.prefetch(*_run_program(args, kw), compiler_options=RUN_COMPILE_OPTIONS,
                                 wait_traced=True)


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
    args, kw = _segment_args(system, state0, scales, dt, inputs, options, loop, scheme, n_out,
                             every)
    seg = kw["n_out"]
    compiled, carry, compile_s = _compiled_run(args, kw)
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
