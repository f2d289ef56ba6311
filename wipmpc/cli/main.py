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
    """The command group: one line on stderr and exit status 2 for every bad input, click's included."""

    def main(self, *args, **kwargs):
        kwargs["standalone_mode"] = False
        try:
            result = super().main(*args, **kwargs)
        except click.UsageError as e:
            cmd = e.ctx.command_path if e.ctx is not None else "wipmpc"
            message = " ".join(e.format_message().split())
            click.echo(f"wipmpc: error: {cmd}: {message} (see `{cmd} --help`)", err=True)
            sys.exit(2)
        except click.ClickException as e:
            click.echo(f"wipmpc: error: {' '.join(e.format_message().split())}", err=True)
            sys.exit(e.exit_code)
        except click.Abort:
            click.echo("wipmpc: interrupted", err=True)
            sys.exit(130)
        sys.exit(result if isinstance(result, int) else 0)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except WipmpcError as e:
            click.echo(f"wipmpc: error: {' '.join(str(e).split())}", err=True)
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
    main.add_command(_campaign.compare)
    main.add_command(_bench.bench)


_register()
