"""Writing configurations: :func:`dump_toml` (a TOML document from tables, as the
reader reads them) and :func:`fin_tables` (a vehicle's ``[[body.fin]]`` tables)."""

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from towjax.errors import ConfigError
from towjax.vehicle import Vehicle


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "inf" if v > 0 else "-inf" if v < 0 else "nan"
        return repr(v)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(v) for v in list(value)) + "]"
    raise ConfigError("config", value, f"cannot write a {type(value).__name__} to TOML")


def fin_tables(vehicle: Vehicle) -> list[dict[str, Any]]:
    """The ``[[body.fin]]`` tables (:data:`FIN_KEYS`) of ``vehicle``'s fins, for
    :func:`dump_toml` (``towjax tune --demo codesign`` writes the designed wing so)."""
    return [{"name": f.name, "chord": float(f.chord), "span": float(f.span),
             "position": np.asarray(f.position, dtype=float).tolist(),
             "orientation": f.orientation, "movable": bool(f.movable),
             "thickness_ratio": float(f.thickness_ratio),
             "lift_effectiveness": float(f.lift_effectiveness), "cd0": float(f.cd0),
             "oswald": float(f.oswald), "stall_angle_deg": math.degrees(float(f.stall_angle))}
            for f in vehicle.fins]


def dump_toml(data: Mapping[str, Any]) -> str:
    """A TOML document for ``data`` (sections of scalars, arrays, sub-tables and arrays of
    tables, as :func:`load_config` reads them). Used to write tuned configurations."""
    lines: list[str] = []

    def table(prefix: str, tab: Mapping[str, Any], header: str | None) -> None:
        plain = {k: v for k, v in tab.items() if not isinstance(v, Mapping)
                 and not (isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v))}
        if header is not None:
            lines.append("")
            lines.append(header)
        for k, v in plain.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in tab.items():
            if k in plain:
                continue
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, Mapping):
                table(name, v, f"[{name}]")
            else:
                for item in v:
                    table(name, item, f"[[{name}]]")

    table("", data, None)
    return "\n".join(lines).lstrip("\n") + "\n"
