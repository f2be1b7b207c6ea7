"""Derived quantities of a steady state or a cable shape (NumPy; no physics).

Conventions (docs/model.md: frames and unknowns): Z is down, so depth = Z; node 0 is the body
end, node N the ship end. *Layback* is the horizontal distance from the ship's tow
point to the body; the cable's angle below the horizontal at a node is
``degrees(asin(-t_Z))`` with ``t = frames.tangent(vt, vp)`` the tangent toward
the ship (positive where the cable rises toward the ship).
"""

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from towjax.frames import tangent
from towjax.hydrodynamics import lift_slope
from towjax.schedules import as_schedule
from towjax.steady import SteadyState
from towjax.system import TowSystem
from towjax.water import Water

__all__ = ["DOF_NAMES", "angle_below_horizontal", "horizontal_distance", "steady_shape",
           "steady_summary", "terminal_outputs", "vehicle_properties"]

#: Order of the body-axis degrees of freedom of the 6x6 mass matrices.
DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def horizontal_distance(positions: Any, ship_position: Any) -> np.ndarray:
    """Horizontal distance (m) of points from the ship's tow point.

    Args:
        positions: (..., 3) points, m.
        ship_position: tow point, m, broadcastable against ``positions`` (e.g. (3,)
            for one tow point, (K, 1, 3) for K snapshots of (K, N+1, 3) nodes).
    """
    d = np.asarray(positions, dtype=float)[..., :2] - np.asarray(ship_position,
                                                                  dtype=float)[..., :2]
    return np.hypot(d[..., 0], d[..., 1])


def angle_below_horizontal(vt: Any, vp: Any) -> np.ndarray:
    """Cable angle below the horizontal, deg, from the frame angles (rad)."""
    return _angle_of(tangent(np.asarray(vt, dtype=float), np.asarray(vp, dtype=float)))


def _angle_of(t: Any) -> np.ndarray:
    """Angle below the horizontal, deg, of unit tangents (..., 3) (Z down)."""
    return np.degrees(np.arcsin(np.clip(-np.asarray(t)[..., 2], -1.0, 1.0)))


@jax.jit
def _steady_geometry(system: TowSystem, state) -> tuple:
    """What :func:`steady_summary` needs of a steady state, as one compiled program
    instead of a few dozen small ones of eager operations: the body position (m), the
    ship's velocity (m/s) at the state's time, the cable's unit tangents at the ship
    and at the body."""
    body = system.terminal.body_position(state.z, state.positions[0])
    ends = state.y[jnp.array([-1, 0])]
    return body, system.ship.velocity(state.time), tangent(ends[:, 4], ends[:, 5])


def steady_shape(steady: SteadyState, system: TowSystem) -> dict[str, np.ndarray]:
    """Node-by-node steady cable shape (columns for a CSV), SI units.

    Keys: node, s_m (unstretched arc length from the body), x_m, y_m, depth_m,
    horizontal_distance_m (from the tow point), tension_N, angle_below_horizontal_deg.
    """
    st = steady.state
    y = np.asarray(st.y)
    pos = np.asarray(st.positions)
    return {
        "node": np.arange(y.shape[0]),
        "s_m": np.asarray(system.cable.node_arclength()),
        "x_m": pos[:, 0], "y_m": pos[:, 1], "depth_m": pos[:, 2],
        "horizontal_distance_m": horizontal_distance(pos, np.asarray(st.ship_position)),
        "tension_N": y[:, 0],
        "angle_below_horizontal_deg": angle_below_horizontal(y[:, 4], y[:, 5]),
    }


def terminal_outputs(system: TowSystem, z: Any, inputs: Any = None, time: float = 0.0
                     ) -> dict[str, float]:
    """The terminal's named outputs (``describe``) at one state, as floats.

    For a :class:`~towjax.vehicle.Vehicle`: roll_deg, pitch_deg, yaw_deg and one
    ``delta_..._deg`` per movable fin (delta_main_deg, delta_tail_deg). ``inputs``
    (rad; an array or a :class:`~towjax.schedules.Schedule`, evaluated at ``time``
    in s) are the deflections the state was computed with; when they are not given
    or do not match the movable fins, the deflections are reported as NaN. A
    terminal without ``describe`` gives {}.
    """
    n = len(system.terminal.control_names)
    u = np.full(n, np.nan) if inputs is None else np.asarray(as_schedule(inputs).at(time),
                                                             dtype=float)
    if u.shape != (n,):
        u = np.full(n, np.nan)
    return {k: float(v) for k, v in system.terminal.describe(np.asarray(z, dtype=float),
                                                             u).items()}


def steady_summary(steady: SteadyState, system: TowSystem, inputs: Any = None
                   ) -> dict[str, Any]:
    """Scalar summary of a steady state (JSON-ready, SI units).

    Keys: depth_m (body depth below the surface), layback_m (horizontal distance from
    the tow point, negative when the body is ahead of the ship: a current faster than
    the tow), along_track_layback_m (signed distance astern along the ship's velocity),
    y_offset_m (sideways offset from the ship's track, positive to starboard, the
    +Y side when towing along +X), top_tension_N (at the
    ship), bottom_tension_N (at the body), top_angle_deg and bottom_angle_deg
    (below the horizontal), n_segments, cable_length_m, ship_speed_m_s,
    body_position_m ([X, Y, Z]), newton_iterations, newton_residual; for a
    terminal with named outputs (a vehicle) also those of :func:`terminal_outputs`
    (roll_deg, pitch_deg, yaw_deg, delta_main_deg, delta_tail_deg).

    Args:
        steady: the steady state.
        system: the system it belongs to.
        inputs: the terminal inputs it was computed with (a vehicle's deflections,
            rad), to report them.
    """
    st = steady.state
    y = np.asarray(st.y)
    ship = np.asarray(st.ship_position)
    body, ship_velocity, tangents = (np.asarray(a, dtype=float)
                                     for a in _steady_geometry(system, st))
    angles = _angle_of(tangents)
    velocity = ship_velocity[:2]
    speed = float(np.hypot(*velocity))
    ahead = velocity / speed if speed > 0.0 else np.array([1.0, 0.0])  # at rest: along X
    offset = body[:2] - ship[:2]
    astern = -float(offset @ ahead)
    starboard = float(ahead[0] * offset[1] - ahead[1] * offset[0])  # Z down: (-a_y, a_x)
    return {
        "depth_m": float(body[2]),
        "layback_m": float(np.copysign(horizontal_distance(body, ship), astern)),
        "along_track_layback_m": astern,
        "y_offset_m": starboard,
        "top_tension_N": float(y[-1, 0]),
        "bottom_tension_N": float(y[0, 0]),
        "top_angle_deg": float(angles[0]),
        "bottom_angle_deg": float(angles[1]),
        "n_segments": int(system.cable.n_segments),
        "cable_length_m": float(system.cable.length),
        "ship_speed_m_s": float(np.linalg.norm(ship_velocity)),
        "body_position_m": [float(v) for v in body],
        "newton_iterations": int(steady.newton_iterations),
        "newton_residual": float(steady.newton_residual),
        **terminal_outputs(system, st.z, inputs, time=float(st.time)),
    }


def _matrix(m: Any) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(m, dtype=float)]


def _vector(v: Any) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float)]


def vehicle_properties(vehicle: Any, water: Water) -> dict[str, Any]:
    """Derived properties of a :class:`~towjax.vehicle.Vehicle` (JSON-ready, SI units).

    Body axes x forward, y starboard, z down, origin at the hull centre; the 6x6
    matrices are in the DOF order :data:`DOF_NAMES` (units kg, kg m, kg m^2 by block).

    Keys: mass_kg, displaced_volume_m3, weight_N (m g), buoyancy_N (rho g Vol),
    wet_weight_N (weight - buoyancy), cg_m, cb_m, tow_point_m, hull_length_m,
    hull_diameter_m, inertia_kg_m2 (3x3 about the CG), added_mass (6x6 M_A;
    ``added_mass_source`` "given" or "strip theory"), rigid_body_mass (6x6 M_RB about
    the body origin), mass_matrix (M_RB + M_A), dof_order, control_names (the movable
    fins, in the order of the control inputs) and fins: per fin name, orientation,
    movable, chord_m, span_m, area_m2, aspect_ratio (span / chord),
    lift_slope_per_rad (finite-wing CL_alpha(AR), before the lift effectiveness),
    lift_effectiveness, position_m.
    """
    m_rb = np.asarray(vehicle.rigid_body_mass(), dtype=float)
    m_a = np.asarray(vehicle.added_mass_matrix(water), dtype=float)
    volume = float(vehicle.displaced_volume())
    weight = float(vehicle.mass) * float(water.gravity)
    buoyancy = float(water.density) * float(water.gravity) * volume
    fins = []
    for f in vehicle.fins:
        ar = float(f.aspect_ratio())
        fins.append({
            "name": f.name, "orientation": f.orientation, "movable": bool(f.movable),
            "chord_m": float(f.chord), "span_m": float(f.span), "area_m2": float(f.area()),
            "aspect_ratio": ar, "lift_slope_per_rad": float(lift_slope(ar)),
            "lift_effectiveness": float(f.lift_effectiveness),
            "position_m": _vector(f.position),
        })
    return {
        "mass_kg": float(vehicle.mass),
        "displaced_volume_m3": volume,
        "weight_N": weight, "buoyancy_N": buoyancy, "wet_weight_N": weight - buoyancy,
        "cg_m": _vector(vehicle.centre_of_gravity()),
        "cb_m": _vector(vehicle.centre_of_buoyancy()),
        "tow_point_m": _vector(vehicle.tow_point),
        "hull_length_m": float(vehicle.hull_length),
        "hull_diameter_m": float(vehicle.hull_diameter),
        "inertia_kg_m2": _matrix(vehicle.inertia_cg()),
        "added_mass": _matrix(m_a),
        "added_mass_source": "given" if vehicle.added_mass is not None else "strip theory",
        "rigid_body_mass": _matrix(m_rb),
        "mass_matrix": _matrix(m_rb + m_a),
        "dof_order": list(DOF_NAMES),
        "control_names": list(vehicle.control_names),
        "fins": fins,
    }
