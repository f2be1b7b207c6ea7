"""Newton's method on the step equations with the structured solve (MODEL.md section 6).

Two variants share one loop:

- full Newton (``reuse_jacobian=False``): the Jacobian is recomputed and factored
  at every iterate; convergence is quadratic (tested).
- modified (chord) Newton (``reuse_jacobian=True``, the default for time
  stepping): the last factor is reused -- across iterations *and* across time
  steps -- and refreshed only when an iteration contracts the residual by less
  than ``refresh_ratio`` (or diverges, in which case that iterate is rejected).
  Forming the Jacobian costs ~14 residual evaluations, so reuse is the main
  speed lever; the converged solution is the same (same residual, same tol).
"""

import dataclasses
from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax import linalg
from towjax.system import from_solver_layout


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NewtonOptions:
    """Newton iteration controls.

    Attributes:
        tol: convergence when max |scaled residual| <= tol (dimensionless; the
            residuals are scaled jumps, see :mod:`towjax.system`).
        max_iterations: iteration cap (static); a step that hits it unconverged is
            flagged and reported.
        reuse_jacobian: chord Newton with a carried factorisation (static).
        refresh_ratio: refactor when |r_new| > refresh_ratio |r_old|.
        batch_axis: name of the enclosing ``jax.vmap`` axis when solves are batched
            (static; None, the default: not batched). Under ``vmap`` the ``lax.cond``
            that refreshes the factor becomes a ``select``: every member would form and
            factor the Jacobian at every iteration. With the axis named, the chord
            iterations run in an inner loop without the Jacobian in its body, and
            between those loops the members that need a refresh get one: their
            Jacobians are formed one member at a time as unbatched computations (the
            member's unknowns and parameters gathered from the batch; the decisions are
            reduced over the batch with ``lax.psum``/``lax.pmin``, so the loop and the
            ``cond`` stay branches), so a refresh costs what it costs unbatched. Each
            member takes a new factor only if it asked for it itself, so every member's
            iterates are those of its unbatched solve. Valid only inside
            ``vmap(..., axis_name=batch_axis)`` (see :mod:`towjax.montecarlo`).
    """

    tol: float = 1e-9
    max_iterations: int = dataclasses.field(default=12, metadata=dict(static=True))
    reuse_jacobian: bool = dataclasses.field(default=True, metadata=dict(static=True))
    refresh_ratio: float = 0.2
    batch_axis: str | None = dataclasses.field(default=None, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NewtonResult:
    y: Array  # (N+1, 6) scaled node unknowns
    z: Array  # (n_b,) scaled terminal unknowns
    iterations: Array  # int, Newton updates taken
    factorizations: Array  # int, Jacobians formed and factored
    residual: Array  # max |scaled residual| at the returned point
    converged: Array  # bool
    history: Array  # (max_iterations + 1,) residual after each update (nan past the end)
    factor: linalg.BlockFactor  # last factorisation (for reuse in the next solve)


def _norm(rhs: Array, rhs_last: Array) -> Array:
    return jnp.maximum(jnp.max(jnp.abs(rhs)), jnp.max(jnp.abs(rhs_last)))


def newton_solve(residual: Callable, jacobian: Callable, y_guess: Array, z_guess: Array,
                 options: NewtonOptions, factor: linalg.BlockFactor | None = None,
                 have_factor: Array | bool = False,
                 member_jacobian: Callable | None = None) -> NewtonResult:
    """Solve residual(y, z) = 0 by Newton's method from (y_guess, z_guess).

    Args:
        residual: (y, z) -> (rhs, rhs_last), as :func:`towjax.system.step_residual`.
        jacobian: (y, z) -> :class:`~towjax.linalg.BlockTridiagonal`.
        factor: a factorisation to start from (chord Newton); ignored unless
            ``have_factor``.
        member_jacobian: with ``options.batch_axis`` only: (i, y, z) -> the Jacobian of
            batch member ``i`` at its (y, z), computed once, not per member (see
            :func:`_batched_loop`); None: every member evaluates ``jacobian``.

    The loop stops at convergence, at ``max_iterations``, or on a non-finite residual.
    """
    rhs, rhs_last = residual(y_guess, z_guess)
    res0 = _norm(rhs, rhs_last)
    hist0 = jnp.full(options.max_iterations + 1, jnp.nan).at[0].set(res0)
    if factor is None:  # a placeholder with the right shapes (never used unrefreshed)
        factor = jax.eval_shape(lambda: linalg.factor(jacobian(y_guess, z_guess)))
        factor = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), factor)
        have_factor = False
    refresh0 = jnp.logical_not(jnp.asarray(have_factor)) | (not options.reuse_jacobian)

    c0 = (y_guess, z_guess, rhs, rhs_last, res0, jnp.int32(0), jnp.int32(0), refresh0, hist0)
    if options.batch_axis is not None:
        (y, z, _, _, res, it, nfac, _, hist), fac = _batched_loop(residual, jacobian, options,
                                                                   c0, factor, member_jacobian)
    else:
        def body(c):
            s, fac = c
            fac = lax.cond(s[7], lambda: linalg.factor(jacobian(s[0], s[1])), lambda: fac)
            return _update(residual, options, s, fac), fac

        (y, z, _, _, res, it, nfac, _, hist), fac = lax.while_loop(
            lambda c: _active(options, c[0]), body, (c0, factor))
    return NewtonResult(y, z, it, nfac, res, (res <= options.tol) & jnp.isfinite(res), hist, fac)


def _active(options: NewtonOptions, s) -> Array:
    """The loop state ``s`` still iterates: not converged, under the cap, finite."""
    res, it = s[4], s[5]
    return (res > options.tol) & (it < options.max_iterations) & jnp.isfinite(res)


def _update(residual: Callable, options: NewtonOptions, s, fac: linalg.BlockFactor):
    """One Newton update of the loop state ``s`` = (y, z, rhs, rhs_last, res, it, nfac,
    refresh, hist) with the factor ``fac``; ``refresh`` says that ``fac`` was formed at
    this iterate (else it is a carried, chord factor)."""
    y, z, rhs, rhs_last, res, it, nfac, refresh, hist = s
    dx, dx_last = linalg.solve(fac, rhs, rhs_last)
    dy, dz = from_solver_layout(dx, dx_last)
    y1, z1 = y - dy, z - dz
    rhs1, rhs_last1 = residual(y1, z1)
    res1 = _norm(rhs1, rhs_last1)
    # A stale factor that makes things worse: reject the iterate, refactor.
    reject = ~refresh & ~(res1 < res)
    pick = lambda a, b: jnp.where(reject, a, b)  # noqa: E731
    y, z, rhs, rhs_last, res_new = (pick(y, y1), pick(z, z1), pick(rhs, rhs1),
                                    pick(rhs_last, rhs_last1), pick(res, res1))
    refresh_next = reject | (res_new > options.refresh_ratio * res) | (
        not options.reuse_jacobian)
    return (y, z, rhs, rhs_last, res_new, it + 1, nfac + refresh.astype(jnp.int32),
            refresh_next, jnp.where(jnp.arange(hist.shape[0]) == it + 1, res_new, hist))


def _batched_loop(residual: Callable, jacobian: Callable, options: NewtonOptions, s0,
                  factor: linalg.BlockFactor, member_jacobian: Callable | None = None):
    """The Newton loop of one member of a ``vmap`` over ``options.batch_axis``: the same
    updates as the unbatched loop, with the Jacobian out of the updates' loop body.

    With ``member_jacobian``, a refresh forms the Jacobian of each member that asked for
    one, one member at a time, as an unbatched computation (the member's unknowns and
    parameters are gathered from the batch): a refresh costs what it costs unbatched,
    not a Jacobian for every member of the batch (on a CPU a batched Jacobian and
    factorisation cost 0.7-1.0x B unbatched ones at B = 8-32, while a refresh is
    usually wanted by one member; docs/monte-carlo.md).
    """
    axis = options.batch_axis

    def refresh_batch(s, fac, need):
        new = lax.cond(lax.psum(need.astype(jnp.int32), axis) > 0,
                       lambda: linalg.factor(jacobian(s[0], s[1])), lambda: fac)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(need, a, b), new, fac)

    def refresh_members(s, fac, need):
        lane = lax.axis_index(axis)

        def one(c):
            pending, fac = c
            i = lax.pmin(jnp.where(pending, lane, jnp.iinfo(jnp.int32).max), axis)
            y_i, z_i = (lax.all_gather(v, axis)[i] for v in (s[0], s[1]))
            new = linalg.factor(member_jacobian(i, y_i, z_i))  # unbatched: once
            mine = lane == i
            fac = jax.tree_util.tree_map(lambda a, b: jnp.where(mine, a, b), new, fac)
            return pending & ~mine, fac

        # The cond keeps the (usual) no-refresh episode from entering the loop, whose
        # carried factor would otherwise be copied in and out (measured: 2x slower).
        any_need = lax.psum(need.astype(jnp.int32), axis) > 0
        return lax.cond(any_need, lambda: lax.while_loop(
            lambda c: lax.psum(c[0].astype(jnp.int32), axis) > 0, one, (need, fac))[1],
            lambda: fac)

    def episode(c):
        s, fac = c
        # The members due for a refresh get a new factor ...
        need = _active(options, s) & s[7]
        fac = (refresh_batch if member_jacobian is None else refresh_members)(s, fac, need)

        # ... then updates with it until converged or the next refresh is due.
        def more(sf):
            return _active(options, sf[0]) & (~sf[0][7] | sf[1])

        s, _ = lax.while_loop(more, lambda sf: (_update(residual, options, sf[0], fac),
                                                    jnp.zeros_like(sf[1])),
                              (s, need))
        return s, fac

    return lax.while_loop(lambda c: _active(options, c[0]), episode, (s0, factor))


def _member_of(tree, i: Array, axis: str):
    """Batch member ``i`` of every leaf of ``tree`` (inside ``vmap(axis_name=axis)``)."""
    return jax.tree_util.tree_map(lambda p: lax.all_gather(jnp.asarray(p), axis)[i], tree)


# ------------------------------------------------------------- implicit differentiation


def _zero_tangent(x):
    """A zero tangent of the right kind (float0 for integer and boolean values)."""
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(x.shape, dtype=jax.dtypes.float0)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _implicit(residual, jacobian, options, params, y_guess, z_guess, factor, have_factor):
    member = None
    if options.batch_axis is not None:
        def member(i, y, z):
            return jacobian(y, z, _member_of(params, i, options.batch_axis))
    return newton_solve(lambda y, z: residual(y, z, params),
                        lambda y, z: jacobian(y, z, params),
                        y_guess, z_guess, options, factor, have_factor, member)


@_implicit.defjvp
def _implicit_jvp(residual, jacobian, primals, tangents):
    options, params, y_guess, z_guess, factor, have_factor = primals
    out = _implicit(residual, jacobian, *primals)
    y, z = out.y, out.z
    # Implicit function theorem at the solution: J dx = -(dF/dparams) dparams. The
    # guess, the factor and the options only steer the iteration: no tangent.
    _, dF = jax.jvp(lambda p: residual(y, z, p), (params,), (tangents[1],))
    mat = jacobian(y, z, params)
    fac = linalg.factor(mat)  # at the solution, not the chord factor
    # One flat right-hand side: custom_linear_solve transposes only an all-linear b
    # (a block of dF can be a known zero, e.g. the cable rows for a vehicle parameter).
    n = dF[0].size
    split = lambda v: (v[:n].reshape(dF[0].shape), v[n:])  # noqa: E731
    flat = lambda a, b: jnp.concatenate([a.ravel(), b])  # noqa: E731
    dx = lax.custom_linear_solve(
        lambda v: flat(*linalg.apply(mat, *split(v))), -flat(*dF),
        solve=lambda _, b: flat(*linalg.solve(fac, *split(b))),
        transpose_solve=lambda _, b: flat(*linalg.solve_transposed(fac, *split(b))))
    dx = split(dx)
    dy, dz = from_solver_layout(*dx)
    t_out = jax.tree_util.tree_map(_zero_tangent, out)
    return out, dataclasses.replace(t_out, y=dy, z=dz)


def implicit_solve(residual: Callable, jacobian: Callable, params, y_guess: Array,
                   z_guess: Array, options: NewtonOptions,
                   factor: linalg.BlockFactor | None = None,
                   have_factor: Array | bool = False) -> NewtonResult:
    """:func:`newton_solve` of ``residual(y, z, params) = 0``, differentiable in ``params``.

    The solve itself is not differentiated (no unrolled iterations): derivatives of
    the solution come from the implicit function theorem, dx/dp = -J^{-1} dF/dp, with
    J factored once at the solution by the same block solver; reverse mode uses
    :func:`towjax.linalg.solve_transposed` (through ``lax.custom_linear_solve``).
    Both ``jax.jvp``/``jacfwd`` and ``jax.grad``/``vjp`` work. Only ``y`` and ``z`` of
    the result carry derivatives; the guess, ``factor`` and ``options`` have none.

    Args:
        residual: (y, z, params) -> (rhs, rhs_last), as :func:`towjax.system.step_residual`.
        jacobian: (y, z, params) -> :class:`~towjax.linalg.BlockTridiagonal`.
        params: a PyTree of everything the residual depends on (system, step context, ...).
    """
    if factor is None:  # a placeholder with the right shapes (never used unrefreshed)
        factor = jax.eval_shape(lambda: linalg.factor(jacobian(y_guess, z_guess, params)))
        factor = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), factor)
        have_factor = False
    return _implicit(residual, jacobian, options, params, y_guess, z_guess, factor,
                     jnp.asarray(have_factor))
