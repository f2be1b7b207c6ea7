"""The paper's scenario end to end: steady state, closed-loop run, Figs. 5-8.

``towjax paper --out DIR`` calls :func:`run_paper` and :func:`write_outputs`: the
preset vehicle at 3.14 m/s, steady state at delta_m = 7 deg, delta_t = 0.4 deg,
controller on from t = 300 s with h_d = 253.6 + 10 sin(2 pi t / 600), theta_d = 0,
to t = 1500 s. Metrics are computed for t >= 400 s (after the initial stage).

``towjax paper --config FILE`` calls :func:`run_config` instead: everything (system,
time stepping, controller, command) from a configuration with a ``[controller]``
section; ``examples/paper.toml`` is the same scenario as the default.
"""

from pathlib import Path

import numpy as np

from towjax import presets
from towjax.errors import ConfigError
from towjax.files import write_csv, write_json
from towjax.metrics import report
from towjax.problem import Problem, solve
from towjax.trajectory import Trajectory

METRICS_FROM_S = 400.0


def run_paper(n_segments: int = 100, t_end: float = 1500.0, mode: str = "exact",
              table: str = "printed", controller: str = "fuzzy", progress: bool = False
              ) -> Trajectory:
    """Steady state and closed-loop run of the paper's scenario (its commands are the
    trajectory's ``depth_command``, ``pitch_command``).

    ``controller`` "fuzzy" (``mode`` exact|smooth, ``table`` printed|monotone) or "pid"
    (the baseline of :func:`towjax.presets.paper_pid`).
    """
    params = (presets.paper_pid() if controller == "pid"
              else presets.paper_controller(mode=mode, table=table))
    return solve(Problem(presets.paper(n_segments), 0.1, t_end, 1.0,
                         presets.paper_deflections(), presets.paper_loop(params)),
                 progress=progress)


def run_config(cfg, progress: bool = False) -> Trajectory:
    """:func:`run_paper` for a :class:`~towjax.config.RunConfig` with a loop (``cfg.loop``):
    the steady state at ``cfg.inputs``, then the closed-loop run with the configured time
    stepping (:meth:`~towjax.config.RunConfig.problem`)."""
    if cfg.loop is None:
        raise ConfigError("controller", None, "the configuration has no [controller] "
                          '(type "fuzzy" or "pid"): nothing to close the loop')
    return solve(cfg.problem(), progress=progress)


def loop_limit_deg(loop) -> float:
    """The loop's deflection limit, deg (the largest |limit| of the two fins)."""
    p = loop.params
    return float(np.degrees(np.max(np.abs(np.concatenate(
        [np.asarray(p.delta_min), np.asarray(p.delta_max)])))))


def metrics_window_start(loop, t_end: float) -> float | None:
    """Start of the metrics window: 100 s after switch-on (400 s in the paper), or the
    switch-on time itself when the run ends before that; None when the run ends before
    the controller is switched on (no metrics)."""
    on = float(loop.start_time)
    start = on + (METRICS_FROM_S - 300.0)
    if start <= t_end:
        return start
    return on if on <= t_end else None


def paper_metrics(traj: Trajectory, limit_deg: float = 25.0,
                  from_s: float = METRICS_FROM_S) -> dict:
    """The paper's findings made measurable (t >= ``from_s``, 400 s by default): the
    report of :func:`towjax.metrics.report` with the deflection limit ``limit_deg``
    (deg) and the first control's correlation with the command as
    ``delta_main_corr_with_cmd`` (the paper's main wing)."""
    return report(traj, t_from=from_s, limit=float(np.radians(limit_deg)),
                  control_names=("delta_main",))


def write_outputs(res: Trajectory, out: Path, *, start_s: float = 300.0,
                  limit_deg: float = 25.0, from_s: float = METRICS_FROM_S) -> dict:
    """Figures 5-8, the combined figure, timeseries.csv and summary.json in ``out``.

    ``start_s``: the controller's switch-on (marked in the figures); ``limit_deg``,
    ``from_s``: as for :func:`paper_metrics`. The commanded depth and pitch are the
    trajectory's.
    """
    import matplotlib

    from towjax.plotting import pyplot

    plt = pyplot()  # after an import started in the background, if any
    matplotlib.use("Agg")

    out.mkdir(parents=True, exist_ok=True)
    t, cmd = res.t, res.depth_command
    pitch_cmd = np.degrees(res.pitch_command)
    panels = [
        ("fig5_depth.png", "Fig. 5  Depth trajectory control", "depth h (m)",
         [(res.depth, "simulated"), (cmd, "commanded")], True),
        ("fig6_pitch.png", "Fig. 6  Pitching angle", "pitch θ (deg)",
         [(res.extra["pitch_deg"], "simulated"), (pitch_cmd, "commanded")], False),
        ("fig7_main_wing.png", "Fig. 7  Deflection of the horizontal main wing",
         "δm (deg)", [(res.extra["delta_main_deg"], "δm")], False),
        ("fig8_tail_wing.png", "Fig. 8  Deflection of the horizontal tail wing",
         "δt (deg)", [(res.extra["delta_tail_deg"], "δt")], False),
    ]
    fig_all, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for (name, title, ylabel, lines, invert), ax_all in zip(panels, axes, strict=True):
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for a in (ax, ax_all):
            for k, (y, label) in enumerate(lines):
                a.plot(t, y, lw=1.4 if k == 0 else 1.0, ls="-" if k == 0 else "--", label=label)
            a.axvline(start_s, color="0.6", lw=0.8, ls=":")
            a.set_ylabel(ylabel)
            a.set_title(title, fontsize=10)
            a.grid(alpha=0.3)
            if invert:
                a.invert_yaxis()
            if len(lines) > 1:
                a.legend(loc="upper right", fontsize=8)
        ax.set_xlabel("time t (s)")
        fig.tight_layout()
        fig.savefig(out / name, dpi=120)
        plt.close(fig)
    axes[-1].set_xlabel(f"time t (s)  (controller on from t = {start_s:g} s)")
    fig_all.tight_layout()
    fig_all.savefig(out / "paper_figures.png", dpi=110)
    plt.close(fig_all)

    cols = {"t_s": t, "depth_m": res.depth, "depth_cmd_m": cmd,
            "pitch_deg": res.extra["pitch_deg"], "roll_deg": res.extra["roll_deg"],
            "delta_main_deg": res.extra["delta_main_deg"],
            "delta_tail_deg": res.extra["delta_tail_deg"], "top_tension_N": res.top_tension,
            "bottom_tension_N": res.bottom_tension, "layback_m": res.layback}
    write_csv(out / "timeseries.csv", cols)
    summary = paper_metrics(res, limit_deg=limit_deg, from_s=from_s)
    write_json(out / "summary.json", summary)
    return summary
