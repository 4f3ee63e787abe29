"""Records passed between the log sources and the stream builders.

A source is asked for a few topics (:class:`TopicRequest`: which fields, under which names) and
answers with one :class:`RawTopic` per topic: the log time of every message, its header stamp when
asked for, and one column per requested field. Everything here is plain data; reading happens in
:mod:`agpipe.logs.rosbag` and :mod:`agpipe.logs.ulog`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = [
    "ACCELERATION",
    "ANGULAR_RATE",
    "ATTITUDE",
    "POSITION",
    "VELOCITY",
    "FieldSource",
    "FloatArray",
    "Int64Array",
    "RawTopic",
    "ReadResult",
    "TopicInfo",
    "TopicRequest",
]

Int64Array = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

# The x, y, z value names the pose and imu slots provide, which are also the columns of the
# pose and imu tables (schemas/pose.json, schemas/imu.json), and roll, pitch, yaw of both.
POSITION = ("x_m", "y_m", "z_m")
VELOCITY = ("vx_mps", "vy_mps", "vz_mps")
ANGULAR_RATE = ("wx_radps", "wy_radps", "wz_radps")
ACCELERATION = ("ax_mps2", "ay_mps2", "az_mps2")
ATTITUDE = ("roll_rad", "pitch_rad", "yaw_rad")


class FieldSource(NamedTuple):
    """Where one value lives in a message, and the factor that converts it to agpipe's unit.

    ``path`` is a dotted attribute path with an optional trailing index, as the message
    definition names it: ``pose.pose.position.x``, ``status.status``, ``q[0]``. ULog fields use
    pyulog's flattened names (``q[0]``, ``gyro_rad[2]``), which read the same way.
    """

    path: str
    scale: float = 1.0


class TopicInfo(NamedTuple):
    """A topic of a log: its name, message type and number of messages (-1 when unknown)."""

    topic: str
    msgtype: str
    messages: int


class TopicRequest(NamedTuple):
    """What to read from one topic.

    ``values`` maps an input name (``voltage_v``, ``qx``) to the places the number may live, tried
    in order; the first one the message definition has is used, and an input none of them
    matches comes back as NaN. ``texts`` does the same for string fields (``frame_id``, ``mode``).
    ``stamp`` is the path of a ``builtin_interfaces/Time`` field (``header.stamp``) or ``None``.
    """

    slot: str
    topic: str
    msgtype: str
    values: Mapping[str, tuple[FieldSource, ...]]
    texts: Mapping[str, tuple[FieldSource, ...]] = {}
    stamp: str | None = None


@dataclass(frozen=True, eq=False)
class RawTopic:
    """The messages of one topic as columns, in the order the log holds them.

    ``log_ns`` is the time the log recorded each message (ns since the Unix epoch, UTC; for ULog
    the sample time shifted to UTC when the log allows it), ``stamp_ns`` the header stamp in the
    same unit (0 where unset), ``values`` one float64 column per requested input, ``texts`` one
    string per message per text input, ``resolved`` the path each input was read from ("" when
    the message has none of the requested fields), ``clock`` what ``log_ns`` is, in words.
    """

    slot: str
    topic: str
    msgtype: str
    log_ns: Int64Array
    stamp_ns: Int64Array | None
    values: Mapping[str, FloatArray]
    texts: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    resolved: Mapping[str, str] = field(default_factory=dict)
    clock: str = "log time"

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])


class ReadResult(NamedTuple):
    """What a source read: one :class:`RawTopic` per requested slot, what went wrong
    (``warnings``), what was done (``notes``), and whether the times are UTC."""

    topics: dict[str, RawTopic]
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    utc: bool = True
