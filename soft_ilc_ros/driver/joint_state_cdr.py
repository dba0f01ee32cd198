# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.

"""
sensor_msgs/JointState as serialized CDR bytes, built and read without a message object.

On the control path every microsecond of Python counts (a 500 Hz loop, 2 cores, the GIL):
building a ``JointState`` object and letting rclpy serialize it costs tens of microseconds,
most of it for the joint names, which never change.  :class:`JointStateEncoder` lays out the
names once and then only packs the stamp and the three arrays.  The bytes are what
``rclpy.serialization.serialize_message`` returns for the same message with rmw_fastrtps /
rmw_cyclonedds (plain CDR, little endian: the 4-byte encapsulation header ``00 01 00 00``, then
each field aligned to its size from the end of the header, 8-byte doubles on 8); a publisher
sends them with ``publish(bytes)`` (rclpy's ``publish_raw``) or
:func:`soft_ilc_ros.nodes.ros_common.publish_releasing_gil`, and a bag stores them as they are.

:class:`JointStateDecoder` reads such bytes back (a subscription with ``raw=True`` hands them over
without rclpy building a message): the arrays as numpy views of the bytes, the names parsed once
and reused while the bytes of the name block stay the same.  Both byte orders of plain CDR are
read; anything else (another encapsulation, a truncated or inconsistent buffer) raises
:class:`~soft_ilc_ros.errors.CdrError` saying what was expected and what came.  The test suite
checks both directions against rclpy's serializer and rosbags' reader on random messages
(hypothesis).  No rclpy import here.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from soft_ilc_ros.errors import CdrError

#: Encapsulation header of little-endian plain CDR (CDR_LE), as the ROS 2 serializers write it.
CDR_LE_HEADER = b'\x00\x01\x00\x00'
#: Encapsulation identifiers read: plain CDR big endian (0x0000) and little endian (0x0001).
_BYTE_ORDERS = {b'\x00\x00': '>', b'\x00\x01': '<'}


def is_plain_cdr(data) -> bool:
    """Whether ``data`` starts with an encapsulation :class:`JointStateDecoder` reads."""
    return bytes(data[:2]) in _BYTE_ORDERS


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_ZEROS = bytes(8)


def _pad(offset: int, align: int) -> int:
    return -offset % align


def _string(text: str, offset: int) -> bytes:
    """CDR string at payload ``offset``: aligned length (with the NUL), bytes, NUL."""
    data = text.encode('utf-8')
    return _ZEROS[:_pad(offset, 4)] + _U32.pack(len(data) + 1) + data + b'\x00'


class JointStateEncoder:
    """
    Serialize JointState messages with fixed ``names`` and ``frame_id``.

    Parameters
    ----------
    names : sequence of str
        The ``name`` field of every message.
    frame_id : str
        The ``header.frame_id`` of every message.

    """

    def __init__(self, names: Sequence[str], frame_id: str = ''):
        self.names = [str(n) for n in names]
        self.frame_id = str(frame_id)
        off = 8                                   # header.stamp: int32 sec, uint32 nanosec
        block = _string(self.frame_id, off)
        off += len(block)
        parts = [block, _ZEROS[:_pad(off, 4)], _U32.pack(len(self.names))]
        off += _pad(off, 4) + 4
        for name in self.names:
            part = _string(name, off)
            parts.append(part)
            off += len(part)
        #: the bytes from header.frame_id to the end of ``name`` (fixed)
        self._fixed = b''.join(parts)
        self._after_names = 8 + len(self._fixed)    # payload offset of ``position``

    def encode(self, sec: int, nanosec: int, position, velocity=(), effort=()) -> bytes:
        """
        Return the serialized message (encapsulation header included).

        ``sec``, ``nanosec``: the stamp; ``position``, ``velocity``, ``effort``: float
        sequences or arrays (any length; empty ones are empty sequences).
        """
        out = [CDR_LE_HEADER, _STAMP.pack(int(sec), int(nanosec)), self._fixed]
        off = self._after_names
        for values in (position, velocity, effort):
            data = np.asarray(values, dtype='<f8').tobytes()
            n = len(data) // 8
            pad = _pad(off, 4)
            out += [_ZEROS[:pad], _U32.pack(n)]
            off += pad + 4
            if n:
                pad = _pad(off, 8)
                out += [_ZEROS[:pad], data]
                off += pad + len(data)
        return b''.join(out)

    def encode_ns(self, t_ns: int, position, velocity=(), effort=()) -> bytes:
        """:meth:`encode` with the stamp given in integer nanoseconds."""
        sec, nanosec = divmod(int(t_ns), 1_000_000_000)
        return self.encode(sec, nanosec, position, velocity, effort)


class JointStateView:
    """
    A decoded JointState: the fields a control loop reads (arrays are read-only views).

    Attributes
    ----------
    sec, nanosec : int
        ``header.stamp``.
    frame_id : str
        ``header.frame_id``.
    name : list of str
        Joint names (shared between the views of one decoder while they do not change: do not
        modify).
    position, velocity, effort : numpy.ndarray
        float64 arrays, views of the decoded bytes.

    """

    __slots__ = ('sec', 'nanosec', 'frame_id', 'name', 'position', 'velocity', 'effort')

    def __init__(self, sec, nanosec, frame_id, name, position, velocity, effort):
        self.sec, self.nanosec, self.frame_id = sec, nanosec, frame_id
        self.name, self.position, self.velocity, self.effort = name, position, velocity, effort

    @property
    def stamp(self) -> float:
        """``header.stamp`` in seconds."""
        return self.sec + 1e-9 * self.nanosec


class JointStateDecoder:
    """Read serialized JointState bytes (plain CDR, either byte order) as JointStateViews."""

    def __init__(self):
        self._block = None           # (byte order, bytes of frame_id + names, frame_id, names)

    def decode(self, data) -> JointStateView:
        """
        Decode one message; raises :class:`~soft_ilc_ros.errors.CdrError` on bad bytes.

        Parameters
        ----------
        data : bytes-like
            The serialized message, encapsulation header included.

        """
        data = bytes(data) if not isinstance(data, bytes) else data
        n = len(data)
        if n < 12:
            raise CdrError(f'JointState CDR: expected at least 12 bytes (encapsulation header and '
                           f'stamp), got {n}')
        order = _BYTE_ORDERS.get(data[:2])
        if order is None:
            raise CdrError(f'JointState CDR: expected the encapsulation of plain CDR (00 00 or '
                           f'00 01), got {data[:2].hex(" ")}')
        sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
        block = self._block
        if block is not None and block[0] == order and data.startswith(block[1], 12):
            frame_id, names = block[2], block[3]
            off = 12 + len(block[1])
        else:
            off = 12
            frame_id, off = self._read_string(data, off, order, 'header.frame_id')
            count, off = self._read_count(data, off, order, 'name', 5)   # >= 5 bytes each
            names = []
            for i in range(count):
                text, off = self._read_string(data, off, order, f'name[{i}]')
                names.append(text)
            self._block = (order, data[12:off], frame_id, names)
        arrays = []
        for field in ('position', 'velocity', 'effort'):
            count, off = self._read_count(data, off, order, field, 8)
            if count:
                off += _pad(off - 4, 8)
                end = off + 8 * count
                if end > n:
                    raise CdrError(f'JointState CDR: {field} holds {count} doubles, expected '
                                   f'{8 * count} bytes at offset {off}, got {max(n - off, 0)}')
                arrays.append(np.frombuffer(data, dtype=order + 'f8', count=count, offset=off))
                off = end
            else:
                arrays.append(np.empty(0))
        return JointStateView(sec, nanosec, frame_id, names, *arrays)

    @staticmethod
    def _read_length(data: bytes, off: int, order: str, field: str):
        """Read the aligned uint32 length of ``field`` at ``off``: (length, next offset)."""
        off += _pad(off - 4, 4)
        if off + 4 > len(data):
            raise CdrError(f'JointState CDR: expected the length of {field} at offset {off}, '
                           f'got the end of the {len(data)} bytes')
        (value,) = struct.unpack_from(order + 'I', data, off)
        return value, off + 4

    @classmethod
    def _read_count(cls, data: bytes, off: int, order: str, field: str, size: int):
        """Read a sequence length at ``off``; check ``size``-byte elements fit in what is left."""
        count, off = cls._read_length(data, off, order, field)
        if count * size > len(data) - off:
            raise CdrError(f'JointState CDR: {field}: expected at most '
                           f'{(len(data) - off) // size} elements in the {len(data) - off} bytes '
                           f'left at offset {off}, got a length of {count}')
        return count, off

    @classmethod
    def _read_string(cls, data: bytes, off: int, order: str, field: str):
        """Read an aligned CDR string (length with its NUL, bytes, NUL) at ``off``."""
        size, off = cls._read_length(data, off, order, field)
        if size == 0 or off + size > len(data):
            raise CdrError(f'JointState CDR: {field}: expected a string length (with its NUL) '
                           f'of 1 to {len(data) - off} bytes at offset {off}, got {size}')
        raw = data[off:off + size - 1]
        if data[off + size - 1] != 0:
            raise CdrError(f'JointState CDR: {field}: expected a NUL terminator at offset '
                           f'{off + size - 1}, got 0x{data[off + size - 1]:02x}')
        try:
            return raw.decode('utf-8'), off + size
        except UnicodeDecodeError as exc:
            raise CdrError(f'JointState CDR: {field}: expected UTF-8 text, got {raw[:16]!r} '
                           f'({exc.reason})') from exc
