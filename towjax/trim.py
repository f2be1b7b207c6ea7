"""Trim and calibration: steady-state targets solved for parameters (docs/model.md:
steady state).

:func:`solve_steady_targets` is the one solve for the inverse trim problem
(:func:`trim`: the main-wing and tail deflections that hold a depth and a pitch) and
for calibration of unknown vehicle quantities (:mod:`towjax.calibration`): Newton
(:func:`towjax.solver.dense_root`, the implicit-differentiation mechanism of the time
step) on the outputs of the polished discrete steady state
(:func:`towjax.steady_state`). The iteration's Jacobian comes from ``jax.jacfwd``
through the vehicle equilibrium and the RK4 shooting of the cable, which agree with
the discrete solution to O(ds^2) -- ample for Newton; the solution's derivatives with
respect to the system's parameters use the exact one (implicit function theorem).

One function for both uses, as :func:`towjax.steady_state`: on concrete values the
inputs are checked, the outputs are verified on the steady state of the Python edge
and a failure raises :class:`~towjax.errors.ConvergenceError`; inside ``jit``,
``grad`` or ``vmap`` nothing is checked or raised (compare the returned outputs with
the targets).
"""

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from towjax import _executables
from towjax._xla import ONCE_COMPILE_OPTIONS
from towjax.checks import is_traced, must_trace
from towjax.errors import ConfigError, ConvergenceError
from towjax.solver import dense_root
from towjax.steady import shoot, steady_state
from towjax.system import TowSystem


def shooting_outputs(system: TowSystem, inputs: Array) -> Array:
    """(depth m, pitch rad, roll rad) of steady towing by shooting (differentiable)."""
    t0 = jnp.zeros(())
    S = system.ship.velocity(t0)
    ship_pos = jnp.asarray(system.ship.start_position, dtype=float)
    current = system.current.velocity(ship_pos, t0)
    T0, vt0, vp0, z = system.terminal.steady_end(S, current, inputs, system.water)
    rel = shoot(system, jnp.stack([T0, vt0, vp0]), jnp.zeros(3), S)
    r0 = ship_pos - rel[-1, 3:6]
    body = system.terminal.body_position(z, r0)
    return jnp.stack([body[2], z[7], z[6]])


def steady_outputs(system: TowSystem, inputs: Array, passes: int | None = None) -> Array:
    """(depth m, pitch rad, roll rad) of the polished discrete steady state (``passes``:
    as for :func:`towjax.steady_state`; concrete calls raise its errors)."""
    st = steady_state(system, inputs=inputs, passes=passes).state
    body = system.terminal.body_position(st.z, st.positions[0])
    return jnp.stack([body[2], st.z[7], st.z[6]])


#: Inside a trace the solve iterates to this fraction of the tolerances, so that the
#: solution is a smooth function of the parameters (finite differences and line searches
#: see no jumps from the iteration count); the polish's round-off is ~1e-9 m, 1e-11 rad.
TRACED_TOL_FRACTION = 1e-3


def _root(make: Callable, select: tuple[int, ...], passes: int, max_iterations: int,
          p0: Array, params: Any, targets: Array, tol: Array, stop: float = 1.0):
    """The Newton solve of :func:`solve_steady_targets` (traceable): (root, outputs);
    it stops at max |outputs - targets| / tol <= ``stop``."""
    sel = jnp.asarray(select)

    def residual(p, prm):  # scaled by the tolerances: converged at max |F| <= 1
        q, tg = prm
        return (steady_outputs(*make(p, q), passes)[sel] - tg) / tol

    def jacobian(p, prm):
        q, _ = prm
        return jax.jacfwd(lambda x: shooting_outputs(*make(x, q))[sel])(p) / tol[:, None]

    root = dense_root(residual, p0, (params, targets), tol=stop,
                      max_iterations=max_iterations, jacobian=jacobian)
    return root, steady_outputs(*make(root.x, params), passes)


#: Compiled iteration Jacobians of concrete solves, by their Python settings.
_JACOBIANS: dict = {}


def solve_steady_targets(make: Callable[[Array, Any], tuple[TowSystem, Array]], p0: Array,
                         targets: Array, select: tuple[int, ...] = (0, 1), params: Any = None,
                         tol: Array | None = None, max_iterations: int = 20,
                         passes: int | None = None, what: str = "trim") -> tuple[Array, Array]:
    """Newton for parameters p with ``steady_outputs(*make(p, params))[select] = targets``.

    Args:
        make: (p, params) -> (system, inputs); traceable. ``params`` carries what the
            solution is differentiated with respect to (e.g. the system).
        p0: initial parameters (as many as targets).
        targets: desired values of the selected outputs (depth m, pitch rad, roll rad).
        select: which outputs (0 depth, 1 pitch, 2 roll).
        params: a PyTree handed to ``make``.
        tol: per-target tolerance (default 1e-5 m for depth, 1e-8 rad for angles: far
            below what matters, above the polish's round-off).
        max_iterations: Newton updates at most (static).
        passes: the steady state's shooting/polish passes (as for
            :func:`towjax.steady_state`: None = until converged on concrete values, 1
            inside a trace).

    Returns (p, outputs at p). On concrete values the iteration runs from Python over
    the compiled steady state of the Python edge (:func:`towjax.solver.dense_root` with
    ``host=True``: nothing but the shooting Jacobian is compiled) and raises
    ConvergenceError if it does not converge; inside a trace it is one traceable solve
    that iterates to :data:`TRACED_TOL_FRACTION` of ``tol`` (a smooth function of the
    parameters) and raises nothing.
    """
    select = tuple(int(k) for k in select)
    targets = jnp.asarray(targets, dtype=float)
    tol = jnp.asarray([1e-5 if k == 0 else 1e-8 for k in select] if tol is None else tol,
                      dtype=float)
    p0 = jnp.asarray(p0, dtype=float)
    if must_trace((p0, params, targets, tol)):
        root, out = _root(make, select, 1 if passes is None else passes, max_iterations, p0,
                          params, targets, tol, TRACED_TOL_FRACTION)
        return root.x, out
    key = (make, select)
    if key not in _JACOBIANS:
        sel = jnp.asarray(select)
        _JACOBIANS[key] = jax.jit(lambda p, prm: jax.jacfwd(
            lambda x: shooting_outputs(*make(x, prm[0]))[sel])(p) / prm[2][:, None])

    def program(p, prm) -> tuple:
        # kept on disk when ``make`` is a towjax function (towjax._executables)
        return ("towjax.trim.shooting_jacobian", (p, prm), dict(make=make, select=select),
                lambda: (_JACOBIANS[key].lower(p, prm), None))

    def jacobian(p, prm):
        compiled, _, _ = _executables.compiled_call(*program(p, prm),
                                                    compiler_options=ONCE_COMPILE_OPTIONS)
        return compiled(p, prm)

    # The Jacobian's program compiles in the background while the first steady state
    # (the first residual) compiles and runs.
    _executables.prefetch(*program(p0, (params, targets, tol)),
                          compiler_options=ONCE_COMPILE_OPTIONS)

    last = {"evaluations": 0}  # the outputs of the latest evaluation: at the solution

    def residual(p, prm):
        q, tg, e = prm
        if not bool(jnp.all(jnp.isfinite(p))):
            # Newton ran off to infinity: the targets lie beyond what the parameters can
            # reach (a fin's lift saturates past its stall angle, docs/model.md)
            raise ConvergenceError(0.0, float("inf"), last["evaluations"], what=what, hint=(
                "the Newton step ran off to non-finite parameters: the targets are out of "
                "reach (for a trim: no deflection holds this depth and pitch -- a fin's "
                "lift saturates past its stall angle; a larger wing or a shallower depth)"))
        last["evaluations"] += 1
        last["outputs"] = steady_outputs(*make(p, q), passes)
        return (last["outputs"][jnp.asarray(select)] - tg) / e

    root = dense_root(residual, p0, (params, targets, tol), tol=1.0,
                      max_iterations=max_iterations, jacobian=jacobian, host=True)
    if not bool(root.converged):
        raise ConvergenceError(0.0, float(root.residual) * float(jnp.max(tol)),
                               int(root.iterations), what=what, hint=(
                                   "the targets may be out of the fins' reach: check the "
                                   "depth and pitch asked for, or start from another guess"))
    return root.x, last["outputs"]


def _with_deflections(deflections: Array, system: TowSystem) -> tuple[TowSystem, Array]:
    return system, deflections


def trim(system: TowSystem, depth: float | Array, pitch: float | Array = 0.0,
         guess: Array | None = None, passes: int | None = None) -> tuple[Array, Array]:
    """Deflections (rad) of the movable fins (main wing, tail) that hold ``depth`` (m)
    with ``pitch`` (rad) in steady towing. Returns (deflections, outputs: depth m,
    pitch rad, roll rad).

    Differentiable (inside ``jit``/``grad``): derivatives of the trim with respect to
    the system's parameters (a wing chord, say) come from the implicit function
    theorem, not from the iterations; traced calls check and raise nothing.
    """
    vehicle = system.terminal
    n = len(vehicle.control_names)
    if n != 2:
        raise ConfigError("body.fin", n, "trim needs exactly two movable fins (main wing, "
                          "tail); this vehicle has a different number")
    if not is_traced((depth, system.cable.length)) and \
            not 0.0 < float(depth) < float(system.cable.length):
        raise ConfigError("depth", float(depth), "must be between 0 and the cable's length "
                          f"({float(system.cable.length):g} m): a towed body hangs below the "
                          "ship, at most a cable's length deep")
    guess = jnp.deg2rad(jnp.array([5.0, 0.0])) if guess is None else jnp.asarray(guess)
    targets = jnp.stack([jnp.asarray(depth, dtype=float), jnp.asarray(pitch, dtype=float)])
    return solve_steady_targets(_with_deflections, guess, targets, params=system,
                                passes=passes, what="trim")
