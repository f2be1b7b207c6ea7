"""The ``towjax`` command line (console script ``towjax = towjax.cli:console``).

::

    towjax steady CONFIG.toml [--json] [--shape-csv FILE] [--png FILE]
    towjax run CONFIG.toml [--out DIR] [--t-end S] [--no-progress] [--gen-alpha RHO]
               [--netcdf] [--force]
    towjax vehicle CONFIG.toml [--json]
    towjax trim CONFIG.toml --depth D [--pitch-deg P] [--guess-deg MAIN TAIL] [--json]
    towjax controller-surface [--table printed|monotone] [--mode exact|smooth]
                              --csv FILE [--png FILE]
    towjax montecarlo CONFIG.toml --n N --out DIR [--chunk C] [--seed S]
                      [--seabed-depth M] [--t-end S] [--segments N] [--no-progress]
    towjax tune CONFIG.toml --out DIR [--demo controller|codesign|sysid] [--robust] ...
    towjax cache [--clear]
    towjax bem [--out FILE] [--resolution N]
    towjax calibrate [--segments N]
    towjax --version

``steady`` prints the steady tow (body depth, layback, top and bottom tension,
cable angles below the horizontal at both ends; for a vehicle also its roll,
pitch and yaw and the fin deflections, deg); with ``--json`` stdout holds
exactly one JSON object. ``run`` computes the steady state, runs the simulation
and writes ``timeseries.csv``, ``summary.json``, ``results.npz`` and PNG figures
to DIR (a vehicle's attitude and deflections are columns of the CSV and entries
of the summary). ``vehicle`` prints the derived properties of the configured
vehicle (mass, volume, CG, CB, inertia, 6x6 added-mass and rigid-body mass
matrices, per fin area, aspect ratio and lift slope). ``trim`` solves for the
main-wing and tail deflections that hold depth D (m) with pitch P (deg, default
0) in steady towing; Newton starts from the configured deflections at t = 0
(``--guess-deg`` overrides). ``controller-surface`` writes the fuzzy controller's
output z (grades) on the 19 x 19 integer grid of scaled inputs (no gains) as CSV
(header ``dE\\E,-9,...,9``, one row per dE = -9..9) and optionally a heat map.
``tune`` runs the design studies of :mod:`tuning`; ``bem`` caches the panel-method
added mass of the paper vehicle (extra ``towjax[bem]``); ``calibrate`` recomputes the
paper preset's volume and CG. Progress and information go to stderr, results to
stdout; ``steady``, ``vehicle`` and ``trim`` take ``--json`` (one JSON object on
stdout), the other commands write files.

Exit status: 0 on success, 2 for an invalid configuration or command line, 1 when
the computation fails (no convergence, slack cable, an output that cannot be
written). Errors are printed as ``towjax: error: <message>``, without a traceback.

The package only parses, calls the library and formats: the physics lives in the
library (:mod:`towjax.config`, :func:`towjax.steady_state`, :func:`towjax.simulate`,
:mod:`towjax.postprocess`, :mod:`towjax.plotting`) and the design studies in
:mod:`tuning`. One module per command group, each registering its subcommands
(``add_parsers``): :mod:`towjax.cli.tow` (steady, run, paper),
:mod:`towjax.cli.vehicle` (vehicle, trim, controller-surface),
:mod:`towjax.cli.montecarlo`, :mod:`towjax.cli.tune`, :mod:`towjax.cli.tools` (cache,
bem, calibrate); :mod:`towjax.cli.common` holds what they share.
"""

import argparse
import os
import sys
import warnings
from collections.abc import Sequence

import towjax
from towjax import _executables
from towjax.cli import montecarlo, tools, tow, tune, vehicle
from towjax.cli.common import CREATED, PROG, error
from towjax.errors import ConfigError, TowjaxError

__all__ = ["build_parser", "console", "controller_surface_main", "main"]

#: The command groups, in the order of ``towjax --help``.
COMMAND_GROUPS = (tow, vehicle, montecarlo, tools, tune)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``towjax`` command."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="towjax: towed-cable simulator (steady tow and time runs).")
    parser.add_argument("--version", action="version", version=f"{PROG} {towjax.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for group in COMMAND_GROUPS:
        group.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``towjax`` command; returns the exit status.

    Args:
        argv: arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():  # a library warning: one line "towjax: warning: ..."
            warnings.showwarning = _show_warning
            return _run_command(args)
    except (ConfigError, FileNotFoundError) as exc:
        error(exc)
        return 2
    except (TowjaxError, OSError) as exc:
        error(exc)
        return 1
    except KeyboardInterrupt as exc:
        sys.stderr.write(f"\n{PROG}: interrupted" + (f" ({exc})" if str(exc) else "") + "\n")
        return 130


def console() -> None:
    """The console script ``towjax``: :func:`main` and exit with its status. A program
    still compiling in the background that the command no longer needs (it failed or
    was interrupted before the run it was compiled for) is not waited for."""
    code = main()
    if _executables.pending():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # a thread inside XLA's compiler would hold the exit until it ends
    sys.exit(code)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    del category, filename, lineno, line
    (file or sys.stderr).write(f"{PROG}: warning: {message}\n")


def controller_surface_main(argv: Sequence[str] | None = None) -> int:
    """``towjax controller-surface`` with ``argv`` (options only); the exit status."""
    return main(["controller-surface", *(sys.argv[1:] if argv is None else argv)])


def _run_command(args: argparse.Namespace) -> int:
    """The command; a command that stops before it wrote anything (an error, Ctrl-C)
    leaves no empty output directory of its own behind."""
    CREATED.clear()
    try:
        return args.func(args)
    except BaseException:
        for out in reversed(CREATED):
            if out.is_dir() and not any(out.iterdir()):
                out.rmdir()
        raise
    finally:
        CREATED.clear()
