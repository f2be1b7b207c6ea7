"""What the optimisers of :mod:`tuning` share: stop-reason codes, the recorded
:class:`History` and :class:`OptimizeResult`, progress reports from inside a
compiled loop, and the flattening and argument checks of every optimiser
(:mod:`tuning.optimizers`, :mod:`tuning.least_squares`)."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from typing import Any, TextIO

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from towjax.status import (
    CONVERGED_CODES,
    FTOL,
    GTOL,
    LINESEARCH,
    MAXITER,
    NON_FINITE,
    RUNNING,
    STALLED,
    XTOL,
)

Array = jax.Array
PyTree = Any
Schedule = Callable[[Array], Array]
Progress = Callable[[int, float, float], None]

# ----------------------------------------------------------------------------- reasons

# The codes are towjax's one status enumeration (towjax.status): unique across runs
# and optimisers, 0 never a stop reason.
NONFINITE = NON_FINITE

REASONS: dict[int, str] = {
    MAXITER: "maxiter",
    GTOL: "gtol",
    FTOL: "ftol",
    XTOL: "xtol",
    NONFINITE: "non-finite",
    LINESEARCH: "line search failed",
    STALLED: "stalled",
}
"""Stop-reason code (``History.reason``) -> text.

* ``maxiter``: the iteration budget (``maxiter`` or ``steps``) was used up.
* ``gtol``: gradient norm ``<= gtol``.
* ``ftol``: relative decrease of the loss in one iteration ``<= ftol``.
* ``xtol``: step length ``<= xtol`` relative to the iterate.
* ``non-finite``: the loss or gradient was NaN/inf at the start, after an Adam step or at
  every trial point of a line search; the last finite iterate is returned.
* ``line search failed``: no trial point gave a sufficient decrease.
* ``stalled``: Levenberg-Marquardt rejected steps until the damping overflowed.
"""


# ----------------------------------------------------------------------------- results


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class History:
    """Per-iteration record of an optimisation; row 0 is the starting point.

    Attributes:
        loss: (maxiter+1,) loss after each iteration (row 0: at ``x0``); NaN after
            row ``n_iterations``.
        grad_norm: (maxiter+1,) Euclidean norm of the gradient of the flattened
            parameters, same layout as ``loss``.
        params: the iterates, a PyTree like ``x0`` whose leaves have a leading axis of
            length maxiter+1; entries after row ``n_iterations`` are NaN.
        n_iterations: () int, number of completed iterations (accepted steps for Adam,
            L-BFGS and Gauss-Newton; trial steps, accepted or rejected, for
            Levenberg-Marquardt).
        converged: () bool, True when a tolerance (gtol, ftol or xtol) stopped the run.
        reason: () int, stop-reason code, see :data:`REASONS`.
        n_values: () int, evaluations of the objective in all (the start and every
            trial point; for least squares, of the residuals).
        n_gradients: () int, of those, the ones whose gradient (Jacobian) was computed
            too. With whole-run objectives a gradient costs several forward runs: the
            cost of a run is about ``n_values`` forward runs plus ``n_gradients``
            reverse passes.
    """

    loss: Array
    grad_norm: Array
    params: PyTree
    n_iterations: Array
    converged: Array
    reason: Array
    n_values: Array
    n_gradients: Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """Outcome of an optimisation.

    Attributes:
        params: the final iterate, a PyTree like ``x0`` (always finite if ``x0`` was).
        loss: () loss at ``params``.
        grad_norm: () Euclidean norm of the gradient at ``params``.
        history: :class:`History` of the run.
        aux: auxiliary output of ``fun`` at ``params`` (``adam(..., has_aux=True)``),
            else None.
    """

    params: PyTree
    loss: Array
    grad_norm: Array
    history: History
    aux: Any = None

    @property
    def success(self) -> bool:
        """True when a tolerance criterion stopped the run (concrete results only)."""
        return bool(self.history.converged)

    @property
    def message(self) -> str:
        """Stop reason as text, ``REASONS[history.reason]`` (concrete results only)."""
        return REASONS[int(self.history.reason)]


# ----------------------------------------------------------------------------- progress


class ProgressPrinter:
    """Progress callback that keeps one live status line on a text stream.

    On a terminal each call rewrites the line (carriage return, no newline), e.g.
    ``iter   12  loss 1.234e-02  |g| 3.4e-05``; on anything else (a log file, a pipe, a
    notebook's captured stream) each call writes its own line. :meth:`finish`, which
    the optimisers call once after their loop, writes the final state unless it is
    already the last line, and ends the live line with a newline.

    Args:
        stream: text stream; None means ``sys.stderr`` (looked up at each call).
        every: write only every ``every``-th iteration (the final line always).
    """

    def __init__(self, stream: TextIO | None = None, every: int = 1) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.stream = stream
        self.every = int(every)
        self._width = 0
        self._last: tuple | None = None  # what the last write showed

    def _stream(self) -> TextIO:
        return sys.stderr if self.stream is None else self.stream

    def _write(self, iteration: int, loss: float, grad_norm: float, final: bool) -> None:
        stream = self._stream()
        live = bool(getattr(stream, "isatty", lambda: False)())
        line = f"iter {iteration:4d}  loss {loss:.3e}  |g| {grad_norm:.1e}"
        if live:
            pad = " " * max(0, self._width - len(line))
            self._width = 0 if final else len(line)
            stream.write("\r" + line + pad + ("\n" if final else ""))
        else:
            stream.write(line + "\n")
        self._last = (iteration, loss, grad_norm)
        stream.flush()

    def __call__(self, iteration: int, loss: float, grad_norm: float) -> None:
        if iteration % self.every == 0:
            self._write(iteration, loss, grad_norm, False)

    def finish(self, iteration: int, loss: float, grad_norm: float) -> None:
        """Write the final line (once) and end the live line."""
        if self._last == (iteration, loss, grad_norm):
            stream = self._stream()
            if self._width:  # a live line is open: close it
                stream.write("\n")
                stream.flush()
            self._width = 0
            return
        self._write(iteration, loss, grad_norm, True)


print_progress = ProgressPrinter()
"""Ready-made :class:`ProgressPrinter` on stderr: pass ``progress=print_progress``."""


def report(progress: Progress | None, iteration: Array, loss: Array, gnorm: Array) -> None:
    """Call ``progress(int, float, float)`` from inside traced code (no-op for None)."""
    if progress is None:
        return

    def host(i, f, g):
        progress(int(i), float(f), float(g))

    jax.debug.callback(host, iteration, loss, gnorm)


def report_final(progress: Progress | None, iteration: Array, loss: Array,
                  gnorm: Array) -> None:
    """Call ``progress.finish(...)`` after the loop when the callback defines it."""
    finish = getattr(progress, "finish", None)
    if finish is None:
        return

    def host(i, f, g):
        finish(int(i), float(f), float(g))

    jax.debug.callback(host, iteration, loss, gnorm)


# ----------------------------------------------------------------------------- helpers


class Static:
    """Hashable-by-identity wrapper, so any callable can be a static ``jax.jit`` argument.

    The jit cache holds the wrapper, hence the callable, so its ``id`` cannot be reused
    by another object while the cache entry lives.
    """

    __slots__ = ("value",)

    def __init__(self, value: Any) -> None:
        self.value = value

    def __hash__(self) -> int:
        return id(self.value)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Static) and other.value is self.value


def as_float_tree(tree: PyTree) -> PyTree:
    """Leaves as JAX arrays; integer/bool leaves become the default float dtype."""

    def leaf(a):
        a = jnp.asarray(a)
        if not jnp.issubdtype(a.dtype, jnp.inexact):
            a = a.astype(jnp.result_type(float))
        if jnp.issubdtype(a.dtype, jnp.complexfloating):
            raise TypeError("complex parameters are not supported")
        return a

    return jax.tree_util.tree_map(leaf, tree)


def flatten(x0: PyTree) -> tuple[Array, Callable[[Array], PyTree]]:
    """Flatten ``x0`` to a float vector (n,) and return it with its inverse."""
    flat, unravel = ravel_pytree(as_float_tree(x0))
    return flat, unravel


def scalar_loss(value: Any) -> Array:
    loss = jnp.asarray(value)
    if loss.shape != ():
        raise ValueError(f"the objective must return a scalar, got shape {loss.shape}")
    return loss


def all_finite(*arrays: Array) -> Array:
    """() bool, all entries of all arrays finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))


def init_history(maxiter: int, x0: Array, f0: Array, g0norm: Array):
    """NaN-filled history buffers with row 0 set: (loss, grad_norm, params) of shapes
    (maxiter+1,), (maxiter+1,), (maxiter+1, n)."""
    nan = jnp.nan
    loss_h = jnp.full((maxiter + 1,), nan, f0.dtype).at[0].set(f0)
    gn_h = jnp.full((maxiter + 1,), nan, f0.dtype).at[0].set(g0norm)
    x_h = jnp.full((maxiter + 1, x0.size), nan, x0.dtype).at[0].set(x0)
    return loss_h, gn_h, x_h


def record(hist, index: Array, ok: Array, f: Array, gnorm: Array, x: Array):
    """Write row ``index`` of the history buffers when ``ok`` (else leave them)."""
    loss_h, gn_h, x_h = hist
    idx = jnp.where(ok, index, loss_h.shape[0])  # out of bounds -> dropped
    return (loss_h.at[idx].set(f, mode="drop"), gn_h.at[idx].set(gnorm, mode="drop"),
            x_h.at[idx].set(x, mode="drop"))


def make_history(hist, unravel, n_iterations: Array, reason: Array, n_values: Array,
                 n_gradients: Array) -> History:
    loss_h, gn_h, x_h = hist
    reason = jnp.where(reason == RUNNING, MAXITER, reason).astype(jnp.int32)
    converged = jnp.isin(reason, jnp.asarray(CONVERGED_CODES))
    return History(loss=loss_h, grad_norm=gn_h, params=jax.vmap(unravel)(x_h),
                   n_iterations=n_iterations.astype(jnp.int32), converged=converged,
                   reason=reason, n_values=jnp.asarray(n_values, jnp.int32),
                   n_gradients=jnp.asarray(n_gradients, jnp.int32))


def check_int(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_tol(name: str, value: float) -> None:
    if isinstance(value, (int, float)) and not value >= 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
