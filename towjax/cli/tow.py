"""``towjax steady``, ``towjax run`` and ``towjax paper``: a configured tow, its steady
state, a time-domain run with output files, and the paper's closed-loop scenario."""

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import towjax
from towjax import paper
from towjax.cli.common import (
    check_netcdf,
    finite,
    fixed,
    info,
    output_dir,
    table,
    vehicle_rows,
    write_netcdf,
)
from towjax.config import MAX_SEGMENTS, RunConfig, load_config, make_scheme
from towjax.errors import ConfigError, RunInterrupted
from towjax.files import jsonable, write_csv, write_json
from towjax.plotting import (
    import_in_background,
    plot_cable_snapshots,
    plot_steady_shape,
    plot_time_histories,
    save_figure,
)
from towjax.postprocess import steady_shape, steady_summary
from towjax.status import OK
from towjax.trajectory import STATUS_TEXT


def _steady_rows(s: dict[str, Any]) -> list[tuple[str, str, str]]:
    return [
        ("ship speed", f"{s['ship_speed_m_s']:.3f}", "m/s"),
        ("body depth", f"{s['depth_m']:.2f}", "m"),
        ("layback", f"{s['layback_m']:.2f}", "m"),
        ("top tension (ship)", f"{s['top_tension_N']:.1f}", "N"),
        ("bottom tension (body)", f"{s['bottom_tension_N']:.1f}", "N"),
        ("top angle", f"{s['top_angle_deg']:.2f}", "deg below horizontal"),
        ("bottom angle", f"{s['bottom_angle_deg']:.2f}", "deg below horizontal"),
        *vehicle_rows(s),
        ("segments", f"{s['n_segments']:d}", ""),
    ]


def _steady(cfg: RunConfig):
    """The steady state of ``cfg`` and its summary; logs the wall time to stderr."""
    n = cfg.system.cable.n_segments
    info(f"steady state ({n} segments) ...")
    t0 = time.perf_counter()
    steady = towjax.steady_state(cfg.system, scheme=cfg.scheme, inputs=cfg.inputs)
    wall = time.perf_counter() - t0
    info(f"steady state done in {wall:.1f} s "
          f"({int(steady.newton_iterations)} Newton iterations)")
    return steady, steady_summary(steady, cfg.system, cfg.inputs), wall


def cmd_steady(args: argparse.Namespace) -> int:
    """``towjax steady``: print the steady tow of a configuration."""
    cfg = load_config(args.config)
    steady, summary, _ = _steady(cfg)
    if args.shape_csv:
        write_csv(Path(args.shape_csv), steady_shape(steady, cfg.system))
        info(f"wrote {args.shape_csv}")
    if args.png:
        save_figure(plot_steady_shape(steady, cfg.system), args.png, close=True)
        info(f"wrote {args.png}")
    if args.json:
        print(json.dumps(jsonable(summary)))
    else:
        print(table(_steady_rows(summary), title=f"Steady tow: {args.config}"))
    return 0


#: The files ``towjax run`` writes into its output directory.
RUN_FILES = ("timeseries.csv", "summary.json", "results.npz", "results.nc",
             "time_histories.png", "cable_snapshots.png")


def cmd_run(args: argparse.Namespace) -> int:
    """``towjax run``: steady state, simulation, output files."""
    check_netcdf(args)
    cfg = load_config(args.config)
    if args.t_end is not None:
        cfg = dataclasses.replace(cfg, t_end=args.t_end)
    if args.gen_alpha is not None:
        cfg = dataclasses.replace(cfg, scheme=make_scheme(
            "generalized_alpha", args.gen_alpha, field="--gen-alpha", rho_field="--gen-alpha"))
    out = args.out if args.out is not None else cfg.output.directory
    if out is None:
        raise ConfigError("--out", None, "give --out DIR (or output.directory in the config)")
    if args.out is None:
        out = output_dir(out, "output.directory")
        # A directory named in a config file may be anywhere: results there are only
        # replaced when asked (an explicit --out is the request itself).
        old = [name for name in RUN_FILES if (out / name).exists()]
        if old and not args.force:
            raise ConfigError("output.directory", str(out), f"holds the results of an "
                              f"earlier run ({', '.join(old)}): give --force to replace "
                              "them, or --out DIR")
    else:
        out = output_dir(out)

    towjax.compile_ahead(cfg.problem())  # the run's program, while the steady state is solved
    if cfg.output.plots:
        import_in_background()  # matplotlib, while the run computes
    steady, steady_summary, steady_s = _steady(cfg)
    n_steps = int(round(cfg.t_end / cfg.dt))
    info(f"simulating {cfg.t_end:g} s in {n_steps} steps of {cfg.dt:g} s "
          f"({cfg.scheme.name} scheme); compiling ...")
    interrupt = None
    try:
        res = towjax.solve(cfg.problem(steady), throw=False, progress=not args.no_progress)
    except RunInterrupted as exc:  # Ctrl-C: keep what was computed
        if exc.results is None:
            raise
        interrupt, res = exc, exc.results
    info(f"compile {res.compile_s:.1f} s, run {res.run_s:.1f} s "
          f"({1e6 * res.run_s / max(len(res.step_t), 1):.0f} us per step)")
    if res.status != OK:  # the files hold what was computed, up to the failure
        res = res.until_failure()
        what = ("interrupted" if interrupt is not None else
                f"step failed at t = {res.failure['time']:g} s ({STATUS_TEXT[res.status]})")
        info(f"{what}: writing the {len(res.t)} outputs up to t = {res.t[-1]:g} s")

    columns = res.timeseries()
    metrics: dict[str, Any] = {}
    if cfg.loop is not None:
        cmd = res.depth_command
        names = list(columns)
        i = names.index("depth_m") + 1
        columns = {k: columns[k] for k in names[:i]} | {"depth_cmd_m": cmd} | {
            k: columns[k] for k in names[i:]}
        from_s = paper.metrics_window_start(cfg.loop, float(res.t[-1]))
        if from_s is None:
            info(f"the run ends before the controller's switch-on at "
                  f"{float(cfg.loop.start_time):g} s: no control metrics")
        elif res.status == OK:
            metrics = {"metrics_from_s": from_s,
                       **paper.paper_metrics(res, limit_deg=paper.loop_limit_deg(cfg.loop),
                                             from_s=from_s)}
    write_csv(out / "timeseries.csv", columns)
    res.save(out / "results.npz")
    if args.netcdf:
        write_netcdf(res, out, args.config, {"command": "towjax run",
                                              "requested_t_end_s": float(cfg.t_end),
                                              "steady": steady_summary, **metrics})
    summary = {
        **res.summary(),
        "requested_t_end_s": float(cfg.t_end),
        "failure": res.failure,
        "steady": steady_summary,
        "steady_s": steady_s,
        "compile_s": res.compile_s,
        "run_s": res.run_s,
        "config": str(args.config),
        "settings": cfg.settings(),
        "towjax_version": towjax.__version__,
        **metrics,
    }
    write_json(out / "summary.json", summary)
    if cfg.output.plots:
        save_figure(plot_time_histories(res), out / "time_histories.png", close=True)
        save_figure(plot_cable_snapshots(res, times=cfg.output.snapshot_times),
                    out / "cable_snapshots.png", close=True)
    info(f"wrote {out.resolve()}/ ({', '.join(n for n in RUN_FILES if (out / n).exists())})")

    s = res.summary()
    rows = [
        ("duration", f"{s['t_end_s']:g}", "s"),
        ("steps", f"{s['n_steps']:d}", f"(dt = {cfg.dt:g} s, {cfg.scheme.name})"),
        ("segments", f"{s['n_segments']:d}", ""),
        ("steady depth", f"{steady_summary['depth_m']:.2f}", "m"),
        ("final depth", f"{s['final_depth_m']:.2f}", "m"),
        ("final layback", f"{s['final_layback_m']:.2f}", "m"),
        ("max top tension", f"{s['max_top_tension_N']:.1f}", "N"),
        ("min bottom tension", f"{s['min_bottom_tension_N']:.1f}", "N"),
        *[(f"final {label}", value, unit) for label, value, unit in vehicle_rows(s, "final_")],
        *([("max |pitch|", fixed(s["max_abs_pitch_deg"], 4), "deg")]
          if "max_abs_pitch_deg" in s else []),
        ("Newton iterations", f"{s['newton_mean_iterations']:.2f}",
         f"mean per step (max {s['newton_max_iterations']})"),
        *([("depth RMS error", f"{metrics['depth_rms_error_m']:.4f}",
            f"m (t >= {metrics['metrics_from_s']:g} s)"),
           ("depth max error", f"{metrics['depth_max_error_m']:.4f}", "m")]
          if metrics else []),
        ("compile / run", f"{res.compile_s:.1f} / {res.run_s:.1f}", "s"),
        ("status", "ok" if res.status == OK else
         f"{'INTERRUPTED' if interrupt is not None else 'FAILED'} ({res.status})",
         STATUS_TEXT[res.status] if res.status != OK else ""),
    ]
    print(table(rows, title=f"Run: {args.config} -> {out}/"))
    if interrupt is not None:
        raise interrupt
    res.raise_for_status()
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    """``towjax paper --out DIR [--config FILE]``: the paper's scenario, Figs. 5-8, metrics."""
    check_netcdf(args)
    if args.config is not None:
        for flag, value in (("--segments", args.segments), ("--mode", args.mode),
                            ("--table", args.table), ("--controller", args.controller)):
            if value is not None:
                raise ConfigError(flag, value, "cannot be combined with --config (set it in "
                                  "the configuration: cable.n_segments, [controller])")
        cfg = load_config(args.config)
        if args.t_end is not None:
            cfg = dataclasses.replace(cfg, t_end=args.t_end)
        if cfg.loop is None:
            raise ConfigError("controller", None, f"{args.config} has no [controller] section "
                              '(type "fuzzy" or "pid"): towjax paper needs a closed loop')
        from_s = paper.metrics_window_start(cfg.loop, cfg.t_end)
        if from_s is None:
            raise ConfigError("simulation.t_end", cfg.t_end, "must reach the controller's "
                              f"switch-on at controller.start_s = {cfg.loop.start_time:g} s")
        out = output_dir(args.out)
        info(f"paper scenario from {args.config}: N = {cfg.system.cable.n_segments}, "
              f"t_end = {cfg.t_end:g} s, {cfg.settings()['controller']['type']} controller")
        import_in_background()  # matplotlib, while the run computes
        res = paper.run_config(cfg, progress=not args.no_progress)
        summary = paper.write_outputs(res, out, start_s=float(cfg.loop.start_time),
                                      limit_deg=paper.loop_limit_deg(cfg.loop), from_s=from_s)
    else:
        segments = 100 if args.segments is None else args.segments
        if not 2 <= segments <= MAX_SEGMENTS:
            raise ConfigError("--segments", segments,
                              f"must be an integer from 2 to {MAX_SEGMENTS}")
        t_end = 1500.0 if args.t_end is None else finite("--t-end", args.t_end, True)
        if t_end <= 400.0 or abs(t_end - round(t_end)) > 1e-9 * t_end:
            raise ConfigError("--t-end", t_end, "must be a whole number of seconds > 400 (the "
                              "outputs are 1 s apart; the paper's metrics are taken from "
                              "t = 400 s, 100 s after the controller switches on)")
        out = output_dir(args.out)
        mode = args.mode or "exact"
        rule_table = args.table or "printed"
        controller = args.controller or "fuzzy"
        from_s = 400.0
        what = ("PID controller" if controller == "pid" else
                f"{mode} fuzzy controller, {rule_table} rule table")
        info(f"paper scenario: N = {segments}, t_end = {t_end:g} s, {what}")
        import_in_background()
        res = paper.run_paper(n_segments=segments, t_end=t_end, mode=mode, table=rule_table,
                              controller=controller, progress=not args.no_progress)
        summary = paper.write_outputs(res, out)
    if args.netcdf:
        write_netcdf(res, out, args.config, {"command": "towjax paper", **summary})
    rows = [(k, f"{v:.4g}" if isinstance(v, float) else str(v), "") for k, v in summary.items()]
    print(table(rows, title=f"Paper scenario metrics (t >= {from_s:g} s) -> {args.out}"))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``steady``, ``run``, ``paper`` on the ``towjax`` subparsers."""
    p = sub.add_parser("steady", help="compute and print the steady tow of a configuration",
                       description="Compute the steady tow of CONFIG.toml and print body "
                       "depth, layback, tensions and cable angles.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (and nothing else) on stdout")
    p.add_argument("--shape-csv", metavar="FILE",
                   help="write the node-by-node steady shape as CSV")
    p.add_argument("--png", metavar="FILE", help="save a figure of the steady shape")
    p.set_defaults(func=cmd_steady)

    p = sub.add_parser("run", help="steady state, then a time-domain run with output files",
                       description="Compute the steady state of CONFIG.toml, simulate, and "
                       "write timeseries.csv, summary.json, results.npz and PNG figures.")
    p.add_argument("config", metavar="CONFIG.toml", help="run configuration (TOML)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory (default: output.directory of the config)")
    p.add_argument("--t-end", type=float, metavar="S",
                   help="duration in s (overrides simulation.t_end)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--gen-alpha", type=float, metavar="RHO",
                   help="use the generalized-alpha scheme with rho_inf = RHO in [0, 1]")
    p.add_argument("--netcdf", action="store_true",
                   help="also write results.nc (NetCDF; needs towjax[netcdf])")
    p.add_argument("--force", action="store_true",
                   help="replace the results of an earlier run in output.directory of the "
                   "config (results in an explicit --out DIR are always replaced)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("paper", help="reproduce the paper's Figs. 5-8 (closed-loop run)",
                       description="Steady tow at 7/0.4 deg, fuzzy control from t = 300 s "
                       "along h_d = 253.6 + 10 sin(2 pi t/600): writes fig5..fig8, "
                       "paper_figures.png, timeseries.csv and summary.json to DIR.")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--config", metavar="FILE",
                   help="build the scenario (system, time stepping, [controller], [command]) "
                   "from this configuration instead of the presets, e.g. examples/paper.toml")
    p.add_argument("--segments", type=int, help="cable segments (default 100; not with --config)")
    p.add_argument("--t-end", type=float,
                   help="duration, s (default 1500, or simulation.t_end of --config)")
    p.add_argument("--mode", choices=("exact", "smooth"), help="default exact")
    p.add_argument("--table", choices=("printed", "monotone"), help="default printed")
    p.add_argument("--controller", choices=("fuzzy", "pid"),
                   help="the paper's fuzzy controller (default) or the PID baseline")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--netcdf", action="store_true",
                   help="also write results.nc (NetCDF; needs towjax[netcdf])")
    p.set_defaults(func=cmd_paper)
