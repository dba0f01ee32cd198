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
JointStateEncoder / JointStateDecoder: the bytes are the JointState they stand for.

Checked on random messages (hypothesis) against rclpy's own deserializer (rmw_fastrtps, what a
subscriber does with them) and rosbags' (what a bag reader does with a recording), and on a
few fixed layouts byte for byte except for the padding, which rclpy leaves uninitialized.
"""
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from soft_ilc_ros.driver.joint_state_cdr import (CDR_LE_HEADER, JointStateDecoder,
                                                 JointStateEncoder)
from soft_ilc_ros.errors import CdrError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
# ROS strings are C strings: no NUL inside
text_st = st.text(st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                  max_size=12)      # ROS strings: UTF-8 C strings (no surrogates, no NUL)
names_st = st.lists(text_st, max_size=8)
floats_st = st.lists(st.floats(allow_nan=False, width=64), max_size=9)


def message(names, frame, sec, nanosec, p, v, e) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nanosec, frame
    m.name, m.position, m.velocity, m.effort = list(names), list(p), list(v), list(e)
    return m


def same(m: JointState, names, frame, sec, nanosec, p, v, e) -> bool:
    return (list(m.name) == list(names) and m.header.frame_id == frame
            and (m.header.stamp.sec, m.header.stamp.nanosec) == (sec, nanosec)
            and list(m.position) == list(p) and list(m.velocity) == list(v)
            and list(m.effort) == list(e))


@settings(max_examples=300, deadline=None)
@given(names=names_st, frame=text_st, sec=st.integers(-2**31, 2**31 - 1),
       nanosec=st.integers(0, 999_999_999), p=floats_st, v=floats_st, e=floats_st)
def test_rclpy_and_rosbags_read_back_what_was_encoded(names, frame, sec, nanosec, p, v, e):
    data = JointStateEncoder(names, frame).encode(sec, nanosec, p, v, e)
    assert data[:4] == CDR_LE_HEADER
    assert same(deserialize_message(data, JointState), names, frame, sec, nanosec, p, v, e)
    assert same(TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState'),
                names, frame, sec, nanosec, p, v, e)
    # and what rclpy serializes reads back the same
    ref = serialize_message(message(names, frame, sec, nanosec, p, v, e))
    assert deserialize_message(ref, JointState) == deserialize_message(data, JointState)


@pytest.mark.parametrize('names, frame, p, v, e', [
    (['a', 'bb', 'ccc'], '', [1.0, 2.0, 3.0], [], []),
    ([], '', [], [], []),
    (['qbmove1_shaft_joint', 'qbmove1_motor_1_joint'], 'base', [0.1, 0.2], [0.3, 0.4],
     [0.5, 0.6]),
])
def test_same_bytes_as_rclpy_except_padding(names, frame, p, v, e):
    data = JointStateEncoder(names, frame).encode(12, 34, p, v, e)
    ref = serialize_message(message(names, frame, 12, 34, p, v, e))[:len(data)]
    # the fields are where rclpy puts them; only padding bytes (rclpy: uninitialized) differ
    assert deserialize_message(ref, JointState) == deserialize_message(data, JointState)
    differ = [i for i, (a, b) in enumerate(zip(data, ref)) if a != b]
    assert all(data[i] == 0 for i in differ), differ


def test_encode_ns_splits_the_stamp_and_takes_numpy_arrays():
    enc = JointStateEncoder(['j1', 'j2'])
    data = enc.encode_ns(5_000_000_123, np.array([0.5, -1.25]), np.zeros(2), [])
    m = deserialize_message(data, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (5, 123)
    assert list(m.position) == [0.5, -1.25] and list(m.velocity) == [0.0, 0.0]
    assert list(m.effort) == [] and list(m.name) == ['j1', 'j2']


@settings(max_examples=300, deadline=None)
@given(names=names_st, frame=text_st, sec=st.integers(-2**31, 2**31 - 1),
       nanosec=st.integers(0, 999_999_999), p=floats_st, v=floats_st, e=floats_st,
       ours=st.booleans())
def test_decoder_reads_ours_and_rclpys_bytes(names, frame, sec, nanosec, p, v, e, ours):
    """Decode what the encoder or rclpy wrote (rclpy's padding bytes are uninitialized)."""
    data = (JointStateEncoder(names, frame).encode(sec, nanosec, p, v, e) if ours
            else serialize_message(message(names, frame, sec, nanosec, p, v, e)))
    dec = JointStateDecoder()
    for _ in range(2):                               # the second time from the cached names
        m = dec.decode(data)
        assert (m.sec, m.nanosec, m.frame_id, m.name) == (sec, nanosec, frame, list(names))
        assert m.position.tolist() == list(p) and m.velocity.tolist() == list(v)
        assert m.effort.tolist() == list(e)
        assert m.stamp == pytest.approx(sec + 1e-9 * nanosec)


def test_decoder_follows_changing_names_and_the_big_endian_order():
    dec = JointStateDecoder()
    a = dec.decode(JointStateEncoder(['a', 'b']).encode(1, 2, [1.0, 2.0]))
    b = dec.decode(JointStateEncoder(['a', 'c']).encode(1, 2, [3.0, 4.0]))
    assert a.name == ['a', 'b'] and b.name == ['a', 'c'] and b.position.tolist() == [3.0, 4.0]
    # the same message in big-endian CDR (encapsulation 00 00), built by hand
    import struct
    be = (b'\x00\x00\x00\x00' + struct.pack('>iI', 7, 8) + struct.pack('>I', 1) + b'\x00'
          + b'\x00' * 3 + struct.pack('>I', 1) + struct.pack('>I', 2) + b'x\x00' + b'\x00' * 2
          + struct.pack('>I', 1) + struct.pack('>d', 0.25)         # payload offset 32: aligned
          + struct.pack('>I', 0) + struct.pack('>I', 0))
    m = dec.decode(be)
    assert (m.sec, m.nanosec, m.name, m.position.tolist()) == (7, 8, ['x'], [0.25])
    assert m.velocity.tolist() == [] and m.effort.tolist() == []


@settings(max_examples=400, deadline=None)
@given(data=st.binary(max_size=120), cut=st.integers(0, 200), flip=st.integers(0, 200))
def test_bad_bytes_raise_cdr_error_only(data, cut, flip):
    """Truncated, garbled or random bytes: CdrError (what was expected, what came) only."""
    good = bytearray(JointStateEncoder(['qbmove1_shaft_joint', 'j2'], 'f').encode(
        3, 4, [0.5, 1.5], [0.1, 0.2], [1.0]))
    samples = [data, bytes(good[:cut % (len(good) + 1)])]
    if flip < len(good):
        good[flip] ^= 0xFF
        samples.append(bytes(good))
    for sample in samples:
        try:
            JointStateDecoder().decode(sample)
        except CdrError as exc:
            text = str(exc)
            assert text.startswith('JointState CDR') and 'expected' in text and 'got' in text
