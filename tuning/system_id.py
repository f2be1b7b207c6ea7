"""Demonstration 3: system identification by Gauss-Newton on the simulator.

Synthetic "measurements" (depth, pitch and top tension, with Gaussian noise) are
generated from the paper preset with a perturbed cable normal-drag coefficient
Cdn and vehicle displaced volume V, during an open-loop manoeuvre of the main wing
(steps 7 -> 9 -> 5 deg: it excites depth, pitch and tension). Both parameters
are then recovered by Levenberg-Marquardt (:func:`tuning.gauss_newton`) on the
whitened residuals of the simulated outputs, the Jacobian by forward mode through
the whole run (2 parameters: 2 tangents; each Newton solve differentiated
implicitly, the steady state moving with the parameters). Parameters are
relative log-factors, x = log(p / p_nominal).

Run ``towjax tune CONFIG --demo sysid --out DIR``.
"""

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from towjax import presets
from towjax.problem import Problem, solve
from towjax.schedules import Schedule
from towjax.system import TowSystem
from towjax.trajectory import Trajectory
from tuning import paths
from tuning.least_squares import gauss_newton
from tuning.optimizers import print_progress

#: The identified leaves and their meaning.
ID_PATHS = ("cable.Cdn", "terminal.volume")
#: Measurement noise (standard deviations): depth m, pitch rad, top tension N.
NOISE = dict(depth=0.05, pitch=np.radians(0.02), tension=20.0)


@dataclasses.dataclass(frozen=True)
class Experiment:
    """The identification run: open loop, main wing stepped 7 -> 9 -> 5 deg."""

    n_segments: int = 20
    t_end: float = 600.0
    dt: float = 0.1
    output_interval: float = 1.0

    def inputs(self) -> Schedule:
        d = presets.PAPER_DEFLECTIONS  # deg
        knots = [0.0, 100.0, 110.0, 300.0, 320.0]
        main = [d[0], d[0], d[0] + 2.0, d[0] + 2.0, d[0] - 2.0]  # deg
        return Schedule(times=jnp.asarray(knots),
                        values=jnp.deg2rad(jnp.stack([jnp.asarray(main),
                                                      jnp.full(5, float(d[1]))], axis=1)))

    def run(self, system: TowSystem) -> Trajectory:
        return solve(Problem(system, self.dt, self.t_end, self.output_interval, self.inputs(),
                             steady_passes=1), throw=False)


def outputs(traj: Trajectory) -> jax.Array:
    """Whitened outputs (n+1, 3): depth, pitch, top tension over their noise levels."""
    return jnp.stack([traj.depth / NOISE["depth"], traj.pitch / NOISE["pitch"],
                      traj.top_tension / NOISE["tension"]], axis=1)


def synthetic_measurements(experiment: Experiment, truth: dict, key: jax.Array) -> jax.Array:
    """Whitened noisy measurements of the system with ``truth`` ({path: value})."""
    system = paths.assign(presets.paper(experiment.n_segments), truth)
    clean = jax.jit(lambda s: outputs(experiment.run(s)))(system)
    return clean + jax.random.normal(key, clean.shape)


def identify(experiment: Experiment, measured: jax.Array, *, maxiter: int = 10,
             progress: bool = True):
    """LM fit of Cdn and V (relative log-factors from the nominal preset)."""
    base = presets.paper(experiment.n_segments)
    nominal = paths.select(base, ID_PATHS)

    def residual(x):
        values = {k: nominal[k] * jnp.exp(x[i]) for i, k in enumerate(ID_PATHS)}
        return (outputs(experiment.run(paths.assign(base, values))) - measured).ravel()

    res = gauss_newton(residual, jnp.zeros(len(ID_PATHS)), maxiter=maxiter, jacobian="fwd",
                       progress=print_progress if progress else None)
    est = {k: float(nominal[k] * np.exp(float(res.params[i]))) for i, k in enumerate(ID_PATHS)}
    rel_sd = {k: float(np.sqrt(res.covariance[i, i])) for i, k in enumerate(ID_PATHS)}
    return est, rel_sd, res


def demo(out: Path | None = None, *, perturbation: dict | None = None, seed: int = 0,
         experiment: Experiment | None = None, maxiter: int = 10, progress: bool = True) -> dict:
    """Perturb Cdn (+10 %) and V (-1 %), measure, identify; returns the summary dict."""
    experiment = Experiment() if experiment is None else experiment
    perturbation = {"cable.Cdn": 1.10, "terminal.volume": 0.99} if perturbation is None \
        else perturbation
    nominal = paths.select(presets.paper(experiment.n_segments), ID_PATHS)
    truth = {k: nominal[k] * perturbation[k] for k in ID_PATHS}
    t0 = time.perf_counter()
    measured = synthetic_measurements(experiment, truth, jax.random.PRNGKey(seed))
    est, rel_sd, res = identify(experiment, measured, maxiter=maxiter, progress=progress)
    summary = {
        "parameters": list(ID_PATHS),
        "nominal": {k: float(v) for k, v in nominal.items()},
        "truth": {k: float(v) for k, v in truth.items()},
        "estimate": est,
        "relative_error": {k: est[k] / float(truth[k]) - 1.0 for k in ID_PATHS},
        "relative_std": rel_sd,
        "noise": {k: float(v) for k, v in NOISE.items()},
        "iterations": int(res.history.n_iterations),
        "stop_reason": res.message, "skipped_iterations": 0,
        "final_cost": float(res.loss),
        "n_residuals": int(np.asarray(res.residual).size),
        "wall_s": time.perf_counter() - t0,
        "experiment": dataclasses.asdict(experiment),
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
