"""The IMU line protocol of the serial and UDP sources (docs/live.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from weldsense.errors import ConfigError, SourceError
from weldsense.live.lineproto import (
    G0,
    DeviceClock,
    LineBuffer,
    LineFormat,
    format_line,
    nmea_checksum,
    parse_line,
)


def test_default_format_is_si_gyro_then_acc():
    s = parse_line("0.1,-0.2,0.3,1.5,-2.5,9.8\n", LineFormat())
    np.testing.assert_array_equal(s.gyr, [0.1, -0.2, 0.3])
    np.testing.assert_array_equal(s.acc, [1.5, -2.5, 9.8])
    assert s.mag is None and s.t_dev is None


def test_columns_and_units_are_converted_to_si():
    fmt = LineFormat.from_options({"format": "t,ax,ay,az,gx,gy,gz,_,mx,my,mz", "gyro": "deg_s", "acc": "g",
                                   "time": "ms", "mag": "gauss"})
    s = parse_line("1500,0,0,1,90,-180,0,junk,0.5,0,-0.25", fmt)
    np.testing.assert_allclose(s.gyr, [math.pi / 2, -math.pi, 0.0])
    np.testing.assert_allclose(s.acc, [0.0, 0.0, G0])
    np.testing.assert_allclose(s.mag, [50.0, 0.0, -25.0])
    assert s.t_dev == pytest.approx(1.5)


def test_nmea_checksum_matches_the_published_example():
    # NMEA 0183 example sentence with its published checksum
    body = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
    assert nmea_checksum(body) == "47"


def test_checksum_is_checked_when_present_and_can_be_required():
    line = format_line([0.1, 0.2, 0.3, 0.0, 0.0, 9.81], checksum=True)
    assert line.startswith("$") and line.rstrip()[-3] == "*"
    s = parse_line(line, LineFormat())
    np.testing.assert_allclose(s.acc, [0, 0, 9.81])
    bad = line.replace("0.2", "0.7")
    with pytest.raises(SourceError, match="checksum mismatch"):
        parse_line(bad, LineFormat())
    assert parse_line(bad, LineFormat(checksum="off")) is not None
    with pytest.raises(SourceError, match="checksum required"):
        parse_line("0.1,0.2,0.3,0,0,9.81", LineFormat(checksum="required"))
    with pytest.raises(SourceError, match="two hex digits"):
        parse_line("0.1,0.2,0.3,0,0,9.81*Z", LineFormat())


@pytest.mark.parametrize(
    "line, match",
    [
        ("1,2,3,4,5", "expected 6 values"),
        ("1,2,3,4,5,6,7", "expected 6 values"),
        ("1,2,x,4,5,6", r"column 3 \(gz\): expected a number"),
        ("1,2,nan,4,5,6", "finite"),
    ],
)
def test_malformed_lines_name_what_was_expected(line, match):
    with pytest.raises(SourceError, match=match):
        parse_line(line, LineFormat())


def test_blank_and_comment_lines_are_skipped():
    assert parse_line("\r\n", LineFormat()) is None
    assert parse_line("# IMU v1.2 ready", LineFormat()) is None


@pytest.mark.parametrize(
    "opts, match",
    [
        ({"format": "gx,gy,gz,ax,ay"}, "'az' is required"),
        ({"format": "gx,gy,gz,ax,ay,az,q"}, "unknown column 'q'"),
        ({"format": "gx,gx,gy,gz,ax,ay,az"}, "twice"),
        ({"format": "gx,gy,gz,ax,ay,az,mx"}, "mx,my,mz"),
        ({"gyro": "rpm"}, "unknown unit 'rpm'"),
        ({"checksum": "maybe"}, "checksum"),
    ],
)
def test_bad_formats_are_config_errors(opts, match):
    with pytest.raises(ConfigError, match=match):
        LineFormat.from_options(opts)


def test_line_buffer_splits_a_stream_and_drops_overlong_lines():
    b = LineBuffer(max_len=20)
    assert list(b.feed(b"1,2,3,")) == []
    assert list(b.feed(b"4,5,6\n7,8")) == ["1,2,3,4,5,6"]
    assert list(b.feed(b",9\r\n")) == ["7,8,9\r"]
    out = list(b.feed(b"x" * 30))
    assert out == [None]
    assert list(b.feed(b"1,1\n")) == ["1,1"]  # recovers on the next line


def test_device_clock_takes_the_lowest_latency_and_resets_on_wrap():
    rng = np.random.default_rng(3)
    c = DeviceClock()
    true_off = 100.0
    t_dev = np.arange(200) * 0.005
    lat = 0.002 + rng.exponential(0.004, size=200)  # transport delay, always > 2 ms
    host = [c.host_time(td, td + true_off + la) for td, la in zip(t_dev, lat, strict=True)]
    # the mapped stamp is late by the smallest delay seen so far (plus the 100 ppm relaxation)
    err = np.array(host) - (t_dev + true_off)
    np.testing.assert_allclose(err, np.minimum.accumulate(lat), atol=1.1e-4 * t_dev[-1] + 1e-12)
    assert np.all(err <= lat + 1e-12)  # never later than the sample's own arrival
    h = c.host_time(0.0, 500.0)  # device restarted: clock went back
    assert h == pytest.approx(500.0)
