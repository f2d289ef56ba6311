"""The ``study`` command group with the horizon study (the lead merges it with ``study push``)."""

from __future__ import annotations

import click

from wipmpc.cli.horizon import horizon


@click.group()
def study() -> None:
    """Studies: families of runs that measure one claim of the paper."""


study.add_command(horizon)
