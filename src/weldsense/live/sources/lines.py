"""IMU sources that speak the line protocol (live/lineproto.py): serial port and UDP."""

from __future__ import annotations

import socket

from ...errors import SourceError
from ..events import ImuEvent, now_ns
from ..lineproto import DeviceClock, LineBuffer, LineFormat, parse_line
from .base import Source


class LineSource(Source):
    """Shared by serial and UDP: bytes -> lines -> ImuEvents stamped at arrival."""

    kind = "imu"

    def __init__(self, spec: str, fmt: LineFormat, clock: str = "host", **kw):
        super().__init__(spec, **kw)
        if clock not in ("host", "device"):
            from ...errors import ConfigError

            raise ConfigError(f"{spec}: clock must be 'host' or 'device', got {clock!r}")
        if clock == "device" and not fmt.has_time:
            from ...errors import ConfigError

            raise ConfigError(f"{spec}: clock=device needs a 't' column in format")
        self.fmt = fmt
        self.time_from = clock
        self._dev_clock = DeviceClock()
        self._lines = LineBuffer()
        self._last_t = 0

    def _events(self, data: bytes) -> list:
        mono, wall = now_ns()
        out = []
        for line in self._lines.feed(data):
            if line is None:
                self.note_line(False, "line too long")
                continue
            try:
                sample = parse_line(line, self.fmt)
            except SourceError as exc:
                self.note_line(False, str(exc))
                continue
            if sample is None:
                continue
            self.note_line(True)
            t = mono
            if self.time_from == "device":
                t = int(round(self._dev_clock.host_time(sample.t_dev, mono * 1e-9) * 1e9))
            # several lines in one read share an arrival instant: keep stamps strictly increasing
            t = max(t, self._last_t + 1)
            self._last_t = t
            out.append(ImuEvent(t, wall, sample.gyr, sample.acc, sample.mag, self.name))
        return out


class SerialSource(LineSource):
    """``serial:/dev/ttyUSB0?baud=115200&format=...``: pyserial, line protocol."""

    def __init__(self, spec: str, port: str, baud: int = 115200, **kw):
        super().__init__(spec, **kw)
        self.port, self.baud = port, int(baud)
        self._ser = None

    def open(self) -> None:
        import serial

        self._lines = LineBuffer()
        self._ser = serial.Serial(self.port, self.baud, timeout=0.05)

    def read(self) -> list:
        ser = self._ser
        n = max(1, ser.in_waiting)
        data = ser.read(n)
        if not data:
            return []
        return self._events(data)

    def close(self) -> None:
        if self._ser is not None:
            ser, self._ser = self._ser, None
            ser.close()


class UdpSource(LineSource):
    """``udp:PORT`` or ``udp:HOST:PORT``: datagrams of one or more protocol lines.

    ``udp:PORT`` listens on 127.0.0.1 only; name the address (``udp:0.0.0.0:PORT``)
    to accept a device on the network.
    """

    def __init__(self, spec: str, host: str, port: int, **kw):
        super().__init__(spec, **kw)
        self.host, self.port = host, int(port)
        self._sock: socket.socket | None = None

    def open(self) -> None:
        self._lines = LineBuffer()
        s = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, self.port))
        s.settimeout(0.05)
        self._sock = s

    @property
    def bound_port(self) -> int:
        return self._sock.getsockname()[1] if self._sock is not None else self.port

    def read(self) -> list:
        try:
            data = self._sock.recv(65536)
        except TimeoutError:
            return []
        if not data.endswith(b"\n"):
            data += b"\n"  # one datagram = whole lines
        return self._events(data)

    def close(self) -> None:
        if self._sock is not None:
            s, self._sock = self._sock, None
            s.close()
