"""Headless Chromium (Debian's ``chromium``) driven over the Chrome DevTools Protocol, for tests
that check a page as a browser draws it (tests/test_report_page_browser.py).

``Browser()`` starts ``chromium --headless`` with a throw-away profile and a debugging port of
its own choosing, connects to its page target with ``websocket-client``, and collects every
console error, uncaught exception and error log entry of the page (``errors``). No browser is
downloaded: :func:`chromium_path` finds the system one (scripts/bootstrap.sh --clients installs
it) or None.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import tempfile
import time
from typing import Any
import urllib.request

from batwing_testing import wait_until

CANDIDATES = ('chromium', 'chromium-browser')


def chromium_path() -> str | None:
    for name in CANDIDATES:
        p = shutil.which(name)
        if p:
            return p
    return None


class CdpError(RuntimeError):
    pass


class Browser:
    """One headless Chromium with one page; a context manager."""

    def __init__(self, width: int = 1280, height: int = 900, timeout_s: float = 30.0) -> None:
        import websocket
        exe = chromium_path()
        if exe is None:
            raise CdpError('no chromium on PATH (scripts/bootstrap.sh --clients installs it)')
        self.timeout_s = timeout_s
        self.profile = tempfile.mkdtemp(prefix='batwing-chromium-')
        self.proc = subprocess.Popen(
            [exe, '--headless', '--no-sandbox', '--disable-gpu', '--no-first-run',
             '--no-default-browser-check', '--disable-extensions', '--hide-scrollbars',
             '--mute-audio', '--disable-background-networking', '--remote-debugging-port=0',
             f'--user-data-dir={self.profile}', f'--window-size={width},{height}',
             'about:blank'],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            env={**os.environ, 'HOME': self.profile})
        port = self._port()

        def pages() -> list:
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list', timeout=5) as r:
                return [t for t in json.load(r) if t.get('type') == 'page']
        try:
            found = wait_until(pages, timeout_s, interval_s=0.1, what='a page target')
        except TimeoutError:
            self.close()
            raise CdpError('chromium opened no page target') from None
        self.ws = websocket.create_connection(found[0]['webSocketDebuggerUrl'],
                                              timeout=timeout_s, suppress_origin=True)
        self._ids = itertools.count(1)
        self.events: list[dict[str, Any]] = []
        self.errors: list[str] = []
        for domain in ('Page', 'Runtime', 'Log'):
            self.call(f'{domain}.enable')

    def _port(self) -> int:
        assert self.proc.stderr is not None
        deadline = time.monotonic() + self.timeout_s
        seen = []
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line:
                if self.proc.poll() is not None:
                    break
                continue
            seen.append(line.strip())
            m = re.search(r'DevTools listening on ws://[^:]+:(\d+)/', line)
            if m:
                return int(m.group(1))
        self.close()
        raise CdpError('chromium did not open its DevTools port: ' + ' | '.join(seen[-5:]))

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        ws = getattr(self, 'ws', None)
        if ws is not None:
            try:
                ws.close()
            except Exception:  # noqa: BLE001
                pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    # --- protocol --------------------------------------------------------------------------
    def _note(self, msg: dict[str, Any]) -> None:
        self.events.append(msg)
        method, p = msg.get('method'), msg.get('params') or {}
        if method == 'Runtime.consoleAPICalled' and p.get('type') in ('error', 'assert'):
            self.errors.append('console.error: ' + ' '.join(
                str(a.get('value', a.get('description', ''))) for a in p.get('args', [])))
        elif method == 'Runtime.exceptionThrown':
            d = p.get('exceptionDetails') or {}
            self.errors.append('exception: ' + str((d.get('exception') or {}).get(
                'description') or d.get('text')))
        elif method == 'Log.entryAdded' and (p.get('entry') or {}).get('level') == 'error':
            e = p['entry']
            self.errors.append(f"log error: {e.get('text')} ({e.get('url', '')})")

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        i = next(self._ids)
        self.ws.send(json.dumps({'id': i, 'method': method, 'params': params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get('id') == i:
                if 'error' in msg:
                    raise CdpError(f"{method}: {msg['error']}")
                return msg.get('result') or {}
            self._note(msg)

    def wait_event(self, method: str, timeout_s: float | None = None) -> dict[str, Any]:
        for msg in self.events:
            if msg.get('method') == method:
                self.events.remove(msg)
                return msg
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while time.monotonic() < deadline:
            self.ws.settimeout(max(0.05, deadline - time.monotonic()))
            msg = json.loads(self.ws.recv())
            self._note(msg)
            if msg.get('method') == method:
                self.events.remove(msg)
                return msg
        raise CdpError(f'no {method} within {timeout_s or self.timeout_s} s')

    def evaluate(self, expression: str, await_promise: bool = False) -> Any:
        r = self.call('Runtime.evaluate', expression=expression, returnByValue=True,
                      awaitPromise=await_promise)
        if 'exceptionDetails' in r:
            raise CdpError(f"evaluate: {r['exceptionDetails']}")
        return (r.get('result') or {}).get('value')

    def wait_for(self, expression: str, timeout_s: float | None = None) -> float:
        """Poll ``expression`` until true; the seconds it took."""
        t0 = time.monotonic()
        try:
            wait_until(lambda: self.evaluate(f'!!({expression})'), timeout_s or self.timeout_s,
                       interval_s=0.05, what=expression)
        except TimeoutError:
            raise CdpError(f'{expression} not true within {timeout_s or self.timeout_s} s') \
                from None
        return time.monotonic() - t0

    def open(self, path: Path) -> float:
        """Navigate to a file; the seconds until its load event."""
        t0 = time.monotonic()
        self.events.clear()
        self.call('Page.navigate', url=Path(path).resolve().as_uri())
        self.wait_event('Page.loadEventFired')
        return time.monotonic() - t0

    def screenshot(self, path: Path, full_page: bool = True) -> Path:
        params: dict[str, Any] = {'format': 'png'}
        if full_page:
            size = self.call('Page.getLayoutMetrics')['cssContentSize']
            params.update(captureBeyondViewport=True,
                          clip={'x': 0, 'y': 0, 'width': size['width'],
                                'height': size['height'], 'scale': 1})
        data = self.call('Page.captureScreenshot', **params)['data']
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)
