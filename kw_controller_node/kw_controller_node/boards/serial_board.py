"""The board over a serial port (pyserial), with the framing of :mod:`kw_controller_node.protocol.serial_frames`.

The port is opened by path; if it is missing or fails (a USB adapter pulled out, the other end of
a pty closed) the worker closes it and opens the same path again every ``reconnect_interval``
seconds. Stale bytes buffered while the link was down are discarded on reopening.
"""
from __future__ import annotations

from typing import Optional

import serial

from kw_controller_node.boards.events import Listener
from kw_controller_node.boards.wire import WireAdapter
from kw_controller_node.protocol import serial_frames
from kw_controller_node.protocol.messages import Message
from kw_controller_node.transport import LinkDown


class SerialBoard(WireAdapter):
    """A board on a serial port (a :class:`~.wire.WireAdapter`).

    Args:
        port: the device path (``/dev/ttyUSB0``, a pty slave, or a link to one).
        listener: see :class:`~.wire.WireAdapter`.
        baudrate: line speed in bit/s (8N1). A pty ignores it.
        **kwargs: heartbeat and reconnect timing, see :class:`~.wire.WireAdapter`.
    """

    def __init__(self, port: str, listener: Listener, *, baudrate: int = 115200, **kwargs: float) -> None:
        if not port:
            raise ValueError("port: expected a device path, got an empty string")
        if baudrate not in serial.Serial.BAUDRATES and not 50 <= baudrate <= 4_000_000:
            raise ValueError(f"baudrate: expected a standard rate in bit/s, got {baudrate!r}")
        super().__init__(listener, **kwargs)
        self.port = port
        self.baudrate = int(baudrate)
        self.decoder = serial_frames.SerialDecoder()
        self._serial: Optional[serial.Serial] = None

    def _connect(self) -> None:
        try:
            ser = serial.Serial(self.port, self.baudrate, timeout=self.read_timeout, write_timeout=0.5)
            ser.reset_input_buffer()
        except (serial.SerialException, ValueError) as exc:
            raise LinkDown(f"cannot open {self.port}: {exc}") from exc
        self._serial = ser
        self.decoder.clear()  # a half frame from before the reconnect is gone

    def _disconnect(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
        self._count_bad()

    def _read(self, timeout: float) -> list[Message]:
        ser = self._serial
        if ser is None:
            raise LinkDown(f"{self.port} is closed")
        try:
            first = ser.read(1)  # blocks up to the port timeout
            data = first + (ser.read(ser.in_waiting) if first and ser.in_waiting else b"")
        except (serial.SerialException, OSError, TypeError) as exc:
            # TypeError: pyserial's read after the fd was closed underneath it.
            raise LinkDown(f"read from {self.port}: {exc}") from exc
        if not data:
            return []
        msgs = self.decoder.feed(data)
        self._count_bad()
        return msgs

    def _count_bad(self) -> None:
        self.stats.bad_frames = self.decoder.stats.bad_frames

    def _write(self, msg: Message) -> None:
        ser = self._serial
        if ser is None:
            raise LinkDown(f"{self.port} is closed")
        try:
            ser.write(serial_frames.encode(msg))
        except (serial.SerialException, OSError) as exc:
            raise LinkDown(f"write to {self.port}: {exc}") from exc
