"""``towjax montecarlo``: many closed-loop runs of a configuration with random currents."""

import argparse
import math

from towjax import montecarlo as mc
from towjax.cli.common import config_data, finite, info, output_dir
from towjax.config import config_from_dict, distribution_for_config
from towjax.errors import ConfigError
from towjax.files import write_csv, write_json
from towjax.paper import loop_limit_deg, metrics_window_start
from towjax.plotting import (
    import_in_background,
    plot_fan_chart,
    plot_metric_histograms,
    save_figure,
)


def _uniform_param(text: str):
    """``PATH=LO,HI`` of ``--param`` -> (path, Uniform(LO, HI))."""
    path, sep, rng = text.partition("=")
    parts = rng.split(",")
    try:
        lo, hi = (float(x) for x in parts) if sep and len(parts) == 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ConfigError("--param", text, "must be PATH=LO,HI with finite LO <= HI, e.g. "
                          "system.terminal.mass=520,540")
    return path.strip(), mc.Uniform(lo, hi)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """``towjax montecarlo CONFIG --n N --out DIR``: scenarios with random currents."""
    for name, value in (("--n", args.n), ("--chunk", args.chunk)):
        if value < 1:
            raise ConfigError(name, value, "must be an integer >= 1")
    if args.ship_speed is not None and args.ship_speed[0] > args.ship_speed[1]:
        raise ConfigError("--ship-speed", " ".join(f"{v:g}" for v in args.ship_speed),
                          "must be LO HI with LO <= HI")
    data = config_data(args.config, args.segments, args.t_end)
    cfg = config_from_dict(data, source=args.config)
    seabed = (None if args.seabed_depth is None
              else finite("--seabed-depth", args.seabed_depth, positive=True))
    params = dict(_uniform_param(t) for t in args.param or ())
    if args.ship_speed is not None:
        lo, hi = (finite("--ship-speed", v, positive=True) for v in args.ship_speed)
        params["system.ship.speeds"] = mc.mc.Uniform(lo, hi)
    dist, passes, what = distribution_for_config(
        cfg, max_current_speed=args.max_current_speed, parameters=params)
    limit = None
    if cfg.loop is not None:
        t_from = metrics_window_start(cfg.loop, cfg.t_end)
        if t_from is None:
            raise ConfigError("simulation.t_end", cfg.t_end, "must reach the controller's "
                              f"switch-on at controller.start_s = {cfg.loop.start_time:g} s")
        if hasattr(cfg.loop.params, "delta_max"):
            limit = math.radians(loop_limit_deg(cfg.loop))
    else:
        t_from = 0.0
        info("no [controller]: open-loop runs (the depth command is the body's own depth)")
    interval = cfg.output_interval or cfg.dt
    info(f"Monte Carlo of {args.n} scenarios from {args.config}: "
          f"N = {cfg.system.cable.n_segments}, t_end = {cfg.t_end:g} s, metrics from "
          f"{t_from:g} s; {what}" + (f"; {', '.join(params)}" if params else ""))
    out = output_dir(args.out)
    if cfg.output.plots:
        import_in_background()  # matplotlib, while the runs compute
    res = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=args.n, key=args.seed,
                        distribution=dist, dt=cfg.dt, t_end=cfg.t_end, output_interval=interval,
                        t_from=t_from, scheme=cfg.scheme, options=cfg.newton,
                        seabed_depth=seabed, limit=limit, chunk=args.chunk, series=True,
                        steady_passes=passes, progress=not args.no_progress)
    run_info = res.info
    info(f"{args.n} scenarios in {run_info['wall_s']:.1f} s (compile "
         f"{run_info['compile_s']:.1f} s, {run_info['n_devices']} device(s), chunk "
         f"{run_info['chunk']}; {run_info['scenario_steps_per_s']:.0f} scenario-steps/s)")
    summary = mc.summarize(res)
    write_csv(out / "metrics.csv", mc.to_columns(res))
    report = {"config": str(args.config), "n": args.n, "seed": args.seed,
              "distribution": what, "varied_parameters": sorted(res.parameters),
              "settings": {**cfg.settings(), "n_segments": cfg.system.cable.n_segments,
                           "metrics_from_s": t_from, "seabed_depth_m": seabed,
                           "steady_passes": passes},
              **summary, "run": run_info}
    write_json(out / "summary.json", report)
    written = ["metrics.csv", "summary.json"]
    if cfg.output.plots:
        ok = ~res.failed
        fig = plot_fan_chart(res.t, res.series["depth"][ok], res.series["depth_command"][ok],
                             title=f"Depth of {int(ok.sum())} scenarios ({res.n - int(ok.sum())}"
                             " failed)")
        save_figure(fig, out / "fan_chart.png", close=True)
        fig = plot_metric_histograms(res.metrics, title=f"{int(ok.sum())} scenarios")
        save_figure(fig, out / "histograms.png", close=True)
        written += ["fan_chart.png", "histograms.png"]
    print(mc.summary_table(summary, title=f"Monte Carlo, {args.n} scenarios "
                           f"(t >= {t_from:g} s) -> {out}/{{{','.join(written)}}}"))
    return 0 if summary["n_ok"] > 0 else 1


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``montecarlo`` on the ``towjax`` subparsers."""
    p = sub.add_parser("montecarlo", help="many closed-loop runs with random currents",
                       description="Run N scenarios of CONFIG.toml with random currents "
                       "(and any --param), batched and chunked over all devices; write "
                       "metrics.csv (one row per scenario), summary.json, fan_chart.png and "
                       "histograms.png to DIR. Without a [current] section the default "
                       "distribution of docs/monte-carlo.md is sampled.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--n", type=int, default=256, help="number of scenarios (default 256)")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--chunk", type=int, default=32,
                   help="scenarios per compiled batch (default 32): bounds the memory")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--seabed-depth", type=float, metavar="M",
                   help="water depth, m: report the minimum clearance under the vehicle")
    p.add_argument("--t-end", type=float, metavar="S", help="override simulation.t_end, s")
    p.add_argument("--segments", type=int, metavar="N", help="override cable.n_segments")
    p.add_argument("--max-current-speed", type=float, default=0.5, metavar="V",
                   help="upper bound of the random mean current speed, m/s (default 0.5)")
    p.add_argument("--ship-speed", type=float, nargs=2, metavar=("LO", "HI"),
                   help="also draw the ship speed uniformly on [LO, HI], m/s")
    p.add_argument("--param", action="append", metavar="PATH=LO,HI",
                   help="also draw this leaf of the system or loop uniformly, e.g. "
                   "system.terminal.mass=520,540 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=cmd_montecarlo)
