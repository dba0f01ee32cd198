"""Byte transports for the qbmove protocol: serial (pyserial), in-memory fake, raw file descriptor.

A transport moves bytes; it knows nothing about frames.  Contract:

* ``write(data)`` sends all bytes (raises :class:`QbmoveConnectionError` when the link is broken);
* ``read(timeout)`` returns the bytes available now, waiting up to ``timeout`` s for the first one;
  ``b''`` means nothing arrived;
* ``close()``; ``lock`` is the one :class:`threading.Lock` of the port, shared by every
  :class:`~soft_ilc_ros.qbmove.bus.QbmoveBus` using it;
* ``name`` describes the link for messages.

:func:`open_transport` builds any of them (``kind='serial' | 'can' | 'fake'``).
"""
from __future__ import annotations

import collections
import errno
import fcntl
import glob
import logging
import os
import select
import struct
import termios
import threading
import time

from soft_ilc_ros.errors import ConfigError

from .errors import QbmoveConnectionError

log = logging.getLogger(__name__)

DEFAULT_BAUD = 2_000_000
ALT_BAUD = 460_800
ASYNC_LOW_LATENCY = 1 << 13        # linux/tty_flags.h
_TIOCGSERIAL = getattr(termios, 'TIOCGSERIAL', 0x541E)
_TIOCSSERIAL = getattr(termios, 'TIOCSSERIAL', 0x541F)
_SERIAL_STRUCT_SIZE = 72           # sizeof(struct serial_struct) on 64-bit Linux (flags at offset 16)


class Transport:
    """Base class; see module docstring for the contract."""

    name = 'transport'

    def __init__(self):
        self.lock = threading.Lock()
        self.bytes_written = 0
        self.bytes_read = 0

    def write(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def read(self, timeout: float) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ------------------------------------------------------------------------------ serial
def set_low_latency(fd: int) -> str:
    """Best effort: set ASYNC_LOW_LATENCY on a real serial tty (like ``setserial low_latency``).

    Never raises; returns a short status text (e.g. ``'low_latency set'`` or the reason it was not).
    FTDI adapters additionally have ``/sys/bus/usb-serial/devices/ttyUSBn/latency_timer``
    (default 16 ms; 1 ms recommended; needs root or a udev rule).
    """
    try:
        buf = bytearray(_SERIAL_STRUCT_SIZE)
        fcntl.ioctl(fd, _TIOCGSERIAL, buf, True)
        flags = struct.unpack_from('i', buf, 16)[0]
        if flags & ASYNC_LOW_LATENCY:
            return 'low_latency already set'
        struct.pack_into('i', buf, 16, flags | ASYNC_LOW_LATENCY)
        fcntl.ioctl(fd, _TIOCSSERIAL, buf)
        return 'low_latency set'
    except OSError as exc:
        return f'low_latency not available ({errno.errorcode.get(exc.errno, exc.errno)})'


def ftdi_latency_note(port: str) -> str:
    """Read the FTDI latency_timer of ``port`` (e.g. /dev/ttyUSB0) if sysfs exposes it."""
    base = os.path.basename(os.path.realpath(port))
    for path in glob.glob(f'/sys/bus/usb-serial/devices/{base}/latency_timer'):
        try:
            with open(path) as f:
                value = int(f.read().strip())
        except (OSError, ValueError):
            continue
        if value > 1:
            return f'{path} = {value} ms (set it to 1 for 1 kHz polling: echo 1 > {path})'
        return f'{path} = {value} ms'
    return ''


class SerialTransport(Transport):
    """Serial link through :func:`serial.serial_for_url` (``/dev/ttyUSB0``, a pty path, ``loop://``...).

    8N1, no flow control, ``baud`` 2 000 000 (460 800 alternative).  On a real tty ASYNC_LOW_LATENCY
    is requested (best effort, see :attr:`low_latency`).
    """

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, low_latency: bool = True):
        super().__init__()
        import serial
        self.name = f'serial {port} @ {baud}'
        try:
            self._ser = serial.serial_for_url(port, baudrate=baud, bytesize=8, parity='N', stopbits=1,
                                              xonxoff=False, rtscts=False, dsrdtr=False, timeout=0,
                                              write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise QbmoveConnectionError(f'cannot open serial port {port!r} at {baud} baud: {exc}') from exc
        self._serial_exc = serial.SerialException
        self.low_latency = 'not a tty'
        fd = getattr(self._ser, 'fd', None)
        if low_latency and isinstance(fd, int) and os.isatty(fd):
            self.low_latency = set_low_latency(fd)
            note = ftdi_latency_note(port)
            if note:
                self.low_latency += '; ' + note
            log.debug('%s: %s', self.name, self.low_latency)

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
            self._ser.flush()
        except (self._serial_exc, OSError, termios.error) as exc:   # tcdrain on a vanished tty
            raise QbmoveConnectionError(f'{self.name}: write of {len(data)} bytes failed: {exc}') from exc
        self.bytes_written += len(data)

    def read(self, timeout: float) -> bytes:
        fd = getattr(self._ser, 'fd', None)
        try:
            if isinstance(fd, int):          # posix port: select + read, no termios reconfiguration per call
                ready, _, _ = select.select([fd], [], [], max(0.0, timeout))
                data = os.read(fd, 4096) if ready else b''
                if ready and not data:
                    raise OSError(errno.EIO, 'device reports readiness to read but returned no data')
            else:                            # URL handlers (loop://, socket://...)
                if self._ser.timeout != timeout:
                    self._ser.timeout = max(0.0, timeout)
                data = self._ser.read(1)
                if data:
                    n = self._ser.in_waiting
                    if n:
                        data += self._ser.read(n)
        except (self._serial_exc, OSError, termios.error, TypeError, ValueError) as exc:
            raise QbmoveConnectionError(f'{self.name}: read failed: {exc}') from exc
        self.bytes_read += len(data)
        return data

    def close(self) -> None:
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing is best effort
            pass


# ------------------------------------------------------------------------------ raw fd (pty master)
class FdTransport(Transport):
    """Transport over a raw file descriptor (used by the emulator on the pty master side)."""

    def __init__(self, fd: int, name: str = 'fd', close_fd: bool = True):
        super().__init__()
        self.fd = fd
        self.name = name
        self._close_fd = close_fd
        self._closed = False

    def write(self, data: bytes) -> None:
        view = memoryview(bytes(data))
        try:
            while view:
                n = os.write(self.fd, view)
                view = view[n:]
        except OSError as exc:
            raise QbmoveConnectionError(f'{self.name}: write failed: {exc}') from exc
        self.bytes_written += len(data)

    def read(self, timeout: float) -> bytes:
        if self._closed:
            raise QbmoveConnectionError(f'{self.name}: closed')
        try:
            ready, _, _ = select.select([self.fd], [], [], max(0.0, timeout))
            if not ready:
                return b''
            data = os.read(self.fd, 4096)
        except (OSError, ValueError) as exc:
            if isinstance(exc, OSError) and exc.errno == errno.EIO:   # pty slave side has no opener
                time.sleep(min(timeout, 0.01))
                return b''
            raise QbmoveConnectionError(f'{self.name}: read failed: {exc}') from exc
        self.bytes_read += len(data)
        return data

    def close(self) -> None:
        if not self._closed and self._close_fd:
            self._closed = True
            try:
                os.close(self.fd)
            except OSError:
                pass


# ------------------------------------------------------------------------------ in-memory fake
class _Pipe:
    """One direction of a fake link: chunks that become readable at a given time."""

    def __init__(self):
        self.cond = threading.Condition()
        self.chunks = collections.deque()      # (ready_time, bytes)
        self.closed = False


class FakeTransport(Transport):
    """One end of an in-memory duplex link made by :func:`fake_pair`.

    ``write(data, delay=0.0)`` makes ``data`` readable at the other end ``delay`` seconds later
    (used by the emulator for delayed-reply fault injection).  ``emulator`` / ``server`` are set by
    :func:`open_transport` when an in-process emulator serves the other end.
    """

    def __init__(self, tx: _Pipe, rx: _Pipe, name: str):
        super().__init__()
        self._tx, self._rx = tx, rx
        self.name = name
        self.emulator = None
        self.server = None
        self.peer: FakeTransport | None = None

    def write(self, data: bytes, delay: float = 0.0) -> None:
        with self._tx.cond:
            if self._tx.closed:
                raise QbmoveConnectionError(f'{self.name}: link closed')
            self._tx.chunks.append((time.monotonic() + delay, bytes(data)))
            self._tx.cond.notify_all()
        self.bytes_written += len(data)

    def read(self, timeout: float) -> bytes:
        deadline = time.monotonic() + max(0.0, timeout)
        out = bytearray()
        with self._rx.cond:
            while True:
                now = time.monotonic()
                while self._rx.chunks and self._rx.chunks[0][0] <= now:
                    out += self._rx.chunks.popleft()[1]
                if out:
                    break
                if self._rx.closed:
                    raise QbmoveConnectionError(f'{self.name}: link closed')
                wait = deadline - now
                if self._rx.chunks:
                    wait = min(wait, self._rx.chunks[0][0] - now)
                if wait <= 0 and deadline <= now:
                    break
                self._rx.cond.wait(max(wait, 0.0005))
        self.bytes_read += len(out)
        return bytes(out)

    def close(self) -> None:
        if self.server is not None:
            server, self.server = self.server, None
            server.stop()
        for pipe in (self._tx, self._rx):
            with pipe.cond:
                pipe.closed = True
                pipe.cond.notify_all()


def fake_pair(name: str = 'fake') -> tuple[FakeTransport, FakeTransport]:
    """Two connected in-memory transports ``(host_end, device_end)``; bytes written to one are read at the other."""
    a, b = _Pipe(), _Pipe()
    host = FakeTransport(a, b, f'{name} (host end)')
    dev = FakeTransport(b, a, f'{name} (device end)')
    host.peer, dev.peer = dev, host
    return host, dev


def open_transport(kind: str = 'serial', port: str | None = None, baud: int = DEFAULT_BAUD,
                   can_interface: str = 'socketcan', can_channel: str = 'can0', can_base_id: int | None = None,
                   ids=(1,), emulator=None, **kwargs) -> Transport:
    """Open a transport.

    Parameters
    ----------
    kind : {'serial', 'can', 'fake'}
        ``serial``: ``port`` (device path, pty path or pyserial URL such as ``loop://``) at ``baud``.
        ``can``: python-can bus ``can_interface`` / ``can_channel`` (see :mod:`.can_transport`).
        ``fake``: in-memory link served by an in-process emulator (``emulator`` or a new one for ``ids``).
    """
    if kind == 'serial':
        if not port:
            raise ConfigError("port: required for kind='serial' (e.g. /dev/ttyUSB0), got nothing")
        if int(baud) <= 0:
            raise ConfigError(f'baud: must be > 0 (2000000 or 460800 for qbmove), got {baud!r}')
        return SerialTransport(port, int(baud), **kwargs)
    if kind == 'can':
        from .can_transport import DEFAULT_BASE_ID, CanTransport
        return CanTransport(interface=can_interface, channel=can_channel,
                            base_id=DEFAULT_BASE_ID if can_base_id is None else can_base_id, **kwargs)
    if kind == 'fake':
        from .emulator import QbmoveEmulator
        emu = emulator if emulator is not None else QbmoveEmulator(ids=ids, **kwargs)
        host, dev = fake_pair()
        host.emulator = emu
        host.server = emu.serve(dev)
        return host
    raise ConfigError(f"kind: must be one of 'serial', 'can', 'fake', got {kind!r}")
