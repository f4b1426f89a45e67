#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite, one pytest worker per core (pytest-xdist).
# VISNAV_TEST_WORKERS sets the number of workers (0: one process, no xdist). Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/setup.sh"
bash "$here/scripts/setup-browser.sh"
cd "$here"
# the lint configuration of pyproject.toml ([tool.ruff]) over the code, the tests and the examples
.venv/bin/ruff check --quiet src tests $( [ -d examples ] && echo examples )
# --dist loadgroup hands the tests out one by one, but keeps the tests of one xdist_group on one worker
# (the explorations share a trained classifier); conftest.py puts the whole-mission tests first, so
# the workers start on them together and the short ones fill in around them
exec .venv/bin/python -m pytest -n "${VISNAV_TEST_WORKERS:-auto}" --dist loadgroup "$@"
