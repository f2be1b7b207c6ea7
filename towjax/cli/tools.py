"""``towjax cache``, ``towjax bem`` and ``towjax calibrate``: the compilation cache, the
panel-method added mass of the paper vehicle, and the paper preset's calibration."""

import argparse
import json

import towjax
from towjax import _cache, _executables, bem
from towjax.bem import DEFAULT_RESOLUTION
from towjax.calibration import RANGES, calibrate_paper_preset
from towjax.cli.common import info
from towjax.config import MAX_SEGMENTS
from towjax.errors import ConfigError, TowjaxError


def cmd_cache(args: argparse.Namespace) -> int:
    """``towjax cache [--clear]``."""
    where = towjax.compilation_cache_dir
    if where is None:
        print("compilation cache: off (TOWJAX_CACHE_DIR=off)")
        return 0
    if args.clear:
        print(f"removed {_cache.clear(where)} files from {where}")
        return 0
    n, size = _cache.cache_size(where)
    kept, kept_size = _cache.cache_size(where / _executables.SUBDIR)
    print(f"compilation cache: {where}\n  {n} entries, {size / 2**20:.1f} MiB"
          f"\n  of which {kept} loaded without tracing ({_executables.SUBDIR}/, "
          f"{kept_size / 2**20:.1f} MiB)")
    return 0


def cmd_bem(args: argparse.Namespace) -> int:
    """``towjax bem [--out FILE] [--resolution N]``: BEM against strip theory, cached."""
    if args.resolution < 4:
        raise ConfigError("--resolution", args.resolution, "must be an integer >= 4")
    try:
        text = bem.paper_vehicle_table(args.out, args.resolution)
    except ImportError as exc:  # the optional extra is missing: say how to install it
        raise ConfigError("towjax bem", "capytaine", str(exc)) from None
    print(text)
    info(f"wrote {args.out}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``towjax calibrate [--segments N]``: the paper preset's displaced volume and CG."""
    if not 2 <= args.segments <= MAX_SEGMENTS:
        raise ConfigError("--segments", args.segments,
                          f"must be an integer from 2 to {MAX_SEGMENTS}")
    info(f"calibrating the paper preset ({args.segments} segments) ...")
    result = calibrate_paper_preset(args.segments)
    print(json.dumps(result, indent=2))
    if not result["in_range"]:
        raise TowjaxError(f"calibrated values outside the plausible ranges {RANGES}")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``cache``, ``bem`` and ``calibrate`` on the ``towjax`` subparsers."""
    p = sub.add_parser("cache", help="where compiled programs are kept; clear them",
                       description="Print the persistent compilation cache's directory, "
                       "its entries and size (TOWJAX_CACHE_DIR chooses it, "
                       "TOWJAX_CACHE_DIR=off disables it); --clear deletes the entries.")
    p.add_argument("--clear", action="store_true", help="delete the cached programs")
    p.set_defaults(func=cmd_cache)

    p = sub.add_parser("bem", help="panel-method added mass of the paper vehicle (towjax[bem])",
                       description="Solve the paper vehicle's 6x6 added-mass matrix with the "
                       "Capytaine panel method (unbounded sea water), print it against strip "
                       "theory and cache it as .npz for body.added_mass_file.")
    p.add_argument("--out", default="paper_vehicle_added_mass.npz", metavar="FILE",
                   help="cache file to write (.npz; default: %(default)s)")
    p.add_argument("--resolution", type=int, default=DEFAULT_RESOLUTION, metavar="N",
                   help="panels around the hull circumference (default: %(default)s)")
    p.set_defaults(func=cmd_bem)

    p = sub.add_parser("calibrate", help="recompute the paper preset's volume and CG",
                       description="Newton on the steady equations for the displaced volume "
                       "and CG x of the paper vehicle that give depth 253.6 m and zero pitch "
                       "at 3.14 m/s (docs/model.md); prints them as JSON.")
    p.add_argument("--segments", type=int, default=100, metavar="N",
                   help="cable segments (default 100)")
    p.set_defaults(func=cmd_calibrate)
