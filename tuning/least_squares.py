"""Nonlinear least squares on PyTrees: Levenberg-Marquardt and Gauss-Newton in pure JAX.

:func:`gauss_newton` minimises ``F(x) = 0.5 * ||r(x)||^2`` for a residual function
``r: PyTree -> (m,)`` with the Jacobian from ``jax.jacfwd`` or ``jax.jacrev``, the whole
iteration in one ``lax.while_loop`` (cached on the identity of ``residual_fn``, like the
optimisers of :mod:`tuning.optimizers`). At the solution it also returns the Jacobian
and the usual linearised estimate of the parameter covariance.

References:
    H. B. Nielsen, "Damping parameter in Marquardt's method", IMM-REP-1999-05, DTU 1999.
    K. Madsen, H. B. Nielsen and O. Tingleff, *Methods for Non-Linear Least Squares
    Problems*, 2nd ed., DTU 2004, Alg. 3.16 (LM) and sec. 3.1 (damped Gauss-Newton).
    D. W. Marquardt, "An algorithm for least-squares estimation of nonlinear
    parameters", J. SIAM 11 (1963) 431-441 (scaling by diag(J^T J)).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jax import lax

from tuning.iterations import (
    FTOL,
    GTOL,
    LINESEARCH,
    NONFINITE,
    RUNNING,
    STALLED,
    XTOL,
    History,
    OptimizeResult,
    Progress,
    Static,
    all_finite,
    check_int,
    check_tol,
    flatten,
    init_history,
    make_history,
    record,
    report,
    report_final,
)

Array = jax.Array
PyTree = Any

_C1 = 1e-4  # sufficient-decrease constant of the Gauss-Newton backtracking
_MU_MAX = 1e30  # LM damping (relative to diag(J^T J)) beyond which the run has stalled


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True, kw_only=True)
class LeastSquaresResult(OptimizeResult):
    """:class:`~tuning.optimizers.OptimizeResult` of :func:`gauss_newton`, plus the
    linearisation at the solution.

    ``loss`` is ``0.5 * ||r||^2`` and ``grad_norm`` is ``||J^T r||_2``. The parameter
    vector ``p`` (n,) below is ``ravel_pytree(params)``: the leaves in
    ``jax.tree_util.tree_leaves`` order, each flattened in C order.

    Attributes:
        residual: (m,) residual at ``params``.
        jacobian: (m, n) ``dr/dp`` at ``params``.
        sigma2: () residual variance estimate ``||r||^2 / (m - n)`` (NaN if m <= n), in
            squared residual units.
        covariance: (n, n) ``sigma2 * (J^T J)^{-1}``, the covariance of ``p`` under the
            linearised model with independent residual errors of equal variance; NaN
            when J is (numerically) rank deficient. Residuals scaled by their standard
            deviations give ``sigma2 ~ 1``; then ``(J^T J)^{-1}`` alone is the
            covariance.
        stderr: standard errors ``sqrt(diag(covariance))`` as a PyTree like ``params``.
    """

    residual: Array
    jacobian: Array
    sigma2: Array
    covariance: Array
    stderr: PyTree


def gauss_newton(residual_fn: Callable[[PyTree], Array], x0: PyTree, *, maxiter: int = 50,
                 method: str = "lm", damping0: float = 1e-3, gtol: float = 1e-10,
                 xtol: float = 1e-10, ftol: float = 1e-12, jacobian: str = "fwd",
                 max_backtrack: int = 30,
                 progress: Progress | None = None) -> LeastSquaresResult:
    """Minimise ``0.5 * ||residual_fn(params)||^2`` by Levenberg-Marquardt or Gauss-Newton.

    ``method="lm"`` (Madsen, Nielsen & Tingleff 2004, Alg. 3.16, with Marquardt's
    scaling): the step solves ``(J^T J + mu D) h = -J^T r`` with
    ``D = diag(J^T J)`` (floored at ``1e-12 max(D)``), so the damping ``mu`` is
    dimensionless and the method is invariant to rescaling the parameters. The gain
    ratio ``rho = (F(x) - F(x + h)) / (0.5 h^T (mu D h - J^T r))`` decides: ``rho > 0``
    accepts the step and sets ``mu *= max(1/3, 1 - (2 rho - 1)^3)``, ``nu = 2``
    (Nielsen 1999); otherwise the step is rejected and ``mu *= nu``, ``nu *= 2``. A
    trial with non-finite residual or Jacobian is rejected the same way. Each trial,
    accepted or rejected, is one iteration.

    ``method="gn"``: the Gauss-Newton step ``h = -J^+ r`` (least-squares solve, robust
    to rank deficiency) with backtracking (halving, at most ``max_backtrack`` trials)
    until ``F(x + a h) <= F(x) + 1e-4 a (J^T r).h``; one iteration per accepted step.

    Stopping: ``||J^T r||_2 <= gtol`` (reason ``"gtol"``); the proposed step satisfies
    ``||h|| <= xtol (xtol + ||x||)`` (``"xtol"``); an accepted step decreases F by
    ``<= ftol F`` (``"ftol"``); the LM damping exceeds ``1e30`` (``"stalled"``); no
    backtracking step decreases F (``"line search failed"``, ``"non-finite"`` if all
    trials were NaN/inf). Norms are Euclidean, over the flattened parameters.

    Args:
        residual_fn: ``r(params) -> (m,)`` float array, traceable by JAX.
        x0: initial parameters, any PyTree of float arrays (n entries in all).
        maxiter: maximum number of iterations, >= 0.
        method: ``"lm"`` or ``"gn"``.
        damping0: initial LM damping ``mu`` relative to ``diag(J^T J)`` (the ``tau`` of
            Madsen et al.), > 0; small (1e-6..1e-3) for a good ``x0``, ~1 for a poor one.
        gtol, xtol, ftol: tolerances, >= 0 (see above).
        jacobian: ``"fwd"`` (``jax.jacfwd``, n forward passes, best for m >= n) or
            ``"rev"`` (``jax.jacrev``, m reverse passes).
        max_backtrack: maximum residual evaluations per Gauss-Newton line search, >= 1.
        progress: None or ``progress(iteration, loss, grad_norm)`` called on the host
            after every iteration, e.g. :data:`tuning.optimizers.print_progress`.

    Returns:
        :class:`LeastSquaresResult` with ``jacobian``, ``covariance`` and ``stderr`` at
        the solution.
    """
    maxiter = check_int("maxiter", maxiter, 0)
    max_backtrack = check_int("max_backtrack", max_backtrack, 1)
    if method not in ("lm", "gn"):
        raise ValueError(f"method must be 'lm' or 'gn', got {method!r}")
    if jacobian not in ("fwd", "rev"):
        raise ValueError(f"jacobian must be 'fwd' or 'rev', got {jacobian!r}")
    if isinstance(damping0, (int, float)) and not damping0 > 0.0:
        raise ValueError(f"damping0 must be > 0, got {damping0!r}")
    for name, tol in (("gtol", gtol), ("ftol", ftol), ("xtol", xtol)):
        check_tol(name, tol)
    return _gn_jit(Static(residual_fn), Static(progress), x0, damping0, gtol, xtol, ftol,
                   maxiter=maxiter, method=method, jacobian=jacobian,
                   max_backtrack=max_backtrack)


def _gn_impl(fun_s, progress_s, x0, damping0, gtol, xtol, ftol, *, maxiter, method, jacobian,
             max_backtrack):
    residual_fn, progress = fun_s.value, progress_s.value
    x, unravel = flatten(x0)

    def res(xf):
        r = jnp.asarray(residual_fn(unravel(xf)))
        if r.ndim != 1:
            raise ValueError(f"residual_fn must return a 1-D array, got shape {r.shape}")
        return r

    jac = jax.jacfwd(res) if jacobian == "fwd" else jax.jacrev(res)

    r0 = res(x)
    J0 = jac(x)
    F0 = 0.5 * (r0 @ r0)
    g0 = J0.T @ r0
    gn0 = jnp.linalg.norm(g0)
    reason0 = jnp.where(~all_finite(r0, J0), NONFINITE, jnp.where(gn0 <= gtol, GTOL, RUNNING))
    report(progress, jnp.asarray(0), F0, gn0)

    def xtol_hit(h, xc):
        return all_finite(h) & (jnp.linalg.norm(h) <= xtol * (xtol + jnp.linalg.norm(xc)))

    def keep_or(new_ok, x_new, x_old):
        return jnp.where(new_ok, x_new, x_old)

    def lm_body(c):
        x, r, J, F, g, mu, nu = (c[k] for k in ("x", "r", "J", "F", "g", "mu", "nu"))
        A = J.T @ J
        dA = jnp.diagonal(A)
        D = jnp.maximum(dA, 1e-12 * jnp.max(dA))
        D = jnp.where(D > 0.0, D, 1.0)
        h = jsl.cho_solve(jsl.cho_factor(A + mu * jnp.diag(D)), -g)
        xstop = xtol_hit(h, x)
        x_new = x + h
        r_new = res(x_new)
        F_new = 0.5 * (r_new @ r_new)
        pred = 0.5 * (h @ (mu * D * h - g))
        gain = (F - F_new) / pred
        cand = ~xstop & all_finite(h, r_new) & (pred > 0.0) & (F_new < F)
        J_new = lax.cond(cand, jac, lambda _: J, x_new)
        acc = cand & all_finite(J_new)
        mu_acc = mu * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
        mu_new = jnp.where(acc, mu_acc, mu * nu)
        nu_new = jnp.where(acc, 2.0, 2.0 * nu)
        x_k = keep_or(acc, x_new, x)
        r_k = keep_or(acc, r_new, r)
        J_k = keep_or(acc, J_new, J)
        F_k = jnp.where(acc, F_new, F)
        g_k = J_k.T @ r_k
        gn_k = jnp.linalg.norm(g_k)
        it = c["it"] + (~xstop).astype(c["it"].dtype)
        stalled = ~acc & ~xstop & ~(mu_new <= _MU_MAX)
        reason = jnp.where(
            xstop, XTOL,
            jnp.where(acc & (gn_k <= gtol), GTOL,
                      jnp.where(acc & (F - F_new <= ftol * F), FTOL,
                                jnp.where(stalled, STALLED, RUNNING))))
        hist = record(c["hist"], it, ~xstop, F_k, gn_k, x_k)
        report(progress, it, F_k, gn_k)
        return dict(x=x_k, r=r_k, J=J_k, F=F_k, g=g_k, gn=gn_k, mu=mu_new, nu=nu_new, it=it,
                    reason=reason, hist=hist, n_values=c["n_values"] + 1,
                    n_gradients=c["n_gradients"] + cand.astype(jnp.int32))

    def gn_body(c):
        x, r, J, F, g = (c[k] for k in ("x", "r", "J", "F", "g"))
        h = jnp.linalg.lstsq(J, -r)[0]
        xstop = xtol_hit(h, x)
        slope = g @ h

        def ls_cond(s):
            return ~s["ok"] & (s["i"] < max_backtrack)

        def ls_body(s):
            r_a = res(x + s["a"] * h)
            F_a = 0.5 * (r_a @ r_a)
            fin = all_finite(r_a)
            ok = fin & (F_a <= F + _C1 * s["a"] * slope)
            return dict(i=s["i"] + 1, ok=ok, a=jnp.where(ok, s["a"], 0.5 * s["a"]),
                        r=jnp.where(ok, r_a, s["r"]), F=jnp.where(ok, F_a, s["F"]),
                        any_finite=s["any_finite"] | fin)

        ls0 = dict(i=jnp.zeros((), jnp.int32), ok=xstop, a=jnp.ones((), x.dtype), r=r, F=F,
                   any_finite=jnp.asarray(False))
        ls = lax.while_loop(ls_cond, ls_body, ls0)
        cand = ~xstop & ls["ok"]
        x_new = x + ls["a"] * h
        J_new = lax.cond(cand, jac, lambda _: J, x_new)
        acc = cand & all_finite(J_new)
        x_k = keep_or(acc, x_new, x)
        r_k = keep_or(acc, ls["r"], r)
        J_k = keep_or(acc, J_new, J)
        F_k = jnp.where(acc, ls["F"], F)
        g_k = J_k.T @ r_k
        gn_k = jnp.linalg.norm(g_k)
        it = c["it"] + acc.astype(c["it"].dtype)
        failed = ~xstop & ~acc
        # no decrease found (NaN everywhere: non-finite), or a non-finite Jacobian
        fail_reason = jnp.where(~cand & ls["any_finite"], LINESEARCH, NONFINITE)
        reason = jnp.where(
            xstop, XTOL,
            jnp.where(failed, fail_reason,
                      jnp.where(gn_k <= gtol, GTOL,
                                jnp.where(F - F_k <= ftol * F, FTOL, RUNNING))))
        hist = record(c["hist"], it, acc, F_k, gn_k, x_k)
        report(progress, it, F_k, gn_k)
        return dict(x=x_k, r=r_k, J=J_k, F=F_k, g=g_k, gn=gn_k, mu=c["mu"], nu=c["nu"], it=it,
                    reason=reason, hist=hist, n_values=c["n_values"] + ls["i"],
                    n_gradients=c["n_gradients"] + cand.astype(jnp.int32))

    def cond(c):
        return (c["reason"] == RUNNING) & (c["it"] < maxiter)

    carry = dict(x=x, r=r0, J=J0, F=F0, g=g0, gn=gn0, mu=jnp.asarray(damping0, x.dtype),
                 nu=jnp.asarray(2.0, x.dtype), it=jnp.zeros((), jnp.int32), reason=reason0,
                 hist=init_history(maxiter, x, F0, gn0),
                 n_values=jnp.ones((), jnp.int32), n_gradients=jnp.ones((), jnp.int32))
    c = lax.while_loop(cond, lm_body if method == "lm" else gn_body, carry)
    report_final(progress, c["it"], c["F"], c["gn"])
    history: History = make_history(c["hist"], unravel, c["it"], c["reason"], c["n_values"],
                                    c["n_gradients"])

    r, J = c["r"], c["J"]
    m, n = J.shape
    sigma2 = (r @ r) / (m - n) if m > n else jnp.asarray(jnp.nan, r.dtype)
    _, s, vt = jnp.linalg.svd(J, full_matrices=False)
    full_rank = (s.size == n) & (jnp.min(s) > jnp.max(s) * max(m, n) * jnp.finfo(s.dtype).eps)
    cov = sigma2 * ((vt.T / (s * s)) @ vt)
    cov = jnp.where(full_rank, cov, jnp.nan)
    return LeastSquaresResult(params=unravel(c["x"]), loss=c["F"], grad_norm=c["gn"],
                              history=history, residual=r, jacobian=J, sigma2=sigma2,
                              covariance=cov, stderr=unravel(jnp.sqrt(jnp.diagonal(cov))))


_gn_jit = jax.jit(_gn_impl, static_argnums=(0, 1),
                  static_argnames=("maxiter", "method", "jacobian", "max_backtrack"))
