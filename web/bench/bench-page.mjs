// Times the page (numbers for BENCHMARKS.md, not a test): click "Run in browser" on a
// preset to result with plots drawn, repeated, against the real server in headless
// Chromium. Needs a release server and the web build:
//   cargo build --release -p coopsim && bash scripts/build-web.sh
//   node web/bench/bench-page.mjs [PRESET] [DURATION] [REPEATS]
import { startServer, launchBrowser } from '../tests/harness.mjs';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = join(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = process.env.COOPSIM_BIN || join(root, 'target/release/coopsim');
const [name = 'inconsistent_pd', duration = '5', repeats = '11'] = process.argv.slice(2);
const { proc, base } = await startServer(bin, root, 60000);
const context = await launchBrowser({ width: 1280, height: 1800 });
try {
  const page = await context.newPage();
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.coopsim?.ready === true, null, { timeout: 60000 });
  await page.selectOption('#preset', name);
  await page.fill('#duration', duration);
  await page.dispatchEvent('#duration', 'change');
  const wall = [];
  const sim = [];
  for (let i = 0; i < Number(repeats); i++) {
    await page.evaluate(() => { window.coopsim.result = null; });
    const t0 = Date.now();
    await page.click('#run-local');
    await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: 60000 });
    wall.push(Date.now() - t0);
    sim.push(await page.evaluate(() => window.coopsim.timing.simulateMs));
  }
  const med = (a) => [...a].sort((x, y) => x - y)[Math.floor(a.length / 2)];
  console.log(`${name}, ${duration} s simulated, ${repeats} runs: click to result with plots median ${med(wall)} ms (min ${Math.min(...wall)}, max ${Math.max(...wall)}); simulation in the worker median ${med(sim).toFixed(0)} ms`);
} finally {
  await context.close();
  proc.kill('SIGTERM');
}
