"""The notebooks in ``notebooks/``: each runs in quick mode, and none is committed with outputs.

Every ``notebooks/*.ipynb`` is picked up (so notebooks added later are tested too).
Execution uses nbclient with the ``python3`` kernel in a temporary copy of
``notebooks/`` (nothing is written into the checkout), with ``TOWJAX_QUICK=1`` and
``MPLBACKEND=Agg`` in the kernel's environment. JAX's persistent compilation cache
is kept in pytest's cache folder (``.pytest_cache/``, git-ignored;
``TOWJAX_NOTEBOOK_JAX_CACHE`` overrides it, ``none`` disables it), which makes
reruns several times faster; most of a cold run is compilation.
"""

import json
import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: Per cell. The longest quick-mode cell is notebook 05's robust tuning (a batched
#: whole-run gradient: ~11 min to compile and run on 2 cores while another test file
#: runs on the other core, 2026-12-17); nbclient's default of 600 s stopped it.
CELL_TIMEOUT_S = 1500


#: Notebooks whose quick mode takes a minute or more on 2 cores (03-05 compile
#: whole-run gradients or batches; 02 repeats the validation studies that
#: test_steady/test_waves already check; 01 the paper scenario that test_closed_loop
#: checks): marked slow, so the default suite stays within its budget (measured 8 min
#: 51 s on 2 idle cores with 01 in it); ``.ci/run --slow`` executes them after it
#: (``-m slow``).
SLOW_NOTEBOOKS = {"01_reproduce_paper.ipynb", "02_validation.ipynb", "03_gain_tuning.ipynb",
                  "04_wing_codesign.ipynb", "05_monte_carlo_currents.ipynb"}


def _ids(paths):
    return [p.name for p in paths]


def _runs(paths):
    return [pytest.param(p, id=p.name, marks=[pytest.mark.slow] if p.name in SLOW_NOTEBOOKS
                         else []) for p in paths]


def _jax_cache(request) -> str | None:
    value = os.environ.get("TOWJAX_NOTEBOOK_JAX_CACHE")
    if value:
        return None if value.lower() == "none" else value
    cache = getattr(request.config, "cache", None)
    return str(cache.mkdir("towjax-notebook-jax-cache")) if cache is not None else None


@pytest.mark.notebook
@pytest.mark.parametrize("path", _runs(NOTEBOOKS))
def test_notebook_runs_in_quick_mode(path, tmp_path, request):
    import nbformat
    from nbclient import NotebookClient

    work = tmp_path / "notebooks"
    shutil.copytree(NOTEBOOK_DIR, work, ignore=shutil.ignore_patterns(
        ".ipynb_checkpoints", "__pycache__"))
    nb = nbformat.read(work / path.name, as_version=4)
    env = dict(os.environ, TOWJAX_QUICK="1", MPLBACKEND="Agg", TOWJAX_REPO=str(ROOT),
               PYTHONDONTWRITEBYTECODE="1")
    cache = _jax_cache(request)
    if cache is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = cache
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}})
    client.execute(env=env)  # raises CellExecutionError naming the failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_notebook_is_stored_without_outputs(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    assert nb.get("nbformat") == 4, "store notebooks as nbformat 4"
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, (f"cells {dirty} of {path.name} have outputs or execution counts: "
                       f"clear them (e.g. jupyter nbconvert --clear-output --inplace "
                       f"{path.relative_to(ROOT)})")
    assert code and "TOWJAX_QUICK" in "".join(code[0]["source"]), (
        f"{path.name}: the first code cell (the parameters cell) must read TOWJAX_QUICK")


def test_notebooks_are_found():
    assert {"01_reproduce_paper.ipynb", "02_validation.ipynb"} <= {p.name for p in NOTEBOOKS}
