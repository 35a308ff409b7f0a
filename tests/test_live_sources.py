"""Live sources: UDP and serial (a pty) line protocol, unplug -> shown within 1 s -> recovered."""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest

from weldsense.errors import ConfigError
from weldsense.live.events import ImuEvent
from weldsense.live.lineproto import format_line
from weldsense.live.sources import open_source, parse_spec


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _wait(pred, timeout=3.0, step=0.01):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return time.monotonic() - t0
        time.sleep(step)
    raise AssertionError("condition not reached in time")


def _drain(src):
    out = []
    while not src.queue.empty():
        out.append(src.queue.get_nowait())
    return out


class Sender:
    """Sends protocol lines at ``rate_hz`` until stopped (a device on a socket or a pty)."""

    def __init__(self, write, rate_hz=200.0, checksum=False):
        self.write, self.rate, self.checksum = write, rate_hz, checksum
        self.stop = threading.Event()
        self.k = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        period = 1.0 / self.rate
        nxt = time.monotonic()
        while not self.stop.is_set():
            g = [0.01 * self.k, -0.02, 0.03]
            self.write(format_line(g + [0.0, 0.0, 9.81], checksum=self.checksum).encode())
            self.k += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))

    def start(self):
        self.thread.start()
        return self

    def halt(self):
        self.stop.set()
        self.thread.join(2)


def test_spec_parsing():
    assert parse_spec("serial:/dev/ttyUSB0?baud=9600&format=gx,gy,gz,ax,ay,az") == (
        "serial", "/dev/ttyUSB0", {"baud": "9600", "format": "gx,gy,gz,ax,ay,az"})
    assert parse_spec("udp:0.0.0.0:5005") == ("udp", "0.0.0.0:5005", {})
    assert parse_spec("camera:rtsp://cam.local/stream?x=1")[1] == "rtsp://cam.local/stream?x=1"
    assert parse_spec("sim:gtaw-side?seed=3") == ("sim", "gtaw-side", {"seed": "3"})


@pytest.mark.parametrize(
    "spec, match",
    [
        ("bogus:1", "unknown kind"),
        ("udp:notaport", "udp:PORT"),
        ("udp:70000", "out of range"),
        ("serial:", "serial:PORT"),
        ("serial:/dev/x?baud=fast", "not a number"),
        ("udp:5005?colour=red", "unknown option 'colour'"),
        ("udp:5005?format=gx,gy", "required"),
        ("replay:", "replay:SESSION"),
        ("camera:", "camera:N"),
    ],
)
def test_bad_specs_are_config_errors(spec, match):
    with pytest.raises(ConfigError, match=match):
        open_source(spec)


def test_udp_source_stamps_at_arrival_detects_silence_and_recovers():
    port = _free_udp_port()
    src = open_source(f"udp:{port}?gyro=rad_s")
    src.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _wait(lambda: src._sock is not None)
        sender = Sender(lambda b: tx.sendto(b, ("127.0.0.1", port))).start()
        _wait(lambda: src.status()["state"] == "ok" and src.received > 50)
        evs = _drain(src)
        assert all(isinstance(e, ImuEvent) for e in evs)
        t = np.array([e.t_ns for e in evs])
        assert np.all(np.diff(t) > 0)
        now = time.monotonic_ns()
        assert 0 <= now - t[-1] < 1e9  # stamped on the host's monotonic clock at arrival
        k = np.array([e.gyr[0] for e in evs]) / 0.01
        np.testing.assert_allclose(np.diff(k), 1.0, atol=1e-6)  # in order, none lost on loopback
        np.testing.assert_allclose(evs[-1].acc, [0, 0, 9.81])
        sender.halt()  # "unplug": the sender dies
        t_off = time.monotonic()
        _wait(lambda: src.status()["state"] == "stale", timeout=2.0)
        assert time.monotonic() - t_off < 1.0
        sender = Sender(lambda b: tx.sendto(b, ("127.0.0.1", port))).start()  # plugged back in
        _wait(lambda: src.status()["state"] == "ok", timeout=2.0)
        sender.halt()
    finally:
        src.stop()
        tx.close()


def test_udp_garbage_is_reported_and_good_lines_still_pass():
    port = _free_udp_port()
    src = open_source(f"udp:{port}")
    src.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _wait(lambda: src._sock is not None)
        for _ in range(30):
            tx.sendto(b"\x00\xffhello,world\n", ("127.0.0.1", port))
            time.sleep(0.002)
        _wait(lambda: src.status()["state"] == "garbage")
        assert "unreadable" in src.status()["message"]
        assert src.garbage >= 10
        for k in range(40):
            tx.sendto(format_line([k, 0, 0, 0, 0, 9.8]).encode(), ("127.0.0.1", port))
            time.sleep(0.002)
        _wait(lambda: src.status()["state"] == "ok")
        assert len(_drain(src)) == 40
    finally:
        src.stop()
        tx.close()


class FakeSerialPort:
    """A pty standing in for a USB serial adapter, reached through a stable symlink.

    unplug() closes the master end (the reader gets EIO) and removes the link, as when a
    USB adapter disappears; plug() makes a new pty behind the same path.
    """

    def __init__(self, path):
        self.path = path
        self.master = None
        self.sender = None

    def plug(self):
        master, slave = os.openpty()
        name = os.ttyname(slave)
        os.close(slave)
        tmp = self.path + ".tmp"
        os.symlink(name, tmp)
        os.replace(tmp, self.path)
        self.master = master
        self.sender = Sender(self._write, checksum=True).start()

    def _write(self, data):
        try:
            os.write(self.master, data)
        except OSError:
            pass

    def unplug(self):
        self.sender.halt()
        os.unlink(self.path)
        os.close(self.master)
        self.master = None


def test_serial_source_on_a_pty_goes_down_when_unplugged_and_reconnects(tmp_path):
    port = FakeSerialPort(str(tmp_path / "ttyFAKE0"))
    port.plug()
    src = open_source(f"serial:{port.path}?baud=115200&checksum=required")
    src.start()
    try:
        _wait(lambda: src.status()["state"] == "ok" and src.received > 20)
        ev = _drain(src)[-1]
        np.testing.assert_allclose(ev.acc, [0, 0, 9.81])
        port.unplug()
        t_off = time.monotonic()
        _wait(lambda: src.status()["state"] in ("down", "stale"), timeout=2.0)
        assert time.monotonic() - t_off < 1.0
        _wait(lambda: src.status()["state"] == "down", timeout=2.0)  # the read failed: reconnecting
        port.plug()
        _wait(lambda: src.status()["state"] == "ok", timeout=4.0)
        n = src.received
        _wait(lambda: src.received > n + 20)
        assert src.reconnects >= 1
    finally:
        src.stop()
        if port.master is not None:
            port.unplug()


def test_a_sim_source_stopped_mid_pass_removes_its_temporary_recording():
    src = open_source("sim:gtaw-side?seed=1&duration_s=1.5&speed=0.5")
    folder = src._tmp
    assert (folder / "session" / "mav0" / "imu0" / "data.csv").is_file()
    src.start()
    _wait(lambda: src.received > 10, timeout=10.0)
    assert not src.ended
    src.stop()
    assert src.stopped and not folder.exists()
