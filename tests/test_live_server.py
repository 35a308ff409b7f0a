"""Dashboard server: token on every socket and control action, network mode, bad input refused."""

from __future__ import annotations

import json
import time
import warnings

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

with warnings.catch_warnings():  # starlette's note about httpx's successor
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

from weldsense.live.engine import Engine, EngineSettings
from weldsense.live.server import MAX_BODY, create_app
from weldsense.live.sources import open_source
from weldsense.session.model import ImuSensor, Rig
from weldsense.session.writer import SessionWriter


class EchoProcessor:
    """Test stand-in for the estimator: the travel angle is gyro x (deg), the rest in band."""

    def push_imu(self, t, gyr, acc):
        return {"travel_angle_deg": float(gyr[0]), "work_angle_deg": 90.0, "travel_speed_mm_s": 3.0,
                "ctwd_mm": 2.4, "aim_mm": 0.0, "imu_ok": True, "vision_ok": False}

    def push_frame(self, t, image):
        return None


def write_imu_session(path, n=2000, rate_hz=200.0, travel=None):
    w = SessionWriter(path, rig=Rig(), imu_sensor=ImuSensor(rate_hz=rate_hz))
    t = 10_000_000_000 + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    gyr = np.zeros((n, 3))
    gyr[:, 0] = 17.5 if travel is None else travel(np.arange(n) / rate_hz)
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    w.add_imu(t, gyr, acc)
    w.close()
    return path


@pytest.fixture
def engine(tmp_path):
    session = write_imu_session(tmp_path / "s")
    src = open_source(f"replay:{session}?speed=1")
    eng = Engine([src], procedure="gtaw-flat-butt", rig=src.rig, imu_sensor=src.imu_sensor,
                 record_root=tmp_path / "rec", processor_factory=lambda *a: EchoProcessor(),
                 settings=EngineSettings(process_at_end=False))
    eng.start()
    yield eng
    eng.stop(finish_pass=False)


def test_local_page_needs_no_token_but_socket_and_control_do(engine):
    app, token = create_app(engine)
    with TestClient(app) as c:
        r = c.get("/")
        assert r.status_code == 200
        assert f'content="{token}"' in r.text
        assert c.get("/static/app.js").status_code == 200
        assert c.get("/static/../server.py").status_code == 404
        assert c.post("/api/pass/start", json={}).status_code == 401
        assert c.post("/api/pass/start", json={}, headers={"X-Weldsense-Token": "nope"}).status_code == 403
        assert c.get("/api/stats").status_code == 401
        for url in ("/ws", "/ws?token=wrong"):
            with pytest.raises(WebSocketDisconnect):
                with c.websocket_connect(url) as ws:
                    ws.receive_text()
        r = c.post("/api/pass/start", json={"welder": "Ada"}, headers={"X-Weldsense-Token": token})
        assert r.status_code == 200 and r.json()["welder"] == "Ada" and r.json()["state"] == "recording"
        assert engine.current is not None
        r = c.post("/api/pass/start", json={}, headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 409  # one pass at a time
        r = c.post("/api/pass/stop", headers={"X-Weldsense-Token": token})
        assert r.status_code == 200 and engine.current is None


def test_network_mode_requires_the_token_for_every_request(engine):
    app, token = create_app(engine, network=True)
    with TestClient(app) as c:
        assert c.get("/").status_code == 401
        assert c.get("/static/style.css").status_code == 401
        assert c.get("/?token=guess").status_code == 403
        r = c.get(f"/?token={token}")
        assert r.status_code == 200
        assert "weldsense_token" in r.headers.get("set-cookie", "")
        # the cookie now carries the token for the page's own files
        assert c.get("/static/style.css").status_code == 200
    with TestClient(app) as c2:
        assert c2.get("/static/style.css", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert c2.get("/static/style.css", headers={"Authorization": "Bearer x"}).status_code == 403


def test_host_header_is_checked_on_loopback(engine):
    app, token = create_app(engine, allowed_hosts={"127.0.0.1:8765"})
    with TestClient(app, base_url="http://127.0.0.1:8765") as c:
        assert c.get("/").status_code == 200
        assert c.get("/", headers={"Host": "evil.example:8765"}).status_code == 403


def test_oversized_and_malformed_requests_are_refused_without_disturbing_the_pass(engine):
    app, token = create_app(engine)
    hdr = {"X-Weldsense-Token": token}
    with TestClient(app) as c:
        assert c.post("/api/pass/start", json={}, headers=hdr).status_code == 200
        big = b"{" + b" " * (MAX_BODY + 10) + b"}"
        assert c.post("/api/pass/stop", content=big, headers=hdr).status_code == 413

        def chunks():
            for _ in range(40):
                yield b" " * 1024

        assert c.post("/api/pass/stop", content=chunks(), headers=hdr).status_code == 413
        assert c.post("/api/pass/stop", content=b"not json", headers=hdr).status_code == 400
        assert c.post("/api/pass/start", json={"welder": 5}, headers=hdr).status_code in (400, 409)
        assert engine.current is not None  # still recording
        with c.websocket_connect(f"/ws?token={token}") as ws:
            cfg = json.loads(ws.receive_text())
            assert cfg["type"] == "config" and cfg["bands"]["travel_angle"]["low"] == 10.0
            for bad in ("nonsense", "[1,2]", '{"type": 3}', '{"type":"latency","samples":"x"}',
                        '{"type":"explode"}', "x" * (70 * 1024)):
                ws.send_text(bad)
                # estimates keep coming; the error reply arrives among them
                for _ in range(100):
                    m = json.loads(ws.receive_text())
                    if m["type"] == "error":
                        break
                else:
                    raise AssertionError(f"no error reply to {bad[:20]!r}")
            ws.send_text(json.dumps({"type": "latency", "samples": [12.5, 14.0, float("nan") if False else 13.0]}))
            seq = []
            for _ in range(5):
                m = json.loads(ws.receive_text())
                if m["type"] == "estimate":
                    seq.append(m["seq"])
            assert seq == sorted(seq) and seq[-1] > 0
        t0 = time.time()
        while engine.stats()["latency_n"] < 3 and time.time() - t0 < 2:
            time.sleep(0.01)
        assert engine.stats()["latency_median_ms"] == pytest.approx(13.0)
        assert engine.current is not None and engine.current.state == "recording"


def test_estimate_stream_carries_bands_states_and_arrows(tmp_path):
    # travel angle 17.5 (in), then 30 (out, too much push -> decrease), then 17.5 again
    session = write_imu_session(tmp_path / "s", n=600, travel=lambda t: np.where((t > 1) & (t < 2), 30.0, 17.5))
    src = open_source(f"replay:{session}?speed=1")
    eng = Engine([src], procedure="gtaw-flat-butt", rig=src.rig, imu_sensor=src.imu_sensor,
                 record_root=None, processor_factory=lambda *a: EchoProcessor())
    app, token = create_app(eng)
    seen = []
    with TestClient(app) as c:
        eng.start()
        with c.websocket_connect(f"/ws?token={token}") as ws:
            t_end = time.time() + 5
            while time.time() < t_end:
                m = json.loads(ws.receive_text())
                if m["type"] != "estimate" or not m["quantities"]:
                    continue
                ta = m["quantities"]["travel_angle"]
                seen.append((ta["value"], ta["state"], ta["arrow"], ta["glyph"]))
                if eng.finished.is_set():
                    break
    eng.stop(finish_pass=False)
    states = {s for _, s, _, _ in seen}
    assert {"in", "out"} <= states
    for v, s, a, g in seen:
        if v == 30.0:
            assert s == "out" and a == -1 and g == "↓"
        if v == 17.5:
            assert s == "in" and a == 0
    # published at about 60 Hz while data flows (3 s of data)
    assert 100 <= len(seen) <= 240
