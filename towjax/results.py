"""Results of a run: arrays, derived quantities, save/load (.npz) and CSV export."""

import dataclasses

import numpy as np

from towjax.errors import ConvergenceError, OutOfWaterError, SlackCableError
from towjax.frames import tangent

#: printf format of every number towjax writes to CSV: 17 significant digits, so that
#: reading a file back gives the float64 values exactly.
CSV_FORMAT = "%.17g"

#: Status codes of a step.
OK, NOT_CONVERGED, SLACK, NON_FINITE, OUT_OF_WATER = 0, 1, 2, 3, 4
#: What each status code means.
STATUS_TEXT = {OK: "ok", NOT_CONVERGED: "Newton did not converge", SLACK: "cable went slack",
               NON_FINITE: "non-finite values",
               OUT_OF_WATER: "the body or the cable rose above the sea surface"}


@dataclasses.dataclass(frozen=True)
class Results:
    """Output of :func:`simulate` as NumPy arrays (SI units).

    Attributes:
        t: (K,) output times, s (K = outputs + 1, the first is the initial state).
        y: (K, N+1, 6) node values (T, u, v, w, vt, vp).
        positions: (K, N+1, 3) node positions, m.
        z: (K, n_b) terminal unknowns.
        body_position: (K, 3) body position, m.
        ship_position: (K, 3) tow point position, m.
        step_t: (n_steps,) time at the end of each step, s.
        newton_iterations: (n_steps,) Newton updates per step.
        newton_residual: (n_steps,) final max |scaled residual| per step.
        factorizations: (n_steps,) Jacobians formed and factored per step.
        inputs: (K, n_inputs) terminal inputs at the output times (e.g. deflections, rad).
        extra: named (K,) outputs of the terminal (e.g. pitch_deg, delta_main_deg).
        status: 0 if every step succeeded; else the failure code of the first failure.
        failure: dict with the time, residual, iterations, node, tension of the first failure.
        compile_s, run_s: wall time of compilation and of the run, s.
    """

    t: np.ndarray
    y: np.ndarray
    positions: np.ndarray
    z: np.ndarray
    body_position: np.ndarray
    ship_position: np.ndarray
    step_t: np.ndarray
    newton_iterations: np.ndarray
    newton_residual: np.ndarray
    factorizations: np.ndarray
    inputs: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))
    extra: dict = dataclasses.field(default_factory=dict)
    status: int = OK
    failure: dict = dataclasses.field(default_factory=dict)
    compile_s: float = float("nan")
    run_s: float = float("nan")

    @property
    def tension(self) -> np.ndarray:
        return self.y[..., 0]

    @property
    def top_tension(self) -> np.ndarray:
        return self.y[:, -1, 0]

    @property
    def bottom_tension(self) -> np.ndarray:
        return self.y[:, 0, 0]

    @property
    def depth(self) -> np.ndarray:
        """Body depth below the surface (Z), m."""
        return self.body_position[:, 2]

    @property
    def layback(self) -> np.ndarray:
        """Horizontal distance from the ship's tow point to the body, m."""
        d = self.body_position[:, :2] - self.ship_position[:, :2]
        return np.hypot(d[:, 0], d[:, 1])

    def angle_below_horizontal(self, node: int) -> np.ndarray:
        """Cable angle below the horizontal at ``node``, deg (positive: rising to the ship)."""
        t = np.asarray(tangent(self.y[:, node, 4], self.y[:, node, 5]))
        return np.degrees(np.arcsin(np.clip(-t[:, 2], -1, 1)))

    def timeseries(self) -> dict[str, np.ndarray]:
        """The scalar time series written to CSV (one row per output time)."""
        every = len(self.step_t) // max(len(self.t) - 1, 1)
        iters = np.concatenate([[0], self.newton_iterations.reshape(-1, every).max(axis=1)]) \
            if len(self.t) > 1 else np.zeros(1)
        return {
            "t_s": self.t, "depth_m": self.depth, "layback_m": self.layback,
            "top_tension_N": self.top_tension, "bottom_tension_N": self.bottom_tension,
            "top_angle_deg": self.angle_below_horizontal(-1),
            "bottom_angle_deg": self.angle_below_horizontal(0),
            "body_x_m": self.body_position[:, 0], "body_y_m": self.body_position[:, 1],
            **self.extra,
            "newton_iterations": iters,
        }

    def to_csv(self, path) -> None:
        """Write :meth:`timeseries` as CSV with a header row."""
        cols = self.timeseries()
        names = list(cols)
        data = np.column_stack([cols[k] for k in names])
        np.savetxt(path, data, delimiter=",", header=",".join(names), comments="",
                   fmt=CSV_FORMAT)

    def save(self, path) -> None:
        """Save all arrays to a compressed ``.npz``."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                  if f.name not in ("failure", "extra")}
        arrays.update({f"failure_{k}": v for k, v in self.failure.items()})
        arrays.update({f"extra_{k}": v for k, v in self.extra.items()})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path) -> "Results":
        names = {f.name for f in dataclasses.fields(cls)} - {"failure", "extra"}
        with np.load(path) as f:
            kw = {k: f[k] for k in f.files if not k.startswith(("failure_", "extra_"))}
            missing = sorted(names - set(kw))
            if missing:
                raise ValueError(f"{path}: not a complete towjax results file (missing "
                                 f"{', '.join(missing)})")
            failure = {k[len("failure_"):]: f[k].item() for k in f.files
                       if k.startswith("failure_")}
            kw["extra"] = {k[len("extra_"):]: f[k] for k in f.files if k.startswith("extra_")}
        for k in ("status",):
            kw[k] = int(kw[k])
        for k in ("compile_s", "run_s"):
            kw[k] = float(kw[k])
        return cls(failure=failure, **kw)

    def until_failure(self) -> "Results":
        """The part of the run that was computed: after a failed step, the outputs before
        the failure time (and their steps) only; the results themselves when the run
        succeeded. (A failed run's arrays hold the last good state, frozen, up to the
        requested end, so that they stay finite; this drops those rows.)"""
        if self.status == OK or "time" not in self.failure:
            return self
        t_fail = float(self.failure["time"])
        k = max(int(np.sum(self.t < t_fail - 1e-9 * max(abs(t_fail), 1.0))), 1)
        n_steps = len(self.step_t)
        every = n_steps // max(len(self.t) - 1, 1)
        steps = (k - 1) * every
        out = {name: getattr(self, name)[:k] for name in
               ("t", "y", "positions", "z", "body_position", "ship_position")}
        if len(self.inputs) == len(self.t):
            out["inputs"] = self.inputs[:k]
        out.update({name: getattr(self, name)[:steps] for name in
                    ("step_t", "newton_iterations", "newton_residual", "factorizations")})
        extra = {key: v[:k] if len(v) == len(self.t) else v for key, v in self.extra.items()}
        return dataclasses.replace(self, extra=extra, **out)

    def raise_for_status(self) -> None:
        """Raise the first failed step's error, if any (SlackCableError, ConvergenceError)."""
        if self.status == OK:
            return
        f = self.failure
        if self.status == SLACK:
            raise SlackCableError(f["time"], f["node"], f["tension"])
        if self.status == OUT_OF_WATER:
            raise OutOfWaterError(f["time"], "the body" if f["node"] < 0 else
                                  f"cable node {f['node']}", f["depth"], "above the sea surface")
        raise ConvergenceError(f["time"], f["residual"], f["iterations"])

    def summary(self) -> dict:
        """Scalar summary of the run (JSON-ready)."""
        return {
            "t_end_s": float(self.t[-1]), "n_steps": int(len(self.step_t)),
            "n_segments": int(self.y.shape[1] - 1),
            "final_depth_m": float(self.depth[-1]), "final_layback_m": float(self.layback[-1]),
            "max_top_tension_N": float(self.top_tension.max()),
            "min_bottom_tension_N": float(self.bottom_tension.min()),
            "newton_mean_iterations": float(self.newton_iterations.mean()),
            "newton_max_iterations": int(self.newton_iterations.max()),
            "newton_max_residual": float(self.newton_residual.max()),
            "factorizations": int(self.factorizations.sum()),
            **{f"final_{k}": float(v[-1]) for k, v in self.extra.items()},
            **{f"max_abs_{k}": float(np.max(np.abs(v))) for k, v in self.extra.items()},
            "status": int(self.status), "compile_s": self.compile_s, "run_s": self.run_s,
        }
