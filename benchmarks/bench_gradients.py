"""Benchmark of gradients through whole runs.

For the full paper run (N = 50, 15,000 steps, smooth controller): forward time,
gradient time (reverse mode: the run's discrete adjoint sweep, docs/model.md) and
their ratio (target <= 3); the peak memory (resident set) of the gradient process
(target <= 2 GB); and the cost of the same gradient by central finite differences
for the six controller gains of the tuning demonstration (12 forward runs), as a
ratio to the reverse-mode gradient. Each measurement runs in its own process (clean
peak memory); times are the best of ``--repeat`` calls after compilation.

Both programs are compiled by a plain ``jax.jit``, as a user's objective and the
optimisers of ``tuning/`` are (``--compile-options default``), or with
``towjax.RUN_COMPILE_OPTIONS`` as towjax compiles its forward runs (``run``: no
library fusions, every step's loop one kernel: faster runs, longer compiles;
docs/performance.md).

The compile times are cold: each process runs with the compilation cache off
(``TOWJAX_CACHE_DIR=off``); ``--cached`` keeps the user's cache (the second run of an
objective then loads its programs: compile and first call in a few seconds).

    python benchmarks/bench_gradients.py [--segments 50] [--t-end 1500] [--repeat 2]
                                         [--compile-options run|default] [--cached]
                                         [--json PATH]

Prints a table and writes ``benchmarks/results/gradients.json`` (or ``--json PATH``).
"""

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _measure(kind: str, segments: int, t_end: float, repeat: int, options: str,
             modes: str = "both") -> dict:
    import jax
    import jax.numpy as jnp

    import towjax
    from tuning import paths
    from tuning.controller_tuning import GAIN_PATHS, Targets, tracking_objective
    from tuning.scenario import Scenario

    sc = Scenario.paper(segments, t_end=t_end, mode="smooth")
    initial = towjax.steady_state(sc.system, inputs=sc.inputs)
    params0 = sc.loop.params
    x0 = paths.select(params0, GAIN_PATHS)

    def loss(x):
        traj = sc.trajectory(params=paths.assign(params0, x), initial=initial,
                             forward_mode=modes == "both")
        return tracking_objective(traj, Targets(), sc.t_from)

    from towjax import RUN_COMPILE_OPTIONS

    compiler_options = RUN_COMPILE_OPTIONS if options == "run" else None
    fn = jax.jit(loss if kind == "forward" else jax.grad(loss),
                 compiler_options=compiler_options)
    t0 = time.perf_counter()
    jax.block_until_ready(fn(x0))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x0))
        times.append(time.perf_counter() - t0)
    out = dict(kind=kind, seconds=min(times), first_call_s=first,
               peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
               n_steps=int(round(t_end / sc.dt)), n_params=len(x0))
    if kind == "gradient":
        g = fn(x0)
        out["grad"] = {k: float(jnp.asarray(v)) for k, v in g.items()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=50)
    ap.add_argument("--t-end", type=float, default=1500.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--compile-options", choices=("run", "default"), default="default",
                    help="default: a plain jax.jit (default); run: with "
                         "towjax.RUN_COMPILE_OPTIONS, as towjax's forward runs")
    ap.add_argument("--modes", choices=("both", "reverse"), default="both",
                    help="both: the run differentiable in forward and reverse mode (default); "
                         "reverse: for reverse mode only (towjax.solve(forward_mode=False), "
                         "as towjax tune runs it)")
    ap.add_argument("--cached", action="store_true",
                    help="keep the compilation cache on (default: off, cold compile times)")
    ap.add_argument("--json", metavar="PATH", default=str(HERE / "results" / "gradients.json"),
                    help="where to write the results (default benchmarks/results/gradients.json)")
    ap.add_argument("--child", choices=("forward", "gradient"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_measure(args.child, args.segments, args.t_end, args.repeat,
                                  args.compile_options, args.modes)))
        return
    rows = {}
    for kind in ("forward", "gradient"):
        cmd = [sys.executable, __file__, "--child", kind, "--segments", str(args.segments),
               "--t-end", str(args.t_end), "--repeat", str(args.repeat),
               "--compile-options", args.compile_options, "--modes", args.modes]
        env = dict(os.environ) if args.cached else {**os.environ, "TOWJAX_CACHE_DIR": "off"}
        done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
        rows[kind] = json.loads(done.stdout.strip().splitlines()[-1])
    fwd, grad = rows["forward"], rows["gradient"]
    n = grad["n_params"]
    fd_s = 2 * n * fwd["seconds"]
    result = {
        "segments": args.segments, "t_end_s": args.t_end, "steps": fwd["n_steps"],
        "compile_options": args.compile_options, "modes": args.modes,
        "compilation_cache": "on" if args.cached else "off",
        "forward_s": fwd["seconds"], "gradient_s": grad["seconds"],
        "ratio_gradient_forward": grad["seconds"] / fwd["seconds"],
        "forward_compile_and_first_call_s": fwd["first_call_s"],
        "gradient_compile_and_first_call_s": grad["first_call_s"],
        "forward_peak_rss_mb": fwd["peak_rss_mb"], "gradient_peak_rss_mb": grad["peak_rss_mb"],
        "n_params": n, "central_fd_s": fd_s, "ratio_fd_over_gradient": fd_s / grad["seconds"],
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    print(f"{'quantity':36s} {'value':>12s}")
    for k, v in result.items():
        if isinstance(v, float):
            print(f"{k:36s} {v:12.3f}")
        else:
            print(f"{k:36s} {v!s:>12s}")
    target = (result["ratio_gradient_forward"] <= 3.0, result["gradient_peak_rss_mb"] <= 2048)
    print(f"targets: ratio <= 3: {'met' if target[0] else 'MISSED'}; "
          f"gradient memory <= 2 GB: {'met' if target[1] else 'MISSED'}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
