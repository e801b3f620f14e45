"""The Meshcat recording of a run, opened in a real browser (headless Chromium): the scene is
drawn, not a blank canvas."""

from __future__ import annotations

import shutil
import subprocess
import tempfile

import cv2
import numpy as np
import pytest

from transplanter.cli import main

CHROMIUM = shutil.which("chromium")


def _screenshot(html, shot, attempts: int = 3, timeout: float = 60.0):
    """Chromium's headless screenshot of `html`, taken once the page has loaded (`--timeout`
    caps the wait), not `--virtual-time-budget`: the recording's animation loop never lets
    virtual time run out, so Chromium can hang on this page (docs/results.md, "Counts the tests
    check"). A hung browser is still killed and tried again with a fresh profile; a screenshot it
    wrote before hanging is used."""
    for _ in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            try:
                subprocess.run(
                    [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                     "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync",
                     f"--user-data-dir={profile}", "--use-angle=swiftshader",
                     "--enable-unsafe-swiftshader", "--timeout=20000",
                     f"--screenshot={shot}", "--window-size=800,600", html.as_uri()],
                    check=True, capture_output=True, timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        if shot.is_file():
            return cv2.imread(str(shot))
    return None


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (make test installs "
                                              "Debian's chromium package)")
def test_recording_draws_the_scene(tmp_path):
    scenario = tmp_path / "one.yaml"
    scenario.write_text("world: {tray_type: 32}\nperception: {mode: oracle}\nmax_cells: 1\n")
    html = tmp_path / "run.html"
    assert main(["simulate", "--scenario", str(scenario), "--record", str(html),
                 "--no-progress"]) == 0
    text = html.read_text()
    assert "<html" in text.lower() and len(text) > 100_000  # self-contained: meshes inline

    shot = tmp_path / "shot.png"
    image = _screenshot(html, shot)
    assert image is not None and image.shape[:2] == (600, 800)
    b, g, r = (image[..., k].astype(int) for k in range(3))
    # The black trays and the green seedlings: neither is in Meshcat's grey background, so a
    # blank canvas (no WebGL, nothing loaded) has none of them.
    dark = np.count_nonzero(np.maximum(np.maximum(r, g), b) < 40)
    green = np.count_nonzero((g > r + 25) & (g > b + 25))
    assert dark > 2000, f"only {dark} tray-black pixels"
    assert green > 50, f"only {green} leaf-green pixels"
