"""The rerun view the way a user sees it (issue 22 §3): a recorded run's view served by the rerun
web viewer (``rerun --serve-web`` on 127.0.0.1), opened in headless Chromium (Debian's
``chromium``, driven by Playwright; WebGL through the software rasteriser), screenshotted, and its
map panels checked for drawn maps - not the viewer's background, not "No data available".

Needs /usr/bin/chromium (``scripts/setup_browser.sh`` installs it with apt; ``.ci/run`` calls it);
without it the test is skipped, saying so. ``MAISAC_SCREENSHOT_DIR=docs/img`` keeps the screenshot
(``rerun_view.png``) for the README.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.synthetic_run import synthetic_run

CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')
#: The viewer loads its WebAssembly and paints with the software rasteriser: on a busy 2-core host
#: that took 45-100 s; the test looks every few seconds up to this long.
PAINT_TIMEOUT_S = 300.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def colourful_share(image: np.ndarray) -> float:
    """Share of the pixels of an (H, W, 3) uint8 region that are saturated colour (a viridis map
    cell) rather than the viewer's dark grey background, its grey text or its white labels."""
    rgb = image[..., :3].astype(int)
    return float(np.mean((rgb.max(axis=-1) - rgb.min(axis=-1)) > 60))


def panel(image: np.ndarray, column: int, rows: tuple[float, float]) -> np.ndarray:
    """The part of the default blueprint's four equal columns (0-based ``column``) between the
    fractions ``rows`` of the height (the top bar and the time panel included in the height)."""
    h, w = image.shape[:2]
    return image[int(rows[0] * h) : int(rows[1] * h), column * w // 4 : (column + 1) * w // 4]


@pytest.mark.skipif(CHROMIUM is None, reason='no chromium on this host (scripts/setup_browser.sh installs it)')
def test_the_web_viewer_shows_the_maps_of_a_recorded_run(tmp_path):
    from PIL import Image
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    from maisac_ros.commands.main import main

    run = synthetic_run(tmp_path / 'run.mcap', n_cpi=3)
    rrd = tmp_path / 'run.rrd'
    assert main(['view', str(run.bag), '-o', str(rrd), '--quiet']) == 0
    web, grpc = _free_port(), _free_port()
    rerun = Path(sys.executable).parent / 'rerun'
    server = subprocess.Popen(
        [str(rerun), '--serve-web', '--bind', '127.0.0.1', '--web-viewer-port', str(web), '--port', str(grpc)]
        + [str(rrd)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the `rerun` script starts the viewer binary: stop them as a group
    )
    shot = tmp_path / 'view.png'
    shares: list[tuple[float, float]] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=['--no-sandbox', '--use-gl=angle', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
            )
            page = browser.new_page(viewport={'width': 1800, 'height': 1000})
            url = f'http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy'
            deadline = time.monotonic() + PAINT_TIMEOUT_S
            while True:
                try:
                    page.goto(url)
                    break
                except PlaywrightError:  # the server is still starting
                    assert server.poll() is None and time.monotonic() < deadline, 'the rerun web viewer did not start'
                    time.sleep(1.0)
            while time.monotonic() < deadline:
                time.sleep(5.0)
                try:  # while the viewer compiles its WebAssembly the page may not answer in time
                    page.screenshot(path=str(shot), timeout=60_000)
                except PlaywrightTimeout:
                    continue
                image = np.asarray(Image.open(shot).convert('RGB'))
                # column 2 (0-based 1): the BS map (top third) and Eve's map (middle third)
                shares.append(
                    (colourful_share(panel(image, 1, (0.06, 0.33))), colourful_share(panel(image, 1, (0.38, 0.64))))
                )
                if min(shares[-1]) > 0.1:
                    break
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(10)
        # nothing of the server outlives the test (its binary is a child of the script)
        deadline = time.monotonic() + 10
        while _group_alive(server.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _group_alive(server.pid), 'the rerun web viewer outlived the test'
    assert shares, f'the page gave no screenshot within {PAINT_TIMEOUT_S:g} s'
    assert min(shares[-1]) > 0.1, f'map panels not drawn (colourful share BS, Eve per look): {shares}'
    # the rest of the window is not all colour (the test can fail the other way: a map is a few
    # cells in a panel of labels and background)
    assert colourful_share(panel(image, 3, (0.0, 1.0))) < 0.5
    keep = os.environ.get('MAISAC_SCREENSHOT_DIR')
    if keep:
        shutil.copy(shot, Path(keep) / 'rerun_view.png')
