"""Marking trainable leaves by path: ``"terminal.fins[0].chord"``, ``"depth.K_E"``.

A design study tunes a few numbers inside large frozen PyTrees (a
:class:`~towjax.system.TowSystem`, a controller's parameters). Name them by path
(attribute names joined by dots, tuple/list items by ``[i]``, dict keys by
``["key"]``); :func:`select` reads them into a flat ``{path: value}`` dict -- the
parameters the optimiser sees -- and :func:`assign` writes values back with
``dataclasses.replace``, so the objective is a plain function of that dict::

    paths = ["terminal.fins[0].chord", "terminal.fins[0].span", "cable.Cdn"]
    x0 = select(system, paths)                 # {"terminal.fins[0].chord": 0.7, ...}
    def loss(x):
        sys_x = assign(system, x)                 # a new TowSystem, x's leaves inside
        return objective(run(sys_x))

Everything else in the PyTree stays a constant of the objective.
"""

import dataclasses
import re
from collections.abc import Iterable, Mapping

import jax.numpy as jnp

_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|\[\"([^\"]+)\"\]|\['([^']+)'\]")


def parse(path: str) -> list:
    """``"a.b[0].c"`` -> ["a", "b", 0, "c"]; raises ValueError on a malformed path."""
    if not isinstance(path, str) or not path:
        raise ValueError(f"parameter path {path!r} must be a non-empty string")
    out, pos = [], 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if m is None or m.end() == pos:
            raise ValueError(f"malformed parameter path {path!r} at position {pos}")
        name, index, k1, k2 = m.groups()
        out.append(name if name is not None else int(index) if index is not None else k1 or k2)
        pos = m.end()
    return out


def _child(node, key, path):
    try:
        if isinstance(key, int) or isinstance(node, Mapping):
            return node[key]
        return getattr(node, key)
    except (AttributeError, IndexError, KeyError, TypeError):
        raise ValueError(f"parameter path {path!r}: {type(node).__name__} has no "
                         f"{'item' if isinstance(key, int) else 'field'} {key!r}") from None


def get_one(tree, path: str):
    """The value at ``path``."""
    node = tree
    for key in parse(path):
        node = _child(node, key, path)
    if node is None:
        raise ValueError(f"parameter path {path!r} is None (not set: give it a value first)")
    return node


def _replace(node, keys, value, path):
    if not keys:
        return jnp.asarray(value, dtype=float)
    key, rest = keys[0], keys[1:]
    new_child = _replace(_child(node, key, path), rest, value, path)
    if isinstance(node, tuple | list):
        items = list(node)
        items[key] = new_child
        return type(node)(items)
    if isinstance(node, Mapping):
        return {**node, key: new_child}
    if not dataclasses.is_dataclass(node):
        raise ValueError(f"parameter path {path!r}: cannot set a field of {type(node).__name__}")
    field = next((f for f in dataclasses.fields(node) if f.name == key), None)
    if field is None or field.metadata.get("static", False):
        raise ValueError(f"parameter path {path!r}: {key!r} is not a differentiable field of "
                         f"{type(node).__name__}")
    return dataclasses.replace(node, **{key: new_child})


def select(tree, paths: Iterable[str]) -> dict:
    """``{path: value}`` for the given paths (values as float arrays)."""
    return {p: jnp.asarray(get_one(tree, p), dtype=float) for p in paths}


def assign(tree, values: Mapping):
    """A copy of ``tree`` with each ``values[path]`` written at its path (traceable)."""
    for p, v in values.items():
        old = get_one(tree, p)
        if jnp.shape(v) != jnp.shape(old):
            raise ValueError(f"parameter path {p!r}: value of shape {jnp.shape(v)} for a "
                             f"leaf of shape {jnp.shape(old)}")
        tree = _replace(tree, parse(p), v, p)
    return tree
