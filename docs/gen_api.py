"""Write ``docs/api.md``: the Python API reference, from the docstrings.

    python docs/gen_api.py            # rewrites docs/api.md
    python docs/gen_api.py --check    # exit 1 if docs/api.md is out of date

For every module listed below: its summary line, then each public class and
function (defined in that module, not imported) with its signature and docstring.
"""

import importlib
import inspect
import sys
from pathlib import Path

MODULES = [
    "towjax", "towjax.system", "towjax.cable", "towjax.vehicle", "towjax.hydrodynamics",
    "towjax.terminals", "towjax.ship", "towjax.currents", "towjax.schedules", "towjax.schemes",
    "towjax.solver", "towjax.linalg", "towjax.steady", "towjax.simulation", "towjax.problem",
    "towjax.trajectory",
    "towjax.metrics", "towjax.controller", "towjax.closed_loop", "towjax.trim",
    "towjax.presets", "towjax.paper", "towjax.status", "towjax.results", "towjax.netcdf",
    "towjax.progress",
    "towjax.config", "towjax.config.types", "towjax.config.sections", "towjax.config.reader",
    "towjax.config.writer", "towjax.config.scenarios", "towjax.config_reference",
    "towjax.montecarlo", "towjax.montecarlo.runner",
    "towjax.montecarlo.distributions", "towjax.montecarlo.results", "towjax.paths",
    "towjax.cli", "towjax.cli.tune",
    "tuning", "tuning.optimizers", "tuning.iterations", "tuning.least_squares", "tuning.bounds",
    "tuning.paths",
    "tuning.scenario", "tuning.controller_tuning", "tuning.codesign", "tuning.system_id",
    "tuning.robust",
]
OUT = Path(__file__).resolve().parent / "api.md"


def _doc(obj) -> str:
    return inspect.cleandoc(obj.__doc__ or "(no docstring)")


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"


def render() -> str:
    lines = ["# Python API reference", "",
             "Generated from the docstrings by `python docs/gen_api.py`; do not edit by hand.",
             ""]
    for name in MODULES:
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        lines += [f"## `{name}`", "", _doc(mod).split("\n\n")[0], ""]
        members = [(n, o) for n, o in vars(mod).items()
                   if not n.startswith("_") and (inspect.isclass(o) or inspect.isfunction(o))
                   and getattr(o, "__module__", None) == name]
        for n, o in sorted(members, key=lambda m: m[0].lower()):
            kind = "class" if inspect.isclass(o) else "def"
            lines += [f"### {kind} `{name}.{n}{_signature(o)}`", "", _doc(o), ""]
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    text = render()
    if "--check" in sys.argv:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT} is out of date: run python docs/gen_api.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
