#!/usr/bin/env bash
# The report test renders the HTML report in headless Chromium: installs Debian's chromium and
# chromium-driver where they are missing and apt-get can (as root). Never fails the set-up: without a
# browser the test is skipped, and says why.
set -uo pipefail
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1 || [ "$(id -u)" != 0 ]; then
    echo "setup: no chromium here and no apt-get as root to install it; the report's browser test will be skipped" >&2
    exit 0
fi
echo "setup: installing Debian's chromium and chromium-driver for the report's browser test (about a minute)" >&2
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y -q chromium chromium-driver >/dev/null 2>&1; then
    apt-get update -q >/dev/null 2>&1
    apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 \
        || echo "setup: could not install chromium; the report's browser test will be skipped" >&2
fi
exit 0
