"""``python -m towjax.cli``: the ``towjax`` command."""

from towjax.cli import console

console()
