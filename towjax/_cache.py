"""The persistent compilation cache: compiled programs kept on disk between runs.

A towjax program (a whole run, a gradient, the steady polish) takes seconds to tens
of seconds to compile and the same program is compiled again by every command and
every new Python session. JAX's persistent compilation cache stores each compiled
executable under a key of its program, options and versions, so a second identical
run loads it instead (docs/user-guide.md, "Compilation cache").

Where: ``TOWJAX_CACHE_DIR`` if set (``off``, ``0``, ``none`` or ``false`` disables the
cache), else ``$XDG_CACHE_HOME/towjax``, else ``~/.cache/towjax``. A directory chosen
by the user for JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
``jax.config.update("jax_compilation_cache_dir", ...)`` before importing towjax) is
left alone. If the directory cannot be created, towjax warns once and runs uncached.
"""

import os
import warnings
from pathlib import Path

#: Values of ``TOWJAX_CACHE_DIR`` that disable the cache.
OFF = ("off", "0", "none", "false", "no")

#: Programs that compile faster than this (s) are not written. JAX's default is 1 s;
#: a towjax command also compiles ~100 small programs of eager operations (set-up,
#: summaries) of 0.01-0.2 s each, 2-3 s in all, which load faster than they compile.
MIN_COMPILE_SECONDS = 0.0


def cache_dir() -> Path | None:
    """The cache directory towjax uses, or None when ``TOWJAX_CACHE_DIR`` disables it."""
    raw = os.environ.get("TOWJAX_CACHE_DIR", "").strip()
    if raw:
        return None if raw.lower() in OFF else Path(raw).expanduser()
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(base).expanduser() if base else Path.home() / ".cache") / "towjax"


def enable() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_dir` (once, at import).

    Returns the directory in use (the user's own JAX cache directory if one was set),
    or None when the cache is off.
    """
    import jax

    own = jax.config.jax_compilation_cache_dir
    if own:
        return Path(own)
    where = cache_dir()
    if where is None:
        return None
    # One subdirectory per JAX version: old entries are never hit by a new JAX anyway.
    where = where / f"jax-{jax.__version__}"
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        warnings.warn(f"towjax: compilation cache disabled, cannot create {where}: {err} "
                      "(set TOWJAX_CACHE_DIR to a writable directory, or to 'off')",
                      stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(where))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:  # the user's own
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return where


def cache_size(where: Path | None) -> tuple[int, int]:
    """(number of entries, bytes) in the cache directory ``where``."""
    if where is None or not where.is_dir():
        return 0, 0
    files = [p for p in where.rglob("*") if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def clear(where: Path | None) -> int:
    """Delete the cache entries in ``where``; returns the number of files removed."""
    n = 0
    if where is None or not where.is_dir():
        return 0
    for p in where.rglob("*"):
        if p.is_file():
            p.unlink()
            n += 1
    for d in sorted((p for p in where.rglob("*") if p.is_dir()), key=lambda d: -len(d.parts)):
        try:
            d.rmdir()  # the executables' subdirectory, emptied
        except OSError:
            pass
    return n
