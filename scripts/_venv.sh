# Sourced by run.sh and test.sh: make .venv (once) and install the project into it.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
py="${PYTHON:-python3}"

# A line every 20 s while pip works: its "Installing collected packages" step unpacks ~80
# packages in silence for a minute or more. Ends with this shell, even if it is killed.
_still_installing() {
    local t=0
    while sleep 20 && kill -0 "$$" 2>/dev/null; do
        t=$((t + 20))
        echo "  ... pip still at work ($t s)" >&2
    done
}

if [ ! -x .venv/bin/python ]; then
    echo "creating .venv with $($py --version)" >&2
    "$py" -m venv .venv
fi
stamp=.venv/.slungload-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    echo "installing slungload and its dependencies into .venv (a first install takes a" \
         "few minutes; pip's own lines follow)" >&2
    echo "[1/2] upgrading pip" >&2
    .venv/bin/python -m pip install -q --upgrade pip >&2
    echo "[2/2] pip install -e .[test,sweep]: numpy, scipy, numba, cvxpy, clarabel, pymavlink," \
         "viser, matplotlib, pymap3d, dask; for the tests pytest, pytest-xdist, hypothesis, ruff, playwright," \
         "MAVProxy, mavsdk, import-linter" >&2
    _still_installing &
    ticker=$!
    status=0
    .venv/bin/python -m pip install -e ".[test,sweep]" >&2 || status=$?
    kill "$ticker" 2>/dev/null || true
    wait "$ticker" 2>/dev/null || true
    if [ "$status" -ne 0 ]; then
        echo "pip install failed (exit $status): see its lines above" >&2
        exit "$status"
    fi
    touch "$stamp"
    echo "installed into .venv" >&2
fi
export PATH="$here/.venv/bin:$PATH"
