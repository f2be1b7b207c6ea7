"""Where the time of one step goes: per-step counts and the cost of each piece.

For the sphere tow of ``examples/sphere_tow.toml`` (N = 50 and 100, 4,000 steps) and
the paper scenario (``towjax paper``: N = 50 and 100, 15,000 steps, the closed loop
with the paper-exact and the smooth fuzzy controller), each case in its own process:

- the whole run after compilation (best of ``--repeat``), its compile time, and per
  step: Newton updates, residual evaluations (one at the predictor plus one per
  update), Jacobian refreshes (each one Jacobian and one block factorisation);
- the pieces, each timed alone in a rolled loop on the case's steady state: one
  residual evaluation at a new iterate (old level fixed), one solve with the block
  factor, one Jacobian + factorisation, the step context (currents, forcing and, where
  the code caches them, the old level's terms), the predictor, the node positions, and
  one controller update;
- the model ``context + predictor + positions + controller + evaluations x residual +
  updates x solve + refreshes x (Jacobian + factor)`` against the measured step: what
  is left is the scan's and the Newton loop's own bookkeeping;
- the floor: one residual and one solve per step.

``--baseline DIR`` runs the same cases from another checkout (``PYTHONPATH=DIR``)
right after each case here, so the ratios are side by side on one machine. The cases'
code is this file's, run against the other tree's ``towjax``: DIR needs the internal
names it times (``simulation.rollout``, ``system.step_jacobian``, ``linalg.factor``,
``towjax.RUN_COMPILE_OPTIONS``; commit 9bef9ec and later). Older trees, the baseline
ed8c709 among them, are compared by whole commands (``bench_commands.py``, which also
records the run and compile times the commands report). Prints a
table and writes ``benchmarks/results/step.json`` (or ``--json PATH``).

    python benchmarks/bench_step.py [--baseline DIR] [--quick] [--repeat 3] [--json PATH]

Each case runs with the compilation cache off (``TOWJAX_CACHE_DIR=off``: the compile
column is a cold compile); ``--cached`` keeps it. Timings on a 2-core machine are
distorted several times by any other process: run it on an idle machine.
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

#: (name, body, controller mode, N, seconds simulated)
CASES = [
    ("sphere N=50", "sphere", None, 50, 400.0),
    ("sphere N=100", "sphere", None, 100, 400.0),
    ("paper exact N=50", "paper", "exact", 50, 1500.0),
    ("paper exact N=100", "paper", "exact", 100, 1500.0),
    ("paper smooth N=50", "paper", "smooth", 50, 1500.0),
    ("paper smooth N=100", "paper", "smooth", 100, 1500.0),
]


def _loop_time(fn, x, n: int) -> float:
    """Seconds per application of ``fn`` (x -> x) in a rolled ``fori_loop`` of n (best of 3)."""
    import jax

    run = jax.jit(lambda x: jax.lax.fori_loop(0, n, lambda i, v: fn(v), x)).lower(x).compile()
    jax.block_until_ready(run(x))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(run(x))
        best = min(best, time.perf_counter() - t0)
    return best / n


def _build(body: str, mode, n_segments: int):
    import dataclasses

    from towjax import presets
    from towjax.config import load_config

    if body == "sphere":
        cfg = load_config(ROOT / "examples" / "sphere_tow.toml")
        system = dataclasses.replace(cfg.system, cable=dataclasses.replace(
            cfg.system.cable, n_segments=n_segments))
        return system, None, None
    system = presets.paper(n_segments)
    loop = presets.paper_loop(presets.paper_controller(mode=mode))
    return system, presets.paper_deflections(), loop


def run_case(body: str, mode, n_segments: int, t_end: float, repeat: int) -> dict:
    """One case in this process (the tree on ``sys.path``): whole run and pieces."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    import towjax as tj
    from towjax import RUN_COMPILE_OPTIONS, linalg, simulation
    from towjax import system as sysm
    from towjax.schedules import Schedule, as_schedule
    from towjax.solver import NewtonOptions

    system, inputs, loop = _build(body, mode, n_segments)
    t0 = time.perf_counter()
    ss = tj.steady_state(system, inputs=inputs)
    steady_s = time.perf_counter() - t0
    dt = 0.1
    scheme = tj.BoxScheme()
    options = NewtonOptions()
    sched = as_schedule(inputs)
    n_out, every = int(round(t_end)), 10
    args = (system, ss.state, ss.scales, jnp.asarray(dt), sched, options, loop)
    kw = dict(scheme=scheme, n_out=n_out, every=every)
    # The whole run as one program (simulate's segments run the same loop, _advance).
    run = jax.jit(simulation.rollout, static_argnames=("scheme", "n_out", "every", "checkpoint"))
    t0 = time.perf_counter()
    compiled = run.lower(*args, **kw).compile(RUN_COMPILE_OPTIONS)
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    states, stats, status, _ = out
    n_steps = n_out * every
    iters = np.asarray(stats[0]).reshape(-1)
    facts = np.asarray(stats[2]).reshape(-1)
    step_us = 1e6 * min(runs) / n_steps

    # ---- the pieces, on the steady state ------------------------------------------
    state, scales = ss.state, ss.scales
    z_sc, _ = system.terminal.scales(scales.tension_ref, scales.speed_ref)
    y_sc = scales.y()
    u0 = sched.at(state.time)
    ctx = simulation._step_context(system, scheme, state, jnp.asarray(dt), Schedule.constant(u0))
    x_y, x_z = state.y / y_sc, state.z / z_sc
    n = 2000

    def residual(v):
        rhs, rhs_last = sysm.step_residual(v[0], v[1], system, scheme, ctx, scales)
        return (v[0] + 1e-30 * jnp.sum(rhs), v[1] + 1e-30 * jnp.sum(rhs_last))

    t_res = _loop_time(residual, (x_y, x_z), n)
    jac = sysm.step_jacobian(x_y, x_z, system, scheme, ctx, scales)
    fac = linalg.factor(jac)
    rhs0 = sysm.step_residual(x_y, x_z, system, scheme, ctx, scales)
    t_solve = _loop_time(lambda r: linalg.solve(fac, r[0], r[1]), rhs0, n)

    def refresh(v):
        f = linalg.factor(sysm.step_jacobian(v[0], v[1], system, scheme, ctx, scales))
        return (v[0] + 1e-30 * jnp.sum(f.inv_diag), v[1] + 1e-30 * jnp.sum(f.last_inv_diag))

    t_refresh = _loop_time(refresh, (x_y, x_z), 200)

    def context(s):
        c = simulation._step_context(system, scheme, s, jnp.asarray(dt), Schedule.constant(u0))
        leaves = jax.tree_util.tree_leaves(c)
        tot = sum(jnp.sum(a) for a in leaves if jnp.issubdtype(a.dtype, jnp.floating))
        return jax.tree_util.tree_map(lambda a: a + 1e-30 * tot if jnp.issubdtype(
            a.dtype, jnp.floating) else a, s)

    t_ctx = _loop_time(context, state, n)

    def predictor(s):
        y = (s.y + dt * s.ydot) / y_sc
        z = (s.z + dt * s.zdot) / z_sc
        return dataclasses.replace(s, ydot=s.ydot + 1e-30 * jnp.sum(y),
                                   zdot=s.zdot + 1e-30 * jnp.sum(z))

    t_pred = _loop_time(predictor, state, n)

    def positions(y):
        p = sysm.node_positions(system.cable, y, state.ship_position)
        return y + 1e-30 * jnp.sum(p)

    t_pos = _loop_time(positions, state.y, n)
    t_ctrl = 0.0
    if loop is not None:
        meas = system.terminal.measure(state.z, state.positions[0])
        c0 = loop.init(u0, meas, state.time)[0]

        def control(c):
            new, u = loop.update(c, jnp.asarray(400.0), jnp.asarray(dt), meas + 1e-3)
            return jax.tree_util.tree_map(lambda a: a + 1e-30 * jnp.sum(u), new)

        t_ctrl = _loop_time(control, c0, n)

    evals = float(np.mean(iters + 1))
    updates = float(np.mean(iters))
    refreshes = float(np.mean(facts))
    model = (t_ctx + t_pred + t_pos + t_ctrl + evals * t_res + updates * t_solve
             + refreshes * t_refresh) * 1e6
    us = {k: 1e6 * v for k, v in dict(residual=t_res, solve=t_solve, jacobian_factor=t_refresh,
                                      context=t_ctx, predictor=t_pred, positions=t_pos,
                                      controller=t_ctrl).items()}
    return dict(
        body=body, mode=mode, n_segments=n_segments, n_steps=n_steps, status=int(status),
        steady_s=steady_s, compile_s=compile_s, run_s=min(runs), run_s_all=runs,
        us_per_step=step_us, newton_updates_per_step=updates,
        residual_evals_per_step=evals, refreshes_per_step=refreshes,
        refreshes_total=int(facts.sum()), max_updates=int(iters.max()),
        piece_us=us, model_us=model, bookkeeping_us=step_us - model,
        floor_us=us["residual"] + us["solve"], ratio_to_floor=step_us / (us["residual"]
                                                                      + us["solve"]),
        final_depth_m=float(np.asarray(states.positions)[-1, 0, 2]),
        jax_version=jax.__version__,
    )


def _child(root: Path, case: tuple, repeat: int, cached: bool = False) -> dict:
    name, body, mode, n, t_end = case
    env = {**os.environ, "PYTHONPATH": str(root)}
    if not cached:  # cold compile times
        env["TOWJAX_CACHE_DIR"] = "off"
    cmd = [sys.executable, __file__, "--child", body, str(mode), str(n), str(t_end),
           str(repeat)]
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(root))
    if done.returncode != 0:
        hint = ("\n(the other tree lacks a name this benchmark times: compare whole "
                "commands with benchmarks/bench_commands.py)"
                if "ImportError" in done.stderr or "AttributeError" in done.stderr else "")
        raise RuntimeError(f"{name} from {root} failed:\n{done.stderr[-3000:]}{hint}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="DIR", help="another checkout to run side by side")
    ap.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    ap.add_argument("--repeat", type=int, default=3, help="whole runs per case (best of)")
    ap.add_argument("--cases", nargs="*", help="names of the cases to run (default: all)")
    ap.add_argument("--cached", action="store_true",
                    help="keep the compilation cache on (default: off, cold compile times)")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "step.json"))
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        body, mode, n, t_end, repeat = args.child
        print(json.dumps(run_case(body, None if mode == "None" else mode, int(n),
                                  float(t_end), int(repeat))))
        return
    cases = [c for c in CASES if not args.cases or c[0] in args.cases]
    if args.quick:
        cases = [(c[0], c[1], c[2], c[3], min(c[4], 100.0)) for c in cases]
    rows = []
    for case in cases:
        row = {"case": case[0], "new": _child(ROOT, case, args.repeat, args.cached)}
        if args.baseline:
            row["baseline"] = _child(Path(args.baseline).resolve(), case, args.repeat,
                                     args.cached)
            row["speedup"] = row["baseline"]["us_per_step"] / row["new"]["us_per_step"]
        rows.append(row)
        sys.stderr.write(f"  {case[0]:20s} {row['new']['us_per_step']:8.1f} us/step"
                         + (f"  (baseline {row['baseline']['us_per_step']:8.1f})"
                            if args.baseline else "") + "\n")

    pieces = ("residual", "solve", "jacobian_factor", "context", "predictor", "positions",
              "controller")
    for which in ("new", "baseline") if args.baseline else ("new",):
        print(f"\n{which}: per step (us unless noted)")
        head = (f"{'case':20s} {'step':>7s} {'compile s':>9s} {'upd':>5s} {'evals':>5s} "
                f"{'refr':>6s} " + " ".join(f"{p[:8]:>8s}" for p in pieces)
                + f" {'other':>7s} {'floor':>6s} {'x floor':>7s}")
        print(head)
        print("-" * len(head))
        for r in rows:
            m = r[which]
            print(f"{r['case']:20s} {m['us_per_step']:7.1f} {m['compile_s']:9.1f} "
                  f"{m['newton_updates_per_step']:5.2f} {m['residual_evals_per_step']:5.2f} "
                  f"{m['refreshes_per_step']:6.4f} "
                  + " ".join(f"{m['piece_us'][p]:8.1f}" for p in pieces)
                  + f" {m['bookkeeping_us']:7.1f} {m['floor_us']:6.1f} {m['ratio_to_floor']:7.2f}")
    if args.baseline:
        print(f"\n{'case':20s} {'baseline us':>11s} {'new us':>8s} {'speedup':>8s} "
              f"{'compile base s':>14s} {'compile new s':>13s}")
        for r in rows:
            print(f"{r['case']:20s} {r['baseline']['us_per_step']:11.1f} "
                  f"{r['new']['us_per_step']:8.1f} {r['speedup']:8.2f} "
                  f"{r['baseline']['compile_s']:14.1f} {r['new']['compile_s']:13.1f}")
    meta = dict(machine=platform.machine(), cpu_count=os.cpu_count(),
                python=platform.python_version(), date=time.strftime("%Y-%m-%d %H:%M"),
                load_average=os.getloadavg(), baseline=args.baseline, quick=args.quick,
                repeat=args.repeat, compilation_cache="on" if args.cached else "off")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(dict(meta=meta, cases=rows), indent=2))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
