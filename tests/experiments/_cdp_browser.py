"""Headless Chromium driven over the Chrome DevTools protocol (a small websocket client).

``open_page(path)`` loads a local HTML file in a fresh headless Chromium and returns what a
reader's browser would show: console errors and uncaught exceptions, every image's
``naturalWidth``, and a PNG screenshot.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

#: the flags of the issue (and a window size); plus a fresh --user-data-dir per launch
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,1600",
)
NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    for name in NAMES:
        p = shutil.which(name)
        if p:
            return p
    return None


def install_chromium(timeout: float = 900.0) -> tuple[str | None, str]:
    """Debian's chromium via apt-get when running as root; (path or None, reason)."""
    found = find_chromium()
    if found:
        return found, "found"
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return None, "chromium is not installed and the tests do not run as root (no apt-get)"
    if shutil.which("apt-get") is None:
        return None, "chromium is not installed and there is no apt-get on this machine"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    try:
        subprocess.run(
            ["apt-get", "update", "-qq"],
            env=env,
            timeout=timeout,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "chromium"],
            env=env,
            timeout=timeout,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except (subprocess.SubprocessError, OSError) as exc:
        return None, f"apt-get install chromium failed: {exc}"
    found = find_chromium()
    return found, "installed" if found else "apt-get ran but no chromium binary was found"


@dataclass
class PageResult:
    errors: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)
    screenshot: bytes = b""
    title: str = ""
    text_length: int = 0


class _Session:
    def __init__(self, ws_url: str, timeout: float):
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=timeout, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict] = []

    def send(self, method: str, params: dict | None = None, timeout: float = 60.0) -> dict:
        self.next_id += 1
        mid = self.next_id
        self.ws.send(json.dumps({"id": mid, "method": method, "params": params or {}}))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)
        raise TimeoutError(f"no reply to {method} within {timeout} s")

    def wait_event(self, method: str, timeout: float = 60.0) -> dict:
        for e in self.events:
            if e.get("method") == method:
                return e
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = json.loads(self.ws.recv())
            self.events.append(msg)
            if msg.get("method") == method:
                return msg
        raise TimeoutError(f"no {method} within {timeout} s")

    def close(self):
        self.ws.close()


def _errors(events) -> list[str]:
    out = []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append(
                f"exception: {d.get('text')} {d.get('exception', {}).get('description', '')}"
            )
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(
                "console.error: "
                + " ".join(str(a.get("value", a.get("description"))) for a in p.get("args", []))
            )
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            ent = p["entry"]
            out.append(f"log ({ent.get('source')}): {ent.get('text')} {ent.get('url', '')}")
    return out


def open_page(chromium: str, path, *, timeout: float = 60.0) -> PageResult:
    """Load ``path`` (a local HTML file) and collect errors, images and a screenshot."""
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="aoaswarm-chromium-") as profile:
        proc = subprocess.Popen(
            [
                chromium,
                *FLAGS,
                f"--user-data-dir={profile}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            port_file = Path(profile) / "DevToolsActivePort"
            end = time.monotonic() + timeout
            while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
                if proc.poll() is not None:
                    raise RuntimeError(f"chromium exited with status {proc.returncode}")
                if time.monotonic() > end:
                    raise TimeoutError("chromium did not open its DevTools port")
                time.sleep(0.05)
            port = int(port_file.read_text().split()[0])
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                targets = json.loads(r.read())
            page = next(t for t in targets if t.get("type") == "page")
            s = _Session(page["webSocketDebuggerUrl"], timeout)
            try:
                for dom in ("Runtime.enable", "Log.enable", "Page.enable"):
                    s.send(dom)
                s.send(
                    "Emulation.setDeviceMetricsOverride",
                    {"width": 1280, "height": 1600, "deviceScaleFactor": 1, "mobile": False},
                )
                s.send("Page.navigate", {"url": url})
                s.wait_event("Page.loadEventFired", timeout)
                js = (
                    "Promise.all(Array.from(document.images).map(i => i.decode().then("
                    "() => 1, () => 0))).then(() => JSON.stringify({title: document.title, "
                    "text: document.body.innerText.length, images: Array.from(document.images)"
                    ".map(i => ({complete: i.complete, width: i.naturalWidth, "
                    "height: i.naturalHeight, alt: i.alt}))}))"
                )
                got = s.send(
                    "Runtime.evaluate",
                    {"expression": js, "awaitPromise": True, "returnByValue": True},
                )
                info = json.loads(got["result"]["value"])
                shot = s.send("Page.captureScreenshot", {"format": "png"})
                time.sleep(0.2)  # late console messages
                s.ws.settimeout(0.3)
                try:
                    while True:
                        s.events.append(json.loads(s.ws.recv()))
                except Exception:  # timeout: no more events
                    pass
                return PageResult(
                    errors=_errors(s.events),
                    images=info["images"],
                    screenshot=base64.b64decode(shot["data"]),
                    title=info["title"],
                    text_length=int(info["text"]),
                )
            finally:
                s.close()
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
