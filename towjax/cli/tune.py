"""``towjax tune CONFIG --out DIR``: the design studies of :mod:`tuning` from the command
line.

- ``--demo controller`` (default): :mod:`tuning.controller_tuning`;
- ``--demo codesign``: :mod:`tuning.codesign` (the joint L-BFGS on gains and main
  wing, then the gains re-tuned alone for that wing, the wing sized on the
  paper-exact controller, and the check that a 5 % smaller wing, re-tuned, fails;
  start it from tuned gains, e.g. ``examples/paper_tuned.toml``);
- ``--demo sysid``: :mod:`tuning.system_id` (the config is not used beyond N);
- ``--robust``: :mod:`tuning.robust` (gains for the expected cost over random currents;
  :func:`write_robust`).

Writes ``DIR/tuned.toml`` (the input configuration with the tuned values: ``towjax
paper --config`` and ``towjax run`` accept it), ``DIR/loss_history.png``,
``DIR/before_after.png`` and ``DIR/summary.json`` with ``before`` and ``after`` holding
the metric keys of ``towjax paper``'s summary (paper-exact controller) and the wall time.
Every ``summary.json`` has ``stop_reason`` (why the optimiser stopped:
:data:`tuning.iterations.REASONS`; ``maxiter`` for robust tuning's fixed Adam budget)
and ``skipped_iterations`` (iterations whose update was not taken: robust tuning's
outlier gradients; L-BFGS and Gauss-Newton skip none, a failed line search stops them);
the L-BFGS demos also ``evaluations``: ``values``, the whole runs the optimiser
evaluated, and ``gradients``, how many of them with a reverse pass.
"""

import argparse
import copy
import time
from pathlib import Path
from typing import Any

import numpy as np

from towjax import montecarlo as mc
from towjax.cli.common import config_data, info, output_dir
from towjax.config import config_from_dict, distribution_for_config, dump_toml, fin_tables
from towjax.errors import ConfigError
from towjax.files import write_csv, write_json
from towjax.plotting import import_in_background, plot_metric_histograms, pyplot, save_figure
from tuning.codesign import (
    Requirement,
    codesign,
    designed,
    exact_report,
    part,
    retune,
    scaled_wing,
    size_wing,
    smaller_wing_check,
    wing_area,
)
from tuning.controller_tuning import apply_gains, gains_for_config, tune_controller
from tuning.iterations import MAXITER, REASONS
from tuning.robust import REPORTED, comparison_table, heldout_statistics, robust_tune
from tuning.scenario import Scenario
from tuning.system_id import Experiment, demo


def _plot_history(hist: np.ndarray, path: Path, title: str) -> None:
    fig, ax = pyplot().subplots(figsize=(6, 3.6), layout="constrained")
    ax.semilogy(np.arange(len(hist)), hist, "o-", ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel("objective")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, path, dpi=120, close=True)


def _plot_before_after(runs: dict, path: Path, start_s: float) -> None:
    fig, axes = pyplot().subplots(3, 1, figsize=(9, 8), sharex=True, layout="constrained")
    for label, (res, cmd) in runs.items():
        axes[0].plot(res.t, res.depth - cmd, lw=1.0, label=label)
        axes[1].plot(res.t, res.extra["pitch_deg"], lw=1.0, label=label)
        axes[2].plot(res.t, res.extra["delta_main_deg"], lw=1.0, label=f"δm {label}")
        axes[2].plot(res.t, res.extra["delta_tail_deg"], lw=0.8, ls="--", label=f"δt {label}")
    axes[0].set_ylabel("depth error h - h_d (m)")
    axes[1].set_ylabel("pitch θ (deg)")
    axes[2].set_ylabel("deflection (deg)")
    for ax in axes:
        ax.axvline(start_s, color="0.6", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time t (s)  (paper-exact controller)")
    save_figure(fig, path, dpi=110, close=True)


def cmd_tune(args) -> int:
    """Entry point of ``towjax tune`` (see the module docstring)."""
    if args.maxiter is not None and args.maxiter < 1:
        raise ConfigError("--maxiter", args.maxiter, "must be an integer >= 1")
    if args.robust:  # checked before the configuration is built
        for name in ("n_train", "n_heldout"):
            v = getattr(args, name)
            if v < 1:
                raise ConfigError("--" + name.replace("_", "-"), v, "must be an integer >= 1")
        if not 0.0 < args.alpha < 1.0:
            raise ConfigError("--alpha", args.alpha, "must be in (0, 1)")
    data = config_data(args.config, args.segments, args.t_end)
    out = output_dir(args.out)
    cfg = config_from_dict(data, source=args.config)
    import_in_background()  # matplotlib, for the figures at the end
    if args.robust:
        baseline = None
        if args.baseline is not None:
            base = config_from_dict(config_data(args.baseline, args.segments, args.t_end),
                                    source=args.baseline)
            if base.loop is None or not hasattr(base.loop.params, "depth"):
                raise ConfigError("--baseline", args.baseline, "must have a fuzzy "
                                  "[controller]")
            baseline = base.loop.params
        return write_robust(cfg, out, data=data, baseline=baseline,
                            max_current_speed=args.max_current_speed, n_train=args.n_train,
                              n_heldout=args.n_heldout,
                              iterations=args.maxiter or 12, risk=args.risk,
                              alpha=args.alpha, seed=args.seed,
                              progress=not args.no_progress)
    if args.demo == "sysid":
        n = cfg.system.cable.n_segments
        t0 = time.perf_counter()
        s = demo(out, experiment=Experiment(n_segments=n), maxiter=args.maxiter or 10,
                 seed=args.seed, progress=not args.no_progress)
        s["wall_s"] = time.perf_counter() - t0
        write_json(out / "summary.json", s)
        for k in s["parameters"]:
            err, sd = 100 * s["relative_error"][k], 100 * s["relative_std"][k]
            print(f"{k:18s} truth {s['truth'][k]:.6g}  estimate {s['estimate'][k]:.6g}  "
                  f"error {err:+.3f} %  (1 sd {sd:.3f} %)")
        return 0

    t_start = time.perf_counter()
    scenario = Scenario.from_config(cfg)
    p0 = scenario.loop.params
    if not hasattr(p0, "depth"):
        raise ConfigError("controller.type", "pid", 'towjax tune tunes the fuzzy controller '
                          '(controller.type = "fuzzy")')
    mode = p0.mode
    exact = scenario.with_controller_mode("exact")
    info(f"{args.demo} demonstration on {args.config}: N = {cfg.system.cable.n_segments}, "
          f"t_end = {scenario.t_end:g} s, metrics from {scenario.t_from:g} s")
    info("before: paper-exact run with the configured gains")
    res0, cmd0, before = exact.evaluate(progress=not args.no_progress)
    tuned: dict[str, Any] = copy.deepcopy(data)
    if args.demo == "controller":
        # the smooth controller's own runs (after the tuning) compile meanwhile
        scenario.with_controller_mode("smooth").compile_evaluation()
        info("tuning the smooth controller's gains (L-BFGS, gradients through whole runs)")
        tr = tune_controller(scenario, maxiter=args.maxiter or 15, smoothing=args.smoothing,
                             bounds={} if args.no_bounds else None,
                             progress=not args.no_progress)
        params1 = apply_gains(exact.loop.params, tr.after)
        final = exact
        extra = {"gains_before": gains_for_config(tr.before),
                 "gains_after": gains_for_config(tr.after), "tune_wall_s": tr.wall_s,
                 "iterations": tr.iterations, "smoothing_stages": list(tr.smoothing),
                 "evaluations": {"values": tr.n_values, "gradients": tr.n_gradients},
                 "bounds": tr.bounds, "optimizer_message": tr.result.message,
                 "stop_reason": tr.result.message, "skipped_iterations": 0}
        tuned.setdefault("controller", {}).update(gains_for_config(tr.after))
        hist = tr.loss_history
        info(f"L-BFGS: {tr.iterations} iterations, {tr.n_values} whole runs "
             f"({tr.n_gradients} with a gradient), {tr.wall_s:.0f} s; stop: "
             f"{tr.result.message}")
    else:  # codesign
        info("co-design of gains and main wing (L-BFGS; trim solved inside the objective)")
        cd = codesign(scenario, maxiter=args.maxiter or 20,
                      bounds={} if args.no_bounds else None, progress=not args.no_progress)
        codesigned = {"area_m2": cd.area_after, "values": cd.after,
                      "exact": exact_report(scenario, cd.after)}
        info("re-tuning the gains alone for the co-designed wing (requirement's bounds)")
        values, retuned = retune(scenario, cd.after, maxiter=args.maxiter or 15,
                                 progress=not args.no_progress)
        info("sizing: the smallest scale of that wing (aspect ratio and gains held) that "
             "meets the requirement with the paper-exact controller")
        sizing = size_wing(scenario, values, progress=not args.no_progress)
        final_values = scaled_wing(scenario, values, sizing["factor"])
        final = designed(exact, final_values)
        params1 = final.loop.params
        gains = part(final_values, "gain")
        extra = {"area_before_m2": cd.area_before,
                 "area_after_m2": float(wing_area(final.system)),
                 "main_wing_after": {"chord_m": final_values["wing:terminal.fins[0].chord"],
                                     "span_m": final_values["wing:terminal.fins[0].span"]},
                 "trim_after_deg": np.degrees(np.asarray(final.inputs)).tolist(),
                 "gains_after": gains_for_config(gains), "tune_wall_s": cd.wall_s,
                 "iterations": int(cd.result.history.n_iterations),
                 "evaluations": {"values": int(cd.result.history.n_values),
                                 "gradients": int(cd.result.history.n_gradients)},
                 "optimizer_message": cd.result.message,
                 "stop_reason": cd.result.message, "skipped_iterations": 0,
                 "codesigned": codesigned,
                 "retuned": {"stop_reason": retuned.result.message,
                             "iterations": retuned.iterations,
                             "gains": gains_for_config(retuned.after)},
                 "sizing": sizing}
        tuned.setdefault("controller", {}).update(gains_for_config(gains))
        tuned["body"] = {**tuned.get("body", {}), "fin": fin_tables(final.system.terminal)}
        d = np.degrees(np.asarray(final.inputs))
        tuned["controls"] = {"delta_main_deg": float(d[0]), "delta_tail_deg": float(d[1])}
        hist = cd.loss_history
    info("after: paper-exact run with the tuned values")
    res1, cmd1, after = final.evaluate(params=params1, progress=not args.no_progress)
    if args.demo == "codesign":  # is the requirement active? a 5 % smaller wing, re-tuned
        info("check: the main wing 5 % smaller, re-trimmed and re-tuned (paper-exact run)")
        extra["smaller_wing_check"] = smaller_wing_check(
            scenario, final_values, factor=0.95, maxiter=args.maxiter or 15,
            progress=not args.no_progress)
        extra["requirement_met_after"] = Requirement().met(after)
    if args.demo == "controller":  # the tuned (smooth) controller itself, before and after
        smooth = scenario.with_controller_mode("smooth")
        extra["before_smooth"] = smooth.evaluate(progress=False)[2]
        extra["after_smooth"] = smooth.evaluate(
            params=apply_gains(smooth.loop.params, tr.after), progress=False)[2]
    tuned.setdefault("controller", {})["mode"] = mode
    (out / "tuned.toml").write_text(f"# towjax tune --demo {args.demo} of {args.config}\n"
                                    + dump_toml(tuned))
    _plot_history(hist, out / "loss_history.png", f"towjax tune: {args.demo}")
    _plot_before_after({"before": (res0, cmd0), "after": (res1, cmd1)},
                       out / "before_after.png", float(scenario.loop.start_time))
    summary = {"demo": args.demo, "config": str(args.config), "before": before, "after": after,
               "loss_history": [float(x) for x in hist], **extra,
               "wall_s": time.perf_counter() - t_start}
    write_json(out / "summary.json", summary)
    keys = ("depth_rms_error_m", "depth_max_error_m", "pitch_max_abs_deg",
            "time_at_deflection_limit_frac")
    print(f"{'metric':32s} {'before':>10s} {'after':>10s}")
    for k in keys:
        print(f"{k:32s} {before[k]:10.4g} {after[k]:10.4g}")
    print(f"wrote {out}/tuned.toml, summary.json, loss_history.png, before_after.png")
    return 0


def write_robust(cfg_or_scenario, out_dir, n_train: int = 8, n_heldout: int = 32,
                   iterations: int = 15, *, risk: str = "mean", alpha: float = 0.9,
                   learning_rate: float = 0.05, seed: int = 0, max_current_speed: float = 0.5,
                   data: dict | None = None, baseline=None, progress: bool = True) -> int:
    """``towjax tune --robust``: :func:`tuning.robust.robust_tune` with file outputs; 0.

    ``cfg_or_scenario``: a :class:`~towjax.config.RunConfig` with a fuzzy ``[controller]``
    (its current section chooses the distribution, as for ``towjax montecarlo``:
    :func:`towjax.config.distribution_for_config`) or a
    :class:`~tuning.scenario.Scenario` (the default distribution). Writes to ``out_dir``:
    ``summary.json`` (``before``/``after``: held-out statistics of every metric and of the
    tracking cost with the smooth controller tuned on, ``before_exact``/``after_exact``
    the same with the paper-exact controller; gains before/after, also in the config's
    units; the training history; settings), ``tuned.toml`` (with ``data``, the
    configuration's dictionary: it with the tuned gains),
    ``heldout_before.csv``/``heldout_after.csv`` and ``heldout_exact_*.csv`` (one row per
    held-out scenario), ``loss_history.png`` and ``heldout_histograms.png``; prints the
    comparison table on stdout.
    """
    if isinstance(cfg_or_scenario, Scenario):
        scenario = cfg_or_scenario
        distribution, passes = mc.default_distribution(), 1
        what = "default random current"
    else:
        scenario = Scenario.from_config(cfg_or_scenario)
        distribution, passes, what = distribution_for_config(
            cfg_or_scenario, max_current_speed=max_current_speed)
    info(f"robust tuning ({risk}{'' if risk == 'mean' else f' {alpha:g}'}) "
                     f"over {what}: {iterations} iterations of {n_train} fresh scenarios, "
                     f"{n_heldout} held out; N = {scenario.system.cable.n_segments}, t_end = "
                     f"{scenario.t_end:g} s")
    res = robust_tune(scenario, distribution=distribution, n_train=n_train,
                      n_heldout=n_heldout, iterations=iterations, learning_rate=learning_rate,
                      risk=risk, alpha=alpha, seed=seed, steady_passes=passes,
                      baseline=baseline, progress=progress)
    before = heldout_statistics(res.heldout_before, alpha)
    after = heldout_statistics(res.heldout_after, alpha)
    before_x = heldout_statistics(res.heldout_exact_before, alpha)
    after_x = heldout_statistics(res.heldout_exact_after, alpha)
    base_x = (heldout_statistics(res.heldout_exact_baseline, alpha)
              if res.heldout_exact_baseline is not None else None)
    out = output_dir(out_dir)
    summary = {"method": "robust", "distribution": what, "settings": res.settings,
               "before": before, "after": after, "before_exact": before_x,
               "after_exact": after_x, "baseline_exact": base_x,
               "output_form": scenario.loop.params.output_form,
               "gains_before": gains_for_config(res.before),
               "gains_after": gains_for_config(res.after),
               "gains_before_raw": res.before, "gains_after_raw": res.after,
               "loss_history": res.loss_history, "grad_norm_history": res.grad_norm_history,
               "stop_reason": REASONS[MAXITER], "skipped_iterations": res.skipped,
               "wall_s": res.wall_s}
    write_json(out / "summary.json", summary)
    if data is not None:  # the configuration with the tuned gains
        tuned = copy.deepcopy(data)
        tuned.setdefault("controller", {}).update(gains_for_config(res.after))
        (out / "tuned.toml").write_text("# towjax tune --robust\n" + dump_toml(tuned))
    write_csv(out / "heldout_before.csv", mc.to_columns(res.heldout_before))
    write_csv(out / "heldout_after.csv", mc.to_columns(res.heldout_after))
    write_csv(out / "heldout_exact_before.csv", mc.to_columns(res.heldout_exact_before))
    write_csv(out / "heldout_exact_after.csv", mc.to_columns(res.heldout_exact_after))
    if res.heldout_exact_baseline is not None:
        write_csv(out / "heldout_exact_baseline.csv",
                  mc.to_columns(res.heldout_exact_baseline))
    fig, ax = pyplot().subplots(figsize=(6, 3.6), layout="constrained")
    ax.plot(np.arange(len(res.loss_history)), res.loss_history, "o-", ms=3)
    ax.set_xlabel("iteration (fresh batch each)")
    ax.set_ylabel(f"training {risk} tracking cost")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, out / "loss_history.png", close=True)
    fig = plot_metric_histograms([res.heldout_before.metrics, res.heldout_after.metrics],
                                 [k for k in REPORTED if k in res.heldout_after.metrics],
                                 labels=("before", "after"),
                                 title=f"held-out scenarios ({n_heldout})", bins=20)
    save_figure(fig, out / "heldout_histograms.png", close=True)
    print(f"Robust tuning, held-out statistics ({n_heldout} scenarios) -> {out}")
    print("smooth controller (tuned on):")
    print(comparison_table(before, after))
    print("paper-exact controller, same gains:")
    print(comparison_table(before_x, after_x))
    if base_x is not None:
        print("paper-exact: the baseline (--baseline) against the tuned controller:")
        print(comparison_table(base_x, after_x))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``tune`` on the ``towjax`` CLI's subparsers."""
    p = sub.add_parser("tune", help="tune controller gains / wing by gradients through runs",
                       description="Gradient-based design on a closed-loop configuration: "
                       "the controller-tuning (default), co-design or system-identification "
                       "demonstration, or robust tuning over random currents (--robust).")
    p.add_argument("config", metavar="CONFIG.toml")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--demo", choices=("controller", "codesign", "sysid"), default="controller")
    p.add_argument("--robust", action="store_true",
                   help="robust tuning over sampled currents (tuning.robust)")
    p.add_argument("--maxiter", type=int,
                   help="optimiser iterations (default per demo; --robust: 12 Adam steps)")
    p.add_argument("--risk", choices=("mean", "cvar"), default="mean",
                   help="--robust: minimise the expected cost or its CVaR (default mean)")
    p.add_argument("--alpha", type=float, default=0.9, help="--robust: CVaR level (0.9)")
    p.add_argument("--n-train", type=int, default=8,
                   help="--robust: fresh scenarios per iteration (8)")
    p.add_argument("--n-heldout", type=int, default=32,
                   help="--robust: fixed held-out scenarios (32)")
    p.add_argument("--baseline", metavar="CONFIG.toml",
                   help="--robust: a configuration whose (fuzzy) controller is also "
                        "evaluated on the held-out set, exact mode (e.g. "
                        "examples/paper.toml: the paper's controller)")
    p.add_argument("--max-current-speed", type=float, default=0.5, metavar="V",
                   help="--robust: upper bound of the random mean current speed, m/s "
                        "(default 0.5, as for towjax montecarlo)")
    p.add_argument("--seed", type=int, default=0, help="--robust, --demo sysid: random seed (0)")
    p.add_argument("--smoothing", type=float, nargs="+", metavar="T",
                   help="controller demo: a continuation in the smooth controller's "
                        "temperature, grades (e.g. 0.2 0.05: one L-BFGS run per value; "
                        "default: the configured temperature only)")
    p.add_argument("--no-bounds", action="store_true",
                   help="tune the gains K_E and K_U without their default bounds "
                        "(tuning.controller_tuning.GAIN_BOUNDS)")
    p.add_argument("--segments", type=int, help="override cable.n_segments")
    p.add_argument("--t-end", type=float, help="override simulation.t_end, s")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_tune)
