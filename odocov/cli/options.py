"""Option decorators shared by the commands, and the few helpers every command uses.

A flag's value is parsed where the flag is declared (a callback turns ``--method``
into a :class:`~odocov.propagation.Method`, ``--start 1,2,0.5`` into a pose, the
topic flags into :class:`~odocov.io.ReadOptions`), so that a command's body only
calls the library and renders. A value that cannot be parsed is one line on stderr
and exit code 2, like every other odocov error.
"""

from __future__ import annotations

import contextlib
import enum
import functools
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from odocov.io.options import CountsMode, ReadOptions, TimeSource
from odocov.log import DEFAULT_MAX_WHEEL_SPEED_MPS
from odocov.montecarlo.endpoint import Sampled
from odocov.params import DEFAULT_EFFECTS, EffectName
from odocov.propagation import Integration, Method

F = TypeVar("F", bound=Callable[..., Any])

Pose = tuple[float, float, float]


class FlagValueError(click.BadParameter):
    """A flag's value that cannot be parsed; shown as one line, as every odocov error."""

    def show(self, file: Any = None) -> None:
        """``odocov: error: --flag: what is wrong`` on stderr (exit code 2)."""
        flag = max(self.param.opts, key=len) if self.param is not None else "value"
        click.echo(f"odocov: error: {flag}: {self.message}", err=True)


def _one_line(
    convert: Callable[[Any, click.Parameter | None, click.Context | None], Any],
    value: Any,
    param: click.Parameter | None,
    ctx: click.Context | None,
) -> Any:
    """``convert(value, param, ctx)``, its error one line as every odocov error (not usage)."""
    try:
        return convert(value, param, ctx)
    except FlagValueError:
        raise
    except click.BadParameter as err:
        raise FlagValueError(err.message, ctx=ctx, param=param) from None


class IntRange(click.IntRange):
    """``click.IntRange`` with a one-line error."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        return _one_line(super().convert, value, param, ctx)


class FloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN and infinity (which pass click's bounds)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = _one_line(super().convert, value, param, ctx)
        if not math.isfinite(number):
            raise FlagValueError(f"{value!r} is not a finite number", ctx=ctx, param=param)
        return number


def enum_choice(enum_type: type[enum.Enum]) -> click.Choice[str]:
    """A click choice built from an Enum's values."""
    return click.Choice([m.value for m in enum_type])


def enum_option(flag: str, name: str, default: enum.Enum, help: str) -> Callable[[F], F]:
    """A flag choosing one of an Enum's values, handed to the command as the Enum member."""
    enum_type = type(default)

    def to_enum(_ctx: click.Context, _param: click.Parameter, value: str) -> enum.Enum:
        return enum_type(value)

    return click.option(
        flag,
        name,
        type=enum_choice(enum_type),
        default=default.value,
        show_default=True,
        callback=to_enum,
        help=help,
    )


def file_option(flag: str, name: str, help: str) -> Callable[[F], F]:
    """A flag naming an output file."""
    return click.option(flag, name, type=click.Path(dir_okay=False, path_type=Path), help=help)


def dir_option(flag: str, name: str, help: str) -> Callable[[F], F]:
    """A flag naming an output directory."""
    return click.option(flag, name, type=click.Path(file_okay=False, path_type=Path), help=help)


def probability_option(flag: str, default: float, help: str) -> Callable[[F], F]:
    """A flag taking a probability strictly between 0 and 1 (NaN refused)."""
    return click.option(
        flag,
        type=FloatRange(0.0, 1.0, min_open=True, max_open=True),
        default=default,
        show_default=True,
        help=help,
    )


def parse_pose(_ctx: click.Context, _param: click.Parameter, value: str | None) -> Pose | None:
    """Callback: ``x,y,theta`` (m, m, rad) into a pose, None when the flag is absent.

    Raises:
        FlagValueError: not three finite numbers separated by commas.
    """
    if value is None:
        return None
    try:
        numbers = tuple(float(p) for p in value.split(","))
    except ValueError:
        numbers = ()
    if len(numbers) != 3 or not all(math.isfinite(v) for v in numbers):
        raise FlagValueError(f"{value!r} is not x,y,theta (three numbers: m, m, rad)")
    return numbers[0], numbers[1], numbers[2]


def parse_frames(
    _ctx: click.Context, _param: click.Parameter, value: str | None
) -> tuple[str, str] | None:
    """Callback: ``PARENT:CHILD`` (two TF frame names) into a pair, None when absent.

    Raises:
        FlagValueError: not two non-empty frame names separated by one colon.
    """
    if value is None:
        return None
    parts = [p.strip().lstrip("/") for p in value.split(":")]
    if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
        raise FlagValueError(f"{value!r} is not PARENT:CHILD (two different TF frame names)")
    return parts[0], parts[1]


#: --params P: the robot params file.
params_option = click.option(
    "--params",
    "params_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Robot params file (TOML, see README).",
)

#: --method exact|paper|sigma, handed to the command as a Method.
method_option = enum_option(
    "--method",
    "method",
    Method.EXACT,
    "exact: first order with constant parameter errors; paper: the seed's eq. 4-5;"
    " sigma: sigma points over the parameter errors (second-order mean and covariance).",
)


def _to_check_method(_ctx: click.Context, _param: click.Parameter, value: str) -> Method | Sampled:
    return Sampled(value) if value in {s.value for s in Sampled} else Method(value)


#: verify's --method: a propagation method, or montecarlo (the test from sampled runs).
check_method_option = click.option(
    "--method",
    "method",
    type=click.Choice([m.value for m in Method] + [s.value for s in Sampled]),
    default=Method.EXACT.value,
    show_default=True,
    callback=_to_check_method,
    help="exact: first order with constant parameter errors; paper: the seed's eq. 4-5;"
    " sigma: sigma points over the parameter errors; montecarlo: the test from --samples"
    " sampled runs (parameters, start pose and model noise drawn) and its p-value, no"
    " ellipse assumed.",
)


def _to_integration(
    _ctx: click.Context, _param: click.Parameter, value: str | None
) -> Integration | None:
    return None if value is None else Integration(value)


#: --integration euler|midpoint|arc, handed to the command as an Integration (None: the
#: method's default).
integration_option = click.option(
    "--integration",
    type=enum_choice(Integration),
    default=None,
    callback=_to_integration,
    help="How a control cycle's wheel travel becomes a pose increment: arc (the chord of the"
    " arc the wheels roll on), midpoint (RK2) or euler (the seed's eq. 1)."
    "  [default: arc; euler for --method paper]",
)


def parse_effects(
    _ctx: click.Context, _param: click.Parameter, value: str
) -> tuple[EffectName, ...]:
    """Callback: ``normal,thermal,load`` (any of them, in any order) into effects.

    Raises:
        FlagValueError: an empty list or a name that is not an effect.
    """
    names = [part.strip() for part in value.split(",")]
    known = ", ".join(e.value for e in EffectName)
    if not any(names):
        raise FlagValueError(f"{value!r} names no effect (use some of {known})")
    try:
        return tuple(dict.fromkeys(EffectName(name) for name in names))
    except ValueError:
        bad = next(n for n in names if n not in {e.value for e in EffectName})
        raise FlagValueError(f"{bad!r} is not an effect (use some of {known})") from None


#: --effects normal,thermal,load: what the parameters' uncertainty is made of.
effects_option = click.option(
    "--effects",
    metavar="EFFECTS",
    default=",".join(e.value for e in DEFAULT_EFFECTS),
    show_default=True,
    callback=parse_effects,
    help="Parameter errors a run sees, comma-separated: normal (the declared C_p), thermal"
    " and load (the params file's [thermal] / [load]: one uniform change moving the"
    " parameters together; the propagation takes their covariance as a correlated C_p).",
)

#: --confidence P: probability of the ellipses.
confidence_option = probability_option(
    "--confidence", 0.95, "Probability p of the ellipses: inside when d2 <= chi2_2(p)."
)

#: --alpha A: significance of the set's tests.
alpha_option = probability_option(
    "--alpha", 0.05, "Significance level of the binomial test and of the ANEES bounds."
)

#: --json PATH (``-``: standard output, which then carries the JSON alone).
json_option = click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
    help="Write the result as JSON to this file (- for standard output).",
)

#: --force: allow overwriting outputs.
force_option = click.option(
    "--force", is_flag=True, help="Overwrite output files that already exist."
)

#: The topic flags of :func:`log_options`: (flag, ReadOptions field, help).
_TOPIC_FLAGS = (
    ("--encoder-topic", "encoder_topic", "JointState or custom encoder message topic."),
    ("--left-topic", "left_topic", "Left-wheel tick topic (integer, or --left-field of it)."),
    ("--right-topic", "right_topic", "Right-wheel tick topic (integer, or --right-field)."),
    ("--reference-topic", "reference_topic", "Reference fix topic (poses, NavSatFix, TF)."),
    ("--odometry-topic", "odometry_topic", "nav_msgs/Odometry topic when the log has no counts."),
    ("--left-joint", "left_joint", "JointState name of the left wheel joint."),
    ("--right-joint", "right_joint", "JointState name of the right wheel joint."),
    ("--left-field", "left_field", "Dotted field of the left count in a custom message."),
    ("--right-field", "right_field", "Dotted field of the right count in a custom message."),
)


def log_options(command: F) -> F:
    """The flags shared by every command that reads a log, handed over as ``read_options``.

    The command receives one keyword argument ``read_options``, a
    :class:`~odocov.io.ReadOptions` built from the topic, time and counter flags.
    """

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        kwargs["read_options"] = ReadOptions(
            counter_bits=kwargs.pop("counter_bits"),
            reference_frame=kwargs.pop("reference_frame"),
            counts=kwargs.pop("counts_mode"),
            time=kwargs.pop("time_source"),
            max_wheel_speed_mps=kwargs.pop("max_wheel_speed"),
            **{name: kwargs.pop(name) for _, name, _ in _TOPIC_FLAGS},
        )
        return command(*args, **kwargs)

    decorators = [click.option(flag, name, help=text) for flag, name, text in _TOPIC_FLAGS]
    decorators += [
        click.option(
            "--reference-frame",
            "reference_frame",
            metavar="PARENT:CHILD",
            callback=parse_frames,
            help="Reference fixes from TF: the pose of CHILD in PARENT (tf2_msgs/TFMessage).",
        ),
        enum_option(
            "--time",
            "time_source",
            TimeSource.LOG,
            "Time stamps: log (recording) time or message header stamps.",
        ),
        click.option(
            "--counter-bits",
            type=IntRange(2, 64),
            help="Encoder counters wrap at 2**N (e.g. 16, 32).",
        ),
        click.option(
            "--counts",
            "counts_mode",
            type=enum_choice(CountsMode),
            callback=lambda _ctx, _param, value: None if value is None else CountsMode(value),
            help="Encoder values (CSV, tick topics, count fields): cumulative counter readings (the"
            " default) or ticks per sample; saying cumulative also rules out the guess that they"
            " are ticks.",
        ),
        click.option(
            "--max-wheel-speed",
            "max_wheel_speed",
            type=click.FloatRange(min=0.0, min_open=True),
            default=DEFAULT_MAX_WHEEL_SPEED_MPS,
            show_default=True,
            help="Fastest a wheel rim moves [m/s]: a step beyond it is an error that says"
            " what it looks like (a glitch, a wrapped counter, the wrong --counts).",
        ),
    ]
    decorated: Callable[..., Any] = wrapper
    for decorate in reversed(decorators):
        decorated = decorate(decorated)
    return cast(F, decorated)


def _set_debug(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if value:
        ctx.meta["odocov.debug"] = True


#: --debug on a command (same as ``odocov --debug COMMAND``).
debug_option = click.option(
    "--debug",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_set_debug,
    help="Show the full traceback on errors.",
)


def debugging() -> bool:
    """Whether ``--debug`` was given (to the group or to the command)."""
    return bool(click.get_current_context().meta.get("odocov.debug"))


@contextlib.contextmanager
def progress_bar(label: str) -> Iterator[Callable[[int, int], None]]:
    """An ``on_progress(done, total)`` callback drawing a bar on stderr.

    The bar is drawn only when stderr is a terminal and there is more than one item;
    otherwise the callback does nothing.
    """
    with contextlib.ExitStack() as stack:
        bar: Any = None

        def update(done: int, total: int) -> None:
            nonlocal bar
            if bar is None:
                if total <= 1 or not sys.stderr.isatty():
                    return
                bar = stack.enter_context(
                    click.progressbar(length=total, label=label, file=sys.stderr)
                )
            bar.update(done - bar.pos)

        yield update
