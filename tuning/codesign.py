"""Demonstration 2: co-design of the controller gains and the main wing.

Minimise the main wing's planform area (chord x span) subject to the paper's
tracking requirement (depth RMS error <= 0.5 m, |pitch| <= 1 deg over the
metrics window, surfaces clear of their limits), tuning the six controller gains
together with the main wing's chord and span. For every candidate wing the trim
deflections that hold the commanded initial depth level are solved inside the
objective (:func:`towjax.trim.trim`, differentiated implicitly), then the
closed-loop run starts from that wing's own steady state; the requirement enters
as a quadratic penalty on the relative excess of each metric over its bound:

    J = A / A0 + mu * sum_k max(m_k / bound_k - 1 + margin, 0)^2 + limit penalty,

over the depth RMS error, the smoothed max |pitch| and the RMS deflection rate (a
bound of 1 deg/s: far above the rates of tracking itself, 0.03-0.3 deg/s for wings of
100-55 % of the preset's area, far below a limit cycle at the 10 deg/s rate limit).
The rate enters as a bound, not as a cost: a smaller wing needs larger and faster
deflections for the same manoeuvre, and a cost on the rate would trade wing area
against them (docs/design-studies.md).

L-BFGS on log-variables (:func:`codesign`). ``towjax tune --demo codesign`` then takes
three more steps (docs/design-studies.md, "Co-design"): the gains re-tuned alone for the
wing found (:func:`retune`; the joint search moves the wing far more than the gains),
the wing's scale sized on the paper-exact controller with those gains
(:func:`size_wing`: the smooth controller is a conservative model of the exact one at a
wing's limit of authority), and the check that the requirement is active: the wing 5 %
smaller, re-tuned, fails it (:func:`smaller_wing_check`). Start from tuned gains
(``examples/paper_tuned.toml``): from the paper's, the joint search spends its budget on
them.
"""

import dataclasses
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from towjax import metrics
from towjax.errors import ConfigError, TowjaxError
from towjax.trim import trim
from tuning import paths
from tuning.controller_tuning import (
    GAIN_BOUNDS,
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
    rate_rms: float = math.radians(1.0)  # bound on the RMS deflection rate (chatter)
    rate_weight: float = 1.0  # of the chatter term when gains are re-tuned (Targets)

    def met(self, report: dict) -> bool:
        """Whether a :func:`towjax.paper.paper_metrics` report meets the requirement."""
        return (report["depth_rms_error_m"] <= self.depth_rms
                and report["pitch_max_abs_deg"] <= math.degrees(self.pitch_max)
                and report["time_at_deflection_limit_frac"] == 0.0)


def part(values: dict, kind: str) -> dict:
    """The ``kind`` ("gain" or "wing") entries of a co-design's ``values``
    ({"gain:<path>"/"wing:<path>": value}), keyed by their paths."""
    prefix = kind + ":"
    return {k[len(prefix):]: v for k, v in values.items() if k.startswith(prefix)}


def wing_area(system) -> jax.Array:
    """Planform area of the main wing (fins[0]), m^2."""
    fin = system.terminal.fins[0]
    return fin.chord * fin.span


def requirement_penalty(traj, requirement: Requirement, t_from: float) -> jax.Array:
    """The requirement's penalty in the co-design objective (module docstring): ``weight``
    times the squared relative excess of the depth RMS error, the smoothed max |pitch|
    and the RMS deflection rate over ``1 - margin`` of their bounds, plus the penalty of
    deflections within ``limit_margin`` of the limit; zero while all are inside."""
    req = requirement
    w = metrics.window(traj, t_from)
    rms = metrics.depth_rms(traj, t_from) / req.depth_rms
    pitch = metrics.smooth_max_abs(traj.pitch / req.pitch_max, w, 50.0)
    rate = jnp.sqrt(metrics.control_rate(traj, t_from) + 1e-30) / req.rate_rms
    excess = sum(jnp.maximum(m - 1.0 + req.margin, 0.0) ** 2 for m in (rms, pitch, rate))
    limit = metrics.limit_penalty(traj, req.limit, req.limit_margin, t_from)
    return req.weight * excess + 1e4 * limit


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
        g = space.to_u(part(x, "gain"))
        return {**{"gain:" + k: v for k, v in g.items()},
                **{k: jnp.log(v) for k, v in x.items() if k.startswith("wing:")}}

    def from_u(u):
        g = space.from_u(part(u, "gain"))
        return {**{"gain:" + k: v for k, v in g.items()},
                **{k: jnp.exp(v) for k, v in u.items() if k.startswith("wing:")}}

    def split(u):
        x = from_u(u)
        gains = part(x, "gain")
        wing = part(x, "wing")
        return paths.assign(params0, gains), paths.assign(system0, wing)

    def run(u):
        params, system = split(u)
        deflections = trim(system, depth0, 0.0, guess)[0] if retrim else guess
        return (sc.trajectory(system, params, inputs=deflections, forward_mode=False), system,
                deflections)

    def loss(u):
        traj, system, _ = run(u)
        return wing_area(system) / area0 + requirement_penalty(traj, req, sc.t_from)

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
    gains = part(values, "gain")
    wing = part(values, "wing")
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


def _requirement_targets(req: Requirement) -> Targets:
    return Targets(depth_rms=req.depth_rms, pitch_max=req.pitch_max, rate_rms=req.rate_rms,
                   rate_weight=req.rate_weight)


def exact_report(scenario: Scenario, values: dict, gains: dict | None = None) -> dict:
    """The paper-exact run's report (:meth:`Scenario.evaluate`) of ``values`` (re-trimmed),
    with ``gains`` ({path: value}) in place of the co-design's when given."""
    exact = designed(scenario.with_controller_mode("exact"), values)
    params = exact.loop.params if gains is None else paths.assign(
        exact.loop.params, {k: jnp.asarray(v) for k, v in gains.items()})
    return exact.evaluate(params=params)[2]


def retune(scenario: Scenario, values: dict, *, requirement: Requirement | None = None,
           maxiter: int = 15, progress: bool = True) -> tuple[dict, object]:
    """``values`` of a co-design with the gains re-tuned for its wing (re-trimmed): the
    gains alone, from the co-designed ones, for the best tracking against the
    requirement's bounds (:func:`tuning.controller_tuning.tune_controller`, targets at
    the bounds). The joint L-BFGS moves the wing much more than the gains (they are
    badly scaled against each other), so a gains-only stage at the final wing finds
    the controller that wing can have. Returns (values, the TuneResult)."""
    req = Requirement() if requirement is None else requirement
    tuned = tune_controller(designed(scenario, values), targets=_requirement_targets(req),
                            maxiter=maxiter, progress=progress)
    gains = {"gain:" + k: float(v) for k, v in tuned.after.items()}
    return {**values, **gains}, tuned


def size_wing(scenario: Scenario, values: dict, *, requirement: Requirement | None = None,
              shrink: float = 0.97, rtol: float = 0.005, max_steps: int = 20,
              progress: bool = True) -> dict:
    """The smallest scale of a designed wing for which the paper-exact controller meets
    the requirement (:meth:`Requirement.met`), with the aspect ratio and the gains of
    ``values`` held and every scaled wing re-trimmed: the area factor is multiplied by
    ``shrink`` until a run fails (or divided, when ``values`` itself fails, until one
    meets), then bisected to ``rtol``. The smooth controller the gradients go through
    is a conservative model of the exact one near the wing's limit of authority (its
    depth error there is ~1.6x the exact one's: docs/design-studies.md), so this final
    step sizes the wing on the controller that flies. A wing that cannot be trimmed
    (:class:`~towjax.errors.ConvergenceError`) or whose run fails counts as failing.

    Returns {factor (of ``values``' area), met (at factor), area_m2, report (at
    factor), evaluations: [{factor, met, depth_rms_error_m, pitch_max_abs_deg,
    time_at_deflection_limit_frac}]}."""
    req = Requirement() if requirement is None else requirement
    for name, value, ok, rule in (
            ("shrink", shrink, 0.0 < shrink < 1.0, "must be between 0 and 1 (exclusive)"),
            ("rtol", rtol, rtol > 0.0, "must be > 0"),
            ("max_steps", max_steps, int(max_steps) >= 1, "must be an integer >= 1")):
        if not ok:
            raise ConfigError(name, value, rule)
    evaluations = []
    reports: dict = {}

    def meets(f: float) -> bool:
        try:
            report = exact_report(scenario, scaled_wing(scenario, values, f))
        except TowjaxError as e:  # no trim, or a failed run: the wing does not meet it
            report = {"error": str(e)}
        ok = "error" not in report and req.met(report)
        reports[f] = report
        evaluations.append(dict(factor=f, met=ok, **{k: report.get(k) for k in (
            "depth_rms_error_m", "pitch_max_abs_deg", "time_at_deflection_limit_frac")}))
        if progress:
            print(f"size: area factor {f:.4f} " + ("meets" if ok else "fails")
                  + ("" if "error" in report else
                     f" (depth RMS {report['depth_rms_error_m']:.3f} m, max |pitch| "
                     f"{report['pitch_max_abs_deg']:.3f} deg)"), flush=True)
        return ok

    good, bad = None, None
    f = 1.0
    if meets(f):
        good = f
        for _ in range(max_steps):
            f *= shrink
            if not meets(f):
                bad = f
                break
            good = f
    else:
        bad = f
        for _ in range(max_steps):
            f /= shrink
            if meets(f):
                good = f
                break
            bad = f
    if good is not None and bad is not None:
        while good / bad - 1.0 > rtol:
            mid = math.sqrt(good * bad)
            if meets(mid):
                good = mid
            else:
                bad = mid
    factor = good if good is not None else bad
    area = float(wing_area(designed(scenario, scaled_wing(scenario, values, factor),
                                    retrim=False).system))
    return dict(factor=factor, met=good is not None, area_m2=area, report=reports[factor],
                evaluations=evaluations)


def smaller_wing_check(scenario: Scenario, values: dict, *, factor: float = 0.95,
                       requirement: Requirement | None = None, maxiter: int = 15,
                       progress: bool = True, scan: bool = True) -> dict:
    """Whether the requirement is active at a co-designed wing: the wing with ``factor``
    of its area (re-trimmed), its gains re-tuned from the co-designed ones for the best
    tracking against the requirement's bounds
    (:func:`tuning.controller_tuning.tune_controller` with targets at the bounds), then
    the paper-exact run; with ``scan``, also the 27 depth-gain sets around the re-tuned
    ones (:func:`depth_gain_scan`: evidence that needs no gradient, which can overflow
    at a wing's limit of authority). Returns the area, the gains, the optimiser's stop,
    the exact report, the scan and whether the wing meets the requirement (``met``: with
    the re-tuned gains or any of the scan's): False shows that the requirement limits
    the wing."""
    req = Requirement() if requirement is None else requirement
    smaller = scaled_wing(scenario, values, factor)
    retuned, tuned = retune(scenario, smaller, requirement=req, maxiter=maxiter,
                            progress=progress)
    report = exact_report(scenario, retuned)
    sc = designed(scenario, smaller)
    gain_scan = depth_gain_scan(scenario, retuned, requirement=req) if scan else None
    return dict(factor=factor, area_m2=float(wing_area(sc.system)), gains=tuned.after,
                trim_deg=np.degrees(np.asarray(sc.inputs)).tolist(),
                stop_reason=tuned.result.message, iterations=tuned.iterations,
                report=report, met=req.met(report) or bool(gain_scan and gain_scan["n_met"]),
                depth_gain_scan=gain_scan)


def depth_gain_scan(scenario: Scenario, values: dict, *, requirement: Requirement | None = None,
                    factors: Sequence[float] = (0.5, 1.0, 2.0)) -> dict:
    """Paper-exact runs of ``values``' wing (re-trimmed) with the depth loop's three gains
    (K_E, K_D, K_U) each multiplied by every one of ``factors`` (clipped to
    :data:`tuning.controller_tuning.GAIN_BOUNDS`; the pitch gains held): whether any
    nearby gain set meets the requirement, a check that needs no gradient (near a
    wing's limit of authority the closed loop's sensitivity, and the gradient, can
    overflow). Returns {runs, n_met, best: {gains, depth_rms_error_m,
    pitch_max_abs_deg}}."""
    req = Requirement() if requirement is None else requirement
    keys = ("depth.K_E", "depth.K_D", "depth.K_U")
    base = part(values, "gain")
    exact = designed(scenario.with_controller_mode("exact"), values)
    if not all(k in base for k in keys):
        base.update({k: float(v) for k, v in paths.select(exact.loop.params, keys).items()})
    runs, best = 0, None
    n_met = 0
    for fe in factors:
        for fd in factors:
            for fu in factors:
                gains = dict(base)
                for k, f in zip(keys, (fe, fd, fu), strict=True):
                    lo, hi = GAIN_BOUNDS.get(k, (0.0, math.inf))
                    gains[k] = min(max(base[k] * f, lo), hi)
                params = paths.assign(exact.loop.params,
                                      {k: jnp.asarray(v) for k, v in gains.items()})
                try:
                    report = exact.evaluate(params=params)[2]
                except TowjaxError:
                    continue
                runs += 1
                n_met += int(req.met(report))
                if best is None or report["depth_rms_error_m"] < best["depth_rms_error_m"]:
                    best = dict(gains=gains, depth_rms_error_m=report["depth_rms_error_m"],
                                pitch_max_abs_deg=report["pitch_max_abs_deg"])
    return dict(runs=runs, n_met=n_met, best=best)
