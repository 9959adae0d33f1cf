"""``python -m certify.cli``: the ``certify`` command."""

from certify.cli import run

run()
