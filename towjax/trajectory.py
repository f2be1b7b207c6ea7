"""The one result of a run: :class:`Trajectory` (what :func:`towjax.solve` returns).

A :class:`Trajectory` is a PyTree: inside ``jax.jit``, ``jax.grad`` or ``jax.vmap`` its
fields are arrays (a batch of runs is one Trajectory with a leading batch axis), and
objectives take it apart (:mod:`towjax.metrics`). At the Python edge (a concrete
:func:`towjax.solve`, or :meth:`Trajectory.to_numpy` of a traced one) its arrays are
NumPy arrays and its status, timings and failure are Python numbers; it then has the
derived quantities (tension, layback, cable angles), the CSV time series, save/load
(``.npz``) and the NetCDF Dataset (:meth:`Trajectory.to_xarray`).

Failures are not raised from traced code: ``status`` holds the run's status code
(:data:`towjax.status.OK` = 0) and ``steady_ok`` whether the initial steady state
converged. Check them (:func:`check_trajectory`, :meth:`Trajectory.raise_for_status`)
before trusting a number.
"""

import dataclasses
import json
from typing import Any

import jax
import numpy as np

from towjax._version import __version__
from towjax.errors import (
    ConvergenceError,
    OutOfWaterError,
    RunInterrupted,
    SlackCableError,
    TowjaxError,
)
from towjax.files import write_csv
from towjax.frames import tangent
from towjax.status import INTERRUPTED, NON_FINITE, NOT_CONVERGED, OK, OUT_OF_WATER, SLACK

#: What each status code of a run means (the codes: :mod:`towjax.status`).
STATUS_TEXT = {OK: "ok", NOT_CONVERGED: "Newton did not converge", SLACK: "cable went slack",
               NON_FINITE: "non-finite values",
               OUT_OF_WATER: "the body or the cable rose above the sea surface",
               INTERRUPTED: "interrupted (Ctrl-C)"}

#: Fields indexed by output time (leading axis K = outputs + 1).
OUTPUT_FIELDS = ("t", "y", "positions", "z", "body_position", "ship_position", "deflections",
                 "depth_command", "pitch_command", "pitch", "roll")
#: Fields indexed by time step (leading axis: the number of steps).
STEP_FIELDS = ("step_deflections", "newton_iterations", "newton_residual", "factorizations")
#: Scalars of the run (Python numbers at the edge).
SCALAR_FIELDS = ("dt", "status", "steady_ok", "compile_s", "run_s")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A run: the state at every output time, per-step statistics, status (SI units).

    K = outputs + 1 (the first is the initial state), S = number of steps.

    Attributes:
        t: (K,) output times, s.
        y: (K, N+1, 6) node values (T, u, v, w, vt, vp).
        positions: (K, N+1, 3) node positions, inertial, m.
        z: (K, n_b) terminal unknowns.
        body_position: (K, 3) body origin, inertial, m (``depth`` is its Z).
        ship_position: (K, 3) tow point, inertial, m.
        deflections: (K, n_u) terminal inputs at the output times (e.g. fin deflections,
            rad; in a closed loop those decided at each output time, applied over the
            next step).
        depth_command, pitch_command: (K,) the loop's commands, m and rad (open loop:
            the run's own depth and pitch, so that tracking errors are zero).
        pitch, roll: (K,) the body's attitude, rad (zeros for a point body).
        extra: the terminal's named (K,) outputs (e.g. ``pitch_deg``,
            ``delta_main_deg``; :meth:`~towjax.terminals.AbstractTerminal.describe`).
        step_deflections: (S, n_u) inputs applied over every step, rad.
        newton_iterations: (S,) Newton updates per step.
        newton_residual: (S,) final max |scaled residual| per step.
        factorizations: (S,) Jacobians formed and factored per step.
        dt: time step, s.
        status: 0 if every step succeeded; else the code of the first failure
            (:data:`STATUS_TEXT`; ``INTERRUPTED`` when Ctrl-C stopped the run).
        steady_ok: whether the initial steady state converged (True when the run was
            given its initial state).
        failure: the first failure's time, residual, iterations, depth, node, tension
            (an empty dict at the edge when the run succeeded; after an interrupt: the
            time of the first step not computed).
        compile_s, run_s: wall time of compilation and of the run, s (NaN for a run
            computed inside a trace); ``compile_s`` is what the run waited for its
            program: 0 when it was in memory, less than its compilation when that ran
            in the background while the steady state was solved
            (:func:`towjax.compile_ahead`).
    """

    t: Any
    y: Any
    positions: Any
    z: Any
    body_position: Any
    ship_position: Any
    deflections: Any
    depth_command: Any
    pitch_command: Any
    pitch: Any
    roll: Any
    extra: dict
    step_deflections: Any
    newton_iterations: Any
    newton_residual: Any
    factorizations: Any
    dt: Any
    status: Any = OK
    steady_ok: Any = True
    failure: dict = dataclasses.field(default_factory=dict)
    compile_s: Any = float("nan")
    run_s: Any = float("nan")

    # -- derived quantities (NumPy or jax.numpy alike) --------------------------------

    @property
    def depth(self):
        """(K,) body depth below the surface (Z), m."""
        return self.body_position[..., 2]

    @property
    def tension(self):
        """(K, N+1) cable tension at the nodes, N (node 0 at the body)."""
        return self.y[..., 0]

    @property
    def top_tension(self):
        """(K,) tension at the tow point, N."""
        return self.y[..., -1, 0]

    @property
    def bottom_tension(self):
        """(K,) tension at the body, N."""
        return self.y[..., 0, 0]

    @property
    def inputs(self):
        """The ``deflections`` (the name of :func:`towjax.simulate`'s argument)."""
        return self.deflections

    @property
    def step_t(self):
        """(S,) time at the end of each step, s."""
        n = np.shape(self.newton_iterations)[-1]
        return self.t[..., :1] + self.dt * np.arange(1, n + 1)

    # -- the Python edge -------------------------------------------------------------

    def to_numpy(self) -> "Trajectory":
        """This trajectory with NumPy arrays, and Python numbers for the scalars of a
        single run (what a concrete :func:`towjax.solve` returns)."""
        arrays = jax.tree_util.tree_map(np.asarray, self)
        if np.ndim(arrays.status) != 0:  # a batch: keep the scalars as arrays
            return arrays
        failure = ({k: v.item() for k, v in arrays.failure.items()}
                   if int(arrays.status) != OK else {})
        return dataclasses.replace(
            arrays, dt=float(arrays.dt), status=int(arrays.status),
            steady_ok=bool(arrays.steady_ok), failure=failure,
            compile_s=float(arrays.compile_s), run_s=float(arrays.run_s))

    @property
    def layback(self) -> np.ndarray:
        """Horizontal distance from the ship's tow point to the body, m: negative when the
        body is ahead of the ship (a current faster than the tow), as in the steady
        summary. Ahead is the direction of the tow point's track at each output time
        (+X while the ship is at rest)."""
        d = np.asarray(self.body_position)[:, :2] - np.asarray(self.ship_position)[:, :2]
        return np.copysign(np.hypot(d[:, 0], d[:, 1]), -np.sum(d * self._ahead(), axis=1))

    def _ahead(self) -> np.ndarray:
        """(K, 2) unit vectors along the tow point's horizontal track (+X at rest)."""
        ship = np.asarray(self.ship_position)[:, :2]
        t = np.asarray(self.t)
        if len(t) < 2:
            return np.tile([1.0, 0.0], (len(t), 1))
        v = np.gradient(ship, t, axis=0)
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = speed > 1e-9
        ahead = np.tile([1.0, 0.0], (len(t), 1))
        ahead[moving] = v[moving] / speed[moving, None]
        return ahead

    def angle_below_horizontal(self, node: int) -> np.ndarray:
        """Cable angle below the horizontal at ``node``, deg (positive: rising to the ship)."""
        y = np.asarray(self.y)
        t = np.asarray(tangent(y[:, node, 4], y[:, node, 5]))
        return np.degrees(np.arcsin(np.clip(-t[:, 2], -1, 1)))

    def timeseries(self) -> dict[str, np.ndarray]:
        """The scalar time series written to CSV (one row per output time)."""
        t = np.asarray(self.t)
        iters = np.asarray(self.newton_iterations)
        every = len(iters) // max(len(t) - 1, 1)
        iters = np.concatenate([[0], iters.reshape(-1, every).max(axis=1)]) \
            if len(t) > 1 else np.zeros(1)
        body = np.asarray(self.body_position)
        return {
            "t_s": t, "depth_m": body[:, 2], "layback_m": self.layback,
            "top_tension_N": np.asarray(self.top_tension),
            "bottom_tension_N": np.asarray(self.bottom_tension),
            "top_angle_deg": self.angle_below_horizontal(-1),
            "bottom_angle_deg": self.angle_below_horizontal(0),
            "body_x_m": body[:, 0], "body_y_m": body[:, 1],
            **{k: np.asarray(v) for k, v in self.extra.items()},
            "newton_iterations": iters,
        }

    def to_csv(self, path) -> None:
        """Write :meth:`timeseries` as CSV with a header row."""
        write_csv(path, self.timeseries())

    def to_xarray(self, config: str | None = None, attrs: dict | None = None):
        """This run as an ``xarray.Dataset`` (the extra ``towjax[netcdf]``).

        Dimensions ``time`` (outputs, s), ``node`` (cable nodes, 0 at the body end),
        ``step`` (time steps), ``axis`` (X, Y, Z: inertial, Z down), ``unknown`` (the
        terminal's) and ``input`` (its inputs); every variable has ``units`` and
        ``long_name`` attributes (CF conventions); the status, failure and timings are
        global attributes, and so are ``config`` (the configuration text the run came
        from, when given) and ``attrs`` (numbers and strings as they are, anything else
        as JSON). Write it with ``.to_netcdf(path)`` (or :func:`towjax.netcdf.write`);
        :meth:`from_xarray` and :func:`towjax.netcdf.read` read it back.
        """
        return _to_xarray(self.to_numpy(), config, attrs)

    @classmethod
    def from_xarray(cls, ds) -> "Trajectory":
        """The run held by a Dataset written by :meth:`to_xarray`."""
        return _from_xarray(ds)

    def save(self, path) -> None:
        """Save all arrays to a compressed ``.npz`` (:meth:`load` reads it)."""
        res = self.to_numpy()
        arrays = {f.name: getattr(res, f.name) for f in dataclasses.fields(res)
                  if f.name not in ("failure", "extra")}
        arrays.update({f"failure_{k}": v for k, v in res.failure.items()})
        arrays.update({f"extra_{k}": v for k, v in res.extra.items()})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path) -> "Trajectory":
        """A run saved by :meth:`save` (also files of towjax 0.x's ``Results``, whose
        commands are unknown: NaN)."""
        with np.load(path) as f:
            kw = {k: f[k] for k in f.files if not k.startswith(("failure_", "extra_"))}
            failure = {k[len("failure_"):]: f[k].item() for k in f.files
                       if k.startswith("failure_")}
            extra = {k[len("extra_"):]: f[k] for k in f.files if k.startswith("extra_")}
        return _from_arrays(kw, extra, failure, str(path))

    def until_failure(self) -> "Trajectory":
        """The part of the run that was computed: after a failed step, the outputs before
        the failure time (and their steps) only; the run itself when it succeeded. (A
        failed run's arrays hold the last good state, frozen, up to the requested end, so
        that they stay finite; this drops those rows.)"""
        res = self.to_numpy()
        if res.status == OK or "time" not in res.failure:
            return res
        t_fail = float(res.failure["time"])
        k = max(int(np.sum(res.t < t_fail - 1e-9 * max(abs(t_fail), 1.0))), 1)
        every = len(res.newton_iterations) // max(len(res.t) - 1, 1)
        steps = (k - 1) * every
        out = {name: getattr(res, name)[:k] for name in OUTPUT_FIELDS}
        out.update({name: getattr(res, name)[:steps] for name in STEP_FIELDS})
        extra = {key: v[:k] for key, v in res.extra.items()}
        return dataclasses.replace(res, extra=extra, **out)

    def raise_for_status(self) -> None:
        """Raise the first failure's error, if any (:class:`SlackCableError`,
        :class:`ConvergenceError`, :class:`OutOfWaterError`, :class:`RunInterrupted`;
        a :class:`TowjaxError` when the steady state failed)."""
        res = self.to_numpy()
        if not res.steady_ok:
            raise TowjaxError("the steady state did not converge (or has a slack cable)")
        if res.status == OK:
            return
        f = res.failure
        if res.status == INTERRUPTED:
            raise RunInterrupted(f["time"], res.until_failure())
        if res.status == SLACK:
            raise SlackCableError(f["time"], f["node"], f["tension"])
        if res.status == OUT_OF_WATER:
            raise OutOfWaterError(f["time"], "the body" if f["node"] < 0 else
                                  f"cable node {f['node']}", f["depth"], "above the sea surface")
        raise ConvergenceError(f["time"], f["residual"], f["iterations"])

    def summary(self) -> dict:
        """Scalar summary of the run (JSON-ready)."""
        res = self.to_numpy()
        return {
            "t_end_s": float(res.t[-1]), "n_steps": int(len(res.newton_iterations)),
            "n_segments": int(res.y.shape[1] - 1),
            "final_depth_m": float(res.depth[-1]), "final_layback_m": float(res.layback[-1]),
            "max_top_tension_N": float(res.top_tension.max()),
            "min_bottom_tension_N": float(res.bottom_tension.min()),
            "newton_mean_iterations": float(res.newton_iterations.mean()),
            "newton_max_iterations": int(res.newton_iterations.max()),
            "newton_max_residual": float(res.newton_residual.max()),
            "factorizations": int(res.factorizations.sum()),
            **{f"final_{k}": float(v[-1]) for k, v in res.extra.items()},
            **{f"max_abs_{k}": float(np.max(np.abs(v))) for k, v in res.extra.items()},
            "status": int(res.status), "compile_s": res.compile_s, "run_s": res.run_s,
        }


def check_trajectory(traj: Trajectory) -> None:
    """Raise :class:`~towjax.errors.TowjaxError` if the run or its steady state failed
    (Python edge, not for traced code). On a batch, any failed member raises."""
    status = np.atleast_1d(np.asarray(traj.status))
    ok = np.atleast_1d(np.asarray(traj.steady_ok))
    if not np.all(ok):
        raise TowjaxError(f"the steady state of {int(np.sum(~ok))} of {ok.size} run(s) did not "
                          "converge (or has a slack cable)")
    if np.any(status != OK):
        first = int(status[status != OK][0])
        raise TowjaxError(f"{int(np.sum(status != OK))} of {status.size} run(s) failed: "
                          f"{STATUS_TEXT.get(first, first)} (status {first})")


def _from_arrays(kw: dict, extra: dict, failure: dict, source: str) -> Trajectory:
    """A :class:`Trajectory` from saved arrays (the current names, or towjax 0.x's
    ``Results``: ``inputs`` for the deflections, ``step_t`` for the step, no commands)."""
    if "deflections" not in kw and "inputs" in kw:
        kw["deflections"] = kw.pop("inputs")
    step_t = kw.pop("step_t", None)
    if "dt" not in kw and step_t is not None and len(step_t):
        kw["dt"] = step_t[1] - step_t[0] if len(step_t) > 1 else step_t[0]
    required = ("t", "y", "positions", "z", "body_position", "ship_position", "deflections",
                "newton_iterations", "newton_residual", "factorizations", "dt", "status")
    missing = [k for k in required if k not in kw]
    if missing:
        raise ValueError(f"{source}: not a complete towjax results file (missing "
                         f"{', '.join(missing)})")
    k_out = len(kw["t"])
    nan = np.full(k_out, np.nan)
    kw.setdefault("depth_command", nan)
    kw.setdefault("pitch_command", nan)
    kw.setdefault("pitch", np.radians(extra["pitch_deg"]) if "pitch_deg" in extra
                  else np.zeros(k_out))
    kw.setdefault("roll", np.radians(extra["roll_deg"]) if "roll_deg" in extra
                  else np.zeros(k_out))
    if "step_deflections" not in kw:  # the output-time deflections, held over each interval
        every = len(kw["newton_iterations"]) // max(k_out - 1, 1)
        kw["step_deflections"] = np.repeat(np.asarray(kw["deflections"])[1:], every, axis=0)
    kw.setdefault("steady_ok", True)
    scalars = dict(dt=float(kw.pop("dt")), status=int(kw.pop("status")),
                   steady_ok=bool(kw.pop("steady_ok")),
                   compile_s=float(kw.pop("compile_s", np.nan)),
                   run_s=float(kw.pop("run_s", np.nan)))
    return Trajectory(extra=extra, failure=failure, **scalars, **kw)


#: The node values of Trajectory.y: (name, units, long name), in their order.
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


def _to_xarray(res: Trajectory, config: str | None, attrs: dict[str, Any] | None):
    """:meth:`Trajectory.to_xarray`."""
    try:
        import xarray as xr  # the optional extra
    except ImportError:
        raise ImportError("Trajectory.to_xarray needs xarray: pip install 'towjax[netcdf]'"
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
        inputs=var(("time", "input"), res.deflections, "rad", "the terminal's inputs (e.g. "
                   "fin deflections) at the output times"),
        step_inputs=var(("step", "input"), res.step_deflections, "rad",
                        "the terminal's inputs applied over each step"),
        depth_command=var(t, res.depth_command, "m", "commanded depth"),
        pitch_command=var(t, res.pitch_command, "rad", "commanded pitch"),
        pitch=var(t, res.pitch, "rad", "body pitch"),
        roll=var(t, res.roll, "rad", "body roll"),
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
        "steady_ok": int(res.steady_ok), "dt_s": float(res.dt),
        "failure": json.dumps(res.failure), "compile_s": float(res.compile_s),
        "run_s": float(res.run_s),
    }
    if config is not None:
        glob["config"] = config
    for key, value in (attrs or {}).items():
        plain = isinstance(value, int | float | str) and not isinstance(value, bool)
        glob[key] = value if plain else json.dumps(value)
    return xr.Dataset(data, coords=coords, attrs=glob)


#: Variables of :func:`_to_xarray` that are fields (or derived), not terminal outputs.
_OWN_VARIABLES = {name for name, _, _ in NODE_VALUES} | {
    "node_position", "body_position", "ship_position", "depth", "layback", "top_tension",
    "bottom_tension", "terminal_unknowns", "inputs", "step_inputs", "depth_command",
    "pitch_command", "pitch", "roll", "newton_iterations", "newton_residual",
    "factorizations"}


def _from_xarray(ds) -> Trajectory:
    """:meth:`Trajectory.from_xarray`."""
    kw = dict(t=ds["time"].values, y=np.stack([ds[n].values for n, _, _ in NODE_VALUES], -1),
              positions=ds["node_position"].values, z=ds["terminal_unknowns"].values,
              body_position=ds["body_position"].values,
              ship_position=ds["ship_position"].values, step_t=ds["step_time"].values,
              newton_iterations=ds["newton_iterations"].values,
              newton_residual=ds["newton_residual"].values,
              factorizations=ds["factorizations"].values, deflections=ds["inputs"].values,
              status=ds.attrs["status"], compile_s=ds.attrs["compile_s"],
              run_s=ds.attrs["run_s"])
    for name, var in (("step_deflections", "step_inputs"), ("depth_command", "depth_command"),
                      ("pitch_command", "pitch_command"), ("pitch", "pitch"), ("roll", "roll")):
        if var in ds:
            kw[name] = ds[var].values
    if "dt_s" in ds.attrs:
        kw["dt"] = ds.attrs["dt_s"]
    if "steady_ok" in ds.attrs:
        kw["steady_ok"] = bool(ds.attrs["steady_ok"])
    extra = {k: ds[k].values for k in ds.data_vars if k not in _OWN_VARIABLES}
    return _from_arrays(kw, extra, json.loads(ds.attrs["failure"]), "dataset")


#: towjax 0.x's name of the result of a run (the same class).
Results = Trajectory
