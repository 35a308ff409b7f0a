"""A recorder killed with SIGKILL mid-recording leaves a session that loads and holds every flushed row."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np

from weldsense.session import load_session

RECORDER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from weldsense.session import SessionWriter, Rig, ImuSensor

    out = sys.argv[1]
    rng = np.random.default_rng(11)
    with SessionWriter(out, rig=Rig(), imu_sensor=ImuSensor(rate_hz=1000.0)) as w:
        i = 0
        while True:                       # a live recorder: 1 kHz IMU, 30 Hz frames, forever
            for _ in range(20):
                t = 1_000_000_000 + i * 1_000_000
                w.add_imu(t, rng.normal(size=3), rng.normal(size=3))
                w.add_truth(t, [i, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0])
                i += 1
            w.add_frame(1_000_000_000 + i * 1_000_000, np.full((24, 32), i % 256, np.uint8))
            if i % 100 == 0:
                w.flush()
                print(i, flush=True)      # every row before i is durable now
            time.sleep(0.002)
    """
)


def _expected(n):
    rng = np.random.default_rng(11)
    gyr, acc = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        gyr[i], acc[i] = rng.normal(size=3), rng.normal(size=3)
    return gyr, acc


def test_sigkill_mid_recording_leaves_a_readable_session(tmp_path):
    out = tmp_path / "rec"
    proc = subprocess.Popen(
        [sys.executable, "-c", RECORDER, str(out)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        flushed = 0
        for line in proc.stdout:
            flushed = int(line)
            if flushed >= 1500:
                break
        # keep it writing a little past the last flush, then kill it without warning
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    s = load_session(out)
    n = len(s.imu.t)
    assert n >= flushed  # every flushed row is there (rows written after the flush may be too)
    gyr, acc = _expected(n)
    assert np.array_equal(s.imu.gyr, gyr) and np.array_equal(s.imu.acc, acc)
    assert np.array_equal(s.imu.t_ns, 1_000_000_000 + np.arange(n) * 1_000_000)
    assert len(s.truth.t) >= flushed and np.array_equal(s.truth.p[:, 0], np.arange(len(s.truth.t)))
    assert s.n_frames >= flushed // 20
    frames = list(s.frames())  # every listed frame is a complete PNG
    assert len(frames) == s.n_frames
    for (_t, img), t_ns in zip(frames, s.frame_t_ns, strict=True):
        i = (t_ns - 1_000_000_000) // 1_000_000
        assert img.shape == (24, 32) and np.all(img == i % 256)
