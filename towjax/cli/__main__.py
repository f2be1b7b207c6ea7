"""``python -m towjax.cli``: the ``towjax`` command."""

import sys

from towjax.cli import main

sys.exit(main())
