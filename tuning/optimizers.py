"""Pure-JAX first-order and quasi-Newton optimisers on PyTrees: Adam and L-BFGS.

Both minimise a scalar objective ``fun(params) -> loss`` over an arbitrary PyTree of
float arrays ``params`` (a dict, a registered dataclass such as
:class:`towjax.controller.FuzzyParams`, a single array, ...). Internally the PyTree is
flattened to one vector with :func:`jax.flatten_util.ravel_pytree`; every returned
``params`` has the structure of ``x0`` again.

The whole optimisation is one ``lax.while_loop`` inside a ``jax.jit`` that is cached on
the identity of ``fun`` (and of ``progress``, and of a learning-rate schedule): calling
the optimiser again with the *same function object* and inputs of the same shapes reuses
the compiled loop; numeric options (tolerances, a constant learning rate, ``b1``, ...)
are traced, so changing them does not recompile. The optimisers can also be called
inside a user's ``jax.jit``. They are not differentiable (``lax.while_loop`` has no
reverse-mode rule).

Every optimiser returns an :class:`OptimizeResult` whose :class:`History` records the
loss, the gradient norm and the iterate of every iteration, padded with NaN after the
last one. ``History.reason`` is an integer code; :data:`REASONS` maps it to text
(both defined in :mod:`tuning.iterations`, with what the optimisers share).

References:
    D. P. Kingma and J. Ba, "Adam: A method for stochastic optimization", ICLR 2015.
    J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006,
    ch. 3 (line searches, Alg. 3.5/3.6) and ch. 7 (L-BFGS, Alg. 7.4/7.5).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from jax import lax

from tuning.iterations import (
    FTOL,
    GTOL,
    LINESEARCH,
    MAXITER,
    NONFINITE,
    REASONS,
    RUNNING,
    STALLED,
    XTOL,
    Array,
    History,
    OptimizeResult,
    Progress,
    ProgressPrinter,
    PyTree,
    Static,
    all_finite,
    check_int,
    check_tol,
    flatten,
    init_history,
    make_history,
    print_progress,
    record,
    report,
    report_final,
    scalar_loss,
)

__all__ = ["FTOL", "GTOL", "LINESEARCH", "MAXITER", "NONFINITE", "REASONS", "STALLED", "XTOL",
           "AdamState", "History", "OptimizeResult", "ProgressPrinter", "adam", "adam_init",
           "adam_update", "lbfgs", "print_progress"]

Schedule = Callable[[Array], Array]

# ----------------------------------------------------------------------------- Adam


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdamState:
    """Adam moments (Kingma & Ba 2015, Alg. 1).

    Attributes:
        count: () int32, number of updates applied so far (``t - 1`` in the paper).
        mu: first-moment estimate, a PyTree like the parameters.
        nu: second-moment estimate, a PyTree like the parameters.
    """

    count: Array
    mu: PyTree
    nu: PyTree


def adam_init(params: PyTree) -> AdamState:
    """Zero moments for ``params`` (any PyTree of float arrays)."""
    zeros = jax.tree_util.tree_map(jnp.zeros_like, params)
    return AdamState(count=jnp.zeros((), jnp.int32), mu=zeros,
                     nu=jax.tree_util.tree_map(jnp.zeros_like, params))


def adam_update(grads: PyTree, state: AdamState, params: PyTree,
                learning_rate: float | Schedule = 1e-2, b1: float = 0.9, b2: float = 0.999,
                eps: float = 1e-8) -> tuple[PyTree, AdamState]:
    """One Adam step with bias correction (Kingma & Ba 2015, Alg. 1); pure function.

    With ``t = state.count + 1``::

        m = b1 m + (1 - b1) g,      v = b2 v + (1 - b2) g**2
        params -= lr * (m / (1 - b1**t)) / (sqrt(v / (1 - b2**t)) + eps)

    This is the building block for driving Adam from a Python loop with a *new
    objective every iteration*, e.g. robust tuning with fresh random samples (wave
    seeds, parameter perturbations) per step, which :func:`adam` (one fixed ``fun``)
    cannot express::

        state = adam_init(params)

        @jax.jit
        def step(params, state, key):
            loss, g = jax.value_and_grad(stochastic_loss)(params, key)
            params, state = adam_update(g, state, params, learning_rate=1e-2)
            return params, state, loss

        for i in range(500):
            key, sub = jax.random.split(key)
            params, state, loss = step(params, state, sub)

    Args:
        grads: gradient of the loss, a PyTree like ``params``.
        state: :class:`AdamState` from :func:`adam_init` or a previous update.
        params: current parameters, a PyTree of float arrays.
        learning_rate: step size (parameter units per unit normalised gradient), a float
            or a schedule ``schedule(step) -> lr`` called with ``step = state.count``
            (0 for the first update).
        b1, b2: decay rates of the first and second moments, in [0, 1).
        eps: added to ``sqrt(v_hat)`` in the denominator (gradient units).

    Returns:
        ``(new_params, new_state)``.
    """
    lr = learning_rate(state.count) if callable(learning_rate) else learning_rate
    t = state.count + 1
    mu = jax.tree_util.tree_map(lambda m, g: b1 * m + (1.0 - b1) * g, state.mu, grads)
    nu = jax.tree_util.tree_map(lambda v, g: b2 * v + (1.0 - b2) * g * g, state.nu, grads)
    c1 = 1.0 - jnp.asarray(b1, jnp.result_type(float)) ** t
    c2 = 1.0 - jnp.asarray(b2, jnp.result_type(float)) ** t

    def step(p, m, v):
        upd = lr * (m / c1) / (jnp.sqrt(v / c2) + eps)
        return (p - upd).astype(p.dtype)

    new_params = jax.tree_util.tree_map(step, params, mu, nu)
    return new_params, AdamState(count=t, mu=mu, nu=nu)


def adam(fun: Callable[[PyTree], Any], x0: PyTree, *, steps: int,
         learning_rate: float | Schedule = 1e-2, b1: float = 0.9, b2: float = 0.999,
         eps: float = 1e-8, gtol: float = 0.0, has_aux: bool = False,
         progress: Progress | None = None) -> OptimizeResult:
    """Minimise ``fun`` with Adam (Kingma & Ba 2015), the whole loop in one ``while_loop``.

    Each iteration applies :func:`adam_update` with the gradient at the current iterate,
    then evaluates loss and gradient at the new one (``steps + 1`` evaluations in all).
    A step that yields a non-finite loss, gradient or iterate is discarded and the run
    stops with reason ``"non-finite"``, returning the last finite iterate.

    Args:
        fun: objective, ``fun(params) -> ()`` loss, or ``(loss, aux)`` with ``has_aux``;
            must be traceable by JAX. Reuse the same function object to reuse the
            compiled loop.
        x0: initial parameters, any PyTree of float arrays.
        steps: maximum number of Adam updates (>= 0); also the history length - 1.
        learning_rate: float or schedule ``schedule(step) -> lr`` (step 0 first), see
            :func:`adam_update`.
        b1, b2, eps: Adam constants, see :func:`adam_update`.
        gtol: stop (reason ``"gtol"``) when the gradient norm is ``<= gtol``; 0 runs all
            steps unless the gradient vanishes exactly.
        has_aux: ``fun`` returns ``(loss, aux)``; the aux at the final iterate is
            returned as ``result.aux``.
        progress: None or ``progress(iteration, loss, grad_norm)``, called on the host
            after every iteration (through ``jax.debug.callback``), e.g.
            :data:`print_progress`.

    Returns:
        :class:`OptimizeResult`; ``reason`` is ``"maxiter"`` when all steps ran.
    """
    steps = check_int("steps", steps, 0)
    check_tol("gtol", gtol)
    schedule = Static(learning_rate) if callable(learning_rate) else None
    lr_value = 0.0 if callable(learning_rate) else learning_rate
    return _adam_jit(Static(fun), Static(progress), schedule, x0, lr_value, b1, b2, eps,
                     gtol, steps=steps, has_aux=bool(has_aux))


def _adam_impl(fun_s, progress_s, schedule_s, x0, lr_value, b1, b2, eps, gtol, *, steps,
               has_aux):
    fun, progress = fun_s.value, progress_s.value
    lr = schedule_s.value if schedule_s is not None else lr_value
    x, unravel = flatten(x0)

    def value_and_grad(xf):
        def f(v):
            out = fun(unravel(v))
            if has_aux:
                return scalar_loss(out[0]), out[1]
            return scalar_loss(out), None

        (loss, aux), grad = jax.value_and_grad(f, has_aux=True)(xf)
        return loss, aux, grad

    def cond(c):
        return c["start"] | ((c["reason"] == RUNNING) & (c["it"] < steps))

    def body(c):
        # The first pass evaluates x0 through the loop's own evaluation (no update), so
        # that the compiled program holds the objective once, not twice.
        start = c["start"]
        x_new, st_new = adam_update(c["g"], c["state"], c["x"], lr, b1, b2, eps)
        x_new = jnp.where(start, c["x"], x_new)
        st_new = jax.tree_util.tree_map(partial(jnp.where, start), c["state"], st_new)
        f_new, aux_new, g_new = value_and_grad(x_new)
        gn_new = jnp.linalg.norm(g_new)
        ok = all_finite(f_new, g_new, x_new)
        it = c["it"] + ok.astype(c["it"].dtype)

        def pick(new, old):
            return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)

        reason = jnp.where(~ok, NONFINITE, jnp.where(gn_new <= gtol, GTOL, RUNNING))
        hist = record(c["hist"], it, ok, f_new, gn_new, x_new)
        out = dict(x=pick(x_new, c["x"]), state=pick(st_new, c["state"]),
                   f=pick(f_new, c["f"]), aux=pick(aux_new, c["aux"]),
                   g=pick(g_new, c["g"]), gn=pick(gn_new, c["gn"]), it=it,
                   reason=reason.astype(jnp.int32), hist=hist, n_eval=c["n_eval"] + 1,
                   start=jnp.asarray(False))
        # the first point, as it is (finite or not)
        reason0 = jnp.where(~all_finite(f_new, g_new), NONFINITE,
                            jnp.where(gn_new <= gtol, GTOL, RUNNING)).astype(jnp.int32)
        first = dict(c, f=f_new, aux=aux_new, g=g_new, gn=gn_new, reason=reason0,
                     hist=record(c["hist"], c["it"], jnp.asarray(True), f_new, gn_new, x_new),
                     n_eval=c["n_eval"] + 1, start=jnp.asarray(False))
        out = jax.tree_util.tree_map(partial(jnp.where, start), first, out)
        report(progress, out["it"], out["f"], out["gn"])
        return out

    # placeholders until the first pass: NaN loss and gradient, zeros of the aux's
    # structure (traced for its shapes only when there is one)
    nan = jnp.asarray(jnp.nan, x.dtype)
    aux0 = None
    if has_aux:
        aux0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype),
                                      jax.eval_shape(value_and_grad, x)[1])
    carry = dict(x=x, state=adam_init(x), f=nan, aux=aux0, g=jnp.full_like(x, jnp.nan),
                 gn=nan, it=jnp.zeros((), jnp.int32),
                 reason=jnp.asarray(RUNNING, jnp.int32),
                 hist=init_history(steps, x, nan, nan), n_eval=jnp.zeros((), jnp.int32),
                 start=jnp.asarray(True))
    c = lax.while_loop(cond, body, carry)
    report_final(progress, c["it"], c["f"], c["gn"])
    n_eval = c["n_eval"]
    history = make_history(c["hist"], unravel, c["it"], c["reason"], n_eval, n_eval)
    return OptimizeResult(params=unravel(c["x"]), loss=c["f"], grad_norm=c["gn"],
                          history=history, aux=c["aux"] if has_aux else None)


_adam_jit = jax.jit(_adam_impl, static_argnums=(0, 1, 2), static_argnames=("steps", "has_aux"))


# ----------------------------------------------------------------------------- line searches

_C1 = 1e-4  # sufficient-decrease constant (Nocedal & Wright eq. 3.4)
_C2 = 0.9  # curvature constant for quasi-Newton directions (N&W eq. 3.7)

# line-search status: no acceptable point / sufficient decrease only / strong Wolfe
_LS_FAIL, _LS_ARMIJO, _LS_WOLFE = 0, 1, 2


def _inner(a_lo, a_hi):
    """The middle 80 % of the interval between ``a_lo`` and ``a_hi``: (left, right)."""
    width = jnp.abs(a_hi - a_lo)
    return jnp.minimum(a_lo, a_hi) + 0.1 * width, jnp.maximum(a_lo, a_hi) - 0.1 * width


def _cubic_min(a_lo, f_lo, d_lo, a_hi, f_hi, d_hi):
    """Minimiser of the cubic through (a, f, f') at both ends (N&W eq. 3.59) when it lies
    in the middle 80 % of the interval; bisection otherwise or when it is undefined."""
    d1 = d_lo + d_hi - 3.0 * (f_lo - f_hi) / (a_lo - a_hi)
    disc = d1 * d1 - d_lo * d_hi
    d2 = jnp.sign(a_hi - a_lo) * jnp.sqrt(jnp.maximum(disc, 0.0))
    a = a_hi - (a_hi - a_lo) * (d_hi + d2 - d1) / (d_hi - d_lo + 2.0 * d2)
    left, right = _inner(a_lo, a_hi)
    ok = (jnp.isfinite(a) & (disc >= 0.0) & (a >= left) & (a <= right)
          & jnp.isfinite(f_hi) & jnp.isfinite(d_hi))
    return jnp.where(ok, a, 0.5 * (a_lo + a_hi))


def _quadratic_min(a_lo, f_lo, d_lo, a_hi, f_hi):
    """Minimiser of the quadratic through (a, f, f') at ``a_lo`` and f at ``a_hi`` (N&W
    eq. 3.57), for a far end whose slope was not evaluated, clipped to the middle 80 %
    of the interval (bisection when it is undefined): a far end high above the linear
    model gives the step a tenth of the way from ``a_lo``."""
    w = a_hi - a_lo
    curv = (f_hi - f_lo - d_lo * w) / (w * w)
    a = a_lo - d_lo / (2.0 * curv)
    left, right = _inner(a_lo, a_hi)
    ok = jnp.isfinite(a) & (curv > 0.0) & jnp.isfinite(f_hi)
    return jnp.where(ok, jnp.clip(a, left, right), 0.5 * (a_lo + a_hi))


def _wolfe_search(value_and_pullback, x, f0, g0, d, a0, max_evals, start=False):
    """Strong-Wolfe line search, Nocedal & Wright Alg. 3.5 (bracketing) + 3.6 (zoom).

    One ``lax.while_loop`` of at most ``max_evals`` trials (and one more evaluation at
    the end, see below). A trial evaluates the loss, ``value_and_pullback(x) ->
    (f, pullback)``, and its gradient, ``pullback()``, only when the loss alone does not
    settle the trial: one without sufficient decrease, or not below the bracket's low
    end, becomes the bracket's far end on its loss alone (a whole-run gradient costs
    several forward runs). The zoom interpolates with a cubic when both ends' slopes are
    known, else with the quadratic through the low end's loss and slope and the far
    end's loss. A non-finite loss or gradient counts as "too far".

    When a trial below the low end still descends too steeply for the curvature
    condition against a far end rejected on its loss — the loss falls almost linearly
    up to a wall: the edge of a cliff, where no Wolfe point lies before it, or a very
    steep smooth rise — the wall is located by bisection on losses alone, until the
    bracket is within 10 % of its far end; the lowest such point is then evaluated once
    more, with its gradient, as one more pass of the same loop (so that the compiled
    program holds one evaluation of the objective, not two: for a whole-run loss each
    is a whole run and its adjoint sweep to compile). (Against a smooth rise this may
    end past the minimiser, with sufficient decrease but without the curvature
    condition: status ``_LS_ARMIJO``.) When no strong-Wolfe point is found the best point with
    sufficient decrease is returned (status ``_LS_ARMIJO``), if any.

    With ``start`` (traced bool; ``f0``, ``g0`` and ``d`` are then placeholders, ``d``
    zero) there is no search: the loss and gradient at ``x`` itself are evaluated as
    that final pass, and returned as they are, finite or not (status ``_LS_FAIL`` when
    not): the optimiser's first point, through the same evaluation of the objective.

    Returns:
        ``(status, alpha, f, g, any_finite, n_values, n_gradients)``: status code, step,
        loss and gradient at ``x + alpha d`` (``f0``, ``g0`` when status is
        ``_LS_FAIL``), whether any trial's loss was finite (a search whose losses were
        finite fails as "line search failed", not "non-finite"), and the numbers of
        loss and of gradient evaluations.
    """
    d0 = g0 @ d
    zero = jnp.zeros_like(f0)
    no_gradient = jnp.full_like(g0, jnp.nan)

    def searching(c):
        return (c["phase"] < 2) & (c["i"] < max_evals)

    def cond(c):
        # after the search, one more pass for the gradient at a point found on its loss
        return searching(c) | ((c["status"] != _LS_FAIL) & ~c["res_has_g"] & ~c["final"])

    def body(c):
        search = searching(c)
        bracketing = c["phase"] == 0
        edge = c["edge"]
        zoom = jnp.where(
            c["hi_slope"],
            _cubic_min(c["lo"], c["f_lo"], c["d_lo"], c["hi"], c["f_hi"], c["d_hi"]),
            jnp.where(edge, 0.5 * (c["lo"] + c["hi"]),
                      _quadratic_min(c["lo"], c["f_lo"], c["d_lo"], c["hi"], c["f_hi"])))
        a = jnp.where(search, jnp.where(bracketing, c["a_cur"], zoom), c["res_a"])
        f_a, pullback = value_and_pullback(x + a * d)
        decrease = jnp.isfinite(f_a) & (f_a <= f0 + _C1 * a * d0)
        # the far end on the loss alone: Alg. 3.5's zoom(a_prev, a), Alg. 3.6's hi = a
        far_by_loss = ~decrease | jnp.where(bracketing, (c["i"] > 0) & (f_a >= c["f_prev"]),
                                            f_a >= c["f_lo"])
        with_gradient = ~search | (~far_by_loss & ~edge)
        g_a = lax.cond(with_gradient, pullback, lambda: no_gradient)
        # the final pass: only its loss and gradient are kept
        final = dict(c, final=jnp.asarray(True), f_r=f_a, g_r=g_a)
        good = with_gradient & all_finite(g_a)  # a non-finite gradient: too far as well
        passed = ~far_by_loss & edge  # a lower point towards the edge, on its loss alone
        far = ~(good | passed)
        dp = jnp.where(good, g_a @ d, jnp.nan)
        wolfe = good & (jnp.abs(dp) <= -_C2 * d0)
        flip = bracketing & good & ~wolfe & (dp >= 0.0)  # Alg. 3.5's zoom(a, a_prev)
        extend = bracketing & good & ~wolfe & ~flip  # still descending: extrapolate
        swap = ~bracketing & good & (dp * (c["hi"] - c["lo"]) >= 0.0)  # Alg. 3.6's hi = lo
        edge_next = edge | (~bracketing & ~c["hi_slope"] & good & ~wolfe & ~swap)

        trial = (a, f_a, dp)
        prev = (c["a_prev"], c["f_prev"], c["d_prev"])
        lo = (c["lo"], c["f_lo"], c["d_lo"])
        hi = (c["hi"], c["f_hi"], c["d_hi"])

        def pick(bracket_value, zoom_value):
            return jnp.where(bracketing, bracket_value, zoom_value)

        new_lo = [pick(jnp.where(far, p, t), jnp.where(far, k, t))
                  for p, t, k in zip(prev, trial, lo, strict=True)]
        new_hi = [pick(jnp.where(far, t, p), jnp.where(far, t, jnp.where(swap, k, h)))
                  for p, t, k, h in zip(prev, trial, lo, hi, strict=True)]
        # the far end's slope is known unless the trial itself became the far end
        hi_slope = ~far & (bracketing | c["hi_slope"] | swap)

        width = jnp.abs(new_hi[0] - new_lo[0])
        done = (wolfe | (edge_next & (width <= 0.1 * jnp.abs(new_hi[0])))
                | (~bracketing & (width <= 1e-14 * jnp.maximum(jnp.abs(new_hi[0]), 1e-300))))
        phase = jnp.where(done, 2, jnp.where(extend, 0, 1)).astype(jnp.int32)

        better = (good | passed) & (c["status"] < _LS_WOLFE) & (f_a < c["res_f"])
        take = wolfe | better
        status = jnp.where(wolfe, _LS_WOLFE, jnp.where(better, _LS_ARMIJO, c["status"]))
        # the best point that has its gradient: the result if the final evaluation fails
        take_g = good & take
        new = dict(
            i=c["i"] + 1, n_grad=c["n_grad"] + with_gradient.astype(jnp.int32),
            phase=phase, edge=edge_next,
            a_cur=jnp.where(extend, 2.0 * a, c["a_cur"]),
            a_prev=jnp.where(extend, a, c["a_prev"]),
            f_prev=jnp.where(extend, f_a, c["f_prev"]),
            d_prev=jnp.where(extend, dp, c["d_prev"]),
            lo=new_lo[0], f_lo=new_lo[1], d_lo=new_lo[2],
            hi=new_hi[0], f_hi=new_hi[1], d_hi=new_hi[2], hi_slope=hi_slope,
            res_a=jnp.where(take, a, c["res_a"]), res_f=jnp.where(take, f_a, c["res_f"]),
            res_g=jnp.where(take, g_a, c["res_g"]), res_has_g=jnp.where(take, good,
                                                                        c["res_has_g"]),
            status=status.astype(jnp.int32),
            g_status=jnp.where(take_g, status, c["g_status"]).astype(jnp.int32),
            g_a=jnp.where(take_g, a, c["g_a"]), g_f=jnp.where(take_g, f_a, c["g_f"]),
            g_g=jnp.where(take_g, g_a, c["g_g"]),
            any_finite=c["any_finite"] | jnp.isfinite(f_a),
            final=c["final"], f_r=c["f_r"], g_r=c["g_r"],
        )
        return jax.tree_util.tree_map(partial(jnp.where, search), new, final)

    fail = jnp.asarray(_LS_FAIL, jnp.int32)
    start = jnp.asarray(start)
    carry = dict(i=jnp.zeros((), jnp.int32), n_grad=jnp.zeros((), jnp.int32),
                 # a start goes straight to the final pass, at res_a = 0
                 phase=jnp.where(start, 2, 0).astype(jnp.int32), edge=jnp.asarray(False),
                 a_cur=jnp.asarray(a0, f0.dtype), a_prev=zero, f_prev=f0, d_prev=d0,
                 lo=zero, f_lo=f0, d_lo=d0, hi=zero, f_hi=f0, d_hi=d0,
                 hi_slope=jnp.asarray(True),
                 res_a=zero, res_f=f0, res_g=g0, res_has_g=~start,
                 status=jnp.where(start, _LS_ARMIJO, fail).astype(jnp.int32),
                 g_status=fail, g_a=zero, g_f=f0, g_g=g0, any_finite=jnp.asarray(False),
                 final=jnp.asarray(False), f_r=f0, g_r=g0)
    c = lax.while_loop(cond, body, carry)

    # the point found on its loss alone, evaluated again with its gradient (final pass)
    final = c["final"]
    f_r = jnp.where(final, c["f_r"], c["res_f"])
    g_r = jnp.where(final, c["g_r"], c["res_g"])
    ok = all_finite(f_r, g_r, jnp.linalg.norm(g_r))  # an overflowing norm is no gradient
    use = ~final | ok | start
    wolfe_r = jnp.abs(g_r @ d) <= -_C2 * d0
    status = jnp.where(final, jnp.where(ok, jnp.where(wolfe_r, _LS_WOLFE, _LS_ARMIJO),
                                        c["g_status"]), c["status"]).astype(jnp.int32)
    n = final.astype(jnp.int32)
    return (status, jnp.where(use, c["res_a"], c["g_a"]), jnp.where(use, f_r, c["g_f"]),
            jnp.where(use, g_r, c["g_g"]), c["any_finite"], c["i"] + n, c["n_grad"] + n)


def _armijo_search(value_and_pullback, x, f0, g0, d, a0, max_evals, start=False):
    """Backtracking line search for sufficient decrease (N&W Alg. 3.1) with safeguarded
    quadratic interpolation (new step in [0.1, 0.5] times the old one; halving after a
    non-finite trial). The gradient is evaluated at the accepted point only. Same
    arguments (``start``: one evaluation at ``x``) and return convention as
    :func:`_wolfe_search`."""
    d0 = g0 @ d
    no_gradient = jnp.full_like(g0, jnp.nan)
    start = jnp.asarray(start)
    limit = jnp.where(start, 1, max_evals)

    def cond(c):
        return (c["status"] == _LS_FAIL) & (c["i"] < limit)

    def body(c):
        a = jnp.where(start, 0.0, c["a"])
        f_a, pullback = value_and_pullback(x + a * d)
        decrease = start | (jnp.isfinite(f_a) & (f_a <= f0 + _C1 * a * d0))
        g_a = lax.cond(decrease, pullback, lambda: no_gradient)
        ok = decrease & all_finite(g_a) & (~start | all_finite(f_a, jnp.linalg.norm(g_a)))
        keep = ok | start  # a start's values are returned as they are
        a_q = -d0 * a * a / (2.0 * (f_a - f0 - d0 * a))
        shrink = jnp.isfinite(f_a) & ~decrease & jnp.isfinite(a_q)
        a_next = jnp.where(shrink, jnp.clip(a_q, 0.1 * a, 0.5 * a), 0.5 * a)
        return dict(i=c["i"] + 1, n_grad=c["n_grad"] + decrease.astype(jnp.int32),
                    a=jnp.where(ok, a, a_next),
                    res_f=jnp.where(keep, f_a, c["res_f"]),
                    res_g=jnp.where(keep, g_a, c["res_g"]),
                    status=jnp.where(ok, _LS_ARMIJO, _LS_FAIL).astype(jnp.int32),
                    any_finite=c["any_finite"] | jnp.isfinite(f_a))

    carry = dict(i=jnp.zeros((), jnp.int32), n_grad=jnp.zeros((), jnp.int32),
                 a=jnp.asarray(a0, f0.dtype), res_f=f0, res_g=g0,
                 status=jnp.asarray(_LS_FAIL, jnp.int32), any_finite=jnp.asarray(False))
    c = lax.while_loop(cond, body, carry)
    alpha = jnp.where(c["status"] == _LS_FAIL, 0.0, c["a"])
    return (c["status"], alpha, c["res_f"], c["res_g"], c["any_finite"], c["i"],
            c["n_grad"])


# ----------------------------------------------------------------------------- L-BFGS


def _two_loop(g, S, Y, rho, k, head, gamma):
    """L-BFGS two-loop recursion (N&W Alg. 7.4): returns ``-H g``.

    ``S``, ``Y``: (m, n) circular buffers of steps and gradient changes, ``rho``: (m,)
    ``1 / (s.y)``, ``k``: number of valid pairs, ``head``: slot of the next pair,
    ``gamma``: scale of the initial matrix ``H0 = gamma I``.
    """
    m = S.shape[0]
    order = jnp.arange(m)
    idxs = (head - 1 - order) % m  # newest first
    valid = order < k

    def first(q, inp):
        idx, v = inp
        a = jnp.where(v, rho[idx] * (S[idx] @ q), 0.0)
        return q - a * Y[idx], a

    q, alphas = lax.scan(first, g, (idxs, valid))

    def second(r, inp):
        idx, v, a = inp
        b = jnp.where(v, rho[idx] * (Y[idx] @ r), 0.0)
        return r + jnp.where(v, a - b, 0.0) * S[idx], None

    r, _ = lax.scan(second, gamma * q, (idxs, valid, alphas), reverse=True)
    return -r


def lbfgs(fun: Callable[[PyTree], Any], x0: PyTree, *, maxiter: int = 100, memory: int = 10,
          gtol: float = 1e-8, ftol: float = 0.0, xtol: float = 0.0,
          line_search: str = "wolfe", max_linesearch: int = 20,
          progress: Progress | None = None, args: tuple = ()) -> OptimizeResult:
    """Minimise ``fun`` with L-BFGS (Nocedal & Wright 2006, Alg. 7.4/7.5).

    The search direction comes from the two-loop recursion over the last ``memory``
    pairs ``(s, y)`` with the initial matrix ``gamma I``, ``gamma = s.y / y.y`` of the
    newest pair (first iteration: steepest descent scaled to a step of length <= 1).
    The step length comes from a line search started at 1:

    * ``"wolfe"``: strong Wolfe conditions (``c1 = 1e-4``, ``c2 = 0.9``), bracketing
      and zoom with cubic interpolation (N&W Alg. 3.5/3.6); if no Wolfe point is found
      within ``max_linesearch`` evaluations, the best point with sufficient decrease is
      accepted. The loss history is then non-increasing.
    * ``"armijo"``: backtracking for sufficient decrease only.

    A trial's gradient is computed (the reverse pass of ``jax.vjp``, under ``lax.cond``)
    only when its loss does not reject it: a trial rejected on its loss costs a forward
    evaluation alone (with a whole-run objective, a fraction of a gradient).
    ``History.n_values`` and ``History.n_gradients`` count both kinds. The loss and
    gradient at ``x0`` are the first pass of the same loop, through the line search's
    evaluation: the compiled program holds the objective once (for a whole-run loss,
    one run and one adjoint sweep to compile).

    A pair with too little curvature (``s.y <= 1e-10 |s| |y|``, possible with
    ``"armijo"`` or an inexact Wolfe point) is skipped. Non-finite trial points shrink
    the step; if a line search finds no point with sufficient decrease, the run stops
    at the current iterate with reason ``"line search failed"`` (``"non-finite"`` when
    every trial was NaN/inf, or when the loss at ``x0`` is). Returned params are
    always the last finite iterate.

    Args:
        fun: objective ``fun(params) -> ()`` loss, traceable by JAX. Reuse the same
            function object to reuse the compiled loop.
        x0: initial parameters, any PyTree of float arrays.
        maxiter: maximum number of iterations (accepted steps), >= 0.
        memory: number of stored correction pairs ``m``, >= 1.
        gtol: stop when the Euclidean gradient norm is ``<= gtol`` (absolute, in loss
            units per parameter unit).
        ftol: if > 0, stop when ``f_k - f_{k+1} <= ftol * max(|f_k|, |f_{k+1}|, 1)``.
        xtol: if > 0, stop when ``|x_{k+1} - x_k| <= xtol * (xtol + |x_{k+1}|)``
            (Euclidean norms of the flattened parameters).
        line_search: ``"wolfe"`` or ``"armijo"``.
        max_linesearch: maximum trials per line search, >= 1 (and one evaluation more
            when the edge of a cliff in the loss was located on losses alone).
        progress: None or ``progress(iteration, loss, grad_norm)``, called on the host
            after every iteration, e.g. :data:`print_progress`.
        args: extra arguments, ``fun(params, *args)``: data (arrays, PyTrees) held fixed
            during the run and not differentiated. Calls that differ only in ``args``
            reuse one compiled loop (e.g. the stages of a continuation in a
            smoothing temperature).

    Returns:
        :class:`OptimizeResult`.
    """
    maxiter = check_int("maxiter", maxiter, 0)
    memory = check_int("memory", memory, 1)
    max_linesearch = check_int("max_linesearch", max_linesearch, 1)
    if line_search not in ("wolfe", "armijo"):
        raise ValueError(f"line_search must be 'wolfe' or 'armijo', got {line_search!r}")
    for name, tol in (("gtol", gtol), ("ftol", ftol), ("xtol", xtol)):
        check_tol(name, tol)
    if not isinstance(args, tuple):
        raise ValueError(f"args must be a tuple, got {type(args).__name__}")
    return _lbfgs_jit(Static(fun), Static(progress), x0, gtol, ftol, xtol, args,
                      maxiter=maxiter, memory=memory, line_search=line_search,
                      max_linesearch=max_linesearch)


def _lbfgs_impl(fun_s, progress_s, x0, gtol, ftol, xtol, args, *, maxiter, memory,
                line_search, max_linesearch):
    fun, progress = fun_s.value, progress_s.value
    x, unravel = flatten(x0)
    n = x.size
    dtype = x.dtype

    def loss(v):
        return scalar_loss(fun(unravel(v), *args))

    def value_and_pullback(xf):  # the gradient only when the line search asks for it
        f, vjp = jax.vjp(loss, xf)
        return f, lambda: vjp(jnp.ones_like(f))[0]

    search = _wolfe_search if line_search == "wolfe" else _armijo_search

    def cond(c):
        return c["start"] | ((c["reason"] == RUNNING) & (c["it"] < maxiter))

    def body(c):
        # The first pass evaluates the loss and gradient at x0 through the line search's
        # own evaluation (``start``), so that the compiled program holds the objective
        # once: for a whole-run loss, one run and one adjoint sweep to compile, not two.
        start = c["start"]
        x, f, g, gn = c["x"], c["f"], c["g"], c["gn"]
        k, head = c["k"], c["head"]
        newest = (head - 1) % memory
        sy = c["S"][newest] @ c["Y"][newest]
        yy = c["Y"][newest] @ c["Y"][newest]
        gamma = jnp.where(k > 0, sy / yy, jnp.minimum(1.0, 1.0 / gn))
        d = _two_loop(g, c["S"], c["Y"], c["rho"], k, head, gamma)
        descent = jnp.isfinite(g @ d) & (g @ d < 0.0)
        d = jnp.where(descent, d, -jnp.minimum(1.0, 1.0 / gn) * g)
        k = jnp.where(descent, k, 0)  # bad direction: restart from steepest descent
        d = jnp.where(start, 0.0, d)

        status, alpha, f_new, g_new, any_finite, n_val, n_grad = search(
            value_and_pullback, x, f, g, d, 1.0, max_linesearch, start)
        gn_new = jnp.linalg.norm(g_new)
        finite_g = jnp.isfinite(gn_new)
        ok = (status != _LS_FAIL) & finite_g
        s = alpha * d
        x_new = x + s
        y = g_new - g
        sy_new = s @ y
        good_pair = ok & (sy_new > 1e-10 * jnp.linalg.norm(s) * jnp.linalg.norm(y))
        S = c["S"].at[head].set(jnp.where(good_pair, s, c["S"][head]))
        Y = c["Y"].at[head].set(jnp.where(good_pair, y, c["Y"][head]))
        rho = c["rho"].at[head].set(jnp.where(good_pair, 1.0 / sy_new, c["rho"][head]))
        head = jnp.where(good_pair, (head + 1) % memory, head)
        k = jnp.where(good_pair, jnp.minimum(k + 1, memory), k)

        it = c["it"] + ok.astype(c["it"].dtype)
        f_tol = (ftol > 0) & (f - f_new <= ftol * jnp.maximum(
            jnp.maximum(jnp.abs(f), jnp.abs(f_new)), 1.0))
        x_tol = (xtol > 0) & (jnp.linalg.norm(s) <= xtol * (xtol + jnp.linalg.norm(x_new)))
        reason = jnp.where(
            ~ok, jnp.where(any_finite & finite_g, LINESEARCH, NONFINITE),
            jnp.where(gn_new <= gtol, GTOL,
                      jnp.where(f_tol, FTOL, jnp.where(x_tol, XTOL, RUNNING)))
        ).astype(jnp.int32)
        hist = record(c["hist"], it, ok, f_new, gn_new, x_new)
        out = dict(x=jnp.where(ok, x_new, x), f=jnp.where(ok, f_new, f),
                   g=jnp.where(ok, g_new, g), gn=jnp.where(ok, gn_new, gn), S=S, Y=Y, rho=rho,
                   k=k, head=head, it=it, reason=reason, hist=hist,
                   n_values=c["n_values"] + n_val, n_gradients=c["n_gradients"] + n_grad,
                   start=jnp.asarray(False))
        # the first point: a gradient whose norm overflows is not usable either
        reason0 = jnp.where(status == _LS_FAIL, NONFINITE,
                            jnp.where(gn_new <= gtol, GTOL, RUNNING)).astype(jnp.int32)
        first = dict(c, f=f_new, g=g_new, gn=gn_new, reason=reason0,
                     hist=record(c["hist"], c["it"], jnp.asarray(True), f_new, gn_new, x),
                     n_values=n_val, n_gradients=n_grad, start=jnp.asarray(False))
        out = jax.tree_util.tree_map(partial(jnp.where, start), first, out)
        report(progress, out["it"], out["f"], out["gn"])
        return out

    nan = jnp.asarray(jnp.nan, dtype)  # placeholders until the first pass
    carry = dict(x=x, f=nan, g=jnp.full_like(x, jnp.nan), gn=nan,
                 S=jnp.zeros((memory, n), dtype),
                 Y=jnp.zeros((memory, n), dtype), rho=jnp.zeros((memory,), dtype),
                 k=jnp.zeros((), jnp.int32), head=jnp.zeros((), jnp.int32),
                 it=jnp.zeros((), jnp.int32), reason=jnp.asarray(RUNNING, jnp.int32),
                 hist=init_history(maxiter, x, nan, nan),
                 n_values=jnp.zeros((), jnp.int32), n_gradients=jnp.zeros((), jnp.int32),
                 start=jnp.asarray(True))
    c = lax.while_loop(cond, body, carry)
    report_final(progress, c["it"], c["f"], c["gn"])
    history = make_history(c["hist"], unravel, c["it"], c["reason"], c["n_values"],
                           c["n_gradients"])
    return OptimizeResult(params=unravel(c["x"]), loss=c["f"], grad_norm=c["gn"],
                          history=history)


_lbfgs_jit = jax.jit(_lbfgs_impl, static_argnums=(0, 1),
                     static_argnames=("maxiter", "memory", "line_search", "max_linesearch"))
