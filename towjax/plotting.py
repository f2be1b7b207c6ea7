"""Matplotlib figures of steady states and runs.

matplotlib is imported inside the functions, so ``import towjax`` stays light; a
command that will draw after a long computation starts that import in a thread first
(:func:`import_in_background`). On a machine without a display (and with no backend
chosen by ``MPLBACKEND`` or an earlier ``import matplotlib.pyplot``) the
non-interactive Agg backend is used.

Axes: horizontal distance from the ship's tow point (m) against depth (m, Z down,
drawn increasing downward); see :mod:`towjax.postprocess` for the definitions.
Every function returns the :class:`matplotlib.figure.Figure` it drew on.
"""

import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from towjax.controller import GRADES
from towjax.postprocess import horizontal_distance, steady_shape, steady_summary

__all__ = ["plot_cable_snapshots", "plot_control_surface", "plot_fan_chart",
           "plot_metric_histograms", "plot_steady_shape", "plot_time_histories", "pyplot",
           "save_figure"]

#: The thread of :func:`import_in_background`, once started.
_IMPORTING: threading.Thread | None = None


def import_in_background() -> None:
    """Start importing ``matplotlib.pyplot`` in a thread (about half a second of a
    command on a 2-core machine), so that a command that draws its figures after a long
    computation does not wait for the import then: the computation releases the
    interpreter while compiled code runs. :func:`pyplot` waits for it; an error in it
    is raised there, by the import itself. Does nothing when it has been started or
    pyplot is imported."""
    global _IMPORTING
    if _IMPORTING is None and "matplotlib.pyplot" not in sys.modules:
        # Not a daemon: a daemon thread inside an import at the interpreter's exit can
        # crash it; a command that ends first waits for the import.
        _IMPORTING = threading.Thread(target=_quiet_import, name="towjax-import-pyplot")
        _IMPORTING.start()


def _quiet_import() -> None:
    try:
        _import_pyplot()
    except Exception:  # noqa: BLE001 - pyplot() imports again and raises it
        pass


def pyplot():
    """matplotlib.pyplot, with the Agg backend where there is no display (after the
    import :func:`import_in_background` started, if any)."""
    if _IMPORTING is not None:
        _IMPORTING.join()
    return _import_pyplot()


def _import_pyplot():
    import matplotlib

    headless = sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if headless and "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _snapshot_indices(t: np.ndarray, times: Sequence[float] | None, count: int = 6
                      ) -> list[int]:
    """Indices of the output times nearest to ``times`` (default: ``count`` evenly spaced)."""
    if times is None:
        idx = np.unique(np.round(np.linspace(0, len(t) - 1, min(count, len(t)))).astype(int))
    else:
        idx = [int(np.argmin(np.abs(t - float(s)))) for s in times]
    return list(dict.fromkeys(int(i) for i in idx))


def _depth_axis(ax) -> None:
    if not ax.yaxis_inverted():
        ax.invert_yaxis()


def plot_cable_snapshots(results: Any, times: Sequence[float] | None = None, ax: Any = None):
    """Cable shapes at several times: horizontal distance from the tow point vs depth.

    Args:
        results: :class:`~towjax.trajectory.Trajectory` of a run.
        times: times (s) to draw; each is drawn at the nearest output time
            (default: six evenly spaced output times, first and last included).
        ax: axes to draw on (default: a new figure).

    Returns:
        The figure.
    """
    plt = pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 5), layout="constrained")
    t = np.asarray(results.t)
    pos = np.asarray(results.positions)
    ship = np.asarray(results.ship_position)
    cmap = plt.get_cmap("viridis")
    idx = _snapshot_indices(t, times)
    for n, k in enumerate(idx):
        x = horizontal_distance(pos[k], ship[k])
        colour = cmap(n / max(len(idx) - 1, 1))
        ax.plot(x, pos[k, :, 2], color=colour, label=f"t = {t[k]:g} s")
        ax.plot(x[0], pos[k, 0, 2], "o", color=colour, ms=5)
    _depth_axis(ax)
    ax.set_xlabel("horizontal distance from tow point (m)")
    ax.set_ylabel("depth (m)")
    ax.set_title("Cable shape (dot: body end)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return ax.figure


def plot_time_histories(results: Any, fig: Any = None):
    """Body depth, layback, top and bottom tension and Newton iterations vs time; for
    a vehicle (``results.extra`` holds its outputs) also its roll and pitch and the
    fin deflections.

    Args:
        results: :class:`~towjax.trajectory.Trajectory` of a run.
        fig: an empty figure to draw on (default: a new one).

    Returns:
        The figure (four panels, six for a vehicle, with a shared time axis, s).
    """
    plt = pyplot()
    extra = dict(getattr(results, "extra", {}) or {})
    attitude = [k for k in ("roll_deg", "pitch_deg") if k in extra]
    deflections = [k for k in extra if k.startswith("delta_") and k.endswith("_deg")]
    n_panels = 4 + bool(attitude) + bool(deflections)
    if fig is None:
        fig = plt.figure(figsize=(8, 9 + 2 * (n_panels - 4)), layout="constrained")
    axes = list(np.atleast_1d(fig.subplots(n_panels, 1, sharex=True)))
    t = np.asarray(results.t)
    axes[0].plot(t, results.depth, color="C0")
    axes[0].set_ylabel("body depth (m)")
    _depth_axis(axes[0])
    axes[1].plot(t, results.layback, color="C1")
    axes[1].set_ylabel("layback (m)")
    axes[2].plot(t, np.asarray(results.top_tension) / 1e3, color="C3", label="top (ship)")
    axes[2].plot(t, np.asarray(results.bottom_tension) / 1e3, color="C2", label="bottom (body)")
    axes[2].set_ylabel("tension (kN)")
    axes[2].legend(fontsize="small")
    k = 3
    if attitude:
        for key in attitude:
            axes[k].plot(t, np.asarray(extra[key]), label=key[:-len("_deg")])
        axes[k].set_ylabel("attitude (deg)")
        axes[k].legend(fontsize="small")
        k += 1
    if deflections:
        for key in deflections:
            axes[k].plot(t, np.asarray(extra[key]), label=key[len("delta_"):-len("_deg")])
        axes[k].set_ylabel("fin deflection (deg)")
        axes[k].legend(fontsize="small")
        k += 1
    axes[k].plot(np.asarray(results.step_t), np.asarray(results.newton_iterations),
                 drawstyle="steps-post", color="C4", lw=0.8)
    axes[k].set_ylabel("Newton iterations\nper step")
    axes[k].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig


def plot_steady_shape(steady_state: Any, system: Any, fig: Any = None):
    """A steady state: the cable shape (horizontal distance vs depth) and the
    tension along the cable.

    Args:
        steady_state: :class:`~towjax.steady.SteadyState`.
        system: the :class:`~towjax.system.TowSystem` it belongs to.
        fig: an empty figure to draw on (default: a new one).

    Returns:
        The figure.
    """
    plt = pyplot()
    if fig is None:
        fig = plt.figure(figsize=(10, 4.5), layout="constrained")
    ax_shape, ax_tension = fig.subplots(1, 2, width_ratios=[3, 2])
    shape = steady_shape(steady_state, system)
    summ = steady_summary(steady_state, system)
    ax_shape.plot(shape["horizontal_distance_m"], shape["depth_m"], color="C0")
    ax_shape.plot(shape["horizontal_distance_m"][0], shape["depth_m"][0], "o", color="C0")
    ax_shape.plot([0.0], [shape["depth_m"][-1]], "v", color="k", label="tow point")
    _depth_axis(ax_shape)
    ax_shape.set_xlabel("horizontal distance from tow point (m)")
    ax_shape.set_ylabel("depth (m)")
    ax_shape.set_title(f"Steady tow at {summ['ship_speed_m_s']:.3g} m/s: depth "
                       f"{summ['depth_m']:.1f} m, layback {summ['layback_m']:.1f} m",
                       fontsize="medium")
    ax_shape.legend(fontsize="small")
    ax_tension.plot(shape["s_m"], shape["tension_N"] / 1e3, color="C3")
    ax_tension.set_xlabel("arc length from the body (m)")
    ax_tension.set_ylabel("tension (kN)")
    for ax in (ax_shape, ax_tension):
        ax.grid(True, alpha=0.3)
    return fig


def plot_fan_chart(t: Any, values: Any, command: Any = None, *,
                   bands: Sequence[tuple[float, float]] = ((5.0, 95.0), (25.0, 75.0)),
                   ylabel: str = "depth (m)", invert: bool = True, title: str | None = None,
                   ax: Any = None):
    """A fan chart of many runs: percentile bands and the median of ``values`` over the
    runs at every time, with an optional command.

    Args:
        t: (n_t,) times, s.
        values: (n, n_t) one row per run (e.g. the depth of every successful Monte Carlo
            scenario, m); rows with non-finite values are left out.
        command: (n_t,) or (n, n_t) commanded values (the median over the runs is drawn).
        bands: (low, high) percentile pairs, widest first.
        invert: draw the axis increasing downward (depth).
        ax: axes to draw on (default: a new figure).

    Returns:
        The figure.
    """
    plt = pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(9, 4.5), layout="constrained")
    t = np.asarray(t, dtype=float)
    v = np.atleast_2d(np.asarray(values, dtype=float))
    v = v[np.all(np.isfinite(v), axis=1)]
    for k, (lo, hi) in enumerate(bands):
        if v.shape[0]:
            ax.fill_between(t, np.percentile(v, lo, axis=0), np.percentile(v, hi, axis=0),
                            color="C0", alpha=0.18 + 0.17 * k, lw=0,
                            label=f"p{lo:g}-p{hi:g}")
    if v.shape[0]:
        ax.plot(t, np.median(v, axis=0), color="C0", lw=1.4, label="median")
    if command is not None:
        c = np.asarray(command, dtype=float)
        c = np.median(c, axis=0) if c.ndim == 2 else c
        ax.plot(t, c, color="k", lw=1.0, ls="--", label="command")
    if invert:
        _depth_axis(ax)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title or f"{v.shape[0]} runs", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    return ax.figure


def plot_metric_histograms(metrics: Any, names: Sequence[str] | None = None, *,
                           labels: Sequence[str] | None = None, bins: int = 30,
                           title: str | None = None, fig: Any = None):
    """Histograms of per-run metrics (one panel per metric, non-finite values left out).

    Args:
        metrics: ``{name: (n,) values}``, or a sequence of such mappings drawn overlaid
            (e.g. held-out metrics before and after tuning) with ``labels``.
        names: the metrics to draw (default: every key of the first mapping).
        bins: bins per panel (shared by the overlaid groups).
        fig: an empty figure to draw on (default: a new one).

    Returns:
        The figure; dashed lines mark the 5th, 50th and 95th percentiles.
    """
    plt = pyplot()
    groups = [metrics] if hasattr(metrics, "keys") else list(metrics)
    names = list(groups[0]) if names is None else list(names)
    labels = [None] * len(groups) if labels is None else list(labels)
    cols = min(3, max(len(names), 1))
    rows = -(-len(names) // cols)
    if fig is None:
        fig = plt.figure(figsize=(4.2 * cols, 3.0 * rows + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, name in zip(axes, names, strict=False):
        data = [np.asarray(g[name], dtype=float) for g in groups]
        data = [d[np.isfinite(d)] for d in data]
        finite = [d for d in data if d.size]
        if not finite:
            ax.set_title(f"{name} (no data)", fontsize="small")
            continue
        lo = min(float(d.min()) for d in finite)
        hi = max(float(d.max()) for d in finite)
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
        for k, (d, label) in enumerate(zip(data, labels, strict=True)):
            if not d.size:
                continue
            ax.hist(d, bins=edges, color=f"C{k}", alpha=0.55 if len(groups) > 1 else 0.8,
                    label=label)
            for q in (5, 50, 95):
                ax.axvline(np.percentile(d, q), color=f"C{k}", ls="--", lw=0.8)
        ax.set_title(name, fontsize="small")
        ax.grid(True, alpha=0.3)
        if any(lbl is not None for lbl in labels):
            ax.legend(fontsize="x-small")
    for ax in axes[len(names):]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize="medium")
    return fig


def save_figure(fig: Any, path: str | os.PathLike, *, dpi: int = 150, close: bool = False
                ) -> Path:
    """Save ``fig`` to ``path`` (format from the suffix; parent folders created).

    Args:
        dpi: resolution of raster formats, dots per inch.
        close: close the figure afterwards (frees its memory in pyplot).

    Returns:
        The path written.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    if close:
        pyplot().close(fig)
    return p


def plot_control_surface(z: np.ndarray, title: str = "Fuzzy control surface", fig: Any = None):
    """Heat map with contours of a (19, 19) fuzzy control surface z (rows dE, columns E:
    :func:`towjax.controller.surface`); the Figure."""
    plt = pyplot()
    if fig is None:
        fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    ext = (GRADES[0] - 0.5, GRADES[-1] + 0.5, GRADES[0] - 0.5, GRADES[-1] + 0.5)
    im = ax.imshow(z, origin="lower", extent=ext, cmap="RdBu_r", vmin=-9, vmax=9)
    ax.contour(GRADES, GRADES, z, levels=np.arange(-8, 9, 2), colors="k", linewidths=0.5)
    ax.set_xlabel("scaled error E = K_E e (grade)")
    ax.set_ylabel("scaled error rate dE = K_D de/dt (grade)")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="controller output z (grade)")
    return fig
