"""The key of a compiled program kept on disk (towjax._executables): what it holds.

A hit is loaded and run without tracing, so the key must change with everything that
makes the program: argument shapes, dtypes and weak types, PyTree structure and
static fields, static arguments, and the source of any PyTree node type defined
outside towjax (docs/user-guide.md, "Compilation cache"). Loading across processes
is checked in tests/test_cache.py.
"""

import dataclasses
import importlib.util
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from towjax import _executables
from towjax._executables import _key, kept


def _module_from(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


USER_NODE = '''
import dataclasses, jax

@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Gust:
    speed: float
    period: float = dataclasses.field(metadata=dict(static=True), default=1.0)

    def velocity(self, t):
        return self.speed * t
'''


def test_key_changes_with_shapes_dtypes_structure_and_statics():
    base = _key("f", "", ((jnp.zeros(3),), {}), {"n": 2})[0]
    assert _key("f", "", ((jnp.zeros(3),), {}), {"n": 2})[0] == base
    for other in [_key("f", "", ((jnp.zeros(4),), {}), {"n": 2}),
                  _key("f", "", ((jnp.zeros(3, jnp.int32),), {}), {"n": 2}),
                  _key("f", "", ((jnp.zeros(3), 1.0), {}), {"n": 2}),
                  _key("f", "", (((jnp.zeros(3),),), {}), {"n": 2}),
                  _key("f", "", ((jnp.zeros(3),), {}), {"n": 3}),
                  _key("g", "", ((jnp.zeros(3),), {}), {"n": 2}),
                  _key("f", "opt", ((jnp.zeros(3),), {}), {"n": 2})]:
        assert other[0] != base
    # a Python float is weakly typed, an array of it is not: different programs
    assert _key("f", "", ((1.0,), {}), {})[0] != _key("f", "", ((jnp.asarray(1.0),), {}), {})[0]


def test_key_follows_the_source_of_a_users_node_type(tmp_path):
    path = tmp_path / "user_gust.py"
    path.write_text(USER_NODE)
    gust = _module_from(path, "user_gust").Gust(2.0)
    key, _, persistent = _key("f", "", ((gust,), {}), {})
    assert persistent
    # a static field is part of the structure
    assert _key("f", "", ((dataclasses.replace(gust, period=2.0),), {}), {})[0] != key
    path.write_text(USER_NODE.replace("self.speed * t", "self.speed * t * t"))
    edited = _module_from(path, "user_gust").Gust(2.0)
    assert _key("f", "", ((edited,), {}), {})[0] != key
    del sys.modules["user_gust"]


def test_code_without_a_source_file_stays_in_memory():
    namespace: dict = {"__name__": "notebook_cell"}
    exec(USER_NODE, namespace)  # noqa: S102 (a class defined in a notebook has no file)
    assert not _key("f", "", ((namespace["Gust"](1.0),), {}), {})[2]
    assert not _key("f", "", ((), {}), {"fn": _module_from})[2]  # a function's code
    assert not _key("f", "", ((), {}), {"fn": lambda x: x})[2]


@kept(static_argnames=("power",))
def _scaled(x, gain, power: int):
    return gain * x**power


def test_kept_function_concrete_traced_and_differentiated():
    x = jnp.linspace(0.0, 1.0, 5)
    before = dict(_executables.STATS)
    np.testing.assert_array_equal(_scaled(x, 2.0, power=3), 2.0 * x**3)
    np.testing.assert_array_equal(_scaled(x, 3.0, 3), 3.0 * x**3)  # static by position
    served = {k: _executables.STATS[k] - before[k] for k in before}
    assert served["compiled"] + served["disk"] == 1 and served["memory"] == 1
    # inside jit and grad: the plain jax.jit path (no concrete arguments)
    g = jax.grad(lambda a: jnp.sum(_scaled(x, a, power=2)))(1.5)
    assert float(g) == pytest.approx(float(jnp.sum(x**2)), rel=1e-15)
    np.testing.assert_allclose(jax.jit(lambda a: _scaled(x, a, 2))(1.5), 1.5 * x**2, rtol=1e-15)
    with pytest.raises(TypeError):
        _scaled(x, 1.0)  # the static argument is required, as for jax.jit


@kept(compiler_options={"xla_backend_optimization_level": 0})
def _cubed_unoptimised(x):
    return jnp.sin(x) ** 3


@kept(compiler_options={"xla_no_such_option_here": 1})
def _cubed_with_a_bad_option(x):
    return jnp.sin(x) ** 3


def test_kept_function_compiles_with_its_options():
    """The options reach XLA (an unknown one is refused by it) and are part of the key
    (the same function body compiled with other options is another program)."""
    x = jnp.linspace(0.0, 1.0, 7)
    before = dict(_executables.STATS)
    np.testing.assert_allclose(_cubed_unoptimised(x), np.sin(np.asarray(x)) ** 3, rtol=1e-14)
    assert _executables.STATS["compiled"] + _executables.STATS["disk"] == (
        before["compiled"] + before["disk"] + 1)
    with pytest.raises(Exception, match="xla_no_such_option_here"):
        _cubed_with_a_bad_option(x)
    def build():
        return jax.jit(jnp.cos).lower(x), None

    opt = {"xla_backend_optimization_level": 0}
    first = _executables.compiled_call("tests.cos", (x,), {}, build)[2]
    other = _executables.compiled_call("tests.cos", (x,), {}, build, compiler_options=opt)[2]
    again = _executables.compiled_call("tests.cos", (x,), {}, build, compiler_options=opt)[2]
    assert first != "memory" and other != "memory" and again == "memory"


def test_key_follows_jax_settings_that_change_a_trace():
    base = _key("f", "", ((jnp.zeros(3),), {}), {})[0]
    with jax.numpy_dtype_promotion("strict"):
        assert _key("f", "", ((jnp.zeros(3),), {}), {})[0] != base
    with jax.threefry_partitionable(not jax.config.jax_threefry_partitionable):
        assert _key("f", "", ((jnp.zeros(3),), {}), {})[0] != base


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _WithRule:
    value: jax.Array
    rule: object = dataclasses.field(metadata=dict(static=True), default=None)


def test_a_function_in_a_static_field_stays_in_memory():
    assert _key("f", "", ((_WithRule(jnp.zeros(2), rule="linear"),), {}), {})[2]
    assert not _key("f", "", ((_WithRule(jnp.zeros(2), rule=_module_from),), {}), {})[2]


@kept
def _speed_at(gust, t):
    return gust.velocity(t)


def test_a_class_redefined_in_a_session_is_compiled_again():
    """Same name, same structure, another class object: the memory hit is refused
    (a notebook cell run again with an edited model)."""
    outs = []
    for factor in ("1.0", "2.0"):
        namespace: dict = {"__name__": "notebook_cell"}
        exec(USER_NODE.replace("self.speed * t", f"{factor} * self.speed * t"), namespace)  # noqa: S102
        outs.append(float(_speed_at(namespace["Gust"](5.0), 2.0)))
    assert outs == [10.0, 20.0]


def test_a_towjax_function_as_a_static_argument_is_named():
    """A module-level towjax function (the trim's ``make``) is in the towjax digest, so
    its program can go to disk; a nested or foreign function cannot."""
    from towjax import trim as trim_module

    named = _executables._by_name(trim_module._with_deflections)
    assert named == _executables._TowjaxFunction("towjax.trim._with_deflections")
    assert _key("f", "", ((), {}), {"make": named})[2]
    assert _executables._by_name(_module_from) is _module_from  # not towjax's
    local = (lambda: (lambda x: x))()
    assert _executables._by_name(local) is local


@kept(static_argnames=("power",))
def _damped(x, gain, power: int):
    return gain * jnp.exp(-x) * x**power


def test_prefetch_compiles_in_the_background_for_the_later_call(monkeypatch):
    """A program prefetched from the arguments' shapes is the one the concrete call
    uses: compiled once, the same numbers, and not prefetched twice."""
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "1")
    x = jnp.linspace(0.0, 2.0, 11)
    shape = jax.ShapeDtypeStruct(x.shape, x.dtype)
    before = dict(_executables.STATS)
    assert _damped.prefetch(shape, 1.5, power=3)
    assert not _damped.prefetch(shape, 1.5, power=3)  # under way (or done): not again
    np.testing.assert_allclose(_damped(x, 1.5, 3), 1.5 * np.exp(-x) * np.asarray(x) ** 3,
                               rtol=1e-15)
    served = {k: _executables.STATS[k] - before[k] for k in before}
    assert served["compiled"] + served["disk"] == 1 and served["memory"] == 1
    assert not _damped.prefetch(shape, 1.5, power=3)  # in memory now
    # a Python float is weakly typed, an array is not: another program, prefetched
    assert _damped.prefetch(shape, jax.ShapeDtypeStruct((), jnp.float64), power=3)
    np.testing.assert_allclose(_damped(x, jnp.asarray(2.0), 3),
                               2.0 * np.exp(-x) * np.asarray(x) ** 3, rtol=1e-15)


def test_prefetch_can_return_once_the_program_is_traced(monkeypatch):
    """``wait_traced``: the program is traced in the background thread before prefetch
    returns; XLA compiles it after, and the concrete call takes it (not built again).
    A build that fails does not leave the caller waiting."""
    import threading

    # slots to spare: other tests' background compilations may still run in this process
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "8")
    monkeypatch.setattr(_executables, "_directory", lambda: None)  # built, not loaded
    x = jnp.linspace(0.0, 3.0, 7)
    shape = jax.ShapeDtypeStruct(x.shape, x.dtype)
    built = []

    def build():
        built.append(threading.current_thread().name)
        return jax.jit(lambda v: jnp.cumsum(jnp.sin(v) ** 2)).lower(shape), None

    name = "tests.traced_first"
    assert _executables.prefetch(name, (shape,), {}, build, wait_traced=True)
    assert built == [f"towjax compile {name}"]  # traced there, before the return
    compiled, _, how = _executables.compiled_call(name, (x,), {}, build)
    assert built == [f"towjax compile {name}"] and how in ("prefetched", "memory")
    np.testing.assert_allclose(compiled(x), np.cumsum(np.sin(np.asarray(x)) ** 2),
                               rtol=1e-14)

    def broken():
        raise ValueError("no such program")

    assert _executables.prefetch("tests.broken_traced", (shape,), {}, broken,
                                 wait_traced=True)
    key = _executables._entry("tests.broken_traced", (shape,), {}, None, None)[0]
    assert key not in _executables._TRACED
    with pytest.raises(ValueError, match="no such program"):
        _executables.compiled_call("tests.broken_traced", (x,), {}, broken)


def test_prefetch_respects_the_slots_and_a_failure_raises_in_the_caller(monkeypatch):
    x = jnp.linspace(0.0, 1.0, 4)
    shape = jax.ShapeDtypeStruct(x.shape, x.dtype)
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "0")
    assert _executables.background_slots() == 0
    assert not _damped.prefetch(shape, 1.0, power=5)
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "2")
    assert _executables.background_slots() == 2

    def broken():
        raise ValueError("no such program")

    assert _executables.prefetch("tests.broken", (shape,), {}, broken)
    with pytest.raises(ValueError, match="no such program"):  # raised here, not lost
        _executables.compiled_call("tests.broken", (x,), {}, broken)
    # (other tests' background compilations may still run in this process)
    assert _executables._entry("tests.broken", (x,), {}, None, None)[0] not in (
        _executables._PENDING)
    monkeypatch.setenv("TOWJAX_BACKGROUND_COMPILES", "two")
    with pytest.warns(UserWarning, match="TOWJAX_BACKGROUND_COMPILES"):
        assert _executables.background_slots() >= 0
