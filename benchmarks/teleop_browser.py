"""Stick event in the browser -> set-point at the back-end, and the page's frame rate.

Starts ``softcath teleop`` (the shipped chain, simulator back-end) on
127.0.0.1 and opens the page in Debian's chromium (Playwright). The on-screen
stick is dragged around a circle (the paper's Fig. 27 trace) with pointer
moves at about 60 per second for ``--duration-s``. Each stick message carries
the pointer event's time (``performance.timeOrigin + event.timeStamp``); the
server measures from it to the moment the back-end's ``set_pressures``
returned with the set-points of the first loop step that used that sample.
Browser and server read the same machine clock; the offset between the
page's clock and Python's is measured by bracketing and reported.

Targets (issue): latency <= 20 ms at the 95th percentile; 3-D view >= 30 fps.

    .venv/bin/python benchmarks/teleop_browser.py [--duration-s 20] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _teleop_server import TeleopProcess  # noqa: E402

from softcath.bench import machine_info  # noqa: E402
from softcath.units import MS  # noqa: E402

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def clock_offset_ms(page) -> tuple[float, float]:
    """(page clock - Python clock, half the bracket) in ms, best of 20 brackets."""
    best = None
    for _ in range(20):
        t0 = time.time() / MS
        b = page.evaluate("() => performance.timeOrigin + performance.now()")
        t1 = time.time() / MS
        if best is None or t1 - t0 < best[1] * 2:
            best = (b - (t0 + t1) / 2, (t1 - t0) / 2)
    return best


def run(duration_s: float = 20.0) -> dict:
    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium")
    if exe is None:
        raise SystemExit("Debian's chromium is needed (scripts/setup-system.sh installs it)")
    with TeleopProcess() as srv, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(srv.url)
        while not page.evaluate("() => !!(window.softcath && window.softcath.state && "
                                "window.softcath.state.step >= 0)"):
            time.sleep(0.05)
        offset, offset_err = clock_offset_ms(page)
        stats0 = srv.stats()["session"]["stick_event_to_setpoint"]["n"]
        box = page.locator("#stick").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        r = box["width"] * 0.35
        page.mouse.move(cx, cy)
        page.mouse.down()
        fps, t_end, k = [], time.monotonic() + duration_s, 0
        next_fps = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            a = 2 * math.pi * k / 120  # one turn every 2 s
            page.mouse.move(cx + r * math.cos(a), cy - r * math.sin(a))
            k += 1
            if time.monotonic() >= next_fps:
                fps.append(page.evaluate("() => window.softcath.fps"))
                next_fps += 1.0
            time.sleep(1 / 60)
        page.mouse.up()
        time.sleep(0.3)
        stats = srv.stats()
        page_info = page.evaluate("() => ({drawn: window.softcath.framesDrawn, "
                                  "gaps: window.softcath.frameGaps, "
                                  "states: window.softcath.statesReceived, "
                                  "delays: window.softcath.inputDelaysMs, "
                                  "raw: 'onpointerrawupdate' in window})")
        browser.close()
    lat = stats["session"]["stick_event_to_setpoint"]
    recv = stats["session"]["stick_receive_to_setpoint"]
    delays = sorted(page_info["delays"])

    def pct(a, q):
        return round(a[min(len(a) - 1, int(q / 100 * len(a)))], 3) if a else None

    fps = fps[2:] if len(fps) > 4 else fps  # the first seconds include page start-up
    return {
        "duration_s": duration_s,
        "pointer_moves": k,
        "stick_samples_timed": lat["n"] - stats0 if lat["n"] >= stats0 else lat["n"],
        "stick_to_setpoint_p50_ms": lat["p50_ms"],
        "stick_to_setpoint_p95_ms": lat["p95_ms"],
        "stick_to_setpoint_p99_ms": lat["p99_ms"],
        "stick_to_setpoint_max_ms": lat["max_ms"],
        # Where the time goes: in the browser before the page's handler ran, and
        # in the server from the message's arrival to the set-points.
        "browser_input_delay_p50_ms": pct(delays, 50),
        "browser_input_delay_p95_ms": pct(delays, 95),
        "server_receive_to_setpoint_p50_ms": recv["p50_ms"],
        "server_receive_to_setpoint_p95_ms": recv["p95_ms"],
        "pointerrawupdate": page_info["raw"],
        "page_clock_offset_ms": round(offset, 3),
        "page_clock_offset_uncertainty_ms": round(offset_err, 3),
        "view_fps_min": round(min(fps), 1) if fps else None,
        "view_fps_median": round(statistics.median(fps), 1) if fps else None,
        "page_frames_drawn": page_info["drawn"],
        "page_state_frames": page_info["states"],
        "page_state_frame_gaps": page_info["gaps"],
        "loop_missed_fraction": round(stats["session"]["loop"]["missed_fraction"], 6),
        "load_average_1min": round(os.getloadavg()[0], 2),  # the machine is shared
        "machine": machine_info(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=20.0, help="drag time, s (20)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    out = run(args.duration_s)
    if args.json:
        print(json.dumps(out))
    else:
        for key, v in out.items():
            print(f"{key:34s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
