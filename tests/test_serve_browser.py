"""cueball serve in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``; `.ci/run` installs them) driven by Selenium. Loads the page, drags a push
from a ball, waits for the rollouts, presses plan on a target and saves a screenshot
(``$CUEBALL_ARTIFACTS``, default ``test-artifacts/``). Without a browser the test is skipped,
unless ``CUEBALL_REQUIRE_BROWSER=1`` (CI) makes that a failure."""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
webdriver = pytest.importorskip("selenium.webdriver")

ROOT = Path(__file__).resolve().parents[1]
BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


PAYLOAD = "document.title = 'pwned'"
"""What a hostile results file tries to run (test_results_pages_run_no_script)."""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    import uvicorn

    from cueball.serve import ServeConfig, create_app

    results = tmp_path_factory.mktemp("results")
    (results / "evil.md").write_text(
        f"# Results\n\n<script>{PAYLOAD}</script>\n\n<img src=x onerror=\"{PAYLOAD}\">\n\n"
        f"[a link](javascript:{PAYLOAD})\n\n<a href=\"javascript:{PAYLOAD}\" id=\"bad\">x</a>\n")
    (results / "evil.html").write_text(f"<html><head><title>t</title><script>{PAYLOAD}"
                                       "</script></head><body onload=\"" + PAYLOAD + "\">"
                                       "<p>hi</p></body></html>")
    cfg = ServeConfig(port=_free_port(), models=("shipped:oc-rect-1b",), results=str(results))
    srv = uvicorn.Server(uvicorn.Config(create_app(cfg), host=cfg.host, port=cfg.port,
                                        log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    for _ in range(200):
        if srv.started:
            break
        time.sleep(0.05)
    assert srv.started, "the server did not start"
    yield f"http://{cfg.host}:{cfg.port}"
    srv.should_exit = True
    thread.join(10)


@pytest.fixture(scope="module")
def browser():
    if not (BROWSER and DRIVER):
        if os.environ.get("CUEBALL_REQUIRE_BROWSER"):
            pytest.fail("CUEBALL_REQUIRE_BROWSER is set but chromium / chromedriver are missing")
        pytest.skip("no chromium and chromedriver (apt-get install chromium chromium-driver)")
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = BROWSER
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1400,1000"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    yield driver
    driver.quit()


def _wait(driver, script: str, timeout: float = 60.0):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.1).until(
        lambda d: d.execute_script(script))


def _to_element(driver, element, page_xy):
    """Offsets of page point ``page_xy`` from ``element``'s centre (what Selenium moves by)."""
    r = driver.execute_script("const r = arguments[0].getBoundingClientRect();"
                              "return [r.left + r.width / 2, r.top + r.height / 2];", element)
    return int(round(page_xy[0] - r[0])), int(round(page_xy[1] - r[1]))


def test_push_imagine_and_plan_in_a_browser(server, browser):
    import httpx
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    browser.get(server + "/")
    _wait(browser, "return window.cueballApp && window.cueballApp.image !== null")
    canvas = browser.find_element(By.ID, "table")
    before = browser.execute_script("return arguments[0].toDataURL()", canvas)
    assert browser.execute_script("return window.cueballApp.rollout") is None

    # drag a push from ball 0
    ball = browser.execute_script("return window.cueballApp.ballCanvasXY(0)")
    dx, dy = _to_element(browser, canvas, ball)
    (ActionChains(browser).move_to_element_with_offset(canvas, dx, dy).click_and_hold()
     .move_by_offset(30, 10).move_by_offset(60, 25).release().perform())
    _wait(browser, "const s = window.cueballApp; return s.rollout !== null && s.frame > 5")
    rollout = browser.execute_script("const r = window.cueballApp.rollout;"
                                     "return [r.truth.length, Object.keys(r.imagined)];")
    assert rollout[0] == 61 and "oc-rect-1b" in rollout[1] and "cv" in rollout[1]
    after = browser.execute_script("return arguments[0].toDataURL()", canvas)
    assert after != before  # the rollout is drawn
    truth, imagined = browser.execute_script(  # one read: the table is redrawn every frame
        "const t = s => [...document.querySelectorAll(s)].map(e => e.textContent);"
        "return [t('#positions td.truth'), t('#positions td.imagined')];")
    assert truth and imagined and "," in truth[0] and "/" in imagined[0]
    _wait(browser, "return document.querySelectorAll('#glimpses img').length === 4")

    # click a target and press plan
    target = browser.execute_script(  # the table's centre, or a point away from the ball
        "const s = window.cueballApp, v = s.world.table.vertices;"
        "const xs = v.map(p => p[0]), ys = v.map(p => p[1]);"
        "const x0 = Math.min(...xs), x1 = Math.max(...xs);"
        "const y0 = Math.min(...ys), y1 = Math.max(...ys);"
        "const c = [(x0 + x1) / 2, (y0 + y1) / 2], b = s.world.positions[0];"
        "const far = Math.hypot(c[0] - b[0], c[1] - b[1]) > 90;"
        "return s.worldToPage(far ? c : [x0 + 0.2 * (x1 - x0), y0 + 0.2 * (y1 - y0)]);")
    tx, ty = _to_element(browser, canvas, target)
    ActionChains(browser).move_to_element_with_offset(canvas, tx, ty).click().perform()
    assert browser.execute_script("return window.cueballApp.target") is not None
    browser.find_element(By.ID, "plan").click()
    _wait(browser, "return /closest [0-9.]+ px/.test(document.getElementById('plan-result')"
                   ".textContent)", timeout=120)
    text = browser.find_element(By.ID, "plan-result").text
    assert "reach planned with oc-rect-1b" in text and "at 25 px" in text
    assert browser.execute_script("return window.cueballApp.plan.last_generation.length") == 16

    out = Path(os.environ.get("CUEBALL_ARTIFACTS", ROOT / "test-artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    assert browser.save_screenshot(str(out / "serve.png"))
    timings = httpx.get(server + "/api/timings").json()["timings"]
    assert any("first_picture_ms" in t for t in timings)
    assert any("push_shown_ms" in t for t in timings)


def test_fifty_concurrent_imagine_requests_are_all_answered(server):
    """The bounded load of issue 18 on loopback (benchmarks/serve.py times it): 50 imagine
    requests at once (OC, 1 ball, 60 frames), each answered 200 with the full rollouts, while
    a light request still gets through."""
    from concurrent.futures import ThreadPoolExecutor

    import httpx

    world = httpx.post(server + "/api/world", json={"balls": 1, "seed": 9}).json()["world"]
    body = {"world": world, "force": [45000.0, 30000.0], "frames": 60,
            "models": ["oc-rect-1b"]}

    def one(_):
        r = httpx.post(server + "/api/imagine", json=body, timeout=300)
        return r.status_code, r.json()

    with ThreadPoolExecutor(50) as ex:
        futures = [ex.submit(one, i) for i in range(50)]
        light = httpx.get(server + "/api/info", timeout=30)  # not stuck behind the queue
        results = [f.result() for f in futures]
    assert light.status_code == 200
    assert [code for code, _ in results] == [200] * 50
    first = results[0][1]["imagined"]["oc-rect-1b"]
    assert len(first) == 61 and all(r["imagined"]["oc-rect-1b"] == first for _, r in results)


def test_results_pages_run_no_script(server, browser):
    """A results folder is someone else's: its markdown's raw HTML is sanitised and its .html
    files are served under a policy that forbids script -- no payload runs on the API's
    origin, in a real browser."""
    for page in ("evil.md", "evil.html"):
        browser.get(f"{server}/results/{page}")
        time.sleep(0.3)
        assert browser.title != "pwned", page
        assert browser.execute_script("return document.title") != "pwned", page
    browser.get(f"{server}/results/evil.md")
    for link in browser.find_elements("tag name", "a"):
        assert not (link.get_attribute("href") or "").lower().startswith("javascript:")
