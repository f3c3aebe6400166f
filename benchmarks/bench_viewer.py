"""How heavy the web viewer is: page size, load time and the time to draw one step, in
headless Chromium, for scenes planned with K samples (default: the shared real WOMD scenes,
the busiest map and track counts available, and SUMO scenes generated here).

For each input the page is built with ``flowplan view --static`` (plans made on the fly),
loaded from disk, and every step of the first scene is drawn in turn as the slider does it
(the map from its cache, signals, agents, samples, predictions, the six plots). The table
reports the file size, the time until the page is ready, and the median / max ms per drawn
step; real-time play needs < 100 ms per step (10 steps per second), smooth play far less.

    python benchmarks/bench_viewer.py [INPUTS...] [--samples K] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "womd"

STEP_TIMES = """() => {
  const s = document.getElementById('slider'), n = +s.max + 1, out = [];
  for (let t = 0; t < n; t++) {
    const t0 = performance.now();
    s.value = t; s.dispatchEvent(new Event('input'));
    out.push(performance.now() - t0);
  }
  return out;
}"""


def _inputs(args, tmp: Path) -> list[tuple[str, list[str]]]:
    if args.inputs:
        return [(Path(p).name, [p]) for p in args.inputs]
    out = []
    for name in ("womd_scenario_input.tfrecord", "motion_data_one_scenario.tfrecord"):
        if (SHARED / name).exists():
            out.append((name, [str(SHARED / name)]))
    gen = tmp / "sumo"
    subprocess.run([sys.executable, "-m", "flowplan.cli.main", "generate", "--out", str(gen), "--scenarios", "4",
                    "--networks", "town", "--seed", "3"], check=True, capture_output=True)
    out.append(("sumo town (generated)", [str(gen)]))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("inputs", nargs="*")
    ap.add_argument("--samples", type=int, default=6)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "viewer.json")
    args = ap.parse_args()
    exe = shutil.which("chromium")
    if exe is None:
        print("no chromium (bash scripts/install_browser.sh)", file=sys.stderr)
        return 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        tmp = Path(tmp)
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        for label, paths in _inputs(args, tmp):
            page_file = tmp / "view.html"
            subprocess.run([sys.executable, "-m", "flowplan.cli.main", "view", *paths, "--method", "flow-adaptive",
                            "--samples", str(args.samples), "--limit", "1", "--static", str(page_file)], check=True,
                           capture_output=True)
            page = browser.new_page(viewport={"width": 1500, "height": 950})
            t0 = time.perf_counter()
            page.goto(page_file.as_uri())
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            ready = (time.perf_counter() - t0) * 1e3
            info = page.evaluate("() => { const i = window.flowplanViewer.item; return [i.agents.length, "
                                 "i.map.lanes.length + i.map.road_lines.length + i.map.road_edges.length, i.num_steps]; }")
            times = sorted(page.evaluate(STEP_TIMES))
            errors = page.evaluate("window.flowplanViewer.errors")
            page.close()
            rows.append({"input": label, "agents": info[0], "map_polylines": info[1], "steps": info[2],
                         "samples": args.samples, "page_mb": round(page_file.stat().st_size / 1e6, 2),
                         "ready_ms": round(ready, 1), "step_ms_median": round(times[len(times) // 2], 2),
                         "step_ms_max": round(times[-1], 2), "errors": errors})
        browser.close()
    print(f"{'input':34s} {'agents':>6s} {'map':>5s} {'steps':>5s} {'MB':>5s} {'ready ms':>8s} {'step ms p50':>11s} "
          f"{'max':>6s}")
    for r in rows:
        print(f"{r['input']:34s} {r['agents']:6d} {r['map_polylines']:5d} {r['steps']:5d} {r['page_mb']:5.2f} "
              f"{r['ready_ms']:8.0f} {r['step_ms_median']:11.2f} {r['step_ms_max']:6.1f}"
              + (f"  errors: {r['errors']}" if r["errors"] else ""))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "browser": exe,
                                     "samples": args.samples, "rows": rows}, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
