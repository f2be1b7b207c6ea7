"""tuning: Adam, L-BFGS, Levenberg-Marquardt / Gauss-Newton and bounds.

Small problems only; each objective is a module-level function so that its compiled loop
is shared between tests (the optimisers cache on the identity of the function).
"""

import dataclasses
import io
import runpy
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares

import towjax  # noqa: F401  (float64)
from tuning.bounds import Bounded, Identity, Interval, Positive, quadratic_penalty
from tuning.least_squares import gauss_newton
from tuning.optimizers import (
    REASONS,
    ProgressPrinter,
    _lbfgs_jit,
    adam,
    adam_init,
    adam_update,
    lbfgs,
)

# Submodules are imported directly: an editable install made before tuning/__init__.py
# existed maps ``tuning`` to a namespace package (``pip install -e .`` refreshes it).

# ----------------------------------------------------------------------------- problems


def rosenbrock(x):
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def rosen_start(n):
    return jnp.tile(jnp.array([-1.2, 1.0]), n // 2)


_rng = np.random.default_rng(42)
_M = _rng.normal(size=(8, 8))
A_SPD = jnp.asarray(_M @ _M.T / 8 + np.eye(8))  # condition number ~ 10..100
B_VEC = jnp.asarray(_rng.normal(size=8))
X_STAR = np.linalg.solve(np.asarray(A_SPD), np.asarray(B_VEC))


def quadratic(x):
    return 0.5 * x @ A_SPD @ x - B_VEC @ x


def quadratic_tree(p):
    """The same quadratic on a dict PyTree (x split as a (2,) and a (2, 3) leaf)."""
    x = jnp.concatenate([p["head"], p["tail"].ravel()])
    return quadratic(x)


T_FIT = jnp.linspace(0.0, 5.0, 40)
TRUE_FIT = {"a": 2.0, "k": 0.7, "c": 0.3}
X0_FIT = {"a": 1.0, "k": 0.3, "c": 0.0}


def decay(p):
    return p["a"] * jnp.exp(-p["k"] * T_FIT) + p["c"]


Y_CLEAN = np.asarray(decay(TRUE_FIT))
SIGMA = 0.02
Y_NOISY = Y_CLEAN + SIGMA * np.random.default_rng(7).normal(size=Y_CLEAN.shape)


@jax.jit
def _fit_lm(y):
    return gauss_newton(lambda p: decay(p) - y, X0_FIT, method="lm")


@jax.jit
def _fit_gn(y):
    return gauss_newton(lambda p: decay(p) - y, X0_FIT, method="gn")


def fit(y, method):
    return (_fit_lm if method == "lm" else _fit_gn)(jnp.asarray(y))


def vec(p):
    return np.array([float(p[k]) for k in ("a", "k", "c")])


@pytest.fixture(scope="module")
def rosen_results():
    return {(n, ls): lbfgs(rosenbrock, rosen_start(n), maxiter=300, line_search=ls)
            for n, ls in ((2, "wolfe"), (10, "wolfe"), (10, "armijo"))}


# ----------------------------------------------------------------------------- L-BFGS


@pytest.mark.parametrize("key", [(2, "wolfe"), (10, "wolfe"), (10, "armijo")])
def test_lbfgs_rosenbrock(rosen_results, key):
    res = rosen_results[key]
    assert res.success and res.message == "gtol"
    np.testing.assert_allclose(res.params, np.ones(key[0]), atol=1e-6)
    assert float(res.grad_norm) <= 1e-8
    assert float(res.loss) == pytest.approx(float(rosenbrock(res.params)), abs=1e-30)


def test_lbfgs_history(rosen_results):
    res = rosen_results[(10, "wolfe")]
    h = res.history
    n = int(h.n_iterations)
    assert 10 < n < 300 and bool(h.converged) and REASONS[int(h.reason)] == "gtol"
    loss = np.asarray(h.loss)
    assert np.all(np.diff(loss[: n + 1]) <= 0.0)  # Wolfe line search: monotone
    assert np.all(np.isfinite(loss[: n + 1])) and np.all(np.isnan(loss[n + 1:]))
    assert np.all(np.isnan(np.asarray(h.grad_norm)[n + 1:]))
    xs = np.asarray(h.params)
    assert xs.shape == (301, 10)
    np.testing.assert_array_equal(xs[0], rosen_start(10))
    np.testing.assert_array_equal(xs[n], res.params)
    assert np.all(np.isnan(xs[n + 1:]))
    assert loss[0] == pytest.approx(float(rosenbrock(rosen_start(10))))


def test_lbfgs_quadratic_and_pytree_under_jit():
    res = lbfgs(quadratic, jnp.zeros(8), maxiter=100, gtol=1e-12)
    np.testing.assert_allclose(res.params, X_STAR, atol=1e-10)

    p0 = {"head": jnp.zeros(2), "tail": jnp.zeros((2, 3))}

    @jax.jit
    def solve(p):
        r = lbfgs(quadratic_tree, p, maxiter=100, gtol=1e-12)
        return r.params, r.history.params, r.history.n_iterations

    params, hist_params, n = solve(p0)
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(p0)
    assert hist_params["tail"].shape == (101, 2, 3)
    assert np.all(np.isnan(np.asarray(hist_params["head"])[int(n) + 1:]))
    got = np.concatenate([params["head"], np.ravel(params["tail"])])
    np.testing.assert_allclose(got, X_STAR, atol=1e-10)


def test_lbfgs_closure_over_traced_data():
    @jax.jit
    def solve(b):
        return lbfgs(lambda x: 0.5 * x @ A_SPD @ x - b @ x, jnp.zeros(8), gtol=1e-12).params

    for b in (B_VEC, 2.0 * B_VEC):
        np.testing.assert_allclose(solve(b), np.linalg.solve(A_SPD, b), atol=1e-10)


def test_lbfgs_args_are_data_of_one_compiled_loop():
    """args reach the objective as data: two right-hand sides, one compile."""
    def objective(x, b):
        return 0.5 * x @ A_SPD @ x - b @ x

    before = _lbfgs_jit._cache_size()
    for b in (B_VEC, 2.0 * B_VEC):
        res = lbfgs(objective, jnp.zeros(8), gtol=1e-12, args=(b,))
        np.testing.assert_allclose(res.params, np.linalg.solve(A_SPD, b), atol=1e-10)
    assert _lbfgs_jit._cache_size() == before + 1
    with pytest.raises(ValueError, match="args must be a tuple"):
        lbfgs(objective, jnp.zeros(8), args=B_VEC)


def test_lbfgs_xtol_ftol():
    res = lbfgs(quadratic, jnp.zeros(8), gtol=0.0, ftol=1e-10)
    assert res.message == "ftol" and res.success
    res = lbfgs(quadratic, jnp.zeros(8), gtol=0.0, xtol=1e-8)
    assert res.message == "xtol" and res.success
    np.testing.assert_allclose(res.params, X_STAR, atol=1e-6)
    res = lbfgs(quadratic, jnp.zeros(8), maxiter=2, gtol=0.0)
    assert res.message == "maxiter" and not res.success and int(res.history.n_iterations) == 2


def nan_off_start(x):
    """Finite only at x = 0."""
    return jnp.sum((x - 3.0) ** 2) + jnp.where(jnp.sum(jnp.abs(x)) > 0.0, jnp.nan, 0.0)


def nan_wall(x):
    """(x - 3)^2, but NaN beyond x[0] = 1."""
    return jnp.sum((x - 3.0) ** 2) + jnp.where(x[0] > 1.0, jnp.nan, 0.0)


def test_non_finite_objective_stops_with_finite_params():
    res = lbfgs(nan_off_start, jnp.zeros(3))
    assert res.message == "non-finite" and not res.success
    assert int(res.history.n_iterations) == 0
    np.testing.assert_array_equal(res.params, np.zeros(3))

    # a finite gradient whose norm overflows is no gradient either: it used to give a
    # zero step and a "converged" ftol stop at the start
    res = lbfgs(lambda x: 1e200 * jnp.sum(x**2) + 1e300 * x[0], jnp.ones(3), ftol=1e-3)
    assert res.message == "non-finite" and not res.success
    assert int(res.history.n_iterations) == 0

    res = lbfgs(nan_wall, jnp.zeros(3), maxiter=50)
    assert res.message in ("non-finite", "line search failed")
    assert np.all(np.isfinite(res.params)) and np.isfinite(float(res.loss))
    assert 0.9 < float(res.params[0]) <= 1.0

    res = adam(nan_wall, jnp.zeros(3), steps=100, learning_rate=0.3)
    n = int(res.history.n_iterations)
    assert res.message == "non-finite" and 0 < n < 100
    assert np.all(np.isfinite(res.params)) and float(res.params[0]) <= 1.0
    np.testing.assert_array_equal(np.asarray(res.history.params)[n], res.params)

    res = lbfgs(lambda x: jnp.sum(x) * jnp.nan, jnp.ones(2))
    assert res.message == "non-finite"
    np.testing.assert_array_equal(res.params, np.ones(2))


EVALUATIONS = {"values": 0, "gradients": 0}


@jax.custom_vjp
def _counted(x):
    return x


def _counted_fwd(x):
    jax.debug.callback(lambda: EVALUATIONS.__setitem__("values", EVALUATIONS["values"] + 1))
    return x, None


def _counted_bwd(_, ct):
    jax.debug.callback(
        lambda: EVALUATIONS.__setitem__("gradients", EVALUATIONS["gradients"] + 1))
    return (ct,)


_counted.defvjp(_counted_fwd, _counted_bwd)


def cliff(x):
    """(x - 3)^2 with a smooth cliff of height 1000 at x[0] = 1 (like a closed loop that
    turns unstable past a gain): L-BFGS's full steps keep landing on the cliff. Every
    evaluation and every reverse pass is counted on the host (EVALUATIONS)."""
    x = _counted(x)
    return jnp.sum((x - 3.0) ** 2) + 1e3 * jax.nn.sigmoid(200.0 * (x[0] - 1.0))


def jump(x):
    """(x - 3)^2 with a jump of 1000 past x[0] = 1: the loss falls up to the edge, where
    no strong-Wolfe point lies (counted like :func:`cliff`)."""
    x = _counted(x)
    return jnp.sum((x - 3.0) ** 2) + jnp.where(x[0] > 1.0, 1e3, 0.0)


def test_the_edge_of_a_jump_is_located_on_losses_alone():
    EVALUATIONS.update(values=0, gradients=0)
    res = lbfgs(jump, jnp.zeros(3), maxiter=30)
    h = res.history
    assert (int(h.n_values), int(h.n_gradients)) == (EVALUATIONS["values"],
                                                     EVALUATIONS["gradients"])
    n = int(h.n_iterations)
    # the symmetric start keeps the three coordinates equal: they stop at the edge
    assert 0.999 < float(res.params[0]) <= 1.0
    np.testing.assert_allclose(res.params, float(res.params[0]), rtol=1e-12)
    # at most two gradients per iteration (the one that finds the steep descent, and
    # the one at the located edge) and one at the start; the rest are losses alone
    assert int(h.n_gradients) <= 2 * n + 1 < int(h.n_values)
    assert np.all(np.diff(np.asarray(h.loss)[: n + 1]) <= 0.0)


@pytest.mark.parametrize("line_search", ["wolfe", "armijo"])
def test_line_search_computes_gradients_only_where_the_loss_does_not_decide(line_search):
    """The history counts what was evaluated (checked against a count on the host), and
    trials rejected on their loss alone cost no reverse pass."""
    EVALUATIONS.update(values=0, gradients=0)
    res = lbfgs(cliff, jnp.zeros(3), maxiter=30, line_search=line_search)
    h = res.history
    assert (int(h.n_values), int(h.n_gradients)) == (EVALUATIONS["values"],
                                                     EVALUATIONS["gradients"])
    n = int(h.n_iterations)
    # one gradient at the start and at least one per accepted step; the trials on the
    # cliff were rejected by their loss
    assert n + 1 <= int(h.n_gradients) < int(h.n_values)
    assert int(h.n_values) - int(h.n_gradients) >= 3
    assert float(res.params[0]) < 1.0  # stays off the cliff
    np.testing.assert_allclose(res.params[1:], 3.0, atol=1e-6)
    loss = np.asarray(h.loss)[: n + 1]
    assert np.all(np.diff(loss) <= 0.0)


def test_every_optimiser_counts_its_evaluations(rosen_results):
    res = rosen_results[(10, "wolfe")]
    h = res.history
    assert int(h.n_values) >= int(h.n_gradients) >= int(h.n_iterations) + 1
    res = adam(rosenbrock, jnp.array([-1.2, 1.0]), steps=7)
    assert int(res.history.n_values) == int(res.history.n_gradients) == 8
    for method in ("lm", "gn"):  # a residual evaluation per trial, a Jacobian per accepted
        h = fit(Y_NOISY, method).history
        n = int(h.n_iterations)
        assert int(h.n_values) >= int(h.n_gradients) >= 1
        if method == "gn":  # every iteration is an accepted step
            assert int(h.n_gradients) == n + 1
        else:  # every iteration is one trial
            assert int(h.n_values) == n + 1


# ----------------------------------------------------------------------------- Adam


def test_adam_rosenbrock_2d():
    res = adam(rosenbrock, jnp.array([-1.2, 1.0]), steps=5000, learning_rate=1e-2)
    assert res.message == "maxiter" and int(res.history.n_iterations) == 5000
    np.testing.assert_allclose(res.params, np.ones(2), atol=1e-3)
    assert float(res.loss) < 1e-6


def test_adam_quadratic_with_schedule():
    def schedule(step):
        return 5e-2 * 0.999 ** step

    res = adam(quadratic, jnp.zeros(8), steps=4000, learning_rate=schedule)
    np.testing.assert_allclose(res.params, X_STAR, atol=1e-4)


def hand_adam(x, grad, lr, b1, b2, eps, n):
    """Kingma & Ba (2015), Alg. 1, in NumPy."""
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    out = []
    for t in range(1, n + 1):
        g = grad(x)
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        mhat = m / (1 - b1**t)
        vhat = v / (1 - b2**t)
        x = x - lr * mhat / (np.sqrt(vhat) + eps)
        out.append(x)
    return np.array(out)


def adam_probe(x):
    return jnp.sum(jnp.array([1.0, 10.0, 0.1]) * x**2) + jnp.sin(x[0])


def test_adam_first_steps_match_hand_computation():
    x0 = np.array([0.5, -1.0, 2.0])
    grad = jax.grad(adam_probe)
    lr, b1, b2, eps = 0.05, 0.8, 0.95, 1e-3
    ref = hand_adam(x0, lambda x: np.asarray(grad(jnp.asarray(x))), lr, b1, b2, eps, 3)
    # the bias correction matters: the first step is lr * g / (|g| + eps), about lr each
    np.testing.assert_allclose(np.abs(ref[0] - x0), lr / (1 + eps / np.abs(grad(x0))),
                               rtol=1e-12)
    res = adam(adam_probe, jnp.asarray(x0), steps=3, learning_rate=lr, b1=b1, b2=b2,
                  eps=eps)
    np.testing.assert_allclose(np.asarray(res.history.params)[1:], ref, rtol=1e-13)

    # the pure building blocks on a PyTree, driven from Python
    params = {"x": jnp.asarray(x0[:2]), "y": jnp.asarray(x0[2])}
    state = adam_init(params)

    def loss(p):
        return adam_probe(jnp.concatenate([p["x"], p["y"][None]]))

    step = jax.jit(lambda p, s: adam_update(jax.grad(loss)(p), s, p, lr, b1, b2, eps))
    for k in range(3):
        params, state = step(params, state)
        np.testing.assert_allclose(np.append(params["x"], params["y"]), ref[k], rtol=1e-13)
    assert int(state.count) == 3


def test_adam_has_aux_and_gtol():
    def fun(x):
        return quadratic(x), {"twice": 2.0 * x}

    res = adam(fun, jnp.zeros(8), steps=3000, learning_rate=5e-2, gtol=1e-3, has_aux=True)
    assert res.message == "gtol" and res.success and int(res.history.n_iterations) < 3000
    np.testing.assert_allclose(res.aux["twice"], 2.0 * np.asarray(res.params), rtol=1e-14)
    assert float(res.grad_norm) <= 1e-3


# ----------------------------------------------------------------------------- least squares


@pytest.mark.parametrize("method", ["lm", "gn"])
def test_exponential_fit_noise_free(method):
    res = fit(Y_CLEAN, method)
    assert res.success, res.message
    np.testing.assert_allclose(vec(res.params), vec(TRUE_FIT), atol=1e-8)
    assert res.jacobian.shape == (40, 3) and res.residual.shape == (40,)
    assert float(res.loss) < 1e-20


@pytest.mark.parametrize("method", ["lm", "gn"])
def test_exponential_fit_noisy_covariance(method):
    res = fit(Y_NOISY, method)
    assert res.success, res.message
    err = vec(res.params) - vec(TRUE_FIT)
    stderr = vec(res.stderr)
    assert np.all(np.abs(err) < 3.0 * stderr)
    assert 0.5 * SIGMA < np.sqrt(float(res.sigma2)) < 1.5 * SIGMA
    # covariance = sigma^2 (J^T J)^-1, ravel order of the dict: a, c, k
    J = np.asarray(res.jacobian)
    r = np.asarray(res.residual)
    cov = np.linalg.inv(J.T @ J) * (r @ r) / (40 - 3)
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-8)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [stderr[0], stderr[2], stderr[1]],
                               rtol=1e-8)
    loss = np.asarray(res.history.loss)[: int(res.history.n_iterations) + 1]
    assert np.all(np.diff(loss) <= 0.0)


def test_lm_matches_scipy():
    def fun(v):
        return np.asarray(decay({"a": v[0], "k": v[1], "c": v[2]})) - Y_NOISY

    ref = least_squares(fun, vec(X0_FIT), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    res = fit(Y_NOISY, "lm")
    np.testing.assert_allclose(vec(res.params), ref.x, atol=1e-6)
    np.testing.assert_allclose(vec(res.params), ref.x, rtol=1e-9)


def test_lm_reverse_jacobian_and_rejections():
    # a poor start forces rejected LM steps; the reverse-mode Jacobian must agree
    y = jnp.asarray(Y_CLEAN)
    x0 = {"a": 10.0, "k": 3.0, "c": -5.0}
    res = gauss_newton(lambda p: decay(p) - y, x0, method="lm", jacobian="rev",
                          maxiter=200, damping0=1e-3)
    assert res.success, res.message
    np.testing.assert_allclose(vec(res.params), vec(TRUE_FIT), atol=1e-8)
    xs = np.asarray(jax.tree_util.tree_leaves(res.history.params)[0])
    n = int(res.history.n_iterations)
    assert np.any(np.diff(xs[: n + 1]) == 0.0)  # some trial steps were rejected


# ----------------------------------------------------------------------------- bounds


def test_bounds_round_trip():
    bounded = Bounded({"k": Positive(), "z": Interval(0.0, 1.0), "c": None,
                          "v": Interval(np.array([-1.0, 0.0]), np.array([1.0, 5.0])),
                          "w": Identity()})
    params = {"k": jnp.array([1e-8, 0.5, 3.0, 800.0]), "z": jnp.array([1e-9, 0.3, 1 - 1e-9]),
              "c": jnp.array(-3.0), "v": jnp.array([0.2, 4.9]), "w": jnp.ones(2)}
    u = bounded.to_unconstrained(params)
    back = bounded.to_constrained(u)
    for key in params:
        np.testing.assert_allclose(back[key], params[key], rtol=1e-12, atol=0.0)
    # the other way round (u -> x -> u loses ~eps / sigmoid'(u) near a bound, so |u| <= 10)
    u2 = {k: jnp.linspace(-10.0, 10.0, np.size(v)).reshape(np.shape(v)) for k, v in u.items()}
    x2 = bounded.to_constrained(u2)
    for key, val in bounded.to_unconstrained(x2).items():
        np.testing.assert_allclose(val, u2[key], rtol=0.0, atol=1e-10)
    assert np.all(np.asarray(x2["z"]) > 0.0) and np.all(np.asarray(x2["z"]) < 1.0)
    # a single transform is a prefix of any PyTree
    pos = Bounded(Positive())
    tree = {"a": jnp.array([0.1, 2.0]), "b": (jnp.array(7.0),)}
    back = pos.to_constrained(pos.to_unconstrained(tree))
    np.testing.assert_allclose(back["b"][0], 7.0, rtol=1e-14)


INTERVAL = Bounded(Interval(0.0, 1.0))


def pulled_past_bound(u):
    return jnp.sum((INTERVAL.to_constrained(u) - 2.0) ** 2)


def penalised(x):
    return jnp.sum((x - 2.0) ** 2) + quadratic_penalty(x, 0.0, 1.0, weight=1e4)


def test_active_bounds():
    res = lbfgs(pulled_past_bound, INTERVAL.to_unconstrained(jnp.array([0.5, 0.2])))
    x = np.asarray(INTERVAL.to_constrained(res.params))
    assert np.all(x < 1.0) and np.all(x > 1.0 - 1e-6), x
    assert np.all(np.isfinite(res.params))
    res = lbfgs(penalised, jnp.array([0.5, 0.2]), gtol=1e-10)
    np.testing.assert_allclose(res.params, (2.0 + 1e4) / (1.0 + 1e4), rtol=1e-10)
    assert float(quadratic_penalty({"a": jnp.array([0.2, 0.9])}, 0.0, 1.0)) == 0.0
    got = quadratic_penalty({"a": jnp.array([-1.0, 3.0]), "b": 5.0}, {"a": 0.0, "b": None},
                               2.0, weight=0.5)
    assert float(got) == pytest.approx(0.5 * (1.0 + 1.0 + 9.0))


@pytest.mark.parametrize("bad", [
    lambda: Interval(1.0, 0.0),
    lambda: Interval(0.0, 0.0),
    lambda: Interval(0.0, np.inf),
    lambda: Interval(np.nan, 1.0),
    lambda: Interval(np.zeros(2), np.array([1.0, -1.0])),
    lambda: INTERVAL.to_unconstrained(jnp.array([0.5, 1.5])),
    lambda: INTERVAL.to_unconstrained(jnp.array([0.0])),
    lambda: Bounded({"a": Positive()}).to_unconstrained({"a": jnp.array([1.0, -2.0])}),
    lambda: Bounded({"a": Positive()}).to_unconstrained({"a": jnp.nan}),
    lambda: Bounded({"a": Positive()}).to_unconstrained({"b": 1.0}),
    lambda: Bounded({"a": (0.0, 1.0)}),
    lambda: quadratic_penalty(1.0, 2.0, 1.0),
    lambda: quadratic_penalty(1.0, np.nan, 1.0),
    lambda: quadratic_penalty(1.0, 0.0, 1.0, weight=-1.0),
    lambda: lbfgs(quadratic, jnp.zeros(8), line_search="exact"),
    lambda: lbfgs(quadratic, jnp.zeros(8), memory=0),
    lambda: adam(quadratic, jnp.zeros(8), steps=-1),
    lambda: gauss_newton(lambda p: p, jnp.zeros(2), method="newton"),
])
def test_bad_input_raises_value_error(bad):
    with pytest.raises(ValueError):
        bad()


def test_bounded_dataclass_and_trainable_subset():
    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class Model:
        gain: jax.Array
        damping: jax.Array
        offset: jax.Array

    model = Model(gain=jnp.array(1.0), damping=jnp.array(0.5), offset=jnp.array(0.25))
    bounded = Bounded({"gain": Positive(), "damping": Interval(0.0, 1.0)})

    def loss(u):
        trainable = bounded.to_constrained(u)
        m = dataclasses.replace(model, **trainable)
        return (m.gain - 3.0) ** 2 + (m.damping - 0.7) ** 2 + m.offset

    u0 = bounded.to_unconstrained({"gain": model.gain, "damping": model.damping})
    res = lbfgs(loss, u0, gtol=1e-10)
    got = bounded.to_constrained(res.params)
    np.testing.assert_allclose([got["gain"], got["damping"]], [3.0, 0.7], atol=1e-8)


# ----------------------------------------------------------------------------- progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_printer():
    # On a terminal: one live line, rewritten, closed once (the last state not twice).
    stream = _Terminal()
    printer = ProgressPrinter(stream=stream)
    res = lbfgs(quadratic, jnp.zeros(8), progress=printer)
    assert res.message == "gtol"
    jax.effects_barrier()
    text = stream.getvalue()
    n = int(res.history.n_iterations)
    assert text.count("\r") == n + 1 and text.endswith("\n") and text.count("\n") == 1
    assert text.startswith("\riter    0  loss 0.000e+00  |g| ")
    last = text.rstrip("\n").split("\r")[-1]
    assert last.startswith(f"iter {n:4d}  loss ")

    # Elsewhere (a log file): a line per iteration, each once.
    log = io.StringIO()
    lbfgs(quadratic, jnp.zeros(8), progress=ProgressPrinter(stream=log))
    jax.effects_barrier()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == n + 1
    assert [int(x.split()[1]) for x in lines] == list(range(n + 1))

    calls = []
    adam(quadratic, jnp.zeros(8), steps=5, progress=lambda i, f, g: calls.append((i, f, g)))
    jax.effects_barrier()
    assert [c[0] for c in calls] == list(range(6))
    assert all(isinstance(c[1], float) for c in calls)


def test_package_exports():
    init = Path(__file__).resolve().parents[1] / "tuning" / "__init__.py"
    namespace = runpy.run_path(str(init))
    assert namespace["lbfgs"] is lbfgs and namespace["gauss_newton"] is gauss_newton
    for name in namespace["__all__"]:
        assert name in namespace, name
