"""Compiled programs kept on disk under a key of the call's structure: no tracing on a hit.

JAX's persistent compilation cache (:mod:`towjax._cache`) keys a program by its
lowered HLO, so a second identical command still traces and lowers every program
(about 2 s of a cached ``towjax paper``, 2 s of a cached ``towjax steady``) only to
find the key. The top-level programs of towjax (the run segment, the steady polish
and first guess, the Monte Carlo chunk) are functions of their arguments alone, so a
key can be made from
what determines their program without tracing: the towjax sources, the JAX
version, the XLA options, the devices, the static arguments and the structure and
shapes of the dynamic ones. An executable found under that key is loaded
(``jax.experimental.serialize_executable``) and called directly (docs/user-guide.md,
"Compilation cache").

What keeps a hit the right program:

- the key holds a digest of every towjax source file, and of the source file of
  every PyTree node type (or static argument type) defined outside towjax, so an
  edited model, class or script compiles again; a type with no source file (defined
  in a notebook or at the interactive prompt), or a static argument whose ``repr``
  names an object's address, keeps the executable in this process only;
- the stored argument structure (PyTree definition, with its static fields) and the
  static arguments are compared for equality with the call's before the executable
  is used; anything that does not load or match is compiled again.

Traced calls (inside a user's ``jit``, ``grad`` or ``vmap``) go through ``jax.jit``
unchanged, and with the cache off (``TOWJAX_CACHE_DIR=off``) executables are kept in
memory for the process only. A stored program is compiled without JAX's cache (what
JAX loads from it does not serialise whole), and LAPACK is initialised before
loading a program that calls it (lowering does that otherwise).
"""

import contextlib
import dataclasses
import functools
import hashlib
import inspect
import os
import pickle
import sys
import threading
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from towjax.checks import must_trace

#: Subdirectory of the compilation cache directory that holds the executables.
SUBDIR = "towjax-executables"

#: Files kept at most; the oldest (by last use) are removed beyond it.
MAX_FILES = 200

#: Calls served, by how (``memory``, ``disk``, ``compiled``): for tests and benchmarks.
STATS = {"memory": 0, "disk": 0, "compiled": 0}

#: Programs kept in memory at most (the least recently used go first).
MAX_IN_MEMORY = 128

_MEMORY: dict = {}
_COMPILE_LOCK = threading.Lock()
#: Background compilations (:func:`prefetch`) under way, by key.
_PENDING: dict[str, threading.Thread] = {}
_PENDING_LOCK = threading.Lock()
#: Set once a background compilation has traced and lowered its program (or found it
#: on disk): what ``prefetch(..., wait_traced=True)`` waits for.
_TRACED: dict[str, threading.Event] = {}
#: Compilations to be stored under way, and JAX's cache setting before the first of them.
_CACHE_OFF = {"count": 0, "enabled": False}
_PACKAGE = Path(__file__).resolve().parent


def _file_digest(path: str) -> str:
    st = os.stat(path)  # an edited (or reloaded) file is read again
    return _digest_of(path, st.st_mtime_ns, st.st_size)


@functools.cache
def _digest_of(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.cache
def _towjax_digest() -> str:
    h = hashlib.sha256()
    for p in sorted(_PACKAGE.rglob("*.py")):
        h.update(str(p.relative_to(_PACKAGE)).encode())
        h.update(_file_digest(str(p)).encode())
    return h.hexdigest()


def _type_digest(tp: type) -> str | None:
    """The source digest of a type defined outside towjax ('' for towjax, JAX, NumPy
    and builtin types), or None when its source is unknown (no file)."""
    if tp is _Opaque:
        return None
    module = getattr(tp, "__module__", "") or ""
    root = module.split(".")[0]
    if root in ("towjax", "jax", "jaxlib", "numpy", "builtins", "collections", "types"):
        return ""
    mod = sys.modules.get(module)
    path = getattr(mod, "__file__", None)
    if not path or not os.path.isfile(path):
        return None
    return _file_digest(path)


def _node_types(treedef, out: set, statics: list) -> None:
    """The node types of ``treedef`` into ``out``, their static data into ``statics``."""
    data = treedef.node_data()
    if data is not None:
        out.add(data[0])
        if data[1] is not None:
            statics.append(data[1])
    for child in treedef.children():
        _node_types(child, out, statics)


class _Opaque:
    """Stands for a static value whose code the key cannot name (a function)."""


@dataclasses.dataclass(frozen=True)
class _TowjaxFunction:
    """A module-level towjax function, by name: its code is in the towjax digest."""

    name: str


def _by_name(value):
    """``value``, or a module-level towjax function as :class:`_TowjaxFunction`."""
    module, qualname = getattr(value, "__module__", ""), getattr(value, "__qualname__", "")
    if (inspect.isfunction(value) and (module == "towjax" or module.startswith("towjax."))
            and "<" not in qualname and getattr(sys.modules.get(module), qualname, None)
            is value):
        return _TowjaxFunction(f"{module}.{qualname}")
    return value


def _value_types(value, out: set, depth: int = 0) -> None:
    """The types in a static value, into dataclasses, sequences, dicts and partials
    (their code is part of the program)."""
    if inspect.isroutine(value) and not isinstance(value, type):
        out.add(_Opaque)  # a function's code is not in the key: this process only
        return
    out.add(type(value))
    if depth > 8:
        return
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        children = [getattr(value, f.name) for f in dataclasses.fields(value)]
    elif isinstance(value, (tuple, list, frozenset, set)):
        children = list(value)
    elif isinstance(value, dict):
        children = [*value.keys(), *value.values()]
    elif isinstance(value, functools.partial):
        children = [value.func, *value.args, *value.keywords.values()]
    else:
        children = []
    for child in children:
        _value_types(child, out, depth + 1)


def _trace_settings() -> str:
    """JAX's settings that change what a trace gives (x64, dtype promotion, PRNG
    implementation and partitioning, matmul precision, ...): JAX's own trace-cache
    context where available (entries naming an object's address left out)."""
    try:
        from jax._src import config as jax_config

        return repr(tuple(x for x in jax_config.trace_context() if " at 0x" not in repr(x)))
    except Exception:  # another JAX layout: the public settings that matter most
        c = jax.config
        return repr((c.jax_enable_x64, str(c.jax_default_matmul_precision),
                     str(c.jax_default_device), c.jax_numpy_rank_promotion,
                     c.jax_numpy_dtype_promotion, c.jax_default_prng_impl,
                     c.jax_threefry_partitionable))


@functools.cache
def _machine() -> str:
    """The CPU's instruction-set flags (a cache directory shared between machines must
    not hand one machine's code to another)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "")
    except OSError:
        flags = ""
    import platform

    return f"{platform.machine()} {hashlib.sha256(flags.encode()).hexdigest()}"


def _config() -> tuple:
    devices = jax.devices()
    return (jax.__version__, getattr(jax.lib, "__version__", ""), os.environ.get("XLA_FLAGS", ""),
            _trace_settings(), devices[0].platform, len(devices),
            getattr(devices[0], "device_kind", ""), devices[0].client.platform_version,
            _machine())


def _directory() -> Path | None:
    where = jax.config.jax_compilation_cache_dir
    return Path(where) / SUBDIR if where else None


def _leaf_signature(x) -> tuple:
    if isinstance(x, (bool, int, float, complex)):  # Python scalars: weakly typed
        return (type(x).__name__,)
    return (tuple(np.shape(x)), str(jax.numpy.result_type(x)),
            bool(getattr(x, "weak_type", False)))


def _key(name: str, options: str, dynamic, static: dict) -> tuple[str, tuple, bool]:
    """(hex key, (the dynamic arguments' PyTree definition, the types in the call),
    whether the key may go to disk)."""
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)
    types: set = set()
    node_statics: list = []
    _node_types(treedef, types, node_statics)
    static_repr = repr(sorted(static.items()))
    tree_repr = str(treedef)
    _value_types((static, node_statics), types)
    digests = [_type_digest(t) for t in types]
    persistent = None not in digests and " at 0x" not in static_repr + tree_repr
    h = hashlib.sha256()
    for part in (name, options, _towjax_digest(), repr(_config()), static_repr, tree_repr,
                 repr([_leaf_signature(x) for x in leaves]),
                 repr(sorted(d for d in digests if d))):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest(), (treedef, types), persistent


@functools.cache
def _runtime_ready() -> None:
    """Initialise jaxlib's LAPACK kernels, which lowering a LAPACK operation does
    lazily: an executable loaded in a process that has lowered none segfaults in
    its first LAPACK call. Called before loading an executable that holds one (~0.2 s;
    towjax's own programs solve their small systems without LAPACK)."""
    try:
        from jaxlib import lapack

        lapack.prepare_lapack_call("getrf_ffi", np.dtype(np.float64))
    except Exception:  # another jaxlib layout: lower one LU, which initialises it
        import jax.numpy as jnp

        jax.jit(jax.scipy.linalg.lu_factor).lower(jnp.eye(2))


def _load(path: Path, treedef, static: dict, devices: list):
    from jax.experimental import serialize_executable

    blob = path.read_bytes()
    if b"lapack_" in blob:  # its LAPACK calls' names are in it (towjax's own have none)
        _runtime_ready()
    payload, in_tree, out_tree, stored_treedef, stored_static, extra = pickle.loads(blob)
    if stored_treedef != treedef or not _same(stored_static, static):
        return None
    compiled = serialize_executable.deserialize_and_load(
        payload, in_tree, out_tree, execution_devices=devices)
    with contextlib.suppress(OSError):  # evicted meanwhile by another process
        os.utime(path)  # last use, for the eviction below
    return compiled, extra


def _same(a: dict, b: dict) -> bool:
    """Static arguments equal (or pickled alike: a NaN is not equal to itself)."""
    try:
        if a == b:
            return True
    except Exception:  # an array among them: compare the pickles
        pass
    try:
        return pickle.dumps(a) == pickle.dumps(b)
    except Exception:
        return False


def _store(path: Path, compiled, treedef, static: dict, extra) -> None:
    from jax.experimental import serialize_executable

    if getattr(getattr(compiled._executable, "_unloaded_executable", None), "host_callbacks",
               None):
        return  # Python callbacks do not survive the process: memory only
    payload, in_tree, out_tree = serialize_executable.serialize(compiled)
    blob = pickle.dumps((payload, in_tree, out_tree, treedef, static, extra))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}-{threading.get_ident()}.tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one
    _evict(path.parent)


def _evict(where: Path) -> None:
    """Keep the :data:`MAX_FILES` most recently used files (and no stale temporaries)."""
    def used(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:  # removed by another process meanwhile
            return -1.0

    files = sorted(where.glob("*.exe"), key=used)
    old_tmp = [p for p in where.glob("*.tmp") if 0.0 <= used(p) < time.time() - 3600.0]
    for old in [*files[:-MAX_FILES], *old_tmp]:
        with contextlib.suppress(OSError):
            old.unlink()


@contextlib.contextmanager
def _without_jax_cache():
    """JAX's persistent cache off for one compilation that is to be stored: an
    executable JAX loaded from its cache serialises without its kernels (loaded again,
    it fails with "Function ... fusion not found"), so a stored one is compiled."""
    from jax.experimental.compilation_cache import compilation_cache

    # The setting is process-wide: off from the first such compilation under way (in
    # any thread, :func:`prefetch`) to the end of the last, so that they overlap.
    with _COMPILE_LOCK:
        if _CACHE_OFF["count"] == 0:
            _CACHE_OFF["enabled"] = jax.config.jax_enable_compilation_cache
            compilation_cache.reset_cache()  # JAX decides once whether to use its cache
            jax.config.update("jax_enable_compilation_cache", False)
        _CACHE_OFF["count"] += 1
    try:
        yield
    finally:
        with _COMPILE_LOCK:
            _CACHE_OFF["count"] -= 1
            if _CACHE_OFF["count"] == 0:
                jax.config.update("jax_enable_compilation_cache", _CACHE_OFF["enabled"])
                compilation_cache.reset_cache()


def compiled_call(name: str, key_args, static: dict, build, *, devices: list | None = None,
                  compiler_options: dict | None = None):
    """A compiled program for a concrete call: from this process's memory, from disk,
    or built (then stored).

    The key is made from ``name`` (the program's module and function), ``key_args`` (a
    PyTree of the concrete arguments that, with ``static``, determine the program),
    ``static`` (the static arguments, compared for equality on a hit), ``devices``
    (the devices it runs on, in order; default the first) and ``compiler_options``
    (XLA options of its compilation). On a miss ``build()`` gives ``(lowered,
    extra)``: the ``jax.stages.Lowered`` program, compiled here with
    ``compiler_options``, and anything picklable stored and returned with it, so that
    a caller can keep what it would otherwise trace (the shapes of a carry).

    Returns ``(compiled, extra, how)`` with ``how`` one of ``"memory"``, ``"disk"``,
    ``"compiled"``, or ``"prefetched"`` when it waited for a :func:`prefetch` of the
    same program to finish.
    """
    key, treedef, types, persistent, static, devices = _entry(name, key_args, static, devices,
                                                              compiler_options)
    waited = _wait_for(key)
    hit = _MEMORY.get(key)
    # A hash alone is not trusted: the same static arguments (kept alive with the entry,
    # so no address is reused) and the same type objects (a class redefined in a
    # notebook cell has the same name and another identity).
    if hit is not None and _same(hit[2], static) and hit[3] == types:
        _MEMORY[key] = _MEMORY.pop(key)  # most recently used last
        STATS["memory"] += 1
        return (hit[0], hit[1], "prefetched" if waited else "memory")
    where = _directory()
    path = where / f"{key}.exe" if where is not None and persistent else None
    found, how = None, "compiled"
    if path is not None and path.is_file():
        _traced(key)  # loading needs no tracing
        try:
            found = _load(path, treedef, static, devices)
        except Exception:  # unreadable, from another build, a changed class: compile again
            found = None
        how = "disk" if found is not None else how
    if found is None:
        lowered, extra = build()
        _traced(key)  # XLA's compilation from here on leaves the interpreter free
        with _without_jax_cache() if path is not None else contextlib.nullcontext():
            found = lowered.compile(compiler_options), extra
            try:
                _store(path, found[0], treedef, static, found[1])
            except (NotImplementedError, ValueError, TypeError, pickle.PicklingError,
                    AttributeError):
                pass  # not serialisable (e.g. constants captured): memory only
            except OSError as err:
                warnings.warn(f"towjax: could not store a compiled program in {where}: {err}",
                              stacklevel=3)
    STATS[how] += 1
    _MEMORY[key] = (*found, static, types)
    while len(_MEMORY) > MAX_IN_MEMORY:
        _MEMORY.pop(next(iter(_MEMORY)))
    return (*found, how)


def _entry(name: str, key_args, static: dict, devices: list | None,
           compiler_options: dict | None) -> tuple:
    """(key, treedef, types, persistent, static by name, devices) of a call."""
    devices = [jax.devices()[0]] if devices is None else list(devices)
    options = (f"{sorted((compiler_options or {}).items())!r} "
               f"on devices {[d.id for d in devices]}")
    static = {k: _by_name(v) for k, v in static.items()}
    key, (treedef, types), persistent = _key(name, options, key_args, static)
    return key, treedef, types, persistent, static, devices


def _wait_for(key: str) -> bool:
    """Wait for a background compilation of ``key`` (True if there was one to wait for)."""
    thread = _PENDING.get(key)
    if thread is None or thread is threading.current_thread():
        return False
    thread.join()
    return True


def _traced(key: str) -> None:
    """A background compilation of ``key`` has lowered its program (or needs none)."""
    event = _TRACED.pop(key, None)
    if event is not None:
        event.set()


def prefetch(name: str, key_args, static: dict, build, *, devices: list | None = None,
             compiler_options: dict | None = None, wait_traced: bool = False) -> bool:
    """Start :func:`compiled_call` of the same arguments in a background thread, so that
    the program compiles (or loads) while this thread does something else (on a
    2-core machine a compilation uses one core; docs/performance.md). ``key_args`` may
    hold ``jax.ShapeDtypeStruct`` leaves where the values are not known yet (the key
    and the program depend on the shapes only), and ``build`` must then lower from
    them. The later :func:`compiled_call` with the concrete arguments waits for it
    and gets its program; if the thread failed, that call compiles again (and raises
    what the compilation raises there).

    ``wait_traced``: return only once the thread has traced and lowered the program
    (or found it on disk), so that its tracing does not share the interpreter with
    the caller's: its XLA compilation, the longer part, then starts seconds earlier
    and runs while the caller traces its own programs (docs/performance.md).

    Returns False (starting nothing) when the program is in memory or under way, when
    :func:`background_slots` are taken, or when JAX's ``disable_jit`` is on.
    """
    if jax.config.jax_disable_jit:
        return False
    key = _entry(name, key_args, static, devices, compiler_options)[0]
    with _PENDING_LOCK:
        if key in _MEMORY or key in _PENDING or len(_PENDING) >= background_slots():
            return False
        # Not a daemon: a process that ends meanwhile waits for it (a daemon thread
        # inside XLA's compiler aborts the interpreter's exit); the command line
        # ends without waiting (:func:`pending`).
        thread = threading.Thread(target=_prefetched, name=f"towjax compile {name}",
                                  args=(key, name, key_args, static, build, devices,
                                        compiler_options))
        _PENDING[key] = thread
        traced = _TRACED[key] = threading.Event()
        thread.start()
    if wait_traced:
        traced.wait()
    return True


def _prefetched(key: str, name: str, key_args, static: dict, build, devices,
                compiler_options) -> None:
    try:
        # The key again in this thread: a trace setting of the caller's thread (a
        # context manager) that this one does not see would give another program.
        if _entry(name, key_args, static, devices, compiler_options)[0] == key:
            compiled_call(name, key_args, static, build, devices=devices,
                          compiler_options=compiler_options)
    except BaseException:  # noqa: BLE001 (the call that needs it compiles and raises)
        pass
    finally:
        _traced(key)  # also when it failed or found the program in memory
        with _PENDING_LOCK:
            _PENDING.pop(key, None)


def background_slots() -> int:
    """Background compilations allowed at once: the usable cores but one (the caller's
    thread keeps one; a compilation uses about one core). ``TOWJAX_BACKGROUND_COMPILES``
    overrides it (0: none)."""
    raw = os.environ.get("TOWJAX_BACKGROUND_COMPILES", "").strip()
    if raw:
        try:
            return max(0, int(raw))
        except ValueError:
            warnings.warn(f"towjax: TOWJAX_BACKGROUND_COMPILES={raw!r} is not an integer: "
                          "ignored", stacklevel=2)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        cores = os.cpu_count() or 1
    return max(0, cores - 1)


def pending() -> int:
    """Background compilations (:func:`prefetch`) still under way."""
    with _PENDING_LOCK:
        return sum(t.is_alive() for t in _PENDING.values())


class kept_jit:  # noqa: N801 (used like the decorator it wraps)
    """``jax.jit(fn, static_argnames=...)`` whose concrete calls use :func:`compiled_call`.

    Traced calls, and calls under ``jax.disable_jit`` or JAX's NaN/Inf debugging, go
    to the plain ``jax.jit`` (:attr:`jitted`). ``compiler_options``: XLA options of the
    concrete calls' compilation (part of the key).
    """

    def __init__(self, fn, static_argnames: tuple[str, ...] = (),
                 compiler_options: dict | None = None):
        functools.update_wrapper(self, fn)
        self.jitted = jax.jit(fn, static_argnames=static_argnames)
        self.static_argnames = tuple(static_argnames)
        self.compiler_options = compiler_options
        self._signature = inspect.signature(fn)
        self._name = f"{fn.__module__}.{fn.__qualname__}"

    def _call(self, args: tuple, kwargs: dict) -> tuple:
        """(name, dynamic arguments, static arguments, build) of a call."""
        bound = self._signature.bind(*args, **kwargs)
        bound.apply_defaults()
        dynamic = {k: v for k, v in bound.arguments.items() if k not in self.static_argnames}
        static = {k: v for k, v in bound.arguments.items() if k in self.static_argnames}
        return (self._name, dynamic, static,
                lambda: (self.jitted.lower(**dynamic, **static), None))

    def __call__(self, *args, **kwargs):
        if (jax.config.jax_disable_jit or jax.config.jax_debug_nans
                or jax.config.jax_debug_infs or must_trace((args, kwargs))):
            return self.jitted(*args, **kwargs)
        name, dynamic, static, build = self._call(args, kwargs)
        compiled, _, _ = compiled_call(name, dynamic, static, build,
                                       compiler_options=self.compiler_options)
        return compiled(**dynamic)

    def prefetch(self, *args, wait_traced: bool = False, **kwargs) -> bool:
        """Start compiling the program of a call with these arguments in a background
        thread (:func:`prefetch`; ``jax.ShapeDtypeStruct`` leaves for values not known
        yet; ``wait_traced`` as there); the call itself then waits for it. Returns
        whether one was started."""
        return prefetch(*self._call(args, kwargs), compiler_options=self.compiler_options,
                        wait_traced=wait_traced)


def kept(fn=None, *, static_argnames: tuple[str, ...] = (), compiler_options: dict | None = None):
    """Decorator form of :class:`kept_jit` (``@kept`` or ``@kept(static_argnames=...,
    compiler_options=...)``)."""
    if fn is None:
        return functools.partial(kept_jit, static_argnames=static_argnames,
                                 compiler_options=compiler_options)
    return kept_jit(fn, static_argnames=static_argnames, compiler_options=compiler_options)
