"""qbrobotics qbmove protocol (pure Python, no rclpy): codec, transports, bus/device layer, emulator.

Typical use::

    from soft_ilc_ros.qbmove import QbmoveBus, QbmoveDevice, open_transport
    bus = QbmoveBus(open_transport('serial', port='/dev/ttyUSB0'), timeout=0.2, max_repeats=2)
    dev = QbmoveDevice(bus, 1); dev.configure(); dev.activate()
    q, theta1, theta2, currents = dev.read_state()
    dev.command(r=0.3, d=0.1)
"""
from .bus import DeviceCounters, QbmoveBus
from .codec import Frame, FrameParser, decode_frame, encode_frame
from .commands import Command, DeviceInfo, ParamTable, parse_info
from .device import DeviceState, QbmoveDevice
from .errors import (ChecksumError, DeviceRefusedError, QbmoveConnectionError, QbmoveError, QbmoveProtocolError,
                     QbmoveTimeoutError)
from .transport import open_transport

__all__ = ['QbmoveBus', 'DeviceCounters', 'QbmoveDevice', 'DeviceState', 'Frame', 'FrameParser', 'encode_frame',
           'decode_frame', 'Command', 'ParamTable', 'DeviceInfo', 'parse_info', 'open_transport', 'QbmoveError',
           'QbmoveConnectionError', 'QbmoveTimeoutError', 'QbmoveProtocolError', 'ChecksumError',
           'DeviceRefusedError']
