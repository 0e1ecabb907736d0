"""The ground control station's step budget and page frame rate, and the screenshot in the docs.

Usage:
    python benchmarks/gcs.py [--followers 10] [--controllers rule semp cnnmp lstm sa]
                             [--backends kinematic jsbsim] [--repeats 5] [--steps 60] [--live 20]
                             [--screenshot docs/img/gcs.png] [--stalls 5]

1. Step budget: ``LiveFlight.step`` (each follower's observation, the controller on it alone, eqs.
   4-5, the backend's step, the reward) with ``--followers`` followers, one CPU thread, for each
   backend and controller: median ms per step [min-max over repeats] against the 100 ms that 10x real time
   allows.
2. Live: the station serves the first controller at 10x with ``--followers`` followers for
   ``--live`` seconds while a headless Chromium draws the page; it reports the page's frames per
   second (sampled each second), the state messages the page received per second, the server's
   step time and the steps it fell behind. Then it saves a screenshot of the page.
3. Stalls (``--stalls``): the station flies ``rule`` at 10x with 36,000 recorded steps while one
   WebSocket page watches, and each load runs for a few seconds: nothing (the baseline, in the same
   run), 12 parallel ``trajectory.csv`` downloads, 12 parallel ``summary.json`` downloads, and a
   ``reset`` 19 times a second from the stick holder. It reports the watcher's frames per second
   and largest gap between frames, and the simulated seconds flown per wall-clock second (10 asked).
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time

import numpy as np
import torch

from fwflock.config import GcsConfig
from fwflock.gcs.live import LiveFlight
from fwflock.gcs.uvicorn_host import BackgroundServer, chromium_path


def step_budget(controllers: list[str], backends: list[str], followers: int, repeats: int, steps: int) -> None:
    print(f"## Step budget: {followers} followers, 1 thread\n")
    print("| backend | controller | ms/step, median [min-max] | 10x budget | budget / step |")
    print("|---|---|---|---|---|")
    for backend, name in ((b, c) for b in backends for c in controllers):
        f = LiveFlight(name, GcsConfig(followers=followers, backend=backend), seed=0)
        f.step()  # warm-up
        per = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(steps):
                f.step()
            per.append(1000 * (time.perf_counter() - t0) / steps)
        med = statistics.median(per)
        print(f"| {backend} | {f.controller} | {med:.2f} [{min(per):.2f}-{max(per):.2f}] | 100 ms | {100 / med:.0f}x |")


def live(controller: str, followers: int, seconds: float, screenshot: str | None) -> None:
    from playwright.sync_api import sync_playwright

    browser_path = chromium_path()
    if browser_path is None:
        sys.exit("benchmarks/gcs.py: the live part needs a Chromium (apt-get install chromium)")
    flight = LiveFlight(controller, GcsConfig(followers=followers, time_factor=10.0), seed=0)
    with BackgroundServer(flight) as server, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=browser_path, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 860})
        page.goto(server.url)
        page.wait_for_function("() => window.gcs && window.gcs.draws > 5")
        page.locator("#map").click()
        for key in ("ArrowRight", "ArrowRight", "ArrowRight"):  # a 15 deg turn, so the trails curve
            page.keyboard.press(key)
        fps, rates = [], []
        frames0, steps0, t0 = page.evaluate("window.gcs.frames"), flight.t, time.monotonic()
        for _ in range(int(seconds)):
            page.wait_for_timeout(1000)
            fps.append(page.evaluate("window.gcs.fps"))
        wall = time.monotonic() - t0
        rates.append((page.evaluate("window.gcs.frames") - frames0) / wall)
        budget = page.evaluate("window.gcs.last.budget")
        steps = flight.t - steps0
        if screenshot:
            page.screenshot(path=screenshot)
        browser.close()
    print(f"\n## Live: {flight.controller}, {followers} followers, 10x, {wall:.0f} s, headless Chromium\n")
    print("| page frames/s, median [min-max] | state messages/s | sim steps/s (10 = real time x 10) | "
          "server ms/step, mean (max) | steps behind |")  # fmt: skip
    print("|---|---|---|---|---|")
    print(
        f"| {statistics.median(fps):.0f} [{min(fps):.0f}-{max(fps):.0f}] | {rates[0]:.1f} | {steps / wall:.2f} | "
        f"{budget['step_ms_mean']:.1f} ({budget['step_ms_max']:.1f}) | {budget['late_steps']} |"
    )
    if screenshot:
        print(f"\nscreenshot: {screenshot}")


def _fill(flight: LiveFlight, steps: int) -> None:
    """``steps`` recorded steps at once (the state at the start repeated), as after a long flight."""
    from fwflock.eval.rollout import csv_step

    with flight.lock:
        n = flight.cfg.max_followers
        flight._states, flight._active = flight._states[:1] * (steps + 1), flight._active[:1] * (steps + 1)
        flight._reward, flight._collided = [np.zeros(n)] * steps, [np.zeros(n, bool)] * steps
        flight._text = [csv_step(0, flight._states[0], flight._active[0])] * steps
    flight.t = steps


DOWNLOADER = """
import sys, threading, httpx2 as httpx
base, token, route, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
def one():
    with httpx.Client(headers={"Authorization": "token " + token}, timeout=300) as c:
        c.get(base + route).raise_for_status()
threads = [threading.Thread(target=one) for _ in range(n)]
for t in threads: t.start()
for t in threads: t.join()
"""


def stalls(followers: int, seconds: float, repeats: int) -> None:
    """The watcher's frames while each load runs; downloads come from another process, as a browser's would."""
    import json
    import subprocess
    import threading

    from websockets.sync.client import connect

    print(f"\n## Stalls: rule, {followers} followers, 10x, 36,000 recorded steps\n")
    print(
        "| load | load time [s] | watcher frames/s | largest frame gap [ms], median [min-max] | "
        "sim s per wall s (10 asked) |"
    )
    print("|---|---|---|---|---|")

    def downloads(server, route: str, stop: threading.Event) -> None:
        subprocess.run([sys.executable, "-c", DOWNLOADER, server.base, server.token, route, "12"], check=True)

    def resets(server, pilot, stop: threading.Event) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            pilot.send(json.dumps({"type": "reset"}))
            time.sleep(1 / 19)

    loads = {
        f"none, {seconds:g} s (baseline)": lambda s, p: time.sleep(seconds),
        "12 x trajectory.csv at once": lambda s, p: downloads(s, "trajectory.csv", None),
        "12 x summary.json at once": lambda s, p: downloads(s, "summary.json", None),
        f"reset 19/s for {seconds:g} s": lambda s, p: resets(s, p, None),
    }
    for name, load in loads.items():
        fps, gaps, rates, spans = [], [], [], []
        for _ in range(repeats):
            flight = LiveFlight("rule", GcsConfig(followers=followers, time_factor=10.0), seed=0)
            _fill(flight, 36_000)
            with BackgroundServer(flight) as server:
                ws_url, origin = server.base.replace("http", "ws") + "ws", server.base.rstrip("/")
                auth = {"Authorization": f"token {server.token}"}
                with (
                    connect(ws_url, origin=origin, additional_headers=auth, max_queue=None) as pilot,
                    connect(ws_url, origin=origin, additional_headers=auth) as watcher,
                ):
                    time.sleep(0.5)
                    worker = threading.Thread(target=load, args=(server, pilot))
                    t0, steps0, stamps = time.monotonic(), flight.t, []
                    worker.start()
                    while worker.is_alive():
                        if json.loads(watcher.recv(timeout=30))["type"] == "state":
                            stamps.append(time.monotonic())
                    wall = time.monotonic() - t0
                    flown = (flight.t - steps0) * flight.world.dt
            spans.append(wall)
            fps.append(len(stamps) / wall)
            gaps.append(1000 * max(b - a for a, b in itertools.pairwise(stamps)))
            rates.append(flown / wall)
        med = statistics.median
        rate = "– (restarts)" if name.startswith("reset") else f"{med(rates):.1f}"
        print(
            f"| {name} | {med(spans):.1f} | {med(fps):.1f} | {med(gaps):.0f} [{min(gaps):.0f}-{max(gaps):.0f}] | "
            f"{rate} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--followers", type=int, default=10)
    ap.add_argument("--controllers", nargs="+", default=["rule", "semp", "cnnmp", "lstm", "sa"])
    ap.add_argument("--backends", nargs="+", default=["kinematic", "jsbsim"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--live", type=float, default=20.0, help="seconds of the live part (0: skip it)")
    ap.add_argument("--screenshot", default=None, help="save the page here at the end of the live part")
    ap.add_argument("--stalls", type=float, default=0.0, help="seconds per load of the stalls part (0: skip it)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    step_budget(args.controllers, args.backends, args.followers, args.repeats, args.steps)
    if args.live > 0:
        live(args.controllers[min(1, len(args.controllers) - 1)], args.followers, args.live, args.screenshot)
    if args.stalls > 0:
        stalls(args.followers, args.stalls, args.repeats)


if __name__ == "__main__":
    main()
