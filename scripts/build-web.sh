#!/usr/bin/env bash
# Builds the browser page's WebAssembly module into web/pkg (not committed): the wasm32
# build of coopsim-sim (size profile), wasm-bindgen (the CLI must match the crate's
# version exactly; installed if missing) and wasm-opt 132 from npm (Debian's wasm-opt
# 108 corrupts wasm-bindgen output, see shared/TOOLCHAIN.md), and KaTeX's script, style
# sheet and fonts for the Labs view's equations (from web/node_modules, never a CDN).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh base
# KaTeX came into web/package.json after the other tools: a node_modules folder made
# before it lacks it.
[ -f web/node_modules/katex/dist/katex.min.js ] || (cd web && npm ci --no-audit --no-fund)
echo "== wasm32 build of coopsim-sim"
cargo build -p coopsim-sim --lib --target wasm32-unknown-unknown --profile wasm-release --locked
rm -rf web/pkg
wasm-bindgen --target web --out-dir web/pkg target/wasm32-unknown-unknown/wasm-release/coopsim_sim.wasm
web/node_modules/.bin/wasm-opt -O3 --enable-simd web/pkg/coopsim_sim_bg.wasm -o web/pkg/coopsim_sim_bg.wasm
echo "== wasm32 build of the sweep module (the batch lanes; loaded by the worker for a sweep)"
cargo build -p coopsim-sim --lib --target wasm32-unknown-unknown --profile wasm-release --locked --features sweep-module
wasm-bindgen --target web --out-dir web/pkg/sweep target/wasm32-unknown-unknown/wasm-release/coopsim_sim.wasm
web/node_modules/.bin/wasm-opt -O3 --enable-simd web/pkg/sweep/coopsim_sim_bg.wasm -o web/pkg/sweep/coopsim_sim_bg.wasm
# The built-in URDF robots' license texts, linked from the page (not inside the module).
mkdir -p web/pkg/licenses
cp wasm-sim/src/model/robots/*.LICENSE web/pkg/licenses/
# KaTeX for the Labs view (served from web/pkg/katex with the page: katex.min.js,
# katex.min.css and each font its style sheet names).
mkdir -p web/pkg/katex/fonts
cp web/node_modules/katex/dist/katex.min.js web/node_modules/katex/dist/katex.min.css web/pkg/katex/
cp web/node_modules/katex/dist/fonts/KaTeX_* web/pkg/katex/fonts/
echo "== web/pkg: $(wc -c < web/pkg/coopsim_sim_bg.wasm) bytes of wasm, $(gzip -9c web/pkg/coopsim_sim_bg.wasm | wc -c) gzipped"
echo "== web/pkg/sweep: $(wc -c < web/pkg/sweep/coopsim_sim_bg.wasm) bytes of wasm, $(gzip -9c web/pkg/sweep/coopsim_sim_bg.wasm | wc -c) gzipped"
