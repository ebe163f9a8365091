"""A picture of the Rerun web viewer in headless Chromium (for the docs), from a run or a recording.

    python -m nasrem.viewer.screenshot --url http://localhost:9090/?url=... docs/viewer.png   # a live run (serve)
    python -m nasrem.viewer.screenshot --rrd runs/<run-id>.rrd docs/viewer.png               # after a run

With ``--rrd`` the recording is first compacted (``rerun rrd optimize``: the viewer logs small
chunks, one per entity and drain, which the wasm viewer ingests slowly), then served by the ``rerun``
CLI (``--serve-web``) on free ports for as long as the picture takes. Chromium is Debian's
(``apt-get install chromium``), driven by the Python ``playwright`` package (a documentation/test-only
dependency; ``playwright install`` is not needed and does not work on these machines). On GPU-less
machines the page renders through SwiftShader; the wasm viewer needs about 20 s to load.

The picture is taken once the recording is drawn, not after a fixed time: the viewer is first opened
without a recording, and its welcome page, once it stands still, is the reference; then with the
recording, frames are taken every 2 s until one is neither blank (the wasm still loading) nor close to
the welcome page, and (for a recording that stops changing) two frames in a row agree. No such frame
within ``--wait`` seconds is an error (exit 1), not a picture of the welcome page. Measured on this
project's VM: blank for the first second, the welcome page at 5 s, the recording's panels at 18 s; the
recording's frame is 19 grey levels (mean absolute difference) from the welcome page, two welcome
frames 1.5 apart at most.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from nasrem.errors import NasremError
from nasrem.viewer.rerun_mode import _rerun_executable

CHROMIUM = "/usr/bin/chromium"
#: Polling the page for the drawn recording [s].
POLL_S = 2.0
#: A frame whose grey levels spread less than this is blank (the wasm viewer not drawn yet).
BLANK_STD = 5.0
#: A frame further than this from the welcome page (mean absolute grey difference) shows a recording.
FROM_WELCOME = 5.0
#: Two frames closer than this are the same picture (a recording drawn to the end).
SAME = 0.5
#: After the first drawn frame, wait at most this long for the picture to stand still [s] (a live run never does).
SETTLE_S = 30.0

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
]


def free_port() -> int:
    """A TCP port free on localhost right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return
        time.sleep(0.2)
    raise NasremError(f"nothing listens on port {port} after {timeout_s:g} s")


def optimize_recording(rrd: Path, out: Path) -> Path:
    """Compact the chunks of ``rrd`` into ``out`` with ``rerun rrd optimize`` (same data, fewer chunks)."""
    exe = _rerun_executable()
    if exe is None:
        raise NasremError("no 'rerun' executable found (pip install rerun-sdk)")
    r = subprocess.run([exe, "rrd", "optimize", str(rrd), "-o", str(out)], capture_output=True, text=True)
    if r.returncode != 0:
        raise NasremError(f"rerun rrd optimize {rrd} failed: {r.stderr.strip()[-300:]}")
    return out


@contextlib.contextmanager
def serve_recording(rrd: Path, optimize: bool = True) -> Iterator[str]:
    """Serve ``rrd`` to the web viewer with the ``rerun`` CLI; yields the viewer's URL."""
    if not rrd.is_file():
        raise NasremError(f"no recording at {rrd}")
    exe = _rerun_executable()
    if exe is None:
        raise NasremError("no 'rerun' executable found (pip install rerun-sdk)")
    with contextlib.ExitStack() as stack:
        if optimize:
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="nasrem_shot_")))
            rrd = optimize_recording(rrd, tmp / rrd.name)
        yield stack.enter_context(_serve(exe, rrd))


@contextlib.contextmanager
def _serve(exe: str, rrd: Path) -> Iterator[str]:
    web, grpc = free_port(), free_port()
    cmd = [exe, "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc), str(rrd)]
    # Own process group, so stopping it also stops anything it started.
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_port(web, 30.0)
        grpc_url = f"rerun+http://127.0.0.1:{grpc}/proxy"
        yield f"http://localhost:{web}/?url={quote(grpc_url, safe='')}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def _grey(png: bytes) -> np.ndarray:
    from PIL import Image  # (pillow comes with the viewer's dependencies)

    return np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)


def _difference(a: np.ndarray, b: np.ndarray | None) -> float:
    return math.inf if b is None or a.shape != b.shape else float(np.abs(a - b).mean())


def welcome_reference(page: Any, base_url: str, timeout_s: float) -> np.ndarray:
    """The viewer's welcome page (``base_url``: the viewer without a recording), once it stands still."""
    page.goto(base_url, wait_until="load", timeout=60_000)
    deadline = time.monotonic() + timeout_s
    prev = None
    while time.monotonic() < deadline:
        frame = _grey(page.screenshot())
        if frame.std() > BLANK_STD and _difference(frame, prev) < SAME:
            return frame
        prev = frame
        page.wait_for_timeout(POLL_S * 1000)
    raise NasremError(f"the viewer at {base_url} drew no page within {timeout_s:g} s")


def wait_until_drawn(page: Any, url: str, welcome: np.ndarray, timeout_s: float, wait_s: float | None = None) -> bytes:
    """Open ``url`` and return the PNG of the first frame that shows the recording (module docstring);
    NasremError after ``timeout_s`` (the message says ``wait_s``, the whole wait, when given)."""
    page.goto(url, wait_until="load", timeout=60_000)
    deadline = time.monotonic() + timeout_s
    drawn_at = None
    prev = None
    while time.monotonic() < deadline:
        png = page.screenshot(timeout=180_000)
        frame = _grey(png)
        if frame.std() > BLANK_STD and _difference(frame, welcome) > FROM_WELCOME:
            drawn_at = drawn_at or time.monotonic()
            if _difference(frame, prev) < SAME or time.monotonic() - drawn_at > SETTLE_S:
                return png
        prev = frame
        page.wait_for_timeout(POLL_S * 1000)
    shows = "its welcome page" if drawn_at is None else "a recording still changing"
    waited = timeout_s if wait_s is None else wait_s
    raise NasremError(f"the viewer did not draw the recording within {waited:g} s (it shows {shows}); see --wait")


def capture(url: str, out: Path, wait_s: float = 120.0, width: int = 1600, height: int = 1000) -> Path:
    """Open ``url`` in headless Chromium, wait up to ``wait_s`` [s] until the recording is drawn, save a
    PNG to ``out``. NasremError when it is not drawn by then."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise NasremError("the screenshot needs the 'playwright' package (pip install playwright)") from exc
    if not os.path.exists(CHROMIUM):
        raise NasremError(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    deadline = time.monotonic() + wait_s
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
        try:
            viewport: Any = {"width": width, "height": height}
            welcome = welcome_reference(browser.new_page(viewport=viewport), url.split("?", 1)[0], wait_s)
            page = browser.new_page(viewport=viewport)
            png = wait_until_drawn(page, url, welcome, max(deadline - time.monotonic(), POLL_S), wait_s)
        finally:
            browser.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--url URL`` or ``--rrd FILE``, then the PNG path."""
    p = argparse.ArgumentParser(prog="python -m nasrem.viewer.screenshot", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--url", help="a web viewer URL (e.g. printed by nasrem run --rerun serve)")
    src.add_argument("--rrd", type=Path, help="a recording to serve and show")
    p.add_argument("out", type=Path, help="the PNG to write")
    p.add_argument(
        "--wait", type=float, default=120.0, help="at most this long for the recording to be drawn, else exit 1 [s]"
    )
    p.add_argument("--no-optimize", action="store_true", help="serve the .rrd as it is (no chunk compaction)")
    p.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT [px]")
    args = p.parse_args(argv)
    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        p.error(f"--size {args.size!r} is not WIDTHxHEIGHT")
    try:
        if args.rrd is not None:
            with serve_recording(args.rrd, optimize=not args.no_optimize) as url:
                capture(url, args.out, args.wait, w, h)
        else:
            capture(args.url, args.out, args.wait, w, h)
    except NasremError as exc:
        print(f"nasrem screenshot: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
