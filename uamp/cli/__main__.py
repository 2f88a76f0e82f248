"""``python -m uamp.cli``: the same as the ``uamp`` command."""

from uamp.cli import app

app()
