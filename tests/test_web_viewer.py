"""A run's recording opens in rerun's web viewer (the one that ships with rerun-sdk) in a browser.

The test records a short stand, serves the web viewer with `rerun --serve-web` and the recording
over plain HTTP on free localhost ports, opens the page in headless Chromium (Debian's `chromium`,
software WebGL) at 1600x1000 with the recording's address in `?url=`, and waits until the
blueprint's views are drawn: the 3D world on its dark background with no sheet of obstacle voxels
in front of the valve, the behaviour tree's labels in their status colours, the head camera's
frame, and the time series' lines. The screenshot is kept beside the test's files.

The recording goes by HTTP, not by `rerun --serve-web FILE`'s gRPC proxy (the README's command for a
person): the viewer and what it draws are the same, but that proxy keeps most of a core busy for as
long as it serves (two thirds to nine tenths of one, with or without a viewer connected), a core
taken on a 2-core machine from the browser and from every other test running beside this one.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun.chunk as rc

from executive.cli import main
from executive.run_views import STATUS_COLOURS

CHROMIUM = Path("/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 1600, 1000
LOAD_TIMEOUT_S = 300.0  # software WebGL on a loaded 2-core machine: the first frame can take minutes

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (apt-get install chromium)"
    ),
]
sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 30) -> np.ndarray:
    return np.all(np.abs(img.astype(int) - np.asarray(rgb)) <= tol, axis=2)


def _views(img: np.ndarray, frame_rgb: tuple[int, int, int]) -> dict[str, bool]:
    """Which of the blueprint's views are drawn, judged by their pixels (RGB, 1600x1000).

    The blueprint's columns share the width 4:3:3: the 3D world over the head camera (3:2) on the
    left, the tree over the logs in the middle, the plots on the right; a 36 px top bar and the play
    bar at the bottom. `frame_rgb`: the camera frames' typical colour (the lit wall)."""
    world, camera = img[70:590, 10:630], img[630:960, 10:630]
    tree, plots = img[70:545, 650:1110], img[70:960, 1135:1590]
    dark = (40, 44, 52)  # the 3D and tree views' background
    return {
        # the 3D view's background with the floor and the scene on it
        "world": _near(world, dark, 12).mean() > 0.15 and (~_near(world, dark, 40)).mean() > 0.3,
        # no sheet of obstacle voxels in front of the valve: the map is switched off
        "world without obstacle voxels": _near(world, (235, 130, 40), 20).mean() < 0.005,
        # the head camera's frame fills much of its view
        "camera": _near(camera, frame_rgb, 25).mean() > 0.3,
        # node labels in their status colours on the tree view's dark background
        "tree": _near(tree, dark, 12).mean() > 0.5
        and sum(int(_near(tree, c, 40).sum()) for c in STATUS_COLOURS.values()) > 50,
        # the time series' coloured lines on the white plots
        "plots": (np.ptp(plots.astype(int), axis=2) > 60).mean() > 0.003,
    }


def _frame_colour(rrd: Path) -> tuple[int, int, int]:
    """The median colour of the recording's first camera frame (a JPEG)."""
    for chunk in rc.RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == "/camera/image" and "EncodedImage:blob" in rb.schema.names:
            jpeg = np.asarray(rb.column("EncodedImage:blob")[0].values[0].values, np.uint8)
            rgb = cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            return tuple(int(c) for c in np.median(rgb.reshape(-1, 3), axis=0))
    raise AssertionError(f"no camera frame in {rrd}")


class _CorsFiles(SimpleHTTPRequestHandler):
    """The recording for the viewer, whose page is on another port: the browser fetches across ports
    only from a server that allows it (CORS)."""

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, format: str, *args: object) -> None:
        pass


@contextlib.contextmanager
def _on_one_core() -> Iterator[None]:
    """Processes started inside, and theirs, run on one core (they inherit this process's
    affinity, which is restored after). Software WebGL renders on every core it is given, and the
    suite runs other tests beside this one, real-time stacks among them that miss their deadlines
    without a core."""
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {max(cores)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, cores)


@pytest.fixture(scope="module")
def served_recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("web")
    mission = tmp / "stand.yaml"
    mission.write_text(
        f"schema_version: 1\nname: short\nworld: {REPO}/sim_worlds/worlds/valve_wheel.yaml\n"
        "budget: 1 min\ntree:\n  action: {wait: , params: {duration: 2 s}}\n"
    )
    assert main(["run", str(mission), "--out", str(tmp / "run")]) == 0
    files = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_CorsFiles, directory=str(tmp / "run")))
    threading.Thread(target=files.serve_forever, daemon=True).start()
    recording = f"http://127.0.0.1:{files.server_address[1]}/recording.rrd"
    web = _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "rerun_cli", "--serve-web", "--web-viewer-port", str(web), recording],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        # `python -m rerun_cli` runs the native server as its child: the whole group is stopped at
        # the end, or the server outlives the wrapper for the rest of the suite
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60.0
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web}", timeout=5).close()
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "rerun --serve-web did not come up"
                time.sleep(0.5)
        url = f"http://127.0.0.1:{web}?url={urllib.parse.quote(recording, safe='')}"
        yield url, tmp, _frame_colour(tmp / "run" / "recording.rrd")
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
        files.shutdown()


def test_a_run_opens_in_the_web_viewer_with_every_view_drawn(served_recording):
    url, tmp, frame_rgb = served_recording
    with _on_one_core():  # playwright's driver, which starts the browser
        p = sync_api.sync_playwright().start()
    try:
        browser = p.chromium.launch(
            executable_path=str(CHROMIUM),
            args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"],
        )
        try:
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            page.goto(url, wait_until="commit")
            page.wait_for_selector("canvas", timeout=LOAD_TIMEOUT_S * 1000)
            # Playwright's own screenshot waits for a quiet page, which a WebGL app never is: take
            # the compositor's frame over CDP instead
            cdp = page.context.new_cdp_session(page)
            deadline = time.monotonic() + LOAD_TIMEOUT_S
            while True:
                png = base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"])
                img = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                views = _views(img, frame_rgb)
                if all(views.values()) or time.monotonic() > deadline:
                    break
                time.sleep(3.0)
        finally:
            browser.close()
    finally:
        p.stop()
    (tmp / "web_viewer.png").write_bytes(png)
    assert img.shape == (HEIGHT, WIDTH, 3)
    assert all(views.values()), f"{views}; screenshot: {tmp / 'web_viewer.png'}"
