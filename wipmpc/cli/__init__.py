"""The ``wipmpc`` command line. Each command lives in its own module and registers on ``main``."""

from wipmpc.cli.main import main

__all__ = ["main"]
