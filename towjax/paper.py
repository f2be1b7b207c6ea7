"""The paper's scenario end to end (issue #4): steady state, closed-loop run, Figs. 5-8.

``towjax paper --out DIR`` calls :func:`run_paper` and :func:`write_outputs`: the
preset vehicle at 3.14 m/s, steady state at delta_m = 7 deg, delta_t = 0.4 deg,
controller on from t = 300 s with h_d = 253.6 + 10 sin(2 pi t / 600), theta_d = 0,
to t = 1500 s. Metrics are computed for t >= 400 s (after the initial stage).
"""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from towjax import presets
from towjax.results import Results
from towjax.simulation import simulate
from towjax.steady import steady_state

METRICS_FROM_S = 400.0


def run_paper(n_segments: int = 100, t_end: float = 1500.0, mode: str = "exact",
              table: str = "printed", controller: str = "fuzzy", progress: bool = False
              ) -> tuple[Results, np.ndarray]:
    """Steady state and closed-loop run; returns (results, commanded depth at output times).

    ``controller`` "fuzzy" (``mode`` exact|smooth, ``table`` printed|monotone) or "pid"
    (the baseline of :func:`towjax.presets.paper_pid`).
    """
    system = presets.paper(n_segments)
    d = presets.paper_deflections()
    ss = steady_state(system, inputs=d)
    params = (presets.paper_pid() if controller == "pid"
              else presets.paper_controller(mode=mode, table=table))
    loop = presets.paper_loop(params)
    res = simulate(system, ss, dt=0.1, t_end=t_end, output_interval=1.0, inputs=d, loop=loop,
                   progress=progress)
    cmd = np.asarray(jax.vmap(loop.commands.at)(jnp.asarray(res.t)))[:, 0]
    return res, cmd


def paper_metrics(res: Results, cmd: np.ndarray, limit_deg: float = 25.0) -> dict:
    """The paper's findings made measurable (t >= 400 s)."""
    m = res.t >= METRICS_FROM_S
    err = res.depth[m] - cmd[m]
    dm, dt = res.extra["delta_main_deg"][m], res.extra["delta_tail_deg"][m]
    at_limit = (np.abs(dm) >= limit_deg - 1e-6) | (np.abs(dt) >= limit_deg - 1e-6)
    return {
        "depth_rms_error_m": float(np.sqrt(np.mean(err**2))),
        "depth_max_error_m": float(np.max(np.abs(err))),
        "pitch_max_abs_deg": float(np.max(np.abs(res.extra["pitch_deg"][m]))),
        "delta_main_corr_with_cmd": float(np.corrcoef(dm, cmd[m])[0, 1]),
        "time_at_deflection_limit_frac": float(np.mean(at_limit)),
        "newton_max_iterations": int(res.newton_iterations.max()),
        "compile_s": float(res.compile_s), "run_s": float(res.run_s),
    }


def write_outputs(res: Results, cmd: np.ndarray, out: Path) -> dict:
    """Figures 5-8, the combined figure, timeseries.csv and summary.json in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    t = res.t
    panels = [
        ("fig5_depth.png", "Fig. 5  Depth trajectory control", "depth h (m)",
         [(res.depth, "simulated"), (cmd, "commanded")], True),
        ("fig6_pitch.png", "Fig. 6  Pitching angle", "pitch θ (deg)",
         [(res.extra["pitch_deg"], "simulated"), (np.zeros_like(t), "commanded")], False),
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
            a.axvline(300.0, color="0.6", lw=0.8, ls=":")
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
    axes[-1].set_xlabel("time t (s)  (controller on from t = 300 s)")
    fig_all.tight_layout()
    fig_all.savefig(out / "paper_figures.png", dpi=110)
    plt.close(fig_all)

    cols = {"t_s": t, "depth_m": res.depth, "depth_cmd_m": cmd,
            "pitch_deg": res.extra["pitch_deg"], "roll_deg": res.extra["roll_deg"],
            "delta_main_deg": res.extra["delta_main_deg"],
            "delta_tail_deg": res.extra["delta_tail_deg"], "top_tension_N": res.top_tension,
            "bottom_tension_N": res.bottom_tension, "layback_m": res.layback}
    np.savetxt(out / "timeseries.csv", np.column_stack(list(cols.values())), delimiter=",",
               header=",".join(cols), comments="", fmt="%.10g")
    summary = paper_metrics(res, cmd)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
