"""The ``odocov`` command group: one click group, one module per command.

Whatever goes wrong ends as one line on stderr and an exit code, never a traceback
(``--debug`` shows it instead):

- an :class:`odocov.errors.OdocovError` (bad input, bad usage) or an unreadable file:
  exit code 2;
- an unexpected error: one line asking for a report, exit code 2 (1 is kept for
  "verification failed");
- SIGINT (Ctrl-C): exit code 130; SIGTERM (what CI cancellation and ``timeout``
  send): exit code 143. Worker processes are stopped and temporary files removed on
  the way out (the signal is turned into an exception here, so every ``finally``
  runs);
- standard output closed early (``odocov verify ... | head``): exit code 141, quietly.

Python warnings are printed as one line each (``odocov: warning: ...``). The commands
are imported when they are run, so ``odocov --help`` loads none of them.
"""

from __future__ import annotations

import _thread
import contextlib
import importlib
import io
import os
import signal
import sys
import warnings
from types import FrameType
from typing import Any, TextIO

import click

from odocov import __version__
from odocov.errors import OdocovError

#: The commands: name -> (module, the one-line help ``odocov --help`` shows). The line
#: is the first line of the command's docstring (a test keeps them equal), kept here so
#: that listing the commands does not import them.
COMMANDS = {
    "calibrate": (
        "odocov.cli.calibrate",
        "Fit the model uncertainty and the wheel radii and wheelbase to runs with reference fixes.",
    ),
    "info": ("odocov.cli.info", "Show the topics of LOG and which ones odocov would read."),
    "montecarlo": (
        "odocov.cli.montecarlo",
        "Compare the propagated covariance of LOG with Monte Carlo runs of its counts.",
    ),
    "replay": (
        "odocov.cli.replay",
        "Propagate LOG and report the endpoint pose and its uncertainty.",
    ),
    "simulate": ("odocov.cli.simulate", "Simulate runs with known truth and write them to OUT."),
    "verify": (
        "odocov.cli.verify",
        "Check the uncertainty of LOG... against their reference fixes.",
    ),
}

#: Exit codes besides 0 (success), 1 (verification failed) and 2 (bad usage or input).
EXIT_INTERRUPTED = 130  # 128 + SIGINT
EXIT_TERMINATED = 143  # 128 + SIGTERM
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE


class Terminated(BaseException):
    """SIGTERM arrived (raised by the handler :func:`main` installs)."""


def _say(text: str) -> None:
    """One line on stderr, unless stderr is gone too."""
    from odocov.report.text import printable  # a file name's bytes that are not UTF-8

    with contextlib.suppress(OSError, ValueError):
        click.echo(printable(f"odocov: {text}"), err=True)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that flushing it at exit raises nothing more."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


class OdocovGroup(click.Group):
    """The command group: lazy commands, and every error turned into one line and a code."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module = importlib.import_module(COMMANDS[cmd_name][0])
        command: click.Command = getattr(module, cmd_name)
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The command list of ``odocov --help``, from :data:`COMMANDS` (nothing imported)."""
        rows = [(name, help_line) for name, (_, help_line) in sorted(COMMANDS.items())]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except KeyboardInterrupt:
            _say("interrupted")
            ctx.exit(EXIT_INTERRUPTED)
        except Terminated:
            _say("terminated (SIGTERM)")
            ctx.exit(EXIT_TERMINATED)
        except BrokenPipeError:
            _quiet_stdout()
            ctx.exit(EXIT_BROKEN_PIPE)
        except (OdocovError, OSError) as err:
            if ctx.meta.get("odocov.debug"):
                raise
            if isinstance(err, OSError) and not isinstance(err, OdocovError):
                where = f"{err.filename}: " if err.filename else ""
                message = f"{where}{err.strerror or err}"
            else:
                message = str(err)
            _say(f"error: {' '.join(message.split())}")
            ctx.exit(2)
        except MemoryError:
            if ctx.meta.get("odocov.debug"):
                raise
            _say("error: out of memory (a log or a setting too large for this machine?)")
            ctx.exit(2)
        except Exception as err:
            if ctx.meta.get("odocov.debug"):
                raise
            text = " ".join(str(err).split())
            _say(
                f"internal error: {type(err).__name__}: {text} (rerun with --debug for the"
                " traceback, and please report it)"
            )
            ctx.exit(2)


@click.group(cls=OdocovGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="odocov")
@click.option("--debug", is_flag=True, help="Show the full traceback on errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """How far to trust wheel odometry.

    Replays the covariance propagation of De Cecco, Baglivo & Angrilli (IEEE TIM
    2007) on recorded logs and checks it against a reference system. Exit codes:
    0 success / verification passed, 1 verification failed, 2 bad usage or input,
    130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
    """
    ctx.meta["odocov.debug"] = debug


def _terminate(_signum: int, _frame: FrameType | None) -> None:
    raise Terminated


def _unraisable(hook: Any) -> None:
    """``sys.unraisablehook``: a signal's exception that Python had to swallow is sent again.

    A signal's handler runs wherever the interpreter is, also inside a finalizer (a
    generator closed by the garbage collector, a weakref callback), where an exception
    cannot propagate: Python prints "Exception ignored" and goes on, and the command
    would run to its end. The signal is sent again from another thread, so that it
    arrives once this hook and the finalizer are done (sent from here it would be
    handled here, and swallowed again).
    """
    again = {Terminated: signal.SIGTERM, KeyboardInterrupt: signal.SIGINT}
    for kind, signum in again.items():
        if isinstance(hook.exc_value, kind):
            _thread.start_new_thread(os.kill, (os.getpid(), signum))  # nothing to wait for
            return
    sys.__unraisablehook__(hook)


def install_signal_handlers() -> None:
    """SIGTERM as :class:`Terminated` (Ctrl-C is KeyboardInterrupt already), and neither
    lost inside a finalizer (:func:`_unraisable`)."""
    signal.signal(signal.SIGTERM, _terminate)
    sys.unraisablehook = _unraisable


def _one_line_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """``warnings.showwarning`` for the command line: the message on one line."""
    _say(f"warning: {' '.join(str(message).split())}")


def main() -> None:
    """Console entry point: signals become exceptions, warnings one line each."""
    install_signal_handlers()
    warnings.showwarning = _one_line_warning
    if isinstance(sys.stdout, io.TextIOWrapper):  # a file name's bytes printed as they are
        sys.stdout.reconfigure(errors="surrogateescape")
    try:
        cli.main(standalone_mode=True)
    except KeyboardInterrupt:  # before a command was running (click's own handling aside)
        sys.exit(EXIT_INTERRUPTED)
    except Terminated:
        sys.exit(EXIT_TERMINATED)
