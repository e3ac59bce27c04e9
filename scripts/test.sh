#!/usr/bin/env bash
# The README's test command: ruff, the import rules (import-linter's contracts in pyproject.toml), then every test
# (real traces from ../shared, real EGL/OSMesa, real aiortc peers, real Chromium, the Docker image when run as root).
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/lint-imports --no-logo
exec .venv/bin/python -m pytest -ra "$@"
