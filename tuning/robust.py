"""Robust tuning: the smooth controller's gains for the expected (or CVaR) cost over currents.

The scaling gains of the smooth fuzzy controller
(:func:`tuning.controller_tuning.gain_paths_for`: the six of :data:`GAIN_PATHS`, and the
integral gains of a positional controller that has them; tuned as log-gains, the
output gains within their bounds) minimise a risk measure of the tracking cost
(:func:`tuning.controller_tuning.tracking_objective`: depth RMS, smooth max |pitch| and
the deflection-limit penalty over the metrics window) over scenarios drawn from a
:class:`~towjax.montecarlo.ScenarioDistribution` (by default the random currents of
docs/monte-carlo.md):

- ``risk="mean"``: the expected cost, estimated by the batch mean;
- ``risk="cvar"``: the conditional value at risk at level ``alpha`` (0.9: the mean of
  the worst 10 % of the costs), estimated on the batch as the mean of its largest
  (1 - alpha) n costs (fractional weight at the boundary), which is differentiable.

Every iteration draws a fresh batch of ``n_train`` scenarios (a new key), evaluates
the risk and its gradient with ``jax.value_and_grad`` of the batch objective (one
``jax.vmap`` over the scenarios, each a whole closed-loop run with its own steady
state; implicit differentiation of every Newton solve; the batch split over the
devices with ``shard_map``, on a CPU one per core), and takes one Adam step
(:func:`tuning.adam_update`): stochastic gradient descent on the risk. A fixed
held-out batch of ``n_heldout`` scenarios, drawn once with another key, is evaluated
before and after (costs, metrics and depth series of the smooth controller) by a
forward :func:`towjax.montecarlo.montecarlo` with the tracking cost as an extra
measure (the same compiled program both times: the gains are leaves), and once more
with the paper-exact controller (``exact=True``), whose statistics are the ones that
count for the controller as built.

Failed scenarios (no steady state, a failed step) are left out of the risk and
counted. An iteration whose loss or gradient is not finite is skipped, and so is one
whose relative gradient norm |g| / risk exceeds ``outlier_factor`` times the median of
the relative norms seen before it: over a long closed-loop run a sharply smoothed
controller near chatter in one scenario of a batch gives an exploding gradient
(measured on the paper scenario at 1500 s before the gains were bounded: |g| of 1e23
to 1e50 in three of twelve iterations, against 1e2 to 3e4 otherwise), which carries no
descent direction, and one Adam step with it would inflate Adam's second moment and
freeze the later steps. The norm is taken relative to the risk because a batch that
draws a hard current has a large risk and a gradient large in proportion, which is a
good direction (measured: risk 956 and |g| 1.2e4 after risks of 2.5-13 and norms of
3-34, a relative norm of 13 against 0.9-2.6), not an explosion.
"""

import dataclasses
import math
import time
from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from towjax import montecarlo as mc
from towjax.errors import ConfigError
from towjax.status import OK
from tuning import paths
from tuning.controller_tuning import (
    GainSpace,
    Targets,
    default_bounds,
    gain_paths_for,
    tracking_objective,
)
from tuning.optimizers import ProgressPrinter, adam_init, adam_update
from tuning.scenario import Scenario

__all__ = ["RobustResult", "TrackingCost", "comparison_table", "heldout_statistics",
           "is_outlier", "risk_measure", "robust_tune"]


def risk_measure(costs: jax.Array, ok: jax.Array, risk: str = "mean",
                 alpha: float = 0.9) -> jax.Array:
    """The risk of a batch of costs over its successful members (``ok``).

    ``"mean"``: their mean. ``"cvar"``: the mean of the worst (1 - alpha) fraction,
    CVaR_alpha = (1 / m) sum_i w_i c_(i) over the costs sorted in decreasing order,
    with m = (1 - alpha) n_ok and w_i = clip(m - i, 0, 1) (the sample estimate of
    Rockafellar & Uryasev's CVaR; for m < 1, the largest cost).
    """
    okf = ok.astype(costs.dtype)
    safe = jnp.where(ok, costs, 0.0)
    n_ok = jnp.sum(okf)
    if risk == "mean":
        return jnp.sum(safe) / jnp.maximum(n_ok, 1.0)
    if risk != "cvar":
        raise ConfigError("risk", risk, 'must be "mean" or "cvar"')
    ranked = -jnp.sort(-jnp.where(ok, costs, -jnp.inf))  # decreasing, failed last
    ranked = jnp.where(jnp.isfinite(ranked), ranked, 0.0)
    m = jnp.maximum((1.0 - alpha) * n_ok, jnp.minimum(n_ok, 1.0))
    w = jnp.clip(m - jnp.arange(costs.shape[0], dtype=costs.dtype), 0.0, 1.0)
    return jnp.sum(w * ranked) / jnp.maximum(m, 1e-12)


@dataclasses.dataclass(frozen=True)
class RobustResult:
    """Gains before/after ({path: value}), the training history (risk of each
    iteration's batch at the iterate it was drawn for, and the gradient norm), the
    held-out batch's per-scenario results before and after (metrics include
    ``tracking_cost``), and settings and wall time (s)."""

    before: dict
    after: dict
    loss_history: np.ndarray
    grad_norm_history: np.ndarray
    skipped: int
    heldout_before: mc.MonteCarloResult
    heldout_after: mc.MonteCarloResult
    settings: dict
    wall_s: float
    heldout_exact_before: mc.MonteCarloResult | None = None
    heldout_exact_after: mc.MonteCarloResult | None = None
    heldout_exact_baseline: mc.MonteCarloResult | None = None


def is_outlier(grad_norm: float, earlier: Sequence[float], factor: float | None) -> bool:
    """Whether ``grad_norm`` exceeds ``factor`` times the median of the finite ``earlier``
    gradient norms (False without earlier ones or with ``factor`` None)."""
    finite = [g for g in earlier if math.isfinite(g)]
    if factor is None or not finite:
        return False
    return grad_norm > factor * float(np.median(finite))


def _member(u, theta, key, system, loop, inputs, distribution, options, scheme, *,
            spec: mc.RunSpec, targets: Targets, space: GainSpace):
    loop = dataclasses.replace(loop, params=paths.assign(loop.params, space.from_u(u)))
    spec = dataclasses.replace(spec, extra=TrackingCost(targets, spec.t_from))
    meas, _ = mc.run_scenario(system, loop, inputs, distribution, theta, key, spec,
                              options=options, scheme=scheme, checkpoint=False,
                              forward_mode=False)
    return meas


@partial(jax.jit, static_argnames=("spec", "targets", "risk", "alpha", "mesh", "space",
                                   "vectorised"))
def _step(u, thetas, keys, system, loop, inputs, distribution, options, scheme, *,
          spec: mc.RunSpec, targets: Targets, risk: str, alpha: float, mesh: Mesh | None,
          space: GainSpace, vectorised: bool = False):
    """(risk, per-scenario measures) of a batch and the gradient of the risk in ``u``.

    A device's scenarios run one after another (``lax.map`` of the unbatched run: on a
    CPU device a ``vmap`` of them is slower, docs/monte-carlo.md), or with
    ``vectorised`` as one ``vmap`` (accelerators). With a ``mesh``, the batch is split
    over its devices (``shard_map``; the gains are replicated, so reverse mode sums
    their cotangents over the devices)."""
    options = dataclasses.replace(options, batch_axis=mc.BATCH_AXIS if vectorised else None)
    member = partial(_member, system=system, loop=loop, inputs=inputs,
                     distribution=distribution, options=options, scheme=scheme, spec=spec,
                     targets=targets, space=space)

    def batch(u, thetas, keys):
        if vectorised:
            return jax.vmap(partial(member, u), axis_name=mc.BATCH_AXIS)(thetas, keys)
        return jax.lax.map(lambda tk: member(u, *tk), (thetas, keys))

    if mesh is not None:
        batch = jax.shard_map(batch, mesh=mesh, in_specs=(P(), P(mc.MESH_AXIS), P(mc.MESH_AXIS)),
                              out_specs=P(mc.MESH_AXIS), check_vma=False)

    def loss(u):
        meas = batch(u, thetas, keys)
        ok = (meas["status"] == OK) & meas["steady_ok"]
        return risk_measure(meas["tracking_cost"], ok, risk, alpha), meas

    return jax.value_and_grad(loss, has_aux=True)(u)


def _training_step(smooth: Scenario, distribution: mc.ScenarioDistribution, spec: mc.RunSpec,
                   targets: Targets, risk: str, alpha: float, n_train: int, devices: list,
                   space: GainSpace):
    """``(step, n_devices)``: ``step(u, thetas, keys) -> ((risk, measures), grad)`` of a
    training batch of ``n_train`` scenarios, split over the largest number of
    ``devices`` that divides ``n_train``."""
    options = smooth.options
    inputs = smooth.inputs
    if inputs is not None and not hasattr(inputs, "at"):
        inputs = jnp.asarray(inputs, dtype=float)
    pytrees = (smooth.system, smooth.loop, inputs, distribution, options, smooth.scheme)
    n_dev = max(d for d in range(1, len(devices) + 1) if n_train % d == 0)
    mesh = Mesh(np.array(devices[:n_dev]), (mc.MESH_AXIS,)) if n_dev > 1 else None

    vectorised = devices[0].platform != "cpu"

    def step(u, thetas, keys):
        return _step(u, thetas, keys, *pytrees, spec=spec, targets=targets, risk=risk,
                     alpha=alpha, mesh=mesh, space=space, vectorised=vectorised)

    return step, n_dev


@dataclasses.dataclass(frozen=True)
class TrackingCost:
    """``traj -> {"tracking_cost": J}`` with J of :func:`tracking_objective` (a hashable
    ``extra`` measure for :func:`towjax.montecarlo.montecarlo`)."""

    targets: Targets
    t_from: float

    def __call__(self, traj) -> dict:
        return {"tracking_cost": tracking_objective(traj, self.targets, self.t_from)}


def robust_tune(scenario: Scenario, *, distribution: mc.ScenarioDistribution | None = None,
                n_train: int = 8, n_heldout: int = 32, iterations: int = 15,
                learning_rate: float = 0.05, risk: str = "mean", alpha: float = 0.9,
                targets: Targets | None = None, gain_paths: Sequence[str] | None = None,
                seed: int = 0, steady_passes: int = 1, resample: bool = True,
                heldout_chunk: int = 32, devices: Sequence | None = None,
                outlier_factor: float | None = 1e3, bounds: dict | None = None,
                exact: bool = True, baseline=None, progress: bool = True) -> RobustResult:
    """Tune the smooth controller's gains on random scenarios (see the module docstring).

    Args:
        scenario: the :class:`~tuning.scenario.Scenario` (its loop is put in smooth mode).
        distribution: what varies (default :func:`towjax.montecarlo.default_distribution`).
        n_train: scenarios per iteration (fresh each iteration); n_heldout: the fixed
            evaluation set.
        iterations: Adam steps. learning_rate: Adam's step on the log-gains (0.05: about
            5 % per step).
        risk: ``"mean"`` or ``"cvar"`` (at level ``alpha``).
        targets: the tracking objective's targets (default :class:`Targets`).
        seed: the training keys are ``fold_in(k_train, iteration)`` and the held-out key
            ``k_heldout``, with ``k_train, k_heldout = split(PRNGKey(seed))``.
        steady_passes: steady-state passes (> 1 for currents varying in depth).
        heldout_chunk: chunk of the held-out Monte Carlo runs.
        devices: devices the training batch and the held-out runs are split over
            (default: this process's devices, on a CPU one per core; the training batch
            uses the largest number of them that divides ``n_train``).
        resample: fresh scenarios every iteration (the method); False: the batch of
            iteration 0 throughout (deterministic descent on one sample average, for
            tests and diagnosis).
        outlier_factor: skip an iteration whose relative gradient norm (|g| / risk)
            exceeds this times the median of the earlier ones (None: only non-finite
            ones are skipped).
        bounds: ``{path: (lo, hi)}`` of bounded gains
            (:func:`tuning.controller_tuning.default_bounds` when None: the positional
            form's output gains); ``{}`` for none.
        exact: also evaluate the held-out set with the paper-exact controller (mode
            ``"exact"``, same gains) before and after.
        baseline: controller parameters (e.g. the paper's preset controller) to evaluate
            on the same held-out set in exact mode, the reference of the comparison.
        progress: a status line per iteration on stderr.
    """
    for name, v, low in (("n_train", n_train, 1), ("n_heldout", n_heldout, 1),
                         ("iterations", iterations, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ConfigError(name, v, f"must be an integer >= {low}")
    if risk not in ("mean", "cvar"):
        raise ConfigError("risk", risk, 'must be "mean" or "cvar"')
    if not 0.0 < alpha < 1.0:
        raise ConfigError("alpha", alpha, "must be in (0, 1)")
    if outlier_factor is not None and not (isinstance(outlier_factor, int | float)
                                           and math.isfinite(outlier_factor)
                                           and outlier_factor > 1.0):
        raise ConfigError("outlier_factor", outlier_factor, "must be None or a number > 1")
    if not hasattr(scenario.loop.params, "depth"):
        raise ConfigError("controller.type", type(scenario.loop.params).__name__,
                          'robust tuning tunes the fuzzy controller (controller.type = "fuzzy")')
    distribution = mc.default_distribution() if distribution is None else distribution
    targets = Targets() if targets is None else targets
    smooth = scenario.with_controller_mode("smooth")
    gain_paths = (gain_paths_for(smooth.loop.params) if gain_paths is None
                  else tuple(gain_paths))
    space = GainSpace.from_dict(default_bounds(smooth.loop.params) if bounds is None
                                else bounds)
    x0 = space.start(paths.select(smooth.loop.params, gain_paths))
    spec = mc.RunSpec(dt=smooth.dt, t_end=smooth.t_end, output_interval=smooth.output_interval,
                      t_from=smooth.t_from, steady_passes=steady_passes)
    inputs = smooth.inputs
    if inputs is not None and not hasattr(inputs, "at"):
        inputs = jnp.asarray(inputs, dtype=float)
    devices = list(jax.local_devices() if devices is None else devices)
    step, n_dev = _training_step(smooth, distribution, spec, targets, risk, alpha, n_train,
                                 devices, space)
    k_train, k_held = jax.random.split(jax.random.PRNGKey(seed))

    def gains(u, mode="smooth"):
        return dataclasses.replace(paths.assign(smooth.loop.params, space.from_u(u)),
                                   mode=mode)

    def heldout(params):  # a forward Monte Carlo of the fixed held-out scenarios
        loop = dataclasses.replace(smooth.loop, params=params)
        return mc.montecarlo(smooth.system, loop, inputs, n=n_heldout, key=k_held,
                             distribution=distribution, dt=spec.dt, t_end=spec.t_end,
                             output_interval=spec.output_interval, t_from=spec.t_from,
                             scheme=smooth.scheme, options=smooth.options,
                             chunk=heldout_chunk, series=True, steady_passes=steady_passes,
                             extra=TrackingCost(targets, spec.t_from), devices=devices,
                             progress=progress)

    t0 = time.perf_counter()
    u = space.to_u(x0)
    heldout_before = heldout(gains(u))
    state = adam_init(u)
    losses, gnorms, skipped = [], [], 0
    printer = ProgressPrinter() if progress else None
    for it in range(iterations):
        thetas, keys = mc.draw(distribution, jax.random.fold_in(k_train, it if resample else 0),
                               n_train)
        (loss, _), g = step(u, {k: jnp.asarray(v) for k, v in thetas.items()},
                            jnp.asarray(keys))
        loss = float(loss)
        gnorm = float(jnp.sqrt(sum(jnp.sum(v**2) for v in g.values())))
        losses.append(loss)
        gnorms.append(gnorm)
        if printer is not None:
            printer(it, loss, gnorm)
        relative = [g / max(abs(f), 1e-300) for f, g in zip(losses, gnorms, strict=True)]
        if not (math.isfinite(loss) and math.isfinite(gnorm)) or is_outlier(
                relative[-1], relative[:-1], outlier_factor):
            skipped += 1
            continue
        u, state = adam_update(g, state, u, learning_rate=learning_rate)
    if printer is not None and iterations:
        printer.finish(iterations - 1, losses[-1], gnorms[-1])
    heldout_after = heldout(gains(u))
    exact_before = exact_after = exact_baseline = None
    if exact:
        exact_before = heldout(gains(space.to_u(x0), "exact"))
        exact_after = heldout(gains(u, "exact"))
    if baseline is not None:
        exact_baseline = heldout(dataclasses.replace(baseline, mode="exact"))
    settings = dict(n_train=n_train, n_heldout=n_heldout, iterations=iterations, resample=resample,
                    learning_rate=learning_rate, risk=risk, alpha=alpha, seed=seed,
                    gain_paths=list(gain_paths), targets=dataclasses.asdict(targets),
                    bounds={k: [lo, hi] for k, lo, hi in space.bounds},
                    t_end_s=smooth.t_end, metrics_from_s=smooth.t_from,
                    training_devices=n_dev, outlier_factor=outlier_factor,
                    n_segments=smooth.system.cable.n_segments)
    return RobustResult(before={k: float(v) for k, v in x0.items()},
                        after={k: float(v) for k, v in space.from_u(u).items()},
                        loss_history=np.asarray(losses), grad_norm_history=np.asarray(gnorms),
                        skipped=skipped, heldout_before=heldout_before,
                        heldout_after=heldout_after, settings=settings,
                        wall_s=time.perf_counter() - t0, heldout_exact_before=exact_before,
                        heldout_exact_after=exact_after, heldout_exact_baseline=exact_baseline)


def heldout_statistics(res: mc.MonteCarloResult, alpha: float = 0.9) -> dict:
    """:func:`towjax.montecarlo.summarize` of a held-out set, with the mean and the
    CVaR at ``alpha`` of its tracking costs (``cost_mean``, ``cost_cvar``)."""
    s = mc.summarize(res, percentiles=(5.0, 50.0, 90.0, 95.0))
    c = res.metrics["tracking_cost"]
    ok = np.isfinite(c)
    s["cost_mean"] = float(np.mean(c[ok])) if ok.any() else math.nan
    s["cost_cvar"] = float(risk_measure(jnp.asarray(np.where(ok, c, 0.0)), jnp.asarray(ok),
                                        "cvar", alpha)) if ok.any() else math.nan
    s["cvar_alpha"] = alpha
    return s


REPORTED = ("tracking_cost", "depth_rms_error_m", "depth_max_error_m", "pitch_max_abs_deg",
            "pitch_rms_error_deg", "top_tension_max_N")


def comparison_table(before: dict, after: dict, names: Sequence[str] = REPORTED) -> str:
    """Held-out statistics before and after, one row per metric (mean, p50, p95)."""
    head = ["metric", "mean before", "mean after", "p50 before", "p50 after", "p95 before",
            "p95 after"]
    rows = []
    for k in names:
        b, a = before["metrics"].get(k), after["metrics"].get(k)
        if b is None or a is None:
            continue
        rows.append([k] + [f"{d[q]:.4g}" for q in ("mean", "p50", "p95") for d in (b, a)])
    rows.append(["cost CVaR90", f"{before['cost_cvar']:.4g}", f"{after['cost_cvar']:.4g}",
                 "", "", "", ""])
    rows.append(["failed", str(before["n_failed"]), str(after["n_failed"]), "", "", "", ""])
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    return "\n".join("  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                                      for i, (c, w) in enumerate(zip(r, widths, strict=True)))
                     for r in [head, *rows])
