"""Trim: steady-state targets solved for parameters with JAX derivatives.

:func:`solve_steady_targets` is the one Newton loop used both for the inverse
trim problem (:func:`trim`: the main-wing and tail deflections that hold a
depth with zero pitch) and for calibration of unknown vehicle quantities
(:mod:`towjax.calibration`). The residual is evaluated on the polished discrete
steady state (:func:`towjax.steady_state`); its Jacobian comes from
``jax.jacfwd`` through the vehicle equilibrium and the RK4 shooting of the cable,
which agree with the discrete solution to O(ds^2) -- ample for Newton.
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.errors import ConfigError, ConvergenceError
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


def steady_outputs(system: TowSystem, inputs: Array) -> Array:
    """(depth m, pitch rad, roll rad) of the polished discrete steady state."""
    ss = steady_state(system, inputs=inputs)
    st = ss.state
    body = system.terminal.body_position(st.z, st.positions[0])
    return jnp.stack([body[2], st.z[7], st.z[6]])


def solve_steady_targets(make: Callable[[Array], tuple[TowSystem, Array]], p0: Array,
                         targets: Array, select: tuple[int, ...] = (0, 1),
                         tol: Array | None = None, max_iterations: int = 20,
                         what: str = "trim") -> tuple[Array, Array]:
    """Newton for parameters p with outputs[select](make(p)) = targets.

    Args:
        make: p -> (system, inputs); must be traceable by JAX.
        p0: initial parameters (as many as targets).
        targets: desired values of the selected outputs (depth m, pitch rad, roll rad).
        tol: per-target tolerance (default 1e-5 m for depth, 1e-8 rad for angles: far
            below what matters, above the polish's round-off).

    Returns (p, outputs at p). Raises ConvergenceError if it does not converge.
    """
    sel = jnp.asarray(select)
    targets = jnp.asarray(targets, dtype=float)
    if tol is None:
        tol = jnp.asarray([1e-5 if k == 0 else 1e-8 for k in select])
    tol = jnp.asarray(tol)

    @jax.jit
    def jacobian(p):
        return jax.jacfwd(lambda q: shooting_outputs(*make(q))[sel])(p)

    p = jnp.asarray(p0, dtype=float)
    for _ in range(max_iterations):
        out = steady_outputs(*make(p))
        r = out[sel] - targets
        if bool(jnp.all(jnp.abs(r) <= tol)):
            return p, out
        step = jnp.linalg.solve(jacobian(p), -r)
        if not np.all(np.isfinite(np.asarray(step))):
            break
        p = p + step
    raise ConvergenceError(0.0, float(jnp.max(jnp.abs(r))), max_iterations, what=what,
                           hint="the targets may be out of the fins' reach: check the depth "
                           "and pitch asked for, or start from another guess")


def trim(system: TowSystem, depth: float, pitch: float = 0.0,
         guess: Array | None = None) -> tuple[Array, Array]:
    """Deflections (rad) of the movable fins (main wing, tail) that hold ``depth`` (m)
    with ``pitch`` (rad) in steady towing. Returns (deflections, outputs)."""
    vehicle = system.terminal
    n = len(vehicle.control_names)
    if n != 2:
        raise ConfigError("body.fin", n, "trim needs exactly two movable fins (main wing, "
                          "tail); this vehicle has a different number")
    if not 0.0 < float(depth) < float(system.cable.length):
        raise ConfigError("depth", float(depth), "must be between 0 and the cable's length "
                          f"({float(system.cable.length):g} m): a towed body hangs below the "
                          "ship, at most a cable's length deep")
    guess = jnp.deg2rad(jnp.array([5.0, 0.0])) if guess is None else jnp.asarray(guess)
    return solve_steady_targets(lambda d: (system, d), guess, jnp.array([depth, pitch]))



def trim_traced(system: TowSystem, depth: Array, pitch: Array = 0.0, guess: Array | None = None,
                iterations: int = 8) -> Array:
    """:func:`trim` as a traceable, differentiable function: the deflections (rad) that hold
    ``depth`` (m) at ``pitch`` (rad) in the discrete steady state of ``system``.

    Newton (``iterations`` fixed steps, Jacobian by forward mode through
    :func:`towjax.steady.steady_state`) inside ``lax.custom_root``: derivatives
    of the trim with respect to the system's parameters (a wing chord, say) come from
    the implicit function theorem, not from the iterations. Check convergence at the
    Python edge (e.g. with :func:`steady_outputs`) when it matters.
    """
    targets = jnp.stack([jnp.asarray(depth, dtype=float), jnp.asarray(pitch, dtype=float)])
    guess = jnp.deg2rad(jnp.array([5.0, 0.0])) if guess is None else jnp.asarray(guess)

    def outputs(d):
        st = steady_state(system, inputs=d, passes=1, raise_on_failure=False).state
        body = system.terminal.body_position(st.z, st.positions[0])
        return jnp.stack([body[2], st.z[7]]) - targets

    def solve(f, d0):
        def newton(_, d):
            r, jac = f(d), jax.jacfwd(f)(d)
            return d - jnp.linalg.solve(jac, r)
        return jax.lax.fori_loop(0, iterations, newton, d0)

    def tangent_solve(g, y):  # 2 x 2: materialise the linear map
        return jnp.linalg.solve(jax.vmap(g)(jnp.eye(2)).T, y)

    return jax.lax.custom_root(outputs, guess, solve, tangent_solve)
