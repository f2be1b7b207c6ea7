"""A closed-loop scenario to tune on: system, controller, commands, time stepping.

:class:`Scenario` is the design studies' unit of work. It holds what stays fixed
during a study (Python settings: time step, duration, metrics window) and the
PyTrees a study changes (system, loop). :meth:`Scenario.trajectory` is traceable
and differentiable; :meth:`Scenario.evaluate` is the Python-edge check with the
same metrics as ``towjax paper`` (paper-exact controller, full outputs).
"""

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np

from towjax import presets
from towjax.errors import ConfigError
from towjax.paper import loop_limit_deg, metrics_window_start, paper_metrics
from towjax.problem import Problem, compile_ahead, solve
from towjax.schemes import BoxScheme, Scheme
from towjax.solver import NewtonOptions
from towjax.steady import SteadyState
from towjax.system import TowSystem
from towjax.trajectory import Trajectory


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop run to evaluate designs on.

    Attributes:
        system: the towed system (a vehicle terminal).
        loop: the :class:`~towjax.closed_loop.ControlLoop`.
        inputs: trim deflections, rad (held until the controller is switched on).
        dt, t_end, output_interval: s.
        t_from: start of the metrics window, s (400 s in the paper).
        scheme, options: time scheme and Newton options.
    """

    system: TowSystem
    loop: Any
    inputs: Any
    dt: float = 0.1
    t_end: float = 1500.0
    output_interval: float = 1.0
    t_from: float = 400.0
    scheme: Scheme = dataclasses.field(default_factory=BoxScheme)
    options: NewtonOptions = dataclasses.field(default_factory=NewtonOptions)

    @classmethod
    def paper(cls, n_segments: int = 50, t_end: float = 1500.0, mode: str = "smooth",
              **kw) -> "Scenario":
        """The paper's scenario (preset vehicle, sine depth command from 300 s)."""
        loop = presets.paper_loop(presets.paper_controller(mode=mode))
        return cls(system=presets.paper(n_segments), loop=loop,
                   inputs=presets.paper_deflections(), t_end=t_end,
                   t_from=min(400.0, t_end), **kw)

    @classmethod
    def from_config(cls, cfg, t_end: float | None = None) -> "Scenario":
        """From a :class:`~towjax.config.RunConfig` with a ``[controller]``."""
        if cfg.loop is None:
            raise ConfigError("controller", None, "the configuration has no [controller] "
                              '(type "fuzzy"): there is nothing to tune')
        t_end = cfg.t_end if t_end is None else float(t_end)
        t_from = metrics_window_start(cfg.loop, t_end)
        if t_from is None:
            raise ConfigError("simulation.t_end", t_end, "must reach the controller's switch-on "
                              f"at controller.start_s = {cfg.loop.start_time:g} s")
        return cls(system=cfg.system, loop=cfg.loop, inputs=jnp.asarray(cfg.inputs, dtype=float)
                   if not hasattr(cfg.inputs, "at") else cfg.inputs, dt=cfg.dt, t_end=t_end,
                   output_interval=cfg.output_interval, t_from=t_from, scheme=cfg.scheme,
                   options=cfg.newton)

    def with_controller_mode(self, mode: str) -> "Scenario":
        """The same scenario with the fuzzy controller in ``mode`` ("exact"/"smooth")."""
        params = dataclasses.replace(self.loop.params, mode=mode)
        return dataclasses.replace(self, loop=dataclasses.replace(self.loop, params=params))

    def problem(self, system: TowSystem | None = None, params: Any = None,
                inputs: Any = None, initial: SteadyState | None = None) -> Problem:
        """The scenario's :class:`~towjax.problem.Problem`, with ``system``, controller
        ``params`` and trim ``inputs`` in place of the scenario's when given."""
        system = self.system if system is None else system
        loop = self.loop if params is None else dataclasses.replace(self.loop, params=params)
        inputs = self.inputs if inputs is None else inputs
        return Problem(system, self.dt, self.t_end, self.output_interval, inputs, loop,
                       initial, self.scheme, self.options, steady_passes=1)

    def trajectory(self, system: TowSystem | None = None, params: Any = None,
                   initial: SteadyState | None = None, checkpoint: bool = False,
                   inputs: Any = None, forward_mode: bool = True) -> Trajectory:
        """The closed-loop run of :meth:`problem` (traceable; nothing raised: check
        ``status``; the steady state is solved inside, one pass, unless ``initial``).
        Its gradient's sweep keeps every step (``checkpoint=False``: ~17 kB a step at
        N = 100, 260 MB for 15,000 steps; one forward pass fewer than checkpointed).
        ``forward_mode=False`` for objectives differentiated in reverse mode only
        (:func:`towjax.solve`)."""
        return solve(self.problem(system, params, inputs, initial), throw=False,
                     checkpoint=checkpoint, forward_mode=forward_mode)

    def evaluate(self, system: TowSystem | None = None, params: Any = None,
                 progress: bool = False) -> tuple[Trajectory, np.ndarray, dict]:
        """Full run at the Python edge (raises if a step fails): the trajectory, its
        commanded depth and the report of ``towjax paper``'s summary
        (:func:`towjax.paper.paper_metrics`: :func:`towjax.metrics.report` with the
        loop's deflection limit)."""
        problem = self._evaluation(system, params)
        traj = solve(problem, progress=progress)
        return traj, traj.depth_command, paper_metrics(
            traj, limit_deg=loop_limit_deg(problem.loop), from_s=self.t_from)

    def compile_evaluation(self, system: TowSystem | None = None, params: Any = None) -> bool:
        """Start compiling :meth:`evaluate`'s run in a background thread (while something
        else runs: an optimisation); :func:`towjax.compile_ahead`. Returns whether one
        was started."""
        return compile_ahead(self._evaluation(system, params))

    def _evaluation(self, system: TowSystem | None, params: Any) -> Problem:
        """The problem :meth:`evaluate` solves (the steady state until converged)."""
        return dataclasses.replace(self.problem(system, params), steady_passes=None)
