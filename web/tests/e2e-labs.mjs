// End-to-end test of the page's Labs view (issue 10) in headless Chromium against the real
// server. With the keyboard it opens lab 5 (imperfect gravity compensation) for a student
// id, then checks: the seed is the FNV-1a hash of the id (computed here) and the variant's
// parameters lie in the lab's ranges and are the ones of the scenario each step's "Apply"
// puts into the simulator; both steps run in the browser and are marked done; the answer
// to one question, taken from the native `coopsim run` of the step's scenario, is "right",
// a wrong one is "wrong" with how far off and without the answer; the figure to hand in
// exports as an SVG that parses (its caption names lab, variant and scenario) and as a
// 300 dpi PNG of the expected pixel size with ink on it, the scenario JSON beside it; the
// exported progress file has exactly the fields of coopsim_api::LabProgress with the
// 64-bit seed's digits; the progress survives a reload (localStorage); the handout prints
// to PDF on A4 and Letter (pages > 0, the student id and the variant's estimated mass in
// the text); no console errors; no serious or critical axe-core violations. Leaves
// target/e2e/lab.png (the handout beside the simulator), lab-questions.png, lab-print.png
// (print media), lab-handout.pdf, lab-figure.svg/.png and lab-progress.json.
//
//   COOPSIM_BIN=target/debug/coopsim node web/tests/e2e-labs.mjs
import { startServer, launchBrowser, openPage } from './harness.mjs';
import { execFileSync } from 'node:child_process';
import { writeFileSync, mkdirSync, readFileSync } from 'node:fs';
import { inflateSync } from 'node:zlib';
import { createRequire } from 'node:module';
import { join, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = join(dirname(fileURLToPath(import.meta.url)), '../..');
const bin = process.env.COOPSIM_BIN || join(root, 'target/debug/coopsim');
const require = createRequire(import.meta.url);
const TIMEOUT_MS = 60000;
const LAB = 'imperfect-gravity';
const STUDENT = 'e2e-student-042';
// The figure to hand in of lab 5: step 2, internal forces, 16 cm x 13 cm at 300 dpi.
const FIGURE = { kind: 'internal-forces', width: Math.round((16 / 2.54) * 300), height: Math.round((13 / 2.54) * 300) };
const MIN_INK_PIXELS = 20000;

let failures = 0;
const results = [];
function check(name, ok, detail = '') {
  results.push(`${ok ? 'ok  ' : 'FAIL'} ${name}${detail ? `: ${detail}` : ''}`);
  if (!ok) failures += 1;
}

// The seed of a student id, independently of the Rust code: FNV-1a (64 bit) of the trimmed
// id's UTF-8 bytes, 0 replaced by 1 (wasm-sim/src/labs.rs, seed_of).
function fnv1a(id) {
  let h = 0xcbf29ce484222325n;
  for (const b of Buffer.from(id.trim(), 'utf8')) {
    h ^= BigInt(b);
    h = (h * 0x100000001b3n) & 0xffffffffffffffffn;
  }
  return h === 0n ? 1n : h;
}

function nativeSummary(scenario, tmp, name) {
  const file = join(tmp, `${name}.json`);
  writeFileSync(file, JSON.stringify(scenario));
  return JSON.parse(execFileSync(bin, ['run', file, '--summary-only'], { maxBuffer: 1 << 26 }).toString()).summary;
}

function deepEqual(a, b) {
  if (a === b) return true;
  if (typeof a !== 'object' || typeof b !== 'object' || a === null || b === null || Array.isArray(a) !== Array.isArray(b)) return false;
  const ka = Object.keys(a);
  return ka.length === Object.keys(b).length && ka.every((k) => Object.prototype.hasOwnProperty.call(b, k) && deepEqual(a[k], b[k]));
}

const pointer = (obj, ptr) => ptr.split('/').slice(1).map((t) => t.replace(/~1/g, '/').replace(/~0/g, '~'))
  .reduce((o, k) => (o == null ? undefined : o[k]), obj);

async function downloadOf(page, selector) {
  const [dl] = await Promise.all([page.waitForEvent('download', { timeout: TIMEOUT_MS }), page.click(selector)]);
  const path = await dl.path();
  return { name: dl.suggestedFilename(), bytes: readFileSync(path) };
}

// ---------- the text of a PDF ----------
// pdftotext (Debian's poppler-utils) when installed; otherwise this reader of what
// Chromium writes: Flate streams, Type0 fonts with ToUnicode CMaps, hex strings in Tj/TJ.
function pdfText(bytes, tmp) {
  if (!process.env.LABS_E2E_NO_PDFTOTEXT) {
    try {
      const file = join(tmp, 'handout.pdf');
      writeFileSync(file, bytes);
      return { text: execFileSync('pdftotext', ['-layout', file, '-']).toString(), how: 'pdftotext' };
    } catch (e) {
      if (e.code !== 'ENOENT') throw e;
    }
  }
  return { text: pdfTextFallback(bytes), how: 'built-in reader' };
}

function pdfTextFallback(bytes) {
  const latin = bytes.toString('latin1');
  const objects = new Map();
  const objRe = /(\d+) 0 obj\b/g;
  let m;
  while ((m = objRe.exec(latin))) {
    const start = m.index + m[0].length;
    const end = latin.indexOf('endobj', start);
    if (end < 0) break;
    const body = latin.slice(start, end);
    let stream = null;
    const s = body.indexOf('stream');
    if (s >= 0 && !body.slice(0, s).endsWith('end')) {
      let from = start + s + 6;
      if (latin[from] === '\r') from += 1;
      if (latin[from] === '\n') from += 1;
      const to = latin.lastIndexOf('endstream', end);
      let data = bytes.subarray(from, to);
      if (/\/FlateDecode/.test(body.slice(0, s))) {
        try { data = inflateSync(data); } catch (e) { data = null; }
      }
      stream = data;
    }
    objects.set(Number(m[1]), { dict: s >= 0 ? body.slice(0, s) : body, stream });
    objRe.lastIndex = end;
  }
  // Font resource names -> object numbers -> ToUnicode maps (glyph hex -> text).
  const cmaps = new Map();
  const cmapOf = (fontObj) => {
    if (cmaps.has(fontObj)) return cmaps.get(fontObj);
    const font = objects.get(fontObj);
    const ref = font && font.dict.match(/\/ToUnicode (\d+) 0 R/);
    const map = new Map();
    const cm = ref && objects.get(Number(ref[1]));
    if (cm && cm.stream) {
      const t = cm.stream.toString('latin1');
      const utf16 = (hex) => String.fromCharCode(...(hex.match(/.{4}/g) || []).map((h) => parseInt(h, 16)));
      for (const block of t.matchAll(/beginbfchar([\s\S]*?)endbfchar/g)) {
        for (const [, src, dst] of block[1].matchAll(/<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>/g)) map.set(src.toUpperCase(), utf16(dst));
      }
      for (const block of t.matchAll(/beginbfrange([\s\S]*?)endbfrange/g)) {
        for (const [, lo, hi, dst] of block[1].matchAll(/<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>\s*<([0-9A-Fa-f]+)>/g)) {
          const a = parseInt(lo, 16), b = parseInt(hi, 16), d = parseInt(dst, 16);
          for (let g = a; g <= b; g++) map.set(g.toString(16).toUpperCase().padStart(lo.length, '0'), String.fromCharCode(d + g - a));
        }
      }
    }
    cmaps.set(fontObj, map);
    return map;
  };
  const fontNames = new Map();
  for (const o of objects.values()) {
    for (const fd of o.dict.matchAll(/\/Font\s*<<([^>]*)>>/g)) {
      for (const [, name, num] of fd[1].matchAll(/\/([A-Za-z0-9_.+-]+)\s+(\d+) 0 R/g)) {
        if (!fontNames.has(name)) fontNames.set(name, new Set());
        fontNames.get(name).add(Number(num));
      }
    }
  }
  const decode = (hex, font) => {
    const maps = [...(fontNames.get(font) || [])].map(cmapOf);
    const h = hex.replace(/\s+/g, '').toUpperCase();
    return maps.map((map) => {
      const width = [...map.keys()][0]?.length || 4;
      let out = '';
      for (let i = 0; i < h.length; i += width) out += map.get(h.slice(i, i + width)) ?? '';
      return out;
    }).sort((a, b) => b.length - a.length)[0] || '';
  };
  let text = '';
  for (const o of objects.values()) {
    if (!o.stream || /\/Subtype\s*\/(Image|Type1C|CIDFontType0C|OpenType)|\/Length1/.test(o.dict)) continue;
    const c = o.stream.toString('latin1');
    if (!/\bTj\b|\bTJ\b/.test(c)) continue;
    let font = null;
    for (const t of c.matchAll(/\/([A-Za-z0-9_.+-]+)\s+[\d.]+\s+Tf|<([0-9A-Fa-f\s]*)>\s*Tj|\[((?:[^\]]|\n)*?)\]\s*TJ|\b(T\*|Td|TD|Tm|ET)\b/g)) {
      if (t[1]) font = t[1];
      else if (t[2] != null) text += decode(t[2], font);
      else if (t[3] != null) {
        for (const part of t[3].matchAll(/<([0-9A-Fa-f\s]*)>|(-?[\d.]+)/g)) {
          if (part[1] != null) text += decode(part[1], font);
          else if (Number(part[2]) < -200) text += ' ';
        }
      } else if (t[4] === 'ET' || t[4] === 'T*') text += '\n';
    }
  }
  return text;
}

function pdfPages(bytes) {
  return (bytes.toString('latin1').match(/\/Type\s*\/Page\b(?!s)/g) || []).length;
}

// ---------- PNG header ----------
function pngInfo(bytes) {
  const sig = bytes.subarray(0, 8).toString('hex') === '89504e470d0a1a0a';
  const info = { sig, width: bytes.readUInt32BE(16), height: bytes.readUInt32BE(20), ppm: null };
  for (let i = 8; i + 8 <= bytes.length;) {
    const len = bytes.readUInt32BE(i);
    const type = bytes.subarray(i + 4, i + 8).toString('latin1');
    if (type === 'pHYs') info.ppm = [bytes.readUInt32BE(i + 8), bytes.readUInt32BE(i + 12), bytes[i + 16]];
    if (type === 'IDAT' || type === 'IEND') break;
    i += 12 + len;
  }
  return info;
}

mkdirSync(join(root, 'target/e2e'), { recursive: true });
const { proc, base, tmp } = await startServer(bin, root, TIMEOUT_MS);
const context = await launchBrowser({ width: 1600, height: 1500 });
try {
  const page = await context.newPage();
  const consoleErrors = [];
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(String(e)));
  await openPage(page, `${base}/`, { consoleErrors });
  await page.waitForFunction(() => window.coopsim?.ready === true && window.coopsim?.labsReady === true, null, { timeout: TIMEOUT_MS })
    .catch(async (e) => {
      const said = await page.evaluate(() => [window.coopsim?.ready, window.coopsim?.labsReady, document.getElementById('status')?.textContent,
        document.getElementById('labs-view')?.textContent.slice(0, 300)]).catch((err) => String(err));
      throw new Error(`the page did not start (ready: page, labs; status; labs view) = ${JSON.stringify(said)}; errors: ${consoleErrors.join(' | ')}; ${e.message}`);
    });

  // Open the Labs view and the lab with the keyboard.
  await page.focus('#labs-toggle');
  await page.keyboard.press('Enter');
  check('the Labs view opens from its button', await page.isVisible('#labs-view') && (await page.getAttribute('#labs-toggle', 'aria-expanded')) === 'true');
  const labCount = await page.locator('#labs-pick option').count();
  check('the lab picker lists the six labs', labCount === 6, `${labCount} labs`);
  // A seed that is not a whole number is refused, with the reason shown.
  await page.fill('#labs-seed', '12x');
  await page.click('#labs-open');
  const refused = await page.textContent('#labs-error');
  check('a malformed seed is refused in the page', await page.isVisible('#labs-error') && /seed is a whole number/.test(refused), refused);
  await page.fill('#labs-seed', '');
  await page.focus('#labs-pick');
  await page.selectOption('#labs-pick', LAB);
  await page.focus('#labs-student');
  await page.keyboard.type(STUDENT);
  await page.keyboard.press('Enter');
  await page.waitForSelector('#labs-title', { timeout: TIMEOUT_MS });
  const title = await page.textContent('#labs-title');
  check('the handout shows the lab', /Lab 5/.test(title), title);
  check('equations are rendered by KaTeX', (await page.locator('#labs-handout .katex').count()) > 5,
    `${await page.locator('#labs-handout .katex').count()} formulas`);

  // The variant: the seed from the id, the values in the lab's ranges.
  const labDef = JSON.parse(readFileSync(join(root, 'wasm-sim/labs/5-imperfect-gravity.json'), 'utf8'));
  const caption = await page.textContent('#labs-variant caption');
  const seed = fnv1a(STUDENT).toString();
  check('the variant is the student id\'s (FNV-1a seed)', caption.includes(STUDENT) && caption.includes(`seed ${seed}`), caption);
  const rows = await page.$$eval('#labs-variant tr', (trs) => trs.slice(1).map((tr) => [...tr.children].map((td) => td.textContent)));
  const values = labDef.variant.map((p) => {
    const row = rows.find((r) => r[0] === p.name);
    return row ? Number(row[1]) : NaN;
  });
  labDef.variant.forEach((p, i) => {
    const v = values[i];
    const rounded = Number(v.toFixed(p.decimals)) === v;
    check(`variant parameter "${p.name}" lies in [${p.low}, ${p.high}] with ${p.decimals} decimals`, v >= p.low && v <= p.high && rounded, String(v));
  });
  const massIndex = labDef.variant.findIndex((p) => p.path === '/controller/gravity_compensation/object_mass');
  const massText = rows.find((r) => r[0] === labDef.variant[massIndex].name)[1];

  // Apply both steps and run each in the browser.
  const stepScenarios = [];
  for (const n of [1, 2]) {
    await page.click(`#labs-apply-${n}`);
    const scenario = await page.evaluate(() => JSON.parse(document.getElementById('scenario-json').value));
    stepScenarios.push(scenario);
    // A varied parameter keeps its value unless a step up to this one sets it.
    const editedBy = (path) => labDef.steps.slice(0, n).map((st) => (st.edits || {})[path]).filter((v) => v !== undefined).pop();
    const inScenario = labDef.variant.every((p, i) => pointer(scenario, p.path) === (editedBy(p.path) ?? values[i]));
    const edits = Object.entries(labDef.steps[n - 1].edits || {}).every(([p, v]) => JSON.stringify(pointer(scenario, p)) === JSON.stringify(v));
    check(`"Apply step ${n}" loads the variant's step scenario into the simulator`, inScenario && edits);
    await page.evaluate(() => { window.coopsim.result = null; });
    await page.click('#run-local');
    await page.waitForFunction(() => window.coopsim.result && window.coopsim.resultSource === 'local', null, { timeout: TIMEOUT_MS });
    const done = await page.textContent(`#labs-step-done-${n}`);
    check(`step ${n} is marked run`, /run/.test(done), done);
  }
  // The variant against the server's (GET /v1/labs/{id}/variants/{seed}: it must answer).
  const fromServer = await page.evaluate(async ([lab, seed]) => {
    const r = await fetch(`v1/labs/${lab}/variants/${seed}`);
    return { status: r.status, text: await r.text() };
  }, [LAB, seed]);
  {
    const body = fromServer.status === 200 ? JSON.parse(fromServer.text) : null;
    const v = body && (body.variant || body);
    const seedDigits = (fromServer.text.match(/"seed":\s*(\d+)/) || [])[1];
    check('the page\'s variant equals the server\'s (same seed, same values, same step scenarios)', fromServer.status === 200 && seedDigits === seed
      && v.values.every((x, i) => x.value === values[i]) && deepEqual(v.steps, stepScenarios),
      fromServer.status === 200 ? `seed ${seedDigits}` : `HTTP ${fromServer.status}: ${fromServer.text.slice(0, 200)}`);
  }

  // Answers: one right (from the native run of step 1's scenario), one wrong.
  await page.waitForFunction(() => !document.getElementById('labs-check-q1').disabled, null, { timeout: TIMEOUT_MS });
  const native1 = nativeSummary(stepScenarios[0], tmp, 'step1');
  const native2 = nativeSummary(stepScenarios[1], tmp, 'step2');
  const q1 = native1.final.ee_errors[0][2];
  const q3 = native2.final.h_int[0];
  await page.fill('#labs-answer-q1', q1.toPrecision(6));
  await page.click('#labs-check-q1');
  await page.waitForFunction(() => document.getElementById('labs-verdict-q1').textContent !== '', null, { timeout: TIMEOUT_MS });
  const right = await page.textContent('#labs-verdict-q1');
  check('the native answer to q1 is "right"', /^Right/.test(right), `${q1.toPrecision(6)} m: "${right}"`);
  check('the verdict is announced (aria-live)', (await page.getAttribute('#labs-verdict-q1', 'aria-live')) === 'polite');
  const wrongValue = (q3 * 1.5).toPrecision(6);
  await page.fill('#labs-answer-q3', wrongValue);
  await page.focus('#labs-answer-q3');
  await page.keyboard.press('Enter');
  await page.waitForFunction(() => document.getElementById('labs-verdict-q3').textContent !== '', null, { timeout: TIMEOUT_MS });
  const wrong = await page.textContent('#labs-verdict-q3');
  check('a wrong answer is "wrong", says how far off, keeps the answer hidden', /^Wrong: about 50 % too (high|low)/.test(wrong) && !/answer:/i.test(wrong)
    && !wrong.includes(q3.toPrecision(3)), `${wrongValue} N: "${wrong}"`);

  // Figure export: the figure to hand in (step 2, internal forces).
  const svg = await downloadOf(page, `#labs-svg-${FIGURE.kind}`);
  const svgCheck = await page.evaluate((text) => {
    const doc = new DOMParser().parseFromString(text, 'image/svg+xml');
    const rootEl = doc.documentElement;
    return { ok: !doc.querySelector('parsererror') && rootEl.nodeName === 'svg', width: rootEl.getAttribute('width'), text: rootEl.textContent, lines: doc.querySelectorAll('polyline, path, line').length };
  }, svg.bytes.toString('utf8'));
  check('the SVG figure parses, 16 cm wide, with its curves', svgCheck.ok && svgCheck.width === '16cm' && svgCheck.lines > 5, `${svg.name}, width ${svgCheck.width}, ${svgCheck.lines} paths`);
  check('the caption names lab, variant and scenario', svgCheck.text.includes('Lab 5') && svgCheck.text.includes(STUDENT) && svgCheck.text.includes(seed)
    && /step 2/.test(svgCheck.text) && svgCheck.text.includes('object_mass_error'), svgCheck.text.slice(0, 300));
  writeFileSync(join(root, 'target/e2e/lab-figure.svg'), svg.bytes);
  const png = await downloadOf(page, `#labs-png-${FIGURE.kind}`);
  writeFileSync(join(root, 'target/e2e/lab-figure.png'), png.bytes);
  const info = pngInfo(png.bytes);
  check('the PNG figure has the print size (16 cm x 13 cm at 300 dpi)', info.sig && info.width === FIGURE.width && info.height === FIGURE.height,
    `${png.name}: ${info.width} x ${info.height}`);
  check('the PNG says 300 dpi (pHYs)', info.ppm && info.ppm[0] === 11811 && info.ppm[1] === 11811 && info.ppm[2] === 1, JSON.stringify(info.ppm));
  const ink = await page.evaluate(async (b64) => {
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    const bmp = await createImageBitmap(new Blob([bytes], { type: 'image/png' }));
    const c = new OffscreenCanvas(bmp.width, bmp.height);
    const g = c.getContext('2d');
    g.drawImage(bmp, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] < 200 || d[i + 1] < 200 || d[i + 2] < 200) n += 1;
    return n;
  }, png.bytes.toString('base64'));
  check('the PNG figure is drawn', ink > MIN_INK_PIXELS, `${ink} dark pixels`);
  const scen = await downloadOf(page, '#labs-scenario-json');
  check('the scenario JSON beside the figure is the step\'s', deepEqual(JSON.parse(scen.bytes.toString('utf8')), stepScenarios[1]), scen.name);

  // The progress file to hand in.
  const prog = await downloadOf(page, '#labs-export');
  const progText = prog.bytes.toString('utf8');
  const p = JSON.parse(progText);
  const keys = Object.keys(p).sort().join(',');
  check('the progress file has exactly the fields of LabProgress', keys === 'answers,format,lab,saved_at,seed,steps_done,student,tries', keys);
  check('the progress file names lab, student, 64-bit seed (its digits)', p.format === 'coopsim-lab-progress-v1' && p.lab === LAB && p.student === STUDENT
    && (progText.match(/"seed": (\d+)/) || [])[1] === seed, progText.match(/"seed": \S+/)?.[0]);
  check('the progress file holds the answers, tries and steps run', p.answers.q1 === q1.toPrecision(6) && p.answers.q3 === wrongValue
    && p.tries.q1 === 1 && p.tries.q3 === 1 && JSON.stringify(p.steps_done) === '[1,2]', JSON.stringify({ answers: p.answers, tries: p.tries, steps: p.steps_done }));

  writeFileSync(join(root, 'target/e2e/lab-progress.json'), progText);
  // The CLI grader reads the file (a required check: the binary has the lab commands).
  {
    const students = join(tmp, 'students.txt');
    writeFileSync(students, `${STUDENT}\n`);
    const sheet = join(tmp, 'sheet.csv');
    execFileSync(bin, ['lab', 'sheet', LAB, students, '--out', sheet]);
    const progFile = join(tmp, 'progress.json');
    writeFileSync(progFile, progText);
    const graded = JSON.parse(execFileSync(bin, ['lab', 'grade', LAB, sheet, progFile, '--json']).toString());
    const g = (Array.isArray(graded) ? graded : graded.grades || [graded]).map((x) => x.grade || x).find((x) => x.student === STUDENT);
    check('coopsim lab grade reads the exported progress: q1 right, q3 wrong, q2 unanswered', g && g.verdicts.q1 === 'right' && g.verdicts.q3 === 'wrong'
      && g.verdicts.q2 === 'unanswered' && g.right === 1, JSON.stringify(g));
  }

  // Accessibility of the page with the lab open.
  await page.evaluate(readFileSync(require.resolve('axe-core/axe.min.js'), 'utf8'));
  const axe = await page.evaluate(async () => {
    const r = await window.axe.run(document, { resultTypes: ['violations'] });
    return r.violations.filter((v) => v.impact === 'serious' || v.impact === 'critical')
      .map((v) => `${v.id} (${v.impact}): ${v.nodes.slice(0, 3).map((n) => n.target.join(' ')).join(', ')}`);
  });
  check('no serious or critical axe-core violations', axe.length === 0, axe.join(' | '));

  await page.evaluate(() => { window.scrollTo(0, 0); document.getElementById('labs-view').scrollTop = 0; });
  await page.screenshot({ path: join(root, 'target/e2e/lab.png'), fullPage: false });
  await page.locator('#labs-handout .labs-questions').screenshot({ path: join(root, 'target/e2e/lab-questions.png') });

  // The handout printed to PDF: A4 and Letter.
  for (const format of ['A4', 'Letter']) {
    const pdf = await page.pdf({ format, printBackground: false });
    const pages = pdfPages(pdf);
    const { text, how } = pdfText(pdf, tmp);
    // Compared without white space: how a PDF reader spaces glyphs is its own.
    const flat = text.replace(/\s+/g, '');
    check(`the handout prints on ${format}`, pages > 0 && pages < 10, `${pages} pages`);
    check(`the ${format} handout shows the variant (student, estimated mass ${massText} kg) and no page controls`,
      flat.includes(STUDENT) && flat.includes(`estimatedobjectmass${massText}kg`) && flat.includes('Questions')
      && !flat.includes('Runinbrowser') && !flat.includes('Applystep') && !flat.includes('Check'),
      `text by ${how}: ${text.replace(/\s+/g, ' ').slice(0, 200)}…`);
    if (format === 'A4') writeFileSync(join(root, 'target/e2e/lab-handout.pdf'), pdf);
  }
  await page.emulateMedia({ media: 'print' });
  await page.screenshot({ path: join(root, 'target/e2e/lab-print.png'), fullPage: true });
  await page.emulateMedia({ media: 'screen' });

  // Progress kept across a reload.
  await openPage(page, page.url(), { consoleErrors, navigate: () => page.reload() });
  await page.waitForFunction(() => window.coopsim?.labsReady === true && document.getElementById('labs-answer-q1'), null, { timeout: TIMEOUT_MS });
  const kept = await page.inputValue('#labs-answer-q1');
  check('answers are kept in localStorage across a reload', kept === q1.toPrecision(6), kept);

  const benign = consoleErrors.filter((e) => !/favicon/.test(e));
  check('no console errors', benign.length === 0, benign.join(' | '));
} finally {
  await context.close();
  proc.kill('SIGTERM');
}
console.log(results.join('\n'));
console.log(`${results.length - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
