"""Run ``weldsense live`` as a child process and find its URL (tests, benchmarks, scripts).

>>> with LiveProcess(["--source", "sim", "--record", str(rec)]) as lp:
...     print(lp.url, lp.token)       # token: the printed one (network mode) or the page's
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request

_URL = re.compile(r"weldsense live: (http://\S+)")


class LiveProcess:
    def __init__(self, args, *, timeout: float = 120.0, env: dict | None = None, cwd=None):
        self.args = ["--port", "0", *args] if "--port" not in args else list(args)
        self.timeout = timeout
        self.env = {**os.environ, **(env or {})}
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.cwd = cwd
        self.proc: subprocess.Popen | None = None
        self.lines: list[str] = []
        self.url: str | None = None
        self._got_url = threading.Event()

    def start(self) -> LiveProcess:
        cmd = [sys.executable, "-c", "import sys; from weldsense.cli import main; sys.exit(main())",
               "live", *self.args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env=self.env, cwd=self.cwd, start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()
        if not self._got_url.wait(self.timeout) or self.url is None:
            self.kill()
            raise RuntimeError("weldsense live did not start:\n" + "".join(self.lines[-30:]))
        self._wait_http()
        return self

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            m = _URL.search(line)
            if m and self.url is None:
                self.url = m.group(1)
                self._got_url.set()
        self._got_url.set()

    def _wait_http(self) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            try:
                urllib.request.urlopen(self.page_url, timeout=2).read()
                return
            except Exception as exc:  # not up yet, or refused by design (tested elsewhere)
                if getattr(exc, "code", None) in (401, 403):
                    return
                time.sleep(0.1)

    @property
    def base(self) -> str:
        return self.url.split("/?")[0].rstrip("/")

    @property
    def page_url(self) -> str:
        return self.url

    @property
    def token(self) -> str | None:
        m = re.search(r"[?&]token=([^&\s]+)", self.url or "")
        if m:
            return m.group(1)
        html = urllib.request.urlopen(self.base + "/", timeout=5).read().decode()
        m = re.search(r'name="weldsense-token" content="([^"]+)"', html)
        return m.group(1) if m else None

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def signal(self, sig) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def wait(self, timeout: float | None = None) -> int:
        return self.proc.wait(timeout)

    def stop(self, timeout: float = 120.0) -> int:
        """Ctrl-C, then wait (the pass is processed on the way out)."""
        self.signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            return -9

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        if self.proc is not None and self.proc.poll() is None:
            self.stop()
        return False
