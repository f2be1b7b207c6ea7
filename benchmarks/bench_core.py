"""Benchmark of the cable step with a point body (issue #2) and with the paper's vehicle (#3).

For N = 25, 50, 100, 200 segments, 10,000 steps of 0.1 s of the sphere tow of
``examples/sphere_tow.toml`` (speed ramp 3.14 -> 2.0 m/s at 10..20 s), and the
example itself (N = 100, 4,000 steps): compile time, wall time per step after
compile, real-time factor, Newton iterations and factorisations per step, and
peak resident memory. Also the paper preset (the 6-DOF vehicle at fixed
deflections 7 / 0.4 deg), N = 50 and 100, 15,000 steps, and the same with the
main wing swept sinusoidally (7 +- 1 deg, period 600 s) so that the vehicle
moves. Each case runs in its own process so that compile caches and peak memory
do not leak between cases.

    python benchmarks/bench_core.py [--quick] [--json benchmarks/results/core.json]

Prints a table and writes JSON. Targets (2-core CPU): the example in <= 1.0 s after
compile; compile <= 20 s; time per step linear in N (issue #2); the paper preset
at N = 50, 15,000 steps in <= 2 s after compile (issue #3).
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

ROOT = Path(__file__).resolve().parents[1]


def run_case(n_segments: int, n_steps: int, scheme: str, body: str = "sphere") -> dict:
    import jax
    import jax.numpy as jnp

    import towjax as tj

    if body.startswith("paper"):
        system = tj.presets.paper(n_segments)
        inputs = tj.presets.paper_deflections()
        if body == "paper_sine":  # main wing 7 +- 1 deg, period 600 s: a moving vehicle
            t = jnp.linspace(0.0, n_steps * 0.1, 301)
            main = inputs[0] + jnp.deg2rad(1.0) * jnp.sin(2 * jnp.pi * t / 600.0)
            inputs = tj.Schedule(times=t, values=jnp.stack(
                [main, jnp.full_like(t, inputs[1])], axis=1))
    else:
        ship = tj.ShipMotion(speed_times=jnp.array([10.0, 20.0]),
                             speeds=jnp.array([3.14, 2.0]))
        system = tj.TowSystem(
            cable=tj.Cable(length=600.0, diameter=0.015, mass_per_length=2.5, EA=1e7,
                           Cdn=1.5, Cdt=0.01, n_segments=n_segments),
            terminal=tj.PointBody(), ship=ship)
        inputs = None
    t0 = time.perf_counter()
    ss = tj.steady_state(system, inputs=inputs)
    steady_s = time.perf_counter() - t0
    sch = tj.BoxScheme() if scheme == "box" else tj.GeneralizedAlpha(0.5)
    dt = 0.1
    kw = dict(dt=dt, t_end=n_steps * dt, output_interval=1.0, scheme=sch, inputs=inputs)
    r = tj.simulate(system, ss, **kw)
    # Reruns reuse the compiled program; this machine's timings vary by ~30 % from run
    # to run (shared host), so the best of four is reported.
    runs = [r.run_s]
    for _ in range(3):
        t1 = time.perf_counter()
        runs.append(tj.simulate(system, ss, **kw).run_s)
        rerun_s = time.perf_counter() - t1
    run_s = min(runs)
    return dict(
        body=body, n_segments=n_segments, n_steps=n_steps, scheme=scheme,
        steady_s=steady_s, compile_s=r.compile_s, run_s=run_s, rerun_total_s=rerun_s,
        run_s_all=runs,
        us_per_step=1e6 * run_s / n_steps, real_time_factor=n_steps * dt / run_s,
        newton_iterations_per_step=float(r.newton_iterations.mean()),
        factorizations=int(r.factorizations.sum()),
        peak_rss_MB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        final_depth_m=float(r.depth[-1]), jax_version=jax.__version__,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke test)")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "core.json"))
    ap.add_argument("--case", nargs=4, metavar=("N", "STEPS", "SCHEME", "BODY"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.case:
        n, steps, scheme, body = args.case
        print(json.dumps(run_case(int(n), int(steps), scheme, body)))
        return

    steps = 1000 if args.quick else 10_000
    cases = [(n, steps, "box", "sphere") for n in (25, 50, 100, 200)]
    cases += [(100, steps, "generalized_alpha", "sphere"), (100, 4000, "box", "sphere")]
    paper_steps = 1500 if args.quick else 15_000
    cases += [(50, paper_steps, "box", "paper"), (100, paper_steps, "box", "paper"),
              (50, paper_steps, "box", "paper_sine")]
    rows = []
    for n, st, sch, body in cases:
        out = subprocess.run([sys.executable, __file__, "--case", str(n), str(st), sch, body],
                             capture_output=True, text=True, check=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        sys.stderr.write(f"  {body:10s} N={n:4d} steps={st:6d} {sch:18s} "
                         f"{r['us_per_step']:8.1f} us/step\n")

    head = (f"{'body':>10} {'N':>5} {'steps':>6} {'scheme':>18} {'compile s':>9} {'run s':>7} "
            f"{'us/step':>8} {'us/step/N':>9} {'RTF':>7} {'Newton it':>9} {'factors':>7} "
            f"{'peak MB':>8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['body']:>10} {r['n_segments']:>5} {r['n_steps']:>6} {r['scheme']:>18} "
              f"{r['compile_s']:9.2f} "
              f"{r['run_s']:7.3f} {r['us_per_step']:8.1f} "
              f"{r['us_per_step'] / r['n_segments']:9.2f} {r['real_time_factor']:7.0f} "
              f"{r['newton_iterations_per_step']:9.2f} {r['factorizations']:7d} "
              f"{r['peak_rss_MB']:8.0f}")
    example = [r for r in rows if r["n_steps"] == 4000][0]
    paper50 = [r for r in rows if r["body"] == "paper" and r["n_segments"] == 50][0]
    print(f"\nexample (N = 100, 4,000 steps): {example['run_s']:.3f} s after compile "
          f"(target <= 1.0 s), compile {example['compile_s']:.1f} s (target <= 20 s)")
    print(f"paper preset (N = 50, {paper50['n_steps']:,} steps): {paper50['run_s']:.3f} s after "
          f"compile (target <= 2 s for 15,000), compile {paper50['compile_s']:.1f} s")
    meta = dict(machine=platform.machine(), processor=platform.processor(),
                cpu_count=os.cpu_count(), python=platform.python_version(),
                date=time.strftime("%Y-%m-%d"), xla_flags=os.environ.get("XLA_FLAGS", ""))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(dict(meta=meta, cases=rows), indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
