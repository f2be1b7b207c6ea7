"""XLA CPU options, set once, before JAX's backend starts (see docs/performance.md).

XLA CPU fuses a ``while`` loop body into one kernel only when the body is small
and holds no library call; the Newton step is not small, so without raising the
threshold every small op in the body runs separately (and forward runs are
compiled without library fusions, ``RUN_COMPILE_OPTIONS``). Single-threaded OpenBLAS
avoids a pathological slowdown of small dense solves.

One CPU device per core: a JAX CPU device runs a program on one thread, and the
step is compute-bound (``vmap`` does not make B scenarios cheaper than B runs;
docs/monte-carlo.md), so :func:`towjax.montecarlo.montecarlo`, which shards a batch
over ``jax.devices()``, uses every core only if each core is a device. The count is
``TOWJAX_CPU_DEVICES`` if set, else the cores this process may run on; a count
already chosen with ``--xla_force_host_platform_device_count`` or
``JAX_NUM_CPU_DEVICES`` is left alone. Single runs use the first device as before.

Users can override any of this by setting the variables themselves before importing
towjax; ``TOWJAX_NO_XLA_FLAGS=1`` disables it all. Nothing here has an effect if
JAX's backend was started before towjax was imported.
"""

import os

_FLAGS = (
    "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000",
)

#: Options of towjax's compiled forward runs (``simulate``, ``montecarlo``): no
#: YNNPACK library fusions, since a loop holding one is not compiled into one kernel
#: (the Jacobian's reductions became such fusions, and the whole step then ran op by
#: op: ~80 us a step at N = 100). Not process-wide, and not for the optimisers of
#: ``tuning/``: the loop kernels take much longer to compile. A whole-run gradient
#: (N = 50, 15,000 steps) runs 4.8 -> 3.7 s with them but compiles 30 -> 47 s, and the
#: L-BFGS program of ``towjax tune`` (N = 100, measured when it held three copies of
#: the run) 56 -> 130 s, which its 12 iterations did not earn back (docs/performance.md;
#: not remeasured since the program holds the objective once).
#: ``towjax.RUN_COMPILE_OPTIONS``, passed as ``jax.jit(f, compiler_options=...)``, is
#: for objectives evaluated many times.
RUN_COMPILE_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}

#: Options of the programs a command runs once or a few times, whose run takes
#: milliseconds and whose compile takes seconds (the steady state's first guess and
#: polish, the trim's shooting Jacobian): LLVM's lowest optimisation level. The steady
#: state's polish of the paper's vehicle (N = 100) compiles in ~7 s instead of ~15 s
#: and runs in ~50 ms instead of ~40 (docs/performance.md). Traced calls of the same
#: functions (inside a run, a gradient, a batch) are compiled with their caller.
ONCE_COMPILE_OPTIONS = {"xla_backend_optimization_level": 0}


def cpu_device_count() -> int:
    """The number of CPU devices to ask for (``TOWJAX_CPU_DEVICES`` or the usable cores)."""
    raw = os.environ.get("TOWJAX_CPU_DEVICES", "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"TOWJAX_CPU_DEVICES must be an integer >= 1, got {raw!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


if os.environ.get("TOWJAX_NO_XLA_FLAGS", "") != "1":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _current = os.environ.get("XLA_FLAGS", "")
    _extra = [f for f in _FLAGS if f.split("=")[0] not in _current]
    if ("xla_force_host_platform_device_count" not in _current
            and not os.environ.get("JAX_NUM_CPU_DEVICES")):
        _n = cpu_device_count()
        if _n > 1:
            _extra.append(f"--xla_force_host_platform_device_count={_n}")
    if _extra:
        os.environ["XLA_FLAGS"] = " ".join([_current, *_extra]).strip()


def outer_loop_boundary(x):
    """``x`` unchanged, through a call XLA cannot compile into a loop kernel.

    XLA CPU compiles a ``while`` loop into one kernel when the bytes it accesses are
    under the threshold set above and it holds no custom call. With the threshold
    raised every loop qualifies, a whole run's outer loop too; in a gradient program
    that outer kernel (the forward sweep and its saved values) doubled compilation
    (N = 8 closed loop: 205-230 s against 100 s with this boundary, the same run
    time). Used once per output interval of a run: the steps and Newton iterations
    inside stay one kernel each, the loop over output intervals is not fused. The
    call is a 1 x 1 LAPACK LU (the LU of ``[[x]]`` is ``x``, exactly); derivatives
    pass through unchanged.
    """
    import jax
    import jax.numpy as jnp

    @jax.custom_jvp
    def boundary(v):
        return jax.lax.linalg.lu(jnp.reshape(v, (1, 1)))[0].reshape(jnp.shape(v))

    boundary.defjvp(lambda primals, tangents: (boundary(primals[0]), tangents[0]))
    return boundary(x)


def computed_once(fn, *args):
    """``fn(*args)``, evaluated once and stored, not fused into its consumers.

    XLA CPU counts elementwise arithmetic (including its own polynomial sin/cos) as
    cheap and fuses, so recomputes, a shared intermediate into every consumer; for
    the cable's node terms, used by two segments and six equations each, that made a
    residual evaluation several times slower. A conditional's results are always
    stored, so ``fn`` runs as a branch of a ``lax.cond`` on a runtime predicate (the
    first input is not NaN; the other branch returns NaN, which a NaN input would give
    anyway). Differentiable and batchable like ``fn`` (under ``vmap`` the
    conditional becomes a select).
    """
    import jax
    import jax.numpy as jnp

    @jax.custom_jvp
    def once(*a):
        leaf = jnp.ravel(jax.tree_util.tree_leaves(a)[0])[0]
        shapes = jax.eval_shape(fn, *a)
        # The other branch runs only for a NaN first input, whose results are NaN anyway.
        return jax.lax.cond(leaf == leaf, fn, lambda *_: jax.tree_util.tree_map(
            lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes), *a)

    # Derivatives (Jacobians, gradients) differentiate ``fn`` itself: no conditional
    # in their programs, which compile faster (conditionals cost compile time).
    once.defjvp(lambda primals, tangents: jax.jvp(fn, primals, tangents))
    return once(*args)

