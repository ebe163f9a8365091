"""A picture of the Rerun web viewer in headless Chromium (for the docs), from a run or a recording.

    python -m nasrem.viewer.screenshot --url http://localhost:9090/?url=... docs/viewer.png   # a live run (serve)
    python -m nasrem.viewer.screenshot --rrd runs/<run-id>.rrd docs/viewer.png               # after a run

With ``--rrd`` the recording is first compacted (``rerun rrd optimize``: the viewer logs small
chunks, one per entity and drain, which the wasm viewer ingests slowly), then served by the ``rerun``
CLI (``--serve-web``) on free ports for as long as the picture takes. Chromium is Debian's
(``apt-get install chromium``), driven by the Python ``playwright`` package (a documentation/test-only
dependency; ``playwright install`` is not needed and does not work on these machines). On GPU-less
machines the page renders through SwiftShader; the wasm viewer needs about 20 s to load (``--wait``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

from nasrem.errors import NasremError
from nasrem.viewer.rerun_mode import _rerun_executable

CHROMIUM = "/usr/bin/chromium"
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


def capture(url: str, out: Path, wait_s: float = 20.0, width: int = 1600, height: int = 1000) -> Path:
    """Open ``url`` in headless Chromium, wait ``wait_s`` [s] for the wasm viewer, save a PNG to ``out``."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise NasremError("the screenshot needs the 'playwright' package (pip install playwright)") from exc
    if not os.path.exists(CHROMIUM):
        raise NasremError(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    out.parent.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url, wait_until="load", timeout=60_000)
            page.wait_for_timeout(wait_s * 1000)
            # A live viewer keeps ingesting while the run goes on: the first frame can take long to settle.
            page.screenshot(path=str(out), timeout=180_000)
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: ``--url URL`` or ``--rrd FILE``, then the PNG path."""
    p = argparse.ArgumentParser(prog="python -m nasrem.viewer.screenshot", description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--url", help="a web viewer URL (e.g. printed by nasrem run --rerun serve)")
    src.add_argument("--rrd", type=Path, help="a recording to serve and show")
    p.add_argument("out", type=Path, help="the PNG to write")
    p.add_argument("--wait", type=float, default=20.0, help="seconds to let the viewer load [s]")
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
