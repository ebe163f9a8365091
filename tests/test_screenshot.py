"""The docs' screenshot waits until the recording is drawn (issue #22): its frame test against made-up
frames here, and end to end in headless Chromium where Debian's chromium and the playwright package are
installed (skipped elsewhere, with the reason)."""

from __future__ import annotations

import importlib.util
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nasrem.errors import NasremError
from nasrem.viewer import screenshot as shot


def _png(grey: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(grey.astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


RNG = np.random.default_rng(3)
BLANK = np.full((60, 80), 250.0)
WELCOME = BLANK.copy()
WELCOME[10:20, 10:70] = 20.0  # a headline
RECORDING = RNG.uniform(0, 255, (60, 80))  # panels everywhere


class FakePage:
    """What wait_until_drawn uses of a playwright page, showing ``frames`` in turn (then the last)."""

    def __init__(self, frames: list[np.ndarray]) -> None:
        self.frames = [_png(f) for f in frames]
        self.shown = 0

    def goto(self, url: str, **kw: object) -> None:
        self.url = url

    def screenshot(self, **kw: object) -> bytes:
        png = self.frames[min(self.shown, len(self.frames) - 1)]
        self.shown += 1
        return png

    def wait_for_timeout(self, ms: float) -> None:
        pass


def test_the_picture_is_the_first_settled_frame_of_the_recording_not_the_welcome_page() -> None:
    page = FakePage([BLANK, WELCOME, WELCOME, RECORDING, RECORDING])
    png = shot.wait_until_drawn(page, "http://viewer/?url=x", shot._grey(_png(WELCOME)), timeout_s=5.0)
    assert png == _png(RECORDING) and page.shown == 5  # drawn at the 4th, the same at the 5th


def test_a_viewer_that_shows_only_its_welcome_page_is_an_error_not_a_picture() -> None:
    page = FakePage([BLANK, WELCOME])
    with pytest.raises(NasremError, match="welcome page"):
        shot.wait_until_drawn(page, "http://viewer/?url=x", shot._grey(_png(WELCOME)), timeout_s=0.05)


def test_the_welcome_reference_is_a_drawn_page_that_stands_still() -> None:
    page = FakePage([BLANK, BLANK, WELCOME, WELCOME])
    np.testing.assert_array_equal(shot.welcome_reference(page, "http://viewer/", 5.0), WELCOME)
    assert page.shown == 4


BROWSER = os.path.exists(shot.CHROMIUM) and importlib.util.find_spec("playwright") is not None
NEEDS_BROWSER = pytest.mark.skipif(
    not BROWSER, reason=f"needs Debian's chromium at {shot.CHROMIUM} and the playwright package (pip install .[docs])"
)


@pytest.mark.slow
@NEEDS_BROWSER
def test_a_recording_is_drawn_in_headless_chromium(tmp_path: Path) -> None:
    rrd, out = tmp_path / "run.rrd", tmp_path / "shot.png"
    run = [sys.executable, "-m", "nasrem", "run", "configs/puma.yaml", "--lockstep", "--duration", "0.5"]
    assert subprocess.run([*run, "--rerun", f"save:{rrd}", "--quiet"], capture_output=True).returncode == 0
    proc = subprocess.run(
        [sys.executable, "-m", "nasrem.viewer.screenshot", "--rrd", str(rrd), str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert shot._grey(out.read_bytes()).std() > 30.0  # the recording's panels (the welcome page: about 20)


@pytest.mark.slow
@NEEDS_BROWSER
def test_a_recording_that_never_arrives_fails_with_a_timeout(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    run = [sys.executable, "-m", "nasrem", "run", "configs/puma.yaml", "--lockstep", "--duration", "0.2"]
    assert subprocess.run([*run, "--rerun", f"save:{rrd}", "--quiet"], capture_output=True).returncode == 0
    with shot.serve_recording(rrd) as url:  # the viewer is served; the recording's port is a dead one
        dead = f"{url.split('?', 1)[0]}?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{shot.free_port()}%2Fproxy"
        with pytest.raises(NasremError, match="did not draw the recording within 45 s"):
            shot.capture(dead, tmp_path / "shot.png", wait_s=45.0)
    assert not (tmp_path / "shot.png").exists()
