"""The viewer in a real browser: headless Chromium (Debian's ``chromium``, or $FLOWPLAN_CHROMIUM)
driven by playwright loads the self-contained page from disk and the served page, and checks
that it renders, lists the scenes, raises no console errors, and that moving the slider,
the keys and picking a rollout change the drawing. Skips with the reason where no browser
or no playwright is installed (``.ci/run`` installs both)."""

from __future__ import annotations

import json
import os
import shutil
import threading

import pytest

from flowplan.data.womd import write_scenarios
from flowplan.planner.registry import build_planner
from flowplan.sim.replay import ReplaySim
from flowplan.sim.rollout import rollout
from flowplan.viz.web.collect import collect
from flowplan.viz.web.page import write_static
from flowplan.viz.web.server import ViewerServer

from conftest import make_scenario

#: a digest of a canvas: (pixels that are not white, a hash of every pixel)
DIGEST = """(id) => {
  const c = document.querySelector(id);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0, h = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i] < 245 || d[i + 1] < 245 || d[i + 2] < 245) n++;
    h = (Math.imul(h, 31) + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) >>> 0;
  }
  return [n, h];
}"""


def _chromium() -> str | None:
    env = os.environ.get("FLOWPLAN_CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found (apt-get install chromium, or set FLOWPLAN_CHROMIUM)")
    pw = sync_api.sync_playwright().start()
    try:
        b = pw.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
    except Exception as e:  # a browser that cannot start here is a skip, not a failure of the viewer
        pw.stop()
        pytest.skip(f"{exe} does not start headless: {str(e).splitlines()[0]}")
    yield b
    b.close()
    pw.stop()


@pytest.fixture(scope="module")
def entries(tmp_path_factory, tiny):
    """A scene with a K = 3 plan, a scene without, and a closed-loop rollout."""
    root = tmp_path_factory.mktemp("viewer")
    scenes = [make_scenario(seed=1, num_agents=5), make_scenario(seed=2)]
    write_scenarios(root / "scenes.tfrecord", scenes)
    plan = build_planner("flow-adaptive", tiny[0]).plan(scenes[0], num_samples=3, seed=0).to_json()
    (root / "plan.json").write_text(json.dumps(plan))
    r = rollout(ReplaySim(scenes[1]), build_planner("constant-velocity"))
    r.save(root / "drive" / "rollouts" / "replay-log" / "synthetic-2" / "constant-velocity.npz")
    return collect([root / "scenes.tfrecord", root / "plan.json", root / "drive"]), root


def _open(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 860})
    problems = []
    page.on("console", lambda m: m.type == "error" and problems.append(f"console error: {m.text}"))
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    return page, problems


def _check_page(page, problems, n_entries, shot):
    assert page.locator("#scenes tbody tr").count() == n_entries
    assert page.evaluate("window.flowplanViewer.errors") == []
    # the first scene (with its plan) is drawn: map, agents, plan; the plots too
    n0, h0 = page.evaluate(DIGEST, "#map")
    assert n0 > 2000, "the map canvas is (nearly) blank"
    assert page.evaluate(DIGEST, ".plot canvas")[0] > 500
    assert page.evaluate("window.flowplanViewer.item.plan.samples.length") == 3
    # the mouse over the ego: the readout names it and gives the world position
    ego = page.evaluate("""() => { const s = window.flowplanViewer, it = s.item, a = it.agents.find((a) => a.sdc);
        const t = s.step, r = document.getElementById('map').getBoundingClientRect();
        return [r.left + r.width / 2 + (a.x[t] - s.view.cx) * s.view.scale,
                r.top + r.height / 2 - (a.y[t] - s.view.cy) * s.view.scale]; }""")
    page.mouse.move(*ego)
    hud = page.locator("#hud").inner_text()
    assert "ego id 100, vehicle" in hud and "(world)" in hud
    # the slider moves time and the drawing changes
    page.evaluate("(v) => { const s = document.getElementById('slider'); s.value = v; "
                  "s.dispatchEvent(new Event('input')); }", 60)
    assert page.evaluate("window.flowplanViewer.step") == 60
    n1, h1 = page.evaluate(DIGEST, "#map")
    assert h1 != h0
    # step keys
    page.locator("#map").focus()
    page.keyboard.press("ArrowRight")
    page.keyboard.press("Shift+ArrowRight")
    assert page.evaluate("window.flowplanViewer.step") == 71
    assert page.evaluate(DIGEST, "#map")[1] != h1
    # a layer toggle redraws without the plan
    page.locator("input[data-layer='plan']").uncheck()
    assert page.evaluate("window.flowplanViewer.layers.plan") is False
    page.screenshot(path=str(shot))
    # the rollout: the slider runs through its ticks and shows the plan of each tick
    page.locator("#scenes tbody tr").nth(2).click()
    page.wait_for_function("window.flowplanViewer.item && window.flowplanViewer.item.kind === 'rollout'")
    assert page.get_attribute("#slider", "max") == "80"
    ha = page.evaluate(DIGEST, "#map")[1]
    page.keyboard.press("End")
    assert page.evaluate("window.flowplanViewer.step") == 80 and page.evaluate(DIGEST, "#map")[1] != ha
    assert "score" in page.locator("#info-body").inner_text()
    # play runs at real time (10 steps per second at dt = 0.1 s), measured on the page's own clock
    # so a busy machine cannot fail it: it moves, and never ahead of the time that has passed
    page.keyboard.press("Home")
    page.evaluate("window.__t0 = performance.now(); document.getElementById('play').click()")
    page.wait_for_function("window.flowplanViewer.step >= 3", timeout=20000)
    step, elapsed_ms = page.evaluate("document.getElementById('play').click(); "
                                     "[window.flowplanViewer.step, performance.now() - window.__t0]")
    assert 3 <= step <= int(elapsed_ms / 100) + 1
    assert page.evaluate("window.flowplanViewer.playing") is False
    assert problems == []


def test_static_page_in_chromium(browser, entries, tmp_path):
    items, _ = entries
    out = write_static(items, tmp_path / "view.html")
    page, problems = _open(browser, out.as_uri())
    try:
        _check_page(page, problems, len(items), tmp_path / "static.png")
    finally:
        page.close()


def test_served_page_in_chromium(browser, entries, tmp_path):
    items, _ = entries
    server = ViewerServer(items, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        page, problems = _open(browser, server.url)
        try:
            _check_page(page, problems, len(items), tmp_path / "served.png")
            page.locator("#filter").fill("constant")
            assert page.locator("#scenes tbody tr:not([hidden])").count() == 1
        finally:
            page.close()
    finally:
        server.shutdown()
        server.server_close()
