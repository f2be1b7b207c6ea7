"""Derived quantities of a steady state or a cable shape (NumPy; no physics).

Conventions (MODEL.md section 1): Z is down, so depth = Z; node 0 is the body
end, node N the ship end. *Layback* is the horizontal distance from the ship's tow
point to the body; the cable's angle below the horizontal at a node is
``degrees(asin(-t_Z))`` with ``t = frames.tangent(vt, vp)`` the tangent toward
the ship (positive where the cable rises toward the ship).
"""

from typing import Any

import numpy as np

from towjax.frames import tangent
from towjax.steady import SteadyState
from towjax.system import TowSystem

__all__ = ["angle_below_horizontal", "horizontal_distance", "steady_shape", "steady_summary"]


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
    t = np.asarray(tangent(np.asarray(vt, dtype=float), np.asarray(vp, dtype=float)))
    return np.degrees(np.arcsin(np.clip(-t[..., 2], -1.0, 1.0)))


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


def steady_summary(steady: SteadyState, system: TowSystem) -> dict[str, Any]:
    """Scalar summary of a steady state (JSON-ready, SI units).

    Keys: depth_m (body depth below the surface), layback_m, top_tension_N (at the
    ship), bottom_tension_N (at the body), top_angle_deg and bottom_angle_deg
    (below the horizontal), n_segments, cable_length_m, ship_speed_m_s,
    body_position_m ([X, Y, Z]), newton_iterations, newton_residual.
    """
    st = steady.state
    y = np.asarray(st.y)
    ship = np.asarray(st.ship_position)
    body = np.asarray(system.terminal.body_position(st.z, st.positions[0]))
    angles = angle_below_horizontal(y[[-1, 0], 4], y[[-1, 0], 5])
    return {
        "depth_m": float(body[2]),
        "layback_m": float(horizontal_distance(body, ship)),
        "top_tension_N": float(y[-1, 0]),
        "bottom_tension_N": float(y[0, 0]),
        "top_angle_deg": float(angles[0]),
        "bottom_angle_deg": float(angles[1]),
        "n_segments": int(system.cable.n_segments),
        "cable_length_m": float(system.cable.length),
        "ship_speed_m_s": float(np.linalg.norm(np.asarray(system.ship.velocity(st.time)))),
        "body_position_m": [float(v) for v in body],
        "newton_iterations": int(steady.newton_iterations),
        "newton_residual": float(steady.newton_residual),
    }
