"""Robust tuning over random currents (issue #6, item 5) on a tiny problem.

The paper vehicle on N = 8 segments, 20 s with the smooth controller on from t = 0,
batches of three scenarios. Two compiled programs (the batch objective with its
gradient, and the forward Monte Carlo of the held-out set) serve every call: the
fixed-batch descent, the stochastic run through :func:`tuning.robust.run_robust_cli`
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
    for held in (res.heldout_before, res.heldout_after):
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
def test_run_robust_cli_writes_outputs(tmp_path, capsys):
    """Fresh samples every iteration (the method), outputs for ``towjax tune --robust``."""
    out = tmp_path / "robust"
    assert robust.run_robust_cli(_scenario(), out, n_train=3, n_heldout=3, iterations=2,
                                 learning_rate=0.1, progress=False) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert {"before", "after", "gains_before", "gains_after", "loss_history"} <= set(summary)
    assert summary["settings"]["resample"] is True and len(summary["loss_history"]) == 2
    for key in ("before", "after"):
        assert summary[key]["n"] == 3 and math.isfinite(summary[key]["cost_mean"])
        assert "depth_rms_error_m" in summary[key]["metrics"]
    for name in ("heldout_before.csv", "heldout_after.csv", "loss_history.png",
                 "heldout_histograms.png"):
        assert (out / name).stat().st_size > 0, name
    assert "tracking_cost" in capsys.readouterr().out
