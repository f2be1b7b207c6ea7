"""Small helpers shared by the notebooks (not part of the towjax package).

The quick-mode flag itself (``TOWJAX_QUICK=1``, set by the test suite) is read
in each notebook's first code cell, the parameters cell, so that a reader sees it.
:func:`repo_root` finds the checkout the notebooks belong to: the validation
notebook reuses the independent reference solutions in ``tests/`` and the report
functions in ``benchmarks/``.
"""

import os
import sys
from pathlib import Path

#: A file that only the towjax checkout has.
_MARKER = Path("tests") / "reference_steady.py"


def repo_root(add_to_path: tuple[str, ...] = ()) -> Path:
    """The towjax checkout: ``TOWJAX_REPO`` if set, else the first of the working
    directory and its parents that holds ``tests/reference_steady.py``, else the
    folder above an editable install of towjax. Each of ``add_to_path`` (folders
    relative to the root, e.g. ``"tests"``) is put at the front of ``sys.path``.
    """
    candidates = []
    if os.environ.get("TOWJAX_REPO"):
        candidates.append(Path(os.environ["TOWJAX_REPO"]))
    cwd = Path.cwd().resolve()
    candidates += [cwd, *cwd.parents]
    try:
        import towjax

        candidates.append(Path(towjax.__file__).resolve().parents[1])
    except ImportError:
        pass
    for root in candidates:
        if (root / _MARKER).is_file():
            for sub in reversed(add_to_path):
                p = str(root / sub)
                if p not in sys.path:
                    sys.path.insert(0, p)
            return root
    raise FileNotFoundError(
        "the towjax checkout was not found (no tests/reference_steady.py above "
        f"{cwd}); run the notebook from the repository or set TOWJAX_REPO")
