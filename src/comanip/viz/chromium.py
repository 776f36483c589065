"""Drive the system's headless Chromium over the DevTools protocol, with the network off.

Used by the tests and the benchmark of ``comanip replay`` and to take the README screenshot: it
opens a page, collects every console error and uncaught exception, evaluates JavaScript and
takes screenshots.

Why this and not a driver package: playwright and selenium-manager download their own browser
builds, which cannot be fetched here; the Chromium of the system's packages speaks the DevTools
protocol itself over a pipe (``--remote-debugging-pipe``: commands on file descriptor 3,
replies on 4, each a JSON text ended by a NUL byte), so the standard library is enough.

The network is disabled for the page: every host name resolves to nothing
(``--host-resolver-rules``) and every proxied request goes to a closed local port
(``--proxy-server``), so a page that needed anything beyond its own file would fail visibly.
WebGL runs on SwiftShader, Chromium's CPU renderer (there is no GPU).
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

__all__ = ["BrowserError", "Chromium", "find_chromium"]

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

NETWORK_OFF = (
    "--proxy-server=127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",
    "--host-resolver-rules=MAP * ~NOTFOUND",
)
"""Flags that leave a page no network (see the module docstring)."""


class BrowserError(RuntimeError):
    """Chromium is missing, did not start, or did not answer."""


def find_chromium() -> str | None:
    """Path of a Chromium executable (``$CHROMIUM`` first), or None."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _dup_high(fd: int) -> int:
    return fcntl.fcntl(fd, fcntl.F_DUPFD, 10)


class Chromium:
    """A headless Chromium with one page, driven over the DevTools pipe.

    Parameters
    ----------
    width, height : int
        Window (viewport) size in CSS pixels.
    executable : str or None
        Chromium to run (default: :func:`find_chromium`).
    extra_args : sequence of str
        More command-line flags.

    Attributes
    ----------
    console_errors : list of str
        Every console error, uncaught exception and failed load reported so far.
    console_messages : list of str
        Every console message (all levels).
    """

    def __init__(
        self,
        width: int = 1280,
        height: int = 800,
        executable: str | None = None,
        extra_args: Sequence[str] = (),
    ) -> None:
        exe = executable or find_chromium()
        if exe is None:
            raise BrowserError(
                "no Chromium found (install Debian's package 'chromium', or set $CHROMIUM)"
            )
        self._profile = tempfile.mkdtemp(prefix="comanip-chromium-")
        args = [
            exe,
            "--headless",
            "--no-sandbox",  # CI runs as root, where Chromium's sandbox refuses to start
            "--remote-debugging-pipe",
            f"--user-data-dir={self._profile}",
            f"--window-size={width},{height}",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--mute-audio",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            # Without a GPU, compositing on the CPU and the GPU thread inside the browser save
            # about 1.5 s of start-up per WebGL context on this machine (bench_replay.py).
            "--disable-gpu-compositing",
            "--in-process-gpu",
            "--hide-scrollbars",
            *NETWORK_OFF,
            *extra_args,
            "about:blank",
        ]
        to_browser_r, to_browser_w = os.pipe()
        from_browser_r, from_browser_w = os.pipe()
        # Move the child's ends above 2..4 first, so that placing them at 3 and 4 cannot clobber
        # one with the other.
        child_in, child_out = _dup_high(to_browser_r), _dup_high(from_browser_w)
        os.close(to_browser_r)
        os.close(from_browser_w)

        def place_pipes() -> None:
            os.dup2(child_in, 3)
            os.dup2(child_out, 4)

        self._proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=place_pipes,  # the caller is single-threaded while it starts
            close_fds=False,  # every other descriptor is non-inheritable (PEP 446)
        )
        os.close(child_in)
        os.close(child_out)
        self._write_fd = to_browser_w
        self._read_fd = from_browser_r
        self._next_id = 0
        self._replies: dict[int, dict[str, Any]] = {}
        self._cond = threading.Condition()
        self._closed = False
        self.console_errors: list[str] = []
        self.console_messages: list[str] = []
        self._reader = threading.Thread(target=self._read_loop, daemon=True)
        self._reader.start()
        self._session: str | None = None
        self._attach()

    # ------------------------------------------------------------------ protocol plumbing
    def _read_loop(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self._read_fd, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self._cond:
                    self._closed = True
                    self._cond.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                self._dispatch(json.loads(raw))

    def _dispatch(self, msg: dict[str, Any]) -> None:
        if "id" in msg:
            with self._cond:
                self._replies[int(msg["id"])] = msg
                self._cond.notify_all()
            return
        method = msg.get("method", "")
        p = msg.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(_remote_text(a) for a in p.get("args", []))
            self.console_messages.append(f"{p.get('type')}: {text}")
            if p.get("type") in ("error", "assert"):
                self.console_errors.append(f"console.{p.get('type')}: {text}")
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            exc = d.get("exception", {}).get("description") or d.get("text", "")
            self.console_errors.append(f"uncaught: {exc}")
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            self.console_messages.append(f"log {e.get('level')}: {e.get('text')}")
            if e.get("level") == "error":
                self.console_errors.append(f"log: {e.get('text')} {e.get('url', '')}".strip())
        elif method == "Network.loadingFailed":
            self.console_errors.append(f"load failed: {p.get('errorText')}")

    def send(self, method: str, params: dict[str, Any] | None = None, timeout: float = 60.0) -> Any:
        """Send a DevTools command to the page (or the browser before a page is attached).

        Raises
        ------
        BrowserError
            If Chromium answers with an error, exits, or does not answer within ``timeout`` s.
        """
        with self._cond:
            self._next_id += 1
            msg_id = self._next_id
        msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params or {}}
        if self._session is not None:
            msg["sessionId"] = self._session
        data = json.dumps(msg).encode("utf-8") + b"\0"
        try:
            os.write(self._write_fd, data)
        except OSError as exc:
            raise BrowserError(f"Chromium is gone ({exc})") from exc
        deadline = time.monotonic() + timeout
        with self._cond:
            while msg_id not in self._replies:
                left = deadline - time.monotonic()
                if self._closed or left <= 0:
                    what = "exited" if self._closed else f"did not answer {method} in {timeout} s"
                    raise BrowserError(f"Chromium {what}")
                self._cond.wait(left)
            reply = self._replies.pop(msg_id)
        if "error" in reply:
            raise BrowserError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def _attach(self) -> None:
        targets = self.send("Target.getTargets")["targetInfos"]
        pages = [t for t in targets if t.get("type") == "page"]
        if pages:
            target = pages[0]["targetId"]
        else:
            target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Runtime", "Log", "Page", "Network"):
            self.send(f"{domain}.enable")

    # ------------------------------------------------------------------ page API
    def open(self, url: str, ready: str | None = None, timeout: float = 60.0) -> float:
        """Load ``url``; with ``ready`` (a JavaScript expression) wait until it is true.

        Returns
        -------
        float
            Seconds from the navigation request until the page was loaded (and ``ready``).
        """
        start = time.perf_counter()
        self.send("Page.navigate", {"url": url}, timeout)
        self.wait_for("document.readyState === 'complete'", timeout)
        if ready is not None:
            self.wait_for(ready, timeout)
        return time.perf_counter() - start

    def evaluate(self, expression: str, timeout: float = 60.0) -> Any:
        """The value of a JavaScript expression (promises awaited).

        Raises
        ------
        BrowserError
            If the expression throws.
        """
        res = self.send(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
            timeout,
        )
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            text = d.get("exception", {}).get("description") or d.get("text", "")
            raise BrowserError(f"evaluating {expression!r}: {text}")
        return res.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 60.0, poll: float = 0.05) -> None:
        """Wait until a JavaScript expression is truthy.

        Raises
        ------
        BrowserError
            After ``timeout`` s (the message lists the console errors so far).
        """
        deadline = time.monotonic() + timeout
        while True:
            with contextlib.suppress(BrowserError):
                if self.evaluate(expression, timeout):
                    return
            if time.monotonic() > deadline:
                raise BrowserError(
                    f"{expression!r} not true after {timeout} s; console errors: "
                    f"{self.console_errors}"
                )
            time.sleep(poll)

    def screenshot(self) -> bytes:
        """A PNG of the viewport."""
        data = self.send("Page.captureScreenshot", {"format": "png"})["data"]
        return base64.b64decode(data)

    def close(self) -> None:
        """Close the browser (kill it if it does not exit) and remove its profile."""
        if self._proc.poll() is None:
            self._session = None
            with contextlib.suppress(BrowserError):
                self.send("Browser.close", timeout=5.0)
            try:
                self._proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for fd in (self._write_fd, self._read_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _remote_text(obj: dict[str, Any]) -> str:
    if "value" in obj:
        return str(obj["value"])
    return str(obj.get("description", obj.get("type", "")))
