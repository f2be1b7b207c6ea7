"""One way to run a tow: a :class:`Problem` and :func:`solve`, which returns a
:class:`~towjax.trajectory.Trajectory` (in the manner of diffrax's ``diffeqsolve``).

A :class:`Problem` holds everything a run needs: the system, the scheme and Newton
options, the terminal's inputs or a closed control loop, the initial state (or none:
the steady state at the inputs is solved first) and one time grid (``dt``, ``t_end``,
``output_interval``: Python floats, checked when the problem is made, since they fix
the number of steps). :func:`solve` is the same function everywhere:

- on concrete values (the Python edge): the system is checked, the run is computed in
  compiled segments (progress bar, Ctrl-C between segments, the rest of a failed run not
  computed) and failures raise unless ``throw=False``; the result holds NumPy arrays;
- inside ``jax.jit``, ``jax.grad`` or ``jax.vmap`` (any traced leaf): one traceable
  rollout (each Newton solve differentiated implicitly, the output intervals
  checkpointed), nothing raised — ``status`` and ``steady_ok`` of the result say how
  it went (:func:`~towjax.trajectory.check_trajectory`).

:func:`towjax.simulate` and :func:`towjax.closed_loop_run` are one-line wrappers of it
kept for their call signatures; the paper's run, the tuning scenarios, the Monte Carlo
runner and robust tuning all call :func:`solve`.
"""

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax.checks import must_trace, time_grid
from towjax.errors import ConfigError
from towjax.schedules import Schedule, as_schedule
from towjax.schemes import BoxScheme, Scheme
from towjax.simulation import prefetch_run, rollout, run_segments
from towjax.solver import NewtonOptions
from towjax.status import INTERRUPTED
from towjax.steady import SteadyState, steady_shapes, steady_state
from towjax.system import State, TowSystem
from towjax.trajectory import Trajectory
from towjax.validation import validate_inputs, validate_system


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Problem:
    """A run to solve (a PyTree: its numbers are leaves, its grid and scheme static).

    Attributes:
        system: the towed system (ship motion, currents, terminal).
        dt: time step, s. t_end: duration, s (a whole number of output intervals).
        output_interval: spacing of the stored outputs, s (a multiple of ``dt``;
            None: every step).
        inputs: the terminal's inputs (e.g. fin deflections, rad, in the order of
            ``terminal.control_names``): an array (held) or a
            :class:`~towjax.schedules.Schedule`; with a ``loop``, the deflections
            before its first decision (the trim). None for a terminal without inputs.
        loop: a closed control loop (:mod:`towjax.closed_loop`) or None (open loop).
        initial: the state to start from (a :class:`~towjax.steady.SteadyState`);
            None: the steady state at ``inputs`` is solved first (inside a trace, so
            derivatives include how it moves with the parameters).
        scheme: :class:`~towjax.schemes.BoxScheme` (default) or ``GeneralizedAlpha``.
        options: Newton options.
        steady_passes: the steady state's shooting/polish passes when ``initial`` is
            None (``passes`` of :func:`~towjax.steady.steady_state`: None = until
            converged on concrete values, 1 inside a trace).
    """

    system: TowSystem
    dt: float = dataclasses.field(metadata=dict(static=True))
    t_end: float = dataclasses.field(metadata=dict(static=True))
    output_interval: float | None = dataclasses.field(default=None,
                                                      metadata=dict(static=True))
    inputs: Any = None
    loop: Any = None
    initial: SteadyState | None = None
    scheme: Scheme = dataclasses.field(default_factory=BoxScheme, metadata=dict(static=True))
    options: NewtonOptions = dataclasses.field(default_factory=NewtonOptions)
    steady_passes: int | None = dataclasses.field(default=None, metadata=dict(static=True))

    @property
    def grid(self) -> tuple[int, int]:
        """(outputs, steps per output) of the time grid (ConfigError if it is not one)."""
        return time_grid(self.dt, self.t_end, self.output_interval)

    @property
    def schedule(self) -> Schedule:
        """The inputs as a :class:`~towjax.schedules.Schedule`."""
        return as_schedule(self.inputs)


def solve(problem: Problem, *, throw: bool = True, checkpoint: bool = True,
          progress: bool = False, forward_mode: bool = True) -> Trajectory:
    """Run ``problem``: the steady state if it has no initial state, then the run to
    ``t_end`` (see the module's description for the concrete and the traced case).

    Args:
        problem: the run.
        throw: concrete runs only: raise the first failure's error
            (:class:`~towjax.errors.ConvergenceError`, ``SlackCableError``,
            ``OutOfWaterError``; from the steady state too); else return the
            trajectory flagged (``status``, ``steady_ok``), its state frozen after
            the failure (those steps are not computed).
        checkpoint: traced runs, reverse mode (docs/model.md, gradients of whole
            runs): the adjoint sweep recomputes each output interval's steps from the
            carry at its start (the memory of ``jax.grad`` grows with the outputs, not
            the steps; costs one more forward pass); False: every step's state and
            solution are kept (~17 kB a step at N = 100), no forward pass again.
        progress: concrete runs: a progress bar on stderr.
        forward_mode: traced runs: differentiable in forward mode too (``jax.jvp``,
            ``jax.jacfwd``); False: in reverse mode only (``jax.grad``, ``jax.vjp``,
            ``jax.jacrev``), whose programs trace a few seconds faster (the tangent run
            is not traced); ``jax.jvp`` of such a run raises.

    Ctrl-C during a concrete run stops it at the end of the current segment and raises
    :class:`~towjax.errors.RunInterrupted`, whose ``results`` hold the outputs computed
    until then.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"solve takes a towjax.Problem, not {type(problem).__name__}")
    if not isinstance(forward_mode, bool | np.bool_):  # it picks a program: no truthiness
        raise ConfigError("forward_mode", forward_mode, "must be True or False")
    n_out, every = problem.grid
    if must_trace(problem):
        return _solve_traced(problem, n_out, every, checkpoint, forward_mode)
    return _solve_concrete(problem, n_out, every, throw, progress)


def _solve_traced(problem: Problem, n_out: int, every: int, checkpoint: bool,
                  forward_mode: bool = True) -> Trajectory:
    system, sched = problem.system, problem.schedule
    initial = problem.initial
    if initial is None:
        initial = steady_state(system, inputs=problem.inputs, scheme=problem.scheme,
                               passes=problem.steady_passes or 1, raise_on_failure=False)
    steady_ok = initial.ok  # a given initial state's too, as on concrete values
    state0 = initial.state
    states, stats, status, failure = rollout(
        system, state0, initial.scales, jnp.asarray(problem.dt), sched, problem.options,
        problem.loop, problem.scheme, n_out, every, checkpoint=checkpoint,
        forward_mode=forward_mode)
    return assemble(problem, state0, states, stats, status, failure, steady_ok, jnp)


def _solve_concrete(problem: Problem, n_out: int, every: int, throw: bool,
                    progress: bool) -> Trajectory:
    system = problem.system
    validate_system(system)
    validate_inputs(system.terminal, problem.inputs)
    time_grid(problem.dt, problem.t_end, problem.output_interval,
              n_nodes=system.cable.n_segments + 1)
    initial = problem.initial
    if initial is None:
        compile_ahead(problem)  # the run's program, while the steady state is solved
        initial = steady_state(system, inputs=problem.inputs, scheme=problem.scheme,
                               passes=problem.steady_passes, raise_on_failure=throw)
    else:
        _check_initial(system, initial)
    states, stats, status, failure, compile_s, run_s = run_segments(
        system, initial.state, initial.scales, float(problem.dt), problem.schedule,
        problem.options, problem.loop, problem.scheme, n_out, every, progress=progress)
    traj = assemble(problem, initial.state, states, stats, status, failure,
                    bool(initial.ok), np, compile_s=compile_s, run_s=run_s)
    if throw or traj.status == INTERRUPTED:  # Ctrl-C raises RunInterrupted either way
        traj.raise_for_status()
    return traj


def compile_ahead(problem: Problem) -> bool:
    """Start compiling (or loading) the run's program of ``problem`` in a background
    thread: :func:`solve` of it, or of a problem of the same structure and shapes, then
    waits for that program instead of compiling it. Returns once the program is traced
    (a second or two; tracing needs the interpreter, which two threads would share) and
    lets XLA compile it (10-20 s on 2 cores) while the caller goes on. What
    :func:`solve` does itself before it solves a steady state; call it yourself when
    you do something else first (the ``towjax run`` command calls it before its
    steady state). The program depends only on the shapes of the initial state
    (:func:`~towjax.steady.steady_shapes` when the problem has none).

    Returns whether a compilation was started: False when the program is in memory or
    already under way, when no core is free for it (``TOWJAX_BACKGROUND_COMPILES``,
    docs/user-guide.md, "Compilation cache"), or for a traced ``problem``.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"compile_ahead takes a towjax.Problem, not {type(problem).__name__}")
    if must_trace(problem):
        return False
    n_out, every = problem.grid
    start = steady_shapes(problem.system) if problem.initial is None else problem.initial
    return prefetch_run(problem.system, start.state, start.scales, float(problem.dt),
                        problem.schedule, problem.options, problem.loop, problem.scheme,
                        n_out, every)


def _check_initial(system: TowSystem, initial: SteadyState) -> None:
    """``initial`` is a steady state of this system: same nodes, same terminal."""
    if not isinstance(initial, SteadyState):
        raise ConfigError("initial", type(initial).__name__,
                          "must be a SteadyState (from towjax.steady_state)")
    y, z = initial.state.y, initial.state.z
    nodes = system.cable.n_segments + 1
    n_z = system.terminal.n_unknowns
    if jnp.shape(y) != (nodes, 6) or jnp.shape(z) != (n_z,):
        raise ConfigError("initial", f"a steady state of {jnp.shape(y)[0] - 1} segments and "
                          f"{jnp.shape(z)[0]} terminal unknowns",
                          f"belongs to another system: this one has {nodes - 1} segments and "
                          f"{n_z} terminal unknowns ({type(system.terminal).__name__})")


def assemble(problem: Problem, state0: State, states: State, stats: tuple, status, failure,
             steady_ok, xp, *, compile_s: float = float("nan"),
             run_s: float = float("nan")) -> Trajectory:
    """The :class:`Trajectory` of a run from its initial state, the states at the output
    times (leading axis: outputs) and the per-step statistics (iterations, residual,
    factorizations, deflections; shape (outputs, steps per output, ...)). ``xp``:
    ``jax.numpy`` inside a trace, ``numpy`` at the edge (then the result holds NumPy
    arrays and Python scalars)."""
    system, loop = problem.system, problem.loop
    term = system.terminal

    def cat(a0, a):
        return xp.concatenate([xp.asarray(a0)[None], xp.asarray(a)], axis=0)

    z = cat(state0.z, states.z)
    positions = cat(state0.positions, states.positions)
    t = cat(state0.time, states.time)
    # the deflections decided at each output time (applied over the next step)
    decided = None if loop is None else stats[3][:, -1]
    body, u, cmd, pitch, roll, extra = _columns(
        term, problem.schedule, None if loop is None else loop.commands, t, z,
        positions[:, 0], decided)
    n_steps = stats[0].shape[0] * stats[0].shape[1]
    traj = Trajectory(
        t=t, y=cat(state0.y, states.y), positions=positions, z=z, body_position=body,
        ship_position=cat(state0.ship_position, states.ship_position), deflections=u,
        depth_command=cmd[:, 0], pitch_command=cmd[:, 1], pitch=pitch, roll=roll,
        extra=extra,
        step_deflections=xp.reshape(stats[3], (n_steps, *stats[3].shape[2:])),
        newton_iterations=xp.reshape(stats[0], (-1,)),
        newton_residual=xp.reshape(stats[1], (-1,)),
        factorizations=xp.reshape(stats[2], (-1,)), dt=xp.asarray(problem.dt),
        status=status, steady_ok=steady_ok, failure=failure, compile_s=compile_s,
        run_s=run_s)
    return traj.to_numpy() if xp is np else traj


@jax.jit
def _columns(terminal, schedule: Schedule, commands, t: Array, z: Array, tow_end: Array,
             decided: Array | None) -> tuple:
    """The trajectory's derived columns at the output times ``t`` (s) from the
    terminal's unknowns ``z`` and the body-end node positions ``tow_end`` (m), in one
    program (not a few dozen eager operations): body position (m), deflections (rad;
    ``decided`` by a loop after the first output, else the ``schedule``), the
    commanded depth (m) and pitch (rad; open loop: the body's own, errors zero),
    pitch, roll (rad) and the terminal's named outputs."""
    body = jax.vmap(terminal.body_position)(z, tow_end)
    if decided is None:
        u = jax.vmap(schedule.at)(t)
    else:
        u = jnp.concatenate([schedule.at(t[0])[None], decided], axis=0)
    attitude = jax.vmap(terminal.attitude)(z)  # (roll, pitch, yaw); zeros: no body
    pitch, roll = attitude[:, 1], attitude[:, 0]
    if commands is None:
        cmd = jnp.stack([body[:, 2], pitch], axis=1)
    else:
        cmd = jax.vmap(commands.at)(t)
    return body, u, cmd, pitch, roll, dict(terminal.describe(z, u))


def simulate(system: TowSystem, initial: SteadyState, *, dt: float, t_end: float,
             output_interval: float | None = None, scheme: Scheme | None = None,
             options: NewtonOptions | None = None, inputs=None,
             raise_on_failure: bool = True, progress: bool = False, loop=None) -> Trajectory:
    """:func:`solve` of a :class:`Problem` from the steady state ``initial`` (the
    arguments are the problem's; ``raise_on_failure`` is ``throw``)."""
    return solve(Problem(system, dt, t_end, output_interval, inputs, loop, initial,
                         scheme or BoxScheme(), options or NewtonOptions()),
                 throw=raise_on_failure, progress=progress)


def closed_loop_run(system: TowSystem, loop, inputs, *, dt: float, t_end: float,
                    output_interval: float = 1.0, scheme: Scheme | None = None,
                    options: NewtonOptions | None = None, initial: SteadyState | None = None,
                    checkpoint: bool = True, steady_passes: int = 1) -> Trajectory:
    """:func:`solve` of a closed-loop :class:`Problem` that does not raise (the steady
    state solved at ``inputs`` unless ``initial``; one output per second by default)."""
    return solve(Problem(system, dt, t_end, output_interval, inputs, loop, initial,
                         scheme or BoxScheme(), options or NewtonOptions(), steady_passes),
                 throw=False, checkpoint=checkpoint)
