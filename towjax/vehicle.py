"""The controllable towed vehicle: description, derived properties and its terminal
equations (docs/model.md: frames and unknowns, boundary conditions and terminals, the
towed vehicle).

A :class:`Vehicle` is a PyTree whose numbers are differentiable leaves: hull,
lifting surfaces (:class:`Fin`), mass properties and tow point. Derived
properties (displaced volume, centre of buoyancy, centre of gravity, inertia
tensor, added-mass matrix) are computed from the geometry unless given, so a
gradient with respect to, say, a chord flows through all of them.

As a terminal of the cable (see :mod:`towjax.terminals`) it has 9 unknowns,
Z = (u, v, w, p, q, r, phi, theta, psi): body-axis velocity (relative to the
ground) and rates, and the Euler angles; its dynamics are Fossen's matrix form
of the Gertler & Hagen equations

    (M_RB + M_A) nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r = tau_W + tau_V + tau_T

plus the kinematics (paper Eqs. 13-15); the coupling is the paper's Eq. 4. The
inputs are the deflections (rad) of the movable fins, in the order of
``Vehicle.control_names``.

Defaults, documented choices:

- displaced volume: hull cylinder pi r^2 L plus each fin's 0.685 t c^2 span
  (NACA 00xx section area); centre of buoyancy at the volume centroid;
- centre of gravity: the centre of buoyancy, 0.05 m lower;
- inertia about the CG: the mass spread uniformly through the hull cylinder,
  Ixx = m r^2 / 2, Iyy = Izz = m (3 r^2 + L^2) / 12;
- added mass: strip theory (hull sections rho pi r^2, fins as flat plates
  rho pi (c/2)^2 per span) with Lamb's k1 for surge and the wings' spanwise second
  moment for roll; a user matrix replaces it.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from towjax import hydrodynamics as hd
from towjax.checks import as_plain, as_scalar, check_array, check_number, check_symmetric, is_traced
from towjax.errors import ConfigError
from towjax.frames import angles_from_tangent, cable_frame, cross, euler_matrix, euler_rates
from towjax.linalg import matvec
from towjax.solver import dense_root
from towjax.terminals import AbstractTerminal
from towjax.water import Water

#: The steady equilibrium's Newton stops at this max |moment residual| / (m g L): a few
#: ulps of its terms (30 updates at most, which a level start needs only at large angles).
EQUILIBRIUM_TOL = 1e-13

HORIZONTAL, VERTICAL = "horizontal", "vertical"


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fin:
    """A lifting surface.

    Attributes:
        chord: m.  span: m (tip to tip for a horizontal wing through the hull).
        position: (3,) hydrodynamic reference point in body axes, m.
        thickness_ratio: section thickness / chord (for the volume).
        lift_effectiveness: eta, multiplies the finite-wing lift slope.
        cd0: zero-lift drag coefficient.  oswald: span efficiency e_o.
        stall_angle: alpha_s of the smooth saturation, rad.
        name: (static) e.g. "main_wing".
        orientation: (static) "horizontal" (normal +z) or "vertical" (normal +y).
        movable: (static) driven by a control input.
    """

    chord: float
    span: float
    position: Array
    thickness_ratio: float = 0.12
    lift_effectiveness: float = 0.9
    cd0: float = 0.01
    oswald: float = 0.9
    stall_angle: float = 0.3
    name: str = dataclasses.field(default="fin", metadata=dict(static=True))
    orientation: str = dataclasses.field(default=HORIZONTAL, metadata=dict(static=True))
    movable: bool = dataclasses.field(default=False, metadata=dict(static=True))

    @property
    def normal_axis(self) -> int:
        return 2 if self.orientation == HORIZONTAL else 1

    def area(self) -> Array:
        return self.chord * self.span

    def aspect_ratio(self) -> Array:
        return self.span / self.chord

    def volume(self) -> Array:
        return 0.685 * self.thickness_ratio * self.chord**2 * self.span


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Vehicle(AbstractTerminal):
    """A towed vehicle: cylindrical hull, lifting surfaces, mass properties, tow point.

    Attributes:
        hull_length, hull_diameter: m.
        fins: tuple of :class:`Fin`.
        mass: kg (in air).
        tow_point: (3,) r_T in body axes, m.
        volume: displaced volume, m^3 (None: from the geometry).
        cb: (3,) centre of buoyancy, m (None: volume centroid).
        cg: (3,) centre of gravity, m (None: 0.05 m below the CB).
        inertia: (3, 3) inertia tensor about the CG, kg m^2 (None: uniform hull).
        added_mass: (6, 6) M_A, kg, kg m, kg m^2 (None: strip theory).
        rigid_mass: (6, 6) M_RB about the origin (None, the usual: from the mass, CG and
            inertia; :meth:`prepared` stores it).
        hull_axial_cd: Cx on the frontal area.  hull_crossflow_cd: Cdc on the diameter.
        hull_profile: (static) "cylinder" or "spheroid" (for the added-mass strips).
    """

    hull_length: float
    hull_diameter: float
    fins: tuple
    mass: float
    tow_point: Array
    volume: Array | None = None
    cb: Array | None = None
    cg: Array | None = None
    inertia: Array | None = None
    added_mass: Array | None = None
    rigid_mass: Array | None = None
    hull_axial_cd: float = 0.3
    hull_crossflow_cd: float = 1.1
    hull_profile: str = dataclasses.field(default="cylinder", metadata=dict(static=True))

    n_unknowns = 9

    # ---- derived properties -------------------------------------------------------
    @property
    def control_names(self) -> tuple[str, ...]:
        """Names of the movable fins, in the order of the control inputs."""
        return tuple(f.name for f in self.fins if f.movable)

    def hull_volume(self) -> Array:
        return jnp.pi * self.hull_diameter**2 / 4.0 * self.hull_length

    def displaced_volume(self) -> Array:
        if self.volume is not None:
            return jnp.asarray(self.volume, dtype=float)
        return self.hull_volume() + sum(f.volume() for f in self.fins)

    def centre_of_buoyancy(self) -> Array:
        if self.cb is not None:
            return jnp.asarray(self.cb, dtype=float)
        moment = sum(f.volume() * jnp.asarray(f.position, dtype=float) for f in self.fins)
        total = self.hull_volume() + sum(f.volume() for f in self.fins)
        return moment / total

    def centre_of_gravity(self) -> Array:
        if self.cg is not None:
            return jnp.asarray(self.cg, dtype=float)
        return self.centre_of_buoyancy() + jnp.array([0.0, 0.0, 0.05])

    def inertia_cg(self) -> Array:
        if self.inertia is not None:
            return jnp.asarray(self.inertia, dtype=float)
        r, L, m = self.hull_diameter / 2.0, self.hull_length, self.mass
        return jnp.diag(jnp.stack([m * r**2 / 2, m * (3 * r**2 + L**2) / 12,
                                   m * (3 * r**2 + L**2) / 12]))

    def rigid_body_mass(self) -> Array:
        """M_RB (6x6) about the body origin."""
        if self.rigid_mass is not None:
            return jnp.asarray(self.rigid_mass, dtype=float)
        return hd.rigid_body_mass(self.mass, self.centre_of_gravity(), self.inertia_cg())

    def strip_theory_added_mass(self, water: Water) -> Array:
        """M_A by strip theory (see the module docstring), 6x6."""
        rho = water.density
        x, w, frac = hd.hull_sections(self.hull_length, self.hull_profile)
        a_hull = rho * jnp.pi * (0.5 * self.hull_diameter * frac) ** 2
        M = hd.strip_added_mass(x, w, a_hull, a_hull)
        k1, _, _ = hd.lamb_k_factors(self.hull_length / self.hull_diameter)
        vol = jnp.sum(jnp.pi * (0.5 * self.hull_diameter * frac) ** 2 * w)
        M = M + k1 * rho * vol * jnp.outer(jnp.eye(6)[0], jnp.eye(6)[0])
        e_roll = jnp.eye(6)[3]
        for f in self.fins:
            a = rho * jnp.pi * (f.chord / 2.0) ** 2 * f.span  # flat plate, normal to the fin
            pos = jnp.asarray(f.position, dtype=float)
            if f.orientation == HORIZONTAL:  # moves along z
                g = hd.vertical_direction(pos[0], pos[1])
            else:  # moves along y
                g = hd.lateral_direction(pos[0], pos[2])
            M = M + hd.plate_added_mass(a, g)
            # spanwise spread of the plate about its reference point: roll inertia
            M = M + a * f.span**2 / 12.0 * jnp.outer(e_roll, e_roll)
        return M

    def prepared(self, water: Water) -> "Vehicle":
        """This vehicle with its derived properties evaluated and stored (displaced
        volume, centres of buoyancy and gravity, inertia, added mass): what a run's
        steps use, so that they are evaluated once per run, not in every residual and
        Jacobian evaluation. Derivatives with respect to the geometry flow through
        this evaluation, so they are unchanged."""
        return dataclasses.replace(self, volume=self.displaced_volume(),
                                   cb=self.centre_of_buoyancy(), cg=self.centre_of_gravity(),
                                   inertia=self.inertia_cg(),
                                   added_mass=self.added_mass_matrix(water),
                                   rigid_mass=self.rigid_body_mass())

    def added_mass_matrix(self, water: Water) -> Array:
        if self.added_mass is not None:
            return jnp.asarray(self.added_mass, dtype=float)
        return self.strip_theory_added_mass(water)

    def mass_matrix(self, water: Water) -> Array:
        """M_RB + M_A, 6x6."""
        return self.rigid_body_mass() + self.added_mass_matrix(water)

    # ---- loads --------------------------------------------------------------------
    def loads(self, nu: Array, angles: Array, current: Array, deflections: Array,
              cable_force: Array, water: Water) -> Array:
        """tau_W + tau_V + tau_T - C_RB(nu) nu - C_A(nu_r) nu_r (body axes, 6-vector).

        Args:
            nu: (6,) body velocity relative to the ground and rates.
            angles: (3,) Euler angles (rad).
            current: (3,) water velocity, inertial components (m/s).
            deflections: (n_controls,) deflections of the movable fins (rad).
            cable_force: (3,) force of the cable on the vehicle, inertial (N).
        """
        E = euler_matrix(angles[0], angles[1], angles[2])
        nu_r = nu - jnp.concatenate([matvec(E, current), jnp.zeros(3)])
        rho, g = water.density, water.gravity
        tau = hd.restoring_load(self.mass * g, rho * g * self.displaced_volume(),
                                self.centre_of_gravity(), self.centre_of_buoyancy(), E)
        tau = tau + hd.hull_load(self.hull_length, self.hull_diameter, self.hull_axial_cd,
                                 self.hull_crossflow_cd, nu_r, rho)
        if self.fins:  # all fins in one vectorised evaluation
            fins = self.fins
            movable = np.cumsum([f.movable for f in fins]) - 1
            delta = jnp.stack([deflections[k] if f.movable else jnp.zeros(())
                               for f, k in zip(fins, movable, strict=True)])
            stack = lambda name: jnp.stack([jnp.asarray(getattr(f, name), dtype=float)  # noqa: E731
                                            for f in fins])
            tau = tau + hd.fin_load(stack("chord"), stack("span"), stack("position"),
                                    [f.normal_axis for f in fins], delta,
                                    stack("lift_effectiveness"), stack("cd0"), stack("oswald"),
                                    stack("stall_angle"), nu_r, rho)
        tau = tau + hd.point_load(matvec(E, cable_force),
                                  jnp.asarray(self.tow_point, dtype=float))
        coriolis = (hd.coriolis_force(self.rigid_body_mass(), nu)
                    + hd.coriolis_force(self.added_mass_matrix(water), nu_r))
        return tau - coriolis

    # ---- terminal interface -------------------------------------------------------
    def tow_point_velocity(self, z: Array) -> Array:
        """E^T (V + omega x r_T): velocity of the tow point, inertial (m/s)."""
        E = euler_matrix(z[6], z[7], z[8])
        return matvec(E.T, z[:3] + cross(z[3:6], jnp.asarray(self.tow_point, dtype=float)))

    def coupling(self, y0: Array, z: Array) -> Array:
        return matvec(cable_frame(y0[4], y0[5]), y0[1:4]) - self.tow_point_velocity(z)

    def dynamics(self, y0: Array, z: Array, zdot: Array, current: Array, inputs: Array,
                 water: Water) -> Array:
        # One traced copy for all its uses (the step, its Jacobian, the implicit
        # derivative, every level): a nested jit is traced once per argument signature
        # and transformed from its jaxpr; XLA inlines it, so the program is the same.
        return _dynamics(self, y0, z, zdot, current, inputs, water)

    def _dynamics(self, y0: Array, z: Array, zdot: Array, current: Array, inputs: Array,
                  water: Water) -> Array:
        pull = y0[0] * cable_frame(y0[4], y0[5])[:, 0]
        M = self.mass_matrix(water)
        motion = matvec(M, zdot[:6]) - self.loads(z[:6], z[6:9], current, inputs, pull, water)
        kinematics = zdot[6:9] - euler_rates(z[6:9], z[3:6])
        return jnp.concatenate([motion, kinematics])

    def rate_terms(self, zdot: Array, water: Water) -> Array:
        """The part of :meth:`dynamics` that holds the rates (it is affine in them):
        (M nu_dot, Euler-angle rates)."""
        return jnp.concatenate([matvec(self.mass_matrix(water), zdot[:6]), zdot[6:9]])

    def scales(self, tension_ref: Array, speed_ref: Array) -> tuple[Array, Array]:
        L = jnp.asarray(self.hull_length, dtype=float)
        rate = speed_ref / L
        z_scale = jnp.stack([speed_ref] * 3 + [rate] * 3 + [jnp.ones_like(rate)] * 3)
        dyn = jnp.stack([1.0 / tension_ref] * 3 + [1.0 / (tension_ref * L)] * 3
                        + [1.0 / rate] * 3)
        return z_scale, dyn

    def body_position(self, z: Array, r0: Array) -> Array:
        E = euler_matrix(z[6], z[7], z[8])
        return r0 - matvec(E.T, jnp.asarray(self.tow_point, dtype=float))

    def _steady_loads(self, angles, ship_velocity, current, inputs, water):
        """Loads other than the cable's in steady towing (nu = E S, omega = 0), and E."""
        E = euler_matrix(angles[0], angles[1], angles[2])
        nu = jnp.concatenate([matvec(E, ship_velocity), jnp.zeros(3)])
        return self.loads(nu, angles, current, inputs, jnp.zeros(3), water), E

    def cable_pull_in_equilibrium(self, angles, ship_velocity, current, inputs, water):
        """The cable force (inertial, N) that balances all other forces at this attitude."""
        tau, E = self._steady_loads(angles, ship_velocity, current, inputs, water)
        return -matvec(E.T, tau[:3])

    def equilibrium_residual(self, angles: Array, ship_velocity: Array, current: Array,
                             inputs: Array, water: Water) -> Array:
        """Moment balance of steady towing (docs/model.md: steady state), / (m g L).

        With nu = E S, omega = 0 and nu_dot = 0 the force balance is linear in the cable
        force F, so F is eliminated (:meth:`cable_pull_in_equilibrium`) and only the
        three moment equations remain, in the three Euler angles.
        """
        tau, E = self._steady_loads(angles, ship_velocity, current, inputs, water)
        pull_body = -tau[:3]
        moment = tau[3:] + cross(jnp.asarray(self.tow_point, dtype=float), pull_body)
        return moment / (self.mass * water.gravity * self.hull_length)

    def equilibrium(self, ship_velocity: Array, current: Array, inputs: Array, water: Water,
                    iterations: int = 30) -> Array:
        """Euler angles of steady towing: damped Newton (at most 0.2 rad per update) from
        a level attitude on the ship's heading, to round-off or ``iterations`` updates
        (:func:`towjax.solver.dense_root`: derivatives by the implicit function theorem,
        not through the iterations)."""
        heading = jnp.arctan2(ship_velocity[1], ship_velocity[0])
        x0 = jnp.stack([0.0 * heading, 0.0 * heading, heading])  # steers only: no tangent

        def moments(x, p):
            vehicle, s, c, u, w = p
            return vehicle.equilibrium_residual(x, s, c, u, w)

        return dense_root(moments, x0, (self, ship_velocity, current, inputs, water),
                          tol=EQUILIBRIUM_TOL, max_iterations=iterations, max_step=0.2).x

    def steady_end(self, ship_velocity: Array, current: Array, inputs: Array, water: Water):
        """Cable-end tension and angles and Z of steady towing."""
        angles = self.equilibrium(ship_velocity, current, inputs, water)
        pull = self.cable_pull_in_equilibrium(angles, ship_velocity, current, inputs, water)
        tension = jnp.sqrt(jnp.sum(pull**2))
        vt, vp = angles_from_tangent(pull / tension)
        E = euler_matrix(angles[0], angles[1], angles[2])
        z = jnp.concatenate([matvec(E, ship_velocity), jnp.zeros(3), angles])
        return tension, vt, vp, z

    def attitude(self, z: Array) -> Array:
        """(3,) roll, pitch, yaw (rad): the unknowns z[6:9]."""
        return z[6:9]

    def describe(self, z: Array, inputs: Array) -> dict:
        """Named outputs for results: attitude in degrees and the deflections."""
        out = {"roll_deg": jnp.degrees(z[..., 6]), "pitch_deg": jnp.degrees(z[..., 7]),
               "yaw_deg": jnp.degrees(z[..., 8])}
        for k, name in enumerate(self.control_names):
            key = {"main_wing": "delta_main_deg", "tail_wing": "delta_tail_deg"}.get(
                name, f"delta_{name}_deg")
            out[key] = jnp.degrees(inputs[..., k])
        return out

    def check(self, prefix: str = "body", water: Water | None = None) -> None:
        """A towed vehicle (body axes x forward, z down, origin at the hull centre).

        - mass, hull_length, hull_diameter > 0 (kg, m); volume > 0 (m^3) if given;
          hull_axial_cd, hull_crossflow_cd >= 0;
        - tow_point (3,) finite and no farther than one hull length from the hull
          centre (m); cg, cb (3,) finite if given;
        - inertia (3, 3) symmetric positive definite (kg m^2) if given; added_mass
          (6, 6) symmetric if given, and then (with ``water``) M_RB + M_A positive
          definite (strip theory always is);
        - each fin ``body.fin[i]``: chord, span > 0 (m); position (3,) finite;
          orientation "horizontal" or "vertical"; thickness_ratio, lift_effectiveness,
          cd0 >= 0; oswald > 0; stall angle in (0, 90] deg; names unique.
        """
        for name in ("mass", "hull_length", "hull_diameter"):
            check_number(f"{prefix}.{name}", getattr(self, name), minimum=0.0, strict=True)
        for name in ("hull_axial_cd", "hull_crossflow_cd"):
            check_number(f"{prefix}.{name}", getattr(self, name), minimum=0.0)
        if self.volume is not None:
            check_number(f"{prefix}.volume", self.volume, minimum=0.0, strict=True)
        tow = check_array(f"{prefix}.tow_point", self.tow_point, shape=(3,))
        if tow is not None and not is_traced(self.hull_length):
            length = float(self.hull_length)
            distance = float(np.linalg.norm(tow))
            if distance > length:
                raise ConfigError(f"{prefix}.tow_point", as_plain(tow),
                                  f"is {distance:.4g} m from the hull centre, farther than one "
                                  f"hull length ({length:g} m): body axes are x forward, z down, "
                                  "origin at the hull centre")
        for name in ("cg", "cb"):
            if getattr(self, name) is not None:
                check_array(f"{prefix}.{name}", getattr(self, name), shape=(3,))
        if self.inertia is not None:
            check_array(f"{prefix}.inertia", self.inertia, shape=(3, 3))
            check_symmetric(f"{prefix}.inertia", self.inertia, positive_definite=True)
        if self.added_mass is not None:
            check_array(f"{prefix}.added_mass", self.added_mass, shape=(6, 6))
            check_symmetric(f"{prefix}.added_mass", self.added_mass)
        if self.rigid_mass is not None:
            check_array(f"{prefix}.rigid_mass", self.rigid_mass, shape=(6, 6))
            check_symmetric(f"{prefix}.rigid_mass", self.rigid_mass, positive_definite=True)
        names: dict[str, int] = {}
        for i, fin in enumerate(self.fins):
            f = f"{prefix}.fin[{i}]"
            if fin.orientation not in (HORIZONTAL, VERTICAL):
                raise ConfigError(f"{f}.orientation", fin.orientation,
                                  f'must be "{HORIZONTAL}" or "{VERTICAL}"')
            for name in ("chord", "span", "oswald"):
                check_number(f"{f}.{name}", getattr(fin, name), minimum=0.0, strict=True)
            for name in ("thickness_ratio", "lift_effectiveness", "cd0"):
                check_number(f"{f}.{name}", getattr(fin, name), minimum=0.0)
            check_array(f"{f}.position", fin.position, shape=(3,))
            if not is_traced(fin.stall_angle):
                stall = math.degrees(as_scalar(f"{f}.stall_angle_deg", fin.stall_angle))
                check_number(f"{f}.stall_angle_deg", stall, minimum=0.0, strict=True)
                if stall > 90.0:
                    raise ConfigError(f"{f}.stall_angle_deg", stall, "must be at most 90 deg")
            if fin.name in names:
                raise ConfigError(f"{f}.name", fin.name,
                                  f"must be unique ({prefix}.fin[{names[fin.name]}] has the same "
                                  "name)")
            names[fin.name] = i


        if water is None or self.added_mass is None or is_traced(self) or is_traced(water):
            return
        total = np.asarray(self.mass_matrix(water), dtype=float)
        eig = np.linalg.eigvalsh(0.5 * (total + total.T))
        if not eig[0] > 0.0:
            raise ConfigError(f"{prefix}.added_mass", as_plain(np.asarray(self.added_mass)),
                              "makes M_RB + M_A not positive definite (smallest eigenvalue "
                              f"{eig[0]:.4g}); the added mass of a body in an ideal fluid is "
                              "positive semi-definite")


_dynamics = jax.jit(lambda vehicle, *args: vehicle._dynamics(*args))
