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
sensor_msgs/JointState as serialized CDR bytes, built without a message object.

On the control path every microsecond of Python counts (a 500 Hz loop, 2 cores, the GIL):
building a ``JointState`` object and letting rclpy serialize it costs tens of microseconds,
most of it for the joint names, which never change.  :class:`JointStateEncoder` lays out the
names once and then only packs the stamp and the three arrays.  The bytes are what
``rclpy.serialization.serialize_message`` returns for the same message with rmw_fastrtps /
rmw_cyclonedds (plain CDR, little endian: the 4-byte encapsulation header ``00 01 00 00``, then
each field aligned to its size from the end of the header, 8-byte doubles on 8); a publisher
sends them with ``publish(bytes)`` (rclpy's ``publish_raw``) or
:func:`soft_ilc_ros.nodes.ros_common.publish_releasing_gil`, and a bag stores them as they are.
The test suite checks the encoding against rclpy's serializer on random messages (hypothesis).
No rclpy import here.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

#: Encapsulation header of little-endian plain CDR (CDR_LE), as the ROS 2 serializers write it.
CDR_LE_HEADER = b'\x00\x01\x00\x00'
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
