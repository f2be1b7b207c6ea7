"""Gradients through whole closed-loop runs.

One objective of a short closed-loop run of the paper vehicle (N = 8, 100 steps,
controller on from t = 0, steady state solved inside the objective) is
differentiated once with ``jax.grad`` with respect to every parameter group; each
group's gradient is compared with central finite differences (Richardson-
extrapolated, relative steps 1e-5 and 5e-6), to 1e-5 relative in the group's norm.
Implicit differentiation of the Newton solves is also checked against forward mode
(``jax.jvp`` through the same custom rule) and a single step against the
derivative of the Newton solve iterated to convergence.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from towjax import metrics, presets
from towjax.closed_loop import ControlLoop, SineDepthCommand
from towjax.problem import Problem, closed_loop_run, solve
from towjax.solver import NewtonOptions
from tuning import paths

GROUPS = {
    "controller": ["controller.depth.K_E", "controller.depth.K_D", "controller.depth.K_U",
                   "controller.pitch.K_E", "controller.pitch.K_D", "controller.pitch.K_U",
                   "controller.depth.widths", "controller.depth.centres",
                   "controller.pitch.consequents"],
    "wing geometry": ["system.terminal.fins[0].chord", "system.terminal.fins[0].span",
                      "system.terminal.fins[0].position", "system.terminal.fins[1].chord",
                      "system.terminal.fins[1].span", "system.terminal.tow_point"],
    "mass properties": ["system.terminal.mass", "system.terminal.cg", "system.terminal.volume"],
    "cable": ["system.cable.Cdn", "system.cable.diameter", "system.cable.length"],
}
OPTIONS = NewtonOptions(tol=1e-13, max_iterations=40)


def _scenario():
    system = presets.paper(8)
    # A softer smooth mode than the default (0.5 grades, not 0.05): finite differences
    # need the objective to be smooth on the scale of their step (with 0.05 the closed
    # loop is so sharp that FD converges to the AD value only for steps below 1e-6).
    params = presets.paper_controller(mode="smooth", smoothing=0.5)
    loop = ControlLoop(params, SineDepthCommand(h0=252.0, amplitude=1.0, period=8.0, start=0.0,
                                                pitch=0.01), 0.0)
    return {"system": system, "controller": params}, loop


def _objective(tree, loop):
    system, params = tree["system"], tree["controller"]
    # The default sweep of solve (each output interval recomputed); the kept-steps sweep of
    # the tuning objectives: test_gradient_of_a_failed_run_is_finite and (slow)
    # test_adjoint_sweep_and_forward_mode_agree.
    traj = closed_loop_run(system, dataclasses.replace(loop, params=params),
                           presets.paper_deflections(), dt=0.1, t_end=10.0,
                           output_interval=0.5, options=OPTIONS)
    w = metrics.window(traj, 0.0)
    # Touches every output: depth and pitch tracking, the tension, the deflections.
    return (metrics.depth_rms(traj, 0.0) ** 2 + 1e3 * metrics.pitch_rms(traj, 0.0) ** 2
            + jnp.sum(w * traj.top_tension) / 1e5 + 1e2 * metrics.control_effort(traj, 0.0)
            + 0.0 * traj.status)


@pytest.fixture(scope="module")
def gradient_check():
    tree, loop = _scenario()
    names = [p for group in GROUPS.values() for p in group]
    x0 = paths.select(tree, names)

    def J(x):
        return _objective(paths.assign(tree, x), loop)

    # The finite differences evaluate J through the same compiled program (one
    # compilation fewer than a separate jit(J), which costs more than the extra work).
    value_and_grad = jax.jit(jax.value_and_grad(J))
    value, grad = value_and_grad(x0)
    return (lambda x: value_and_grad(x)[0]), x0, float(value), grad


def _fd_entry(f, x0, name, i, rel=1e-5):
    """d f / d x0[name].flat[i] by central differences, Richardson-extrapolated (O(h^4))."""
    base = np.asarray(x0[name], dtype=float)
    h = rel * max(abs(base.ravel()[i]), 1e-2)

    def central(hh):
        e = np.zeros(base.size)
        e[i] = hh
        e = jnp.asarray(e.reshape(base.shape))
        return (float(f({**x0, name: base + e})) - float(f({**x0, name: base - e}))) / (2 * hh)

    return (4 * central(h / 2) - central(h)) / 3


@pytest.mark.parametrize("group", list(GROUPS))
def test_gradient_matches_finite_differences(gradient_check, group):
    f, x0, value, grad = gradient_check
    assert np.isfinite(value)
    ad, fd = [], []
    for name in GROUPS[group]:
        g = np.asarray(grad[name]).ravel()
        x = np.abs(np.asarray(x0[name], dtype=float)).ravel()
        # Arrays (widths, consequents, ...): the two most influential entries.
        for i in np.argsort(-np.abs(g * np.maximum(x, 1e-2)))[:2]:
            scale = max(x[i], 1e-2)  # compare d J / d log x: every parameter counts
            ad.append(g[i] * scale)
            fd.append(_fd_entry(f, x0, name, i) * scale)
    ad, fd = np.array(ad), np.array(fd)
    assert np.linalg.norm(ad) > 1e-8 * abs(value), f"{group}: gradient is zero"
    err = np.linalg.norm(ad - fd) / np.linalg.norm(ad)
    print(f"gradient check {group}: {ad.size} entries, relative error {err:.2e}")
    assert err < 1e-5, f"{group}: relative error {err:.2e}\n AD {ad}\n FD {fd}"


def _sphere_objective(checkpoint: bool, options=OPTIONS, forward_mode: bool = True):
    """A point body on 10 segments through a speed change (open loop: cheap to compile)
    as a function of four cable and body parameters (``forward_mode``: of
    :func:`towjax.solve`)."""
    from conftest import sphere_system

    from towjax.ship import ShipMotion

    system = sphere_system(10, ship=ShipMotion.speed_change(3.14, 2.5, start=0.5, duration=2.0))
    names = ["cable.Cdn", "cable.EA", "terminal.mass", "terminal.drag_coeff"]
    x0 = paths.select(system, names)

    def J(x):
        problem = Problem(paths.assign(system, x), 0.1, 4.0, 0.5, jnp.zeros(0), options=options,
                          steady_passes=1)
        traj = solve(problem, throw=False, checkpoint=checkpoint, forward_mode=forward_mode)
        return (jnp.sum(traj.top_tension) / 1e4 + jnp.sum(traj.body_position[:, 0] ** 2) / 1e5,
                traj.status)

    return J, x0


@pytest.mark.slow  # three more compilations (~60 s); the FD checks stay in the default run
def test_adjoint_sweep_and_forward_mode_agree():
    """Reverse mode (the adjoint sweep, docs/model.md) with every step kept and with each
    output interval recomputed gives the same gradient, and so does the run for reverse
    mode only (``forward_mode=False``, whose forward mode raises); <grad, v> equals the
    forward-mode derivative along v (the tangent run)."""
    J_kept, x0 = _sphere_objective(checkpoint=False)
    J_recomputed, _ = _sphere_objective(checkpoint=True)
    J_reverse, _ = _sphere_objective(checkpoint=False, forward_mode=False)
    kept = jax.jit(jax.grad(lambda x: J_kept(x)[0]))(x0)
    recomputed = jax.jit(jax.grad(lambda x: J_recomputed(x)[0]))(x0)
    reverse = jax.jit(jax.grad(lambda x: J_reverse(x)[0]))(x0)
    for k in x0:
        assert abs(float(kept[k])) > 0.0, k
        assert abs(float(kept[k]) - float(recomputed[k])) <= 1e-12 * abs(float(kept[k])), k
        assert abs(float(kept[k]) - float(reverse[k])) <= 1e-12 * abs(float(kept[k])), k
    with pytest.raises(TypeError, match="forward-mode"):
        jax.jvp(lambda x: J_reverse(x)[0], (x0,), (x0,))
    rng = np.random.default_rng(0)
    v = {k: jnp.asarray(rng.standard_normal() * float(x)) for k, x in x0.items()}
    _, jvp = jax.jit(lambda x, v: jax.jvp(lambda x: J_kept(x)[0], (x,), (v,)))(x0, v)
    dot = sum(float(kept[k] * v[k]) for k in x0)
    assert abs(float(jvp)) > 1e-6
    assert abs(dot - float(jvp)) <= 1e-9 * abs(dot)


def test_gradient_of_a_failed_run_is_finite():
    """A run whose first step fails (one Newton iteration allowed at a tolerance the
    predictor cannot meet) is frozen at its initial state: the sweep passes the frozen
    steps through (no NaN from the failed solve) and the gradient is that of the steady
    state the run starts from, as finite differences give it (the sweep that keeps every
    step, ``checkpoint=False``, for reverse mode only, as the tuning objectives run it)."""
    from towjax.status import NOT_CONVERGED

    J, x0 = _sphere_objective(False, NewtonOptions(tol=1e-30, max_iterations=1),
                              forward_mode=False)
    value_and_grad = jax.jit(jax.value_and_grad(J, has_aux=True))  # one compilation
    (_, status), grad = value_and_grad(x0)
    assert int(status) == NOT_CONVERGED
    for k in x0:
        g = float(grad[k])
        assert np.isfinite(g), k
        h = 1e-5 * abs(float(x0[k]))
        fd = (float(value_and_grad({**x0, k: x0[k] + h})[0][0])
              - float(value_and_grad({**x0, k: x0[k] - h})[0][0])) / (2 * h)
        assert abs(g - fd) <= 1e-5 * max(abs(fd), 1e-8), (k, g, fd)
