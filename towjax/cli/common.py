"""What the ``towjax`` commands share: messages on stderr, aligned tables, output
directories checked before any computation, option checks and the NetCDF writer."""

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from towjax import netcdf
from towjax.config import MAX_SEGMENTS, read_toml
from towjax.errors import ConfigError

__all__ = ["CREATED", "PROG", "check_netcdf", "config_data", "error", "finite", "fixed",
           "info", "output_dir", "table", "vehicle_rows", "write_netcdf"]

PROG = "towjax"

#: Output directories the running command created (removed again by
#: :func:`towjax.cli.main` when the command ends with nothing in them).
CREATED: list[Path] = []


def info(message: str) -> None:
    """A progress/information line on stderr (stdout is for results)."""
    sys.stderr.write(f"{PROG}: {message}\n")
    sys.stderr.flush()


def error(exc: BaseException) -> None:
    """``towjax: error: <message>`` on stderr (an OSError names its file)."""
    if isinstance(exc, OSError) and exc.filename is not None:
        message = f"{exc.strerror or exc}: {exc.filename}"
    else:
        message = str(exc)
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()


def table(rows: Sequence[tuple[str, str, str]], title: str | None = None) -> str:
    """Rows of (label, value, unit), aligned."""
    wl = max(len(r[0]) for r in rows)
    wv = max(len(r[1]) for r in rows)
    lines = [title] if title else []
    lines += [f"  {label:<{wl}}  {value:>{wv}}  {unit}".rstrip() for label, value, unit in rows]
    return "\n".join(lines)


def fixed(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, without a "-0.000" for round-off."""
    return f"{round(float(value), digits) + 0.0:.{digits}f}"


def vehicle_rows(s: dict[str, Any], prefix: str = "") -> list[tuple[str, str, str]]:
    """Rows of a vehicle's named outputs (roll_deg, ..., delta_..._deg) in ``s``."""
    rows = []
    for key in ("roll_deg", "pitch_deg", "yaw_deg"):
        if prefix + key in s:
            rows.append((key[:-4], fixed(s[prefix + key], 4), "deg"))
    for key in s:
        if key.startswith(prefix + "delta_") and key.endswith("_deg"):
            label = key[len(prefix) + len("delta_"):-len("_deg")]
            rows.append((f"deflection {label}", fixed(s[key], 4), "deg"))
    return rows


def finite(name: str, value: float, positive: bool = False) -> float:
    """``value`` as a float, or a ConfigError naming the option ``name``."""
    if not math.isfinite(value) or (positive and not value > 0.0):
        raise ConfigError(name, value, "must be a finite number" + (" > 0" if positive else ""))
    return float(value)


def config_data(path: str | Path, segments: int | None = None,
                t_end: float | None = None) -> dict:
    """The TOML tables of ``path`` with ``--segments`` and ``--t-end`` applied (checked)."""
    if segments is not None and not 2 <= segments <= MAX_SEGMENTS:
        raise ConfigError("--segments", segments, f"must be an integer from 2 to {MAX_SEGMENTS}")
    if t_end is not None:
        t_end = finite("--t-end", t_end, positive=True)
    data = read_toml(path)
    if segments is not None:
        data.setdefault("cable", {})["n_segments"] = int(segments)
    if t_end is not None:
        data.setdefault("simulation", {})["t_end"] = t_end
    return data


def output_dir(path: str | Path, option: str = "--out") -> Path:
    """The output directory ``path``, created now, before any computation (a path that
    is a file, or cannot be created or written, is a command-line error: exit 2)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(path), "exists and is not a directory")
    if not out.exists():
        CREATED.append(out)  # removed again if the command ends with nothing in it
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(option, str(path), f"cannot be created: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(option, str(path), "is not writable")
    return out


def check_netcdf(args: argparse.Namespace) -> None:
    """``--netcdf`` needs the optional extra: refused before any computation without it."""
    if args.netcdf and not netcdf.available():
        raise ConfigError("--netcdf", True, f"needs xarray: {netcdf.INSTALL_HINT}")


def write_netcdf(res, out: Path, config: str | None, attrs: dict) -> None:
    """``out/results.nc`` with the configuration's text as an attribute."""
    text = None if config is None else Path(config).read_bytes().decode("utf-8-sig")
    netcdf.write(res, out / "results.nc", config=text, attrs=attrs)
