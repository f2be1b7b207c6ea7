"""Newton's method on the step equations with the structured solve (docs/model.md: Newton step).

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
import math
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from towjax import linalg
from towjax.errors import ConfigError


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

    def __post_init__(self):
        # Checked when given as numbers (inside traced code the leaves are arrays).
        if isinstance(self.tol, int | float) and not (math.isfinite(self.tol)
                                                      and self.tol > 0.0):
            raise ConfigError("NewtonOptions.tol", self.tol, "must be a finite number > 0")
        if isinstance(self.refresh_ratio, int | float) and not (
                math.isfinite(self.refresh_ratio) and 0.0 < self.refresh_ratio <= 1.0):
            raise ConfigError("NewtonOptions.refresh_ratio", self.refresh_ratio,
                              "must lie in (0, 1]")
        if (isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int)
                or self.max_iterations < 1):
            raise ConfigError("NewtonOptions.max_iterations", self.max_iterations,
                              "must be an integer >= 1")


class Layout(NamedTuple):
    """How a caller's unknowns (y, z) map to the block-tridiagonal system the solver
    factors (``blocks`` (K, b) and the ``last`` block): the caller knows its ordering
    (:data:`towjax.system.SOLVER_LAYOUT` for the cable and its terminal), the solver
    does not. Both functions must be hashable (they are static arguments)."""

    to_blocks: Callable  # (y, z) -> (blocks, last)
    from_blocks: Callable  # (blocks, last) -> (y, z)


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
                 member_jacobian: Callable | None = None, *, layout: Layout) -> NewtonResult:
    """Solve residual(y, z) = 0 by Newton's method from (y_guess, z_guess).

    Args:
        layout: how the caller's unknowns map to the block system (a :class:`Layout`
            or a pair of its two functions).
        residual: (y, z) -> (rhs, rhs_last), as :func:`towjax.system.step_residual`.
        jacobian: (y, z) -> :class:`~towjax.linalg.BlockTridiagonal`.
        factor: a factorisation to start from (chord Newton); ignored unless
            ``have_factor``.
        member_jacobian: with ``options.batch_axis`` only: (i, y, z) -> the Jacobian of
            batch member ``i`` at its (y, z), computed once, not per member (see
            :func:`_episodes`); None: every member evaluates ``jacobian``.

    The loop stops at convergence, at ``max_iterations``, or on a non-finite residual.
    """
    if factor is None:  # a placeholder with the right shapes (never used unrefreshed)
        factor = linalg.placeholder_factor(y_guess, z_guess)
        have_factor = False
    refresh0 = jnp.logical_not(jnp.asarray(have_factor)) | (not options.reuse_jacobian)
    # The residual has the layout of the unknowns (a square system).
    layout = Layout(*layout)
    rhs0, rhs_last0 = layout.to_blocks(jnp.zeros_like(y_guess), jnp.zeros_like(z_guess))
    zero = jnp.int32(0)
    s0 = _Iterate(y=y_guess, z=z_guess, rhs=rhs0, rhs_last=rhs_last0,
                  res=jnp.asarray(jnp.inf), y_try=y_guess, z_try=z_guess,
                  pending=jnp.bool_(True), fresh=jnp.bool_(False), refresh=refresh0, it=zero,
                  nfac=zero, hist=jnp.full(options.max_iterations + 1, jnp.nan))
    s, fac = _newton_loop(residual, jacobian, options, s0, factor, member_jacobian,
                          layout.from_blocks)
    return NewtonResult(s.y, s.z, s.it, s.nfac, s.res, (s.res <= options.tol)
                        & jnp.isfinite(s.res), s.hist, fac)


class _Iterate(NamedTuple):
    """The state of the Newton loop (scaled unknowns, solver-layout residuals)."""

    y: Array  # the accepted iterate
    z: Array
    rhs: Array  # its residual
    rhs_last: Array
    res: Array  # its max |residual| (inf before the guess is evaluated)
    y_try: Array  # a trial point, to be evaluated when ``pending``
    z_try: Array
    pending: Array  # bool
    fresh: Array  # bool: the trial comes from a factor formed at the accepted iterate
    refresh: Array  # bool: a new factor is due before the next update
    it: Array  # Newton updates (trials) so far
    nfac: Array  # Jacobians formed and factored
    hist: Array  # accepted max |residual| after each update


def _active(options: NewtonOptions, s: _Iterate) -> Array:
    """The accepted iterate is not converged, the cap is not reached, it is finite."""
    return (s.res > options.tol) & (s.it < options.max_iterations) & jnp.isfinite(s.res)


def _maybe(pred: Array, fn: Callable, x):
    """``fn(x)`` if ``pred`` else ``x``, as a loop of zero or one iterations: XLA updates a
    loop's carry in place, where a ``lax.cond`` would copy ``x`` (the carried factor,
    ~80 kB at N = 100) whenever it is kept."""
    return lax.while_loop(lambda c: c[1], lambda c: (fn(c[0]), jnp.zeros_like(c[1])),
                          (x, jnp.asarray(pred)))[0]


def _evaluate(residual: Callable, options: NewtonOptions, s: _Iterate) -> _Iterate:
    """Evaluate the pending trial; accept it, or reject it (a stale factor made things
    worse: keep the iterate, refactor); decide whether the next update needs a new
    factor (the contraction was poorer than ``refresh_ratio``)."""
    rhs1, rhs_last1 = residual(s.y_try, s.z_try)
    res1 = _norm(rhs1, rhs_last1)
    first = s.it == 0
    accept = first | s.fresh | (res1 < s.res)
    pick = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
    res_new = pick(res1, s.res)
    refresh = jnp.where(first, s.refresh, ~accept | (res_new > options.refresh_ratio * s.res)
                        | (not options.reuse_jacobian))
    return s._replace(y=pick(s.y_try, s.y), z=pick(s.z_try, s.z), rhs=pick(rhs1, s.rhs),
                      rhs_last=pick(rhs_last1, s.rhs_last), res=res_new, pending=jnp.bool_(False),
                      refresh=refresh,
                      hist=jnp.where(jnp.arange(s.hist.shape[0]) == s.it, res_new, s.hist))


def _propose(s: _Iterate, fac: linalg.BlockFactor, fresh, from_blocks: Callable
             ) -> _Iterate:
    """A Newton update from the accepted iterate with the factor ``fac``: the next trial."""
    dy, dz = from_blocks(*linalg.solve(fac, s.rhs, s.rhs_last))
    return s._replace(y_try=s.y - dy, z_try=s.z - dz, pending=jnp.bool_(True),
                      fresh=jnp.asarray(fresh), it=s.it + 1)


def _newton_loop(residual: Callable, jacobian: Callable, options: NewtonOptions, s0: _Iterate,
                 factor: linalg.BlockFactor, member_jacobian: Callable | None,
                 from_blocks: Callable):
    """The Newton loop: chord updates with the carried factor while they contract well,
    and, when they do not, a new factor at the accepted iterate.

    The program holds one residual evaluation, one Jacobian and two solves: an inner
    loop evaluates trials and proposes chord updates until converged or a refresh is
    due; an outer loop refreshes and proposes from the new factor. The carried factor
    is never the result of a conditional (see :func:`_maybe`).

    Under ``vmap`` (``options.batch_axis`` set) the members' refreshes are decided
    together; with ``member_jacobian``, a refresh forms the Jacobian of each member
    that asked for one, one member at a time, as an unbatched computation (the
    member's unknowns and parameters are gathered from the batch): a refresh costs
    what it costs unbatched, not a Jacobian for every member of the batch (on a CPU a
    batched Jacobian and factorisation cost 0.7-1.0x B unbatched ones at B = 8-32,
    while a refresh is usually wanted by one member; docs/monte-carlo.md).
    """
    axis = options.batch_axis

    def refresh_one(s, fac, need):
        return _maybe(need, lambda f: linalg.factor(jacobian(s.y, s.z)), fac)

    def refresh_batch(s, fac, need):
        new = lax.cond(lax.psum(need.astype(jnp.int32), axis) > 0,
                       lambda: linalg.factor(jacobian(s.y, s.z)), lambda: fac)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(need, a, b), new, fac)

    def refresh_members(s, fac, need):
        lane = lax.axis_index(axis)

        def one(c):
            pending, fac = c
            i = lax.pmin(jnp.where(pending, lane, jnp.iinfo(jnp.int32).max), axis)
            y_i, z_i = (lax.all_gather(v, axis)[i] for v in (s.y, s.z))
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

    if axis is None:
        refresh = refresh_one
    else:
        refresh = refresh_batch if member_jacobian is None else refresh_members

    def chord(s, fac):
        def body(s):
            s = _evaluate(residual, options, s)
            return _maybe(_active(options, s) & ~s.refresh,
                          lambda s: _propose(s, fac, False, from_blocks), s)

        return lax.while_loop(lambda s: s.pending, body, s)

    def episode(c):
        s, fac = c
        need = _active(options, s) & s.refresh
        fac = refresh(s, fac, need)
        s = _propose(s._replace(nfac=s.nfac + need.astype(jnp.int32)), fac, True, from_blocks)
        return chord(s, fac), fac

    return lax.while_loop(lambda c: _active(options, c[0]), episode,
                          (chord(s0, factor), factor))


def _member_of(tree, i: Array, axis: str):
    """Batch member ``i`` of every leaf of ``tree`` (inside ``vmap(axis_name=axis)``)."""
    return jax.tree_util.tree_map(lambda p: lax.all_gather(jnp.asarray(p), axis)[i], tree)


# ------------------------------------------------------------- implicit differentiation


def zero_tangent(x):
    """A zero tangent of the right kind (float0 for integer and boolean values)."""
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(x.shape, dtype=jax.dtypes.float0)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _implicit(residual, jacobian, layout, options, params, y_guess, z_guess, factor,
              have_factor):
    member = None
    if options.batch_axis is not None:
        def member(i, y, z):
            return jacobian(y, z, _member_of(params, i, options.batch_axis))
    return newton_solve(lambda y, z: residual(y, z, params),
                        lambda y, z: jacobian(y, z, params),
                        y_guess, z_guess, options, factor, have_factor, member,
                        layout=layout)


#: Refinement of the implicit derivative's linear solves: stop when the residual of
#: the linear system is below ``_REFINE_RTOL`` times its right-hand side (max norms),
#: or after ``_REFINE_MAX`` corrections; then a Jacobian is formed at the solution.
_REFINE_RTOL = 1e-12
_REFINE_MAX = 16


def _refine(apply_op: Callable, precondition: Callable, fresh: Callable, b: Array,
            have_factor: Array) -> Array:
    """x with ``apply_op(x) = b``, by iterative refinement preconditioned with a factor.

    ``precondition`` solves with the Newton solve's last factor, formed at an earlier
    iterate (or step), so it is a close approximation of the operator: each correction
    costs one application of the operator (a Jacobian-vector product of the residual, or
    its transpose) and one block solve, and the error shrinks by about the contraction
    the Newton iteration had with that factor (at most ``refresh_ratio``). If
    ``_REFINE_MAX`` corrections do not reach the tolerance, ``fresh()`` supplies a
    preconditioner from a Jacobian factored at the solution (a direct solve, as
    without refinement) and the refinement goes on from there.
    """
    scale = jnp.max(jnp.abs(b))

    def run(pre, x, r, limit):
        def cond(c):
            return (c[2] < limit) & (jnp.max(jnp.abs(c[1])) > _REFINE_RTOL * scale)

        def body(c):
            x = c[0] + pre(c[1])
            return x, b - apply_op(x), c[2] + 1

        return lax.while_loop(cond, body, (x, r, jnp.int32(0)))

    x, r, _ = run(precondition, jnp.zeros_like(b), b, jnp.where(have_factor, _REFINE_MAX, 0))
    # Rarely taken (a zero- or one-iteration loop, so the fresh factor is formed only then).
    done = jnp.max(jnp.abs(r)) <= _REFINE_RTOL * scale
    x, r = lax.while_loop(lambda c: ~c[2], lambda c: (*run(fresh(), c[0], c[1], 4)[:2],
                                                      jnp.bool_(True)), (x, r, done))[:2]
    return x


#: The backward sweep's refinement stops when max |J^T x - b| <= ADJOINT_RTOL max |b|
#: (a step's adjoint, like the forward Newton's tolerance of 1e-9 on its scaled
#: residual, solved once per step). Against 1e-13 (1000x tighter) the paper run's
#: gradient (N = 50, 15,000 steps, the six gains) changes by <= 9.2e-8 relative in each
#: component (1.4e-9 but for the smallest, the depth loop's K_D), 9.7e-10 in norm; the
#: sweep takes 4.4 corrections a step instead of 5.3 at 1e-12 (docs/performance.md,
#: twelfth session). 1e-9 changes K_D by 9.3e-7.
ADJOINT_RTOL = 1e-10

#: A run's backward sweep keeps its carried factor while each refinement correction
#: contracts the residual by this factor or better, and factors J at the step's
#: solution when one does not. Measured on the paper scenario (N = 50, 5,000 steps):
#: 0.2 (the forward chord's refresh ratio) took 9.6 corrections and 4 factorisations a
#: step's adjoint on average, 0.05 took 4.0 corrections and 21 factorisations in all, and
#: the sweep 30 % less time; 0.01-0.05 are within 5 % of each other.
ADJOINT_CONTRACTION = 0.05


def adjoint_solve(apply_transposed: Callable, b: Array, factor: linalg.BlockFactor,
                  have_factor: Array, fresh: Callable, split: Callable,
                  guess: Array | None = None) -> tuple[Array, linalg.BlockFactor]:
    """x with J^T x = b for a run's backward sweep, and the factor to carry to the next
    (earlier) step.

    The transposed counterpart of the chord Newton loop: refinement preconditioned
    with a factor carried from step to step (``apply_transposed``: x -> J^T x, in a run's
    sweep the transposed product with J formed at the step's solution; one transposed
    block solve a correction), while each
    correction contracts the residual by :data:`ADJOINT_CONTRACTION` or better; when
    one does not (or ``_REFINE_MAX`` do not reach ``ADJOINT_RTOL``), ``fresh()`` factors
    J at this step's solution, that factor finishes the solve and is carried on.
    ``b`` and x are flat, in the block layout (``split``: flat -> (blocks, last)).
    ``guess``: a starting x (in a run's sweep the later step's x), taken when its
    residual b - J^T guess is smaller than b (one product more; at the paper's N = 50
    it saves one correction of ~4.5 a step), else the refinement starts from 0.
    b = 0 costs no correction (a frozen step).
    """
    scale = jnp.max(jnp.abs(b))
    x0, r0 = jnp.zeros_like(b), b
    if guess is not None:
        r_guess = b - apply_transposed(guess)
        take = jnp.max(jnp.abs(r_guess)) < scale
        x0, r0 = jnp.where(take, guess, x0), jnp.where(take, r_guess, r0)

    def run(fac, x, r, limit, stall):
        def cond(c):
            return c[3] & (c[2] < limit) & (jnp.max(jnp.abs(c[1])) > ADJOINT_RTOL * scale)

        def body(c):
            x, r, n, _ = c
            x1 = x + jnp.concatenate([a.ravel() for a in
                                      linalg.solve_transposed(fac, *split(r))])
            r1 = b - apply_transposed(x1)
            new, old = jnp.max(jnp.abs(r1)), jnp.max(jnp.abs(r))
            better = new < old  # a stale factor can make things worse: keep x then
            return (jnp.where(better, x1, x), jnp.where(better, r1, r), n + 1,
                    new <= stall * old)

        return lax.while_loop(cond, body, (x, r, jnp.int32(0), jnp.bool_(True)))[:2]

    x, r = run(factor, x0, r0, jnp.where(have_factor, _REFINE_MAX, 0), ADJOINT_CONTRACTION)
    need = jnp.max(jnp.abs(r)) > ADJOINT_RTOL * scale
    factor = _maybe(need, lambda f: fresh(), factor)
    x, _ = run(factor, x, r, jnp.where(need, 4, 0), 1.0)
    if _ADJOINT_TAP is not None:  # measurements count the sweep's factorisations
        jax.debug.callback(_ADJOINT_TAP, need)
    return x, factor


#: A host callback ``tap(refreshed)`` called at every step's adjoint solve when set
#: (for measurements such as docs/performance.md's refactorisation counts; no test
#: uses it: it is traced into the program, so set it before compiling).
_ADJOINT_TAP = None


@_implicit.defjvp
def _implicit_jvp(residual, jacobian, layout, primals, tangents):
    options, params, y_guess, z_guess, factor, have_factor = primals
    out = _implicit(residual, jacobian, layout, *primals)
    y, z = out.y, out.z
    # Implicit function theorem at the solution: J dx = -(dF/dparams) dparams. The
    # guess, the factor and the options only steer the iteration: no tangent.
    _, dF = jax.jvp(lambda p: residual(y, z, p), (params,), (tangents[1],))
    # J (in the solver's layout of the unknowns) as a linear map: no Jacobian formed.
    _, lin = jax.linearize(lambda y_, z_: residual(y_, z_, params), y, z)
    # One flat right-hand side: custom_linear_solve transposes only an all-linear b
    # (a block of dF can be a known zero, e.g. the cable rows for a vehicle parameter).
    n = dF[0].size
    split = lambda v: (v[:n].reshape(dF[0].shape), v[n:])  # noqa: E731
    flat = lambda a, b: jnp.concatenate([a.ravel(), b])  # noqa: E731
    # The Newton solve's last factor: a placeholder if none was ever formed (a run that
    # starts at its steady state converges from the predictor, without a Jacobian).
    fac = out.factor
    have = jnp.asarray(have_factor) | (out.factorizations > 0)

    def refined(block_solve):
        """A solve of custom_linear_solve: refinement with ``block_solve`` (J or J^T)."""
        def with_factor(f):
            return lambda r: flat(*block_solve(f, *split(r)))

        def fresh():
            return with_factor(linalg.factor(jacobian(y, z, params)))

        return lambda op, b: _refine(op, with_factor(fac), fresh, b, have)

    dx = lax.custom_linear_solve(
        lambda v: flat(*lin(*layout.from_blocks(*split(v)))), -flat(*dF),
        solve=refined(linalg.solve), transpose_solve=refined(linalg.solve_transposed))
    dx = split(dx)
    dy, dz = layout.from_blocks(*dx)
    t_out = jax.tree_util.tree_map(zero_tangent, out)
    return out, dataclasses.replace(t_out, y=dy, z=dz)


def implicit_solve(residual: Callable, jacobian: Callable, params, y_guess: Array,
                   z_guess: Array, options: NewtonOptions,
                   factor: linalg.BlockFactor | None = None,
                   have_factor: Array | bool = False, *, layout: Layout) -> NewtonResult:
    """:func:`newton_solve` of ``residual(y, z, params) = 0``, differentiable in ``params``.

    The solve itself is not differentiated (no unrolled iterations): derivatives of
    the solution come from the implicit function theorem, J dx/dp = -dF/dp at the
    solution. The linear system is solved by iterative refinement preconditioned with
    the Newton solve's own last factor (J applied as a Jacobian-vector product of the
    residual, or its transpose in reverse mode, and one block solve per correction,
    to a residual of 1e-12 relative; usually 1-8 corrections), with a Jacobian formed
    and factored at the solution only when no factor exists or the refinement does
    not converge; reverse mode uses :func:`towjax.linalg.solve_transposed` (through
    ``lax.custom_linear_solve``).
    Both ``jax.jvp``/``jacfwd`` and ``jax.grad``/``vjp`` work. Only ``y`` and ``z`` of
    the result carry derivatives; the guess, ``factor`` and ``options`` have none.

    Args:
        residual: (y, z, params) -> (rhs, rhs_last), as :func:`towjax.system.step_residual`.
        jacobian: (y, z, params) -> :class:`~towjax.linalg.BlockTridiagonal`.
        params: a PyTree of everything the residual depends on (system, step context, ...).
        layout: how the unknowns map to the block system (:class:`Layout`).
    """
    if factor is None:  # a placeholder with the right shapes (never used unrefreshed)
        factor = linalg.placeholder_factor(y_guess, z_guess)
        have_factor = False
    return _implicit(residual, jacobian, Layout(*layout), options, params, y_guess, z_guess,
                     factor, jnp.asarray(have_factor))


# ------------------------------------------------------- small dense systems, implicitly


class RootResult(NamedTuple):
    """The result of :func:`dense_root`."""

    x: Array  # (n,) the solution (the last iterate)
    residual: Array  # max |F(x)|
    iterations: Array  # int, Newton updates taken
    converged: Array  # bool, max |F(x)| <= tol


def _dense_update(jac: Array, r: Array, x: Array, max_step: float | None) -> Array:
    """One damped Newton update of :func:`dense_root`: at most ``max_step`` in max |dx|
    (smooth where dx -> 0, so the iteration stays differentiable where it is traced)."""
    dx = linalg.solve_small(jac, -r)
    if max_step is not None:
        dx = dx * (max_step / jnp.maximum(jnp.max(jnp.abs(dx)), max_step))
    return x + dx


def _dense_newton(residual, jacobian, tol, max_iterations, max_step, params, x0):
    """Damped Newton on F(x, params) = 0 with a dense Jacobian (not differentiated)."""
    def f(x):
        return residual(x, params)

    def jac(x):
        return jax.jacfwd(f)(x) if jacobian is None else jacobian(x, params)

    def cond(c):
        return (c[2] < max_iterations) & (jnp.max(jnp.abs(c[1])) > tol)

    def body(c):
        x = _dense_update(jac(c[0]), c[1], c[0], max_step)
        return x, f(x), c[2] + 1

    x0 = jnp.asarray(x0, dtype=float)
    x, r, k = lax.while_loop(cond, body, (x0, f(x0), jnp.int32(0)))
    res = jnp.max(jnp.abs(r))
    return RootResult(x=x, residual=res, iterations=k, converged=res <= tol)


def _dense_host(residual, jacobian, tol, max_iterations, max_step, params, x0) -> RootResult:
    """:func:`_dense_newton`'s iteration driven from Python (concrete values): the
    residual and the Jacobian are the caller's own compiled programs, nothing else is
    compiled, and the residual may raise (its errors are the Python edge's)."""
    x = jnp.asarray(x0, dtype=float)
    r, k = residual(x, params), 0
    while k < max_iterations and float(jnp.max(jnp.abs(r))) > tol:  # NaN stops too
        x = _dense_update(jacobian(x, params), r, x, max_step)
        r, k = residual(x, params), k + 1
    res = jnp.max(jnp.abs(r))
    return RootResult(x=x, residual=res, iterations=jnp.int32(k), converged=res <= tol)


_dense = jax.custom_jvp(_dense_newton, nondiff_argnums=(0, 1, 2, 3, 4))


@_dense.defjvp
def _dense_jvp(residual, jacobian, tol, max_iterations, max_step, primals, tangents):
    params, x0 = primals
    out = _dense(residual, jacobian, tol, max_iterations, max_step, params, x0)
    # The implicit function theorem at the solution, as for implicit_solve: J dx =
    # -(dF/dparams) dparams with the exact Jacobian (the iteration's may be approximate);
    # the guess only steers the iteration: no tangent.
    _, dF = jax.jvp(lambda p: residual(out.x, p), (params,), (tangents[0],))
    J = jax.jacfwd(lambda x: residual(x, params))(out.x)
    dx = lax.custom_linear_solve(lambda v: J @ v, -dF,
                                 solve=lambda _, b: linalg.solve_small(J, b),
                                 transpose_solve=lambda _, b: linalg.solve_small(J.T, b))
    t_out = jax.tree_util.tree_map(zero_tangent, out)
    return out, t_out._replace(x=dx)


def dense_root(residual: Callable, x0: Array, params, *, tol: float, max_iterations: int,
               max_step: float | None = None, jacobian: Callable | None = None,
               host: bool = False) -> RootResult:
    """Newton for a small system ``residual(x, params) = 0`` (n unknowns, a dense n x n
    Jacobian), differentiable in ``params`` by the same mechanism as
    :func:`implicit_solve`: a ``jax.custom_jvp`` whose tangent solves J dx = -dF/dp at the
    solution (through ``lax.custom_linear_solve``, so reverse mode works too). The
    iterations are not differentiated. What the steady state's terminal equilibrium, the
    trim and the calibration solve (:mod:`towjax.vehicle`, :mod:`towjax.trim`).

    Args:
        residual: (x, params) -> (n,) residual; traceable.
        x0: (n,) initial guess (steers the iteration; no derivatives).
        params: a PyTree of everything the residual depends on.
        tol: stop when max |F| <= tol (0: always ``max_iterations`` updates).
        max_iterations: at most this many updates (static).
        max_step: damping: at most this max |dx| per update (None: full steps).
        jacobian: (x, params) -> (n, n) Jacobian for the iteration (an approximation is
            enough: the solution and its derivatives use the residual's own); default
            ``jax.jacfwd`` of the residual.
        host: iterate from Python on concrete values (the same update and stopping
            rule; no derivatives): for a residual that is itself a sequence of compiled
            programs with checks between them (the steady state of the Python edge), so
            that no program holding the whole iteration is compiled. ``jacobian`` is
            then required (a compiled function).
    """
    if host:
        if jacobian is None:
            raise ValueError("dense_root(host=True) needs the Jacobian as a compiled function")
        return _dense_host(residual, jacobian, float(tol), int(max_iterations),
                           None if max_step is None else float(max_step), params, x0)
    return _dense(residual, jacobian, float(tol), int(max_iterations),
                  None if max_step is None else float(max_step), params, x0)
