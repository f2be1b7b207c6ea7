"""Demonstration 1: tune the fuzzy controller's gains by gradients through whole runs.

From the preset gains, the smooth controller's six scaling gains (K_E, K_D, K_U of
the depth and the pitch loop) are tuned by L-BFGS for the objective

    J = (depth RMS / target_rms)^2 + (smooth max |pitch| / target_pitch)^2
        + w_limit * (excess of |delta| over limit - margin)^2
        + w_rate * (RMS deflection rate / rate_rms)^2

over the metrics window (t >= 400 s in the paper), each evaluation one whole
closed-loop run (15,000 steps) and its gradient by reverse mode through the scan
(implicit differentiation of every Newton solve). The tuned gains are then
evaluated in the paper-exact controller (``Scenario.evaluate``), whose metrics are
what the summary reports.

What keeps the objective well conditioned (``docs/design-studies.md``, sections 5
and 6): the output gains K_U are bounded per grade and the error gains K_E per unit
of error (:data:`GAIN_BOUNDS`, exact through :class:`GainSpace`; the other gains are
tuned as logarithms), since large output gains make the loop chatter (the exact
controller in steps of K_U, the smooth one with an exponentially growing tangent) and
an unbounded K_E lets the search run on into a rough objective; the last term of J
(the chatter term) keeps the search away from chatter that the bounds alone do not
exclude. A continuation in the smoothing temperature (``smoothing=(0.2, 0.05)``) is
available; on the paper scenario it does not help (section 6).

Run it with ``towjax tune examples/paper.toml --out DIR``.
"""

import dataclasses
import math
import time
import warnings
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from towjax import metrics
from towjax.controller import gains_to_config_units, integral_gains_to_config_units
from towjax.errors import ConfigError
from towjax.steady import steady_state
from tuning import paths
from tuning.bounds import Interval
from tuning.optimizers import lbfgs, print_progress
from tuning.scenario import Scenario

#: The tuned leaves of :class:`towjax.controller.FuzzyParams` (the config's gains).
GAIN_PATHS = ("depth.K_E", "depth.K_D", "depth.K_U", "pitch.K_E", "pitch.K_D", "pitch.K_U")
#: The integral gains of the positional form (:class:`towjax.controller.FuzzyLoop`).
INTEGRAL_PATHS = ("depth.K_I", "pitch.K_I")


@dataclasses.dataclass(frozen=True)
class Targets:
    """Requirements over the metrics window: depth RMS error (m), max |pitch| (rad), the
    deflection limit (rad) the surfaces must keep clear of by ``limit_margin``, and the
    RMS deflection rate ``rate_rms`` (rad/s, both surfaces together) that the chatter
    term ``rate_weight (RMS rate / rate_rms)^2`` measures against (0 switches it off).

    The chatter term keeps the search out of the region where the loop chatters: on
    the paper scenario the smooth controller's main wing moves at an RMS rate of
    0.03 deg/s at the preset gains and at 0.4 and 2.6 deg/s with both output gains
    doubled and quadrupled, where the reverse gradient explodes
    (``docs/design-studies.md``, sections 5 and 6); tracking the paper's command needs
    about 0.1 deg/s.
    """

    depth_rms: float = 0.1
    pitch_max: float = math.radians(0.25)
    limit: float = math.radians(25.0)
    limit_margin: float = math.radians(2.0)
    limit_weight: float = 1e4
    rate_rms: float = math.radians(0.2)
    rate_weight: float = 1.0


def tracking_objective(traj, targets: Targets, t_from: float) -> jax.Array:
    """J of the module docstring for one trajectory (dimensionless, 2 at the targets)."""
    w = metrics.window(traj, t_from)
    pitch_max = metrics.smooth_max_abs(traj.pitch / targets.pitch_max, w, 50.0)
    chatter = targets.rate_weight * metrics.control_rate(traj, t_from) / targets.rate_rms**2
    return ((metrics.depth_rms(traj, t_from) / targets.depth_rms) ** 2 + pitch_max**2
            + targets.limit_weight * metrics.limit_penalty(traj, targets.limit,
                                                           targets.limit_margin, t_from)
            + chatter)


#: Default bounds of the positional form's gains, (lower, upper) per path, in the
#: gains' units (K_E per m or per rad, K_U rad per grade):
#:
#: - the output gains K_U: the exact controller's output moves in steps of K_U times
#:   its quantised surface's steps, so K_U sets the size of its chatter: on the paper
#:   scenario its max |pitch| grows with the depth loop's K_U (0.38, 0.50 and 0.57 deg
#:   at 0.75, 1 and 1.5 deg/grade), and at twice the preset K_U the smooth controller
#:   chatters (its tail at the rate limit) and the reverse gradient explodes
#:   (``docs/design-studies.md``, sections 5 and 6). Upper bounds 0.9 deg/grade
#:   (depth: 0.9x the preset) and 0.3 deg/grade (pitch: 1.5x);
#: - the error gains K_E: tracking improves with K_E at a bounded K_U without an
#:   optimum of its own, until the objective turns rough (the smooth controller's
#:   features shrink as 1/K_E in the error) and line searches fail. Upper bounds at a
#:   resolution of 2 cm (depth: 50 grades/m) and 0.1 deg (pitch: 10 grades/deg) per
#:   grade, the scale of a depth and an attitude sensor's noise.
GAIN_BOUNDS: dict[str, tuple[float, float]] = {
    "depth.K_E": (0.5, 50.0),
    "depth.K_U": (math.radians(0.05), math.radians(0.9)),
    "pitch.K_E": (0.3 / math.radians(1.0), 10.0 / math.radians(1.0)),
    "pitch.K_U": (math.radians(0.01), math.radians(0.3)),
}

#: How far inside its bounds a gain that starts outside them is moved (a fraction of
#: the log-width of the interval).
START_INSIDE = 0.05
#: A start closer than this (a fraction of the log-width) to a bound counts as on it:
#: the bounded map's derivative there is below ~1 % of its largest, so such a start
#: would hardly move. Starts further inside (tuned gains, say) are kept as they are.
START_EDGE = 0.01


@dataclasses.dataclass(frozen=True)
class GainSpace:
    """The optimiser's variables for positive gains: ``u = log(gain)``, and for a gain
    with bounds ``(lo, hi)`` the logit of ``log(gain)`` within ``(log lo, log hi)``
    (:class:`tuning.bounds.Interval`), so the bound holds exactly and is approached
    only asymptotically.

    Attributes:
        bounds: ``((path, lo, hi), ...)``, in the gain's units (e.g. rad per grade);
            hashable, so a space can be a static argument of ``jax.jit``.
    """

    bounds: tuple = ()

    @classmethod
    def from_dict(cls, bounds: dict) -> "GainSpace":
        """From ``{path: (lo, hi)}``."""
        return cls(tuple((k, float(lo), float(hi)) for k, (lo, hi) in bounds.items()))

    def _interval(self, path: str) -> Interval | None:
        for k, lo, hi in self.bounds:
            if k == path:
                return Interval(math.log(lo), math.log(hi))
        return None

    def start(self, gains: dict) -> dict:
        """The starting gains, each bounded one that is outside its bounds or on one
        (within :data:`START_EDGE` of the interval's log-width) moved inside, to
        :data:`START_INSIDE` of the log-width from that end, with a warning naming it;
        the others unchanged. ``ConfigError`` for bounds that are not 0 < lo < hi."""
        out = dict(gains)
        for path, lo, hi in self.bounds:
            if not 0.0 < lo < hi:
                raise ConfigError(f"bounds[{path!r}]", (lo, hi), "must be 0 < lo < hi")
            if path not in gains:
                continue
            v = float(gains[path])
            width = math.log(hi / lo)
            edge_lo, edge_hi = lo * math.exp(START_EDGE * width), hi * math.exp(-START_EDGE * width)
            if not edge_lo < v < edge_hi:
                inner = START_INSIDE * width
                moved = min(max(v, lo * math.exp(inner)), hi * math.exp(-inner))
                warnings.warn(f"{path} = {v:.6g} starts outside or on its bounds "
                              f"({lo:.6g}, {hi:.6g}) (tuning.controller_tuning.GAIN_BOUNDS): "
                              f"starting from {moved:.6g}", stacklevel=3)
                out[path] = jnp.asarray(moved)
        return out

    def to_u(self, gains: dict) -> dict:
        """Gains ({path: value > 0}) -> unconstrained variables."""
        u = {}
        for k, v in gains.items():
            iv = self._interval(k)
            u[k] = jnp.log(v) if iv is None else iv.inverse(jnp.log(v))
        return u

    def from_u(self, u: dict) -> dict:
        """Unconstrained variables -> gains (the inverse of :meth:`to_u`)."""
        gains = {}
        for k, v in u.items():
            iv = self._interval(k)
            gains[k] = jnp.exp(v if iv is None else iv.forward(v))
        return gains


def default_bounds(params) -> dict:
    """:data:`GAIN_BOUNDS` for the positional output form, none for the incremental
    form (its K_U is a rate gain, rad/s per grade)."""
    return dict(GAIN_BOUNDS) if params.output_form == "positional" else {}


def with_smoothing(params, smoothing):
    """The controller parameters with the smooth mode's temperature ``smoothing``."""
    return dataclasses.replace(params, smoothing=jnp.asarray(smoothing, dtype=float))


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Gains before/after (config units are derived by :func:`gains_for_config`), the loss
    history (every stage's iterations, in order), the optimiser's result of the last
    stage, the temperatures of the stages, the iterations in all, the wall time, s, and
    the objective's evaluations in all: ``n_values`` forward runs, ``n_gradients`` of them
    with a reverse pass (:class:`tuning.History`)."""

    before: dict
    after: dict
    loss_history: np.ndarray
    result: object
    wall_s: float
    smoothing: tuple = ()
    iterations: int = 0
    bounds: dict = dataclasses.field(default_factory=dict)
    n_values: int = 0
    n_gradients: int = 0


def tune_controller(scenario: Scenario, *, targets: Targets | None = None,
                    gain_paths: Sequence[str] | None = None, maxiter: int = 15,
                    bounds: dict | None = None, smoothing: Sequence[float] | None = None,
                    gtol: float = 1e-6, ftol: float = 1e-5, xtol: float = 1e-5,
                    progress: bool = True) -> TuneResult:
    """Tune the smooth controller's gains on ``scenario`` (its loop in smooth mode).

    Args:
        scenario: the closed-loop run.
        targets: the objective's targets (default :class:`Targets`).
        gain_paths: the tuned gains (default :func:`gain_paths_for`: the six scaling
            gains, and the integral gains when the controller has them).
        maxiter: L-BFGS iterations per stage.
        bounds: ``{path: (lo, hi)}`` of bounded gains (default :func:`default_bounds`:
            the output gains of the positional form); ``{}`` for none.
        smoothing: temperatures (grades) of a continuation: one L-BFGS run per entry,
            each from the previous one's result, all with one compiled program (the
            temperature is data). None: the scenario's own temperature only.
        gtol, ftol, xtol: L-BFGS's convergence tests (:func:`tuning.lbfgs`) of every
            stage.
        progress: a live line per iteration.
    """
    targets = Targets() if targets is None else targets
    smooth = scenario.with_controller_mode("smooth")
    params0 = smooth.loop.params
    space = GainSpace.from_dict(default_bounds(params0) if bounds is None else bounds)
    gain_paths = gain_paths_for(params0) if gain_paths is None else tuple(gain_paths)
    x0 = space.start(paths.select(params0, gain_paths))
    stages = ((float(params0.smoothing),) if smoothing is None
              else tuple(float(t) for t in smoothing))
    if not stages or not all(math.isfinite(t) and t > 0 for t in stages):
        raise ConfigError("smoothing", stages, "must be one or more temperatures > 0, grades")
    initial = steady_state(smooth.system, scheme=smooth.scheme, inputs=smooth.inputs)

    def loss(u, tau):  # the steady state does not depend on the gains: solved once
        params = with_smoothing(paths.assign(params0, space.from_u(u)), tau)
        traj = smooth.trajectory(params=params, initial=initial, forward_mode=False)
        return tracking_objective(traj, targets, smooth.t_from)

    t0 = time.perf_counter()
    u, hist, n_it, res = space.to_u(x0), [], 0, None
    n_values = n_gradients = 0
    for tau in stages:
        if progress and len(stages) > 1:
            print(f"smoothing temperature {tau:g} grades", flush=True)
        res = lbfgs(loss, u, args=(jnp.asarray(tau),), maxiter=maxiter, gtol=gtol, ftol=ftol,
                    xtol=xtol, progress=print_progress if progress else None)
        u = res.params
        h = np.asarray(res.history.loss)
        hist.extend(h[np.isfinite(h)].tolist())
        n_it += int(res.history.n_iterations)
        n_values += int(res.history.n_values)
        n_gradients += int(res.history.n_gradients)
    wall = time.perf_counter() - t0
    return TuneResult(before={k: float(v) for k, v in x0.items()},
                      after={k: float(v) for k, v in space.from_u(u).items()},
                      loss_history=np.asarray(hist), result=res, wall_s=wall,
                      smoothing=stages, iterations=n_it,
                      bounds={k: [lo, hi] for k, lo, hi in space.bounds},
                      n_values=n_values, n_gradients=n_gradients)


def apply_gains(params, gains: dict):
    """Controller parameters with ``gains`` ({path: value}) written in."""
    return paths.assign(params, {k: jnp.asarray(v) for k, v in gains.items()})


def gains_for_config(gains: dict) -> dict:
    """``[controller]`` keys (depth_gains, pitch_gains, and integral_gains when ``gains``
    has the integral gains :data:`INTEGRAL_PATHS`) in the config's units."""
    d, p = gains_to_config_units([float(gains[f"depth.{k}"]) for k in ("K_E", "K_D", "K_U")],
                                 [float(gains[f"pitch.{k}"]) for k in ("K_E", "K_D", "K_U")])
    out = {"depth_gains": d, "pitch_gains": p}
    if all(k in gains for k in INTEGRAL_PATHS):
        out["integral_gains"] = integral_gains_to_config_units(
            [float(gains[k]) for k in INTEGRAL_PATHS])
    return out


def gain_paths_for(params) -> tuple[str, ...]:
    """The gains to tune of a fuzzy controller: :data:`GAIN_PATHS`, and the integral
    gains :data:`INTEGRAL_PATHS` too when both are > 0 (positional form with integral
    action; tuned as logarithms, so a zero gain stays off)."""
    ki = [float(paths.select(params, (k,))[k]) for k in INTEGRAL_PATHS]
    return GAIN_PATHS + (INTEGRAL_PATHS if all(v > 0 for v in ki) else ())
