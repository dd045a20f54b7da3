// Times the wasm simulation in V8 (Node, the engine of Chromium) against the native
// binary on the same scenario: node web/bench-wasm.mjs [PRESET] [DURATION]
import init, { presets, run } from './pkg/coopsim_sim.js';
import { readFileSync, writeFileSync, mkdtempSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, dirname } from 'node:path';
import { tmpdir } from 'node:os';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
await init({ module_or_path: readFileSync(join(here, 'pkg/coopsim_sim_bg.wasm')) });
const name = process.argv[2] || 'inconsistent_pd';
const duration = Number(process.argv[3] || 5);
const s = JSON.parse(presets()).find((p) => p.name === name).scenario;
s.sim.duration = duration;
const text = JSON.stringify(s);
const file = join(mkdtempSync(join(tmpdir(), 'coopsim-bench-')), 's.json');
writeFileSync(file, text);
const bin = process.env.COOPSIM_BIN || join(here, '../target/release/coopsim');
// Interleaved, so that the machine's drifts hit both alike.
const times = [];
const native = [];
for (let i = 0; i < 11; i++) {
  const t0 = performance.now();
  run(text, () => true);
  times.push(performance.now() - t0);
  const r = JSON.parse(execFileSync(bin, ['run', file, '--summary-only']).toString());
  native.push(r.summary.wall_time_s * 1000);
}
console.log('wasm', times.map((t) => t.toFixed(0)).join(' '), '| native', native.map((t) => t.toFixed(0)).join(' '));
const med = (a) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];
console.log(`${name}, ${duration} s simulated: wasm median ${med(times).toFixed(1)} ms, native median ${med(native).toFixed(1)} ms (summary.wall_time_s), ratio ${(med(times) / med(native)).toFixed(2)}`);
