"""Presets: the paper's towed system (docs/model.md: the paper preset; the source paper's Table 1).

Table 1 is written with its x axis toward the tail; in towjax's body frame
(x forward, z down, origin at the hull centre) the positions are: tow point
r_T = (+0.5, 0, -0.3) m, main wing at (+0.5, 0, 0), horizontal tail at
(-1.0, 0, 0), vertical tail at (-1.0, 0, 0) (mounted on top; its reference point
as given).

The paper does not give EA, the drag coefficients, the displaced volume, the
CG/CB or the fins' lift effectiveness. Chosen (with the reason):

- cable EA = 1.0e7 N (a 15 mm steel-armoured tow cable), Cdn = 1.5, Cdt = 0.01,
  Ca = 1 (the model's defaults, docs/model.md; typical of stranded cable);
- hull axial Cx = 0.85 on the frontal area: the paper's "circular cylindrical
  main body" taken as flat-ended, Hoerner's value for L/D ~ 6 (a faired nose would
  give ~0.3; the larger drag also keeps a healthier cable tension at the
  vehicle); cross-flow Cdc = 1.1 (circular cylinder, subcritical);
- fins: NACA 0012-like (t/c = 0.12), CD0 = 0.01, Oswald e = 0.9, stall 0.3 rad;
- **calibrated** (see :mod:`towjax.calibration`): the displaced volume and the
  CG's x position, so that the steady tow at 3.14 m/s with delta_m = 7 deg,
  delta_t = 0.4 deg has depth 253.6 m and zero pitch. The values stored below are
  the output of ``towjax calibrate`` (rerun it after changing any
  other number here).
"""

import math

import jax.numpy as jnp

from towjax import controller
from towjax.cable import Cable
from towjax.closed_loop import ControlLoop, SineDepthCommand
from towjax.ship import ShipMotion
from towjax.system import TowSystem
from towjax.vehicle import HORIZONTAL, VERTICAL, Fin, Vehicle
from towjax.water import Water

#: Steady-state deflections of the paper's scenario, rad (7 deg and 0.4 deg).
PAPER_DEFLECTIONS = (7.0, 0.4)
PAPER_SPEED = 3.14
PAPER_DEPTH = 253.6

#: Calibrated values (towjax.calibration.calibrate_paper_preset), see module docstring.
CALIBRATED = dict(volume=0.19162006719546928, cg_x=0.24212085358501004)


def paper_fins() -> tuple[Fin, ...]:
    return (
        Fin(chord=0.7, span=2.3, position=jnp.array([0.5, 0.0, 0.0]), name="main_wing",
            orientation=HORIZONTAL, movable=True),
        Fin(chord=0.5, span=1.6, position=jnp.array([-1.0, 0.0, 0.0]), name="tail_wing",
            orientation=HORIZONTAL, movable=True),
        Fin(chord=0.5, span=1.4, position=jnp.array([-1.0, 0.0, 0.0]), name="vertical_tail",
            orientation=VERTICAL, movable=False),
    )


def paper_vehicle(volume: float | None = None, cg_x: float | None = None) -> Vehicle:
    """The paper's towed vehicle (Table 1) with the calibrated unknowns."""
    volume = CALIBRATED["volume"] if volume is None else volume
    cg_x = CALIBRATED["cg_x"] if cg_x is None else cg_x
    return Vehicle(hull_length=2.5, hull_diameter=0.4, fins=paper_fins(), mass=530.0,
                   tow_point=jnp.array([0.5, 0.0, -0.3]), volume=jnp.asarray(volume),
                   hull_axial_cd=0.85, hull_crossflow_cd=1.1,
                   cb=jnp.zeros(3), cg=jnp.stack([jnp.asarray(cg_x, dtype=float), 0.0, 0.05]))


def paper_grid_ratio(n_segments: int) -> float:
    """Geometric grid refined toward the vehicle, ds_{j+1}/ds_j = 1 + 3/N.

    In the paper's steady state the cable leaves the vehicle almost horizontally
    with a low tension (~0.5 kN against 23 N/m of wet weight: a radius of
    curvature of ~20 m), so the shape changes fastest there; this grid puts
    ~1 m segments at the vehicle for N = 100 (2 m for N = 50) and keeps the
    discrete steady depth within ~1 cm of the converged value.
    """
    return 1.0 + 3.0 / n_segments


def paper_cable(n_segments: int = 100, grid_ratio: float | None = None) -> Cable:
    ratio = paper_grid_ratio(n_segments) if grid_ratio is None else grid_ratio
    return Cable(length=600.0, diameter=0.015, mass_per_length=2.5, EA=1.0e7, Cdn=1.5,
                 Cdt=0.01, Ca_normal=1.0, Ca_tangential=0.0, grid_ratio=ratio,
                 n_segments=n_segments)


def paper(n_segments: int = 100, grid_ratio: float | None = None,
          **vehicle_overrides) -> TowSystem:
    """The paper's towed system: straight tow at 3.14 m/s along +X."""
    return TowSystem(cable=paper_cable(n_segments, grid_ratio),
                     terminal=paper_vehicle(**vehicle_overrides),
                     ship=ShipMotion.constant(PAPER_SPEED), water=Water(1025.0, 9.81))


def paper_deflections() -> jnp.ndarray:
    """(delta_main, delta_tail) of the paper's steady state, rad."""
    return jnp.deg2rad(jnp.array(PAPER_DEFLECTIONS))


#: Controller gains of the paper scenario (the paper gives none). Chosen by a grid
#: search over the paper run (N = 50, paper-exact controller, printed table,
#: positional form) for the paper's metrics (t >= 400 s): depth loop
#: K_E = 6 grades/m, K_D = 5 grades/(m/s), K_U = 1 deg/grade; pitch loop
#: K_E = 3 grades/deg, K_D = 3 grades/(deg/s), K_U = 0.2 deg/grade. Measured:
#: depth RMS 0.19 m, max 0.38 m, |pitch| <= 0.44 deg, never at a limit. A small tail
#: gain matters most: the paper vehicle is nearly neutral in pitch and the
#: quantised (19-grade) output makes larger tail gains chatter.
PAPER_GAINS = dict(depth=(6.0, 5.0, 1.0), pitch_per_deg=(3.0, 3.0, 0.2))


def paper_controller(mode: str = "exact", table: str = "printed", **kw):
    """Fuzzy controller parameters of the paper scenario (see :data:`PAPER_GAINS`)."""
    depth, pitch = controller.gains_from_config_units(PAPER_GAINS["depth"],
                                                      PAPER_GAINS["pitch_per_deg"])
    return controller.fuzzy_params(mode=mode, table=table, depth_gains=depth,
                                   pitch_gains=pitch, **kw)


#: PID baseline gains (same grid-search procedure): depth kp 6 deg/m, ki 0.05 deg/(m s),
#: kd 3 deg/(m/s); pitch kp 1.0 rad/rad, ki 0, kd 0.2 s.
PAPER_PID_GAINS = dict(kp_deg=(6.0, 57.29577951308232), ki_deg=(0.05, 0.0),
                       kd_deg=(3.0, 11.459155902616464))


def paper_pid(**kw):
    """PID baseline parameters of the paper scenario (see :data:`PAPER_PID_GAINS`)."""
    g = {k: tuple(math.radians(v) for v in vals) for k, vals in PAPER_PID_GAINS.items()}
    return controller.pid_params(kp=g["kp_deg"], ki=g["ki_deg"], kd=g["kd_deg"], **kw)


def paper_loop(params=None):
    """The paper's closed loop: h_d = 253.6 + 10 sin(2 pi t / 600) from t = 300 s, theta_d = 0."""
    return ControlLoop(paper_controller() if params is None else params,
                       SineDepthCommand(h0=PAPER_DEPTH, amplitude=10.0, period=600.0,
                                        start=300.0), 300.0)
