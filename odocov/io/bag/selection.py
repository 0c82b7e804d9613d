"""Which topics of a bag odocov reads: encoder input and reference fixes.

The topic flags choose; without them a topic is taken when it is the only
candidate (a JointState topic with a left and a right wheel joint, a pair of
tick topics whose names say ``left`` and ``right``: integers, or one message
per wheel with an integer ``data`` field; a message with one left and one right
integer field; one reference topic of a pose type or ``sensor_msgs/NavSatFix``).
Several candidates are an error that lists them with the flags that select
each; a named topic that is not in the log is an error that lists the log's
topics. A TF reference is never guessed: ``--reference-frame PARENT:CHILD``
names it.
"""

from __future__ import annotations

import difflib
import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from odocov.errors import LogFormatError, TopicNotFoundError
from odocov.io.bag.fastdecode import (
    BASE,
    INTEGER_BITS,
    LayoutError,
    get_path,
    leaf_type,
)
from odocov.io.bag.source import BagSource, TopicSummary
from odocov.io.options import ReadOptions

JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE = "geometry_msgs/msg/PoseStamped"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
REFERENCE_TYPES = (POSE_WITH_COVARIANCE, POSE, ODOMETRY, NAV_SAT_FIX)

#: The integer field a per-wheel message is read from when no field is named.
DEFAULT_TICK_FIELD = "data"

#: Integer tick message types and the width at which they wrap.
TICK_TYPES = {
    "std_msgs/msg/Int16": 16, "std_msgs/msg/UInt16": 16,
    "std_msgs/msg/Int32": 32, "std_msgs/msg/UInt32": 32,
    "std_msgs/msg/Int64": 64, "std_msgs/msg/UInt64": 64,
}  # fmt: skip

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
        left, right: joint names (JointState) or field paths (custom; ticks: the
            field of each wheel's message, ``data`` for std_msgs integers).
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
            if (self.left, self.right) == (DEFAULT_TICK_FIELD, DEFAULT_TICK_FIELD):
                return f"{self.topics[0]} + {self.topics[1]} ({short} ticks)"
            return f"{self.topics[0]}.{self.left} + {self.topics[1]}.{self.right} ({short} ticks)"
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
    """Where the reference fixes come from.

    Attributes:
        topic: the reference topic (for TF, the dynamic transform topic).
        msgtype: its message type.
        flags: the command-line flags that select it.
        frames: (parent, child) of a TF reference, else None.
        tf_topics: every ``TFMessage`` topic read for a TF reference (``/tf`` and
            ``/tf_static``), else empty.
    """

    topic: str
    msgtype: str
    flags: str
    frames: tuple[str, str] | None = None
    tf_topics: tuple[str, ...] = ()

    def describe(self) -> str:
        """Short human description."""
        if self.frames is not None:
            return f"TF {self.frames[0]} -> {self.frames[1]} ({', '.join(self.tf_topics)})"
        return f"{self.topic} ({self.msgtype.replace('/msg/', '/')})"

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        out: dict[str, Any] = {"topic": self.topic, "type": self.msgtype, "flags": self.flags}
        if self.frames is not None:
            out["frames"] = list(self.frames)
            out["tf_topics"] = list(self.tf_topics)
        return out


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


def _wheel_field(bag: BagSource, info: TopicSummary, path: str | None, flag: str) -> str:
    """The integer field a per-wheel topic is read from (``data`` unless named).

    Raises:
        LogFormatError: the field is not an integer of the topic's type.
    """
    if info.msgtype in TICK_TYPES and path in (None, DEFAULT_TICK_FIELD):
        return DEFAULT_TICK_FIELD
    field = path or DEFAULT_TICK_FIELD
    try:
        typ = leaf_type(bag.fielddefs(info.msgtype), bag.reader_msgtype(info.msgtype), field)
    except LayoutError as err:
        ints = ", ".join(_integer_fields(bag, info.msgtype)) or "none"
        hint = "" if path else f"; name it with {flag} (integer fields: {ints})"
        raise LogFormatError(f"{bag.path}: {info.name} ({flag} {field}): {err}{hint}") from None
    if typ not in INTEGER_BITS:
        ints = ", ".join(_integer_fields(bag, info.msgtype)) or "none"
        raise LogFormatError(
            f"{bag.path}: {info.name}: field {field} ({flag}) is {typ}, not an integer count"
            f" (integer fields: {ints})"
        )
    return field


def _tick_choice(
    bag: BagSource, left: TopicSummary, right: TopicSummary, fields: tuple[str, str]
) -> EncoderChoice:
    types = sorted({left.msgtype, right.msgtype})
    flags = f"--left-topic {left.name} --right-topic {right.name}"
    if fields != (DEFAULT_TICK_FIELD, DEFAULT_TICK_FIELD) or left.msgtype not in TICK_TYPES:
        flags += f" --left-field {fields[0]} --right-field {fields[1]}"
    return EncoderChoice(
        EncoderKind.TICKS, (left.name, right.name), " + ".join(types), *fields, flags
    )


def _is_wheel_topic(bag: BagSource, info: TopicSummary) -> bool:
    """An integer tick topic, or a custom message with an integer ``data`` field."""
    if info.count == 0 or not info.msgtype:
        return False
    if info.msgtype in TICK_TYPES:
        return True
    return not _known_type(info.msgtype) and DEFAULT_TICK_FIELD in _integer_fields(
        bag, info.msgtype
    )


def _swap_side(name: str) -> str:
    return name.replace("left", "right").replace("Left", "Right").replace("LEFT", "RIGHT")


def _tick_pairs(bag: BagSource) -> list[EncoderChoice]:
    wheels = [t for t in bag.topics.values() if _is_wheel_topic(bag, t)]
    lefts = [t for t in wheels if "left" in t.name.lower() and "right" not in t.name.lower()]
    rights = [t for t in wheels if "right" in t.name.lower() and "left" not in t.name.lower()]
    by_name = {t.name: t for t in rights}
    pairs = [(lt, by_name[_swap_side(lt.name)]) for lt in lefts if _swap_side(lt.name) in by_name]
    if not pairs and len(lefts) == 1 and len(rights) == 1:
        pairs = [(lefts[0], rights[0])]
    field = (DEFAULT_TICK_FIELD, DEFAULT_TICK_FIELD)
    return [_tick_choice(bag, lt, rt, field) for lt, rt in pairs if lt.msgtype == rt.msgtype]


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
    if (o.left_field or o.right_field) and not (o.encoder_topic or o.left_topic):
        raise LogFormatError(
            "--left-field/--right-field need --encoder-topic (one message with both counts) or"
            " --left-topic/--right-topic (one message per wheel)"
        )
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
        fields = []
        for flag, name, path, field_flag in (
            ("--left-topic", o.left_topic, o.left_field, "--left-field"),
            ("--right-topic", o.right_topic, o.right_field, "--right-field"),
        ):
            info = _require(bag, name, flag)
            if not info.msgtype or (info.msgtype in REFERENCE_TYPES + (JOINT_STATE,)):
                raise _wrong_type(
                    bag,
                    info,
                    flag,
                    "std_msgs Int16/32/64 or UInt16/32/64, or a message with"
                    f" an integer {field_flag}",
                )
            _require_messages(bag, info, flag)
            fields.append(_wheel_field(bag, info, path, field_flag))
            infos.append(info)
        if infos[0].name == infos[1].name:
            raise LogFormatError("--left-topic and --right-topic name the same topic")
        choice = _tick_choice(bag, infos[0], infos[1], (fields[0], fields[1]))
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


def _tf_reference(bag: BagSource, options: ReadOptions, frames: tuple[str, str]) -> ReferenceChoice:
    """The TF reference of ``--reference-frame`` (the transform topics are read later)."""
    parent, child = frames
    tf_topics = [t for t in bag.topics.values() if t.msgtype == TF_MESSAGE and t.count > 0]
    if options.reference_topic:
        named = _require(bag, options.reference_topic, "--reference-topic")
        if named.msgtype != TF_MESSAGE:
            raise _wrong_type(bag, named, "--reference-topic with --reference-frame", TF_MESSAGE)
        static = [t for t in tf_topics if t.name == "/tf_static" and t.name != named.name]
        tf_topics = [named, *static]
    if not tf_topics:
        raise TopicNotFoundError(
            f"{bag.path}: --reference-frame {parent}:{child} needs tf2_msgs/TFMessage topics"
            f" (/tf, /tf_static) with messages; {_topic_list(bag)}"
        )
    names = tuple(t.name for t in tf_topics)
    dynamic = next((n for n in names if n != "/tf_static"), names[0])
    flags = f"--reference-frame {parent}:{child}"
    if options.reference_topic:
        flags += f" --reference-topic {options.reference_topic}"
    return ReferenceChoice(dynamic, TF_MESSAGE, flags, (parent, child), names)


def _select_reference(
    bag: BagSource, options: ReadOptions, encoder: EncoderChoice | None
) -> tuple[ReferenceChoice | None, tuple[ReferenceChoice, ...], list[str]]:
    if not options.reference:  # --no-reference: no fixes, whatever the log holds
        return None, (), []
    used = set(encoder.topics) if encoder is not None else set()
    if options.reference_frame is not None:
        choice = _tf_reference(bag, options, options.reference_frame)
        return choice, (choice,), []
    if options.reference_topic:
        info = _require(bag, options.reference_topic, "--reference-topic")
        if info.msgtype == TF_MESSAGE:
            raise LogFormatError(
                f"{bag.path}: {info.name} is tf2_msgs/TFMessage; name the frames of the"
                " reference with --reference-frame PARENT:CHILD (e.g. world:base_link)"
            )
        if info.msgtype not in REFERENCE_TYPES:
            raise _wrong_type(
                bag,
                info,
                "--reference-topic",
                "PoseWithCovarianceStamped, PoseStamped, Odometry, NavSatFix or (with"
                " --reference-frame) TFMessage",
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
