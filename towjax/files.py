"""Writing result files: CSV columns and strict JSON (the edge of the package: the
command line, the paper's outputs, trajectories and the tuning studies all write through
these, so every file has the same format)."""

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from towjax.controller import GRADES

#: printf format of every number towjax writes to CSV: 17 significant digits, so that
#: reading a file back gives the float64 values exactly.
CSV_FORMAT = "%.17g"


def write_csv(path: str | Path, columns: dict[str, Any]) -> None:
    """Columns (name -> (n,) values) as CSV with a header row, in :data:`CSV_FORMAT`
    (the parent directory created if needed)."""
    path = Path(path)
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt=CSV_FORMAT)


def jsonable(value: Any) -> Any:
    """``value`` as strict JSON: NumPy scalars and arrays to Python, non-finite floats to
    None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: str | Path, value: Any) -> None:
    """``value`` (:func:`jsonable`) as indented JSON with a final newline."""
    Path(path).write_text(json.dumps(jsonable(value), indent=2) + "\n")


def control_surface_csv(z: np.ndarray) -> str:
    """CSV text of a (19, 19) fuzzy control surface (:func:`towjax.controller.surface`):
    header ``dE\\E,-9,...,9``, one row per dE (values written so that they read back
    exactly)."""
    lines = ["dE\\E," + ",".join(str(int(g)) for g in GRADES)]
    for j, g in enumerate(GRADES):
        lines.append(f"{int(g)}," + ",".join(repr(float(v)) for v in z[j]))  # round-trips
    return "\n".join(lines) + "\n"
