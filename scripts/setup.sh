#!/usr/bin/env bash
# Installs what a fresh machine lacks (idempotent; each step is skipped when done):
#   base: the wasm32 target, wasm-bindgen-cli matching Cargo.lock, web/node_modules
#         (wasm-opt 132, playwright-core, katex and axe-core, pinned in web/package-lock.json;
#         npm ci again whenever an installed package differs from the lockfile);
#         (Debian's nodejs and npm first if the machine has no node);
#   test: also Debian's chromium and chromium-driver (the browser tests), wrk,
#         python3-venv when Python cannot make a virtual environment (schemathesis), and
#         postgresql (the PostgreSQL store's tests, run by scripts/pg.sh).
# Usage: bash scripts/setup.sh [base|test]
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-base}
APT_UPDATED=""
apt_install() { # Debian packages, as root or through sudo
  local SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  [ -n "$APT_UPDATED" ] || { $SUDO apt-get update -qq; APT_UPDATED=1; }
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "$@" >/dev/null
}
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "== installing Debian's nodejs and npm"
  apt_install nodejs npm
fi
rustup target add wasm32-unknown-unknown >/dev/null 2>&1 || rustup target add wasm32-unknown-unknown
WBG_VER=$(awk '$0=="name = \"wasm-bindgen\""{getline; gsub(/version = |"/,""); print}' Cargo.lock)
if ! wasm-bindgen --version 2>/dev/null | grep -qx "wasm-bindgen $WBG_VER"; then
  echo "== installing wasm-bindgen-cli $WBG_VER (about 3 minutes, once)"
  # Not --locked: the registry mirror lacks a dependency locked by that release.
  cargo install wasm-bindgen-cli --version "$WBG_VER"
fi
# npm ci when web/node_modules differs from web/package-lock.json: a package missing or at
# another version (a machine whose node_modules predates katex or axe-core gets them).
node_modules_stale() {
  [ -x web/node_modules/.bin/wasm-opt ] || return 0
  node -e '
    const fs = require("fs");
    const lock = JSON.parse(fs.readFileSync("web/package-lock.json", "utf8")).packages;
    for (const [key, want] of Object.entries(lock)) {
      if (!key.startsWith("node_modules/")) continue;
      let got = null;
      try { got = JSON.parse(fs.readFileSync(`web/${key}/package.json`, "utf8")).version; } catch (e) {}
      if (got === null && want.optional) continue;
      if (got !== want.version) {
        console.error(`web/${key}: ${got ?? "missing"}, web/package-lock.json has ${want.version}: npm ci`);
        process.exit(0);
      }
    }
    process.exit(1);'
}
if node_modules_stale; then
  (cd web && npm ci --no-audit --no-fund)
fi
if [ "$what" = test ]; then
  if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null || ! command -v wrk >/dev/null; then
    # Not Debian's binaryen: its wasm-opt 108 corrupts wasm-bindgen output.
    apt_install chromium chromium-driver wrk
  fi
  # server/tests/cluster.rs freezes an instance with kill -STOP (procps' kill).
  if [ ! -x /bin/kill ] && [ ! -x /usr/bin/kill ]; then
    apt_install procps
  fi
  # The PostgreSQL store's tests start a throw-away cluster from Debian's package.
  if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
    apt_install postgresql
  fi
  # Debian's python3 makes virtual environments only with python3-venv (ensurepip).
  if ! python3 -c 'import ensurepip, venv' 2>/dev/null; then
    apt_install python3-venv
  fi
fi
