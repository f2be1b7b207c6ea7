"""The persistent compilation cache (docs/user-guide.md, "Compilation cache").

Each check starts a fresh interpreter (the cache is set up when towjax is imported):
where the cache goes by default, with TOWJAX_CACHE_DIR and XDG_CACHE_HOME, that
``off`` disables it, that a JAX cache directory chosen by the user is kept, that an
unusable directory gives a warning (not a failure), and that a second process
running the same simulation reads the programs the first one wrote instead of
compiling them again.
"""

import json
import os
import subprocess
import sys

import jax
import pytest

PROBE = ("import json, warnings, jax\n"
         "with warnings.catch_warnings(record=True) as w:\n"
         "    warnings.simplefilter('always')\n"
         "    import towjax\n"
         "d = towjax.compilation_cache_dir\n"
         "print(json.dumps({'dir': None if d is None else str(d), "
         "'jax': jax.config.jax_compilation_cache_dir, "
         "'warnings': [str(x.message) for x in w]}))")

RUN = ("import json, towjax as tj\n"
       "from towjax import _executables\n"
       "from conftest import sphere_system\n"
       "system = sphere_system(6)\n"
       "ss = tj.steady_state(system)\n"
       "res = tj.simulate(system, ss, dt=0.1, t_end=1.0)\n"
       "print(json.dumps({'top': float(res.y[-1, -1, 0]).hex(), "
       "'stats': _executables.STATS}))")

CLEAN = ("TOWJAX_CACHE_DIR", "XDG_CACHE_HOME", "JAX_COMPILATION_CACHE_DIR")


def _python(code: str, **env_overrides) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in CLEAN}
    env.update(env_overrides)
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=600, cwd=os.path.dirname(__file__))
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _entries(path) -> set:
    return {f for _, _, files in os.walk(path) for f in files}


def test_default_directory_follows_xdg_cache_home(tmp_path):
    out = _python(PROBE, XDG_CACHE_HOME=str(tmp_path), HOME=str(tmp_path / "home"))
    expected = tmp_path / "towjax" / f"jax-{jax.__version__}"
    assert out["dir"] == str(expected) and out["jax"] == str(expected)
    assert expected.is_dir() and out["warnings"] == []
    out = _python(PROBE, HOME=str(tmp_path / "home"))
    assert out["dir"] == str(tmp_path / "home" / ".cache" / "towjax" / f"jax-{jax.__version__}")


def test_towjax_cache_dir_chooses_and_off_disables(tmp_path):
    out = _python(PROBE, TOWJAX_CACHE_DIR=str(tmp_path / "c"))
    assert out["dir"] == str(tmp_path / "c" / f"jax-{jax.__version__}")
    for off in ("off", "OFF", "0"):
        out = _python(PROBE, TOWJAX_CACHE_DIR=off, XDG_CACHE_HOME=str(tmp_path))
        assert out["dir"] is None and out["jax"] is None
    assert not (tmp_path / "towjax").exists()


def test_users_jax_cache_directory_is_kept(tmp_path):
    out = _python(PROBE, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "mine"),
                  TOWJAX_CACHE_DIR=str(tmp_path / "ours"))
    assert out["dir"] == out["jax"] == str(tmp_path / "mine")


def test_unusable_directory_warns_and_runs_uncached(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    out = _python(PROBE, TOWJAX_CACHE_DIR=str(blocker / "cache"))
    assert out["dir"] is None and out["jax"] is None
    assert any("compilation cache disabled" in w for w in out["warnings"])


def test_second_process_reads_the_programs_the_first_wrote(tmp_path):
    cache = tmp_path / "cache"
    # Every program is written, however fast it compiled (no threshold to straddle).
    env = dict(TOWJAX_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    first = _python(RUN, **env)
    written = _entries(cache)
    # the top-level programs (the run among them) as executables, the rest by JAX
    assert len([f for f in written if f.endswith(".exe")]) == first["stats"]["compiled"]
    assert any(f.endswith("-cache") for f in written), written
    second = _python(RUN, **env)
    assert _entries(cache) == written  # every program was found: nothing new compiled
    assert second["top"] == first["top"]  # to the bit
    # The top-level programs (shooting guess, polish, current check, run segment) were
    # compiled by the first process and loaded by the second without tracing.
    assert first["stats"]["compiled"] >= 4 and first["stats"]["disk"] == 0
    assert second["stats"] == {**first["stats"], "disk": first["stats"]["compiled"], "compiled": 0}


LAPACK = ("import json\n"
          "import jax.numpy as jnp\n"
          "import towjax\n"
          "from towjax import _executables\n"
          "solve = _executables.kept(lambda a, b: jnp.linalg.solve(a, b))\n"
          "x = solve(jnp.array([[4.0, 1.0], [2.0, 3.0]]), jnp.array([1.0, 2.0]))\n"
          "print(json.dumps({'x': [float(v).hex() for v in x], 'stats': _executables.STATS}))")


def test_a_stored_program_with_a_lapack_call_loads_in_a_new_process(tmp_path):
    """Its LAPACK kernels are initialised before it is loaded (a process that lowered
    none would crash in the call); towjax's own programs have none and skip that."""
    env = dict(TOWJAX_CACHE_DIR=str(tmp_path / "cache"))
    first = _python(LAPACK, **env)
    second = _python(LAPACK, **env)
    assert first["stats"]["compiled"] == 1 and second["stats"]["disk"] == 1
    assert second["x"] == first["x"]
    assert [float.fromhex(v) for v in second["x"]] == pytest.approx([0.1, 0.6], rel=1e-14)
    stored = [f.read_bytes() for f in (tmp_path / "cache").rglob("*.exe")]
    assert len(stored) == 1 and b"lapack_" in stored[0]


EDITED = ("from towjax import _executables\n"
          "_executables._towjax_digest = lambda: 'an edited towjax'\n" + RUN)


def test_executables_are_rebuilt_for_edited_sources_and_damaged_files(tmp_path):
    """An edit of towjax (another source digest) compiles every program again, and
    what it stores loads (JAX's own cache holds the same programs then: what JAX
    loads from it does not serialise whole, so the stored ones are compiled afresh);
    a damaged file is compiled again (not loaded, no crash) with the same result."""
    env = dict(TOWJAX_CACHE_DIR=str(cache := tmp_path / "cache"))
    first = _python(RUN, **env)
    edited = _python(EDITED, **env)
    assert edited["stats"]["disk"] == 0 and edited["stats"]["compiled"] >= 4
    loaded = _python(EDITED, **env)
    assert loaded["stats"]["disk"] == edited["stats"]["compiled"]
    assert loaded["top"] == edited["top"] == first["top"]
    files = sorted(cache.rglob("*.exe"))
    assert len(files) == 2 * first["stats"]["compiled"]
    for f in files:
        f.write_bytes(f.read_bytes()[:100])
    again = _python(RUN, **env)
    assert again["stats"]["disk"] == 0 and again["top"] == first["top"]


def test_cache_command_reports_and_clears(tmp_path):
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k not in CLEAN}
    env.update(TOWJAX_CACHE_DIR=str(cache))
    where = cache / f"jax-{jax.__version__}"
    where.mkdir(parents=True)
    (where / "jit_something-cache").write_bytes(b"x" * 2048)

    def cli(*args):
        p = subprocess.run([sys.executable, "-m", "towjax.cli", "cache", *args], env=env,
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
        return p.stdout

    (where / "towjax-executables").mkdir()
    (where / "towjax-executables" / "0123.exe").write_bytes(b"x" * 1024)
    out = cli()
    assert str(where) in out and "2 entries" in out and "of which 1 loaded without" in out
    assert "removed 2 files" in cli("--clear")
    assert not any(where.iterdir())
    env["TOWJAX_CACHE_DIR"] = "off"
    assert "off" in cli()
