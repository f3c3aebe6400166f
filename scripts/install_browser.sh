#!/usr/bin/env bash
# Headless Chromium for the web viewer's browser tests (tests/viz/test_browser.py): Debian's
# `chromium` package, driven by playwright (a dev extra) through its executable path, so no
# browser is downloaded at run time. Never fatal: without a browser those tests skip with the reason.
set -uo pipefail
if command -v chromium >/dev/null 2>&1 || [ -n "${FLOWPLAN_CHROMIUM:-}" ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "no chromium, and no root apt-get to install it: the browser tests will skip"
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
if apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; then
  echo "installed $(chromium --version 2>/dev/null | head -1)"
else
  echo "installing chromium failed: the browser tests will skip"
fi
