"""XLA CPU options, set once, before JAX's backend starts (see docs/performance.md).

XLA CPU fuses a ``while`` loop body into one kernel only when the body is small;
the Newton step is not, so without raising the threshold every small op in the
body runs separately. Single-threaded OpenBLAS avoids a pathological slowdown
of small dense solves. Users can override either by setting the variables
themselves before importing towjax; ``TOWJAX_NO_XLA_FLAGS=1`` disables this.
"""

import os

_FLAGS = (
    "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000",
)

if os.environ.get("TOWJAX_NO_XLA_FLAGS", "") != "1":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _current = os.environ.get("XLA_FLAGS", "")
    _extra = [f for f in _FLAGS if f.split("=")[0] not in _current]
    if _extra:
        os.environ["XLA_FLAGS"] = " ".join([_current, *_extra]).strip()
