"""recording.html opens in headless Chromium, offline, and draws a non-blank 3-D canvas."""

import os
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
from PIL import Image

from nerfreach.runs import simulate
from nerfreach.scenarios import scenario_path

CHROMIUM = shutil.which("chromium")

pytestmark = pytest.mark.skipif(
    CHROMIUM is None,
    reason="chromium is not installed (.ci/run installs Debian's chromium; "
    "or apt-get install -y chromium)",
)

ATTEMPT_TIMEOUT_S = 45.0
"""How long one headless Chromium attempt may take before it is killed and tried again.
Software WebGL beside the rest of the suite on 2 busy cores has taken more than 15 s."""

PNG_END = b"IEND\xaeB`\x82"
"""The last 8 bytes of every PNG file: the IEND chunk and its CRC."""


def _complete_png(path) -> bool:
    """Whether ``path`` holds a whole PNG (it ends with the IEND chunk)."""
    try:
        return path.read_bytes().endswith(PNG_END)
    except OSError:
        return False


def _screenshot(url: str, out_png, profile_dir, budget_ms: int = 3000) -> np.ndarray:
    """Renders ``url`` headless and returns the screenshot as an (H, W, 3) uint8 array.

    Headless Chromium now and then hangs after taking a screenshot; each attempt runs in its
    own process group, which is killed whole after ``ATTEMPT_TIMEOUT_S``, and is tried up to 3
    times.
    """
    command = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",  # software WebGL without a GPU (newer Chromium asks)
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile_dir}",
        "--window-size=800,600",
        f"--virtual-time-budget={budget_ms}",
        f"--screenshot={out_png}",
        url,
    ]
    stderr = ""
    for _ in range(3):
        process = subprocess.Popen(
            command,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        deadline = time.monotonic() + ATTEMPT_TIMEOUT_S
        while True:
            try:
                stderr = process.communicate(timeout=0.5)[1]
                break
            except subprocess.TimeoutExpired:
                # Hung after writing the whole screenshot, or past the attempt's time.
                if _complete_png(out_png) or time.monotonic() > deadline:
                    os.killpg(process.pid, signal.SIGKILL)
                    stderr = process.communicate()[1]
                    break
        if _complete_png(out_png):
            break
    assert _complete_png(out_png), f"no screenshot; chromium said:\n{stderr[-2000:]}"
    return np.asarray(Image.open(out_png).convert("RGB"))


def test_recording_draws_the_scene_offline(tmp_path):
    run = tmp_path / "run"
    simulate(scenario_path("s2"), run, seed=0, duration_s=1.0, figures=False)
    recording = run / "recording.html"
    assert recording.stat().st_size > 100_000  # the viewer's JavaScript is embedded

    blank_html = tmp_path / "blank.html"
    blank_html.write_text("<!DOCTYPE html><html><body></body></html>\n")
    blank = _screenshot(blank_html.as_uri(), tmp_path / "blank.png", tmp_path / "profile_blank")
    shot = _screenshot(recording.as_uri(), tmp_path / "recording.png", tmp_path / "profile")

    gray_blank = blank.astype(float).mean(axis=2)
    gray = shot.astype(float).mean(axis=2)
    assert gray_blank.var() < 1.0
    # The 3-D view (background gradient, grid, objects) varies far more than a blank page.
    assert gray.var() > 100.0 + 100.0 * gray_blank.var()
    # The obstacles are drawn in red: many strongly red pixels.
    red = (shot[..., 0] > 140) & (shot[..., 1] < 90) & (shot[..., 2] < 90)
    assert red.sum() > 300, f"only {red.sum()} red pixels"
