"""Demonstration 1: tune the fuzzy controller's gains by gradients through whole runs.

From the preset gains, the smooth controller's six scaling gains (K_E, K_D, K_U of
the depth and the pitch loop) are tuned by L-BFGS on log-gains (positive by
construction, scale-free steps) for the objective

    J = (depth RMS / target_rms)^2 + (smooth max |pitch| / target_pitch)^2
        + w_limit * (excess of |delta| over limit - margin)^2

over the metrics window (t >= 400 s in the paper), each evaluation one whole
closed-loop run (15,000 steps) and its gradient by reverse mode through the scan
(implicit differentiation of every Newton solve). The tuned gains are then
evaluated in the paper-exact controller (``Scenario.evaluate``), whose metrics are
what the summary reports.

Run it with ``towjax tune examples/paper.toml --out DIR``.
"""

import dataclasses
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from towjax import metrics
from towjax.controller import gains_to_config_units
from towjax.steady import steady_state
from tuning import paths
from tuning.optimizers import lbfgs, print_progress
from tuning.scenario import Scenario

#: The tuned leaves of :class:`towjax.controller.FuzzyParams` (the config's gains).
GAIN_PATHS = ("depth.K_E", "depth.K_D", "depth.K_U", "pitch.K_E", "pitch.K_D", "pitch.K_U")


@dataclasses.dataclass(frozen=True)
class Targets:
    """Requirements over the metrics window: depth RMS error (m), max |pitch| (rad), and
    the deflection limit (rad) the surfaces must keep clear of by ``limit_margin``."""

    depth_rms: float = 0.1
    pitch_max: float = math.radians(0.25)
    limit: float = math.radians(25.0)
    limit_margin: float = math.radians(2.0)
    limit_weight: float = 1e4


def tracking_objective(traj, targets: Targets, t_from: float) -> jax.Array:
    """J of the module docstring for one trajectory (dimensionless, 2 at the targets)."""
    w = metrics.window(traj, t_from)
    pitch_max = metrics.smooth_max_abs(traj.pitch / targets.pitch_max, w, 50.0)
    return ((metrics.depth_rms(traj, t_from) / targets.depth_rms) ** 2 + pitch_max**2
            + targets.limit_weight * metrics.limit_penalty(traj, targets.limit,
                                                           targets.limit_margin, t_from))


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Gains before/after (config units are derived by :func:`gains_for_config`), the loss
    history and the optimiser's result, with the wall time in s."""

    before: dict
    after: dict
    loss_history: np.ndarray
    result: object
    wall_s: float


def _to_u(x: dict) -> dict:
    return {k: jnp.log(v) for k, v in x.items()}


def _from_u(u: dict) -> dict:
    return {k: jnp.exp(v) for k, v in u.items()}


def tune_controller(scenario: Scenario, *, targets: Targets | None = None,
                    gain_paths: Sequence[str] = GAIN_PATHS, maxiter: int = 15,
                    progress: bool = True) -> TuneResult:
    """Tune the smooth controller's gains on ``scenario`` (its loop in smooth mode)."""
    targets = Targets() if targets is None else targets
    smooth = scenario.with_controller_mode("smooth")
    params0 = smooth.loop.params
    x0 = paths.select(params0, gain_paths)
    initial = steady_state(smooth.system, scheme=smooth.scheme, inputs=smooth.inputs)

    def loss(u):  # the steady state does not depend on the gains: solved once
        traj = smooth.trajectory(params=paths.assign(params0, _from_u(u)), initial=initial)
        return tracking_objective(traj, targets, smooth.t_from)

    t0 = time.perf_counter()
    res = lbfgs(loss, _to_u(x0), maxiter=maxiter, progress=print_progress if progress else None)
    wall = time.perf_counter() - t0
    hist = np.asarray(res.history.loss)
    return TuneResult(before={k: float(v) for k, v in x0.items()},
                      after={k: float(v) for k, v in _from_u(res.params).items()},
                      loss_history=hist[np.isfinite(hist)], result=res, wall_s=wall)


def apply_gains(params, gains: dict):
    """Controller parameters with ``gains`` ({path: value}) written in."""
    return paths.assign(params, {k: jnp.asarray(v) for k, v in gains.items()})


def gains_for_config(gains: dict) -> dict:
    """``[controller]`` keys (depth_gains, pitch_gains) in the config's units."""
    d, p = gains_to_config_units([float(gains[f"depth.{k}"]) for k in ("K_E", "K_D", "K_U")],
                                 [float(gains[f"pitch.{k}"]) for k in ("K_E", "K_D", "K_U")])
    return {"depth_gains": d, "pitch_gains": p}
