"""Monte Carlo over scenarios.

One tiny configuration (the paper vehicle on N = 8 segments, 20 s with the
paper-exact controller on from t = 0, random currents) is run once as a batch of
three scenarios in chunks of two (the second chunk padded), with scenario 1 given an
absurd current so that it fails. Against that batch: the same scenarios one by one,
unbatched (``vmap`` == Python loop to 1e-12), the same call again (same key -> same
result), a subprocess with the other device count (this process has one CPU device
per core, towjax's default; the subprocess one if that is several, else two:
sharded == unsharded), NumPy
statistics, and the CLI (same settings, so the compiled batch is reused). The
subprocess (a ``slow`` test) starts first and compiles while this process does.
"""

import csv
import json
import math
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from towjax import montecarlo as mc
from towjax import paths
from towjax.cli import main
from towjax.config import distribution_for_config, load_config
from towjax.errors import ConfigError

N_SCEN = 3
ABSURD = 12.0  # m/s of current along the tow: the flow past the vehicle reverses

CONFIG = """
[cable]
length = 600.0
diameter = 0.015
mass_per_length = 2.5
EA = 1.0e7
Cdn = 1.5
Cdt = 0.01
n_segments = 8

[body]
type = "vehicle"
preset = "paper"

[ship]
speed = 3.14

[controls]
delta_main_deg = 7.0
delta_tail_deg = 0.4

[controller]
type = "fuzzy"
mode = "exact"
start_s = 0.0

[command]
type = "sine"
h0 = 252.0
amplitude_m = 2.0
period_s = 20.0
start_s = 0.0

[simulation]
dt = 0.1
t_end = 20.0
output_interval = 1.0

[output]
plots = true
"""

SUBPROCESS = textwrap.dedent("""
    import json, sys
    import numpy as np
    import jax
    import towjax
    from towjax import montecarlo as mc
    from towjax.config import distribution_for_config, load_config
    cfg = load_config(sys.argv[1])
    samples = dict(np.load(sys.argv[2]))
    dist = distribution_for_config(cfg)[0]
    res = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=N_SCEN, key=0, distribution=dist,
                        samples=samples, dt=0.1, t_end=20.0, t_from=0.0, seabed_depth=300.0,
                        limit=float(np.radians(25.0)), chunk=2, series=True)
    np.savez(sys.argv[3], status=res.status, failed=res.failed, depth=res.series["depth"],
             **{"m_" + k: v for k, v in res.metrics.items()})
    import os
    print(json.dumps({"devices": len(jax.devices()), "n_devices": res.info["n_devices"],
                      "flags": os.environ.get("XLA_FLAGS", "")}))
""").replace("N_SCEN", str(N_SCEN))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("mc")
    (d / "tiny.toml").write_text(CONFIG)
    return d


@pytest.fixture(scope="module")
def cfg(files):
    return load_config(files / "tiny.toml")


@pytest.fixture(scope="module")
def setup(cfg):
    dist, passes, _ = distribution_for_config(cfg)
    thetas, _ = mc.draw(dist, 0, N_SCEN)
    speed = thetas["current.mean_speed_m_s"].copy()
    direction = thetas["current.mean_direction_rad"].copy()
    speed[1], direction[1] = ABSURD, 0.0
    samples = {"current.mean_speed_m_s": speed, "current.mean_direction_rad": direction}
    # What `towjax montecarlo tiny.toml --n 3 --chunk 2 --seabed-depth 300` runs.
    kw = dict(distribution=dist, dt=0.1, t_end=20.0, t_from=0.0, seabed_depth=300.0,
              limit=math.radians(25.0), chunk=2, series=True, steady_passes=passes,
              scheme=cfg.scheme, options=cfg.newton)
    return dist, samples, kw


def _flags_without_device_count() -> str:
    """This process's XLA_FLAGS (the tests' optimisation level, conftest.py) without the
    device count towjax chose, so that TOWJAX_CPU_DEVICES chooses it in a subprocess."""
    return " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                    if "xla_force_host_platform_device_count" not in f)


@pytest.fixture(scope="module")
def sharded_proc(files, setup):
    """The sharded run in a subprocess with two host devices, started early."""
    np.savez(files / "samples.npz", **setup[1])
    # This process has one CPU device per core (towjax._xla): the subprocess gets the
    # other case, so one of the two runs is sharded over two devices and one is not.
    env = {**os.environ, "XLA_FLAGS": _flags_without_device_count()}
    env["TOWJAX_CPU_DEVICES"] = "1" if len(jax.devices()) > 1 else "2"
    proc = subprocess.Popen([sys.executable, "-c", SUBPROCESS, str(files / "tiny.toml"),
                             str(files / "samples.npz"), str(files / "sharded.npz")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:
        proc.kill()


@pytest.fixture(scope="module")
def batch(request, cfg, setup):
    if any(item.name == "test_sharded_equals_unsharded" for item in request.session.items):
        request.getfixturevalue("sharded_proc")  # started first: it compiles meanwhile
    _, samples, kw = setup
    return mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=N_SCEN, key=0, samples=samples,
                         **kw)


def _close(a, b, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.array_equal(np.isnan(a), np.isnan(b)), what
    m = ~np.isnan(a)
    err = np.abs(a[m] - b[m])
    assert np.all(err <= 1e-12 * (1.0 + np.abs(b[m]))), (what, err.max(initial=0.0))


def _si(name, v):
    return np.radians(v) if name.endswith("_deg") else v


def test_failed_scenario_is_reported_and_the_others_run(batch):
    assert batch.failed.tolist() == [False, True, False]
    assert batch.status[1] != 0 or not batch.steady_ok[1]
    assert all(np.isnan(v[1]) for v in batch.metrics.values())
    assert all(np.isfinite(v[[0, 2]]).all() for v in batch.metrics.values())
    s = batch.summary()
    assert (s["n"], s["n_ok"], s["n_failed"], s["failed_indices"]) == (3, 2, 1, [1])
    assert sum(s["failures"].values()) == 1
    assert "1 failed" in mc.summary_table(s)
    assert batch.info["chunk"] == 2 and batch.info["n_chunks"] == 2 and batch.info["padded"] == 1


def test_batch_equals_python_loop(cfg, setup, batch):
    """Each member of the batch (with a failing neighbour) == its run alone, unbatched."""
    dist, _, kw = setup
    spec = mc.RunSpec(dt=0.1, t_end=20.0, t_from=0.0, limit=kw["limit"], seabed_depth=300.0,
                      series=mc.DEFAULT_SERIES)
    one = jax.jit(lambda th, k: mc.run_scenario(cfg.system, cfg.loop, cfg.inputs, dist, th, k,
                                                spec, options=cfg.newton, scheme=cfg.scheme))
    for i in range(N_SCEN):
        meas, series = one({k: v[i] for k, v in batch.parameters.items()}, batch.keys[i])
        failed = int(meas["status"]) != 0 or not bool(meas["steady_ok"])
        assert failed == batch.failed[i]
        if failed:
            continue
        for name, v in batch.metrics.items():
            _close(_si(name, v[i]), _si(name, float(meas[name])), f"scenario {i}: {name}")
        _close(batch.series["depth"][i], series["depth"], f"scenario {i}: depth")


def test_the_runs_program_compiles_in_the_background(cfg, setup, batch, compile_calls):
    """With a core free, the chunk's runs program is built in a background thread from
    the steady states' shapes (split over the mesh as theirs are) while the steady
    states' program compiles, and it is the program the chunk runs (the same numbers)."""
    calls = compile_calls
    _, samples, kw = setup
    res = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=N_SCEN, key=0, samples=samples,
                        **kw)
    runs = [(how, main) for name, how, main in calls if name.endswith("runner._batch")]
    assert runs[0][0] in ("compiled", "disk") and not runs[0][1]
    assert [main for _, main in runs[1:]] == [True] and runs[1][0] in ("prefetched", "memory")
    built = [name for name, how, _ in calls if how in ("compiled", "disk")]
    assert len(built) == len(set(built))
    for name, v in batch.metrics.items():
        np.testing.assert_array_equal(res.metrics[name], v, name)
    np.testing.assert_array_equal(res.series["depth"], batch.series["depth"])


@pytest.mark.slow  # one more compilation of the batch, under vmap
def test_lanes_under_vmap_equal_the_unbatched_batch(cfg, setup, batch):
    """The accelerators' default (``vmap`` over lanes, the batched Newton) gives the CPU
    default's results: two lanes of a chunk of 4 (one padding member), the failing
    scenario in the first group with a good one."""
    _, samples, kw = setup
    vm = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=N_SCEN, key=0, samples=samples,
                       **{**kw, "chunk": 4}, lanes=2, devices=jax.devices()[:1])
    assert (vm.info["lanes"], vm.info["chunk"], vm.info["padded"]) == (2, 4, 1)
    assert batch.info["lanes"] == 1
    assert vm.failed.tolist() == batch.failed.tolist()
    for name in batch.metrics:
        _close(vm.metrics[name], batch.metrics[name], name)
    _close(vm.series["depth"][~vm.failed], batch.series["depth"][~batch.failed], "depth")


def test_same_key_same_result(cfg, setup, batch):
    dist, samples, kw = setup
    again = mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=N_SCEN, key=0, samples=samples,
                          **kw)
    for name in batch.metrics:
        assert np.array_equal(again.metrics[name], batch.metrics[name], equal_nan=True)
    assert np.array_equal(again.series["depth"], batch.series["depth"])
    assert again.info["compile_s"] == 0.0  # the compiled chunk is reused
    # Scenario i depends on the key and i only, not on n; another key differs.
    th4, k4 = mc.draw(dist, 0, 4)
    th3, k3 = mc.draw(dist, 0, 3)
    assert np.array_equal(k4[:3], k3) and np.array_equal(th4["current.speed_tau_s"][:3],
                                                         th3["current.speed_tau_s"])
    other, _ = mc.draw(dist, 1, 3)
    assert not np.allclose(other["current.mean_speed_m_s"], th3["current.mean_speed_m_s"])


def test_summary_statistics_match_numpy(batch):
    s = mc.summarize(batch)
    ok = ~batch.failed
    for name, row in s["metrics"].items():
        v = batch.metrics[name][ok]
        assert row["n"] == v.size == 2
        assert row["mean"] == pytest.approx(np.mean(v), rel=1e-14)
        assert row["std"] == pytest.approx(np.std(v, ddof=1), rel=1e-12, abs=1e-14)
        for q in (5, 50, 95):
            assert row[f"p{q}"] == pytest.approx(np.percentile(v, q), rel=1e-14)
        assert (row["min"], row["max"]) == (np.min(v), np.max(v))


def test_default_distribution_and_paths(cfg):
    dist, passes, what = distribution_for_config(cfg)
    assert passes == 1 and "default" in what
    th, _ = mc.draw(dist, 3, 64)
    assert np.all((th["current.mean_speed_m_s"] >= 0) & (th["current.mean_speed_m_s"] <= 0.5))
    assert np.all(np.abs(th["current.mean_direction_rad"]) <= math.pi)
    bad = mc.ScenarioDistribution(parameters={"system.terminal.no_such": mc.Uniform(0, 1)})
    with pytest.raises(ConfigError, match="has no field 'no_such'"):
        mc.montecarlo(cfg.system, cfg.loop, cfg.inputs, n=1, distribution=bad, t_end=1.0)
    tree = paths.assign({"system": cfg.system, "loop": cfg.loop},
                        {"system.terminal.cg[0]": 0.3})
    assert float(tree["system"].terminal.cg[0]) == 0.3
    assert float(tree["system"].terminal.cg[2]) == float(cfg.system.terminal.cg[2])


@pytest.mark.slow  # a third compilation, in a subprocess (about a minute of CPU)
def test_sharded_equals_unsharded(files, sharded_proc, batch):
    out, err = sharded_proc.communicate(timeout=900)
    assert sharded_proc.returncode == 0, err[-3000:]
    info = json.loads(out.strip().splitlines()[-1])
    assert {info["n_devices"], batch.info["n_devices"]} == {1, 2}  # sharded vs unsharded
    assert info["devices"] == info["n_devices"]
    assert "small_while_loop" in info["flags"]  # towjax._xla's own option is kept
    got = np.load(files / "sharded.npz")
    assert np.array_equal(got["failed"], batch.failed)
    assert np.array_equal(got["status"], batch.status)
    ok = ~batch.failed
    _close(got["depth"][ok], batch.series["depth"][ok], "depth")
    for name, v in batch.metrics.items():
        _close(_si(name, got["m_" + name]), _si(name, v), name)


def test_cli_writes_files(files, batch, capsys):
    out = files / "cli"
    rc = main(["montecarlo", str(files / "tiny.toml"), "--n", str(N_SCEN), "--chunk", "2",
               "--out", str(out), "--seabed-depth", "300", "--no-progress"])
    assert rc == 0
    for name in ("metrics.csv", "summary.json", "fan_chart.png", "histograms.png"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == N_SCEN
    assert {"scenario", "failed", "current.mean_speed_m_s", "depth_rms_error_m",
            "min_seabed_clearance_m"} <= set(rows[0])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == N_SCEN and "depth_rms_error_m" in summary["metrics"]
    assert summary["run"]["compile_s"] == 0.0  # the same program as the batch above
    # Same seed: the scenarios the batch did not override are the same runs.
    for i in (0, 2):
        assert float(rows[i]["depth_rms_error_m"]) == pytest.approx(
            batch.metrics["depth_rms_error_m"][i], rel=1e-9)  # CSV: 10 digits
    assert "scenarios ok" in capsys.readouterr().out
    assert main(["montecarlo", str(files / "tiny.toml"), "--n", "0", "--out", str(out)]) == 2
    assert main(["montecarlo", str(files / "tiny.toml"), "--out", str(out), "--param",
                 "system.terminal.mass=1"]) == 2


#: Each of two processes: towjax imported first (the import starts no JAX backend), CPU
#: collectives by gloo, then jax.distributed.initialize on 127.0.0.1 (docs/monte-carlo.md).
MULTIHOST = textwrap.dedent("""
    import sys
    import jax
    import towjax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(sys.argv[4], num_processes=2, process_id=int(sys.argv[5]))
""") + SUBPROCESS


@pytest.mark.slow  # two more processes, each compiling the batch
def test_two_processes_on_one_host_give_the_one_process_result(files, setup, batch):
    import socket

    np.savez(files / "samples.npz", **setup[1])
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"
    env = {**os.environ, "XLA_FLAGS": _flags_without_device_count()}
    env["TOWJAX_CPU_DEVICES"] = "1"  # one device per process: two in all
    procs = [subprocess.Popen([sys.executable, "-c", MULTIHOST, str(files / "tiny.toml"),
                               str(files / "samples.npz"), str(files / f"host{i}.npz"),
                               address, str(i)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    try:
        outs = [p.communicate(timeout=900) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
        info = json.loads(out.strip().splitlines()[-1])
        assert info["devices"] == info["n_devices"] == 2
    ok = ~batch.failed
    for i in range(2):  # every process returns the whole result
        got = np.load(files / f"host{i}.npz")
        assert np.array_equal(got["failed"], batch.failed)
        assert np.array_equal(got["status"], batch.status)
        _close(got["depth"][ok], batch.series["depth"][ok], "depth")
        for name, v in batch.metrics.items():
            _close(_si(name, got["m_" + name]), _si(name, v), name)
