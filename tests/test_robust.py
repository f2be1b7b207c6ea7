"""Robust tuning over random currents on a tiny problem.

The paper vehicle on N = 8 segments, 20 s with the smooth controller on from t = 0,
batches of three scenarios. Two compiled programs (the batch objective with its
gradient, and the forward Monte Carlo of the held-out set) serve every call: the
fixed-batch descent, the stochastic run through :func:`towjax.cli.tune.write_robust`
and the held-out evaluations. Compiling them takes about 150 s of CPU here, so those
checks are marked ``slow`` (``pytest -m slow``).
"""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from towjax import presets
from towjax.closed_loop import ControlLoop, SineDepthCommand
from tuning import robust
from tuning.scenario import Scenario


def _scenario() -> Scenario:
    params = presets.paper_controller(mode="smooth")
    loop = ControlLoop(params, SineDepthCommand(h0=252.0, amplitude=2.0, period=20.0,
                                                start=0.0), 0.0)
    return Scenario(system=presets.paper(8), loop=loop, inputs=presets.paper_deflections(),
                    t_end=20.0, t_from=5.0)


def test_outlier_gradients_are_recognised():
    """The exploding-gradient rule on the norms of the 1500 s paper run (docs)."""
    history = [144.8, 9547.3, 4551.6, 12882.9]
    assert not robust.is_outlier(3.0e4, history, 1e3)  # a bad batch, not an explosion
    assert robust.is_outlier(3.8e41, history, 1e3)
    assert robust.is_outlier(6.7e50, [*history, 3.8e41], 1e3)  # the median is robust
    assert not robust.is_outlier(3.8e41, history, None)  # the rule switched off
    assert not robust.is_outlier(1e9, [], 1e3)  # nothing to compare with yet
    assert robust.is_outlier(5e6, [float("nan"), 2e3], 1e3)  # non-finite norms ignored
    # robust_tune compares norms relative to the risk: a hard batch (risk 956, |g| 1.2e4
    # after risks 2.5-13 with norms 3-34) is a large but good gradient
    risks, norms = [2.53, 12.85, 3.36, 956.0], [2.9, 34.0, 5.6, 1.2e4]
    rel = [g / f for f, g in zip(risks, norms, strict=True)]
    assert robust.is_outlier(norms[-1], norms[:-1], 1e3)  # in absolute terms it would be
    assert not robust.is_outlier(rel[-1], rel[:-1], 1e3)
    from towjax.errors import ConfigError

    for bad in (0.5, float("inf"), "big"):
        with pytest.raises(ConfigError, match="outlier_factor"):
            robust.robust_tune(_scenario(), outlier_factor=bad, progress=False)


@pytest.fixture(scope="module")
def fixed_batch():
    """Deterministic descent on one training batch (resample=False)."""
    return robust.robust_tune(_scenario(), n_train=3, n_heldout=3, iterations=3,
                              learning_rate=0.1, resample=False, progress=False)


def test_risk_measures_against_numpy():
    c = np.array([3.0, 9.0, 1.0, 7.0, 5.0, 100.0, 2.0, 8.0, 4.0, 6.0, 10.0])
    ok = np.ones(c.size, bool)
    ok[5] = False  # a failed scenario: left out
    v = np.sort(c[ok])[::-1]
    r = lambda risk, a: float(robust.risk_measure(jnp.asarray(c), jnp.asarray(ok), risk, a))  # noqa: E731
    assert r("mean", 0.9) == pytest.approx(np.mean(c[ok]), rel=1e-15)
    assert r("cvar", 0.9) == pytest.approx(v[0], rel=1e-15)  # m = 1: the worst
    assert r("cvar", 0.8) == pytest.approx(np.mean(v[:2]), rel=1e-15)  # m = 2
    assert r("cvar", 0.85) == pytest.approx((v[0] + 0.5 * v[1]) / 1.5, rel=1e-14)  # m = 1.5
    assert r("cvar", 0.0 + 1e-12) == pytest.approx(np.mean(v), rel=1e-9)


@pytest.mark.slow  # two compilations, ~150 s of CPU
def test_robust_tuning_reduces_the_training_objective(fixed_batch):
    res = fixed_batch
    hist = res.loss_history
    assert hist.shape == (3,) and np.all(np.isfinite(hist)) and res.skipped == 0
    assert hist[-1] < hist[0]
    assert set(res.after) == set(res.before) and res.after != res.before
    assert np.all(res.grad_norm_history > 0)


@pytest.mark.slow  # two compilations, ~150 s of CPU
def test_heldout_before_and_after(fixed_batch):
    res = fixed_batch
    for held in (res.heldout_before, res.heldout_after, res.heldout_exact_before,
                 res.heldout_exact_after):
        assert held.n == 3 and not held.failed.any()
        assert np.all(np.isfinite(held.metrics["tracking_cost"]))
    # The same held-out scenarios before and after (one compiled forward program): only
    # the gains differ.
    assert np.array_equal(res.heldout_before.keys, res.heldout_after.keys)
    assert res.heldout_after.info["compile_s"] == 0.0
    assert res.heldout_before.series["depth"].shape == (3, 21)
    before = robust.heldout_statistics(res.heldout_before)
    after = robust.heldout_statistics(res.heldout_after)
    for s in (before, after):
        assert {"cost_mean", "cost_cvar", "metrics", "n_failed"} <= set(s)
        assert s["cost_cvar"] >= s["cost_mean"] - 1e-12
    table = robust.comparison_table(before, after)
    assert "tracking_cost" in table and "depth_rms_error_m" in table


@pytest.mark.slow  # two compilations, ~150 s of CPU
def test_write_robust_writes_outputs(tmp_path, capsys):
    """Fresh samples every iteration (the method), outputs for ``towjax tune --robust``."""
    from towjax.cli.tune import write_robust

    out = tmp_path / "robust"
    assert write_robust(_scenario(), out, n_train=3, n_heldout=3, iterations=2,
                        learning_rate=0.1, progress=False) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert {"before", "after", "gains_before", "gains_after", "loss_history"} <= set(summary)
    assert summary["settings"]["resample"] is True and len(summary["loss_history"]) == 2
    assert summary["stop_reason"] == "maxiter" and summary["skipped_iterations"] in (0, 1, 2)
    assert summary["output_form"] == "positional"
    assert summary["settings"]["bounds"]["depth.K_U"][1] == pytest.approx(math.radians(0.9))
    for key in ("before", "after", "before_exact", "after_exact"):
        assert summary[key]["n"] == 3 and math.isfinite(summary[key]["cost_mean"])
        assert "depth_rms_error_m" in summary[key]["metrics"]
    for name in ("heldout_before.csv", "heldout_after.csv", "heldout_exact_before.csv",
                 "heldout_exact_after.csv", "loss_history.png", "heldout_histograms.png"):
        assert (out / name).stat().st_size > 0, name
    assert "tracking_cost" in capsys.readouterr().out


@pytest.mark.parametrize("option, value", [("--n-train", "0"), ("--n-heldout", "-1"),
                                           ("--alpha", "1.5"), ("--risk", "worst")])
def test_cli_rejects_bad_robust_options(tmp_path, capsys, option, value):
    """``towjax tune --robust`` refuses bad options with exit status 2 and a message
    naming the option, before anything is compiled."""
    from towjax.cli import main

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    argv = ["tune", str(root / "examples" / "paper.toml"), "--robust", "--out",
            str(tmp_path / "o"), "--segments", "4", "--t-end", "10", option, value]
    if option == "--risk":  # argparse's choices: usage error, exit status 2
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    else:
        assert main(argv) == 2
    err = capsys.readouterr().err
    assert option.lstrip("-").replace("-", "_") in err.replace("-", "_"), err


@pytest.mark.slow  # two compilations of the batch gradient, ~4 min of CPU
def test_training_batch_split_over_devices_gives_the_same_gradient():
    """The training batch split over two devices (``shard_map``; the gains replicated,
    their cotangents summed over the devices) gives the risk and gradient of one device."""
    import jax

    from towjax import montecarlo as mc
    from tuning import paths
    from tuning.controller_tuning import GAIN_PATHS, GainSpace, Targets

    if len(jax.devices()) < 2:
        pytest.skip("needs two devices (towjax makes one per core; TOWJAX_CPU_DEVICES=2)")
    sc = _scenario().with_controller_mode("smooth")
    spec = mc.RunSpec(dt=sc.dt, t_end=sc.t_end, output_interval=sc.output_interval,
                      t_from=sc.t_from)
    dist = mc.default_distribution()
    u = {k: jnp.log(v) for k, v in paths.select(sc.loop.params, GAIN_PATHS).items()}
    thetas, keys = mc.draw(dist, 3, 4)
    thetas = {k: jnp.asarray(v) for k, v in thetas.items()}
    out = {}
    for n in (1, 2):
        step, n_dev = robust._training_step(sc, dist, spec, Targets(), "cvar", 0.75, 4,
                                            jax.devices()[:n], GainSpace())  # u = log
        assert n_dev == n
        (loss, meas), grad = step(u, thetas, jnp.asarray(keys))
        out[n] = (float(loss), {k: float(v) for k, v in grad.items()},
                  np.asarray(meas["tracking_cost"]))
    # Same arithmetic up to rounding (vmap widths 4 and 2 fuse differently), which the
    # sharply smoothed closed loop amplifies to ~1e-12 in a cost (measured 1.2e-12).
    assert out[2][0] == pytest.approx(out[1][0], rel=1e-10)
    np.testing.assert_allclose(out[2][2], out[1][2], rtol=1e-10)
    for k, g1 in out[1][1].items():
        assert out[2][1][k] == pytest.approx(g1, rel=1e-9, abs=1e-12 * max(
            abs(v) for v in out[1][1].values())), k
