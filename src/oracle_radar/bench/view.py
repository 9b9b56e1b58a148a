"""The live view left open: ``oracle bench view``.

The page of :class:`~oracle_radar.service.web.LiveView`, with a floor plan and zones, in
headless Chromium (Selenium), fed slots at ``rate_hz`` (three people walking circles, a
fourth coming and going so that track ids keep changing) for ``minutes``. Every
``every_s`` seconds: the slots the page has drawn against those published (does it keep
up?), its JavaScript heap (Chromium's ``performance.memory``, precise) and its DOM nodes.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class ViewPoint:
    wall_s: float
    published: int
    drawn: int
    heap_mb: float
    dom_nodes: int


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (chromium and driver):
        raise RuntimeError(
            "needs Chromium and ChromeDriver (apt-get install chromium chromium-driver)"
        )
    opts = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--enable-precise-memory-info", "--js-flags=--expose-gc"):  # fmt: skip
        opts.add_argument(arg)
    opts.binary_location = chromium
    return webdriver.Chrome(service=Service(driver), options=opts)


def _slot(k: int, rate_hz: float) -> bytes:
    t = k / rate_hz
    tracks = [
        {"id": 1 + p, "x": 3.5 + (1 + 0.5 * p) * math.cos(t * 0.6 + 2 * p),
         "y": 2 + (0.8 + 0.3 * p) * math.sin(t * 0.6 + 2 * p), "vx": 0.0, "vy": 0.0}
        for p in range(3)
    ]  # fmt: skip
    if (k // int(5 * rate_hz)) % 2:  # a fourth person for 5 s of every 10, a new id each time
        tracks.append({"id": 100 + k // int(5 * rate_hz), "x": 6.5, "y": 3.5, "vx": 0.0, "vy": 0.0})
    return json.dumps({"t": t, "tracks": tracks}).encode()


def run_view(
    minutes: float = 10.0, rate_hz: float = 15.0, every_s: float = 60.0
) -> list[ViewPoint]:
    from oracle_radar.io.site import parse_site
    from oracle_radar.service.web import LiveView
    from oracle_radar.service.zones import ZoneWatch, site_json

    desk, door = [[0, 0], [2, 0], [2, 2], [0, 2]], [[6, 3], [7, 3], [7, 4], [6, 4]]
    room = [[0, 0], [7, 0], [7, 4], [0, 4]]
    site = parse_site({"name": "lab", "floor": room, "zones": {"desk": desk, "door": door}})
    watch = ZoneWatch(site)
    radars = {
        "r1": {"x": 0.05, "y": 2.0, "theta_deg": -90.0},
        "r2": {"x": 3.5, "y": 0.05, "theta_deg": 0.0},
    }
    view = LiveView("127.0.0.1", 0, dict, lambda: radars, dict, site=lambda: site_json(site),
                    zones=watch.as_dict)  # fmt: skip
    browser = _browser()
    out: list[ViewPoint] = []
    probe = (
        "return [Number(document.getElementById('status').dataset.slots || 0),"
        " performance.memory.usedJSHeapSize, document.getElementsByTagName('*').length]"
    )
    try:
        browser.get(f"http://127.0.0.1:{view.port}/")
        if not view.wait_for_streams(1):
            raise RuntimeError("the page opened no event stream within 10 s")
        start = time.monotonic()
        k, next_probe = 0, 0.0
        while True:
            now = time.monotonic() - start
            if now >= minutes * 60:
                break
            while k < now * rate_hz:  # publish at the rate, on the clock
                body = _slot(k, rate_hz)
                slot = json.loads(body)
                watch.update(slot["t"], [t["id"] for t in slot["tracks"]],
                             [[t["x"], t["y"]] for t in slot["tracks"]])  # fmt: skip
                view.publish(body)
                k += 1
            if now >= next_probe:
                browser.execute_script("if (window.gc) gc();")
                drawn, heap, nodes = browser.execute_script(probe)
                out.append(ViewPoint(now, k, int(drawn), heap / 1e6, int(nodes)))
                next_probe += every_s
            time.sleep(0.5 / rate_hz)
        # the last slots: until the page has drawn them, or its count has not moved for
        # 0.5 s (the view sends the latest slot: one that came while the one before was
        # on its way is skipped, so a page may never draw them all)
        deadline, seen, still = time.monotonic() + 10.0, -1, time.monotonic()
        while time.monotonic() < deadline:
            drawn = int(browser.execute_script(probe)[0])
            if drawn >= k or time.monotonic() - still >= 0.5:
                break
            if drawn != seen:
                seen, still = drawn, time.monotonic()
            time.sleep(0.05)
        browser.execute_script("if (window.gc) gc();")
        drawn, heap, nodes = browser.execute_script(probe)
        out.append(ViewPoint(time.monotonic() - start, k, int(drawn), heap / 1e6, int(nodes)))
    finally:
        browser.quit()
        view.close()
    return out


def format_view(points: list[ViewPoint]) -> str:
    lines = [
        "| s | slots published | slots drawn | behind | JS heap MB | DOM nodes |",
        "|---|---|---|---|---|---|",
    ]
    for p in points:
        lines.append(
            f"| {p.wall_s:.0f} | {p.published} | {p.drawn} | {p.published - p.drawn} | "
            f"{p.heap_mb:.2f} | {p.dom_nodes} |"
        )
    return "\n".join(lines)
