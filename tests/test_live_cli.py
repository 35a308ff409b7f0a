"""``weldsense live`` as a process: remote access needs the token; SIGKILL / SIGINT keep the pass."""

from __future__ import annotations

import json
import signal
import sqlite3
import time
import urllib.error
import urllib.request

import numpy as np
import pandas as pd
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from weldsense.cli import main
from weldsense.live.launcher import LiveProcess
from weldsense.session.reader import load_session


@pytest.fixture
def SIM(sim_session):
    """A simulated pass (cached for the test run) streamed in real time by replay:."""
    return f"replay:{sim_session('gtaw-side', seed=4, duration_s=12.0)}?speed=1"



def _get(url, headers=None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _post(url, headers=None, body=b"{}"):
    req = urllib.request.Request(url, data=body, method="POST",
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _stats(lp):
    code, body = _get(lp.base + "/api/stats", {"X-Weldsense-Token": lp.token})
    assert code == 200, body
    return json.loads(body)


def _wait_imu(lp, n, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        st = _stats(lp)
        if st["n_imu"] >= n:
            return st
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} IMU samples processed: {st}\n{lp.output}")


@pytest.fixture
def env(tmp_path):
    return {"WELDSENSE_HISTORY": str(tmp_path / "history.db")}


def test_bad_source_is_one_line_and_exit_2(capsys):
    assert main(["live", "--source", "bogus:1", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown kind 'bogus'" in err[0]


def test_remote_access_without_the_token_is_refused(tmp_path, env, SIM):
    # --host other than the loopback default: network mode.  127.0.0.2 is still this machine.
    args = ["--source", SIM, "--host", "127.0.0.2", "--record", str(tmp_path / "rec"), "--no-process",
            "--sensors", "imu"]
    with LiveProcess(args, env=env) as lp:
        assert "WARNING" in lp.output and "token=" in lp.url
        token = lp.token
        assert len(token) >= 24
        base = lp.base
        assert base.startswith("http://127.0.0.2:")
        assert _get(base + "/")[0] == 401
        assert _get(base + "/static/app.js")[0] == 401
        assert _get(base + "/?token=wrong")[0] == 403
        assert _get(base + "/api/stats")[0] == 401
        assert _post(base + "/api/pass/stop")[0] == 401
        assert _post(base + "/api/pass/stop", {"X-Weldsense-Token": "wrong"})[0] == 403
        ws_url = base.replace("http://", "ws://") + "/ws"
        for url in (ws_url, ws_url + "?token=wrong"):
            with pytest.raises(InvalidStatus) as exc:
                connect(url, open_timeout=10)
            assert exc.value.response.status_code in (401, 403)
        code, body = _get(f"{base}/?token={token}")
        assert code == 200 and b"weldsense-token" in body
        with connect(f"{ws_url}?token={token}", open_timeout=10) as ws:
            assert json.loads(ws.recv(timeout=10))["type"] == "config"
        assert _stats(lp)["passes"][0]["state"] == "recording"  # nothing disturbed the pass


def test_oversized_socket_message_closes_only_that_socket(tmp_path, env, SIM):
    args = ["--source", SIM, "--record", str(tmp_path / "rec"), "--no-process", "--sensors", "imu"]
    with LiveProcess(args, env=env) as lp:
        token = lp.token
        url = lp.base.replace("http://", "ws://") + f"/ws?token={token}"
        with connect(url, open_timeout=10) as good, connect(url, open_timeout=10, max_size=None) as bad:
            bad.send("x" * (200 * 1024))
            with pytest.raises(ConnectionClosed) as exc:
                for _ in range(1000):
                    bad.recv(timeout=10)
            assert exc.value.rcvd is not None and exc.value.rcvd.code == 1009
            _wait_imu(lp, 400)
            seqs = []
            while len(seqs) < 10:
                m = json.loads(good.recv(timeout=10))
                if m["type"] == "estimate":
                    seqs.append(m["seq"])
            assert seqs[-1] > seqs[0]
        st = _stats(lp)
        assert st["passes"][0]["state"] == "recording"


def test_sigkill_leaves_a_readable_session(tmp_path, env, SIM):
    rec = tmp_path / "rec"
    lp = LiveProcess(["--source", SIM, "--record", str(rec)], env=env).start()
    try:
        _wait_imu(lp, 400)
        (pass_dir,) = list(rec.iterdir())

        def on_disk(rel):
            p = pass_dir / rel
            return p.read_bytes().count(b"\n") - 1 if p.is_file() else 0

        # until 2 s of IMU, 20 frames and 100 settled estimate rows (the first wait for the
        # first time-offset estimate, 3 s into the pass) have reached the files
        t0 = time.monotonic()
        while (on_disk("mav0/imu0/data.csv") < 400 or on_disk("mav0/cam0/data.csv") < 20
               or on_disk("live_estimates.csv") < 100) and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        n_imu, n_frames = on_disk("mav0/imu0/data.csv"), on_disk("mav0/cam0/data.csv")
    finally:
        lp.signal(signal.SIGKILL)  # mid-write: rows keep coming until the kill
        lp.wait(10)
    s = load_session(pass_dir)
    assert len(s.imu.t) >= n_imu >= 400
    assert np.all(np.diff(s.imu.t_ns) > 0)
    assert s.n_frames >= n_frames >= 20 and s.camera is not None
    n = 0
    for _t, img in s.frames():
        assert img.shape[:2] == (s.camera.height, s.camera.width)
        n += 1
    assert n == s.n_frames
    live = pd.read_csv(pass_dir / "live_estimates.csv")
    assert len(live) >= 100 and np.isfinite(live["travel_angle_deg"].iloc[:-1]).all()


def test_sigint_finishes_the_pass_report_and_history(tmp_path, env, SIM):
    rec = tmp_path / "rec"
    lp = LiveProcess(["--source", SIM, "--record", str(rec), "--welder", "Ada"], env=env).start()
    try:
        _wait_imu(lp, 400)
    finally:
        code = lp.stop(timeout=180)
    assert code == 130, lp.output
    (pass_dir,) = list(rec.iterdir())
    s = load_session(pass_dir)
    assert s.rig.welder == "Ada" and len(s.imu.t) >= 400
    assert (pass_dir / "report" / "report.html").is_file(), lp.output
    summary = json.loads((pass_dir / "report" / "summary.json").read_text())
    assert "quantities" in summary or "score" in summary
    with sqlite3.connect(env["WELDSENSE_HISTORY"]) as db:
        rows = db.execute("SELECT welder, session_path FROM passes").fetchall()
    assert rows == [("Ada", str(pass_dir))]
