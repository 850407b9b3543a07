"""Latency of `cueball serve` on loopback: the first picture, one push, and a bounded load.

The server runs as its own process (`cueball serve --models shipped:oc-rect-1b`, or
``--models``), the client here (httpx, one thread per concurrent request). Measured in one run:

- reference: the same work in-process, without HTTP -- simulating and imagining (OC, 1 ball,
  60 frames) a push with the library's functions;
- push: one `/api/imagine` (OC + truth, 1 ball, 60 frames), median of ``--repeats``, as a ratio
  of the reference (target, issue 18: shown <= 0.5 s after release);
- plan: one `/api/plan` (reach, its default budget), median of ``--repeats`` (target, issue
  31: <= 1.5 s);
- first picture: what the page loads before it draws (`/`, app.js, style.css, `/api/info`,
  `/api/world`), sequentially, median of ``--repeats`` (target <= 1 s; the page itself reports
  its own figure to `/api/timing`, which the server logs);
- load: ``--concurrent`` (50) `/api/imagine` requests at once; all must succeed; median and
  p95 latency;
- page: with Debian's chromium and chromedriver, the page itself opened ``--pushes`` times in
  headless Chromium, one push dragged each time: the first-picture and push-shown times the
  page reports (and the server logs).

    python benchmarks/serve.py
    python benchmarks/serve.py --concurrent 20 --repeats 5
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np

MODEL = "shipped:oc-rect-1b"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(port: int, models: str = MODEL) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "cueball", "serve", "--port", str(port),
                             "--models", models], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(url + "/api/info", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise SystemExit(f"the server exited: {proc.stdout.read()}")
        time.sleep(0.1)
    proc.kill()
    raise SystemExit("the server did not answer within 60 s")


def reference(world: dict, force, frames: int, repeats: int) -> float:
    """Median seconds of the same push simulated and imagined in-process."""
    from cueball.imagination import imagine
    from cueball.physics import simulate
    from cueball.predictors import get
    from cueball.tasks import push
    from cueball.world import World

    pred = get(MODEL, horizon=1)
    w = push(World.from_dict(world), 0, np.asarray(force))
    times = []
    for _ in range(repeats + 1):
        t = time.perf_counter()
        simulate(w, frames)
        imagine(pred, [w], frames)
        times.append(time.perf_counter() - t)
    return statistics.median(times[1:])


def browser_timings(url: str, pushes: int) -> dict | None:
    """The page's own figures (first picture after opening, push shown after release), from
    headless Chromium (None without chromium / chromedriver): opens the page ``pushes`` times
    and drags one push each time, then reads what the page reported to ``/api/timing``."""
    import shutil

    browser, driver_path = shutil.which("chromium"), shutil.which("chromedriver")
    if not (browser and driver_path):
        return None
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,1000"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=opts)
    before = len(httpx.get(url + "/api/timings").json()["timings"])
    try:
        for _ in range(pushes):
            driver.get(url + "/")
            wait = WebDriverWait(driver, 60, poll_frequency=0.05)
            wait.until(lambda d: d.execute_script("return window.cueballApp.image !== null"))
            canvas = driver.find_element(By.ID, "table")
            x, y = driver.execute_script("return window.cueballApp.ballCanvasXY(0)")
            cx, cy = driver.execute_script("const r = arguments[0].getBoundingClientRect();"
                                           "return [r.left + r.width / 2, r.top + r.height / 2]",
                                           canvas)
            (ActionChains(driver).move_to_element_with_offset(canvas, int(x - cx), int(y - cy))
             .click_and_hold().move_by_offset(40, 15).move_by_offset(40, 15).release()
             .perform())
            wait.until(lambda d: d.execute_script("return window.cueballApp.rollout !== null"))
            time.sleep(0.3)  # the page posts its timing after drawing
    finally:
        driver.quit()
    got = httpx.get(url + "/api/timings").json()["timings"][before:]
    return {k: [t[k] for t in got if k in t] for k in ("first_picture_ms", "push_shown_ms")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--concurrent", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--pushes", type=int, default=5, help="browser page loads and pushes")
    ap.add_argument("--models", default=MODEL,
                    help="the server's checkpoints; the page's suggestion for a 1-ball world "
                         "pushes and plans (e.g. shipped:oc-rect-1b,shipped:oc-small-rect-1b)")
    args = ap.parse_args()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = start_server(port, args.models)
    try:
        with httpx.Client(base_url=url, timeout=600) as c:
            world = c.post("/api/world", json={"family": "rect", "balls": 1, "seed": 0}).json()
            body = {"world": world["world"], "ball": 0, "force": [52000.0, -21000.0],
                    "frames": args.frames, "models": [world["suggested"][0]]}
            c.post("/api/imagine", json=body).raise_for_status()  # warm-up
            push = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                c.post("/api/imagine", json=body).raise_for_status()
                push.append(time.perf_counter() - t)
            first = []
            for i in range(args.repeats):
                t = time.perf_counter()
                for path in ("/", "/static/app.js", "/static/style.css", "/api/info"):
                    c.get(path).raise_for_status()
                c.post("/api/world", json={"family": "rect", "balls": 1, "seed": i}
                       ).raise_for_status()
                first.append(time.perf_counter() - t)
            table = np.array(world["world"]["table"]["vertices"], dtype=float)
            plan = {"world": world["world"], "task": "reach", "ball": 0,
                    "target": (table.mean(0) + [40.0, 30.0]).tolist(),
                    "model": world["suggested"][0]}
            c.post("/api/plan", json=plan).raise_for_status()  # warm-up
            plans = []
            for i in range(args.repeats):
                t = time.perf_counter()
                c.post("/api/plan", json={**plan, "seed": i}).raise_for_status()
                plans.append(time.perf_counter() - t)

        def one(_):
            t = time.perf_counter()
            r = httpx.post(url + "/api/imagine", json=body, timeout=600)
            return r.status_code, time.perf_counter() - t

        t0 = time.perf_counter()
        with ThreadPoolExecutor(args.concurrent) as ex:
            results = list(ex.map(one, range(args.concurrent)))
        wall = time.perf_counter() - t0
        page = browser_timings(url, args.pushes)
    finally:
        proc.terminate()
        proc.wait(10)
    ref = reference(world["world"], body["force"], args.frames, args.repeats)
    lat = sorted(s for _, s in results)
    ok = sum(code == 200 for code, _ in results)
    p95 = lat[min(len(lat) - 1, int(np.ceil(0.95 * len(lat))) - 1)]
    med_push = statistics.median(push)
    print(f"reference (in-process simulate + OC imagine, 1 ball, {args.frames} frames): "
          f"{ref * 1000:.0f} ms")
    print(f"push over HTTP: median {med_push * 1000:.0f} ms = {med_push / ref:.2f}x the "
          f"reference (target <= 500 ms)")
    print(f"plan over HTTP (reach, the task's default budget, 1 ball): median "
          f"{statistics.median(plans) * 1000:.0f} ms = {statistics.median(plans) / ref:.1f}x the "
          f"reference (target <= 1500 ms)")
    print(f"first picture (page, script, style, info, world): median "
          f"{statistics.median(first) * 1000:.0f} ms (target <= 1000 ms)")
    print(f"load: {args.concurrent} concurrent imagine requests, {ok} answered 200 in "
          f"{wall:.1f} s; latency median {statistics.median(lat):.2f} s, p95 {p95:.2f} s "
          f"({statistics.median(lat) / ref:.1f}x / {p95 / ref:.1f}x the reference)")
    if page is None:
        print("page (headless Chromium): not measured, no chromium / chromedriver")
    else:
        fp, ps = page["first_picture_ms"], page["push_shown_ms"]
        print(f"page (headless Chromium, {len(ps)} loads and pushes, as the page reports them): "
              f"first picture median {statistics.median(fp):.0f} ms (max {max(fp):.0f}; "
              f"target <= 1000), push shown median {statistics.median(ps):.0f} ms "
              f"(max {max(ps):.0f}; target <= 500)")
    if ok != len(results):
        raise SystemExit(f"{len(results) - ok} requests failed")


if __name__ == "__main__":
    main()
