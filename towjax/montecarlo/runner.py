"""Running scenarios: one on its own (:func:`run_scenario`, traceable: what robust
tuning differentiates) and many, batched, chunked and on every device
(:func:`montecarlo`); see :mod:`towjax.montecarlo` for determinism, batched Newton and
scale-out."""

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from towjax import _executables, paths
from towjax import metrics as _metrics
from towjax._xla import ONCE_COMPILE_OPTIONS, RUN_COMPILE_OPTIONS
from towjax.errors import ConfigError
from towjax.montecarlo.distributions import (
    ScenarioDistribution,
    check_path,
    default_distribution,
    draw,
    scenario,
)
from towjax.montecarlo.results import MonteCarloResult
from towjax.problem import Problem, solve
from towjax.progress import ProgressBar
from towjax.schemes import BoxScheme, Scheme
from towjax.solver import NewtonOptions
from towjax.status import OK
from towjax.steady import SteadyState, steady_shapes, steady_state

#: Name of the ``vmap`` axis of a chunk (the Newton solves' ``batch_axis``).
BATCH_AXIS = "batch"
#: Name of the device mesh axis the chunk is split over.
MESH_AXIS = "scenarios"
#: Time series a result can hold (fields of :class:`~towjax.trajectory.Trajectory`).
SERIES = ("depth", "depth_command", "pitch", "pitch_command", "roll", "top_tension",
          "bottom_tension")
#: The series kept with ``series=True``.
DEFAULT_SERIES = ("depth", "depth_command")
#: Default ``vmap`` width on a CPU device: 1, each scenario unbatched, one after another
#: (measured: docs/monte-carlo.md; a batch iterates until its slowest member, and the
#: step is compute-bound for one scenario already).
CPU_LANES = 1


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
             checkpoint: bool = False, initial: SteadyState | None = None,
             forward_mode: bool = True):
    sys_i, loop_i = scenario(system, loop, distribution, theta, key, spec.t_end)
    traj = solve(Problem(sys_i, spec.dt, spec.t_end, spec.output_interval, inputs, loop_i,
                         initial, scheme=scheme, options=options,
                         steady_passes=spec.steady_passes),
                 throw=False, checkpoint=checkpoint, forward_mode=forward_mode)
    return _measures(traj, spec)


def _steady_one(system, loop, inputs, distribution, options, scheme, theta, key,
                spec: RunSpec) -> SteadyState:
    """The steady state :func:`_run_one` starts from when it is given none."""
    del options
    sys_i, _ = scenario(system, loop, distribution, theta, key, spec.t_end)
    return steady_state(sys_i, inputs=inputs, scheme=scheme, passes=spec.steady_passes,
                        raise_on_failure=False)


def run_scenario(system, loop, inputs, distribution: ScenarioDistribution,
                 theta: Mapping[str, Array], key: Array, spec: RunSpec,
                 options: NewtonOptions | None = None, scheme: Scheme | None = None,
                 checkpoint: bool = False, forward_mode: bool = True):
    """One scenario on its own, unbatched (traceable; what :func:`montecarlo` runs for
    each member of a batch, there with the steady state compiled as a program of its
    own, and what robust tuning differentiates): ``(measures,
    series)`` dicts of the run with parameters ``theta`` and current key ``key`` (both
    from :func:`draw`). ``checkpoint``: the run's output intervals are checkpointed for
    reverse mode (:func:`towjax.simulation.rollout`); ``forward_mode=False``: the run
    for reverse mode only (:func:`towjax.solve`)."""
    options = NewtonOptions() if options is None else options
    scheme = BoxScheme() if scheme is None else scheme
    return _run_one(system, loop, inputs, distribution, options, scheme, theta, key, spec,
                    checkpoint, forward_mode=forward_mode)


def _scenarios(one, lanes: int, batched: tuple):
    """``one`` over the scenarios of ``batched`` (leading axis: scenario): ``vmap`` over
    ``lanes`` scenarios at a time (the groups one after another with ``lax.map``); one
    lane is each scenario unbatched in turn (no ``vmap``: each scenario's Newton
    iterations are its own)."""
    if lanes == 1:
        return jax.lax.map(lambda b: one(*b), batched)
    vmapped = jax.vmap(one, axis_name=BATCH_AXIS)
    m = jax.tree_util.tree_leaves(batched)[0].shape[0]
    if lanes >= m:
        return vmapped(*batched)
    group = lambda a: a.reshape(m // lanes, lanes, *a.shape[1:])  # noqa: E731
    out = jax.lax.map(lambda b: vmapped(*b), jax.tree_util.tree_map(group, batched))
    return jax.tree_util.tree_map(lambda a: a.reshape(m, *a.shape[2:]), out)


def _batch_steady(system, loop, inputs, distribution, options, scheme, thetas, keys, spec,
                  lanes):
    """The steady states of a device's share of a chunk (:func:`_steady_one`)."""
    one = partial(_steady_one, system, loop, inputs, distribution, options, scheme, spec=spec)
    return _scenarios(one, lanes, (thetas, keys))


def _batch(system, loop, inputs, distribution, options, scheme, thetas, keys, initials, spec,
           lanes):
    """The runs of a device's share of a chunk from their steady states ``initials``
    (:func:`_batch_steady`: a program of its own, compiled for a single evaluation)."""
    # one lane has no vmap axis to name
    opts = dataclasses.replace(options, batch_axis=None if lanes == 1 else BATCH_AXIS)

    def one(theta, key, initial):
        return _run_one(system, loop, inputs, distribution, opts, scheme, theta, key, spec,
                        initial=initial)

    return _scenarios(one, lanes, (thetas, keys, initials))


def _strong(tree):
    """Every numeric leaf as a strongly typed array (Python floats are weakly typed: a
    program compiled for one would reject the other)."""
    def leaf(x):
        if isinstance(x, bool | int | float | np.ndarray | np.generic | jax.Array):
            a = jnp.asarray(x)
            return jnp.asarray(a, dtype=a.dtype)
        return x

    return jax.tree_util.tree_map(leaf, tree)


def _program(batch, spec: RunSpec, mesh: Mesh | None, lanes: int, args: tuple) -> tuple:
    """The :func:`towjax._executables.compiled_call` arguments (name, key, static
    arguments, build) and devices of the chunk program ``batch`` (:func:`_batch_steady`
    or :func:`_batch`) for ``spec``, ``mesh`` and these arguments (six shared, the rest
    split over the mesh; arrays or ``jax.ShapeDtypeStruct`` with their shardings)."""
    def build():
        fn = partial(batch, spec=spec, lanes=lanes)
        if mesh is not None:
            fn = jax.shard_map(fn, mesh=mesh,
                               in_specs=(P(),) * 6 + (P(MESH_AXIS),) * (len(args) - 6),
                               out_specs=P(MESH_AXIS), check_vma=False)
        return jax.jit(fn).lower(*args), None

    # the mesh by its axes (its devices are the program's devices, below)
    static = dict(spec=spec, mesh=None if mesh is None else (mesh.axis_names, mesh.devices.shape),
                  lanes=lanes)
    devices = None if mesh is None else list(mesh.devices.flat)
    return (f"towjax.montecarlo.runner.{batch.__name__}", args, static, build), devices


def _compiled(batch, spec: RunSpec, mesh: Mesh | None, lanes: int, args: tuple,
              options: dict):
    """The compiled chunk program of :func:`_program`, compiled with XLA ``options``:
    once per process, and kept on disk under a key of those (:mod:`towjax._executables`:
    a second process loads it without tracing); and the seconds it took here (0 when
    reused, the wait when it compiled in the background)."""
    t0 = time.perf_counter()
    call, devices = _program(batch, spec, mesh, lanes, args)
    compiled, _, how = _executables.compiled_call(*call, devices=devices,
                                                  compiler_options=options)
    return compiled, 0.0 if how == "memory" else time.perf_counter() - t0


def _initial_shapes(system, chunk: int, sharding) -> SteadyState:
    """The shapes of a chunk's steady states (:func:`_batch_steady`'s result), split
    over the mesh as its result is, before they are solved."""
    return jax.tree_util.tree_map(
        lambda a: jax.ShapeDtypeStruct((chunk, *a.shape), a.dtype, sharding=sharding),
        steady_shapes(system))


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
        scheme, options: time scheme and Newton options (``batch_axis`` is set here:
            the vmap axis with lanes > 1, none with one lane).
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
            as groups of ``lanes`` one after another (``lax.map``); 1 runs each
            scenario unbatched, without ``vmap``. Default: 1 on a CPU (a batch iterates
            as long as its slowest member, and one scenario's step is compute-bound
            already: at N = 100 one lane runs 1.6x the scenarios per second of four and
            compiles in 0.7x the time; docs/monte-carlo.md), the whole share on an
            accelerator. The chunk is rounded up to a multiple of devices x lanes.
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
        check_path(path)
    paths.assign({"system": system, "loop": loop},
                 {path: 0.0 for path in distribution.parameters}, broadcast=True)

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
    # The runs' program compiles in the background while the steady states' does and
    # runs (:func:`towjax._executables.prefetch`); traced first, alone, so that its XLA
    # compilation (the longer part) starts at once.
    call, run_devices = _program(_batch, spec, mesh, lanes,
                              (*base, th0, ks0, _initial_shapes(system, chunk, sharding)))
    _executables.prefetch(*call, devices=run_devices, compiler_options=RUN_COMPILE_OPTIONS,
                          wait_traced=True)
    # The steady states (run once a scenario, in milliseconds) compiled apart from the
    # runs, for a single evaluation: the chunk's program compiles in less time.
    steady, compile_s = _compiled(_batch_steady, spec, mesh, lanes, (*base, th0, ks0),
                                  ONCE_COMPILE_OPTIONS)
    initials0 = steady(*base, th0, ks0)
    compiled, compile_run_s = _compiled(_batch, spec, mesh, lanes,
                                        (*base, th0, ks0, initials0), RUN_COMPILE_OPTIONS)
    compile_s += compile_run_s
    t_run = time.perf_counter()
    outs, pending = [], None
    bar = ProgressBar(n_chunks) if progress else None
    for c in range(n_chunks):
        ks, th = (ks0, th0) if c == 0 else device_args(c * chunk)
        initials = initials0 if c == 0 else steady(*base, th, ks)
        out = compiled(*base, th, ks, initials)  # asynchronous: overlaps the fetch below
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
