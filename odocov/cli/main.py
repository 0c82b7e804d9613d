"""The ``odocov`` command group: one click group, one module per command.

Library errors (:class:`odocov.errors.OdocovError`) become one line on stderr and
exit code 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys
from typing import Any

import click

from odocov import __version__
from odocov.errors import OdocovError


class OdocovGroup(click.Group):
    """A group that turns OdocovError (and unreadable files) into exit code 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (OdocovError, OSError) as err:
            if ctx.meta.get("odocov.debug"):
                raise
            if isinstance(err, OSError) and not isinstance(err, OdocovError):
                where = f"{err.filename}: " if err.filename else ""
                message = f"{where}{err.strerror or err}"
            else:
                message = str(err)
            click.echo(f"odocov: error: {message}", err=True)
            ctx.exit(2)


@click.group(cls=OdocovGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="odocov")
@click.option("--debug", is_flag=True, help="Show the full traceback on errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """How far to trust wheel odometry.

    Replays the covariance propagation of De Cecco, Baglivo & Angrilli (IEEE TIM
    2007) on recorded logs and checks it against a reference system. Exit codes:
    0 success / verification passed, 1 verification failed, 2 bad usage or input.
    """
    ctx.meta["odocov.debug"] = debug


def _register() -> None:
    from odocov.cli import info, replay, simulate, verify

    for command in (replay.replay, verify.verify, simulate.simulate, info.info):
        cli.add_command(command)


_register()


def main() -> None:
    """Console entry point."""
    sys.exit(cli.main(standalone_mode=True))
