"""Whole runs as traceable functions: what objectives, ``grad`` and ``vmap`` work on.

:func:`closed_loop_run` is :func:`towjax.simulate` without the Python edge (no
validation, no host transfers, no raising): steady state, closed-loop rollout and
the quantities objectives need, as a :class:`Trajectory` PyTree. It can be called
inside ``jax.jit``, differentiated with ``jax.grad`` with respect to any leaf of the
system or the controller (each Newton solve by implicit differentiation, the scan
in checkpointed segments), and mapped over scenarios with ``jax.vmap``.

Failures are not raised from traced code: ``Trajectory.status`` holds the run's
status code (:data:`towjax.results.OK` = 0) and ``steady_ok`` whether the initial
steady state converged. Check them (:func:`check_trajectory`) before trusting a
number.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.errors import TowjaxError
from towjax.results import OK, STATUS_TEXT
from towjax.schedules import as_schedule
from towjax.schemes import BoxScheme, Scheme
from towjax.simulation import rollout
from towjax.solver import NewtonOptions
from towjax.steady import SteadyState, steady_state
from towjax.system import TowSystem
from towjax.validation import time_grid


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Outputs of one closed-loop run, sampled every output interval.

    Attributes:
        t: (n+1,) output times, s (t[0] = start).
        depth: (n+1,) depth of the body origin, m (positive down).
        pitch: (n+1,) pitch, rad; roll: (n+1,) roll, rad (zero for a point body).
        depth_command: (n+1,) commanded depth, m; pitch_command: (n+1,) rad.
        deflections: (n+1, n_u) control deflections decided at the output times, rad.
        step_deflections: (n_steps, n_u) deflections applied over every step, rad.
        dt: time step, s.
        top_tension: (n+1,) cable tension at the tow point, N.
        bottom_tension: (n+1,) tension at the body, N.
        body_position: (n+1, 3) body origin, inertial, m.
        status: the run's status code (0 = OK); steady_ok: the steady state converged.
        newton_iterations: (n_steps,) Newton updates per step.
    """

    t: Array
    depth: Array
    pitch: Array
    roll: Array
    depth_command: Array
    pitch_command: Array
    deflections: Array
    step_deflections: Array
    dt: Array
    top_tension: Array
    bottom_tension: Array
    body_position: Array
    status: Array
    steady_ok: Array
    newton_iterations: Array


def _counts(dt: float, t_end: float, output_interval: float) -> tuple[int, int]:
    """(n_out, every) of Python floats (they set the number of steps: not traced)."""
    return time_grid(dt, t_end, output_interval)


def closed_loop_run(system: TowSystem, loop, inputs: Array, *, dt: float, t_end: float,
                    output_interval: float = 1.0, scheme: Scheme | None = None,
                    options: NewtonOptions | None = None, initial: SteadyState | None = None,
                    checkpoint: bool = True, steady_passes: int = 1) -> Trajectory:
    """Steady state at ``inputs`` and the closed-loop run to ``t_end`` (traceable).

    Args:
        system: the towed system (a :class:`~towjax.vehicle.Vehicle` terminal).
        loop: a :class:`~towjax.closed_loop.ControlLoop` (or None: open loop with
            ``inputs`` held).
        inputs: trim deflections (rad): the steady state's, held until switch-on.
        dt, t_end, output_interval: s, Python floats (they fix the number of steps).
        initial: a steady state to start from (default: solved here by
            :func:`towjax.steady.steady_state`, so derivatives include how the
            steady state moves with the parameters).
        checkpoint: checkpoint the scan once per output interval (bounded memory
            under ``jax.grad``; costs one extra forward pass in the backward sweep).
        steady_passes: shooting/polish passes of the steady state (static; ``passes``
            of :func:`~towjax.steady.steady_state`): 1 is exact for a current
            uniform in space, more for currents that vary with depth.
    """
    n_out, every = _counts(dt, t_end, output_interval)
    scheme = BoxScheme() if scheme is None else scheme
    options = NewtonOptions() if options is None else options
    if initial is None:
        initial = steady_state(system, inputs=inputs, scheme=scheme, passes=steady_passes,
                               raise_on_failure=False)
        steady_ok = initial.ok
    else:
        steady_ok = jnp.bool_(True)
    sched = as_schedule(inputs)
    state0 = initial.state
    states, stats, status, _ = rollout(system, state0, initial.scales, jnp.asarray(dt), sched,
                                       options, loop, scheme, n_out, every,
                                       checkpoint=checkpoint)

    def cat(a0, a):
        return jnp.concatenate([a0[None], a], axis=0)

    term = system.terminal
    z = cat(state0.z, states.z)
    r0 = cat(state0.positions[0], states.positions[:, 0])
    body = jax.vmap(term.body_position)(z, r0)
    t = cat(state0.time, states.time)
    u0 = sched.at(state0.time)
    step_u = stats[3].reshape(n_out * every, -1)
    u_out = cat(u0, stats[3][:, -1]) if loop is not None else jax.vmap(sched.at)(t)
    attitude = jax.vmap(term.attitude)(z)  # (roll, pitch, yaw); zeros for a point body
    pitch, roll = attitude[:, 1], attitude[:, 0]
    if loop is not None:
        cmd = jax.vmap(loop.commands.at)(t)
    else:  # open loop: nothing commanded; the "errors" are zero
        cmd = jnp.stack([body[:, 2], pitch], axis=1)
    y = cat(state0.y, states.y)
    return Trajectory(t=t, depth=body[:, 2], pitch=pitch, roll=roll,
                      depth_command=cmd[:, 0], pitch_command=cmd[:, 1], deflections=u_out,
                      step_deflections=step_u, dt=jnp.asarray(dt), top_tension=y[:, -1, 0],
                      bottom_tension=y[:, 0, 0], body_position=body, status=status,
                      steady_ok=steady_ok, newton_iterations=stats[0].reshape(-1))


def check_trajectory(traj: Trajectory) -> None:
    """Raise :class:`~towjax.errors.TowjaxError` if the run or its steady state failed
    (Python edge, not for traced code). On a batch, any failed member raises."""
    status = np.atleast_1d(np.asarray(traj.status))
    ok = np.atleast_1d(np.asarray(traj.steady_ok))
    if not np.all(ok):
        raise TowjaxError(f"the steady state of {int(np.sum(~ok))} of {ok.size} run(s) did not "
                          "converge (or has a slack cable)")
    if np.any(status != OK):
        first = int(status[status != OK][0])
        raise TowjaxError(f"{int(np.sum(status != OK))} of {status.size} run(s) failed: "
                          f"{STATUS_TEXT.get(first, first)} (status {first})")
