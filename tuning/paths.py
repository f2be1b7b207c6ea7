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

Everything else in the PyTree stays a constant of the objective. These are
:mod:`towjax.paths` (the Monte Carlo runner names the parameters it draws with the
same paths and errors).
"""

from towjax.paths import assign, get, parse, select

__all__ = ["assign", "get", "parse", "select"]
