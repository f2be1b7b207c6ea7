"""Results of a run: arrays, derived quantities, save/load (.npz) and CSV export."""

import dataclasses
import json
from typing import Any

import numpy as np

from towjax._version import __version__
from towjax.errors import ConvergenceError, OutOfWaterError, RunInterrupted, SlackCableError
from towjax.files import CSV_FORMAT, write_csv  # noqa: F401 (CSV_FORMAT: re-exported)
from towjax.frames import tangent
from towjax.status import INTERRUPTED, NON_FINITE, NOT_CONVERGED, OK, OUT_OF_WATER, SLACK

#: What each status code of a run means (the codes: :mod:`towjax.status`).
STATUS_TEXT = {OK: "ok", NOT_CONVERGED: "Newton did not converge", SLACK: "cable went slack",
               NON_FINITE: "non-finite values",
               OUT_OF_WATER: "the body or the cable rose above the sea surface",
               INTERRUPTED: "interrupted (Ctrl-C)"}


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
        status: 0 if every step succeeded; else the failure code of the first failure
            (:data:`STATUS_TEXT`; ``INTERRUPTED`` when Ctrl-C stopped the run).
        failure: dict with the time, residual, iterations, node, tension of the first
            failure (after an interrupt: the time of the first step not computed).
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
        """Horizontal distance from the ship's tow point to the body, m: negative when the
        body is ahead of the ship (a current faster than the tow), as in the steady
        summary. Ahead is the direction of the tow point's track at each output time
        (+X while the ship is at rest)."""
        d = self.body_position[:, :2] - self.ship_position[:, :2]
        return np.copysign(np.hypot(d[:, 0], d[:, 1]), -np.sum(d * self._ahead(), axis=1))

    def _ahead(self) -> np.ndarray:
        """(K, 2) unit vectors along the tow point's horizontal track (+X at rest)."""
        ship = self.ship_position[:, :2]
        if len(self.t) < 2:
            return np.tile([1.0, 0.0], (len(self.t), 1))
        v = np.gradient(ship, self.t, axis=0)
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = speed > 1e-9
        ahead = np.tile([1.0, 0.0], (len(self.t), 1))
        ahead[moving] = v[moving] / speed[moving, None]
        return ahead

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
        write_csv(path, self.timeseries())

    def to_xarray(self, config: str | None = None, attrs: dict | None = None):
        """These results as an ``xarray.Dataset`` (the extra ``towjax[netcdf]``).

        Dimensions ``time`` (outputs, s), ``node`` (cable nodes, 0 at the body end),
        ``step`` (time steps), ``axis`` (X, Y, Z: inertial, Z down), ``unknown`` (the
        terminal's) and ``input`` (its inputs); every variable has ``units`` and
        ``long_name`` attributes (CF conventions); the status, failure and timings are
        global attributes, and so are ``config`` (the configuration text the run came
        from, when given) and ``attrs`` (numbers and strings as they are, anything else
        as JSON). Write it with ``.to_netcdf(path)`` (or :func:`towjax.netcdf.write`);
        :meth:`from_xarray` and :func:`towjax.netcdf.read` read it back.
        """
        return _to_xarray(self, config, attrs)

    @classmethod
    def from_xarray(cls, ds) -> "Results":
        """The results held by a Dataset written by :meth:`to_xarray`."""
        return _from_xarray(ds)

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
        if self.status == INTERRUPTED:
            raise RunInterrupted(f["time"], self.until_failure())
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


#: The node values of Results.y: (name, units, long name), in their order.
NODE_VALUES = (
    ("tension", "N", "cable tension"),
    ("velocity_u", "m s-1", "node velocity along the cable tangent t"),
    ("velocity_v", "m s-1", "node velocity along the normal n"),
    ("velocity_w", "m s-1", "node velocity along the binormal b"),
    ("angle_vt", "rad", "in-plane cable angle vt (D = Ry(vt) Rz(vp), docs/model.md)"),
    ("angle_vp", "rad", "out-of-plane cable angle vp (D = Ry(vt) Rz(vp), docs/model.md)"),
)


def _units_of(name: str) -> str:
    """CF units of a named output from its suffix (_deg, _m, _N, _s)."""
    for suffix, units in (("_deg", "degree"), ("_m", "m"), ("_N", "N"), ("_s", "s")):
        if name.endswith(suffix):
            return units
    return "1"


def _to_xarray(res: "Results", config: str | None, attrs: dict[str, Any] | None):
    """:meth:`Results.to_xarray`."""
    try:
        import xarray as xr  # the optional extra
    except ImportError:
        raise ImportError("Results.to_xarray needs xarray: pip install 'towjax[netcdf]'"
                          ) from None
    t = ("time",)
    tn = ("time", "node")
    ta = ("time", "axis")

    def var(dims, data, units, long_name):
        return xr.Variable(dims, np.asarray(data), {"units": units, "long_name": long_name})

    data = {
        name: var(tn, res.y[..., k], units, long_name)
        for k, (name, units, long_name) in enumerate(NODE_VALUES)
    }
    data.update(
        node_position=var(("time", "node", "axis"), res.positions, "m",
                          "node position (inertial X, Y, Z down)"),
        body_position=var(ta, res.body_position, "m", "body position (inertial, Z down)"),
        ship_position=var(ta, res.ship_position, "m", "tow point position (inertial, Z down)"),
        depth=var(t, res.depth, "m", "body depth below the surface"),
        layback=var(t, res.layback, "m", "horizontal distance from the tow point to the "
                    "body (negative: the body ahead of the ship)"),
        top_tension=var(t, res.top_tension, "N", "tension at the tow point"),
        bottom_tension=var(t, res.bottom_tension, "N", "tension at the body"),
        terminal_unknowns=var(("time", "unknown"), res.z, "1",
                              "the terminal's unknowns (docs/model.md, terminals)"),
        inputs=var(("time", "input"), res.inputs, "rad", "the terminal's inputs (e.g. fin "
                   "deflections)"),
        newton_iterations=var(("step",), res.newton_iterations.astype(np.int32), "1",
                              "Newton updates of each step"),
        newton_residual=var(("step",), res.newton_residual, "1",
                            "final max |scaled residual| of each step"),
        factorizations=var(("step",), res.factorizations.astype(np.int32), "1",
                           "Jacobians formed and factored in each step"),
    )
    for name, values in res.extra.items():
        data[name] = var(t, values, _units_of(name), name.replace("_", " "))
    coords = {
        "time": var(t, res.t, "s", "time"),
        "node": xr.Variable(("node",), np.arange(res.y.shape[1], dtype=np.int32),
                            {"long_name": "cable node, 0 at the body end", "units": "1"}),
        "axis": xr.Variable(("axis",), np.array(["X", "Y", "Z"]),
                            {"long_name": "inertial axis (Z down)"}),
        "step_time": var(("step",), res.step_t, "s", "time at the end of each step"),
    }
    glob: dict[str, Any] = {
        "title": "towjax run", "Conventions": "CF-1.8",
        "towjax_version": __version__, "status": int(res.status),
        "status_text": STATUS_TEXT.get(int(res.status), str(res.status)),
        "failure": json.dumps(res.failure), "compile_s": float(res.compile_s),
        "run_s": float(res.run_s),
    }
    if config is not None:
        glob["config"] = config
    for key, value in (attrs or {}).items():
        plain = isinstance(value, int | float | str) and not isinstance(value, bool)
        glob[key] = value if plain else json.dumps(value)
    return xr.Dataset(data, coords=coords, attrs=glob)


def _from_xarray(ds) -> "Results":
    """:meth:`Results.from_xarray`."""
    names = {name for name, _, _ in NODE_VALUES}
    own = names | {"node_position", "body_position", "ship_position", "depth", "layback",
                   "top_tension", "bottom_tension", "terminal_unknowns", "inputs",
                   "newton_iterations", "newton_residual", "factorizations"}
    return Results(
        t=ds["time"].values, y=np.stack([ds[n].values for n, _, _ in NODE_VALUES], axis=-1),
        positions=ds["node_position"].values, z=ds["terminal_unknowns"].values,
        body_position=ds["body_position"].values, ship_position=ds["ship_position"].values,
        step_t=ds["step_time"].values, newton_iterations=ds["newton_iterations"].values,
        newton_residual=ds["newton_residual"].values,
        factorizations=ds["factorizations"].values, inputs=ds["inputs"].values,
        extra={k: ds[k].values for k in ds.data_vars if k not in own},
        status=int(ds.attrs["status"]), failure=json.loads(ds.attrs["failure"]),
        compile_s=float(ds.attrs["compile_s"]), run_s=float(ds.attrs["run_s"]))
