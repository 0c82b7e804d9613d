"""ROS logs (MCAP, ROS 2 bag directories, ROS 1 bags) read into a :class:`~odocov.log.Log`.

Encoder input, chosen with the topic flags or detected when exactly one candidate
exists:

- ``sensor_msgs/JointState`` (``--encoder-topic``): the wheel joints by name
  (``--left-joint``/``--right-joint``, default the one joint whose name holds
  ``left``/``right``), positions [rad] turned into counts with n0 / 2π;
- two integer tick topics (``--left-topic``/``--right-topic``, std_msgs
  Int16/32/64 or UInt16/32/64): cumulative register readings, unwrapped at the
  type's width (or ``--counter-bits``);
- a custom message with two integer fields (``--encoder-topic T --left-field a.b
  --right-field c``), e.g. ``turtlebot3_msgs/SensorState``;
- ``nav_msgs/Odometry`` from the drive controller (``--odometry-topic``) when the
  log holds no raw counts: pose increments turned into equivalent wheel counts.

Reference fixes (``--reference-topic``, or the single candidate):
``geometry_msgs/PoseWithCovarianceStamped``, ``geometry_msgs/PoseStamped`` or
``nav_msgs/Odometry``; the planar block (x, y, yaw) of the row-major 6×6
covariance. Placeholder variances (≥ 1e3) and all-zero matrices count as "no
covariance given".

Time is the log (recording) time, or the header stamps with ``--time header``.
"""

from __future__ import annotations

import difflib
import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from odocov.errors import LogFormatError, ParamsError, TopicNotFoundError
from odocov.io.bagsource import BagSource, TopicSummary
from odocov.io.fastdecode import (
    BASE,
    INTEGER_BITS,
    DecodeStats,
    FieldPlan,
    LayoutError,
    decode,
    get_path,
    leaf_type,
)
from odocov.io.options import ReadOptions, TimeSource
from odocov.log import EncoderSamples, Fixes, Log, unwrap_counter

if TYPE_CHECKING:
    from odocov.io import LogKind

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE = "geometry_msgs/msg/PoseStamped"
REFERENCE_TYPES = (POSE_WITH_COVARIANCE, POSE, ODOMETRY)

#: Integer tick message types and the width at which they wrap.
TICK_TYPES = {
    "std_msgs/msg/Int16": 16, "std_msgs/msg/UInt16": 16,
    "std_msgs/msg/Int32": 32, "std_msgs/msg/UInt32": 32,
    "std_msgs/msg/Int64": 64, "std_msgs/msg/UInt64": 64,
}  # fmt: skip

#: Variances at or above this [m², rad²] are placeholders ("unknown"), not numbers.
PLACEHOLDER_VARIANCE = 1e3

#: Row-major indices of the planar (x, y, yaw) block in a 6×6 ROS covariance.
PLANAR_INDICES = (0, 1, 5, 6, 7, 11, 30, 31, 35)

STAMP = ("header.stamp.sec", "header.stamp.nanosec")

#: Most topics listed in an error message.
LIST_LIMIT = 12


class EncoderKind(enum.Enum):
    """The shapes of encoder input a bag can hold."""

    JOINT_STATE = "jointstate"
    TICKS = "ticks"
    CUSTOM = "custom"
    ODOMETRY = "odometry"


@dataclass(frozen=True)
class EncoderChoice:
    """Where the wheel counts come from.

    Attributes:
        kind: the input shape.
        topics: one topic, or (left, right) for tick topics.
        msgtype: the message type.
        left, right: joint names (JointState) or field paths (custom, ticks: ``data``).
        flags: the command-line flags that select this input.
    """

    kind: EncoderKind
    topics: tuple[str, ...]
    msgtype: str
    left: str
    right: str
    flags: str

    def describe(self) -> str:
        """Short human description."""
        short = self.msgtype.replace("/msg/", "/")
        if self.kind is EncoderKind.JOINT_STATE:
            return f"{self.topics[0]} ({short}, joints {self.left} / {self.right})"
        if self.kind is EncoderKind.TICKS:
            return f"{self.topics[0]} + {self.topics[1]} ({short} ticks)"
        if self.kind is EncoderKind.CUSTOM:
            return f"{self.topics[0]} ({short}, fields {self.left} / {self.right})"
        return f"{self.topics[0]} ({short}, derived counts, not raw)"

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "kind": self.kind.value,
            "topics": list(self.topics),
            "type": self.msgtype,
            "left": self.left,
            "right": self.right,
            "flags": self.flags,
        }


@dataclass(frozen=True)
class ReferenceChoice:
    """The topic of the reference fixes."""

    topic: str
    msgtype: str
    flags: str

    def describe(self) -> str:
        """Short human description."""
        return f"{self.topic} ({self.msgtype.replace('/msg/', '/')})"

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"topic": self.topic, "type": self.msgtype, "flags": self.flags}


@dataclass(frozen=True)
class Selection:
    """Which topics a read uses, and why others were not used.

    Attributes:
        encoder: the encoder input, None when none or several were found.
        encoder_candidates: every raw-count input found (auto-detection).
        odometry_topics: nav_msgs/Odometry topics (usable with --odometry-topic).
        reference: the reference topic, or None.
        reference_candidates: every reference-shaped topic not used for the encoders.
        encoder_problem: why no encoder input was chosen ("" when one was).
        notes: remarks for the report.
    """

    encoder: EncoderChoice | None
    encoder_candidates: tuple[EncoderChoice, ...]
    odometry_topics: tuple[str, ...]
    reference: ReferenceChoice | None
    reference_candidates: tuple[ReferenceChoice, ...]
    encoder_problem: str = ""
    notes: tuple[str, ...] = ()


# -- selection ----------------------------------------------------------------


def _topic_list(bag: BagSource) -> str:
    names = list(bag.topics)
    if not names:
        return "the log has no topics"
    shown = ", ".join(names[:LIST_LIMIT])
    more = (
        f" and {len(names) - LIST_LIMIT} more (see `odocov info`)"
        if len(names) > LIST_LIMIT
        else ""
    )
    return f"topics in this log: {shown}{more}"


def _require(bag: BagSource, topic: str, flag: str) -> TopicSummary:
    """The named topic, or TopicNotFoundError naming it and what the log has."""
    if topic in bag.topics:
        return bag.topics[topic]
    close = difflib.get_close_matches(topic, list(bag.topics), n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise TopicNotFoundError(f"{bag.path}: no topic {topic!r} ({flag}); {hint}{_topic_list(bag)}")


def _require_messages(bag: BagSource, info: TopicSummary, flag: str) -> None:
    if info.count == 0:
        raise LogFormatError(f"{bag.path}: topic {info.name} ({flag}) has no messages")


def _wrong_type(bag: BagSource, info: TopicSummary, flag: str, wanted: str) -> LogFormatError:
    shown = info.msgtype or "several types"
    return LogFormatError(f"{bag.path}: topic {info.name} is {shown}; {flag} needs {wanted}")


def _pick_joint(names: Sequence[str], side: str) -> str | None:
    """The one joint whose name holds ``side`` (preferring names that also say wheel)."""
    hits = [n for n in names if side in n.lower()]
    if len(hits) > 1:
        wheels = [n for n in hits if "wheel" in n.lower()]
        hits = wheels if len(wheels) == 1 else hits
    return hits[0] if len(hits) == 1 else None


def _joint_choice(
    bag: BagSource, info: TopicSummary, options: ReadOptions
) -> tuple[EncoderChoice | None, str]:
    """The JointState input on a topic, or None and why not."""
    message = bag.first_message(info.name)
    if message is None:
        return None, f"{info.name} has no messages"
    names = [str(n) for n in get_path(message, "name")]
    left = options.left_joint or _pick_joint(names, "left")
    right = options.right_joint or _pick_joint(names, "right")
    for flag, joint, side in (("--left-joint", left, "left"), ("--right-joint", right, "right")):
        if joint is None:
            return None, (
                f"{info.name} has joints {', '.join(names) or '(none)'} but no single {side} wheel"
                f" joint: name them with --encoder-topic {info.name} --left-joint NAME"
                " --right-joint NAME"
            )
        if joint not in names:
            return None, f"{info.name} has no joint {joint!r} ({flag}); its joints: {names}"
    if left is None or right is None or left == right:
        return None, f"{info.name}: the left and right joint are the same ({left!r})"
    flags = f"--encoder-topic {info.name}"
    if options.left_joint or _pick_joint(names, "left") != left:
        flags += f" --left-joint {left}"
    if options.right_joint or _pick_joint(names, "right") != right:
        flags += f" --right-joint {right}"
    return EncoderChoice(EncoderKind.JOINT_STATE, (info.name,), JOINT_STATE, left, right, flags), ""


def _integer_fields(bag: BagSource, msgtype: str) -> list[str]:
    """Top-level integer field names of a type."""
    try:
        defs = bag.fielddefs(msgtype)
        fields = defs[bag.reader_msgtype(msgtype)][1]
    except (LogFormatError, KeyError):
        return []
    return [name for name, desc in fields if desc[0] == BASE and desc[1][0] in INTEGER_BITS]


def _custom_choice(
    bag: BagSource, info: TopicSummary, left: str | None, right: str | None
) -> tuple[EncoderChoice | None, str]:
    """A custom message input: two integer fields (given, or the obvious left/right pair)."""
    ints = _integer_fields(bag, info.msgtype)
    if left is None or right is None:
        lefts = [f for f in ints if "left" in f.lower() and "right" not in f.lower()]
        rights = [f for f in ints if "right" in f.lower() and "left" not in f.lower()]
        if len(lefts) != 1 or len(rights) != 1:
            fields = ", ".join(ints) if ints else "none"
            return None, (
                f"{info.name} is {info.msgtype}: name its count fields with --left-field and"
                f" --right-field (its integer fields: {fields})"
            )
        left, right = lefts[0], rights[0]
    for flag, path in (("--left-field", left), ("--right-field", right)):
        try:
            typ = leaf_type(bag.fielddefs(info.msgtype), bag.reader_msgtype(info.msgtype), path)
        except LayoutError as err:
            return None, f"{info.name} ({flag} {path}): {err}"
        if typ not in INTEGER_BITS:
            fields = ", ".join(ints) if ints else "none"
            return None, (
                f"{info.name}: field {path} ({flag}) is {typ}, not an integer count"
                f" (integer fields: {fields})"
            )
    flags = f"--encoder-topic {info.name} --left-field {left} --right-field {right}"
    return EncoderChoice(EncoderKind.CUSTOM, (info.name,), info.msgtype, left, right, flags), ""


def _swap_side(name: str) -> str:
    return name.replace("left", "right").replace("Left", "Right").replace("LEFT", "RIGHT")


def _tick_pairs(bag: BagSource) -> list[EncoderChoice]:
    ints = [t for t in bag.topics.values() if t.msgtype in TICK_TYPES and t.count > 0]
    lefts = [t for t in ints if "left" in t.name.lower() and "right" not in t.name.lower()]
    rights = [t for t in ints if "right" in t.name.lower() and "left" not in t.name.lower()]
    by_name = {t.name: t for t in rights}
    pairs = [(lt, by_name[_swap_side(lt.name)]) for lt in lefts if _swap_side(lt.name) in by_name]
    if not pairs and len(lefts) == 1 and len(rights) == 1:
        pairs = [(lefts[0], rights[0])]
    return [
        EncoderChoice(
            EncoderKind.TICKS,
            (lt.name, rt.name),
            lt.msgtype if lt.msgtype == rt.msgtype else f"{lt.msgtype} + {rt.msgtype}",
            "data",
            "data",
            f"--left-topic {lt.name} --right-topic {rt.name}",
        )
        for lt, rt in pairs
    ]


def _known_type(msgtype: str) -> bool:
    return msgtype.split("/")[0] in {
        "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs", "tf2_msgs", "rosgraph_msgs",
        "rcl_interfaces", "builtin_interfaces", "diagnostic_msgs", "visualization_msgs",
        "statistics_msgs", "rosbag2_interfaces", "lifecycle_msgs", "action_msgs",
    }  # fmt: skip


def _select_encoder(
    bag: BagSource, options: ReadOptions
) -> tuple[EncoderChoice | None, tuple[EncoderChoice, ...], str]:
    """The encoder input from the flags, or auto-detected (choice, candidates, problem)."""
    o = options
    groups = [
        flag
        for flag, given in (
            ("--encoder-topic", o.encoder_topic),
            ("--left-topic/--right-topic", o.left_topic or o.right_topic),
            ("--odometry-topic", o.odometry_topic),
        )
        if given
    ]
    if len(groups) > 1:
        raise LogFormatError(f"give only one encoder input, not {' and '.join(groups)}")
    if (o.left_field or o.right_field) and not o.encoder_topic:
        raise LogFormatError("--left-field/--right-field need --encoder-topic (the custom message)")
    if bool(o.left_field) != bool(o.right_field):
        raise LogFormatError("give both --left-field and --right-field")
    if bool(o.left_topic) != bool(o.right_topic):
        raise LogFormatError("give both --left-topic and --right-topic")

    if o.encoder_topic:
        info = _require(bag, o.encoder_topic, "--encoder-topic")
        _require_messages(bag, info, "--encoder-topic")
        if info.msgtype == JOINT_STATE:
            if o.left_field:
                raise LogFormatError(
                    f"{bag.path}: {info.name} is a JointState; --left-field/--right-field are"
                    " for custom messages (JointState joints: --left-joint/--right-joint)"
                )
            choice, why = _joint_choice(bag, info, o)
        elif info.msgtype in TICK_TYPES:
            raise LogFormatError(
                f"{bag.path}: {info.name} is a single integer topic ({info.msgtype}); give the"
                " pair with --left-topic and --right-topic"
            )
        elif info.msgtype == ODOMETRY:
            raise LogFormatError(
                f"{bag.path}: {info.name} is nav_msgs/Odometry, not raw counts; use"
                f" --odometry-topic {info.name}"
            )
        elif info.msgtype in REFERENCE_TYPES or not info.msgtype:
            raise _wrong_type(bag, info, "--encoder-topic", "a JointState or a message with counts")
        else:
            choice, why = _custom_choice(bag, info, o.left_field, o.right_field)
        if choice is None:
            raise LogFormatError(f"{bag.path}: {why}")
        return choice, (choice,), ""

    if o.left_topic and o.right_topic:
        infos = []
        for flag, name in (("--left-topic", o.left_topic), ("--right-topic", o.right_topic)):
            info = _require(bag, name, flag)
            if info.msgtype not in TICK_TYPES:
                raise _wrong_type(bag, info, flag, "std_msgs Int16/32/64 or UInt16/32/64")
            _require_messages(bag, info, flag)
            infos.append(info)
        if infos[0].name == infos[1].name:
            raise LogFormatError("--left-topic and --right-topic name the same topic")
        types = {i.msgtype for i in infos}
        choice = EncoderChoice(
            EncoderKind.TICKS,
            (infos[0].name, infos[1].name),
            " + ".join(sorted(types)),
            "data",
            "data",
            f"--left-topic {infos[0].name} --right-topic {infos[1].name}",
        )
        return choice, (choice,), ""

    if o.odometry_topic:
        info = _require(bag, o.odometry_topic, "--odometry-topic")
        if info.msgtype != ODOMETRY:
            raise _wrong_type(bag, info, "--odometry-topic", "nav_msgs/Odometry")
        _require_messages(bag, info, "--odometry-topic")
        choice = EncoderChoice(
            EncoderKind.ODOMETRY, (info.name,), ODOMETRY, "", "", f"--odometry-topic {info.name}"
        )
        return choice, (choice,), ""

    if bag.message_count == 0 or not any(t.count for t in bag.topics.values()):
        return None, (), "the log holds no messages"
    candidates: list[EncoderChoice] = []
    hints: list[str] = []
    for info in bag.topics.values():
        if info.count == 0:
            continue
        if info.msgtype == JOINT_STATE:
            try:
                choice, why = _joint_choice(bag, info, o)
            except LogFormatError as err:
                choice, why = None, str(err)
            if choice is not None:
                candidates.append(choice)
            else:
                hints.append(why)
        elif info.msgtype and not _known_type(info.msgtype) and info.msgtype not in TICK_TYPES:
            choice, _ = _custom_choice(bag, info, None, None)
            if choice is not None:
                candidates.append(choice)
    candidates += _tick_pairs(bag)
    if len(candidates) == 1:
        return candidates[0], tuple(candidates), ""
    if candidates:
        listed = "; ".join(f"{c.describe()}: {c.flags}" for c in candidates)
        return None, tuple(candidates), f"several encoder inputs, choose one: {listed}"
    odometry = [t.name for t in bag.topics.values() if t.msgtype == ODOMETRY and t.count > 0]
    if odometry:
        hints += [f"odometry could stand in: --odometry-topic {name}" for name in odometry]
    tail = f"; {'; '.join(hints)}" if hints else ""
    return (
        None,
        (),
        (
            "no encoder input found (a JointState with left and right wheel joints, a pair of"
            f" integer left/right tick topics, or a message with left/right count fields){tail}"
        ),
    )


def _select_reference(
    bag: BagSource, options: ReadOptions, encoder: EncoderChoice | None
) -> tuple[ReferenceChoice | None, tuple[ReferenceChoice, ...], list[str]]:
    used = set(encoder.topics) if encoder is not None else set()
    if options.reference_topic:
        info = _require(bag, options.reference_topic, "--reference-topic")
        if info.msgtype not in REFERENCE_TYPES:
            raise _wrong_type(
                bag, info, "--reference-topic", "PoseWithCovarianceStamped, PoseStamped or Odometry"
            )
        if info.name in used:
            raise LogFormatError(
                f"{bag.path}: {info.name} is the encoder input; the reference must be another topic"
            )
        _require_messages(bag, info, "--reference-topic")
        choice = ReferenceChoice(info.name, info.msgtype, f"--reference-topic {info.name}")
        return choice, (choice,), []
    candidates = tuple(
        ReferenceChoice(t.name, t.msgtype, f"--reference-topic {t.name}")
        for t in bag.topics.values()
        if t.msgtype in REFERENCE_TYPES and t.count > 0 and t.name not in used
    )
    if len(candidates) == 1:
        return candidates[0], candidates, []
    if not candidates:
        besides = (
            " besides the encoder input"
            if used & {t.name for t in bag.topics.values() if t.msgtype in REFERENCE_TYPES}
            else ""
        )
        return None, (), [f"no reference topic in the log{besides}; replayed without fixes"]
    listed = ", ".join(c.topic for c in candidates)
    return (
        None,
        candidates,
        [f"several reference topics ({listed}); none used, choose one with --reference-topic"],
    )


def select_topics(bag: BagSource, options: ReadOptions) -> Selection:
    """Decide the encoder input and the reference topic.

    Raises:
        TopicNotFoundError: a named topic is not in the log.
        LogFormatError: a named topic has the wrong type or no messages, or the flags
            contradict each other.
    """
    encoder, candidates, problem = _select_encoder(bag, options)
    reference, references, notes = _select_reference(bag, options, encoder)
    odometry = tuple(t.name for t in bag.topics.values() if t.msgtype == ODOMETRY)
    return Selection(encoder, candidates, odometry, reference, references, problem, tuple(notes))


# -- decoding -------------------------------------------------------------------


def _as_int64(value: Any) -> int:
    number = int(value)
    return number - (1 << 64) if number >= (1 << 63) else number


@dataclass
class _Decoded:
    t_ns: IntArray
    columns: list[npt.NDArray[Any]]
    stats: DecodeStats = field(default_factory=DecodeStats)
    notes: list[str] = field(default_factory=list)


def _has_stamp(fielddefs: Any, msgtype: str) -> bool:
    try:
        leaf_type(fielddefs, msgtype, STAMP[0])
    except LayoutError:
        return False
    return True


def _decode_topic(
    bag: BagSource,
    info: TopicSummary,
    paths: Sequence[str],
    dtypes: Sequence[npt.DTypeLike],
    time: TimeSource,
    resolve: Callable[[object], tuple[list[str], list[str]]] | None = None,
    slow: Callable[[object], Sequence[Any]] | None = None,
) -> _Decoded:
    """Decode fields of every message of a topic, in log-time order; times in ns.

    With ``TimeSource.HEADER`` the header stamps replace the log time. Time going
    backwards is an error naming the topic and the message index; of messages that
    repeat a time stamp only the last is kept (with a note).
    """
    msgtype = info.msgtype
    store_type = bag.reader_msgtype(msgtype)
    fielddefs = bag.fielddefs(msgtype)
    all_paths = list(paths)
    all_dtypes = [np.dtype(d) for d in dtypes]
    if time is TimeSource.HEADER:
        if not _has_stamp(fielddefs, store_type):
            raise LogFormatError(
                f"{bag.path}: topic {info.name} ({msgtype}) has no header stamp; use --time log"
            )
        all_paths += list(STAMP)
        all_dtypes += [np.dtype(np.int64), np.dtype(np.int64)]
    extra = len(all_paths) - len(paths)
    ints = [d.kind in "iu" for d in all_dtypes]

    def default_resolve(_message: object) -> tuple[list[str], list[str]]:
        return list(all_paths), []

    def default_slow(message: object) -> list[Any]:
        return [get_path(message, p) for p in paths]

    base_resolve = resolve or default_resolve
    base_slow = slow or default_slow

    def full_resolve(message: object) -> tuple[list[str], list[str]]:
        found, match = base_resolve(message)
        if resolve is not None and extra:
            found = list(found) + list(STAMP)
        return list(found), list(match)

    def full_slow(message: object) -> list[Any]:
        values = list(base_slow(message))
        if extra:
            values += [get_path(message, p) for p in STAMP]
        return [_as_int64(v) if is_int else v for v, is_int in zip(values, ints, strict=True)]

    plan = FieldPlan(
        msgtype=store_type,
        fielddefs=fielddefs,
        cdr=bag.is2,
        columns=len(all_paths),
        deserialize=bag.deserializer(msgtype),
        resolve=full_resolve,
        slow=full_slow,
    )
    try:
        t_log, columns, stats = decode(plan, bag.batches(info.name), all_dtypes, info.count)
    except LayoutError as err:
        raise LogFormatError(f"{bag.path}: topic {info.name}: {err}") from err
    order = np.argsort(t_log, kind="stable")
    t_log = t_log[order]
    columns = [c[order] for c in columns]
    if time is TimeSource.HEADER:
        sec, nsec = columns[-2], columns[-1]
        t_ns = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
        columns = columns[:-2]
    else:
        t_ns = t_log
    if t_ns.size == 0:
        raise LogFormatError(f"{bag.path}: topic {info.name} has no messages")
    steps = np.diff(t_ns)
    backwards = np.flatnonzero(steps < 0)
    if backwards.size:
        bad = int(backwards[0]) + 1
        raise LogFormatError(
            f"{bag.path}: topic {info.name}: {time.value} time goes backwards at message {bad}"
            f" ({t_ns[bad] / 1e9:.9f} s after {t_ns[bad - 1] / 1e9:.9f} s)"
            + ("; try --time log" if time is TimeSource.HEADER else "")
        )
    notes = []
    repeats = steps == 0
    if np.any(repeats):
        # A coarse clock: keep the last message of each group with the same time stamp
        # (the counts are cumulative, so no motion is lost).
        keep = np.concatenate((~repeats, [True]))
        hint = ""
        if time is TimeSource.LOG and _has_stamp(fielddefs, store_type):
            hint = " (the header stamps may be finer: --time header)"
        notes.append(
            f"{int(repeats.sum())} messages on {info.name} repeat the {time.value} time of the"
            f" next one; only the last of each such group is used{hint}"
        )
        t_ns = t_ns[keep]
        columns = [c[keep] for c in columns]
    return _Decoded(t_ns, columns, stats, notes)


def _seconds(t_ns: IntArray) -> FloatArray:
    return np.asarray(t_ns, dtype=np.int64).astype(np.float64) / 1e9


def _joint_counts(
    bag: BagSource, choice: EncoderChoice, options: ReadOptions
) -> tuple[_Decoded, FloatArray, FloatArray]:
    n0 = options.counts_per_revolution
    if n0 is None:
        raise ParamsError(
            f"{bag.path}: {choice.topics[0]} gives joint angles in rad; turning them into counts"
            " needs counts_per_revolution (pass --params)"
        )
    topic = choice.topics[0]
    left, right = choice.left, choice.right

    def indices(message: object) -> tuple[int, int] | None:
        names = [str(n) for n in get_path(message, "name")]
        count = len(get_path(message, "position"))
        if left not in names or right not in names:
            return None
        i, j = names.index(left), names.index(right)
        return (i, j) if max(i, j) < count else None

    def resolve(message: object) -> tuple[list[str], list[str]]:
        found = indices(message)
        if found is None:
            raise LayoutError("message without the wheel joints")
        return [f"position[{found[0]}]", f"position[{found[1]}]"], ["name"]

    def slow(message: object) -> list[float]:
        found = indices(message)
        if found is None:  # e.g. another joint group published on the same topic
            return [math.nan, math.nan]
        position = get_path(message, "position")
        return [float(position[found[0]]), float(position[found[1]])]

    decoded = _decode_topic(
        bag, bag.topics[topic], ["position[0]", "position[1]"], [np.float64, np.float64],
        options.time, resolve, slow,
    )  # fmt: skip
    keep = np.isfinite(decoded.columns[0]) & np.isfinite(decoded.columns[1])
    if not np.any(keep):
        raise LogFormatError(
            f"{bag.path}: no message on {topic} gives positions of both joints {left!r}, {right!r}"
        )
    if not np.all(keep):
        decoded.notes.append(
            f"{int(np.sum(~keep))} of {keep.size} messages on {topic} give no position for"
            f" {left} and {right} (another joint group, or NaN); left out"
        )
        decoded.t_ns = decoded.t_ns[keep]
        decoded.columns = [c[keep] for c in decoded.columns]
    scale = n0 / (2.0 * math.pi)  # counts per rad
    return decoded, decoded.columns[0] * scale, decoded.columns[1] * scale


def _unwrap(values: npt.NDArray[Any], bits: int, options: ReadOptions, what: str) -> FloatArray:
    width = bits
    if options.counter_bits is not None:
        if options.counter_bits > bits:
            raise LogFormatError(
                f"--counter-bits {options.counter_bits} is wider than {what} ({bits} bits)"
            )
        width = options.counter_bits
    return unwrap_counter(values.astype(np.int64), width).astype(np.float64)


def _tick_counts(
    bag: BagSource, choice: EncoderChoice, options: ReadOptions
) -> tuple[IntArray, FloatArray, FloatArray, list[str], DecodeStats]:
    sides = []
    stats = DecodeStats()
    notes = []
    for topic in choice.topics:
        info = bag.topics[topic]
        decoded = _decode_topic(bag, info, ["data"], [np.int64], options.time)
        notes += decoded.notes
        stats.fast += decoded.stats.fast
        stats.slow += decoded.stats.slow
        counts = _unwrap(decoded.columns[0], TICK_TYPES[info.msgtype], options, f"{topic}")
        sides.append((decoded.t_ns, counts))
    (t_left, c_left), (t_right, c_right) = sides
    if t_left.shape == t_right.shape and np.array_equal(t_left, t_right):
        return t_left, c_left, c_right, notes, stats
    lo, hi = max(t_left[0], t_right[0]), min(t_left[-1], t_right[-1])
    if lo > hi:
        raise LogFormatError(
            f"{bag.path}: {choice.topics[0]} [{t_left[0] / 1e9:.3f}, {t_left[-1] / 1e9:.3f}] s and"
            f" {choice.topics[1]} [{t_right[0] / 1e9:.3f}, {t_right[-1] / 1e9:.3f}] s do not"
            " overlap in time"
        )
    t_all = np.unique(np.concatenate([t_left, t_right]))
    t_all = t_all[(t_all >= lo) & (t_all <= hi)]
    base = t_all[0]
    rel = (t_all - base).astype(np.float64)
    left = np.interp(rel, (t_left - base).astype(np.float64), c_left)
    right = np.interp(rel, (t_right - base).astype(np.float64), c_right)
    notes.append(
        "left and right tick topics have different time stamps: counts interpolated at the"
        f" {t_all.size} times of both, within their overlap"
    )
    return t_all, left, right, notes, stats


def _custom_counts(
    bag: BagSource, choice: EncoderChoice, options: ReadOptions
) -> tuple[_Decoded, FloatArray, FloatArray]:
    info = bag.topics[choice.topics[0]]
    defs, name = bag.fielddefs(info.msgtype), bag.reader_msgtype(info.msgtype)
    decoded = _decode_topic(
        bag, info, [choice.left, choice.right], [np.int64, np.int64], options.time
    )
    left = _unwrap(
        decoded.columns[0], INTEGER_BITS[leaf_type(defs, name, choice.left)], options, choice.left
    )
    right = _unwrap(
        decoded.columns[1], INTEGER_BITS[leaf_type(defs, name, choice.right)], options, choice.right
    )
    return decoded, left, right


def yaw_from_quaternion(x: FloatArray, y: FloatArray, z: FloatArray, w: FloatArray) -> FloatArray:
    """Heading about z [rad] of unit quaternions (x, y, z, w), in (-π, π]."""
    return np.asarray(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def wrap_angle(a: npt.ArrayLike) -> FloatArray:
    """Angles wrapped into (-π, π]."""
    return np.asarray(-np.remainder(-np.asarray(a, dtype=np.float64) + np.pi, 2 * np.pi) + np.pi)


def odometry_to_counts(
    x: FloatArray,
    y: FloatArray,
    yaw: FloatArray,
    counts_per_revolution: float,
    wheelbase_m: float,
    right_wheel_radius_m: float,
    left_wheel_radius_m: float,
) -> tuple[FloatArray, FloatArray]:
    """Equivalent cumulative wheel counts of an odometry track (DESIGN §1 inverted).

    Each increment: ds = position change projected on the heading at its start,
    dθ = yaw change wrapped to (-π, π]; sR = ds + b dθ/2, sL = ds − b dθ/2;
    counts = s n0 / (2π R).

    Args:
        x, y: (N,) positions [m]; yaw: (N,) headings [rad].
        counts_per_revolution: n0.
        wheelbase_m: b [m].
        right_wheel_radius_m, left_wheel_radius_m: RR, RL [m].

    Returns:
        (right, left), each (N,) cumulative counts starting at 0.
    """
    dx, dy = np.diff(x), np.diff(y)
    heading = yaw[:-1]
    ds = dx * np.cos(heading) + dy * np.sin(heading)
    dtheta = wrap_angle(np.diff(yaw))
    s_right = ds + wheelbase_m * dtheta / 2.0
    s_left = ds - wheelbase_m * dtheta / 2.0
    n_right = s_right * counts_per_revolution / (2.0 * math.pi * right_wheel_radius_m)
    n_left = s_left * counts_per_revolution / (2.0 * math.pi * left_wheel_radius_m)
    return (
        np.concatenate(([0.0], np.cumsum(n_right))),
        np.concatenate(([0.0], np.cumsum(n_left))),
    )


def _pose_paths(msgtype: str) -> tuple[list[str], bool]:
    base = "pose." if msgtype == POSE else "pose.pose."
    paths = [base + p for p in ("position.x", "position.y")]
    paths += [base + f"orientation.{q}" for q in "xyzw"]
    has_cov = msgtype != POSE
    if has_cov:
        paths += [f"pose.covariance[{i}]" for i in PLANAR_INDICES]
    return paths, has_cov


def _odometry_counts(
    bag: BagSource, choice: EncoderChoice, options: ReadOptions
) -> tuple[_Decoded, FloatArray, FloatArray]:
    needed = {
        "counts_per_revolution": options.counts_per_revolution,
        "wheelbase": options.wheelbase_m,
        "right_wheel_radius": options.right_wheel_radius_m,
        "left_wheel_radius": options.left_wheel_radius_m,
    }
    missing = [k for k, v in needed.items() if v is None]
    if missing:
        raise ParamsError(
            f"{bag.path}: turning nav_msgs/Odometry on {choice.topics[0]} into wheel counts needs"
            f" the robot params ({', '.join(missing)}); pass --params"
        )
    info = bag.topics[choice.topics[0]]
    paths, _ = _pose_paths(ODOMETRY)
    decoded = _decode_topic(bag, info, paths[:6], [np.float64] * 6, options.time)
    x, y, qx, qy, qz, qw = decoded.columns
    yaw = yaw_from_quaternion(qx, qy, qz, qw)
    assert options.counts_per_revolution is not None and options.wheelbase_m is not None
    assert options.right_wheel_radius_m is not None and options.left_wheel_radius_m is not None
    right, left = odometry_to_counts(
        x, y, yaw,
        options.counts_per_revolution, options.wheelbase_m,
        options.right_wheel_radius_m, options.left_wheel_radius_m,
    )  # fmt: skip
    return decoded, left, right


def _planar_covariance(values: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_], list[str]]:
    """(M, 3, 3) planar covariances from the 9 picked entries, which are usable, and notes."""
    m = values.shape[0]
    cov = values.reshape(m, 3, 3).copy()
    finite = np.all(np.isfinite(values), axis=1)
    cov[~finite] = 0.0
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    diag = np.diagonal(cov, axis1=1, axis2=2)
    zero = finite & np.all(values == 0.0, axis=1)
    placeholder = finite & ~zero & np.any(diag >= PLACEHOLDER_VARIANCE, axis=1)
    usable = finite & ~zero & ~placeholder
    not_psd = np.zeros(m, dtype=bool)
    if np.any(usable):
        smallest = np.linalg.eigvalsh(cov[usable])[:, 0]
        scale = np.max(np.abs(cov[usable]).reshape(-1, 9), axis=1)
        not_psd[np.flatnonzero(usable)[smallest < -1e-9 * scale]] = True
    usable &= ~not_psd
    cov[~usable] = 0.0
    reasons = []
    for count, what in (
        (int(np.sum(zero)), "an all-zero covariance"),
        (int(np.sum(placeholder)), f"placeholder variances (>= {PLACEHOLDER_VARIANCE:g})"),
        (int(np.sum(~finite)), "non-finite covariance entries"),
        (int(np.sum(not_psd)), "a covariance that is not positive semi-definite"),
    ):
        if count:
            reasons.append(f"{count} with {what}")
    return cov, usable, reasons


def _read_fixes(
    bag: BagSource,
    choice: ReferenceChoice,
    options: ReadOptions,
    t_first_ns: int,
    t_last_ns: int,
) -> tuple[IntArray, Fixes, list[str], DecodeStats]:
    info = bag.topics[choice.topic]
    paths, has_cov = _pose_paths(info.msgtype)
    decoded = _decode_topic(bag, info, paths, [np.float64] * len(paths), options.time)
    cols = decoded.columns
    x, y = cols[0], cols[1]
    yaw = yaw_from_quaternion(cols[2], cols[3], cols[4], cols[5])
    m = x.shape[0]
    notes = list(decoded.notes)
    if has_cov:
        cov, usable, reasons = _planar_covariance(np.stack(cols[6:15], axis=1))
        if reasons:
            notes.append(
                f"reference {choice.topic}: no covariance given in {int(np.sum(~usable))} of {m}"
                f" fixes ({', '.join(reasons)})"
            )
    else:
        cov, usable = np.zeros((m, 3, 3)), np.zeros(m, dtype=bool)
        notes.append(f"reference {choice.topic} is PoseStamped: no covariance given")
    t_ns = decoded.t_ns
    inside = (t_ns >= t_first_ns) & (t_ns <= t_last_ns)
    if not np.any(inside):
        raise LogFormatError(
            f"{bag.path}: reference {choice.topic} [{t_ns[0] / 1e9:.3f}, {t_ns[-1] / 1e9:.3f}] s"
            f" does not overlap the encoder data [{t_first_ns / 1e9:.3f}, {t_last_ns / 1e9:.3f}] s"
        )
    if not np.all(inside):
        notes.append(
            f"reference {choice.topic}: {int(np.sum(~inside))} of {m} fixes lie outside the"
            " encoder data and were left out"
        )
    pose = np.stack([x, y, yaw], axis=1)
    fixes = Fixes(
        t_s=_seconds(t_ns[inside]), pose=pose[inside], cov=cov[inside], has_cov=usable[inside]
    )
    return t_ns[inside], fixes, notes, decoded.stats


@dataclass(frozen=True)
class ReadReport:
    """A read log with what the reader decided along the way.

    Attributes:
        log: the log.
        selection: which topics were used.
        stats: per topic, messages decoded by the fast path and by deserialisation.
    """

    log: Log
    selection: Selection
    stats: dict[str, DecodeStats]


def read_bag(path: Path, options: ReadOptions | None = None) -> ReadReport:
    """Read a bag and say how: see :func:`read_bag_log`."""
    options = options or ReadOptions()
    with BagSource(Path(path)) as bag:
        selection = select_topics(bag, options)
        choice = selection.encoder
        if choice is None:
            raise LogFormatError(f"{bag.path}: {selection.encoder_problem}")
        notes = list(bag.notes)
        stats: dict[str, DecodeStats] = {}
        if choice.kind is EncoderKind.TICKS:
            t_ns, left, right, more, tick_stats = _tick_counts(bag, choice, options)
            notes += more
            stats[" + ".join(choice.topics)] = tick_stats
        else:
            reader = {
                EncoderKind.JOINT_STATE: _joint_counts,
                EncoderKind.CUSTOM: _custom_counts,
                EncoderKind.ODOMETRY: _odometry_counts,
            }[choice.kind]
            decoded, left, right = reader(bag, choice, options)
            t_ns = decoded.t_ns
            notes += decoded.notes
            stats[choice.topics[0]] = decoded.stats
        if choice.kind is EncoderKind.ODOMETRY:
            notes.append(
                f"encoder counts derived from nav_msgs/Odometry on {choice.topics[0]},"
                " not raw counts"
            )
        encoders = EncoderSamples(t_s=_seconds(t_ns), left=left, right=right)
        notes += list(selection.notes)
        fixes = Fixes.empty()
        if selection.reference is not None:
            _, fixes, more, fix_stats = _read_fixes(
                bag, selection.reference, options, int(t_ns[0]), int(t_ns[-1])
            )
            notes += more
            stats[selection.reference.topic] = fix_stats
        log = Log(source=str(path), encoders=encoders, fixes=fixes, notes=tuple(notes))
        return ReadReport(log, selection, stats)


def read_bag_log(path: Path, kind: LogKind, options: ReadOptions) -> Log:
    """Read a ROS log (``.mcap``, ROS 2 bag directory or ``.db3``, ROS 1 ``.bag``).

    Args:
        path: the log.
        kind: the :class:`odocov.io.LogKind` the dispatcher detected (the reader
            itself goes by the path).
        options: topic flags, time source and the params needed to turn joint
            angles or odometry into counts.

    Raises:
        LogFormatError: the file is damaged, empty, or of another kind; a named topic
            has the wrong type or no messages; time goes backwards; no encoder input.
        TopicNotFoundError: a named topic is not in the log.
        ParamsError: joint angles or odometry need params that were not given.
    """
    del kind
    return read_bag(path, options).log


# -- info -------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicRow:
    """One line of ``odocov info``: a topic with its type, count and mean rate."""

    name: str
    msgtype: str
    count: int
    rate_hz: float | None
    role: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "name": self.name,
            "type": self.msgtype,
            "count": self.count,
            "rate_hz": self.rate_hz,
            "role": self.role,
        }


@dataclass(frozen=True)
class LogInfo:
    """What a log holds and what odocov would read from it.

    Attributes:
        source: the path.
        storage: ``mcap``, ``sqlite3``, ``ros1`` or ``rosbag2`` (compressed directory).
        files: the storage files read.
        start_ns, end_ns: log time of the first and last message [ns] (None when empty).
        message_count: messages in the log.
        topics: every topic.
        selection: the encoder and reference choice (with the given flags).
        notes: remarks (skipped type definitions, split bags...).
    """

    source: str
    storage: str
    files: tuple[str, ...]
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: tuple[TopicRow, ...]
    selection: Selection
    notes: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message [s]."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``odocov info --json``)."""
        sel = self.selection
        return {
            "log": self.source,
            "storage": self.storage,
            "files": list(self.files),
            "start": None if self.start_ns is None else self.start_ns / 1e9,
            "end": None if self.end_ns is None else self.end_ns / 1e9,
            "duration": self.duration_s,
            "messages": self.message_count,
            "topics": [t.as_dict() for t in self.topics],
            "encoder": None if sel.encoder is None else sel.encoder.as_dict(),
            "encoder_candidates": [c.as_dict() for c in sel.encoder_candidates],
            "encoder_problem": sel.encoder_problem or None,
            "odometry_topics": list(sel.odometry_topics),
            "reference": None if sel.reference is None else sel.reference.as_dict(),
            "reference_candidates": [c.as_dict() for c in sel.reference_candidates],
            "notes": list(self.notes) + list(sel.notes),
        }


def inspect_log(path: Path | str, options: ReadOptions | None = None) -> LogInfo:
    """Topics, types, counts, duration and rates of a ROS log, and the topics odocov would use.

    Args:
        path: a ``.mcap``, a ROS 2 bag directory or ``.db3``, or a ROS 1 ``.bag``.
        options: topic flags to honour (as ``replay`` would).

    Raises:
        LogFormatError: the log cannot be opened; flags contradict each other or name
            a topic of the wrong type.
        TopicNotFoundError: a named topic is not in the log.
    """
    options = options or ReadOptions()
    with BagSource(Path(path)) as bag:
        selection = select_topics(bag, options)
        roles: dict[str, str] = {}
        if selection.encoder is not None:
            for topic in selection.encoder.topics:
                roles[topic] = "encoder"
        if selection.reference is not None:
            roles[selection.reference.topic] = "reference"
        start, end = bag.start_ns, bag.end_ns
        duration = (end - start) / 1e9 if start is not None and end is not None else 0.0
        rows = []
        for info in bag.topics.values():
            rate = None
            span = bag.time_range(info.name) if info.count > 1 else None
            if span is not None and span[1] > span[0]:
                rate = (info.count - 1) / ((span[1] - span[0]) / 1e9)
            elif info.count > 1 and duration > 0:
                rate = info.count / duration
            rows.append(
                TopicRow(info.name, info.msgtype, info.count, rate, roles.get(info.name, ""))
            )
        return LogInfo(
            source=str(path),
            storage=bag.storage,
            files=tuple(str(f) for f in bag.files),
            start_ns=start,
            end_ns=end,
            message_count=bag.message_count,
            topics=tuple(rows),
            selection=selection,
            notes=tuple(bag.notes),
        )
