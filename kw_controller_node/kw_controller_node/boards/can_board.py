"""The board on a CAN bus (python-can), with the ids and payloads of :mod:`kw_controller_node.protocol.can_frames`.

Any python-can interface works by name: ``socketcan`` on the robot, ``virtual`` (one process),
``udp_multicast`` (several processes on one host or LAN), ``serial`` (a serial-CAN bridge), etc.
Frames arrive through a ``can.Notifier``. Error frames, remote frames and other nodes' ids are
skipped and counted. A bus that raises on send, a notifier whose listener saw an exception or
whose thread died, make the worker shut both down and build new ones; a board heartbeat
missing for ``heartbeat_timeout`` seconds is a lost link (see :mod:`.wire`). The bus is made by
:func:`kw_controller_node.transport.make_bus`, as the emulated board makes its own.
"""
from __future__ import annotations

import queue
import threading
from typing import Any, Optional

import can

from kw_controller_node.boards.events import Listener
from kw_controller_node.boards.wire import WireAdapter
from kw_controller_node.protocol import can_frames
from kw_controller_node.protocol.messages import Message
from kw_controller_node.transport import LinkDown, make_bus


class _QueueListener(can.Listener):
    """Notifier listener: frames into a queue, the first error kept for the worker."""

    def __init__(self) -> None:
        self.frames: "queue.Queue[can.Message]" = queue.Queue()
        self.error: Optional[BaseException] = None

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.put(msg)

    def on_error(self, exc: Exception) -> None:
        self.error = exc


class CanBoard(WireAdapter):
    """A board on a python-can bus (a :class:`~.wire.WireAdapter`).

    Args:
        interface: python-can interface name (``socketcan``, ``virtual``, ``udp_multicast``, ...).
        channel: the interface's channel (``can0``, a virtual channel name, a multicast group).
        listener: see :class:`~.wire.WireAdapter`.
        base_id: the board's base CAN id (a multiple of 0x10).
        bus_kwargs: extra keyword arguments for ``can.Bus`` (``bitrate``, ``port``, ...).
        **kwargs: heartbeat and reconnect timing, see :class:`~.wire.WireAdapter`.
    """

    def __init__(self, interface: str, channel: Any, listener: Listener, *,
                 base_id: int = can_frames.DEFAULT_BASE_ID, bus_kwargs: Optional[dict] = None,
                 **kwargs: float) -> None:
        if not interface:
            raise ValueError("interface: expected a python-can interface name, got an empty string")
        super().__init__(listener, **kwargs)
        self.interface = interface
        self.channel = channel
        self.bus_kwargs = dict(bus_kwargs or {})
        self.decoder = can_frames.CanDecoder(base_id)
        self.base_id = base_id
        self._bus: Optional[can.BusABC] = None
        self._notifier: Optional[can.Notifier] = None
        self._rx: Optional[_QueueListener] = None
        self.rebuilds = 0

    @property
    def bus(self) -> Optional[can.BusABC]:
        """The live bus (None while disconnected); tests use it to break the link on purpose."""
        return self._bus

    @property
    def notifier(self) -> Optional[can.Notifier]:
        """The live notifier (None while disconnected)."""
        return self._notifier

    def _connect(self) -> None:
        bus = make_bus(self.interface, self.channel, **self.bus_kwargs)
        rx = _QueueListener()
        try:
            notifier = can.Notifier(bus, [rx], timeout=self.read_timeout)
        except Exception as exc:  # python-can raises various types here; the bus must not leak
            bus.shutdown()
            raise LinkDown(f"cannot start a notifier on {self.interface!r}: {exc}") from exc
        if self.stats.connects:
            self.rebuilds += 1
        self._bus, self._notifier, self._rx = bus, notifier, rx

    def _disconnect(self) -> None:
        notifier, bus = self._notifier, self._bus
        self._notifier = self._bus = self._rx = None
        for stop in ((lambda: notifier.stop(timeout=1.0)) if notifier else None,
                     bus.shutdown if bus else None):
            if stop is not None:
                try:
                    stop()
                except Exception:  # shutting down a broken bus may fail in any way; it is gone anyway
                    pass

    def _notifier_dead(self) -> Optional[str]:
        rx, notifier = self._rx, self._notifier
        if rx is None or notifier is None:
            return "the bus is closed"
        if rx.error is not None:
            return f"the notifier reported {type(rx.error).__name__}: {rx.error}"
        if notifier.stopped:
            return "the notifier stopped"
        threads = [t for t in getattr(notifier, "_readers", []) if isinstance(t, threading.Thread)]
        if threads and not any(t.is_alive() for t in threads):
            return "the notifier's thread died"
        return None

    def _read(self, timeout: float) -> list[Message]:
        dead = self._notifier_dead()
        if dead:
            raise LinkDown(dead)
        assert self._rx is not None
        try:
            frames = [self._rx.frames.get(timeout=timeout)]
        except queue.Empty:
            return []
        while True:
            try:
                frames.append(self._rx.frames.get_nowait())
            except queue.Empty:
                break
        out = []
        for f in frames:
            msg = self.decoder.decode(f.arbitration_id, bytes(f.data), is_extended_id=f.is_extended_id,
                                      is_error_frame=f.is_error_frame, is_remote_frame=f.is_remote_frame)
            if msg is not None:
                out.append(msg)
        self.stats.bad_frames = self.decoder.stats.bad_frames
        return out

    def _write(self, msg: Message) -> None:
        bus = self._bus
        if bus is None:
            raise LinkDown("the bus is closed")
        arb, data = can_frames.encode(msg, self.base_id)
        try:
            bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=True), timeout=0.2)
        except (can.CanError, OSError, ValueError) as exc:
            raise LinkDown(f"send on {self.interface!r}: {exc}") from exc
