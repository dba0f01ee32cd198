"""Exception hierarchy of the qbmove protocol layer.

Every error is rooted at :class:`QbmoveError`, itself a :class:`soft_ilc_ros.errors.SoftIlcError`.
Messages say what was expected and what arrived, e.g.
``device 2: expected reply to GET_MEASUREMENTS (132) with 6-byte payload within 0.2 s, got 3 bytes 3A 3A 02``.
"""
from soft_ilc_ros.errors import SoftIlcError


class QbmoveError(SoftIlcError):
    """Base class of every error raised by :mod:`soft_ilc_ros.qbmove`."""


class QbmoveConnectionError(QbmoveError, ConnectionError):
    """The port / CAN bus could not be opened, or it broke while in use."""


class QbmoveTimeoutError(QbmoveError, TimeoutError):
    """No (valid) reply arrived within the timeout, after all repeats."""


class QbmoveProtocolError(QbmoveError):
    """Bytes arrived that do not form the expected reply (bad length, wrong command, unparsable text)."""


class ChecksumError(QbmoveProtocolError):
    """A frame's XOR checksum does not match its command and payload."""


class DeviceRefusedError(QbmoveError):
    """The device (or the library on its behalf) refused a command.

    Examples: activation refused because an encoder reads beyond +-26000 internal ticks, a NACK
    reply, a parameter change requested while the motors are active.
    """


def hexdump(data: bytes, limit: int = 32) -> str:
    """Bytes as ``3A 3A 01`` (truncated after ``limit`` bytes with a ``…(+n)`` tail)."""
    data = bytes(data)
    text = ' '.join(f'{b:02X}' for b in data[:limit])
    if len(data) > limit:
        text += f' …(+{len(data) - limit})'
    return text
