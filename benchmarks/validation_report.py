"""Validation numbers of the core simulator and the vehicle (the values the tests bound).

    python benchmarks/validation_report.py [--json benchmarks/results/validation.json]

Prints a table and writes JSON: steady shape vs an independent scipy integration,
observed orders of convergence in space and time, wave speeds of a taut cable,
the damping of unresolved modes by generalized-alpha, and the vehicle's steady
equilibrium vs an independent scipy solve. The tests in ``tests/`` assert the
same quantities; this script reports their measured values.
"""

import argparse
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from conftest import SPHERE_REFERENCE_ARGS, sphere_system, steady_summary  # noqa: E402
from reference_steady import steady_tow_reference  # noqa: E402
from reference_vehicle import paper_params, vehicle_equilibrium_reference  # noqa: E402
from test_waves import (  # noqa: E402
    RHO_A,
    TENSION,
    arrival_time,
    bump,
    chatter,
    node_velocity,
    taut_system,
)

import towjax as tj  # noqa: E402


def steady_vs_scipy() -> dict:
    ref = steady_tow_reference(**SPHERE_REFERENCE_ARGS)
    out = {}
    for label, n, ratio in (("uniform N=100", 100, 1.0), ("N=400 ratio 1.01", 400, 1.01)):
        system = sphere_system(n, grid_ratio=ratio)
        got = steady_summary(tj.steady_state(system), system)
        out[label] = {k: float(got[k] / ref[k] - 1.0) for k in
                      ("depth_m", "layback_m", "top_tension_N", "bottom_tension_N")}
    out["reference"] = {k: float(ref[k]) for k in ("depth_m", "layback_m", "top_tension_N",
                                                     "bottom_tension_N", "top_angle_deg",
                                                     "bottom_angle_deg")}
    return out


def grid_order() -> dict:
    systems = [sphere_system(n) for n in (50, 100, 200)]
    d = [steady_summary(tj.steady_state(s), s)["depth_m"] for s in systems]
    return {"depths_m": d, "order": float(np.log2((d[1] - d[0]) / (d[2] - d[1])))}


def time_orders() -> dict:
    ship = tj.ShipMotion(speed_times=jnp.array([2.0, 12.0]), speeds=jnp.array([3.14, 2.5]),
                         shape="cosine")
    system = sphere_system(20, ship=ship)
    ss = tj.steady_state(system)
    opts = tj.solver.NewtonOptions(tol=1e-12, max_iterations=30)
    res = {}
    for name, scheme in (("box", tj.BoxScheme()), ("generalized_alpha_0.5",
                                                   tj.GeneralizedAlpha(0.5))):
        out = []
        for dt in (0.4, 0.2, 0.1):
            r = tj.simulate(system, ss, dt=dt, t_end=24.0, output_interval=2.0, scheme=scheme,
                            options=opts)
            out.append([r.depth[-1], r.layback[-1]])
        out = np.array(out)
        orders = np.log2(np.abs(out[0] - out[1]) / np.abs(out[1] - out[2]))
        res[name] = {"depth_order": float(orders[0]), "layback_order": float(orders[1])}
    return res


def wave_speeds() -> dict:
    system = taut_system(200, 1e7, bump(np.pi / 2, 0.02, 0.05, 0.2))
    r = tj.simulate(system, tj.steady_state(system), dt=0.0025, t_end=1.6)
    v = node_velocity(r)[..., 1]
    s = np.asarray(system.cable.node_arclength())
    c_t = (s[160] - s[80]) / (arrival_time(r.t, v[:, 80]) - arrival_time(r.t, v[:, 160]))
    system = taut_system(200, 1e6, bump(0.0, 0.01, 0.001, 0.004))
    r = tj.simulate(system, tj.steady_state(system), dt=5e-5, t_end=0.035)
    dT = r.y[..., 0] - TENSION
    c_l = (s[160] - s[80]) / (arrival_time(r.t, dT[:, 80]) - arrival_time(r.t, dT[:, 160]))
    return {"transverse_m_s": float(c_t),
            "transverse_expected": float(np.sqrt(TENSION / (2 * RHO_A))),
            "longitudinal_m_s": float(c_l),
            "longitudinal_expected": float(np.sqrt(1e6 / RHO_A))}


def damping() -> dict:
    ship = tj.ShipMotion(speed_times=jnp.array([0.0, 0.05, 0.1]),
                         speeds=jnp.array([0.0, 0.01, 0.0]), headings=jnp.zeros(1))
    system = taut_system(20, 1e7, ship)
    ss = tj.steady_state(system)
    out = {}
    for name, scheme in (("box", tj.BoxScheme()), ("generalized_alpha_0.5",
                                                   tj.GeneralizedAlpha(0.5))):
        r = tj.simulate(system, ss, dt=0.05, t_end=5.0, scheme=scheme)
        out[name] = float(chatter(r, slice(-20, None)) / chatter(r, slice(5, 25)))
    return {"late_over_early_chatter": out}


def vehicle_equilibrium() -> dict:
    veh = tj.presets.paper_vehicle()
    water = tj.Water()
    params = paper_params(float(veh.displaced_volume()), float(veh.centre_of_gravity()[0]))
    params["hull_axial_cd"] = veh.hull_axial_cd
    ref = vehicle_equilibrium_reference(params, np.radians(7.0), np.radians(0.4), 3.14)
    M = veh.added_mass_matrix(water).at[0, 0].set(ref["added_mass_linear"][0, 0])
    import dataclasses

    veh = dataclasses.replace(veh, added_mass=M)
    T0, vt0, _, z = veh.steady_end(jnp.array([3.14, 0.0, 0.0]), jnp.zeros(3),
                                   tj.presets.paper_deflections(), water)
    return {"pitch_deg": float(jnp.degrees(z[7])), "pitch_ref_deg": float(ref["theta_deg"]),
            "T0_N": float(T0), "T0_ref_N": float(ref["T0_N"]),
            "vt0_deg": float(jnp.degrees(vt0)), "vt0_ref_deg": float(ref["vt0_deg"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "validation.json"))
    args = ap.parse_args()
    report = {"steady_vs_scipy_relative_error": steady_vs_scipy(), "grid_order": grid_order(),
              "time_orders": time_orders(), "wave_speeds": wave_speeds(), "damping": damping(),
              "vehicle_equilibrium": vehicle_equilibrium()}
    print(json.dumps(report, indent=2))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
