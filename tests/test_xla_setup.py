"""towjax._xla: the XLA CPU options set at import, in fresh interpreters.

One CPU device per usable core by default (what ``montecarlo`` shards over),
``TOWJAX_CPU_DEVICES`` to choose, a user's own device-count flag kept, and a clear
error for a bad value.
"""

import json
import os
import subprocess
import sys

import pytest

PROBE = ("import json, os, towjax, jax; print(json.dumps({'devices': len(jax.devices()), "
         "'flags': os.environ.get('XLA_FLAGS', '')}))")


def _probe(**env_overrides) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "TOWJAX_CPU_DEVICES", "JAX_NUM_CPU_DEVICES",
                        "TOWJAX_NO_XLA_FLAGS")}
    env.update(env_overrides)
    p = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_default_is_one_device_per_usable_core():
    out = _probe()
    assert out["devices"] == len(os.sched_getaffinity(0))
    assert "xla_cpu_small_while_loop_byte_threshold" in out["flags"]


def test_chosen_count_and_users_flag_are_respected():
    assert _probe(TOWJAX_CPU_DEVICES="3")["devices"] == 3
    assert _probe(TOWJAX_CPU_DEVICES="1")["devices"] == 1
    out = _probe(XLA_FLAGS="--xla_force_host_platform_device_count=4", TOWJAX_CPU_DEVICES="2")
    assert out["devices"] == 4 and out["flags"].count("device_count") == 1
    assert _probe(TOWJAX_NO_XLA_FLAGS="1")["devices"] == 1


@pytest.mark.parametrize("value", ["0", "two"])
def test_bad_count_is_a_clear_error(value):
    env = dict(os.environ, TOWJAX_CPU_DEVICES=value)
    env.pop("XLA_FLAGS", None)
    p = subprocess.run([sys.executable, "-c", "import towjax"], env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode != 0 and "TOWJAX_CPU_DEVICES must be an integer >= 1" in p.stderr


def test_import_starts_no_backend_so_distributed_can_follow():
    """``jax.distributed.initialize`` must come before JAX's backend starts: after
    ``import towjax, tuning`` it still can (here one process, its own coordinator)."""
    code = ("import socket, jax, towjax, tuning\n"
            "s = socket.socket(); s.bind(('127.0.0.1', 0)); port = s.getsockname()[1]\n"
            "s.close()\n"
            "jax.config.update('jax_cpu_collectives_implementation', 'gloo')\n"
            "jax.distributed.initialize(f'127.0.0.1:{port}', num_processes=1, process_id=0)\n"
            "print(jax.process_count(), len(jax.devices()))\n"
            "jax.distributed.shutdown()\n")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS",)}
    env["TOWJAX_CPU_DEVICES"] = "1"
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["1", "1"]


COMPARE = """
import dataclasses, sys
import numpy as np
from towjax import presets
from towjax.closed_loop import ControlLoop, SineDepthCommand
from towjax.problem import closed_loop_run

params = presets.paper_controller()  # the paper-exact fuzzy controller
loop = ControlLoop(params, SineDepthCommand(h0=252.0, amplitude=1.0, period=8.0, start=0.0,
                                            pitch=0.01), 0.0)
traj = closed_loop_run(presets.paper(4), loop, presets.paper_deflections(), dt=0.1, t_end=10.0,
                       output_interval=0.5)
np.savez(sys.argv[1], depth=traj.depth, pitch=traj.pitch, tension=traj.top_tension,
         deflections=traj.step_deflections)
"""


@pytest.mark.slow  # two compilations of a closed loop, one at XLA's default level (~2 min)
def test_the_tests_optimisation_level_gives_the_default_levels_results(tmp_path):
    """The suite compiles without XLA's LLVM optimisation passes (tests/conftest.py):
    a closed-loop run (exact fuzzy controller, vehicle, cable) compiled that way and
    with XLA's default level agree to rounding."""
    procs = {}
    for level in ("0", "default"):
        flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                         if "xla_backend_optimization_level" not in f)
        if level != "default":
            flags += f" --xla_backend_optimization_level={level}"
        env = {**os.environ, "XLA_FLAGS": flags.strip(), "TOWJAX_CACHE_DIR": "off"}
        procs[level] = subprocess.Popen([sys.executable, "-c", COMPARE, str(tmp_path / level)],
                                        env=env, stderr=subprocess.PIPE, text=True)
    for p in procs.values():
        assert p.wait(timeout=600) == 0, p.stderr.read()[-2000:]
    import numpy as np

    a, b = (np.load(tmp_path / f"{level}.npz") for level in ("0", "default"))
    for key in ("depth", "pitch", "tension", "deflections"):
        scale = max(np.max(np.abs(b[key])), 1e-3)
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-11 * scale, err_msg=key)
    assert np.ptp(b["depth"]) > 1e-3  # the controller moved the vehicle
