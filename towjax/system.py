"""The coupled system and its discrete step equations (docs/model.md: discretisation,
boundary conditions and terminals, Newton step).

:class:`TowSystem` describes the physical system (cable, terminal, ship, water,
current). :func:`step_residual` returns, for a trial new level, the scaled residual of
every equation of one time step, and :func:`step_jacobian` its Jacobian in the
block-tridiagonal layout of :mod:`towjax.linalg`. The same function gives the
steady equations (``steady=True``: Y^i = Y^{i+1}, rates zero), so there is one
residual for the dynamic, the steady and (by ``vmap``) the batched cases.

Row/unknown ordering (elimination runs from the ship toward the body):

- unknown block k = 0..N-1 is node N-k; the last block is (node 0, terminal Z);
- row block 0 = [3 ship equations; momentum rows of segment N-1];
- row block k = [compatibility rows of segment N-k; momentum rows of segment N-1-k];
- last row block = [compatibility rows of segment 0; 3 coupling + n_b dynamics rows].

Scaling: tension is measured in units of ``tension_ref`` and velocities in
``speed_ref``; segment equations are multiplied by ds_j (compatibility rows / U,
momentum rows / T_ref), so every scaled equation is a dimensionless jump.
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from towjax.cable import (
    Cable,
    NodeTerms,
    load_jacobian,
    node_terms,
    residual_from_terms,
    residual_slopes,
    residual_state_jacobian,
)
from towjax.currents import AbstractCurrent, UniformCurrent
from towjax.frames import angle_trig, cable_frame
from towjax.linalg import BlockTridiagonal
from towjax.schemes import Scheme
from towjax.ship import AbstractShip, ShipMotion
from towjax.terminals import AbstractTerminal, PointBody
from towjax.water import Water

MOMENTUM = slice(3, 6)
COMPAT = slice(0, 3)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TowSystem:
    """Ship, cable, terminal (body) and environment: the system description.

    Attributes:
        cable: the :class:`~towjax.cable.Cable`.
        terminal: what hangs at node 0, an :class:`~towjax.terminals.AbstractTerminal`
            (:class:`~towjax.terminals.PointBody`, :class:`~towjax.vehicle.Vehicle`,
            :class:`~towjax.terminals.Anchor`).
        ship: the tow point's motion, an :class:`~towjax.ship.AbstractShip`.
        water: density and gravity.
        current: an :class:`~towjax.currents.AbstractCurrent`.
    """

    cable: Cable = dataclasses.field(default_factory=Cable)
    terminal: AbstractTerminal = dataclasses.field(default_factory=PointBody)
    ship: AbstractShip = dataclasses.field(default_factory=ShipMotion)
    water: Water = dataclasses.field(default_factory=Water)
    current: AbstractCurrent = dataclasses.field(default_factory=UniformCurrent)

    @property
    def n_nodes(self) -> int:
        return self.cable.n_segments + 1


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Everything known at one time level.

    Attributes:
        time: t, s.
        y: (N+1, 6) node values (T, u, v, w, vt, vp).
        ydot: (N+1, 6) their rates (used by generalized-alpha and the predictor).
        z: (n_b,) terminal unknowns; zdot their rates.
        positions: (N+1, 3) node positions R_j, inertial, m (node N = ship tow point).
        ship_position: (3,) tow point, m.
    """

    time: Array
    y: Array
    ydot: Array
    z: Array
    zdot: Array
    positions: Array
    ship_position: Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scales:
    """Reference magnitudes of the Newton solve (see module docstring)."""

    tension_ref: Array
    speed_ref: Array

    def y(self) -> Array:
        u = self.speed_ref
        return jnp.stack([self.tension_ref, u, u, u, jnp.ones_like(u), jnp.ones_like(u)])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepContext:
    """The known data of one step: old level, forcing at the evaluation levels."""

    old: State
    inv_dt: Array  # 1/dt, 1/s (0 for the steady equations)
    ship_velocity: Array  # (3,) S(t^{i+1})
    currents: Array  # (L, N+1, 3) water velocity at the nodes, per evaluation level
    body_currents: Array  # (L, 3) water velocity at the body, per evaluation level
    inputs: Array  # (L, n_inputs) terminal inputs (e.g. control deflections) per level
    known: "KnownLevels"  # terms of the levels known before the solve (see known_levels)


def prepared(system: TowSystem) -> TowSystem:
    """The system with its terminal's derived properties evaluated once (the terminal's
    ``prepared(water)``, if it has one): what a run's or a steady solve's equations use,
    so that parameter-only quantities (a vehicle's volume, CG, inertia, added mass) are
    not recomputed at every residual and Jacobian evaluation. The same equations; their
    derivatives with respect to the parameters flow through this evaluation."""
    return dataclasses.replace(system, terminal=system.terminal.prepared(system.water))


def node_positions(cable: Cable, y: Array, ship_position: Array) -> Array:
    """R_j by the trapezoid rule from the ship: R_j = R_{j+1} - ds_j <(1+e) t> (m)."""
    ct, st, cp, sp = angle_trig(y[:, 4], y[:, 5])
    stretched = (1.0 + cable.strain(y[:, 0]))[:, None] * jnp.stack([ct * cp, sp, -st * cp], -1)
    steps = cable.segment_lengths()[:, None] * 0.5 * (stretched[1:] + stretched[:-1])
    back = jnp.cumsum(steps[::-1], axis=0)[::-1]
    return ship_position[None, :] - jnp.concatenate([back, jnp.zeros((1, 3))], axis=0)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class KnownLevels:
    """The terms of the time levels that are known before a step is solved.

    The box scheme evaluates the equations at the old and the new level; the old
    level's terms do not change while Newton iterates, so they are evaluated once per
    step (:func:`known_levels`) instead of at every residual evaluation. Leading axis:
    the scheme's known levels (``Scheme.known_levels``), none for a steady solve or
    generalized-alpha.

    Attributes:
        cable: :class:`~towjax.cable.NodeTerms` at the nodes, leaves (K, N+1, ...).
        terminal: (K, n_b) the terminal's dynamics there with zero rates (affine in
            the rates: the rate part is added per evaluation).
    """

    cable: NodeTerms
    terminal: Array


def known_levels(system: TowSystem, scheme: Scheme, old: State, currents: Array,
                 body_currents: Array, inputs: Array) -> KnownLevels:
    """:class:`KnownLevels` of a step from the old level ``old`` and the forcing per level
    (``currents`` (L, N+1, 3), ``body_currents`` (L, 3), ``inputs`` (L, n_inputs))."""
    idx = [i for i, known in enumerate(scheme.known_levels()) if known]
    # Known levels do not depend on the new level: any value of it gives them.
    lv_y, _ = scheme.levels(old.y, old.ydot, old.y, jnp.zeros(()))
    lv_z, _ = scheme.levels(old.z, old.zdot, old.z, jnp.zeros(()))
    term = system.terminal
    terms = [node_terms(lv_y[i], currents[i], system.cable, system.water) for i in idx]
    dyn = [term.dynamics(lv_y[i][0], lv_z[i], jnp.zeros_like(old.z), body_currents[i],
                         inputs[i], system.water) for i in idx]
    if not idx:
        return no_known_levels(system, old)
    return KnownLevels(cable=jax.tree_util.tree_map(lambda *a: jnp.stack(a), *terms),
                       terminal=jnp.stack(dyn))


def no_known_levels(system: TowSystem, old: State) -> KnownLevels:
    """Empty :class:`KnownLevels` (steady solves: every level is the unknown one)."""
    shapes = jax.eval_shape(node_terms, old.y, old.y[:, 1:4], system.cable, system.water)
    return KnownLevels(cable=jax.tree_util.tree_map(lambda a: jnp.zeros((0, *a.shape)), shapes),
                       terminal=jnp.zeros((0, old.z.shape[0])))


def _level_terms(system: TowSystem, scheme: Scheme, ctx: StepContext, levels, currents,
                 known: NodeTerms, steady: bool) -> list:
    """The cable's node terms at every evaluation level: precomputed for known levels."""
    flags = scheme.known_levels()
    out, k = [], 0
    for lev, y_lev in enumerate(levels):
        if flags[lev] and not steady:
            out.append(jax.tree_util.tree_map(lambda a, k=k: a[k], known))
            k += 1
        else:
            out.append(node_terms(y_lev, currents[lev], system.cable, system.water))
    return out


def _cable_rows(y: Array, y_old: Array, ydot_old: Array, currents: Array, known: NodeTerms,
                ds: Array, system: TowSystem, scheme: Scheme, ctx: StepContext, scales: Scales,
                steady: bool) -> Array:
    """Scaled residuals (M, 6) of M consecutive segments from their M+1 nodes (the average
    of F over each segment and the time levels: the box scheme, docs/model.md Eq. 21).

    ``y``, ``y_old``, ``ydot_old``: (M+1, 6) scaled new iterate, old values and rates;
    ``currents`` (L, M+1, 3); ``known``: node terms of the known levels, (K, M+1, ...).
    The step's residual takes all N segments at once; :func:`_cable_blocks` is its
    Jacobian.
    """
    y = y * scales.y()
    if steady:
        y_old = y
    levels, rate = scheme.levels(y_old, ydot_old, y, ctx.inv_dt)
    terms = _level_terms(system, scheme, ctx, levels, currents, known, steady)
    # F at both ends of every segment at every level, in one evaluation: axes (level,
    # end, segment, ...).
    lv = jnp.stack(levels)
    both = jax.tree_util.tree_map(  # leaves (L, M+1, ...) -> (L, 2, M, ...)
        lambda *a: jnp.stack([jnp.stack(a)[:, :-1], jnp.stack(a)[:, 1:]], axis=1), *terms)
    ys = ((lv[:, 1:] - lv[:, :-1]) / ds[:, None])[:, None]
    F = residual_from_terms(both, ys, jnp.stack([rate[:-1], rate[1:]]), system.cable,
                            system.water)
    weights = 0.25 * jnp.asarray(scheme.weights())  # the two ends' mean, weighted by level
    r = jnp.sum(weights[:, None, None, None] * F, axis=(0, 1))
    return r * _row_scale(ds, scales)


def _row_scale(ds: Array, scales: Scales) -> Array:
    """(N, 6) scales of the segments' rows: ds_j / U_ref (compatibility), ds_j / T_ref
    (momentum)."""
    return jnp.concatenate([jnp.broadcast_to(ds[:, None] / scales.speed_ref, (ds.size, 3)),
                            jnp.broadcast_to(ds[:, None] / scales.tension_ref, (ds.size, 3))],
                           axis=1)


def _cable_blocks(y: Array, y_old: Array, ydot_old: Array, currents: Array, known: NodeTerms,
                  ds: Array, system: TowSystem, scheme: Scheme, ctx: StepContext,
                  scales: Scales, steady: bool) -> tuple[Array, Array]:
    """The Jacobian of :func:`_cable_rows` by segment: (A, B), each (N, 6, 6), the
    derivatives of segment j's scaled rows with respect to the scaled unknowns of nodes
    j and j + 1.

    Written out from the residual's structure (docs/model.md Eq. 21): F is affine in
    (Y_s, Y_t) with coefficients of the point's node terms (:func:`towjax.cable.
    residual_slopes`), the box average takes F at both ends of a segment, and the time
    scheme's levels and rate are affine in the new level (scalar coefficients, from a
    derivative of ``scheme.levels``); the node terms' own derivatives are
    :func:`towjax.cable.load_jacobian`. A few multiplications a segment (~2 residual
    evaluations in all) where forward-mode AD of the rows (twelve tangents) cost ~25.
    """
    cable, water = system.cable, system.water
    y_sc = scales.y()
    y_new = y * y_sc
    if steady:
        y_old = y_new
    levels, rate = scheme.levels(y_old, ydot_old, y_new, ctx.inv_dt)
    # d(level)/dY^{i+1} and d(rate)/dY^{i+1}: scalars (the schemes are affine in it).
    slope, rate_slope = jax.jvp(
        lambda t: scheme.levels(t if steady else 0.0 * t, 0.0 * t, t, ctx.inv_dt),
        (jnp.zeros(()),), (jnp.ones(()),))[1]
    terms = _level_terms(system, scheme, ctx, levels, currents, known, steady)
    flags = scheme.known_levels()
    weights = 0.25 * jnp.asarray(scheme.weights())  # the two ends' mean, weighted by level
    A = B = jnp.zeros((ds.size, 6, 6))
    for lev, (lv, tm) in enumerate(zip(levels, terms, strict=True)):
        d_s, d_t = residual_slopes(tm, cable, water)
        # Y_s of segment j is (Y_{j+1} - Y_j) / ds_j at this level, in F at both ends.
        ds_part = (d_s[:-1] + d_s[1:]) * (slope[lev] / ds)[:, None, None]
        A = A + weights[lev] * (rate_slope * d_t[:-1] - ds_part)
        B = B + weights[lev] * (rate_slope * d_t[1:] + ds_part)
        if flags[lev] and not steady:
            continue  # a known level's terms do not move with the new level
        load_jac = load_jacobian(lv, currents[lev], cable, water)
        ys = (lv[1:] - lv[:-1]) / ds[:, None]

        def own(end, tm=tm, load_jac=load_jac, ys=ys):  # dF/dY through one end's terms
            return residual_state_jacobian(jax.tree_util.tree_map(lambda a: a[end], tm),
                                           load_jac[end], ys, rate[end], cable, water)

        A = A + weights[lev] * slope[lev] * own(slice(None, -1))  # node j
        B = B + weights[lev] * slope[lev] * own(slice(1, None))  # node j + 1
    scale = _row_scale(ds, scales)[:, :, None] * y_sc
    return A * scale, B * scale


def _terminal_residual(y0, z, system, scheme, ctx, scales, steady):
    """Scaled coupling (3) and dynamics (n_b) equations of the terminal."""
    term = system.terminal
    z_scale, dyn_scale = term.scales(scales.tension_ref, scales.speed_ref)
    y0 = y0 * scales.y()
    z = z * z_scale
    old = ctx.old
    y0_old, yd0_old, z_old, zd_old = old.y[0], old.ydot[0], old.z, old.zdot
    if steady:
        y0_old, z_old = y0, z
    coupling = term.coupling(y0, z) / scales.speed_ref
    lv_y, _ = scheme.levels(y0_old, yd0_old, y0, ctx.inv_dt)
    lv_z, zd = scheme.levels(z_old, zd_old, z, ctx.inv_dt)
    flags = scheme.known_levels()
    dyn, k = 0.0, 0
    for lev, w in enumerate(scheme.weights()):
        def dynamics(rates, lev=lev):
            return term.dynamics(lv_y[lev], lv_z[lev], rates, ctx.body_currents[lev],
                                 ctx.inputs[lev], system.water)

        if flags[lev] and not steady:  # affine in the rates: known part + rate part
            dyn = dyn + w * (ctx.known.terminal[k] + _rate_terms(term, dynamics, zd,
                                                                 system.water))
            k += 1
        else:
            dyn = dyn + w * dynamics(zd)
    return jnp.concatenate([coupling, dyn * dyn_scale])


def _rate_terms(term, dynamics, zd: Array, water) -> Array:
    """The terminal's dynamics terms that hold the rates: its ``rate_terms``, or the
    derivative of its dynamics along the rates (they are affine in them)."""
    rates = term.rate_terms(zd, water)
    if rates is not None:
        return rates
    return jax.jvp(dynamics, (jnp.zeros_like(zd),), (zd,))[1]


def _ship_residual(yN, ship_velocity, scales):
    """(u, v, w)_N - D_N^T S(t^{i+1}), scaled by the speed reference (paper Eq. 3)."""
    yN = yN * scales.y()
    D = cable_frame(yN[4], yN[5])
    return (yN[1:4] - jnp.sum(D * ship_velocity[:, None], axis=0)) / scales.speed_ref


def _pieces(system: TowSystem, scheme: Scheme, ctx: StepContext, scales: Scales, steady: bool):
    """The three groups of equations as functions of the scaled unknowns they involve."""
    ds = system.cable.segment_lengths()
    old = ctx.old

    def cable_rows(y, y_old, ydot_old, currents, known, dsj):
        return _cable_rows(y, y_old, ydot_old, currents, known, dsj, system, scheme, ctx,
                           scales, steady)

    def ship(yN):
        return _ship_residual(yN, ctx.ship_velocity, scales)

    def term(y0, z):
        return _terminal_residual(y0, z, system, scheme, ctx, scales, steady)

    data = (old.y, old.ydot, ctx.currents, ctx.known.cable)
    return cable_rows, data, ds, ship, term


def step_residual(x_y: Array, x_z: Array, system: TowSystem, scheme: Scheme, ctx: StepContext,
                  scales: Scales, steady: bool = False) -> tuple[Array, Array]:
    """Scaled residual of one step at trial unknowns, in the solver's row ordering.

    Args:
        x_y: (N+1, 6) scaled node unknowns (Y / scales.y()).
        x_z: (n_b,) scaled terminal unknowns.

    Returns:
        (rhs (N, 6), rhs_last (6 + n_b,)): row block k of ``rhs`` is eliminated with
        unknown block k (node N-k); ``rhs_last`` goes with (node 0, Z).
    """
    cable_rows, data, ds, ship, term = _pieces(system, scheme, ctx, scales, steady)
    r = cable_rows(x_y, *data, ds)
    rs, rc = ship(x_y[-1]), term(x_y[0], x_z)
    rr = r[::-1]  # index k is segment N-1-k
    rhs = jnp.concatenate([jnp.concatenate([rs[None], rr[:-1, COMPAT]], axis=0),
                           rr[:, MOMENTUM]], axis=1)
    return rhs, jnp.concatenate([r[0, COMPAT], rc])


def step_jacobian(x_y: Array, x_z: Array, system: TowSystem, scheme: Scheme, ctx: StepContext,
                  scales: Scales, steady: bool = False) -> BlockTridiagonal:
    """Jacobian of :func:`step_residual`, arranged block-tridiagonally: the cable's
    segment blocks written out (:func:`_cable_blocks`), the ship's and the terminal's
    rows by forward-mode AD."""
    cable_rows, data, ds, ship, term = _pieces(system, scheme, ctx, scales, steady)
    # d(rows of segment j)/d(node j), d(...)/d(node j+1): (N, 6, 6) each.
    A, B = _cable_blocks(x_y, *data, ds, system, scheme, ctx, scales, steady)
    Js = jax.jacfwd(ship)(x_y[-1])
    P, Q = jax.jacfwd(term, argnums=(0, 1))(x_y[0], x_z)
    Ar, Br = A[::-1], B[::-1]
    top_d = jnp.concatenate([Js[None], Ar[:-1, COMPAT]], axis=0)
    diag = jnp.concatenate([top_d, Br[:, MOMENTUM]], axis=1)
    lower = jnp.concatenate(
        [jnp.concatenate([jnp.zeros((1, 3, 6)), Br[:-1, COMPAT]], axis=0),
         jnp.zeros_like(Br[:, MOMENTUM])], axis=1)
    upper = jnp.concatenate([jnp.zeros_like(Ar[:, MOMENTUM]), Ar[:, MOMENTUM]], axis=1)
    nb = x_z.shape[0]
    last_diag = jnp.concatenate([
        jnp.concatenate([A[0, COMPAT], jnp.zeros((3, nb))], axis=1),
        jnp.concatenate([P, Q], axis=1)], axis=0)
    last_lower = jnp.concatenate([B[0, COMPAT], jnp.zeros((3 + nb, 6))], axis=0)
    return BlockTridiagonal(lower, diag, upper, last_lower, last_diag)


def step_equations(scheme: Scheme, steady: bool = False):
    """(residual, jacobian) of the step as functions of (x_y, x_z, (system, ctx, scales)):
    the form :func:`towjax.solver.implicit_solve` differentiates."""
    def residual(x_y, x_z, p):
        system, ctx, scales = p
        return step_residual(x_y, x_z, system, scheme, ctx, scales, steady)

    def jacobian(x_y, x_z, p):
        system, ctx, scales = p
        return step_jacobian(x_y, x_z, system, scheme, ctx, scales, steady)

    return residual, jacobian


def to_solver_layout(y: Array, z: Array) -> tuple[Array, Array]:
    """Unknowns (N+1, 6), (n_b,) -> (N, 6) blocks for nodes N..1 and the last (6 + n_b,)."""
    return y[:0:-1], jnp.concatenate([y[0], z])


def from_solver_layout(blocks: Array, last: Array) -> tuple[Array, Array]:
    """Inverse of :func:`to_solver_layout`."""
    y = jnp.concatenate([last[None, :6], blocks[::-1]], axis=0)
    return y, last[6:]


#: The cable's and terminal's unknowns in the solver's block order, as
#: (``to_blocks``, ``from_blocks``): the ``layout`` the step and steady solves give
#: :func:`towjax.solver.newton_solve` / :func:`~towjax.solver.implicit_solve`.
SOLVER_LAYOUT = (to_solver_layout, from_solver_layout)
