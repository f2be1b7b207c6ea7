"""Diagnosis of the tuning objective's conditioning: its gradient against the horizon and
the controller's smoothing temperature, and the roughness of the loss along a line.

For the paper scenario (smooth fuzzy controller switched on at 300 s, sine depth
command) and the tuning objective of ``towjax tune`` (:func:`tuning.controller_tuning.
tracking_objective`, window from the switch-on), with respect to the six log-gains:

- for every horizon H (s after the switch-on) and temperature ``smoothing`` (grades):
  the reverse-mode gradient's norm, central differences of the same objective (step
  ``--h`` in the log-gains) and their agreement (relative error, cosine);
- along the steepest-descent direction at the longest horizon: the loss at ``--line``
  points within +-``--span`` (log-gain units), for each temperature: a rough loss (steps
  and ripples much shorter than the span) is what stops line searches and what makes
  gradients of long runs unreliable.

    python benchmarks/diagnose_gradients.py [--segments 20] [--horizons 100 200 400 800
        1200] [--smoothing 0.05 0.2 1.0] [--scales 1 2 4 8] [--scales-at-every-horizon]
        [--h 1e-4] [--line 41] [--span 0.05]
        [--json PATH] [--plot PATH]

Prints a table, writes ``benchmarks/results/gradient_diagnosis.json`` (or ``--json``)
and a figure (``--plot``, default ``benchmarks/results/gradient_diagnosis.png``).
"""

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def diagnose(segments: int, horizons: list[float], temperatures: list[float], h: float,
             n_line: int, span: float, scales: list[float], every_horizon: bool = False
             ) -> dict:
    import jax
    import jax.numpy as jnp

    import towjax
    from tuning import paths
    from tuning.controller_tuning import GAIN_PATHS, Targets, tracking_objective
    from tuning.scenario import Scenario

    rows, lines = [], {}
    for k, horizon in enumerate(horizons):
        sc = Scenario.paper(segments, t_end=300.0 + horizon, mode="smooth")
        initial = towjax.steady_state(sc.system, inputs=sc.inputs)
        params0 = sc.loop.params
        u0 = {p: jnp.log(v) for p, v in paths.select(params0, GAIN_PATHS).items()}

        def loss(u, temperature, sc=sc, params0=params0, initial=initial):
            params = paths.assign(params0, {p: jnp.exp(v) for p, v in u.items()})
            params = paths.assign(params, {"smoothing": temperature})
            traj = sc.trajectory(params=params, initial=initial)
            return tracking_objective(traj, Targets(), 300.0)  # from the switch-on

        forward = jax.jit(loss)
        gradient = jax.jit(jax.value_and_grad(loss))
        t0 = time.perf_counter()
        jax.block_until_ready(gradient(u0, jnp.asarray(temperatures[0])))
        jax.block_until_ready(forward(u0, jnp.asarray(temperatures[0])))
        compile_s = time.perf_counter() - t0
        last = k == len(horizons) - 1
        points = [(1.0, t) for t in temperatures] + (
            [(s, t) for s in scales if s != 1.0 for t in temperatures]
            if last or every_horizon else [])
        for scale, temperature in points:
            tau = jnp.asarray(temperature)
            u = {p: v + (np.log(scale) if p.endswith("K_U") else 0.0) for p, v in u0.items()}
            t0 = time.perf_counter()
            value, g = jax.block_until_ready(gradient(u, tau))
            grad_s = time.perf_counter() - t0
            g = np.array([float(g[p]) for p in GAIN_PATHS])
            fd = np.zeros_like(g)
            for i, p in enumerate(GAIN_PATHS):
                up = {**u, p: u[p] + h}
                dn = {**u, p: u[p] - h}
                fd[i] = (float(forward(up, tau)) - float(forward(dn, tau))) / (2 * h)
            err = float(np.linalg.norm(g - fd) / max(np.linalg.norm(fd), 1e-300))
            cos = float(g @ fd / max(np.linalg.norm(g) * np.linalg.norm(fd), 1e-300))
            rows.append(dict(horizon_s=horizon, smoothing=temperature, ku_scale=scale,
                             loss=float(value),
                             grad_norm=float(np.linalg.norm(g)),
                             fd_norm=float(np.linalg.norm(fd)), rel_error=err, cosine=cos,
                             gradient=g.tolist(), central_differences=fd.tolist(),
                             gradient_s=grad_s, compile_s=compile_s))
            if last and scale == 1.0:  # the loss along the steepest-descent direction
                d = -g / np.linalg.norm(g)
                s = np.linspace(-span, span, n_line)
                lines[str(temperature)] = dict(step=s.tolist(), loss=[
                    float(forward({p: u[p] + si * d[i] for i, p in enumerate(GAIN_PATHS)},
                                  tau)) for si in s])
    return dict(rows=rows, lines=lines)


def roughness(step: list[float], loss: list[float]) -> float:
    """Size of the loss's wiggles along the line relative to its overall change: the RMS
    of its second differences over the RMS of its first differences (about 0 for a
    smooth loss sampled finely, about 1 or more for one dominated by steps)."""
    f = np.asarray(loss)
    d1, d2 = np.diff(f), np.diff(f, 2)
    return float(np.sqrt(np.mean(d2**2)) / max(np.sqrt(np.mean(d1**2)), 1e-300))


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    temps = sorted({r["smoothing"] for r in rows})
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8), layout="constrained")
    for tau in temps:
        sel = [r for r in rows if r["smoothing"] == tau and r["ku_scale"] == 1.0]
        hz = [r["horizon_s"] for r in sel]
        axes[0].semilogy(hz, [r["grad_norm"] for r in sel], "o-", label=f"smoothing {tau:g}")
        axes[1].semilogy(hz, [max(r["rel_error"], 1e-16) for r in sel], "o-",
                         label=f"smoothing {tau:g}")
    axes[0].set_xlabel("horizon after switch-on (s)")
    axes[0].set_ylabel("|dJ/d log K| (reverse mode)")
    axes[1].set_xlabel("horizon after switch-on (s)")
    axes[1].set_ylabel("|g - g_FD| / |g_FD|")
    h_last = max(r["horizon_s"] for r in rows)
    for tau in temps:
        sel = sorted((r for r in rows if r["smoothing"] == tau and r["horizon_s"] == h_last),
                     key=lambda r: r["ku_scale"])
        err = [r["rel_error"] if np.isfinite(r["rel_error"]) else 1e300 for r in sel]
        axes[3].loglog([r["ku_scale"] for r in sel], [max(e, 1e-16) for e in err], "o-",
                       label=f"smoothing {tau:g}")
    axes[3].set_xlabel(f"K_U / preset K_U (both loops), H = {h_last:g} s")
    axes[3].set_ylabel("|g - g_FD| / |g_FD| (1e300: NaN/inf)")
    for tau, line in result["lines"].items():
        f = np.asarray(line["loss"])
        axes[2].plot(line["step"], f - f[len(f) // 2], label=f"smoothing {float(tau):g}")
    axes[2].set_xlabel("step along -g (log-gain units)")
    axes[2].set_ylabel("J - J(0), longest horizon")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def replot(json_path: Path, png: Path) -> None:
    """The figure again from a JSON this script wrote."""
    plot(json.loads(json_path.read_text()), png)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, default=20)
    ap.add_argument("--horizons", type=float, nargs="+", default=[100, 200, 400, 800, 1200])
    ap.add_argument("--smoothing", type=float, nargs="+", default=[0.05, 0.2, 1.0])
    ap.add_argument("--scales", type=float, nargs="+", default=[1, 2, 4, 8],
                    help="factors on both output gains K_U, at the longest horizon")
    ap.add_argument("--scales-at-every-horizon", action="store_true",
                    help="evaluate the K_U factors at every horizon, not only the longest")
    ap.add_argument("--h", type=float, default=1e-4)
    ap.add_argument("--line", type=int, default=41)
    ap.add_argument("--span", type=float, default=0.05)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "gradient_diagnosis.json")
    ap.add_argument("--plot", type=Path, default=HERE / "results" / "gradient_diagnosis.png")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    result = diagnose(args.segments, args.horizons, args.smoothing, args.h, args.line,
                      args.span, args.scales, args.scales_at_every_horizon)
    for line in result["lines"].values():
        line["roughness"] = roughness(line["step"], line["loss"])
    result.update(settings=vars(args) | {"json": str(args.json), "plot": str(args.plot)},
                  machine=platform.platform(), wall_s=time.perf_counter() - t0)
    print(f"{'H (s)':>7s} {'K_U x':>5s} {'smoothing':>9s} {'loss':>10s} {'|g|':>10s} "
          f"{'|g_FD|':>10s} {'rel err':>9s} {'cosine':>8s}")
    for r in result["rows"]:
        print(f"{r['horizon_s']:7.0f} {r['ku_scale']:5.3g} {r['smoothing']:9.3g} {r['loss']:10.4g} "
              f"{r['grad_norm']:10.3e} {r['fd_norm']:10.3e} {r['rel_error']:9.2e} "
              f"{r['cosine']:8.5f}")
    for tau, line in result["lines"].items():
        print(f"roughness of the loss along -g at H = {args.horizons[-1]:g} s, smoothing "
              f"{float(tau):g}: {line['roughness']:.3g}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    plot(result, args.plot)
    print(f"wrote {args.json} and {args.plot} ({result['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
