"""Option decorators shared by the commands, and the few helpers every command uses.

A flag's value is parsed where the flag is declared (a callback turns ``--method``
into a :class:`~odocov.propagation.Method`, ``--start 1,2,90deg`` into a pose, the
start flags into a :class:`~odocov.replay.StartSpec`, the topic flags into
:class:`~odocov.io.ReadOptions`), so that a command's body only calls the library and
renders. A value that cannot be parsed is one line on stderr and exit code 2, like
every other odocov error; a value that parses but looks like a slip (an angle of 90
without a unit, taken as 90 rad) becomes a note of the report (:func:`flag_notes`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import math
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from odocov.errors import StartError
from odocov.io.options import CountsMode, ReadOptions, TimeSource
from odocov.log import DEFAULT_MAX_WHEEL_SPEED_MPS
from odocov.montecarlo.endpoint import Sampled
from odocov.params import DEFAULT_EFFECTS, EffectName
from odocov.propagation import DEFAULT_METHOD, Integration, Method
from odocov.replay import StartFrom, StartSpec
from odocov.report.files import OutputPlan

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


def optional_enum_option(
    flag: str, name: str, enum_type: type[enum.Enum], help: str
) -> Callable[[F], F]:
    """A flag choosing one of an Enum's values, handed over as the member; None when absent."""

    def to_enum(_ctx: click.Context, _param: click.Parameter, value: str | None) -> Any:
        return None if value is None else enum_type(value)

    return click.option(flag, name, type=enum_choice(enum_type), callback=to_enum, help=help)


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


#: Where option callbacks leave their notes in the click context.
_NOTES_KEY = "odocov.flag_notes"

#: Angle units a flag accepts after the number, in radians per unit.
_ANGLE_UNITS = {"deg": math.pi / 180.0, "°": math.pi / 180.0, "rad": 1.0}
#: Units of a variance of an angle, in rad² per unit.
_ANGLE_VARIANCE_UNITS = {
    "deg2": (math.pi / 180.0) ** 2, "deg^2": (math.pi / 180.0) ** 2,
    "rad2": 1.0, "rad^2": 1.0,
}  # fmt: skip


def _note(ctx: click.Context | None, note: str) -> None:
    if ctx is not None:
        ctx.meta.setdefault(_NOTES_KEY, []).append(note)


def flag_notes() -> list[str]:
    """The notes the option callbacks of the running command left (e.g. an angle that
    looks like degrees but was given without a unit)."""
    return list(click.get_current_context().meta.get(_NOTES_KEY, []))


def _number(text: str, units: Mapping[str, float]) -> tuple[float, str | None]:
    """A finite number with an optional unit suffix: (value times the unit, the unit).

    Raises:
        ValueError: not a finite number followed by one of ``units`` (or nothing).
    """
    text = text.strip()
    unit = next((u for u in units if text.lower().endswith(u)), None)
    number = float(text[: len(text) - len(unit)] if unit else text)
    if not math.isfinite(number):
        raise ValueError(f"{text!r} is not finite")
    return number * (units[unit] if unit else 1.0), unit


def _angle(ctx: click.Context | None, flag: str, text: str) -> float:
    """An angle [rad] from ``90deg``, ``90°``, ``1.57rad`` or ``1.57`` (rad); a note when a
    number without a unit is beyond 2 pi, where it looks like degrees."""
    value, unit = _number(text, _ANGLE_UNITS)
    if unit is None and abs(value) > 2.0 * math.pi:
        _note(
            ctx,
            f"{flag}: {text.strip()} taken as {value:g} rad ({value / (2.0 * math.pi):.3g} turns);"
            f" write {text.strip()}deg for degrees",
        )
    return value


def _three(value: str, last: Callable[[str], float], what: str) -> tuple[float, float, float]:
    """``a,b,c``: two plain numbers and a third read by ``last``.

    Raises:
        FlagValueError: not three such values separated by commas (``what`` says what was
            expected).
    """
    parts = value.split(",")
    try:
        if len(parts) != 3:
            raise ValueError(value)
        a, b = (_number(p, {})[0] for p in parts[:2])
        return a, b, last(parts[2])
    except ValueError:
        raise FlagValueError(f"{value!r} is not {what}") from None


def parse_pose(ctx: click.Context, _param: click.Parameter, value: str | None) -> Pose | None:
    """Callback: ``x,y,theta`` (m, m, rad; theta also as ``90deg``) into a pose, None when the
    flag is absent.

    Raises:
        FlagValueError: not three finite numbers separated by commas.
    """
    if value is None:
        return None
    return _three(
        value,
        lambda text: _angle(ctx, "--start", text),
        "x,y,theta (three numbers: m, m, rad, or theta in degrees as 90deg)",
    )


def parse_heading(ctx: click.Context, param: click.Parameter, value: str | None) -> float | None:
    """Callback: an angle (rad, or ``90deg``) into radians, None when the flag is absent.

    Raises:
        FlagValueError: not a finite number with an optional unit (deg, rad).
    """
    if value is None:
        return None
    flag = max(param.opts, key=len)
    try:
        return _angle(ctx, flag, value)
    except ValueError:
        raise FlagValueError(
            f"{value!r} is not an angle (a number in rad, or in degrees as 90deg)"
        ) from None


def parse_variances(
    _ctx: click.Context, _param: click.Parameter, value: str | None
) -> tuple[float, float, float] | None:
    """Callback: ``XX,YY,TT`` variances (m², m², rad²; TT also in deg² as ``4deg2``) into a
    triple, None when the flag is absent.

    Raises:
        FlagValueError: not three finite, non-negative numbers.
    """
    if value is None:
        return None
    what = "XX,YY,TT (three variances, not negative: m², m², rad², or TT in deg² as 4deg2)"
    variances = _three(value, lambda text: _number(text, _ANGLE_VARIANCE_UNITS)[0], what)
    if min(variances) < 0.0:
        raise FlagValueError(f"{value!r} is not {what}")
    return variances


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
    DEFAULT_METHOD,
    "exact: first order with constant parameter errors; paper: the recursion of De Cecco,"
    " Baglivo & Angrilli (IEEE TIM 2007), eq. 4-5;"
    " sigma: sigma points over the parameter errors (second-order mean and covariance).",
)


def _to_check_method(_ctx: click.Context, _param: click.Parameter, value: str) -> Method | Sampled:
    return Sampled(value) if value in {s.value for s in Sampled} else Method(value)


#: verify's --method: a propagation method, or montecarlo (the test from sampled runs).
check_method_option = click.option(
    "--method",
    "method",
    type=click.Choice([m.value for m in Method] + [s.value for s in Sampled]),
    default=DEFAULT_METHOD.value,
    show_default=True,
    callback=_to_check_method,
    help="exact: first order with constant parameter errors; paper: the paper's eq. 4-5;"
    " sigma: sigma points over the parameter errors; montecarlo: the test from --samples"
    " sampled runs (parameters, start pose and model noise drawn) and its p-value, no"
    " ellipse assumed.",
)


#: --integration euler|midpoint|arc, handed to the command as an Integration (None: the
#: method's default).
integration_option = optional_enum_option(
    "--integration",
    "integration",
    Integration,
    "How a control cycle's wheel travel becomes a pose increment: arc (the chord of the"
    " arc the wheels roll on), midpoint (RK2) or euler (the paper's eq. 1)."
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


def _decorated(command: F, wrapper: Callable[..., Any], options: list[Callable[[Any], Any]]) -> F:
    """``wrapper`` (of ``command``) with the click options, the first listed first in ``--help``."""
    decorated = wrapper
    for option in reversed(options):
        decorated = option(decorated)
    return cast(F, decorated)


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
        optional_enum_option(
            "--counts",
            "counts_mode",
            CountsMode,
            "Encoder values (CSV, tick topics, count fields): cumulative counter readings (the"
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
    return _decorated(command, wrapper, decorators)


def start_options(*, given: bool) -> Callable[[F], F]:
    """The start flags, handed to the command as one keyword argument ``start``, a
    :class:`~odocov.replay.StartSpec`.

    ``--start-heading`` and ``--start-cov`` for every command that starts runs at a
    reference fix; with ``given`` also ``--start`` and ``--start-from`` (replay).
    """

    def decorate(command: F) -> F:
        @functools.wraps(command)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            pose = kwargs.pop("start_pose", None)
            start_from = kwargs.pop("start_from", None)
            if start_from is StartFrom.GIVEN and pose is None:
                raise StartError("--start-from given needs the start pose: --start X,Y,THETA")
            kwargs["start"] = StartSpec(
                pose=pose,
                start_from=start_from,
                heading=kwargs.pop("start_heading"),
                variances=kwargs.pop("start_cov"),
            )
            return command(*args, **kwargs)

        decorators = []
        if given:
            decorators += [
                click.option(
                    "--start",
                    "start_pose",
                    metavar="X,Y,THETA",
                    callback=parse_pose,
                    help="Start pose (m, m, rad; THETA also in degrees, e.g. 90deg), at the first"
                    " encoder sample. Beside reference fixes, --start-from says which starts.",
                ),
                optional_enum_option(
                    "--start-from",
                    "start_from",
                    StartFrom,
                    "Which start a log with reference fixes takes when --start is given:"
                    " given (--start) or fix (the first reference fix).",
                ),
            ]
        decorators += [
            click.option(
                "--start-heading",
                "start_heading",
                metavar="THETA",
                callback=parse_heading,
                help="Start heading (rad, or e.g. 90deg) where the first reference fix does not"
                " know its own (GPS, t,x,y references).",
            ),
            click.option(
                "--start-cov",
                "start_cov",
                metavar="XX,YY,TT",
                callback=parse_variances,
                help="Variances (m², m², rad²; TT also as 4deg2) of the start axes no fix gives:"
                " a --start-heading, or every axis of a given or zero start.  [default: 0]",
            ),
        ]
        return _decorated(command, wrapper, decorators)

    return decorate


#: --no-reference: read no reference fixes (replay, montecarlo), see :func:`without_reference`.
no_reference_option = click.option(
    "--no-reference",
    is_flag=True,
    help="Read no reference fixes (neither the reference topic chosen without a flag nor"
    " fixes.csv): the run starts at --start, else at zero.",
)


def without_reference(options: ReadOptions, start: StartSpec) -> ReadOptions:
    """The reader settings of ``--no-reference``: no reference fixes read.

    Raises:
        StartError: ``--start-from fix`` or a reference flag says otherwise.
    """
    if start.start_from is StartFrom.FIX:
        raise StartError("--start-from fix and --no-reference contradict each other")
    if options.reference_topic or options.reference_frame:
        raise StartError(
            "--no-reference and --reference-topic/--reference-frame contradict each other"
        )
    return dataclasses.replace(options, reference=False)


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


def write_report_dir(
    ctx: click.Context,
    plan: OutputPlan,
    directory: Path,
    files: Mapping[str, bytes | str],
    problems: list[str],
    document: Mapping[str, Any],
) -> None:
    """Write a report directory (``verify --out``, ``calibrate --report``): its files,
    ``report.json`` and, on stderr, a line for each figure that could not be drawn, which
    makes the exit code 2."""
    for name, data in files.items():
        plan.write(directory / name, data)
    plan.write_json(directory / "report.json", document)
    for problem in problems:
        click.echo(f"odocov: error: {problem}", err=True)
    if problems:
        ctx.exit(2)
