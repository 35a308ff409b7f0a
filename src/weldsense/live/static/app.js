// weldsense live dashboard. No external code: DOM, canvas, WebSocket, Web Audio.
"use strict";
(function () {
  const token = document.querySelector('meta[name="weldsense-token"]').content;
  const Q = ["travel_angle", "work_angle", "travel_speed", "ctwd"];
  const COLORS = { travel_angle: "#4cc3ff", work_angle: "#ff7ad9", travel_speed: "#ffe14c", ctwd: "#9dff6a" };
  const LABELS = { travel_angle: "travel °", work_angle: "work °", travel_speed: "speed mm/s", ctwd: "CTWD mm" };
  const WINDOW_S = 10;
  let config = null;
  let latest = null;
  let drawn = -1;
  let drawnMsg = null;  // the message the gauges show now
  let ws = null;
  let retry = 500;
  const history = [];  // {t, v: {q: value}}
  const latencyBuf = [];  // ms, sent to the server every second
  const latencyShow = [];
  const gaugeEls = {};
  const lastState = {};
  const lastBeep = {};
  let audio = null;
  let beeps = 0;

  for (const q of Q) {
    const el = document.getElementById("g-" + q);
    gaugeEls[q] = { root: el, num: el.querySelector(".num"), zone: el.querySelector(".zone"),
      needle: el.querySelector(".needle"), arrow: el.querySelector(".arrow"), text: el.querySelector(".text") };
  }

  // -- bands -> bar geometry -----------------------------------------------------------------
  function span(q) {
    const b = config && config.bands[q];
    if (!b) return null;
    const w = b.high - b.low;
    return { lo: b.low - w, hi: b.high + w, b: b };
  }
  function frac(s, v) { return Math.max(0, Math.min(1, (v - s.lo) / (s.hi - s.lo))); }

  function applyConfig(c) {
    config = c;
    document.getElementById("procedure").textContent = c.procedure + " (" + c.process + ")";
    const welder = document.getElementById("welder");
    if (c.welder && !welder.value) welder.value = c.welder;
    for (const q of Q) {
      const s = span(q), g = gaugeEls[q];
      if (!s) { g.zone.style.display = "none"; continue; }
      g.zone.style.left = (100 * frac(s, s.b.low)) + "%";
      g.zone.style.width = (100 * (frac(s, s.b.high) - frac(s, s.b.low))) + "%";
    }
  }

  // -- socket ----------------------------------------------------------------------------------
  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(proto + "//" + location.host + "/ws?token=" + encodeURIComponent(token));
    ws.onopen = function () { retry = 500; document.body.dataset.connected = "1"; };
    ws.onmessage = function (ev) {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === "config") applyConfig(msg);
      else if (msg.type === "estimate") { latest = msg; requestAnimationFrame(draw); }
    };
    ws.onclose = function () {
      document.body.dataset.connected = "0";
      setHealthOffline();
      setTimeout(connect, retry);
      retry = Math.min(retry * 2, 5000);
    };
  }

  setInterval(function () {
    if (ws && ws.readyState === 1 && latencyBuf.length) {
      ws.send(JSON.stringify({ type: "latency", samples: latencyBuf.splice(0, 1000) }));
    }
  }, 1000);

  // -- drawing (once per animation frame, only when something new came) -------------------------
  function fmt(q, v) {
    if (v === null || v === undefined) return "—";
    return (q === "travel_speed" || q === "ctwd") ? v.toFixed(1) : v.toFixed(0);
  }

  function draw() {
    const m = latest;
    if (!m) return;
    health(m);
    passState(m);
    if (m.seq === drawn) return;  // nothing new to plot: health and pass state only
    drawn = m.seq;
    drawnMsg = m;
    if (m.t_ns === null) return;  // nothing estimated yet
    const now = Date.now();
    if (m.wall_ms) {
      const lat = now - m.wall_ms;
      latencyBuf.push(lat);
      latencyShow.push([now, lat]);
    }
    for (const q of Q) {
      const g = gaugeEls[q], it = m.quantities[q];
      if (!it) { g.root.dataset.state = "none"; continue; }
      g.num.textContent = fmt(q, it.value);
      const state = it.value === null ? "none" : (it.state || "none");
      g.root.dataset.state = state;
      const dir = it.arrow || 0;
      g.root.dataset.arrow = dir > 0 ? "up" : dir < 0 ? "down" : "none";
      g.arrow.textContent = it.glyph || "";
      g.text.textContent = it.advice ? it.advice.toUpperCase() : "";
      const s = span(q);
      if (s && it.value !== null) {
        g.needle.style.display = "block";
        g.needle.style.left = (100 * frac(s, it.value)) + "%";
      } else g.needle.style.display = "none";
      cue(q, state, dir);
    }
    const aim = m.quantities.aim;
    document.getElementById("aim").textContent = aim && aim.value !== null ?
      "aim " + aim.value.toFixed(1) + " mm " + (aim.glyph || "") : "";
    const t = m.t_ns / 1e9;
    const v = {};
    for (const q of Q) v[q] = m.quantities[q] ? m.quantities[q].value : null;
    history.push({ t: t, v: v });
    while (history.length && history[0].t < t - WINDOW_S) history.shift();
    chart(t);
    while (latencyShow.length && latencyShow[0][0] < now - 1000) latencyShow.shift();
    if (latencyShow.length) {
      const xs = latencyShow.map(function (p) { return p[1]; }).sort(function (a, b) { return a - b; });
      document.getElementById("latency").textContent = "latency " + xs[xs.length >> 1].toFixed(0) + " ms";
    }
  }

  // -- strip chart: one lane per quantity, the band shaded, the last 10 s -------------------------
  const canvas = document.getElementById("chart");
  const ctx = canvas.getContext("2d");
  function chart(tNow) {
    const W = canvas.width, H = canvas.height, lane = H / Q.length;
    ctx.fillStyle = "#070707";
    ctx.fillRect(0, 0, W, H);
    const x = function (t) { return W * (1 - (tNow - t) / WINDOW_S); };
    Q.forEach(function (q, i) {
      const s = span(q), y0 = i * lane;
      ctx.strokeStyle = "#333"; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(0, y0 + lane); ctx.lineTo(W, y0 + lane); ctx.stroke();
      if (!s) return;
      const y = function (v) { return y0 + lane * (1 - frac(s, v)); };
      ctx.fillStyle = "#0b4a1a";
      ctx.fillRect(0, y(s.b.high), W, y(s.b.low) - y(s.b.high));
      ctx.strokeStyle = COLORS[q]; ctx.lineWidth = 4; ctx.beginPath();
      let pen = false;
      for (const h of history) {
        const v = h.v[q];
        if (v === null || v === undefined) { pen = false; continue; }
        if (!pen) { ctx.moveTo(x(h.t), y(v)); pen = true; } else ctx.lineTo(x(h.t), y(v));
      }
      ctx.stroke();
      ctx.fillStyle = "#ddd"; ctx.font = "bold 26px sans-serif";
      ctx.fillText(LABELS[q], 10, y0 + 30);
    });
  }

  // -- health lights ----------------------------------------------------------------------------
  function light(name, state, title) {
    const el = document.createElement("span");
    el.className = "light"; el.dataset.state = state; el.title = title || "";
    const dot = document.createElement("span"); dot.className = "dot";
    const label = document.createElement("span"); label.textContent = name + ": " + state;
    el.appendChild(dot); el.appendChild(label);
    return el;
  }
  let healthKey = "";
  function health(m) {
    const parts = [];
    for (const s of m.sources) {
      const short = s.name.split("?")[0];
      parts.push([short.length > 28 ? "…" + short.slice(-27) : short, s.state, s.name + (s.message ? ": " + s.message : "")]);
    }
    if (m.flags) {
      if ("imu_ok" in m.flags) parts.push(["IMU used", m.flags.imu_ok ? "ok" : "off", ""]);
      if ("vision_ok" in m.flags) parts.push(["vision used", m.flags.vision_ok ? "ok" : "off", ""]);
    }
    const view = config && config.camera_view;
    if (view) parts.push(["camera view", view.advice ? "check" : "ok", view.advice ? view.description + "; " + view.advice : view.description]);
    if (m.checks && m.checks.mounting) {
      const a = m.checks.mounting.agrees;
      parts.push(["mounting", a === null ? "stale" : (a ? "ok" : "check"), m.checks.mounting.message]);
    }
    const key = JSON.stringify(parts);
    if (key === healthKey) return;
    healthKey = key;
    const box = document.getElementById("health");
    box.replaceChildren.apply(box, parts.map(function (p) { return light(p[0], p[1], p[2]); }));
  }
  function setHealthOffline() {
    healthKey = "";
    const box = document.getElementById("health");
    box.replaceChildren(light("server", "down", "connection lost; reconnecting"));
  }

  // -- pass control -------------------------------------------------------------------------------
  function passState(m) {
    const p = m.pass, el = document.getElementById("pass-state"), rep = document.getElementById("report");
    document.getElementById("start").disabled = !!m.recording || !(config && config.recording);
    document.getElementById("stop").disabled = !m.recording;
    if (!p) { el.textContent = config && config.recording ? "no pass" : "not recording"; rep.hidden = true; return; }
    el.textContent = p.id + " · " + p.state + " · " + p.elapsed_s.toFixed(0) + " s" + (p.message ? " · " + p.message : "");
    el.dataset.state = p.state;
    const welder = document.getElementById("welder");
    if (p.welder && !welder.value && document.activeElement !== welder) welder.value = p.welder;
    if (p.report_url) { rep.hidden = false; rep.href = p.report_url; } else rep.hidden = true;
  }
  function control(what) {
    const body = what === "start" ? { welder: document.getElementById("welder").value } : {};
    fetch("api/pass/" + what, { method: "POST", headers: { "Content-Type": "application/json",
      "X-Weldsense-Token": token }, body: JSON.stringify(body) })
      .then(function (r) { return r.json(); })
      .then(function (j) { if (j.error) document.getElementById("pass-state").textContent = j.error; });
  }
  document.getElementById("start").addEventListener("click", function () { control("start"); });
  document.getElementById("stop").addEventListener("click", function () { control("stop"); });

  // -- audio cue: a tone when a quantity leaves its band, repeated every 2 s while out ----------------
  //    rising pair = increase it, falling pair = decrease it; each quantity has its own pitch.
  const PITCH = { travel_angle: 660, work_angle: 520, travel_speed: 880, ctwd: 440 };
  document.getElementById("sound").addEventListener("click", function () {
    const b = document.getElementById("sound");
    if (!audio) {
      const AC = window.AudioContext || window.webkitAudioContext;
      if (AC) audio = new AC();
    }
    const on = b.getAttribute("aria-pressed") !== "true";
    b.setAttribute("aria-pressed", on ? "true" : "false");
    b.textContent = on ? "Sound on" : "Sound off";
    if (audio && on) audio.resume();
  });
  function tone(freq, t0, dur) {
    const o = audio.createOscillator(), g = audio.createGain();
    o.type = "square"; o.frequency.value = freq;
    g.gain.setValueAtTime(0.0001, t0);
    g.gain.exponentialRampToValueAtTime(0.25, t0 + 0.01);
    g.gain.exponentialRampToValueAtTime(0.0001, t0 + dur);
    o.connect(g); g.connect(audio.destination);
    o.start(t0); o.stop(t0 + dur + 0.02);
  }
  function cue(q, state, dir) {
    const prev = lastState[q];
    lastState[q] = state;
    const on = document.getElementById("sound").getAttribute("aria-pressed") === "true";
    if (!on || !audio || state !== "out") return;
    const now = Date.now();
    if (prev === "out" && now - (lastBeep[q] || 0) < 2000) return;
    lastBeep[q] = now;
    const f = PITCH[q], t0 = audio.currentTime + 0.01;
    tone(dir > 0 ? f : f * 1.5, t0, 0.12);
    tone(dir > 0 ? f * 1.5 : f, t0 + 0.15, 0.12);
    beeps++;
  }

  window.weldsense = { latest: function () { return latest; }, config: function () { return config; },
    shown: function () { return drawnMsg; }, beeps: function () { return beeps; } };
  connect();
})();
