#!/usr/bin/env bash
# Set up .venv if needed, lint, and run the whole test suite. Extra arguments go to pytest.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
echo "ruff check" >&2
ruff check .
echo "lint-imports (the layers)" >&2
lint-imports
# two workers (pytest-xdist): the fleets' processes wait on sockets and clocks a good part of
# the time, so two at once fill this 2-core machine; SLUNGLOAD_TEST_WORKERS=0 runs in one process
workers="${SLUNGLOAD_TEST_WORKERS:-2}"
if [ "$workers" = "0" ]; then
    exec python -m pytest "$@"
fi
exec python -m pytest -n "$workers" --dist worksteal "$@"
