"""What every replay device shares: a time-ordered list of recorded messages played back by stamp."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

from trenchbot.core.kinds import Device
from trenchbot.core.messages import Header, ImuSample, LaserScan, Message, WheelOdometry, stamp_of


class Playback(Device):
    """Base of the replay devices: ``on_configure`` fills ``self.messages`` (in stamp order);
    ``read(until)`` hands them out up to ``until``; the device is finished when all are out."""

    finite: ClassVar[bool] = True
    messages: list[Message]
    _next: int

    def read(self, until: float) -> Sequence[Message]:
        start = self._next
        while self._next < len(self.messages) and stamp_of(self.messages[self._next]) <= until + 1e-9:
            self._next += 1
        return self.messages[start : self._next]

    def finished(self) -> bool:
        return self._next >= len(self.messages)

    @property
    def duration(self) -> float:
        return stamp_of(self.messages[-1]) - stamp_of(self.messages[0]) if self.messages else 0.0


def shift_stamp(message: Message, offset: float) -> Message:
    """The same message with its stamp moved back by ``offset`` seconds (scans are changed in place)."""
    if offset == 0.0:
        return message
    if isinstance(message, LaserScan):
        message.header = Header(message.header.stamp - offset, message.header.frame_id)
        return message
    if isinstance(message, ImuSample):
        return ImuSample(Header(message.header.stamp - offset, message.header.frame_id), message.angular_velocity,
                         message.linear_acceleration, message.orientation, message.temperature_c)
    if isinstance(message, WheelOdometry):
        return WheelOdometry(Header(message.header.stamp - offset, message.header.frame_id), message.pose,
                             message.linear, message.angular, message.left_ticks, message.right_ticks)
    return message
