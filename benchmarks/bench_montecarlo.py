"""Benchmark of batched Monte Carlo runs (issue #6): throughput against the batch size.

The paper preset (N = 50 by default) with the paper-exact fuzzy controller and random
Gauss-Markov currents (the default distribution of docs/monte-carlo.md). To keep the
benchmark short every scenario is 60 s (600 steps of 0.1 s) with the controller and
the sine command on from t = 0 (period 60 s, amplitude 10 m), so the whole run is the
closed-loop phase of the paper scenario (the part that costs Newton iterations).

Cases (each compiled once, then timed after a warm-up; best of ``--repeat`` runs or of
as many as fill 3 s, whichever is more):

- ``unbatched``: one scenario, ``jax.jit`` of :func:`towjax.montecarlo.run_scenario`
  with the default Newton options (what ``towjax.simulate`` does for one run);
- ``select B=8``: ``jax.vmap`` of the same function without ``batch_axis``: under
  ``vmap`` the chord Newton's ``lax.cond`` becomes a ``select`` (a Jacobian for every
  member at every iteration);
- ``montecarlo B``: :func:`towjax.montecarlo.montecarlo` with ``chunk = n = B`` on one
  CPU device (``TOWJAX_CPU_DEVICES=1``) for B = 1, 8, 32, 128 (``batch_axis`` set:
  a Jacobian only for a member that needs one) at the CPU default of one lane (each
  scenario unbatched, one after another: ``lax.map``), B = 32 in ``vmap`` groups of
  8 lanes ("8 lanes": four groups one after another), and B = 32, 128 as one ``vmap``
  of all B ("pure vmap");
- ``K devices B``: the same with towjax's default of one CPU device per core (K, in
  a subprocess each): ``shard_map`` over K devices, B/K scenarios each, one after
  another. This is what ``towjax.montecarlo`` does by default on a K-core machine.

Throughput is scenario-steps per second of run time (after compile); the memory is
XLA's estimate of the compiled chunk's buffers (arguments, outputs, temporaries) per
lane, about what one scenario in flight costs (the JSON also has it per scenario of
the chunk). Writes ``benchmarks/results/montecarlo.json``.

    python benchmarks/bench_montecarlo.py [--segments 50] [--t-end 60] [--quick]
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setup(n_segments: int, t_end: float):
    from towjax import presets
    from towjax.closed_loop import ControlLoop, SineDepthCommand

    system = presets.paper(n_segments)
    loop = ControlLoop(presets.paper_controller(mode="exact"),
                       SineDepthCommand(h0=presets.PAPER_DEPTH, amplitude=10.0, period=60.0,
                                        start=0.0), 0.0)
    kw = dict(dt=0.1, t_end=float(t_end), output_interval=1.0, t_from=0.0)
    return system, loop, presets.paper_deflections(), kw


#: Each case is repeated until its timed runs add up to this many seconds (short runs
#: are noisy: B = 1 runs 600 steps in about 0.1 s).
MIN_TIMED_S = 3.0


def _best(fn, repeat: int) -> float:
    """Best of at least ``repeat`` runs, and of as many as fit in MIN_TIMED_S."""
    times = []
    while len(times) < repeat or sum(times) < MIN_TIMED_S:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_montecarlo(b: int, n_segments: int, t_end: float, repeat: int,
                     lanes: int | None = None) -> dict:
    from towjax import montecarlo as mc

    system, loop, u0, kw = _setup(n_segments, t_end)
    kw.update(n=b, key=0, chunk=b, lanes=lanes)
    res = mc.montecarlo(system, loop, u0, **kw)  # compile + first run
    runs = [res.info["run_s"]]
    while len(runs) < repeat or sum(runs) < MIN_TIMED_S:
        runs.append(mc.montecarlo(system, loop, u0, **kw).info["run_s"])
    steps = res.info["steps_per_scenario"]
    run_s = min(runs)
    lanes = res.info["lanes"]
    label = "" if lanes == 1 else " (pure vmap)" if lanes == b else f" ({lanes} lanes)"
    return dict(case=f"montecarlo B={b}{label}",
                batch=b, lanes=lanes, devices=res.info["n_devices"],
                compile_s=res.info["compile_s"], run_s=run_s,
                scenario_steps_per_s=b * steps / run_s,
                bytes_per_scenario=res.info["bytes_per_scenario"],
                bytes_per_lane=res.info["bytes_per_lane"],
                failed=int(res.failed.sum()),
                newton_mean_iterations=float(res.metrics["newton_mean_iterations"].mean()))


def bench_plain(b: int | None, n_segments: int, t_end: float, repeat: int) -> dict:
    """``b`` None: one unbatched scenario; else ``vmap`` without ``batch_axis``."""
    import jax
    import numpy as np

    from towjax import RUN_COMPILE_OPTIONS
    from towjax import montecarlo as mc

    system, loop, u0, kw = _setup(n_segments, t_end)
    dist = mc.default_distribution()
    spec = mc.RunSpec(dt=kw["dt"], t_end=kw["t_end"], t_from=0.0)
    thetas, keys = mc.draw(dist, 0, b or 1)

    def one(th, k):
        return mc.run_scenario(system, loop, u0, dist, th, k, spec)[0]["depth_rms_error_m"]

    if b is None:
        fn, args = jax.jit(one), ({k: v[0] for k, v in thetas.items()}, keys[0])
    else:
        fn, args = jax.jit(jax.vmap(one)), (thetas, keys)
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile(RUN_COMPILE_OPTIONS)
    compile_s = time.perf_counter() - t0
    compiled(*args).block_until_ready()
    run_s = _best(lambda: compiled(*args).block_until_ready(), repeat)
    mem = compiled.memory_analysis()
    nb = b or 1
    total = mem.temp_size_in_bytes + mem.output_size_in_bytes + mem.argument_size_in_bytes
    steps = int(round(kw["t_end"] / kw["dt"]))
    return dict(case="unbatched" if b is None else f"select (plain vmap) B={b}", batch=nb,
                devices=1, compile_s=compile_s, run_s=run_s,
                scenario_steps_per_s=nb * steps / run_s, bytes_per_scenario=total / nb,
                bytes_per_lane=total / nb,
                failed=None, newton_mean_iterations=None, checksum=float(np.sum(
                    np.asarray(compiled(*args)))))


def _child(args) -> None:
    """Run one case and print its JSON (this process has the device count set)."""
    if args.case == "montecarlo":
        out = bench_montecarlo(args.batch, args.segments, args.t_end, args.repeat,
                               args.lanes or None)
    elif args.case == "unbatched":
        out = bench_plain(None, args.segments, args.t_end, args.repeat)
    else:
        out = bench_plain(args.batch, args.segments, args.t_end, args.repeat)
    print("RESULT " + json.dumps(out))


def _spawn(case: str, batch: int, args, devices: int = 1, lanes: int = 0) -> dict:
    env = dict(os.environ, TOWJAX_CPU_DEVICES=str(devices))  # towjax._xla reads it
    cmd = [sys.executable, __file__, "--child", case, "--batch", str(batch), "--segments",
           str(args.segments), "--t-end", str(args.t_end), "--repeat", str(args.repeat),
           "--lanes", str(lanes)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(f"{case} B={batch} failed:\n{p.stderr[-3000:]}")
    line = next(x for x in p.stdout.splitlines() if x.startswith("RESULT "))
    out = json.loads(line[len("RESULT "):])
    out["process_wall_s"] = time.perf_counter() - t0
    if devices > 1:
        out["case"] = f"{devices} devices B={batch}"
    return out


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=50)
    ap.add_argument("--t-end", type=float, default=60.0, help="simulated s per scenario")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="B = 1, 8, 32 only, no select case")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "montecarlo.json"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--batch", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--lanes", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        args.case = args.child
        _child(args)
        return 0

    t_start = time.perf_counter()
    rows = [_spawn("unbatched", 1, args)]
    if not args.quick:
        rows.append(_spawn("select", 8, args))
    for b in (1, 8, 32) if args.quick else (1, 8, 32, 128):
        rows.append(_spawn("montecarlo", b, args))
    rows.append(_spawn("montecarlo", 32, args, lanes=8))
    for b in () if args.quick else (32, 128):
        rows.append(_spawn("montecarlo", b, args, lanes=b))
    cores = _cores()
    if cores > 1:
        for b in (8, 32) if args.quick else (8, 32, 128):
            rows.append(_spawn("montecarlo", b, args, devices=cores))
    base = next(r for r in rows if r["case"] == "montecarlo B=1")["scenario_steps_per_s"]
    unb = rows[0]["scenario_steps_per_s"]
    for r in rows:
        r["vs_montecarlo_B1"] = r["scenario_steps_per_s"] / base
        r["vs_unbatched"] = r["scenario_steps_per_s"] / unb

    head = (f"{'case':30s} {'lanes':>5s} {'compile s':>9s} {'run s':>8s} {'scen-steps/s':>12s} "
            f"{'x MC B=1':>8s} {'x unbatched':>11s} {'MB/lane':>8s}")
    print(f"Monte Carlo throughput: paper preset N = {args.segments}, {args.t_end:g} s "
          f"({int(round(args.t_end / 0.1))} steps) per scenario, random currents")
    print(head)
    for r in rows:
        mb = r["bytes_per_lane"]
        print(f"{r['case']:30s} {r.get('lanes', ''):>5} {r['compile_s']:9.1f} {r['run_s']:8.3f} "
              f"{r['scenario_steps_per_s']:12.0f} {r['vs_montecarlo_B1']:8.2f} "
              f"{r['vs_unbatched']:11.2f} {'' if mb is None else f'{mb / 1e6:8.2f}'}")
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version()},
           "settings": {"n_segments": args.segments, "t_end_s": args.t_end, "dt_s": 0.1,
                        "repeat": args.repeat},
           "rows": rows, "wall_s": time.perf_counter() - t_start}
    try:
        import jax

        out["machine"]["jax"] = jax.__version__
    except ImportError:  # pragma: no cover
        pass
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path} ({out['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
