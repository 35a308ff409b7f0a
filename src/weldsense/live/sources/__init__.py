"""Live sources behind one interface (:class:`Source`), chosen by a spec string.

=================================================  =========================================
spec                                               source
=================================================  =========================================
``camera:0``, ``camera:rtsp://...``                 :class:`CameraSource` (cv2.VideoCapture)
``serial:/dev/ttyUSB0?baud=115200&format=...``      :class:`SerialSource` (line protocol)
``udp:5005``, ``udp:0.0.0.0:5005?format=...``       :class:`UdpSource` (line protocol)
``replay:SESSION?speed=10``                         :class:`ReplaySource`
``sim``, ``sim:SCENARIO?seed=1``                    :class:`SimSource`
=================================================  =========================================

Options after ``?`` are ``key=value`` pairs joined by ``&``; see docs/live.md.
"""

from __future__ import annotations

from urllib.parse import parse_qsl

from ...errors import ConfigError
from ..lineproto import LineFormat
from .base import EndOfSource, Source
from .camera import CameraSource
from .lines import SerialSource, UdpSource
from .replay import ReplaySource

__all__ = ["Source", "EndOfSource", "CameraSource", "SerialSource", "UdpSource", "ReplaySource",
           "open_source", "parse_spec"]

_LINE_KEYS = {"format", "gyro", "acc", "mag", "time", "checksum", "clock"}
_COMMON_KEYS = {"stale_s", "queue"}


def parse_spec(spec: str) -> tuple[str, str, dict]:
    """'kind:target?k=v&k2=v2' -> (kind, target, options)."""
    kind, _, rest = spec.partition(":")
    kind = kind.strip().lower()
    target, _, query = rest.partition("?")
    if kind == "camera" and "://" in rest:  # a URL keeps its own query string
        target, query = rest, ""
        if "#" in rest:
            target, _, query = rest.partition("#")
    opts = dict(parse_qsl(query, keep_blank_values=True, strict_parsing=False)) if query else {}
    return kind, target, opts


def _check(spec, opts, allowed):
    bad = set(opts) - set(allowed) - _COMMON_KEYS
    if bad:
        raise ConfigError(f"source {spec!r}: unknown option {sorted(bad)[0]!r} (expected {', '.join(sorted(allowed | _COMMON_KEYS))})")


def _num(spec, opts, key, conv, default):
    if key not in opts:
        return default
    try:
        return conv(opts[key])
    except ValueError:
        raise ConfigError(f"source {spec!r}: option {key}={opts[key]!r} is not a number") from None


def open_source(spec: str, *, vision: bool = True) -> Source:
    """Build (not start) the source a spec names; ConfigError for a bad spec."""
    kind, target, opts = parse_spec(spec)
    common = {}
    if "stale_s" in opts:
        common["stale_s"] = _num(spec, opts, "stale_s", float, 0.5)
    if "queue" in opts:
        common["queue_size"] = _num(spec, opts, "queue", int, 1024)
    if kind == "camera":
        if not target:
            raise ConfigError(f"source {spec!r}: expected camera:N or camera:URL")
        device = int(target) if target.isdigit() else target
        if "://" not in str(target):
            _check(spec, opts, {"width", "height", "fps"})
        return CameraSource(spec, device, width=_num(spec, opts, "width", int, None),
                            height=_num(spec, opts, "height", int, None),
                            fps=_num(spec, opts, "fps", float, None), **common)
    if kind in ("serial", "udp"):
        _check(spec, opts, _LINE_KEYS | ({"baud"} if kind == "serial" else set()))
        fmt = LineFormat.from_options(opts)
        clock = opts.get("clock", "host")
        if kind == "serial":
            if not target:
                raise ConfigError(f"source {spec!r}: expected serial:PORT, e.g. serial:/dev/ttyUSB0")
            return SerialSource(spec, target, baud=_num(spec, opts, "baud", int, 115200), fmt=fmt,
                                clock=clock, **common)
        host, _, port = target.rpartition(":")
        host = host.strip("[]") or "127.0.0.1"
        try:
            port_n = int(port)
        except ValueError:
            raise ConfigError(f"source {spec!r}: expected udp:PORT or udp:HOST:PORT") from None
        if not 0 <= port_n <= 65535:
            raise ConfigError(f"source {spec!r}: port {port_n} out of range")
        return UdpSource(spec, host, port_n, fmt=fmt, clock=clock, **common)
    if kind == "replay":
        _check(spec, opts, {"speed"})
        if not target:
            raise ConfigError(f"source {spec!r}: expected replay:SESSION")
        from ...session.reader import load_session

        session = load_session(target)
        return ReplaySource(spec, session, speed=_num(spec, opts, "speed", float, 1.0), vision=vision, **common)
    if kind == "sim":
        from .sim import SimSource

        speed = _num(spec, opts, "speed", float, 1.0)
        seed = _num(spec, opts, "seed", int, 0)
        over = {k: v for k, v in opts.items() if k not in ("speed", "seed", "stale_s", "queue")}
        return SimSource(spec, scenario=target or None, seed=seed, speed=speed, overrides=over,
                         vision=vision, **common)
    raise ConfigError(
        f"source {spec!r}: unknown kind {kind!r} (expected camera:N, serial:PORT, udp:PORT, replay:SESSION or sim)"
    )
