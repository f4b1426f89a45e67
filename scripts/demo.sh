#!/usr/bin/env bash
# Set up (if needed) and run the main job: `visnav demo` on the default world.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$here/scripts/setup.sh"
exec "$here/.venv/bin/visnav" demo "$@"
