#!/usr/bin/env bash
# Set up .venv if needed, lint, and run the whole test suite. Extra arguments go to pytest.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
echo "ruff check" >&2
ruff check .
echo "lint-imports (the layers)" >&2
lint-imports
exec python -m pytest "$@"
