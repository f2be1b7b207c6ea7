"""Why ``vmap`` does not pay on a CPU: the step's pieces, per scenario, against the batch size.

Times, on the paper preset at its steady state (N = 50 by default), the step
residual, its Jacobian, the Jacobian with its block factorisation, and a block solve
-- each ``REP`` times inside one compiled ``fori_loop`` (no dispatch overhead), for
one scenario and for ``vmap`` over B = 8 and 32 copies -- and float64 ``sin``/``exp``
per element on arrays of one scenario's size (50 x 6) and of 32 scenarios'. Prints
a table (µs per scenario-call, ns per element) and writes
``benchmarks/results/batch_pieces.json``.

    python benchmarks/bench_batch_pieces.py [--segments 50]
"""

import argparse
import json
import os
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REP = 200


def _best_of(fn, args, repeat: int = 3) -> float:
    import jax

    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=50)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "batch_pieces.json"))
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    from jax import lax

    import towjax as tj
    from towjax import linalg, presets
    from towjax.schedules import as_schedule
    from towjax.schemes import BoxScheme
    from towjax.simulation import _step_context
    from towjax.system import step_jacobian, step_residual

    system = presets.paper(args.segments)
    u0 = presets.paper_deflections()
    ss = tj.steady_state(system, inputs=u0)
    state, scales, scheme = ss.state, ss.scales, BoxScheme()
    ctx = _step_context(system, scheme, state, jnp.asarray(0.1), as_schedule(u0))
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    x_y, x_z = state.y / scales.y(), state.z / z_sc

    def residual(xy, xz):
        return step_residual(xy, xz, system, scheme, ctx, scales)

    def jacobian(xy, xz):
        return step_jacobian(xy, xz, system, scheme, ctx, scales)

    def factored(xy, xz):
        return linalg.factor(jacobian(xy, xz))

    fac = factored(x_y, x_z)
    rhs, rhs_last = residual(x_y, x_z)

    def solve(xy, xz):
        return linalg.solve(fac, rhs + 1e-9 * xy[1:], rhs_last + 1e-9 * jnp.sum(xz))

    def per_call(fn, b: int) -> float:
        def repeated(xy, xz):  # the carry perturbs the input: nothing is hoisted
            def body(i, c):
                out = fn(xy + c * 1e-12, xz)
                return c + sum(jnp.sum(a) * 1e-30 for a in jax.tree_util.tree_leaves(out))
            return lax.fori_loop(0, REP, body, 0.0)

        if b == 1:
            f, a = jax.jit(repeated), (x_y, x_z)
        else:
            scale = 1.0 + 1e-6 * jnp.arange(b)[:, None, None]
            f = jax.jit(jax.vmap(repeated))
            a = (jnp.broadcast_to(x_y, (b, *x_y.shape)) * scale,
                 jnp.broadcast_to(x_z, (b, *x_z.shape)))
        return _best_of(f, a) / REP / b * 1e6

    def per_element(fn, size: int) -> float:
        x = jnp.linspace(0.1, 1.0, size)
        f = jax.jit(lambda x: lax.fori_loop(0, 2000, lambda i, c: fn(c), x))
        return _best_of(f, (x,)) / 2000 / size * 1e9

    batches = (1, 8, 32)
    rows = []
    for name, fn in (("step residual", residual), ("Jacobian", jacobian),
                     ("Jacobian + factorisation", factored), ("block solve", solve)):
        rows.append(dict(piece=name, **{f"B={b}": per_call(fn, b) for b in batches}))
        print(f"{name:26s} " + "  ".join(f"B={b}: {rows[-1][f'B={b}']:7.2f} us"
                                         for b in batches), flush=True)
    one = 6 * args.segments
    elems = []
    for name, fn in (("sin", lambda c: jnp.sin(c) * 0.5 + 0.3),
                     ("exp", lambda c: jnp.exp(-c) + 0.2),
                     ("multiply-add", lambda c: c * 0.999 + 1e-4)):
        elems.append(dict(op=name, **{f"{n} elements": per_element(fn, n)
                                      for n in (one, 32 * one)}))
        print(f"{name:26s} " + "  ".join(f"{k}: {v:5.2f} ns" for k, v in elems[-1].items()
                                         if k != "op"), flush=True)
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version(), "jax": jax.__version__,
                       "devices": len(jax.devices())},
           "settings": {"n_segments": args.segments, "repetitions": REP},
           "us_per_scenario_call": rows, "ns_per_element": elems}
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
