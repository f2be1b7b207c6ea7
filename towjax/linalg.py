"""Structured linear algebra for the Newton step: block-tridiagonal LU, O(N).

The coupled step's Jacobian, with rows grouped six at a time (docs/model.md: Newton step,
see :mod:`towjax.system` for the ordering), is block tridiagonal: N blocks of
6x6 followed by one last, larger block that also holds the terminal's unknowns.

The factorisation is block Gaussian elimination (block Thomas) in which every
diagonal block is inverted by Gauss-Jordan elimination **with partial pivoting**
inside the block (the leading entries of several blocks are zero, so pivoting is
required). Everything is plain ``jnp`` arithmetic in one ``lax.scan``: on CPU,
LAPACK custom calls on 6x6 blocks cost more than the arithmetic. The factor is
stored so that :func:`solve` is linear in the right-hand side and reusable
(chord Newton, implicit differentiation).
"""

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array, lax


def matmul(a: Array, b: Array) -> Array:
    """Small batched matrix product as a broadcast sum (fuses on XLA CPU)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def matvec(a: Array, x: Array) -> Array:
    return jnp.sum(a * x[..., None, :], axis=-1)


def inverse_pivoted(a: Array) -> Array:
    """Inverse of a small square matrix by Gauss-Jordan with partial pivoting.

    A rolled ``fori_loop`` over the columns (small compiled program); no LAPACK
    call. A singular matrix gives non-finite entries, which Newton reports.
    """
    n = a.shape[-1]
    rows = jnp.arange(n)

    def eliminate(c, m):
        col = lax.dynamic_index_in_dim(m, c, axis=1, keepdims=False)
        p = jnp.argmax(jnp.where(rows >= c, jnp.abs(col), -1.0))
        row_c = lax.dynamic_index_in_dim(m, c, axis=0, keepdims=False)
        row_p = lax.dynamic_index_in_dim(m, p, axis=0, keepdims=False)
        m = jnp.where((rows == c)[:, None], row_p, jnp.where((rows == p)[:, None], row_c, m))
        pivot_row = row_p / row_p[c]
        col = lax.dynamic_index_in_dim(m, c, axis=1, keepdims=True)
        return jnp.where((rows == c)[:, None], pivot_row, m - col * pivot_row)

    m = jnp.concatenate([a, jnp.eye(n, dtype=a.dtype)], axis=-1)
    return lax.fori_loop(0, n, eliminate, m)[:, n:]


def solve_small(a: Array, b: Array) -> Array:
    """``a^-1 b`` for a small square ``a`` and a vector ``b`` (:func:`inverse_pivoted`):
    no LAPACK call, so that a stored program holding it loads without initialising
    LAPACK (~0.2 s of a cached command, towjax._executables)."""
    return matvec(inverse_pivoted(a), b)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BlockTridiagonal:
    """A block-tridiagonal matrix with N uniform blocks and one last block.

    Row block k (k = 0..N-1) has ``lower[k]`` (coupling to block k-1; ``lower[0]``
    is ignored), ``diag[k]`` and ``upper[k]`` (coupling to block k+1). The last row
    block (index N, size m >= 6) couples to block N-1 through ``last_lower`` (m x 6)
    and has diagonal ``last_diag`` (m x m); ``upper[N-1]`` multiplies only the first
    six unknowns of the last block.
    """

    lower: Array  # (N, 6, 6)
    diag: Array  # (N, 6, 6)
    upper: Array  # (N, 6, 6)
    last_lower: Array  # (m, 6)
    last_diag: Array  # (m, m)

    def dense(self) -> Array:
        """The assembled dense matrix (tests and debugging only)."""
        n, b = self.diag.shape[0], self.diag.shape[1]
        m = self.last_diag.shape[0]
        size = n * b + m
        out = jnp.zeros((size, size))
        for k in range(n):
            out = out.at[k * b:(k + 1) * b, k * b:(k + 1) * b].set(self.diag[k])
            if k > 0:
                out = out.at[k * b:(k + 1) * b, (k - 1) * b:k * b].set(self.lower[k])
            out = out.at[k * b:(k + 1) * b, (k + 1) * b:(k + 2) * b].set(self.upper[k])
        out = out.at[n * b:, (n - 1) * b:n * b].set(self.last_lower)
        out = out.at[n * b:, n * b:].set(self.last_diag)
        return out


def apply(mat: BlockTridiagonal, x: Array, x_last: Array) -> tuple[Array, Array]:
    """The product of the matrix with (x (N, 6), x_last (m,)), in the same layout."""
    x_prev = jnp.concatenate([jnp.zeros_like(x[:1]), x[:-1]], axis=0)
    x_next = jnp.concatenate([x[1:], x_last[None, :6]], axis=0)
    lower = jnp.concatenate([jnp.zeros_like(mat.lower[:1]), mat.lower[1:]], axis=0)
    out = matvec(lower, x_prev) + matvec(mat.diag, x) + matvec(mat.upper, x_next)
    return out, mat.last_lower @ x[-1] + mat.last_diag @ x_last


def apply_transposed(mat: BlockTridiagonal, x: Array, x_last: Array) -> tuple[Array, Array]:
    """The product of the matrix's transpose with (x (N, 6), x_last (m,)), in the same
    layout (the transpose is not formed; broadcast sums, as :func:`matvec`)."""
    def t_matvec(a, v):  # a^T v over the leading axes
        return jnp.sum(a * v[..., :, None], axis=-2)

    # Block k collects diag[k]^T x[k], lower[k+1]^T x[k+1] and upper[k-1]^T x[k-1];
    # the last row block couples to block N-1 only.
    from_next = jnp.concatenate([t_matvec(mat.lower[1:], x[1:]),
                                 t_matvec(mat.last_lower, x_last)[None]], axis=0)
    from_prev = jnp.concatenate([jnp.zeros_like(x[:1]), t_matvec(mat.upper[:-1], x[:-1])],
                                axis=0)
    out = t_matvec(mat.diag, x) + from_next + from_prev
    last = t_matvec(mat.last_diag, x_last)
    top = t_matvec(mat.upper[-1], x[-1])  # upper[N-1] multiplies the last block's first six
    return out, jnp.concatenate([last[:6] + top, last[6:]])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BlockFactor:
    """LU factor of a :class:`BlockTridiagonal` (inverse pivots and eliminated uppers)."""

    lower: Array
    inv_diag: Array  # (N, 6, 6) inverses of the Schur-complemented diagonal blocks
    elim_upper: Array  # (N, 6, 6) C_k = inv_diag_k @ upper_k
    last_lower: Array
    last_inv_diag: Array


def zero_factor(n: int, m: int) -> BlockFactor:
    """A factor of zeros with the shapes of a system of N uniform 6x6 blocks and a last
    block of size m (a placeholder for a loop's carry, never solved with)."""
    z = jnp.zeros((n, 6, 6))
    return BlockFactor(z, z, z, jnp.zeros((m, 6)), jnp.zeros((m, m)))


def placeholder_factor(y: Array, z: Array) -> BlockFactor:
    """:func:`zero_factor` for the step with node unknowns ``y`` (N+1, 6) and terminal
    unknowns ``z`` (n_b,) (see :func:`towjax.system.to_solver_layout`)."""
    return zero_factor(y.shape[-2] - 1, 6 + z.shape[-1])


def factor(mat: BlockTridiagonal) -> BlockFactor:
    """Block LU factorisation, forward sweep in one ``lax.scan``."""

    def body(c_prev, blocks):
        low, dia, up = blocks
        inv = inverse_pivoted(dia - matmul(low, c_prev))
        c = matmul(inv, up)
        return c, (inv, c)

    n = mat.diag.shape[0]
    lower = jnp.concatenate([jnp.zeros_like(mat.lower[:1]), mat.lower[1:]], axis=0)
    _, (inv_diag, elim_upper) = lax.scan(body, jnp.zeros_like(mat.diag[0]),
                                         (lower, mat.diag, mat.upper), length=n)
    schur = matmul(mat.last_lower, elim_upper[-1])
    last = mat.last_diag - jnp.concatenate(
        [schur, jnp.zeros((schur.shape[0], mat.last_diag.shape[1] - 6))], axis=1)
    return BlockFactor(lower, inv_diag, elim_upper, mat.last_lower, inverse_pivoted(last))


def solve(fac: BlockFactor, rhs: Array, rhs_last: Array) -> tuple[Array, Array]:
    """Solve with a factor: ``rhs`` (N, 6) for the uniform blocks, ``rhs_last`` (m,).

    Returns the solution in the same layout. Linear in the right-hand side.
    """

    def forward(g_prev, blocks):
        low, inv, r = blocks
        g = matvec(inv, r - matvec(low, g_prev))
        return g, g

    g_end, g = lax.scan(forward, jnp.zeros_like(rhs[0]), (fac.lower, fac.inv_diag, rhs))
    x_last = matvec(fac.last_inv_diag, rhs_last - matvec(fac.last_lower, g_end))

    def backward(x_next, blocks):
        gk, c = blocks
        x = gk - matvec(c, x_next)
        return x, x

    _, x = lax.scan(backward, x_last[:6], (g, fac.elim_upper), reverse=True)
    return x, x_last


def solve_transposed(fac: BlockFactor, rhs: Array, rhs_last: Array) -> tuple[Array, Array]:
    """Solve J^T y = c with the factor of J (for adjoints / implicit differentiation).

    With J = Lambda Upsilon (block lower bidiagonal with the Schur-complemented diagonal
    blocks and ``lower``; block upper bidiagonal with identity diagonal and the
    eliminated uppers C_k), J^T = Upsilon^T Lambda^T: a forward sweep with C_k^T, then
    a backward sweep with the transposed inverse pivots. Same layout as :func:`solve`.
    """
    def forward(w_prev, blocks):
        c_prev, r = blocks
        w = r - matvec(jnp.swapaxes(c_prev, -1, -2), w_prev)
        return w, w

    c_shift = jnp.concatenate([jnp.zeros_like(fac.elim_upper[:1]), fac.elim_upper[:-1]], 0)
    w_end, w = lax.scan(forward, jnp.zeros_like(rhs[0]), (c_shift, rhs))
    tail = matvec(jnp.swapaxes(fac.elim_upper[-1], -1, -2), w_end)
    w_last = rhs_last - jnp.concatenate([tail, jnp.zeros(rhs_last.shape[0] - 6)])
    y_last = matvec(jnp.swapaxes(fac.last_inv_diag, -1, -2), w_last)
    # Row k of Lambda^T couples y_k to y_{k+1} through lower_{k+1}^T; the last block
    # couples into block N-1 through last_lower^T. Scanning upward, the carry out of
    # row k is lower_k^T y_k, used by row k-1.
    def backward(coupling, blocks):
        inv, wk, low = blocks
        y = matvec(jnp.swapaxes(inv, -1, -2), wk - coupling)
        return matvec(jnp.swapaxes(low, -1, -2), y), y

    coupling_last = matvec(jnp.swapaxes(fac.last_lower, -1, -2), y_last)
    _, y = lax.scan(backward, coupling_last, (fac.inv_diag, w, fac.lower), reverse=True)
    return y, y_last
