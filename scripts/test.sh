#!/usr/bin/env bash
# Bootstrap the machine, then run the test suite from the repository root.
# Arguments go to pytest.  pytest's exit status is passed on, except that
# "no tests collected" (5) counts as a failure.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"

bash scripts/bootstrap.sh

status=0
.venv/bin/python -m pytest -q "$@" || status=$?
if [[ $status -eq 5 ]]; then
    echo "test.sh: pytest collected no tests" >&2
    status=1
fi
exit "$status"
