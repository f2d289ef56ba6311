"""``python -m wipmpc`` is the ``wipmpc`` command."""

from wipmpc.cli import main

main()
