"""Shared fixtures: systems and compiled runs are built once per session."""

import os
from pathlib import Path

# The tests' own compilation cache, inside the clone: test files (and xdist workers)
# share compiled programs, and a clean clone (CI) still starts cold.
os.environ.setdefault("TOWJAX_CACHE_DIR",
                      str(Path(__file__).resolve().parents[1] / ".cache" / "towjax-tests"))
# The tests are compile-bound (small grids, short runs): XLA's backend without its
# LLVM optimisation passes compiles in about half the time (a closed-loop run 26 -> 12
# s, the gradient check 163 -> 85 s) and runs the small programs 2-5x slower; results
# agree to rounding (test_xla_setup.py checks a closed loop against the default level).
# TOWJAX_TEST_OPT_LEVEL=default keeps XLA's default; subprocesses inherit the choice.
if os.environ.get("TOWJAX_TEST_OPT_LEVEL", "0") != "default":
    _flag = "--xla_backend_optimization_level"
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_flag}="
                                   + os.environ.get("TOWJAX_TEST_OPT_LEVEL", "0")).strip()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import towjax as tj  # noqa: E402
from towjax import postprocess  # noqa: E402


def sphere_system(n_segments: int = 100, ship: tj.ShipMotion | None = None,
                  current=None, grid_ratio: float = 1.0) -> tj.TowSystem:
    """The sphere tow of examples/sphere_tow.toml (the reference tow of the validation)."""
    return tj.TowSystem(
        cable=tj.Cable(length=600.0, diameter=0.015, mass_per_length=2.5, EA=1.0e7, Cdn=1.5,
                       Cdt=0.01, Ca_normal=1.0, Ca_tangential=0.0, n_segments=n_segments,
                       grid_ratio=grid_ratio),
        terminal=tj.PointBody(mass=530.0, volume=4.0 / 3.0 * np.pi * 0.4**3,
                              added_mass_coeff=0.5, drag_coeff=0.5, ref_area=np.pi * 0.4**2),
        ship=tj.ShipMotion.constant(3.14) if ship is None else ship,
        water=tj.Water(1025.0, 9.81),
        current=tj.UniformCurrent() if current is None else current,
    )


SPHERE_REFERENCE_ARGS = dict(
    length=600.0, diameter=0.015, mass_per_length=2.5, EA=1.0e7, Cdn=1.5, Cdt=0.01, rho=1025.0,
    g=9.81, body_mass=530.0, body_volume=4.0 / 3.0 * np.pi * 0.4**3, body_Cd=0.5,
    body_area=np.pi * 0.4**2)


def steady_summary(ss: tj.SteadyState, system: tj.TowSystem) -> dict:
    return postprocess.steady_summary(ss, system)


@pytest.fixture(scope="session")
def sphere50():
    system = sphere_system(50)
    return system, tj.steady_state(system)


@pytest.fixture
def compile_calls(monkeypatch):
    """The compiled-program requests of the test, as ``(name, how, in the main
    thread)`` (towjax._executables.compiled_call), with a core for a background
    compilation and this process's programs out of memory (as in a new process; the
    disk cache aside)."""
    import threading

    from towjax import _executables

    calls = []
    real = _executables.compiled_call

    def spy(name, *args, **kw):
        out = real(name, *args, **kw)
        calls.append((name, out[2], threading.current_thread() is threading.main_thread()))
        return out

    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "1")
    monkeypatch.setattr(_executables, "compiled_call", spy)
    monkeypatch.setattr(_executables, "_MEMORY", {})
    return calls
