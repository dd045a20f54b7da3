// Shared by the page's end-to-end test (e2e.mjs) and its benchmark (bench-page.mjs):
// start the real server on a free port, and launch Debian's Chromium through
// playwright-core with the flags this machine needs (no background networking).
import { chromium } from 'playwright-core';
import { spawn } from 'node:child_process';
import { mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

/// Starts `coopsim serve` with the page of `root/web`; resolves to {proc, base, tmp}.
export function startServer(bin, root, timeoutMs, extraArgs = []) {
  const tmp = mkdtempSync(join(tmpdir(), 'coopsim-e2e-'));
  const proc = spawn(bin, ['serve', '--addr', '127.0.0.1:0', '--workers', '2', '--db', join(tmp, 'e2e.db'), '--web-dir', join(root, 'web'), ...extraArgs], {
    env: { ...process.env, COOPSIM_LOG: 'warn' }, stdio: ['ignore', 'ignore', 'pipe'],
  });
  return new Promise((resolve, reject) => {
    let buf = '';
    const timer = setTimeout(() => reject(new Error(`server did not start: ${buf}`)), timeoutMs);
    proc.stderr.on('data', (d) => {
      buf += d.toString();
      const m = buf.match(/coopsim serving on (http:\/\/\S+)/);
      if (m) { clearTimeout(timer); resolve({ proc, base: m[1], tmp }); }
    });
    proc.on('exit', (code) => reject(new Error(`server exited with ${code}: ${buf}`)));
  });
}

/// Headless Chromium in a fresh profile.
export function launchBrowser(viewport) {
  const userDir = mkdtempSync(join(tmpdir(), 'coopsim-chromium-'));
  return chromium.launchPersistentContext(userDir, {
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    viewport,
  });
}
