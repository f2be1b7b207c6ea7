"""What a Monte Carlo run returns (:class:`MonteCarloResult`) and its statistics
(:func:`summarize`, :func:`summary_table`, :func:`to_columns`)."""

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from towjax.trajectory import STATUS_TEXT


@dataclasses.dataclass(frozen=True)
class MonteCarloResult:
    """Per-scenario inputs and outputs of :func:`montecarlo` (NumPy, SI units).

    Attributes:
        parameters: ``{name: (n,)}`` sampled parameters (see :meth:`ScenarioDistribution.sample`).
        metrics: ``{name: (n,)}`` per-scenario metrics (:func:`towjax.metrics.metrics`:
            depth_rms_error_m, depth_max_error_m, pitch_max_abs_deg, pitch_rms_error_deg,
            top_tension_max_N, newton_max_iterations, and where requested
            time_at_deflection_limit_frac, min_seabed_clearance_m; plus
            newton_mean_iterations and any ``extra`` measures). NaN for a failed scenario.
        status: (n,) run status (0 ok; :data:`towjax.results.STATUS_TEXT`).
        steady_ok: (n,) the steady state converged with a taut cable.
        failed: (n,) status != 0 or no steady state.
        keys: (n, 2) uint32 current keys (with ``parameters``, :func:`run_scenario`
            reruns any scenario).
        t: (n_t,) output times, s (None without series).
        series: ``{name: (n, n_t)}`` time series (empty unless requested).
        info: wall, compile and run times (s), chunk size, devices, processes, steps
            per scenario, throughput (scenario-steps per second of run time), and the
            compiled chunk's memory (XLA's estimate of its arguments, outputs and
            temporaries, bytes; per device with several devices), per scenario of the
            chunk and per lane (about the memory of one scenario in flight).
    """

    parameters: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    status: np.ndarray
    steady_ok: np.ndarray
    failed: np.ndarray
    keys: np.ndarray
    t: np.ndarray | None
    series: dict[str, np.ndarray]
    info: dict

    @property
    def n(self) -> int:
        return int(self.status.shape[0])

    def summary(self, percentiles: Sequence[float] = (5.0, 50.0, 95.0)) -> dict:
        """:func:`summarize` of this result."""
        return summarize(self, percentiles)


def summarize(result: MonteCarloResult, percentiles: Sequence[float] = (5.0, 50.0, 95.0)
              ) -> dict:
    """Statistics of every metric over the successful scenarios.

    Returns ``{"n", "n_ok", "n_failed", "failed_indices", "failures": {reason: count},
    "metrics": {name: {"mean", "std", "min", "max", "p5", "p50", "p95", "n"}}}``: std
    is the sample standard deviation (ddof = 1; NaN with fewer than two successful
    scenarios), percentiles are NumPy's linear interpolation; a metric with no finite
    value gives NaN statistics. Failed scenarios are counted, listed and left out.
    """
    ok = ~result.failed
    failures: dict[str, int] = {}
    for i in np.flatnonzero(result.failed):
        reason = ("no steady state" if not result.steady_ok[i]
                  else STATUS_TEXT.get(int(result.status[i]), f"status {result.status[i]}"))
        failures[reason] = failures.get(reason, 0) + 1
    stats = {}
    for name, values in result.metrics.items():
        v = np.asarray(values, dtype=float)[ok]
        v = v[np.isfinite(v)]
        row = {"n": int(v.size)}
        if v.size:
            row.update(mean=float(np.mean(v)), std=float(np.std(v, ddof=1)) if v.size > 1
                       else math.nan, min=float(np.min(v)), max=float(np.max(v)))
            for q in percentiles:
                row[f"p{q:g}"] = float(np.percentile(v, q))
        else:
            row.update(mean=math.nan, std=math.nan, min=math.nan, max=math.nan,
                       **{f"p{q:g}": math.nan for q in percentiles})
        stats[name] = row
    return {"n": result.n, "n_ok": int(np.sum(ok)), "n_failed": int(np.sum(result.failed)),
            "failed_indices": [int(i) for i in np.flatnonzero(result.failed)],
            "failures": failures, "metrics": stats}


def summary_table(summary: dict, title: str | None = None,
                  columns: Sequence[str] = ("mean", "std", "p5", "p50", "p95", "max")) -> str:
    """A text table of :func:`summarize`'s statistics (one row per metric)."""
    head = ["metric", *columns]
    rows = [[name, *(f"{row.get(c, math.nan):.4g}" for c in columns)]
            for name, row in summary["metrics"].items()]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = lambda r: "  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                     for i, (c, w) in enumerate(zip(r, widths, strict=True)))
    lines = [title] if title else []
    lines += [fmt(head), *[fmt(r) for r in rows]]
    fails = summary["n_failed"]
    detail = ", ".join(f"{k}: {v}" for k, v in summary["failures"].items())
    lines.append(f"  {summary['n_ok']} of {summary['n']} scenarios ok, {fails} failed"
                 + (f" ({detail}; indices {summary['failed_indices'][:20]})" if fails else ""))
    return "\n".join(lines)


def to_columns(result: MonteCarloResult) -> dict[str, np.ndarray]:
    """One column per field of a per-scenario table (metrics.csv): index, failed, status,
    steady_ok, the sampled parameters, the metrics (NaN where failed)."""
    cols = {"scenario": np.arange(result.n), "failed": result.failed.astype(int),
            "status": result.status, "steady_ok": result.steady_ok.astype(int)}
    cols.update(result.parameters)
    cols.update(result.metrics)
    return cols


# ----------------------------------------------------------------- configurations
