"""Demonstration 2: co-design of the controller gains and the main wing.

Minimise the main wing's planform area (chord x span) subject to the paper's
tracking requirement (depth RMS error <= 0.5 m, |pitch| <= 1 deg over the
metrics window, surfaces clear of their limits), tuning the six controller gains
together with the main wing's chord and span. For every candidate wing the trim
deflections that hold the commanded initial depth level are solved inside the
objective (:func:`towjax.trim.trim`, differentiated implicitly), then the
closed-loop run starts from that wing's own steady state; the requirement enters
as a quadratic penalty on the relative excess of each metric over its bound:

    J = A / A0 + mu * sum_k max(m_k / bound_k - 1 + margin, 0)^2 + limit penalty.

L-BFGS on log-variables; the smallest wing found is then checked with the
paper-exact controller (:meth:`tuning.scenario.Scenario.evaluate`).
"""

import dataclasses
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from towjax import metrics
from towjax.trim import trim
from tuning import paths
from tuning.controller_tuning import (
    GAIN_PATHS,
    GainSpace,
    Targets,
    default_bounds,
    tune_controller,
)
from tuning.optimizers import lbfgs, print_progress
from tuning.scenario import Scenario

WING_PATHS = ("terminal.fins[0].chord", "terminal.fins[0].span")


@dataclasses.dataclass(frozen=True)
class Requirement:
    """The paper's tracking requirement and the penalty settings."""

    depth_rms: float = 0.5
    pitch_max: float = math.radians(1.0)
    margin: float = 0.05  # aim 5 % inside each bound
    weight: float = 100.0
    limit: float = math.radians(25.0)
    limit_margin: float = math.radians(2.0)
    rate_rms: float = math.radians(0.2)  # the chatter term of controller tuning's Targets
    rate_weight: float = 1.0

    def met(self, report: dict) -> bool:
        """Whether a :func:`towjax.paper.paper_metrics` report meets the requirement."""
        return (report["depth_rms_error_m"] <= self.depth_rms
                and report["pitch_max_abs_deg"] <= math.degrees(self.pitch_max)
                and report["time_at_deflection_limit_frac"] == 0.0)


def wing_area(system) -> jax.Array:
    """Planform area of the main wing (fins[0]), m^2."""
    fin = system.terminal.fins[0]
    return fin.chord * fin.span


@dataclasses.dataclass(frozen=True)
class CodesignResult:
    before: dict
    after: dict
    trim_deg: list
    area_before: float
    area_after: float
    loss_history: np.ndarray
    result: object
    wall_s: float


def codesign(scenario: Scenario, *, requirement: Requirement | None = None,
             maxiter: int = 20, progress: bool = True,
             gain_paths: Sequence[str] = GAIN_PATHS, retrim: bool = True,
             bounds: dict | None = None, gtol: float = 1e-6, ftol: float = 1e-5,
             xtol: float = 1e-5) -> CodesignResult:
    """Tune gains and main-wing chord/span on ``scenario`` (controller in smooth mode).

    ``retrim=False`` holds the scenario's trim deflections for every wing instead of
    re-trimming inside the objective (cheaper to compile; the controller then has to
    absorb the changed steady lift, which favours larger wings). ``bounds``: the
    gains' bounds (:func:`tuning.controller_tuning.default_bounds` when None); gtol,
    ftol, xtol: L-BFGS's convergence tests."""
    req = Requirement() if requirement is None else requirement
    sc = scenario.with_controller_mode("smooth")
    params0, system0 = sc.loop.params, sc.system
    depth0 = sc.loop.commands.at(jnp.zeros(()))[0]
    area0 = wing_area(system0)
    space = GainSpace.from_dict(default_bounds(params0) if bounds is None else bounds)
    gains0 = space.start(paths.select(params0, gain_paths))
    x0 = {**{"gain:" + k: v for k, v in gains0.items()},
          **{"wing:" + k: v for k, v in paths.select(system0, WING_PATHS).items()}}
    guess = jnp.asarray(sc.inputs)

    def to_u(x):
        g = space.to_u({k[5:]: v for k, v in x.items() if k.startswith("gain:")})
        return {**{"gain:" + k: v for k, v in g.items()},
                **{k: jnp.log(v) for k, v in x.items() if k.startswith("wing:")}}

    def from_u(u):
        g = space.from_u({k[5:]: v for k, v in u.items() if k.startswith("gain:")})
        return {**{"gain:" + k: v for k, v in g.items()},
                **{k: jnp.exp(v) for k, v in u.items() if k.startswith("wing:")}}

    def split(u):
        x = from_u(u)
        gains = {k[5:]: v for k, v in x.items() if k.startswith("gain:")}
        wing = {k[5:]: v for k, v in x.items() if k.startswith("wing:")}
        return paths.assign(params0, gains), paths.assign(system0, wing)

    def run(u):
        params, system = split(u)
        deflections = trim(system, depth0, 0.0, guess)[0] if retrim else guess
        return sc.trajectory(system, params, inputs=deflections), system, deflections

    def loss(u):
        traj, system, _ = run(u)
        w = metrics.window(traj, sc.t_from)
        rms = metrics.depth_rms(traj, sc.t_from) / req.depth_rms
        pitch = metrics.smooth_max_abs(traj.pitch / req.pitch_max, w, 50.0)
        excess = (jnp.maximum(rms - 1.0 + req.margin, 0.0) ** 2
                  + jnp.maximum(pitch - 1.0 + req.margin, 0.0) ** 2)
        limit = metrics.limit_penalty(traj, req.limit, req.limit_margin, sc.t_from)
        chatter = req.rate_weight * metrics.control_rate(traj, sc.t_from) / req.rate_rms**2
        return wing_area(system) / area0 + req.weight * excess + 1e4 * limit + chatter

    t0 = time.perf_counter()
    res = lbfgs(loss, to_u(x0), maxiter=maxiter, gtol=gtol, ftol=ftol, xtol=xtol,
                progress=print_progress if progress else None)
    wall = time.perf_counter() - t0
    _, system1 = split(res.params)
    trim1 = jax.jit(lambda s: trim(s, depth0, 0.0, guess)[0])(system1) if retrim else guess
    hist = np.asarray(res.history.loss)
    after = {k: float(v) for k, v in from_u(res.params).items()}
    return CodesignResult(before={k: float(v) for k, v in x0.items()}, after=after,
                          trim_deg=np.degrees(np.asarray(trim1)).tolist(),
                          area_before=float(area0), area_after=float(wing_area(system1)),
                          loss_history=hist[np.isfinite(hist)], result=res, wall_s=wall)


def designed(scenario: Scenario, values: dict, retrim: bool = True) -> Scenario:
    """``scenario`` with the co-designed gains and wing ({"gain:..."/"wing:...": value})
    written in, re-trimmed (Python edge: :func:`towjax.trim.trim`) unless ``retrim`` is
    False."""
    gains = {k[5:]: v for k, v in values.items() if k.startswith("gain:")}
    wing = {k[5:]: v for k, v in values.items() if k.startswith("wing:")}
    system = paths.assign(scenario.system, wing)
    params = paths.assign(scenario.loop.params, gains)
    depth0 = float(scenario.loop.commands.at(jnp.zeros(()))[0])
    d = (trim(system, depth0, 0.0, guess=jnp.asarray(scenario.inputs))[0] if retrim
         else scenario.inputs)
    return dataclasses.replace(scenario, system=system, inputs=d,
                               loop=dataclasses.replace(scenario.loop, params=params))


def scaled_wing(scenario: Scenario, values: dict, factor: float) -> dict:
    """``values`` of a co-design with the main wing's area scaled by ``factor`` (chord and
    span each by its square root, the aspect ratio kept)."""
    r = math.sqrt(factor)
    return {k: (v * r if k.startswith("wing:") else v) for k, v in values.items()}


def smaller_wing_check(scenario: Scenario, values: dict, *, factor: float = 0.95,
                       requirement: Requirement | None = None, maxiter: int = 15,
                       progress: bool = True) -> dict:
    """Whether the requirement is active at a co-designed wing: the wing with ``factor``
    of its area (re-trimmed), its gains re-tuned from the co-designed ones for the best
    tracking against the requirement's bounds
    (:func:`tuning.controller_tuning.tune_controller` with targets at the bounds), then
    the paper-exact run. Returns the area, the gains, the exact report and whether it
    meets the requirement (``met``): False shows that the requirement limits the
    wing."""
    req = Requirement() if requirement is None else requirement
    smaller = designed(scenario, scaled_wing(scenario, values, factor))
    tuned = tune_controller(smaller, targets=Targets(depth_rms=req.depth_rms,
                                                     pitch_max=req.pitch_max,
                                                     rate_rms=req.rate_rms,
                                                     rate_weight=req.rate_weight),
                            maxiter=maxiter, progress=progress)
    exact = smaller.with_controller_mode("exact")
    params = paths.assign(exact.loop.params, {k: jnp.asarray(v) for k, v in tuned.after.items()})
    _, _, report = exact.evaluate(params=params)
    return dict(factor=factor, area_m2=float(wing_area(smaller.system)), gains=tuned.after,
                trim_deg=np.degrees(np.asarray(smaller.inputs)).tolist(),
                stop_reason=tuned.result.message, iterations=tuned.iterations,
                report=report, met=req.met(report))
