"""Bounds on PyTree parameters: smooth reparametrisations and a quadratic penalty.

The optimisers of :mod:`tuning` are unconstrained. A bound is imposed either

* exactly, by optimising an unconstrained variable ``u`` and mapping it to the
  parameter with a smooth bijection (:class:`Positive`, :class:`Interval`,
  :class:`Identity`), arranged over a PyTree by :class:`Bounded`::

      bounded = Bounded({"k": Positive(), "zeta": Interval(0.0, 1.0), "c": Identity()})
      objective_u = lambda u: objective(bounded.to_constrained(u))
      result = lbfgs(objective_u, bounded.to_unconstrained(params0))
      params = bounded.to_constrained(result.params)

  An active bound is then approached asymptotically (``u -> +-inf``) and never reached;
* or softly, by adding :func:`quadratic_penalty` to the objective (zero inside the box,
  so the solution may violate a bound slightly, by about ``|grad| / (2 weight)``).

No barrier functions are used: every map and penalty is finite and smooth everywhere.
Invalid bounds or starting values raise ``ValueError`` when the objects are built or
:meth:`Bounded.to_unconstrained` is called with concrete values, before any tracing.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
PyTree = Any


def _concrete(value: Any) -> np.ndarray | None:
    """``value`` as a float64 NumPy array, or None for a traced (abstract) value."""
    if isinstance(value, jax.core.Tracer):
        return None
    return np.asarray(value, dtype=np.float64)


class Transform:
    """Base class: a smooth bijection from R (unconstrained ``u``) onto a domain (``x``)."""

    def forward(self, u: Array) -> Array:
        """Unconstrained ``u`` -> constrained ``x`` (elementwise, same shape)."""
        raise NotImplementedError

    def inverse(self, x: Array) -> Array:
        """Constrained ``x`` -> unconstrained ``u``, the exact inverse of :meth:`forward`."""
        raise NotImplementedError

    def check(self, x: np.ndarray, where: str) -> None:
        """Raise ``ValueError`` unless every entry of concrete ``x`` lies in the domain."""
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{where}: non-finite initial value {x}")


@dataclasses.dataclass(frozen=True, eq=False)
class Identity(Transform):
    """No bound: ``x = u``."""

    def forward(self, u: Array) -> Array:
        return jnp.asarray(u)

    def inverse(self, x: Array) -> Array:
        return jnp.asarray(x)


@dataclasses.dataclass(frozen=True, eq=False)
class Positive(Transform):
    """``x > 0`` through softplus: ``x = log(1 + exp(u))``, ``u = x + log(-expm1(-x))``.

    Both directions are evaluated in overflow- and cancellation-free forms, so the
    round trip is exact to rounding for any ``x`` in (1e-300, 1e300). For large ``x``,
    ``x ~ u``, so the parameter keeps its scale.
    """

    def forward(self, u: Array) -> Array:
        return jax.nn.softplus(jnp.asarray(u))

    def inverse(self, x: Array) -> Array:
        x = jnp.asarray(x)
        return x + jnp.log(-jnp.expm1(-x))

    def check(self, x: np.ndarray, where: str) -> None:
        super().check(x, where)
        if np.any(x <= 0.0):
            raise ValueError(f"{where}: initial value {x} is not > 0 (bound Positive())")


@dataclasses.dataclass(frozen=True, eq=False)
class Interval(Transform):
    """``lo < x < hi`` through a scaled logistic sigmoid, inverse by the logit.

    ``x = lo + (hi - lo) sigmoid(u)``, evaluated as ``hi - (hi - lo) sigmoid(-u)`` for
    ``u > 0`` so that both ends are resolved to full relative precision;
    ``u = log((x - lo) / (hi - x))``.

    Attributes:
        lo, hi: finite bounds, scalars or arrays broadcastable to the parameter leaf,
            ``lo < hi`` elementwise, in the parameter's units.
    """

    lo: Any
    hi: Any

    def __post_init__(self) -> None:
        lo, hi = _concrete(self.lo), _concrete(self.hi)
        if lo is None or hi is None:
            return  # traced bounds (built inside jit): cannot be checked
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"Interval bounds must be finite, got lo={lo}, hi={hi} "
                             "(use Positive() or quadratic_penalty for a one-sided bound)")
        try:
            ordered = np.all(lo < hi)
        except ValueError as err:  # shapes that do not broadcast
            raise ValueError(f"Interval bounds lo={lo} and hi={hi} do not broadcast") from err
        if not ordered:
            raise ValueError(f"Interval needs lo < hi, got lo={lo}, hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def forward(self, u: Array) -> Array:
        u = jnp.asarray(u)
        lo = jnp.asarray(self.lo, u.dtype)
        hi = jnp.asarray(self.hi, u.dtype)
        width = hi - lo
        return jnp.where(u > 0.0, hi - width * jax.nn.sigmoid(-u),
                         lo + width * jax.nn.sigmoid(u))

    def inverse(self, x: Array) -> Array:
        x = jnp.asarray(x)
        lo = jnp.asarray(self.lo, x.dtype)
        hi = jnp.asarray(self.hi, x.dtype)
        return jnp.log(x - lo) - jnp.log(hi - x)

    def check(self, x: np.ndarray, where: str) -> None:
        super().check(x, where)
        lo, hi = _concrete(self.lo), _concrete(self.hi)
        if lo is not None and hi is not None and not np.all((x > lo) & (x < hi)):
            raise ValueError(f"{where}: initial value {x} is not inside the open interval "
                             f"({lo}, {hi}); start strictly inside the bounds")


def _is_spec_leaf(v: Any) -> bool:
    return v is None or isinstance(v, Transform)


def _expand(prefix: PyTree, tree: PyTree, what: str) -> list:
    """The leaf of ``prefix`` that governs each leaf of ``tree``, in ``tree_leaves`` order.

    ``prefix`` is a PyTree whose leaves are None or :class:`Transform` or bound values
    (scalars/arrays); it must have ``tree``'s structure or be a prefix of it.
    """
    out: list = []

    def visit(p, sub):
        out.extend([p] * len(jax.tree_util.tree_leaves(sub)))

    try:
        jax.tree_util.tree_map(visit, prefix, tree, is_leaf=_is_spec_leaf)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{what} must have the structure of the parameters or be a prefix "
                         f"of it: {err}") from err
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Bounded:
    """Per-leaf reparametrisation of a PyTree of parameters.

    Attributes:
        spec: a PyTree of :class:`Transform` (or None, meaning :class:`Identity`) with the
            structure of the parameters, or a prefix of it: a single transform applies to
            every leaf, ``{"gains": Positive(), "offset": None}`` to every leaf under
            each key. For a registered dataclass, build the spec with
            ``dataclasses.replace(params, field=Positive(), ...)`` (every data field set).
    """

    spec: PyTree

    def __post_init__(self) -> None:
        leaves, _ = jax.tree_util.tree_flatten(self.spec, is_leaf=_is_spec_leaf)
        for leaf in leaves:
            if not _is_spec_leaf(leaf):
                raise ValueError(f"Bounded spec leaves must be Identity(), Positive(), "
                                 f"Interval(lo, hi) or None, got {leaf!r}")

    def _transforms(self, tree: PyTree) -> list[Transform]:
        return [Identity() if t is None else t for t in _expand(self.spec, tree, "spec")]

    def to_constrained(self, u: PyTree) -> PyTree:
        """Unconstrained PyTree ``u`` -> parameters (same structure); differentiable."""
        leaves, treedef = jax.tree_util.tree_flatten(u)
        transforms = self._transforms(u)
        return treedef.unflatten([t.forward(v) for t, v in zip(transforms, leaves, strict=True)])

    def to_unconstrained(self, params: PyTree) -> PyTree:
        """Parameters -> unconstrained PyTree, exact inverse of :meth:`to_constrained`.

        Raises:
            ValueError: a concrete parameter is non-finite or not strictly inside its
                bounds (the message names the leaf).
        """
        path_leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
        transforms = self._transforms(params)
        out = []
        for t, (path, v) in zip(transforms, path_leaves, strict=True):
            x = _concrete(v)
            if x is not None:
                t.check(x, f"params{jax.tree_util.keystr(path)}")
            out.append(t.inverse(v))
        return treedef.unflatten(out)


def quadratic_penalty(x: PyTree, lo: PyTree = None, hi: PyTree = None,
                      weight: float = 1.0) -> Array:
    """Quadratic exterior penalty ``weight * sum(max(lo - x, 0)^2 + max(x - hi, 0)^2)``.

    Zero (with zero gradient) inside the box, smooth (C^1) everywhere; add it to an
    objective for soft bounds. With the penalty alone acting against a loss gradient
    ``G`` at a bound, the solution overshoots the bound by ``|G| / (2 weight)``.

    Args:
        x: parameters, any PyTree of float arrays.
        lo, hi: bounds, each None (no bound), a scalar/array broadcastable to every leaf,
            or a PyTree with the structure of ``x`` (or a prefix of it) whose leaves are
            such values or None; finite, ``lo <= hi`` where both are given.
        weight: penalty weight, >= 0, in loss units per squared parameter unit.

    Returns:
        () the penalty, summed over all leaves and entries.

    Raises:
        ValueError: for non-finite bounds, ``lo > hi`` or a negative weight (checked
            when the values are concrete).
    """
    w = _concrete(weight)
    if w is not None and not (w.shape == () and np.isfinite(w) and w >= 0.0):
        raise ValueError(f"weight must be a finite scalar >= 0, got {weight!r}")
    leaves, _ = jax.tree_util.tree_flatten_with_path(x)
    los = _expand(lo, x, "lo")
    his = _expand(hi, x, "hi")
    total = jnp.zeros((), jnp.result_type(float))
    for (path, v), a, b in zip(leaves, los, his, strict=True):
        ca = None if a is None else _concrete(a)
        cb = None if b is None else _concrete(b)
        where = f"x{jax.tree_util.keystr(path)}"
        for name, c in (("lo", ca), ("hi", cb)):
            if c is not None and not np.all(np.isfinite(c)):
                raise ValueError(f"{where}: bound {name}={c} is not finite (use None for "
                                 "no bound)")
        if ca is not None and cb is not None and not np.all(ca <= cb):
            raise ValueError(f"{where}: quadratic_penalty needs lo <= hi, got lo={ca}, "
                             f"hi={cb}")
        v = jnp.asarray(v)
        if a is not None:
            total = total + jnp.sum(jnp.maximum(jnp.asarray(a, v.dtype) - v, 0.0) ** 2)
        if b is not None:
            total = total + jnp.sum(jnp.maximum(v - jnp.asarray(b, v.dtype), 0.0) ** 2)
    return weight * total
