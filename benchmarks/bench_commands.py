"""Wall time of whole ``towjax`` commands, cold and cached, side by side with another
checkout (docs/performance.md).

Each command runs in a fresh interpreter, as a user runs it (``python -m towjax.cli``
from a neutral directory, the tree on ``PYTHONPATH``), the trees alternating within each
round so that both see the same state of the machine:

- ``cold``: with the compilation cache off (``TOWJAX_CACHE_DIR=off``): every program
  compiled;
- ``cached``: with a cache directory of its own per tree, filled by one unmeasured run
  first: what a second identical command costs.

Commands (``--cases``): ``steady-sphere`` (``towjax steady examples/sphere_tow.toml``),
``steady-paper`` (``towjax steady examples/paper.toml``), ``run-sphere`` (``towjax run
examples/sphere_tow.toml``, its 400 s run), ``paper`` (``towjax paper``), ``trim``
(``towjax trim examples/paper.toml --depth 240 --guess-deg 5 0``), ``montecarlo``
(``towjax montecarlo examples/paper.toml --n 32``). The examples are this checkout's.
Prints a table (best and all times per tree) and writes ``benchmarks/results/
commands.json`` (or ``--json PATH``). Timings on a 2-core machine are distorted several
times by anything else running: run it on an idle machine.

    python benchmarks/bench_commands.py [--baseline DIR] [--cases paper steady-sphere]
        [--modes cold cached] [--repeat 3] [--json PATH]
"""

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

#: name -> (arguments of ``towjax``; ``{out}`` is replaced by a fresh output directory)
CASES = {
    "steady-sphere": ["steady", str(EXAMPLES / "sphere_tow.toml")],
    "steady-paper": ["steady", str(EXAMPLES / "paper.toml")],
    "run-sphere": ["run", str(EXAMPLES / "sphere_tow.toml"), "--out", "{out}", "--no-progress"],
    "paper": ["paper", "--out", "{out}", "--no-progress"],
    "trim": ["trim", str(EXAMPLES / "paper.toml"), "--depth", "240", "--guess-deg", "5", "0"],
    "montecarlo": ["montecarlo", str(EXAMPLES / "paper.toml"), "--n", "32", "--out", "{out}",
                   "--no-progress"],
}


def _commit(tree: Path) -> str:
    p = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                       capture_output=True, text=True)
    return p.stdout.strip() or "?"


def _reported(out: Path) -> dict:
    """The command's own timings (``compile_s``, ``run_s``, ``wall_s``: the numbers
    ending in ``_s`` at the top of the ``summary.json`` it wrote, or in its ``run``
    entry, as the Monte Carlo writes them), if it wrote one."""
    path = out / "summary.json"
    if not path.is_file():
        return {}
    summary = json.loads(path.read_text())
    run = summary.get("run")
    found = {**(run if isinstance(run, dict) else {}), **summary}
    return {k: v for k, v in found.items() if k.endswith("_s") and isinstance(v, float)}


def _once(tree: Path, case: str, cache: str, scratch: Path) -> tuple[float, dict]:
    """Seconds of one command in a fresh interpreter and the timings it reported
    (raises if it fails)."""
    out = Path(tempfile.mkdtemp(dir=scratch))
    shutil.rmtree(out)  # the command creates it
    args = [a.replace("{out}", str(out)) for a in CASES[case]]
    env = {**os.environ, "PYTHONPATH": str(tree), "TOWJAX_CACHE_DIR": cache}
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "towjax.cli", *args], cwd=scratch, env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{case} in {tree} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    reported = _reported(out)
    shutil.rmtree(out, ignore_errors=True)
    return wall, reported


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="another checkout, timed alternately")
    ap.add_argument("--cases", nargs="+", default=["steady-sphere", "steady-paper", "paper"],
                    choices=sorted(CASES))
    ap.add_argument("--modes", nargs="+", default=["cold", "cached"], choices=["cold", "cached"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" /
                    "commands.json")
    a = ap.parse_args(argv)
    trees = {"this": ROOT} | ({"baseline": a.baseline.resolve()} if a.baseline else {})
    scratch = Path(tempfile.mkdtemp(prefix="towjax-bench-commands-"))
    caches = {name: str(scratch / f"cache-{name}") for name in trees}
    results: dict = {}
    reports: dict = {}  # the commands' own timings (summary.json), where they write one
    try:
        for mode in a.modes:
            for case in a.cases:
                if mode == "cached":  # fill each tree's cache first (not measured)
                    for name, tree in trees.items():
                        _once(tree, case, caches[name], scratch)
                times: dict = {name: [] for name in trees}
                own: dict = {name: [] for name in trees}
                for _ in range(a.repeat):
                    for name, tree in trees.items():
                        cache = "off" if mode == "cold" else caches[name]
                        wall, reported = _once(tree, case, cache, scratch)
                        times[name].append(wall)
                        own[name].append(reported)
                results.setdefault(mode, {})[case] = times
                if any(own.values()):
                    reports.setdefault(mode, {})[case] = own
                row = "  ".join(f"{name} {min(t):6.2f} s ({' / '.join(f'{x:.1f}' for x in t)})"
                                for name, t in times.items())
                print(f"{mode:6s} {case:14s} {row}", flush=True)
                for key in ("compile_s", "run_s"):  # what the commands reported
                    if all(key in r for v in own.values() for r in v):
                        row = "  ".join(f"{name} {min(r[key] for r in v):6.2f} s ("
                                        + " / ".join(f"{r[key]:.1f}" for r in v) + ")"
                                        for name, v in own.items())
                        print(f"{'':6s}   {key:11s}  {row}", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    doc = {"commits": {name: _commit(tree) for name, tree in trees.items()},
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
           "date": time.strftime("%Y-%m-%d %H:%M"), "repeat": a.repeat,
           "wall_s": results, "reported": reports,
           "best_s": {m: {c: {n: min(t) for n, t in v.items()} for c, v in r.items()}
                      for m, r in results.items()}}
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
