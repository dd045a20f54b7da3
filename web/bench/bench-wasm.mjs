// Times the wasm simulation in V8 (Node, the engine of Chromium) against the native
// binary on the same scenario, for any preset (two PUMAs, a Panda pair, a Panda and a
// UR5, ...): node web/bench/bench-wasm.mjs [PRESET] [DURATION]
// Prints the arms, the median of 11 interleaved runs of each and the ratio wasm/native.
import init, { presets, run } from '../pkg/coopsim_sim.js';
import { readFileSync, writeFileSync, mkdtempSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { join, dirname } from 'node:path';
import { tmpdir } from 'node:os';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
await init({ module_or_path: readFileSync(join(here, '../pkg/coopsim_sim_bg.wasm')) });
const name = process.argv[2] || 'inconsistent_pd';
const duration = Number(process.argv[3] || 5);
const all = JSON.parse(presets());
const preset = all.find((p) => p.name === name);
if (!preset) {
  console.error(`no preset ${JSON.stringify(name)}; presets: ${all.map((p) => p.name).join(', ')}`);
  process.exit(2);
}
const s = preset.scenario;
s.sim.duration = duration;
const text = JSON.stringify(s);
const file = join(mkdtempSync(join(tmpdir(), 'coopsim-bench-')), 's.json');
writeFileSync(file, text);
const bin = process.env.COOPSIM_BIN || join(here, '../../target/release/coopsim');
// Interleaved, so that the machine's drifts hit both alike.
const times = [];
const native = [];
let arms = '';
for (let i = 0; i < 11; i++) {
  const t0 = performance.now();
  const result = run(text, () => true);
  times.push(performance.now() - t0);
  if (!arms) arms = JSON.parse(result).arms.map((a) => `${a.model} ${a.n}`).join(' + ');
  const r = JSON.parse(execFileSync(bin, ['run', file, '--summary-only']).toString());
  native.push(r.summary.wall_time_s * 1000);
}
console.log('wasm', times.map((t) => t.toFixed(0)).join(' '), '| native', native.map((t) => t.toFixed(0)).join(' '));
const med = (a) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];
console.log(`${name} (${arms} joints), ${duration} s simulated: wasm median ${med(times).toFixed(1)} ms, native median ${med(native).toFixed(1)} ms (summary.wall_time_s), ratio ${(med(times) / med(native)).toFixed(2)}`);
