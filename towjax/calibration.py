"""Calibration of the paper preset's unknown quantities (docs/model.md: the paper preset).

The paper gives the steady state (3.14 m/s, delta_m = 7 deg, delta_t = 0.4 deg:
depth 253.6 m, zero pitch) but not the vehicle's displaced volume or centre of
gravity. Both are solved for with Newton on the steady equations, derivatives
from JAX (:func:`towjax.trim.solve_steady_targets`):

- displaced volume V: sets the net weight, hence the depth. Plausible range
  0.05-0.47 m^3: from a free-flooding fairing around dense internals up to the
  fully sealed hull and fins (0.468 m^3 from the geometry).
- CG x position x_G: sets the pitch trim. Plausible range -0.5..+0.6 m (within
  the middle 50 % of the 2.5 m hull; a towed body's CG sits forward, near the
  tow point and the main wing, at x = +0.5 m).

Run ``towjax calibrate`` to recompute the values stored in
:data:`towjax.presets.CALIBRATED`.
"""

import jax.numpy as jnp

from towjax import presets
from towjax.trim import solve_steady_targets

RANGES = dict(volume=(0.05, 0.47), cg_x=(-0.5, 0.6))


def level_cg_x(volume: float, n_segments: int = 100) -> float:
    """x_G that zeroes the pitching moment at zero pitch for a given volume.

    At theta = 0 the moment is linear in x_G (weight m g at x_G), so this is exact;
    it puts Newton on the level-trim branch (the pitch equilibrium has other, far
    branches)."""
    system = presets.paper(n_segments, volume=volume, cg_x=0.0)
    veh, water = system.terminal, system.water
    S = system.ship.velocity(0.0)
    m0 = veh.equilibrium_residual(jnp.zeros(3), S, jnp.zeros(3), presets.paper_deflections(),
                                  water)[1]
    return float(m0 * veh.hull_length)


def calibrate_paper_preset(n_segments: int = 100, volume_guess: float = 0.2) -> dict:
    """(volume m^3, cg_x m) giving depth 253.6 m and zero pitch; with the outputs."""
    d = presets.paper_deflections()
    guess = (volume_guess, level_cg_x(volume_guess, n_segments))

    def make(p, _):
        return presets.paper(n_segments, volume=p[0], cg_x=p[1]), d

    p, out = solve_steady_targets(make, jnp.asarray(guess), jnp.array([presets.PAPER_DEPTH, 0.0]),
                                  what="paper-preset calibration")
    result = dict(volume=float(p[0]), cg_x=float(p[1]), depth_m=float(out[0]),
                  pitch_deg=float(jnp.degrees(out[1])), n_segments=n_segments)
    result["in_range"] = all(lo <= result[k] <= hi for k, (lo, hi) in RANGES.items())
    return result
