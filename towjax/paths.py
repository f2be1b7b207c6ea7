"""Leaves of PyTrees named by path: ``"terminal.fins[0].chord"``, ``"system.terminal.cg[0]"``.

A path is attribute (dataclass field) names joined by dots, tuple/list items and
entries of a 1-D array by ``[i]``, dict keys by ``["key"]``. The design studies
(:mod:`tuning`) name the numbers they tune this way and the Monte Carlo runner
(:mod:`towjax.montecarlo`) the numbers it draws; both read and write them here, with
the same syntax and the same errors (:class:`~towjax.errors.ConfigError`, a
ValueError, with the field ``parameter path``)::

    x0 = select(system, ["terminal.fins[0].chord", "cable.Cdn"])   # {path: value}
    new = assign(system, {"terminal.fins[0].chord": 0.5})            # traceable

Writing uses ``dataclasses.replace``: the tree is never modified, and a leaf can be
a JAX tracer (an optimiser's parameter, a drawn sample). Static fields (sizes,
names, modes) cannot be written.
"""

import dataclasses
import re
from collections.abc import Iterable, Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np

from towjax.checks import must_trace
from towjax.errors import ConfigError

__all__ = ["assign", "get", "parse", "select"]

_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|\[\"([^\"]+)\"\]|\['([^']+)'\]")
_SYNTAX = 'names joined by dots, [i] and ["key"], e.g. "terminal.fins[0].chord"'


def _error(path: Any, message: str) -> ConfigError:
    return ConfigError("parameter path", path, message)


def parse(path: str) -> list[str | int]:
    """``"a.b[0].c"`` -> ``["a", "b", 0, "c"]``; a ConfigError for a malformed path."""
    if not isinstance(path, str) or not path:
        raise _error(path, "must be a non-empty string")
    out: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if m is None or m.end() == pos or (pos == 0 and path.startswith(".")):
            raise _error(path, f"malformed at position {pos} (use {_SYNTAX})")
        name, index, k1, k2 = m.groups()
        out.append(name if name is not None else int(index) if index is not None else k1 or k2)
        pos = m.end()
    return out


def _is_array(node: Any) -> bool:
    return hasattr(node, "shape") and hasattr(node, "dtype")


def _child(node: Any, key: str | int, path: str) -> Any:
    if isinstance(key, int):
        if isinstance(node, tuple | list):
            if not -len(node) <= key < len(node):
                raise _error(path, f"{type(node).__name__} of {len(node)} has no item {key}")
            return node[key]
        if _is_array(node) and jnp.ndim(node) == 1:
            if not -node.shape[0] <= key < node.shape[0]:
                raise _error(path, f"array of {node.shape[0]} has no item {key}")
            return node[key]
        raise _error(path, f"{type(node).__name__} of shape {jnp.shape(node)} has no item "
                     f"{key} ([i] indexes a tuple, a list or a 1-D array)")
    if isinstance(node, Mapping):
        if key not in node:
            raise _error(path, f"no entry {key!r}")
        return node[key]
    if not dataclasses.is_dataclass(node) or key not in {f.name for f in
                                                         dataclasses.fields(node)}:
        raise _error(path, f"{type(node).__name__} has no field {key!r}")
    return getattr(node, key)


def get(tree: Any, path: str) -> Any:
    """The value at ``path`` in ``tree``."""
    node = tree
    for key in parse(path):
        node = _child(node, key, path)
    if node is None:
        raise _error(path, "is None (not set: give it a value first)")
    if isinstance(node, str):
        raise _error(path, f"names the text {node!r}, not a number")
    return node


def _replace(node: Any, keys: list, value: Any, path: str) -> Any:
    if not keys:
        return value
    key, rest = keys[0], keys[1:]
    new_child = _replace(_child(node, key, path), rest, value, path)
    if isinstance(node, tuple | list):
        items = list(node)
        items[key] = new_child
        return type(node)(items)
    if isinstance(node, Mapping):
        return {**node, key: new_child}
    if isinstance(key, int):  # an entry of a 1-D array
        return jnp.asarray(node, dtype=float).at[key].set(new_child)
    field = next(f for f in dataclasses.fields(node) if f.name == key)
    if field.metadata.get("static", False):
        raise _error(path, f"{key!r} is not a differentiable field of {type(node).__name__} "
                     "(a static size or choice)")
    return dataclasses.replace(node, **{key: new_child})


def _broadcasts(shape: tuple, to: tuple) -> bool:
    try:
        return np.broadcast_shapes(shape, to) == tuple(to)
    except ValueError:
        return False


def select(tree: Any, paths: Iterable[str]) -> dict[str, Any]:
    """``{path: value}`` for the given paths (values as float arrays)."""
    return {p: jnp.asarray(get(tree, p), dtype=float) for p in paths}


def assign(tree: Any, values: Mapping[str, Any], *, broadcast: bool = False) -> Any:
    """A copy of ``tree`` with each ``values[path]`` written at its path (traceable).

    A value must have the shape of the leaf it replaces, or, with ``broadcast``,
    broadcast to it (a scalar drawn for every entry of an array leaf). Values are
    written as float arrays, except that a concrete value for a leaf that is a Python
    float stays a Python float (so the new tree has the old one's argument signature
    and reuses its compiled programs: a trim of a resized wing, say)."""
    for p, v in values.items():
        old = get(tree, p)
        v = jnp.asarray(v, dtype=float)
        if broadcast and _broadcasts(jnp.shape(v), jnp.shape(old)):
            v = jnp.broadcast_to(v, jnp.shape(old))
        if jnp.shape(v) != jnp.shape(old):
            raise _error(p, f"a value of shape {jnp.shape(v)} for a leaf of shape "
                         f"{jnp.shape(old)}")
        if isinstance(old, float) and not must_trace(v):
            # a Python float stays one: a strong array where the tree had a (weakly
            # typed) float is another argument signature, and every compiled program
            # taking the tree (a trim's, a steady state's) would compile again
            v = float(v)
        tree = _replace(tree, parse(p), v, p)
    return tree
