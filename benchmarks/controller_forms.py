"""What the exact controller does with a given set of gains: chatter against the output
gain K_U, and the positional against the incremental (integral) output form in random
currents.

Two studies on the paper scenario (sine depth command, controller on at 300 s, metrics
over t >= 400 s), both forward runs only:

- ``chatter``: for a list of gain sets (the preset, the output gains K_U doubled and
  quadrupled, gains with a large K_E at several K_U, the unbounded tuning result of the
  earlier controller demonstration), the depth RMS error, max |pitch| and the RMS
  deflection rate of both surfaces (deg/s), with the paper-exact and with the smooth
  controller (one ``vmap`` over the gain sets per mode). The RMS rate measures chatter:
  tracking the command needs about 0.1 deg/s.
- ``currents``: for configurations (default ``examples/paper.toml`` and
  ``examples/paper_incremental.toml``; ``--config NAME=PATH`` for others, e.g. a
  ``tuned.toml`` of ``towjax tune``), a Monte Carlo of ``--n`` random currents
  (``towjax.montecarlo`` defaults, the same keys for every configuration) with the
  paper-exact controller: percentiles of the depth RMS error and of max |pitch|.

    python benchmarks/controller_forms.py [--segments 20] [--n 16] [--only chatter|currents]
        [--config NAME=PATH ...] [--max-current-speed 0.5] [--seed 1] [--json PATH]

Prints the tables and writes ``benchmarks/results/controller_forms.json`` (or ``--json``).
"""

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
D = math.radians

#: (name, depth K_E 1/m, K_D s/m, K_U rad/grade, pitch K_E 1/rad, K_D s/rad, K_U rad/grade)
GAIN_SETS = [
    ("preset", 6.0, 5.0, D(1.0), 3.0 / D(1), 3.0 / D(1), D(0.2)),
    ("K_U x 2", 6.0, 5.0, D(2.0), 3.0 / D(1), 3.0 / D(1), D(0.4)),
    ("K_U x 4", 6.0, 5.0, D(4.0), 3.0 / D(1), 3.0 / D(1), D(0.8)),
    ("unbounded tuning result", 36.6, 4.5, D(2.36), 8.83 / D(1), 3.89 / D(1), D(0.23)),
    ("same, depth K_U 1.2 deg", 36.6, 4.5, D(1.2), 8.83 / D(1), 3.89 / D(1), D(0.23)),
    ("depth K_E 48, K_U 0.75 deg", 48.0, 10.0, D(0.75), 3.0 / D(1), 3.0 / D(1), D(0.2)),
    ("depth K_E 48, K_U 1.0 deg", 48.0, 10.0, D(1.0), 3.0 / D(1), 3.0 / D(1), D(0.2)),
    ("depth K_E 36, K_U 1.5 deg", 36.0, 10.0, D(1.5), 3.0 / D(1), 3.0 / D(1), D(0.2)),
]


def chatter(segments: int) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from towjax import metrics
    from tuning import paths
    from tuning.controller_tuning import GAIN_PATHS
    from tuning.scenario import Scenario

    gains = jnp.asarray([row[1:] for row in GAIN_SETS])
    rows = []
    for mode in ("exact", "smooth"):
        sc = Scenario.paper(segments, mode=mode)

        def run(g, sc=sc):
            gains = {p: g[i] for i, p in enumerate(GAIN_PATHS)}
            tr = sc.trajectory(params=paths.assign(sc.loop.params, gains))
            w = metrics.window(tr, sc.t_from)
            u = jnp.concatenate([tr.deflections[:1], tr.step_deflections], axis=0)
            rate = jnp.diff(u, axis=0) / tr.dt
            sw = (jnp.arange(1, u.shape[0]) * tr.dt >= sc.t_from).astype(float)[:, None]
            rms_rate = jnp.sqrt(jnp.sum(sw * rate**2, axis=0) / jnp.sum(sw))
            return (metrics.depth_rms(tr, sc.t_from),
                    jnp.max(jnp.where(w > 0, jnp.abs(tr.pitch), 0.0)), rms_rate, tr.status)

        t0 = time.perf_counter()
        out = [np.asarray(o) for o in jax.jit(jax.vmap(run))(gains)]
        wall = time.perf_counter() - t0
        for (name, *_), rms, pitch, rate, status in zip(GAIN_SETS, *out, strict=True):
            rows.append(dict(gains=name, mode=mode, depth_rms_m=float(rms),
                             pitch_max_deg=math.degrees(float(pitch)),
                             main_rate_rms_deg_s=math.degrees(float(rate[0])),
                             tail_rate_rms_deg_s=math.degrees(float(rate[1])),
                             status=int(status), batch_wall_s=wall))
    return rows


def currents(segments: int, n: int, configs: dict[str, Path], seed: int = 1,
             max_current_speed: float = 0.5) -> list[dict]:
    from towjax import montecarlo as mc
    from towjax.config import config_from_dict, distribution_for_config, read_toml

    rows = []
    for name, path in configs.items():
        data = read_toml(path)
        data.setdefault("cable", {})["n_segments"] = segments
        cfg = config_from_dict(data, source=str(path))
        dist, passes, _ = distribution_for_config(cfg, max_current_speed=max_current_speed)
        t0 = time.perf_counter()
        res = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=n, key=seed, dt=cfg.dt,
                            distribution=dist, steady_passes=passes,
                            t_end=cfg.t_end, output_interval=cfg.output_interval,
                            t_from=400.0, chunk=n)
        m = res.metrics
        rms, pitch = m["depth_rms_error_m"], m["pitch_max_abs_deg"]
        rows.append(dict(config=name, path=str(path), output_form=cfg.loop.params.output_form,
                         n=n, failed=int(res.failed.sum()),
                         depth_rms_p50_m=float(np.nanpercentile(rms, 50)),
                         depth_rms_p95_m=float(np.nanpercentile(rms, 95)),
                         depth_rms_max_m=float(np.nanmax(rms)),
                         pitch_max_p50_deg=float(np.nanpercentile(pitch, 50)),
                         pitch_max_p95_deg=float(np.nanpercentile(pitch, 95)),
                         wall_s=time.perf_counter() - t0))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=20)
    ap.add_argument("--n", type=int, default=16, help="random currents (currents study)")
    ap.add_argument("--only", choices=("chatter", "currents"))
    ap.add_argument("--max-current-speed", type=float, default=0.5, metavar="V",
                    help="currents study: upper bound of the mean current speed, m/s")
    ap.add_argument("--seed", type=int, default=1, help="currents study: the key")
    ap.add_argument("--config", action="append", default=[], metavar="NAME=PATH",
                    help="a configuration for the currents study (repeatable; default: "
                         "the paper's positional and the incremental example)")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "controller_forms.json")
    args = ap.parse_args()
    configs = {"positional (paper)": ROOT / "examples" / "paper.toml",
               "incremental (example)": ROOT / "examples" / "paper_incremental.toml"}
    if args.config:
        configs = dict(c.split("=", 1) for c in args.config)
        configs = {k: Path(v) for k, v in configs.items()}
    t0 = time.perf_counter()
    result: dict = dict(settings=dict(segments=args.segments, n=args.n, seed=args.seed,
                                      max_current_speed=args.max_current_speed,
                                      configs={k: str(v) for k, v in configs.items()}),
                        machine=platform.platform())
    if args.only in (None, "chatter"):
        result["chatter"] = chatter(args.segments)
        print(f"{'gains':28s} {'mode':6s} {'depth RMS m':>11s} {'max|pitch|°':>11s} "
              f"{'main °/s':>9s} {'tail °/s':>9s}")
        for r in result["chatter"]:
            print(f"{r['gains']:28s} {r['mode']:6s} {r['depth_rms_m']:11.4f} "
                  f"{r['pitch_max_deg']:11.3f} {r['main_rate_rms_deg_s']:9.3f} "
                  f"{r['tail_rate_rms_deg_s']:9.3f}")
    if args.only in (None, "currents"):
        result["currents"] = currents(args.segments, args.n, configs, args.seed,
                                      args.max_current_speed)
        print(f"{'configuration':24s} {'depth RMS p50':>13s} {'p95':>7s} {'max':>7s} "
              f"{'max|pitch| p95':>14s} {'failed':>6s}")
        for r in result["currents"]:
            print(f"{r['config']:24s} {r['depth_rms_p50_m']:13.3f} {r['depth_rms_p95_m']:7.3f} "
                  f"{r['depth_rms_max_m']:7.3f} {r['pitch_max_p95_deg']:14.3f} {r['failed']:6d}")
    result["wall_s"] = time.perf_counter() - t0
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json} ({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
