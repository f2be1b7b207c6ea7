"""tuning: pure-JAX optimisers and bounds for tuning towjax models (no optimiser library).

* :func:`adam` (plus the pure :func:`adam_init` / :func:`adam_update` for Python-driven,
  stochastic loops) and :func:`lbfgs` minimise a scalar loss over any PyTree;
* :func:`gauss_newton` (Levenberg-Marquardt or Gauss-Newton) solves nonlinear least
  squares and returns the Jacobian and a parameter covariance at the solution;
* :class:`Bounded` with :class:`Positive`, :class:`Interval`, :class:`Identity` maps
  bounded parameters to unconstrained ones; :func:`quadratic_penalty` gives soft bounds.

Design studies on the simulator: :mod:`tuning.paths` (mark trainable leaves by path),
:class:`Scenario`, :mod:`tuning.controller_tuning`, :mod:`tuning.codesign`,
:mod:`tuning.system_id`, :mod:`tuning.robust` (``docs/design-studies.md``).

See ``docs/tuning-optimizers.md``. Importing ``tuning`` imports ``towjax``, which enables
float64 in JAX.
"""

import towjax  # noqa: F401  (float64 and the XLA CPU options, before any JAX work)
from tuning import paths  # noqa: E402  (select / assign trainable leaves by path)
from tuning.bounds import Bounded, Identity, Interval, Positive, Transform, quadratic_penalty
from tuning.least_squares import LeastSquaresResult, gauss_newton
from tuning.optimizers import (
    REASONS,
    AdamState,
    History,
    OptimizeResult,
    ProgressPrinter,
    adam,
    adam_init,
    adam_update,
    lbfgs,
    print_progress,
)
from tuning.scenario import Scenario

__all__ = [
    "REASONS",
    "Scenario",
    "paths",
    "AdamState",
    "Bounded",
    "History",
    "Identity",
    "Interval",
    "LeastSquaresResult",
    "OptimizeResult",
    "Positive",
    "ProgressPrinter",
    "Transform",
    "adam",
    "adam_init",
    "adam_update",
    "gauss_newton",
    "lbfgs",
    "print_progress",
    "quadratic_penalty",
]
