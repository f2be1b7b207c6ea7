"""The coupled system and its discrete step equations (MODEL.md sections 3, 4, 6).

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
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from towjax.cable import Cable, cable_residual
from towjax.currents import UniformCurrent
from towjax.frames import cable_frame, tangent
from towjax.linalg import BlockTridiagonal
from towjax.schemes import Scheme
from towjax.ship import ShipMotion
from towjax.terminals import PointBody
from towjax.water import Water

MOMENTUM = slice(3, 6)
COMPAT = slice(0, 3)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TowSystem:
    """Ship, cable, terminal (body) and environment: the system description.

    Attributes:
        cable: the :class:`~towjax.cable.Cable`.
        terminal: what hangs at node 0 (:class:`~towjax.terminals.PointBody`,
            :class:`~towjax.terminals.Anchor`, ...).
        ship: the tow point's motion.
        water: density and gravity.
        current: any PyTree with ``velocity(position, time)``.
    """

    cable: Cable = dataclasses.field(default_factory=Cable)
    terminal: Any = dataclasses.field(default_factory=PointBody)
    ship: ShipMotion = dataclasses.field(default_factory=ShipMotion)
    water: Water = dataclasses.field(default_factory=Water)
    current: Any = dataclasses.field(default_factory=UniformCurrent)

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


def node_positions(cable: Cable, y: Array, ship_position: Array) -> Array:
    """R_j by the trapezoid rule from the ship: R_j = R_{j+1} - ds_j <(1+e) t> (m)."""
    stretched = (1.0 + cable.strain(y[:, 0]))[:, None] * tangent(y[:, 4], y[:, 5])
    steps = cable.segment_lengths()[:, None] * 0.5 * (stretched[1:] + stretched[:-1])
    back = jnp.cumsum(steps[::-1], axis=0)[::-1]
    return ship_position[None, :] - jnp.concatenate([back, jnp.zeros((1, 3))], axis=0)


def _segment_residual(yj, yj1, ctx_j, cable, water, scheme, ds, inv_dt, scales, steady):
    """Scaled residual of one segment (the box average of F, MODEL.md Eq. 21)."""
    ysc = scales.y()
    yj, yj1 = yj * ysc, yj1 * ysc
    yj_old, yj1_old, ydj_old, ydj1_old, uc_j, uc_j1 = ctx_j
    if steady:
        yj_old, yj1_old = yj, yj1
    lv_j, yd_j = scheme.levels(yj_old, ydj_old, yj, inv_dt)
    lv_j1, yd_j1 = scheme.levels(yj1_old, ydj1_old, yj1, inv_dt)
    r = 0.0
    for lev, w in enumerate(scheme.weights()):
        ys = (lv_j1[lev] - lv_j[lev]) / ds
        r = r + 0.5 * w * (cable_residual(lv_j[lev], ys, yd_j, uc_j[lev], cable, water)
                           + cable_residual(lv_j1[lev], ys, yd_j1, uc_j1[lev], cable, water))
    row_scale = jnp.concatenate([jnp.full(3, ds / scales.speed_ref),
                                 jnp.full(3, ds / scales.tension_ref)])
    return r * row_scale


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
    dyn = 0.0
    for lev, w in enumerate(scheme.weights()):
        dyn = dyn + w * term.dynamics(lv_y[lev], lv_z[lev], zd, ctx.body_currents[lev],
                                      ctx.inputs[lev], system.water)
    return jnp.concatenate([coupling, dyn * dyn_scale])


def _ship_residual(yN, ship_velocity, scales):
    """(u, v, w)_N - D_N^T S(t^{i+1}), scaled by the speed reference (paper Eq. 3)."""
    yN = yN * scales.y()
    D = cable_frame(yN[4], yN[5])
    return (yN[1:4] - D.T @ ship_velocity) / scales.speed_ref


def _pieces(system: TowSystem, scheme: Scheme, ctx: StepContext, scales: Scales, steady: bool):
    """The three groups of equations as functions of the scaled unknowns they involve."""
    cable, old = system.cable, ctx.old
    ds = cable.segment_lengths()
    seg_ctx = (old.y[:-1], old.y[1:], old.ydot[:-1], old.ydot[1:],
               jnp.swapaxes(ctx.currents[:, :-1], 0, 1), jnp.swapaxes(ctx.currents[:, 1:], 0, 1))

    def seg(yj, yj1, cj, dsj):
        return _segment_residual(yj, yj1, cj, cable, system.water, scheme, dsj, ctx.inv_dt,
                                 scales, steady)

    def ship(yN):
        return _ship_residual(yN, ctx.ship_velocity, scales)

    def term(y0, z):
        return _terminal_residual(y0, z, system, scheme, ctx, scales, steady)

    return seg, seg_ctx, ds, ship, term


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
    seg, seg_ctx, ds, ship, term = _pieces(system, scheme, ctx, scales, steady)
    r = jax.vmap(seg)(x_y[:-1], x_y[1:], seg_ctx, ds)
    rs, rc = ship(x_y[-1]), term(x_y[0], x_z)
    rr = r[::-1]  # index k is segment N-1-k
    rhs = jnp.concatenate([jnp.concatenate([rs[None], rr[:-1, COMPAT]], axis=0),
                           rr[:, MOMENTUM]], axis=1)
    return rhs, jnp.concatenate([r[0, COMPAT], rc])


def step_jacobian(x_y: Array, x_z: Array, system: TowSystem, scheme: Scheme, ctx: StepContext,
                  scales: Scales, steady: bool = False) -> BlockTridiagonal:
    """Jacobian of :func:`step_residual`: per-segment blocks by forward-mode AD
    (``vmap`` of ``jacfwd`` over segments), arranged block-tridiagonally."""
    seg, seg_ctx, ds, ship, term = _pieces(system, scheme, ctx, scales, steady)
    A, B = jax.vmap(jax.jacfwd(seg, argnums=(0, 1)))(x_y[:-1], x_y[1:], seg_ctx, ds)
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
