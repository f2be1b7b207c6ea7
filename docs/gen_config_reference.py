"""Write ``docs/config-reference.md``: every configuration key, from the reader's tables.

    python docs/gen_config_reference.py            # rewrites docs/config-reference.md
    python docs/gen_config_reference.py --check    # exit 1 if it is out of date

The page is :func:`towjax.config_reference.markdown`; the key lists come from
:mod:`towjax.config` itself (the keys each table accepts).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from towjax.config_reference import markdown  # noqa: E402

OUT = Path(__file__).resolve().parent / "config-reference.md"


def main(argv: list[str]) -> int:
    text = markdown()
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text(encoding="utf-8") != text:
            print(f"{OUT} is out of date: run python docs/gen_config_reference.py",
                  file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
