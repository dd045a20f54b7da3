#!/usr/bin/env bash
# The Python package's tests: `pip install ./python` (as the README says, into a venv
# under target/: the build compiles the core in release mode, a few minutes the first
# time), the test tools, then pytest over python/tests: the runs and sweeps against the
# CLI bit for bit, user laws, stepping, the GIL and Ctrl-C, the job-service client
# against a real `coopsim serve`, and the example notebooks executed by nbclient.
# Usage: bash scripts/python.sh [path/to/coopsim]   (default target/debug/coopsim)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/debug/coopsim}
VENV=target/pyenv
if [ ! -x "$VENV/bin/python" ]; then
  echo "== creating $VENV"
  python3 -m venv "$VENV"
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check \
  pytest numpy pandas matplotlib nbclient nbformat ipykernel tqdm
# The same command as the README's (and a reinstall, so the tests see this tree).
echo "== pip install ./python"
"$VENV/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps ./python
[ -x "$BIN" ] || cargo build -p coopsim --locked
# From the repository root: python/coopsim (the sources, without the compiled module)
# must not shadow the installed package.
COOPSIM_BIN=$PWD/$BIN MPLBACKEND=Agg "$VENV/bin/pytest" python/tests -q -p no:cacheprovider
