"""Entry point: the command group, logging set-up and the one-line error policy.

Bad input never produces a traceback: every :class:`~wipmpc.errors.WipmpcError` becomes one line
on stderr and exit status 2.
"""

from __future__ import annotations

import logging
import sys

import click

from wipmpc.errors import WipmpcError


class _Group(click.Group):
    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except WipmpcError as e:
            click.echo(f"wipmpc: error: {e}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            click.echo("wipmpc: interrupted", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("-v", "--verbose", is_flag=True, help="Log debug messages.")
def main(verbose: bool) -> None:
    """wipmpc: whole-body IS-MPC for wheeled inverted pendulum robots with arms."""
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )


def _register() -> None:
    from wipmpc.cli import bench as _bench
    from wipmpc.cli import campaign as _campaign
    from wipmpc.cli import report as _report
    from wipmpc.cli import run as _run
    from wipmpc.cli import study as _study

    main.add_command(_run.run)
    main.add_command(_run.list_scenarios)
    main.add_command(_study.study)
    main.add_command(_report.report)
    main.add_command(_campaign.campaign)
    main.add_command(_bench.bench)


_register()
