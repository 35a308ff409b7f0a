"""The one interface every live source has: a thread, a bounded queue, health, reconnection.

A source runs :meth:`Source.run_once` — open the device, read events until it fails —
on its own thread.  When the device vanishes or raises, the source closes it, reports
``down`` with the reason, waits (exponential backoff from ``backoff_s`` up to
``backoff_max_s``) and opens it again, for ever, until :meth:`stop`.  The other sources
are never touched.  Health states, shown on the dashboard:

* ``connecting`` — opening the device, nothing received yet
* ``ok``        — data arriving
* ``stale``     — open, but nothing arrived for ``stale_s`` (cable pulled, sender stopped)
* ``garbage``   — lines arrive but most of the recent ones could not be parsed
* ``down``      — failed; reconnecting (the message says why and when)
* ``ended``     — a finite source (``replay:``, ``sim``) reached its end

The queue is bounded: a live device drops its *oldest* event when the engine cannot
keep up (the freshest data matters for feedback; drops are counted), a recording
(``lossless=True``) blocks instead, so a replay gives exactly the offline result.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time

log = logging.getLogger(__name__)


class EndOfSource(Exception):
    """Raised by a finite source's read when there is nothing more to read."""


class Source:
    """Base class.  Subclasses set ``kind`` and implement ``open``, ``read``, ``close``.

    ``read()`` returns a list of events (possibly empty after a short timeout) and
    raises on a device error or :class:`EndOfSource` at the end of a recording.
    """

    kind = "imu"  # "imu" | "camera" | "imu+camera"
    clock = "host"  # "host": stamps on the host monotonic clock; "session": a recording's stamps
    exact = False  # True: every event must reach the estimator (a replay that must equal process)

    def __init__(
        self,
        spec: str,
        *,
        queue_size: int = 1024,
        lossless: bool = False,
        stale_s: float = 0.5,
        backoff_s: float = 0.1,
        backoff_max_s: float = 2.0,
    ):
        self.spec = spec
        self.name = spec
        self.queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self.lossless = lossless
        self.stale_s = stale_s
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.wake: threading.Event | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.state = "connecting"
        self.message = ""
        self.received = 0
        self.dropped = 0
        self.garbage = 0
        self.reconnects = 0
        self._recent_bad: collections.deque = collections.deque(maxlen=20)
        self._last_arrival: float | None = None
        self._arrivals: collections.deque = collections.deque(maxlen=256)

    # -- to implement ---------------------------------------------------------------------
    def open(self) -> None:
        raise NotImplementedError

    def read(self) -> list:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def warmup_events(self) -> list:
        """A few representative events to compile the estimator with before going live."""
        return []

    # -- lifetime -------------------------------------------------------------------------
    def start(self, wake: threading.Event | None = None) -> None:
        self.wake = wake
        self._thread = threading.Thread(target=self._run, name=f"source {self.name}", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    @property
    def ended(self) -> bool:
        return self.state == "ended"

    def _set(self, state: str, message: str = "") -> None:
        with self._lock:
            changed = state != self.state
            self.state, self.message = state, message
        if changed:
            level = logging.WARNING if state in ("down", "garbage") else logging.INFO
            log.log(level, "source %s: %s%s", self.name, state, f" ({message})" if message else "")

    def _run(self) -> None:
        delay = self.backoff_s
        while not self._stop.is_set():
            self._set("connecting")
            try:
                self.open()
                while not self._stop.is_set():
                    events = self.read()
                    if events:
                        delay = self.backoff_s
                        for ev in events:
                            self.put(ev)
            except EndOfSource:
                self._safe_close()
                self._set("ended", "end of recording")
                if self.wake is not None:
                    self.wake.set()
                return
            except Exception as exc:  # a device failing must never take the engine down
                self._safe_close()
                if self._stop.is_set():
                    break
                self.reconnects += 1
                self._set("down", f"{type(exc).__name__}: {exc}; retrying in {delay:.1f} s")
                self._stop.wait(delay)
                delay = min(delay * 2.0, self.backoff_max_s)
                continue
            self._safe_close()
        self._set("stopped")

    def _safe_close(self) -> None:
        try:
            self.close()
        except Exception as exc:  # closing a dead device may fail too
            log.debug("source %s: close failed: %s", self.name, exc)

    # -- events ---------------------------------------------------------------------------
    def put(self, ev) -> None:
        """Queue one event: blocks when lossless, else drops the oldest when full."""
        now = time.monotonic()
        with self._lock:
            self._last_arrival = now
            self._arrivals.append(now)
            self.received += 1
            recovered = self.state in ("connecting", "stale", "down")
        if recovered:
            self._set("ok")
        if self.lossless:
            while not self._stop.is_set():
                try:
                    self.queue.put(ev, timeout=0.1)
                    break
                except queue.Full:
                    continue
        else:
            while True:
                try:
                    self.queue.put_nowait(ev)
                    break
                except queue.Full:
                    try:
                        self.queue.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass
        if self.wake is not None:
            self.wake.set()

    def note_line(self, ok: bool, error: str = "") -> None:
        """Line sources report each line; mostly-bad recent lines -> ``garbage``."""
        self._recent_bad.append(not ok)
        if not ok:
            self.garbage += 1
            with self._lock:
                self._last_error = error
        bad = sum(self._recent_bad)
        if len(self._recent_bad) >= 5 and bad > len(self._recent_bad) // 2:
            self._set("garbage", f"{bad} of the last {len(self._recent_bad)} lines unreadable: {error}")
        elif self.state == "garbage" and bad <= len(self._recent_bad) // 4:
            self._set("ok")

    def status(self) -> dict:
        """Health for the dashboard and the log; ``stale`` is derived from the last arrival."""
        now = time.monotonic()
        with self._lock:
            state, message = self.state, self.message
            last = self._last_arrival
            arr = list(self._arrivals)
        age = None if last is None else now - last
        if state in ("ok", "garbage") and age is not None and age > self.stale_s:
            state, message = "stale", f"no data for {age:.1f} s"
        recent = [a for a in arr if now - a <= 2.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 2 and recent[-1] > recent[0] else 0.0
        return {
            "name": self.name,
            "kind": self.kind,
            "state": state,
            "message": message,
            "rate_hz": round(rate, 1),
            "received": self.received,
            "dropped": self.dropped,
            "garbage": self.garbage,
            "reconnects": self.reconnects,
            "age_s": None if age is None else round(age, 3),
        }
