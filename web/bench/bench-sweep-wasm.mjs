// Times a Monte Carlo sweep in the browser's sweep module (wasm) in V8 (Node, the engine of Chromium): every run alone
// against the runs in SIMD batches (simd128, two lanes), and checks that both give the
// same table: node web/bench/bench-sweep-wasm.mjs [PRESET] [RUNS] [DURATION]
// Prints the median of 5 interleaved rounds of each and the speed-up.
import init, { run_sweep } from '../pkg/sweep/coopsim_sim.js';
import { readFileSync } from 'node:fs';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
await init({ module_or_path: readFileSync(join(here, '../pkg/sweep/coopsim_sim_bg.wasm')) });
const preset = process.argv[2] || 'inconsistent_pd';
const runs = Number(process.argv[3] || 32);
const duration = Number(process.argv[4] || 1);
const sweep = JSON.stringify({ sweep: {
  base: { preset, overrides: { '/sim/duration': duration, '/sim/record_dt': 0.1 } },
  monte_carlo: { samples: runs, seed: 7, perturbations: [
    { path: '/controller/kp_pos/0', mode: 'scale', distribution: 'uniform', low: 0.8, high: 1.2 },
    { path: '/setpoint/p_ad/2', mode: 'add', distribution: 'normal', mean: 0, std: 0.01 },
  ] },
} });
const table = (t) => JSON.stringify({ ...JSON.parse(t), wall_time_s: 0 });
const alone = [];
const batched = [];
let tables = null;
for (let round = 0; round < 5; round++) {
  for (const [lanes, times] of [[1, alone], [2, batched]]) {
    const t0 = performance.now();
    const out = run_sweep(sweep, 4096, lanes, () => {});
    times.push(performance.now() - t0);
    tables ??= {};
    tables[lanes] = table(out);
  }
}
if (tables[1] !== tables[2]) {
  console.error('the batched table differs from the table of the runs alone');
  process.exit(1);
}
const median = (v) => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];
console.log(`${preset}: ${runs} runs of ${duration} s; alone ${median(alone).toFixed(0)} ms, batched ${median(batched).toFixed(0)} ms, ${(median(alone) / median(batched)).toFixed(2)}x (tables equal)`);
