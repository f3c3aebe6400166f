"""Screenshot of a `flowplan view --static` page in headless Chromium (the README's pictures).

    python scripts/viewer_screenshot.py PAGE.html OUT.png [--entry N] [--step T] [--zoom F]

Needs playwright (a dev extra) and Debian's chromium (scripts/install_browser.sh)."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("page")
    ap.add_argument("out")
    ap.add_argument("--entry", type=int, default=0, help="row of the scene list")
    ap.add_argument("--step", type=int, default=None, help="time step (default: the scene's now)")
    ap.add_argument("--zoom", type=float, default=1.0, help="zoom factor around the view's centre")
    ap.add_argument("--follow", action="store_true", help="centre the view on the ego")
    ap.add_argument("--size", default="1500x950")
    args = ap.parse_args()
    exe = shutil.which("chromium")
    if exe is None:
        print("no chromium (bash scripts/install_browser.sh)", file=sys.stderr)
        return 1
    w, h = (int(v) for v in args.size.split("x"))
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        page = b.new_page(viewport={"width": w, "height": h})
        page.goto(Path(args.page).resolve().as_uri() + f"#{args.entry}")
        page.wait_for_selector("body[data-ready='1']", timeout=30_000)
        if args.follow:
            page.locator("input[data-layer='follow']").check()
        if args.zoom != 1.0:
            page.evaluate("(f) => { const v = window.flowplanViewer.view; v.scale *= f; }", args.zoom)
        if args.step is not None:
            page.evaluate("(t) => { const s = document.getElementById('slider'); s.value = t; "
                          "s.dispatchEvent(new Event('input')); }", args.step)
        page.wait_for_timeout(200)
        errors = page.evaluate("window.flowplanViewer.errors")
        page.screenshot(path=args.out)
        b.close()
    print(f"wrote {args.out}" + (f"; page errors: {errors}" if errors else ""))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
