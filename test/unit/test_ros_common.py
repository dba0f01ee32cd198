"""ros_common message helpers (no DDS needed)."""
import math

from sensor_msgs.msg import JointState

from soft_ilc_ros.nodes.ros_common import build_joint_state, ns_to_stamp, parse_joint_state, stamp_to_ns


def test_stamp_round_trip():
    for t in (0, 1, 999_999_999, 1_000_000_000, 1_797_275_822_306_041_704):
        s = ns_to_stamp(t)
        assert 0 <= s.nanosec < 1_000_000_000
        assert stamp_to_ns(s) == t


def test_joint_state_build_and_parse():
    msg = build_joint_state(1_500_000_000, ['a', 'b'], [0.1, 0.2], [1.0, 2.0], [3.0, 4.0], frame_id='f')
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (1, 500_000_000, 'f')
    p = parse_joint_state(msg)
    assert p.t_ns == 1_500_000_000 and p.names == ['a', 'b']
    assert p.as_dict() == {'a': 0.1, 'b': 0.2} and p.as_dict('effort') == {'a': 3.0, 'b': 4.0}


def test_parse_fills_missing_fields_with_nan():
    msg = JointState()
    msg.name = ['a', 'b']
    msg.position = [0.5]
    p = parse_joint_state(msg)
    assert p.position[0] == 0.5 and math.isnan(p.position[1])
    assert all(math.isnan(v) for v in p.velocity + p.effort)
