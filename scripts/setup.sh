#!/usr/bin/env bash
# Creates ./.venv and installs visnav with its test extras, at the versions of
# scripts/constraints.txt. Idempotent: re-runs pip only when pyproject.toml or
# the constraints changed since the last successful install.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
py="${PYTHON:-python3}"
if ! "$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)'; then
    echo "visnav needs Python >= 3.11 (found $("$py" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2
    exit 2
fi
[ -x .venv/bin/python ] || "$py" -m venv .venv
stamp=".venv/.setup-stamp"
want="$(cat pyproject.toml scripts/constraints.txt | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "setup: installing visnav and its dependencies into .venv (first run takes a few minutes)" >&2
    .venv/bin/python -m pip install --quiet --upgrade pip >&2
    # the contrib build of OpenCV replaces the plain one (both install cv2)
    .venv/bin/python -m pip uninstall --quiet -y opencv-python-headless opencv-python >/dev/null 2>&1 || true
    .venv/bin/python -m pip install --quiet -c scripts/constraints.txt -e ".[test]" >&2
    echo "$want" > "$stamp"
fi
