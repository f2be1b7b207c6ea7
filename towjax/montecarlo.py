"""Monte Carlo over scenarios: batches of closed-loop runs with ``vmap``, in chunks, on devices.

:func:`montecarlo` draws ``n`` scenarios from a :class:`ScenarioDistribution` (a random
current and any parameters of the system or the control loop named by path) and runs
each one as a whole closed-loop run (:func:`towjax.trajectory.closed_loop_run`: steady
state, then the rollout), ``chunk`` scenarios at a time with ``jax.vmap`` inside one
compiled program, so memory stays bounded by the chunk. It returns a
:class:`MonteCarloResult`: every scenario's sampled parameters and metrics, its
status (failed scenarios are flagged and counted, never dropped), optionally time
series, and :func:`summarize` gives the statistics over the successful ones.

Determinism: scenario i is a function of ``jax.random.fold_in(key, i)`` only (its
parameters and its current realisation), so the same key gives the same scenarios
whatever n, the chunk size or the number of devices, and :func:`run_scenario` reruns
one scenario on its own.

Batched Newton: the runs use :class:`~towjax.solver.NewtonOptions` with
``batch_axis`` set, so the chord Newton of each time step forms a Jacobian only when
some member of the batch needs one, and each member's iterates are those of its own
unbatched solve (see :class:`~towjax.solver.NewtonOptions`).

Scale-out: the chunk is split over a 1-D device mesh (axis ``"scenarios"``) with
``jax.shard_map``: each device runs ``vmap`` over its share, with no communication
inside the run. By default the mesh holds every device JAX sees, ``jax.devices()``:
all local devices (on a CPU one per core, which towjax asks for at import: see
:mod:`towjax._xla` and ``TOWJAX_CPU_DEVICES``) and, after
``jax.distributed.initialize()``, the devices of every process. Run the same program
on every host: each process builds the same inputs from the key, feeds its own
devices' shares, and every process gets the whole result back.

Units are SI (m, s, m/s, N, rad) unless a name says otherwise (``_deg``).
"""

import dataclasses
import math
import re
import sys
import time
import types
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from towjax import metrics as _metrics
from towjax._xla import RUN_COMPILE_OPTIONS
from towjax.currents import GaussMarkovCurrent, SumCurrent
from towjax.errors import ConfigError
from towjax.progress import ProgressBar
from towjax.results import OK, STATUS_TEXT
from towjax.schemes import BoxScheme, Scheme
from towjax.solver import NewtonOptions
from towjax.trajectory import closed_loop_run

__all__ = [
    "CurrentDistribution",
    "Fixed",
    "MonteCarloResult",
    "Normal",
    "RunSpec",
    "SERIES",
    "ScenarioDistribution",
    "Uniform",
    "default_distribution",
    "distribution_for_config",
    "draw",
    "montecarlo",
    "run_scenario",
    "summarize",
    "summary_table",
    "to_columns",
]

#: Name of the ``vmap`` axis of a chunk (the Newton solves' ``batch_axis``).
BATCH_AXIS = "batch"
#: Name of the device mesh axis the chunk is split over.
MESH_AXIS = "scenarios"
#: Time series a result can hold (fields of :class:`~towjax.trajectory.Trajectory`).
SERIES = ("depth", "depth_command", "pitch", "pitch_command", "roll", "top_tension",
          "bottom_tension")
#: The series kept with ``series=True``.
DEFAULT_SERIES = ("depth", "depth_command")
#: Default ``vmap`` width on a CPU device (measured: docs/monte-carlo.md).
CPU_LANES = 8


# ----------------------------------------------------------------- distributions


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high) (in the unit of the parameter it draws)."""

    low: Any = 0.0
    high: Any = 1.0

    def sample(self, key: Array) -> Array:
        return self.low + (self.high - self.low) * jax.random.uniform(key, (), dtype=float)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Normal:
    """Gaussian with the given mean and standard deviation (unit of the parameter)."""

    mean: Any = 0.0
    std: Any = 1.0

    def sample(self, key: Array) -> Array:
        return self.mean + self.std * jax.random.normal(key, (), dtype=float)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fixed:
    """Always ``value`` (a parameter held fixed; it is still listed with the samples)."""

    value: Any = 0.0

    def sample(self, key: Array) -> Array:
        del key
        return jnp.asarray(self.value, dtype=float)


def _fixed(v: float):
    return dataclasses.field(default_factory=lambda: Fixed(v))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CurrentDistribution:
    """A random Gauss-Markov current (:class:`~towjax.currents.GaussMarkovCurrent`).

    Each scenario draws the statistics of its current (the attributes below, each a
    distribution: :class:`Uniform`, :class:`Normal`, :class:`Fixed`), then one
    realisation of the speed and direction processes with its own key, on a grid of
    ``grid_dt`` over the run. The defaults are the documented default distribution of
    the paper scenario (docs/monte-carlo.md): a mean speed uniform on 0-0.5 m/s toward
    a direction uniform over all directions, fluctuating by 0.05 m/s (correlation time
    300 s) and 10 deg (600 s).

    Attributes:
        mean_speed: m/s. speed_sigma: stationary standard deviation, m/s.
        speed_tau: correlation time, s.
        mean_direction: direction the water flows toward, rad from +X (the initial
            tow direction) toward +Y. direction_sigma: rad. direction_tau: s.
        profile: optional depth model shaping the current in depth
            (:func:`~towjax.currents.profile_factor`; None: uniform in depth). A
            profile needs ``steady_passes`` > 1 in :func:`montecarlo`.
        base: optional deterministic current added to the random one (None: none).
        grid_dt: spacing of the realisation's time grid, s (static).
        speed_limits: (low, high) bounds of the speed process, m/s (static; default
            (0, inf): the speed stays >= 0, the direction process alone turns the flow;
            None: Gaussian, may reverse).
        stationary_start: start both processes from their stationary distribution
            (static; False: at their means).
    """

    mean_speed: Any = dataclasses.field(default_factory=lambda: Uniform(0.0, 0.5))
    mean_direction: Any = dataclasses.field(default_factory=lambda: Uniform(-math.pi, math.pi))
    speed_sigma: Any = _fixed(0.05)
    speed_tau: Any = _fixed(300.0)
    direction_sigma: Any = _fixed(math.radians(10.0))
    direction_tau: Any = _fixed(600.0)
    profile: Any = None
    base: Any = None
    grid_dt: float = dataclasses.field(default=5.0, metadata=dict(static=True))
    speed_limits: tuple[float, float] | None = dataclasses.field(
        default=(0.0, math.inf), metadata=dict(static=True))
    stationary_start: bool = dataclasses.field(default=True, metadata=dict(static=True))

    #: Parameter names (with units) of the drawn statistics, in :meth:`sample`'s order.
    NAMES = (("mean_speed", "current.mean_speed_m_s"),
             ("speed_sigma", "current.speed_sigma_m_s"),
             ("speed_tau", "current.speed_tau_s"),
             ("mean_direction", "current.mean_direction_rad"),
             ("direction_sigma", "current.direction_sigma_rad"),
             ("direction_tau", "current.direction_tau_s"))

    def sample(self, key: Array) -> dict[str, Array]:
        """The statistics of one scenario's current, ``{name: value}`` (traceable)."""
        keys = jax.random.split(key, len(self.NAMES))
        return {name: getattr(self, attr).sample(k)
                for (attr, name), k in zip(self.NAMES, keys, strict=True)}

    def realise(self, theta: Mapping[str, Array], key: Array, t_end: float):
        """One realisation on [0, t_end] (s) with the statistics in ``theta`` (traceable)."""
        end = math.ceil(float(t_end) / self.grid_dt - 1e-9) * self.grid_dt
        v = {attr: theta[name] for attr, name in self.NAMES}
        current = GaussMarkovCurrent.sample(
            key, t_end=end, dt=self.grid_dt, mean_speed=v["mean_speed"],
            speed_sigma=v["speed_sigma"], speed_tau=v["speed_tau"],
            mean_direction=v["mean_direction"], direction_sigma=v["direction_sigma"],
            direction_tau=v["direction_tau"], speed_limits=self.speed_limits,
            profile=self.profile, stationary_start=self.stationary_start)
        return current if self.base is None else SumCurrent((self.base, current))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ScenarioDistribution:
    """What varies from scenario to scenario.

    Attributes:
        current: a :class:`CurrentDistribution` (None: every scenario keeps the
            system's own current).
        parameters: ``{path: distribution}``: any leaf of the system or the loop, by
            path into ``{"system": system, "loop": loop}`` (attribute names joined by
            dots, ``[i]`` for a tuple item or an array element), e.g.
            ``"system.terminal.mass"`` (kg), ``"system.terminal.cg[0]"`` (m),
            ``"system.ship.speeds"`` (m/s; a scalar fills every knot of the speed
            schedule), ``"loop.commands.amplitude"`` (m), ``"loop.commands.period"`` (s).
    """

    current: Any = dataclasses.field(default_factory=CurrentDistribution)
    parameters: dict = dataclasses.field(default_factory=dict)

    def sample(self, key: Array) -> dict[str, Array]:
        """One scenario's parameters, ``{name: scalar}`` (traceable, ``vmap``-able)."""
        k_cur, k_par = jax.random.split(key)
        out = {} if self.current is None else dict(self.current.sample(k_cur))
        names = sorted(self.parameters)
        if names:
            for name, k in zip(names, jax.random.split(k_par, len(names)), strict=True):
                out[name] = self.parameters[name].sample(k)
        return out


def default_distribution() -> ScenarioDistribution:
    """The default distribution of the paper scenario: the random current of
    :class:`CurrentDistribution`'s defaults, nothing else varied (docs/monte-carlo.md)."""
    return ScenarioDistribution(current=CurrentDistribution())


# ----------------------------------------------------------------- paths

_TOKEN = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def _parse(path: str) -> list:
    out, pos = [], 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if m is None or m.end() == pos:
            raise ConfigError("parameter path", path, f"malformed at position {pos} (use "
                              'names joined by dots and [i], e.g. "system.terminal.cg[0]")')
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not out or out[0] not in ("system", "loop"):
        raise ConfigError("parameter path", path, 'must start with "system." or "loop."')
    return out


def _set(node, keys: list, value, path: str):
    """``node`` with the leaf at ``keys`` replaced by ``value`` broadcast to its shape."""
    if not keys:
        if node is None or isinstance(node, str):
            raise ConfigError("parameter path", path, "does not name a numeric leaf")
        old = jnp.asarray(node)
        return jnp.broadcast_to(jnp.asarray(value, dtype=float), old.shape)
    key, rest = keys[0], keys[1:]
    if isinstance(key, int):
        if isinstance(node, tuple | list):
            if not -len(node) <= key < len(node):
                raise ConfigError("parameter path", path, f"index [{key}] out of range")
            items = list(node)
            items[key] = _set(node[key], rest, value, path)
            return type(node)(items)
        arr = jnp.asarray(node, dtype=float)
        if rest or arr.ndim != 1 or not -arr.shape[0] <= key < arr.shape[0]:
            raise ConfigError("parameter path", path, f"[{key}] must index the last, 1-D "
                              f"array (shape {arr.shape})")
        return arr.at[key].set(jnp.asarray(value, dtype=float))
    if isinstance(node, Mapping):
        if key not in node:
            raise ConfigError("parameter path", path, f"no entry {key!r}")
        return {**node, key: _set(node[key], rest, value, path)}
    field = next((f for f in dataclasses.fields(node) if f.name == key), None) \
        if dataclasses.is_dataclass(node) else None
    if field is None or field.metadata.get("static", False):
        raise ConfigError("parameter path", path, f"{type(node).__name__} has no numeric "
                          f"field {key!r}")
    return dataclasses.replace(node, **{key: _set(getattr(node, key), rest, value, path)})


def _apply(system, loop, distribution: ScenarioDistribution, theta: Mapping[str, Array],
           key: Array, t_end: float):
    """The system and loop of one scenario (traceable)."""
    tree = {"system": system, "loop": loop}
    for path in sorted(distribution.parameters):
        tree = _set(tree, _parse(path), theta[path], path)
    system, loop = tree["system"], tree["loop"]
    if distribution.current is not None:
        system = dataclasses.replace(system, current=distribution.current.realise(
            theta, key, t_end))
    return system, loop


# ----------------------------------------------------------------- one scenario


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """The Python settings of a Monte Carlo run (hashable: they fix the compiled program).

    Attributes:
        dt, t_end, output_interval: s. t_from: start of the metrics window, s.
        limit: deflection limit for the fraction of time at it, rad (None: not reported).
        seabed_depth: m, for the minimum clearance under the body (None: not reported).
        series: names of the time series kept (see :data:`SERIES`).
        steady_passes: steady-state passes (more than 1 for currents varying in depth).
        extra: None or a hashable function ``traj -> {name: scalar}`` of further
            per-scenario measures (e.g. a tuning objective).
    """

    dt: float = 0.1
    t_end: float = 1500.0
    output_interval: float = 1.0
    t_from: float = 400.0
    limit: float | None = None
    seabed_depth: float | None = None
    series: tuple[str, ...] = ()
    steady_passes: int = 1
    extra: Callable | None = None


def _measures(traj, spec: RunSpec) -> tuple[dict, dict]:
    m = _metrics.metrics(traj, t_from=spec.t_from, limit=spec.limit,
                         seabed_depth=spec.seabed_depth)
    m = {k: v for k, v in m.items() if k != "failed"}
    m["newton_mean_iterations"] = jnp.mean(traj.newton_iterations.astype(float))
    if spec.extra is not None:
        m.update(spec.extra(traj))
    m["status"] = traj.status.astype(jnp.int32)
    m["steady_ok"] = traj.steady_ok
    return m, {name: getattr(traj, name) for name in spec.series}


def _run_one(system, loop, inputs, distribution, options, scheme, theta, key, spec: RunSpec,
             checkpoint: bool = False):
    sys_i, loop_i = _apply(system, loop, distribution, theta, key, spec.t_end)
    traj = closed_loop_run(sys_i, loop_i, inputs, dt=spec.dt, t_end=spec.t_end,
                           output_interval=spec.output_interval, scheme=scheme,
                           options=options, checkpoint=checkpoint,
                           steady_passes=spec.steady_passes)
    return _measures(traj, spec)


def run_scenario(system, loop, inputs, distribution: ScenarioDistribution,
                 theta: Mapping[str, Array], key: Array, spec: RunSpec,
                 options: NewtonOptions | None = None, scheme: Scheme | None = None,
                 checkpoint: bool = False):
    """One scenario on its own, unbatched (traceable; what :func:`montecarlo` runs for
    each member of a batch, and what robust tuning differentiates): ``(measures,
    series)`` dicts of the run with parameters ``theta`` and current key ``key`` (both
    from :func:`draw`). ``checkpoint``: the run's output intervals are checkpointed for
    reverse mode (:func:`towjax.simulation.rollout`)."""
    options = NewtonOptions() if options is None else options
    scheme = BoxScheme() if scheme is None else scheme
    return _run_one(system, loop, inputs, distribution, options, scheme, theta, key, spec,
                    checkpoint)


def _batch(system, loop, inputs, distribution, options, scheme, thetas, keys, spec, lanes):
    """A device's share of a chunk: ``vmap`` over ``lanes`` scenarios at a time (the
    groups one after another with ``lax.map``)."""
    opts = dataclasses.replace(options, batch_axis=BATCH_AXIS)
    one = partial(_run_one, system, loop, inputs, distribution, opts, scheme, spec=spec)
    vmapped = jax.vmap(one, axis_name=BATCH_AXIS)
    m = keys.shape[0]
    if lanes >= m:
        return vmapped(thetas, keys)
    group = lambda a: a.reshape(m // lanes, lanes, *a.shape[1:])  # noqa: E731
    out = jax.lax.map(lambda tk: vmapped(*tk), jax.tree_util.tree_map(group, (thetas, keys)))
    return jax.tree_util.tree_map(lambda a: a.reshape(m, *a.shape[2:]), out)


@jax.jit
def _sample_all(distribution: ScenarioDistribution, keys: Array) -> dict[str, Array]:
    return jax.vmap(distribution.sample)(keys)


def draw(distribution: ScenarioDistribution, key: Array | int, n: int
         ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The parameters of ``n`` scenarios and their current keys (host arrays).

    Scenario i uses ``k_i = jax.random.fold_in(key, i)`` (so it does not depend on n);
    its parameters come from the first key of ``jax.random.split(k_i)``, its current
    realisation from the second. Returns ``(thetas, current_keys)``: ``{name: (n,)}``
    and (n, 2) uint32 keys.
    """
    key = jax.random.PRNGKey(int(key)) if isinstance(key, int | np.integer) else key
    k_all = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n, dtype=jnp.uint32))
    pairs = jax.vmap(jax.random.split)(k_all)
    thetas = _sample_all(distribution, pairs[:, 0])
    return ({k: np.asarray(v, dtype=float) for k, v in thetas.items()},
            np.asarray(pairs[:, 1]))


# ----------------------------------------------------------------- the batch driver


@dataclasses.dataclass(frozen=True)
class MonteCarloResult:
    """Per-scenario inputs and outputs of :func:`montecarlo` (NumPy, SI units).

    Attributes:
        parameters: ``{name: (n,)}`` sampled parameters (see :meth:`ScenarioDistribution.sample`).
        metrics: ``{name: (n,)}`` per-scenario metrics (:func:`towjax.metrics.metrics`:
            depth_rms_error_m, depth_max_error_m, pitch_max_abs_deg, pitch_rms_error_deg,
            top_tension_max_N, newton_max_iterations, and where requested
            time_at_deflection_limit_frac, min_seabed_clearance_m; plus
            newton_mean_iterations and any ``extra`` measures). NaN for a failed scenario.
        status: (n,) run status (0 ok; :data:`towjax.results.STATUS_TEXT`).
        steady_ok: (n,) the steady state converged with a taut cable.
        failed: (n,) status != 0 or no steady state.
        keys: (n, 2) uint32 current keys (with ``parameters``, :func:`run_scenario`
            reruns any scenario).
        t: (n_t,) output times, s (None without series).
        series: ``{name: (n, n_t)}`` time series (empty unless requested).
        info: wall, compile and run times (s), chunk size, devices, processes, steps
            per scenario, throughput (scenario-steps per second of run time), and the
            compiled chunk's memory (XLA's estimate of its arguments, outputs and
            temporaries, bytes; per device with several devices), per scenario of the
            chunk and per lane (about the memory of one scenario in flight).
    """

    parameters: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    status: np.ndarray
    steady_ok: np.ndarray
    failed: np.ndarray
    keys: np.ndarray
    t: np.ndarray | None
    series: dict[str, np.ndarray]
    info: dict

    @property
    def n(self) -> int:
        return int(self.status.shape[0])

    def summary(self, percentiles: Sequence[float] = (5.0, 50.0, 95.0)) -> dict:
        """:func:`summarize` of this result."""
        return summarize(self, percentiles)


_COMPILED: dict = {}


def _strong(tree):
    """Every numeric leaf as a strongly typed array (Python floats are weakly typed: a
    program compiled for one would reject the other)."""
    def leaf(x):
        if isinstance(x, bool | int | float | np.ndarray | np.generic | jax.Array):
            a = jnp.asarray(x)
            return jnp.asarray(a, dtype=a.dtype)
        return x

    return jax.tree_util.tree_map(leaf, tree)


def _compiled(spec: RunSpec, mesh: Mesh | None, lanes: int, args: tuple):
    """The compiled chunk program for ``spec``, ``mesh`` and these argument shapes (cached)."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    sig = (spec, mesh, lanes, treedef, tuple((jnp.shape(x), jnp.result_type(x),
                                       bool(getattr(x, "weak_type", False))) for x in leaves))
    hit = _COMPILED.get(sig)
    if hit is not None:
        return hit, 0.0
    fn = partial(_batch, spec=spec, lanes=lanes)
    if mesh is not None:
        rep = P()
        fn = jax.shard_map(fn, mesh=mesh, in_specs=(rep,) * 6 + (P(MESH_AXIS), P(MESH_AXIS)),
                           out_specs=P(MESH_AXIS), check_vma=False)
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile(RUN_COMPILE_OPTIONS)
    _COMPILED[sig] = compiled
    return compiled, time.perf_counter() - t0


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ConfigError(name, value, f"must be an integer >= {minimum}")
    return int(value)


def montecarlo(system, loop, inputs, *, n: int, key: Array | int = 0,
               distribution: ScenarioDistribution | None = None,
               samples: Mapping[str, Any] | None = None, dt: float = 0.1,
               t_end: float = 1500.0, output_interval: float = 1.0, t_from: float = 400.0,
               scheme: Scheme | None = None, options: NewtonOptions | None = None,
               seabed_depth: float | None = None, limit: float | None = None,
               chunk: int = 32, series: bool | Sequence[str] = False, steady_passes: int = 1,
               extra: Callable | None = None, devices: Sequence | None = None,
               lanes: int | None = None, progress: bool = False) -> MonteCarloResult:
    """Run ``n`` scenarios drawn from ``distribution`` (batched, chunked, on all devices).

    Args:
        system: the base :class:`~towjax.system.TowSystem` (a vehicle terminal).
        loop: its :class:`~towjax.closed_loop.ControlLoop` (or None: open loop).
        inputs: trim deflections, rad (the steady state's; held until switch-on).
        n: number of scenarios. key: ``jax.random`` key or an integer seed.
        distribution: what varies (default: :func:`default_distribution`).
        samples: ``{name: (n,) values}`` used instead of the drawn values of those
            parameters (e.g. to rerun given cases); names as in the result.
        dt, t_end, output_interval: s (Python floats). t_from: metrics window start, s.
        scheme, options: time scheme and Newton options (``batch_axis`` is set here).
        seabed_depth: m: report the minimum clearance under the body to it.
        limit: deflection limit, rad: report the fraction of time at it.
        chunk: scenarios per compiled batch (rounded up to a multiple of the number of
            devices); the last chunk is padded (the padding is dropped).
        series: keep time series: True for :data:`DEFAULT_SERIES`, or names from
            :data:`SERIES`; they cost n * (t_end / output_interval + 1) floats each.
        steady_passes: steady-state passes (> 1 for a current varying in depth).
        extra: a hashable function ``traj -> {name: scalar}``: more measures.
        devices: devices of the mesh (default ``jax.devices()``, every process's; on
            one host, no more than ``min(n, chunk)`` of them); a single device runs
            without ``shard_map``.
        lanes: scenarios per ``vmap`` on a device: a device's share of the chunk runs
            as groups of ``lanes`` one after another (``lax.map``). Default: 8 on a CPU
            (wider batches lose: the batch iterates as long as its slowest member, and
            the working set outgrows the caches; docs/monte-carlo.md), the whole share
            on an accelerator. The chunk is rounded up to a multiple of devices x lanes.
        progress: a progress bar over chunks on stderr.
    """
    n = _check_int("n", n, 1)
    chunk = _check_int("chunk", chunk, 1)
    steady_passes = _check_int("steady_passes", steady_passes, 1)
    distribution = default_distribution() if distribution is None else distribution
    if series is True:
        names = DEFAULT_SERIES
    elif series is False or series is None:
        names = ()
    else:
        names = tuple(series)
        bad = [s for s in names if s not in SERIES]
        if bad:
            raise ConfigError("series", bad, f"must be among {', '.join(SERIES)}")
    spec = RunSpec(dt=float(dt), t_end=float(t_end), output_interval=float(output_interval),
                   t_from=float(t_from), limit=None if limit is None else float(limit),
                   seabed_depth=None if seabed_depth is None else float(seabed_depth),
                   series=names, steady_passes=steady_passes, extra=extra)
    n_out = int(round(spec.t_end / spec.output_interval))
    steps = int(round(spec.t_end / spec.dt))
    scheme = BoxScheme() if scheme is None else scheme
    options = NewtonOptions() if options is None else options
    if inputs is not None and not hasattr(inputs, "at"):
        inputs = jnp.asarray(inputs, dtype=float)
    for path in distribution.parameters:  # check the paths at the edge (ConfigError)
        _set({"system": system, "loop": loop}, _parse(path), 0.0, path)

    thetas, keys = draw(distribution, key, n)
    for name, values in (samples or {}).items():
        if name not in thetas:
            raise ConfigError("samples", name, "is not a parameter of the distribution ("
                              + ", ".join(sorted(thetas)) + ")")
        v = np.asarray(values, dtype=float)
        if v.shape != (n,):
            raise ConfigError(f"samples[{name!r}]", v.shape, f"must have shape ({n},)")
        thetas[name] = v

    devices = list(jax.devices() if devices is None else devices)
    if jax.process_count() == 1 and len(devices) > min(n, chunk):
        devices = devices[:min(n, chunk)]  # no device would get only padding
    n_dev = len(devices)
    mesh = Mesh(np.array(devices), (MESH_AXIS,)) if n_dev > 1 else None
    per_device = -(-min(chunk, n) // n_dev)
    if lanes is None:
        lanes = CPU_LANES if devices[0].platform == "cpu" else per_device
    lanes = min(_check_int("lanes", lanes, 1), per_device)
    chunk = -(-per_device // lanes) * lanes * n_dev
    n_chunks = -(-n // chunk)
    sharding = NamedSharding(mesh, P(MESH_AXIS)) if mesh is not None else None
    replicated = NamedSharding(mesh, P()) if mesh is not None else None

    def device_args(lo: int):
        idx = np.minimum(np.arange(lo, lo + chunk), n - 1)  # pad with the last scenario
        th = {k: v[idx] for k, v in thetas.items()}
        ks = keys[idx]
        if sharding is None:
            return jnp.asarray(ks), {k: jnp.asarray(v) for k, v in th.items()}
        put = lambda a: jax.make_array_from_callback(a.shape, sharding, lambda i: a[i])  # noqa: E731
        return put(ks), {k: put(v) for k, v in th.items()}

    base = _strong((system, loop, inputs, distribution, options, scheme))
    if replicated is not None:
        base = jax.device_put(base, replicated)

    def fetch(tree):
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            return jax.tree_util.tree_map(np.asarray,
                                          multihost_utils.process_allgather(tree, tiled=True))
        return jax.tree_util.tree_map(np.asarray, tree)

    t_start = time.perf_counter()
    ks0, th0 = device_args(0)
    compiled, compile_s = _compiled(spec, mesh, lanes, (*base, th0, ks0))
    t_run = time.perf_counter()
    outs, pending = [], None
    bar = ProgressBar(n_chunks) if progress else None
    for c in range(n_chunks):
        ks, th = (ks0, th0) if c == 0 else device_args(c * chunk)
        out = compiled(*base, th, ks)  # dispatched asynchronously: overlaps the fetch below
        if pending is not None:
            outs.append(fetch(pending))
            if bar is not None:
                bar.update(c, f"chunk {c}/{n_chunks} ({min(c * chunk, n)}/{n} scenarios)")
        pending = out
    outs.append(fetch(pending))
    if bar is not None:
        bar.update(n_chunks, f"chunk {n_chunks}/{n_chunks} ({n}/{n} scenarios)")
    t_done = time.perf_counter()

    meas = {k: np.concatenate([o[0][k] for o in outs])[:n] for k in outs[0][0]}
    ser = {k: np.concatenate([o[1][k] for o in outs])[:n] for k in names}
    status = meas.pop("status").astype(int)
    steady_ok = meas.pop("steady_ok").astype(bool)
    failed = (status != OK) | ~steady_ok
    meas = {k: np.where(failed, np.nan, v.astype(float)) for k, v in meas.items()}
    run_s = t_done - t_run
    try:  # the compiled chunk's buffers (XLA's estimate): arguments, outputs, temporaries
        mem = compiled.memory_analysis()
        chunk_bytes = int(mem.temp_size_in_bytes + mem.output_size_in_bytes
                          + mem.argument_size_in_bytes)
    except Exception:  # noqa: BLE001  (not every backend reports it)
        chunk_bytes = None
    info = dict(wall_s=t_done - t_start, compile_s=compile_s, run_s=run_s, chunk=chunk,
                lanes=lanes,
                n_chunks=n_chunks, padded=n_chunks * chunk - n, n_devices=n_dev,
                n_processes=jax.process_count(), steps_per_scenario=steps,
                scenario_steps_per_s=n * steps / run_s if run_s > 0 else math.nan,
                device_kind=str(devices[0].platform), chunk_bytes=chunk_bytes,
                bytes_per_scenario=None if chunk_bytes is None
                else chunk_bytes * n_dev / chunk,
                bytes_per_lane=None if chunk_bytes is None else chunk_bytes / lanes)
    t = (np.arange(n_out + 1) * spec.output_interval) if names else None
    return MonteCarloResult(parameters=thetas, metrics=meas, status=status,
                            steady_ok=steady_ok, failed=failed, keys=keys, t=t, series=ser,
                            info=info)


# ----------------------------------------------------------------- statistics, output


def summarize(result: MonteCarloResult, percentiles: Sequence[float] = (5.0, 50.0, 95.0)
              ) -> dict:
    """Statistics of every metric over the successful scenarios.

    Returns ``{"n", "n_ok", "n_failed", "failed_indices", "failures": {reason: count},
    "metrics": {name: {"mean", "std", "min", "max", "p5", "p50", "p95", "n"}}}``: std
    is the sample standard deviation (ddof = 1; NaN with fewer than two successful
    scenarios), percentiles are NumPy's linear interpolation; a metric with no finite
    value gives NaN statistics. Failed scenarios are counted, listed and left out.
    """
    ok = ~result.failed
    failures: dict[str, int] = {}
    for i in np.flatnonzero(result.failed):
        reason = ("no steady state" if not result.steady_ok[i]
                  else STATUS_TEXT.get(int(result.status[i]), f"status {result.status[i]}"))
        failures[reason] = failures.get(reason, 0) + 1
    stats = {}
    for name, values in result.metrics.items():
        v = np.asarray(values, dtype=float)[ok]
        v = v[np.isfinite(v)]
        row = {"n": int(v.size)}
        if v.size:
            row.update(mean=float(np.mean(v)), std=float(np.std(v, ddof=1)) if v.size > 1
                       else math.nan, min=float(np.min(v)), max=float(np.max(v)))
            for q in percentiles:
                row[f"p{q:g}"] = float(np.percentile(v, q))
        else:
            row.update(mean=math.nan, std=math.nan, min=math.nan, max=math.nan,
                       **{f"p{q:g}": math.nan for q in percentiles})
        stats[name] = row
    return {"n": result.n, "n_ok": int(np.sum(ok)), "n_failed": int(np.sum(result.failed)),
            "failed_indices": [int(i) for i in np.flatnonzero(result.failed)],
            "failures": failures, "metrics": stats}


def summary_table(summary: dict, title: str | None = None,
                  columns: Sequence[str] = ("mean", "std", "p5", "p50", "p95", "max")) -> str:
    """A text table of :func:`summarize`'s statistics (one row per metric)."""
    head = ["metric", *columns]
    rows = [[name, *(f"{row.get(c, math.nan):.4g}" for c in columns)]
            for name, row in summary["metrics"].items()]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = lambda r: "  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                     for i, (c, w) in enumerate(zip(r, widths, strict=True)))
    lines = [title] if title else []
    lines += [fmt(head), *[fmt(r) for r in rows]]
    fails = summary["n_failed"]
    detail = ", ".join(f"{k}: {v}" for k, v in summary["failures"].items())
    lines.append(f"  {summary['n_ok']} of {summary['n']} scenarios ok, {fails} failed"
                 + (f" ({detail}; indices {summary['failed_indices'][:20]})" if fails else ""))
    return "\n".join(lines)


def to_columns(result: MonteCarloResult) -> dict[str, np.ndarray]:
    """One column per field of a per-scenario table (metrics.csv): index, failed, status,
    steady_ok, the sampled parameters, the metrics (NaN where failed)."""
    cols = {"scenario": np.arange(result.n), "failed": result.failed.astype(int),
            "status": result.status, "steady_ok": result.steady_ok.astype(int)}
    cols.update(result.parameters)
    cols.update(result.metrics)
    return cols


# ----------------------------------------------------------------- configurations


def _raw_current_table(cfg) -> dict | None:
    """The ``[current]`` table of the file ``cfg`` was read from (None: no such section)."""
    from towjax.config import read_toml

    if cfg.source is None:
        return None
    data = read_toml(cfg.source)
    table = data.get("current")
    return dict(table) if isinstance(table, Mapping) else None


def distribution_for_config(cfg, *, max_current_speed: float = 0.5,
                            parameters: Mapping[str, Any] | None = None
                            ) -> tuple[ScenarioDistribution, int, str]:
    """The distribution a :class:`~towjax.config.RunConfig` is sampled with.

    - No ``[current]`` section (e.g. ``examples/paper.toml``): the default random
      current (:class:`CurrentDistribution`, mean speed uniform on 0 to
      ``max_current_speed`` m/s, any direction).
    - ``[current]`` of type ``gauss_markov``: its statistics (mean speed, direction,
      sigmas, correlation times, limits, grid, profile), a fresh realisation per
      scenario (its ``seed`` is not used).
    - Any other ``[current]``: kept as a deterministic base current, with the default
      random current added to it.

    ``parameters``: more ``{path: distribution}`` (see :class:`ScenarioDistribution`).
    Returns ``(distribution, steady_passes, description)``; steady_passes is 3 when the
    current varies with depth, else 1.
    """
    from towjax.currents import UniformCurrent

    vmax = float(max_current_speed)
    if not (math.isfinite(vmax) and vmax >= 0.0):
        raise ConfigError("--max-current-speed", max_current_speed, "must be a finite "
                          "number >= 0 (m/s)")
    params = dict(parameters or {})
    table = _raw_current_table(cfg)
    current = cfg.system.current
    no_section = table is None and (cfg.source is not None or (
        isinstance(current, UniformCurrent)
        and not np.any(np.asarray(current.velocity_xyz) != 0.0)))
    if no_section:
        dist = CurrentDistribution(mean_speed=Uniform(0.0, vmax))
        return (ScenarioDistribution(current=dist, parameters=params), 1,
                f"default random current (Gauss-Markov, mean speed U(0, {vmax:g}) m/s, "
                "any direction)")
    if isinstance(current, GaussMarkovCurrent) and table is not None:
        t = table
        limits = t.get("speed_limits")
        dist = CurrentDistribution(
            mean_speed=Fixed(float(t["mean_speed"])),
            speed_sigma=Fixed(float(t.get("speed_sigma", 0.0))),
            speed_tau=Fixed(float(t.get("speed_tau_s", 1.0))),
            mean_direction=Fixed(math.radians(float(t.get("mean_direction_deg", 0.0)))),
            direction_sigma=Fixed(math.radians(float(t.get("direction_sigma_deg", 0.0)))),
            direction_tau=Fixed(float(t.get("direction_tau_s", 1.0))),
            profile=current.profile, grid_dt=float(t.get("dt_s", 1.0)),
            speed_limits=None if limits is None else (float(limits[0]), float(limits[1])),
            stationary_start=bool(t.get("stationary_start", True)))
        return (ScenarioDistribution(current=dist, parameters=params),
                1 if current.profile is None else 3,
                "the configured Gauss-Markov current, a new realisation per scenario")
    dist = CurrentDistribution(mean_speed=Uniform(0.0, vmax), base=current)
    return (ScenarioDistribution(current=dist, parameters=params),
            1 if isinstance(current, UniformCurrent) else 3,
            f"the configured {type(current).__name__} plus the default random current "
            f"(mean speed U(0, {vmax:g}) m/s)")


class _CallableModule(types.ModuleType):
    """``towjax.montecarlo(...)`` calls :func:`montecarlo` (the module stays a module:
    ``towjax.montecarlo.Uniform``, ``from towjax.montecarlo import summarize``, ...)."""

    def __call__(self, *args, **kwargs) -> MonteCarloResult:
        return montecarlo(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
