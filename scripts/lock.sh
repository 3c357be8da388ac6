#!/usr/bin/env bash
# Regenerate the hash-pinned locks that ./run installs, from pyproject.toml and
# requirements/pins.in. Needs uv (pip install uv) and the PyTorch CPU wheel:
# by default from PyTorch's CPU index; set TORCH_FIND_LINKS=DIR to take it from
# a folder of wheels instead.
set -euo pipefail
cd "$(dirname "$0")/.."
torch_source=(--extra-index-url https://download.pytorch.org/whl/cpu --index-strategy unsafe-best-match)
if [ -n "${TORCH_FIND_LINKS:-}" ]; then torch_source=(--find-links "$TORCH_FIND_LINKS"); fi
common=(--python-version 3.11 --generate-hashes --no-emit-index-url --no-emit-find-links
        --custom-compile-command "scripts/lock.sh" -c requirements/pins.in)
uv pip compile pyproject.toml requirements/build.in "${common[@]}" -o requirements/lock.txt
uv pip compile pyproject.toml requirements/build.in --extra test "${common[@]}" "${torch_source[@]}" \
  -o requirements/lock-test.txt
