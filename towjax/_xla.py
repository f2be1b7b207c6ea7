"""XLA CPU options, set once, before JAX's backend starts (see docs/performance.md).

XLA CPU fuses a ``while`` loop body into one kernel only when the body is small;
the Newton step is not, so without raising the threshold every small op in the
body runs separately. Single-threaded OpenBLAS avoids a pathological slowdown
of small dense solves.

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
