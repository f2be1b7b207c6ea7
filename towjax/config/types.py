"""What a configuration is once read: :class:`RunConfig` (the system, the time grid,
the scheme, Newton options, inputs, the control loop, :class:`OutputSettings`)."""

import dataclasses
import math
from typing import Any

import numpy as np

from towjax.controller import FuzzyParams
from towjax.errors import ConfigError
from towjax.problem import Problem
from towjax.schedules import Schedule
from towjax.schemes import BoxScheme, GeneralizedAlpha, Scheme
from towjax.solver import NewtonOptions
from towjax.system import TowSystem
from towjax.validation import time_grid


@dataclasses.dataclass(frozen=True)
class OutputSettings:
    """What ``towjax run`` writes.

    Attributes:
        directory: output directory (None: the command line must give ``--out``).
        plots: write the PNG figures.
        snapshot_times: times (s) of the cable shapes in ``cable_snapshots.png``
            (None: a few evenly spaced output times).
    """

    directory: str | None = None
    plots: bool = True
    snapshot_times: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One run: the system, its time stepping and its output.

    Attributes:
        system: the :class:`~towjax.system.TowSystem`.
        dt: time step, s.
        t_end: duration, s (a whole multiple of ``output_interval``).
        output_interval: spacing of stored snapshots, s (a multiple of ``dt``;
            None: every step).
        scheme: :class:`~towjax.schemes.BoxScheme` or
            :class:`~towjax.schemes.GeneralizedAlpha`.
        newton: :class:`~towjax.solver.NewtonOptions` of the time steps.
        output: :class:`OutputSettings`.
        source: the file the configuration was read from, if any.
        inputs: the terminal's inputs (a vehicle's fin deflections, rad, in the
            order of ``Vehicle.control_names``): a (n,) array (constant) or a
            :class:`~towjax.schedules.Schedule`; None for a terminal without inputs.
            (:meth:`problem`).
        loop: the :class:`~towjax.closed_loop.ControlLoop` of ``[controller]`` and
            ``[command]`` (None: open loop).

    The time settings are checked on construction (also by ``dataclasses.replace``),
    with the TOML names (``simulation.dt``, ...).
    """

    system: TowSystem = dataclasses.field(default_factory=TowSystem)
    dt: float = 0.1
    t_end: float = 100.0
    output_interval: float | None = None
    scheme: Scheme = dataclasses.field(default_factory=BoxScheme)
    newton: NewtonOptions = dataclasses.field(default_factory=NewtonOptions)
    output: OutputSettings = dataclasses.field(default_factory=OutputSettings)
    source: str | None = None
    inputs: Any = None
    loop: Any = None

    def __post_init__(self):
        time_grid(self.dt, self.t_end, self.output_interval, prefix="simulation.",
                  n_nodes=self.system.cable.n_segments + 1)

    def problem(self, initial: Any = None) -> Problem:
        """This configuration's run as a :class:`~towjax.problem.Problem` (from
        ``initial``, a steady state, or the steady state at the inputs): what
        :func:`towjax.solve` takes."""
        return Problem(self.system, self.dt, self.t_end, self.output_interval, self.inputs,
                       self.loop, initial, self.scheme, self.newton)

    @property
    def n_outputs(self) -> int:
        """Number of stored snapshots after the initial one."""
        return int(round(self.t_end / (self.output_interval or self.dt)))

    def settings(self) -> dict[str, Any]:
        """The time-stepping settings as a JSON-ready dict (SI units)."""
        return {
            "dt_s": float(self.dt), "t_end_s": float(self.t_end),
            "output_interval_s": float(self.output_interval or self.dt),
            "scheme": self.scheme.name,
            "rho_inf": float(self.scheme.rho_inf) if isinstance(self.scheme, GeneralizedAlpha)
            else None,
            "newton_tol": float(self.newton.tol),
            "max_newton_iterations": int(self.newton.max_iterations),
            "n_segments": int(self.system.cable.n_segments),
            **({} if self.inputs is None else {"inputs_deg": _inputs_deg(self.inputs)}),
            **({} if self.loop is None else {"controller": _loop_settings(self.loop)}),
        }


def _loop_settings(loop: Any) -> dict[str, Any]:
    """A closed loop's settings for a JSON summary (deg, s)."""
    p = loop.params
    out: dict[str, Any] = {"start_s": float(loop.start_time)}
    if isinstance(p, FuzzyParams):
        out.update(type="fuzzy", mode=p.mode, table=p.table, output_form=p.output_form)
    else:
        out.update(type="pid")
    out.update(delta_limit_deg=float(np.degrees(np.max(np.asarray(p.delta_max)))),
               rate_limit_deg_s=float(np.degrees(np.max(np.asarray(p.rate_limit)))),
               command=type(loop.commands).__name__)
    return out


def _inputs_deg(inputs: Any) -> Any:
    """Inputs in degrees for a JSON summary: a list, or {times_s, values_deg}."""
    if isinstance(inputs, Schedule):
        return {"times_s": np.asarray(inputs.times, dtype=float).tolist(),
                "values_deg": np.degrees(np.asarray(inputs.values, dtype=float)).tolist(),
                "interpolation": inputs.shape}
    return np.degrees(np.asarray(inputs, dtype=float)).tolist()


def make_scheme(name: str, rho_inf: float | None = None, *, field: str = "simulation.scheme",
                rho_field: str = "simulation.rho_inf") -> Scheme:
    """The time scheme called ``name`` ("box" or "generalized_alpha").

    Args:
        name: scheme name.
        rho_inf: spectral radius at infinite frequency for generalized-alpha, in
            [0, 1] (None: the default of :class:`~towjax.schemes.GeneralizedAlpha`);
            must be None for the box scheme.
        field, rho_field: names of the two settings in error messages.
    """
    if name == "box":
        if rho_inf is not None:
            raise ConfigError(rho_field, rho_inf, 'applies only to scheme = "generalized_alpha"')
        return BoxScheme()
    if name == "generalized_alpha":
        if rho_inf is None:
            return GeneralizedAlpha()
        if isinstance(rho_inf, bool) or not isinstance(rho_inf, int | float) \
                or not math.isfinite(rho_inf) or not 0.0 <= rho_inf <= 1.0:
            raise ConfigError(rho_field, rho_inf, "must be a number in [0, 1]")
        return GeneralizedAlpha(rho_inf=float(rho_inf))
    raise ConfigError(field, name, 'must be "box" or "generalized_alpha"')
