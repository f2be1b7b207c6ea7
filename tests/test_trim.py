"""The trim's errors for targets out of the fins' reach."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from towjax import _executables, presets
from towjax.errors import ConvergenceError
from towjax.trim import trim
from tuning import paths


def test_trim_out_of_reach_raises_a_convergence_error():
    """A main wing at 35 % of its area cannot hold the paper's depth at any deflection
    (its lift saturates past the stall angle, docs/model.md): Newton runs off to an
    infinite deflection, which must be a ConvergenceError that says so, not an error
    about the configuration's deflections from deep inside the steady state."""
    system = presets.paper(12)
    fin = system.terminal.fins[0]
    r = math.sqrt(0.35)
    small = paths.assign(system, {"terminal.fins[0].chord": fin.chord * r,
                                  "terminal.fins[0].span": fin.span * r})
    with pytest.raises(ConvergenceError, match="out of reach"):
        trim(small, 253.6, 0.0, guess=jnp.deg2rad(jnp.array([7.0, 0.4])))

    # A wing resized by path is the same program: the trim of a 90 % wing reuses what
    # the call above compiled (paths.assign keeps the preset's Python floats floats)
    r = math.sqrt(0.9)
    resized = paths.assign(system, {"terminal.fins[0].chord": fin.chord * r,
                                    "terminal.fins[0].span": fin.span * r})
    assert isinstance(resized.terminal.fins[0].chord, float)
    compiled = _executables.STATS["compiled"]
    deflections, outputs = trim(resized, 253.6, 0.0,
                                guess=jnp.deg2rad(jnp.array([7.0, 0.4])))
    assert _executables.STATS["compiled"] == compiled  # the same programs served it
    np.testing.assert_allclose(outputs[:2], [253.6, 0.0], atol=1e-4)
    assert float(deflections[0]) > math.radians(7.0)  # a smaller wing needs more


def test_the_shooting_jacobian_compiles_in_the_background(compile_calls):
    """With a core free, the trim's shooting Jacobian is built in a background thread
    while the first steady state compiles and runs, and the Newton iteration uses it."""
    deflections, outputs = trim(presets.paper(13), 240.0, 0.0,
                                guess=jnp.deg2rad(jnp.array([5.0, 0.0])))
    jac = [(how, main) for name, how, main in compile_calls
           if name == "towjax.trim.shooting_jacobian"]
    assert jac[0][0] in ("compiled", "disk") and not jac[0][1]
    assert len(jac) > 1 and all(main for _, main in jac[1:])
    built = [name for name, how, _ in compile_calls if how in ("compiled", "disk")]
    assert len(built) == len(set(built))
    np.testing.assert_allclose(outputs[:2], [240.0, 0.0], atol=1e-4)
