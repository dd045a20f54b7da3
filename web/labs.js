// The "Labs" view of the page (issue 10): a teaching lab (format coopsim-lab-v1, shipped in
// the wasm module) with the student's variant, its handout beside the simulator (goals,
// theory and equations rendered by the bundled KaTeX, steps whose "Apply" loads the
// step's scenario into the simulator, questions checked against the variant's answers),
// figure export (SVG and 300 dpi PNG with a caption, the scenario JSON beside them), a
// print stylesheet for the handout (labs.css) and the student's progress in localStorage,
// exported as a `coopsim-lab-progress-v1` file (`coopsim_api::LabProgress`) for grading.
//
// The answers are computed by the simulator's worker (js/sim.js, `lab_answers`) and never
// shown unless the lab reveals them after its number of wrong tries (`lab_check` decides).
// From the simulator view: js/events.js (it has started, and each result it shows) and
// showScenario (a step's scenario into the form).
//
// Seeds are 64-bit: they stay decimal text here (a JS number cannot hold them exactly).
import { labs_list, lab_json, lab_variant, lab_check, ResultView } from './pkg/coopsim_sim.js';
import { $, download } from './js/dom.js';
import { hook } from './js/hook.js';
import { simulatorReady, onResult as onSimulatorResult } from './js/events.js';
import { showScenario } from './js/form.js';
import * as sim from './js/sim.js';

const PROGRESS_FORMAT = 'coopsim-lab-progress-v1';
const STORE_CURRENT = 'coopsim-labs:current';
const storeKey = (lab, seed) => `coopsim-labs:progress:${lab}:${seed}`;
// Figures for print: 16 cm wide, PNG at 300 dpi; the SVG (and the PNG's layout) in CSS
// pixels (96 per inch), so text and lines keep their proportions in both.
const PNG_DPI = 300;
const CSS_DPI = 96;
const FIGURE_WIDTH_CM = 16;
const PLOTS = [
  { kind: 'abs-errors', title: 'Absolute errors', heightCm: 11 },
  { kind: 'rel-errors', title: 'Relative errors', heightCm: 11 },
  { kind: 'internal-forces', title: 'Internal forces and moments', heightCm: 13 },
  { kind: 'lyapunov', title: 'Lyapunov function', heightCm: 9 },
];

// The Labs view's state, in one object.
const labs = {
  list: [], // labs_list()
  lab: null, // the open lab (coopsim-lab-v1, parsed)
  variant: null, // its variant (LabVariant, seed as text)
  who: '', // "student alice (seed 123…)" or "seed 7"
  progress: null, // the stored progress of this lab and variant
  answersText: null, // lab_answers() output of the variant, once computed
  answersError: null,
  answersFraction: 0,
  answersJob: null, // the simulator's job computing them
  last: null, // the last result shown by the simulator: {text, scenarioText, source, step}
};

// ---------- errors: shown to the user, never swallowed ----------
function showError(e) {
  const text = String(e && e.message ? e.message : e);
  const box = $('labs-error');
  box.textContent = text;
  box.hidden = false;
}
function clearError() { $('labs-error').textContent = ''; $('labs-error').hidden = true; }
function on(el, event, fn) {
  el.addEventListener(event, (ev) => {
    try {
      const r = fn(ev);
      if (r && typeof r.catch === 'function') r.catch(showError);
    } catch (e) {
      showError(e);
    }
  });
}

// ---------- small DOM helpers ----------
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v == null || v === false) continue;
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children) if (c != null) e.append(c);
  return e;
}

// Text with TeX between $…$ (inline) or $$…$$ (display), rendered by KaTeX.
function tex(tag, text, attrs = {}) {
  const out = el(tag, attrs);
  const katex = window.katex;
  if (!katex) throw new Error('KaTeX did not load (pkg/katex/katex.min.js): the equations cannot be shown');
  for (const part of String(text).split(/(\$\$[\s\S]+?\$\$|\$[^$]+\$)/)) {
    if (part === '') continue;
    const display = part.startsWith('$$') && part.endsWith('$$') && part.length > 4;
    const inline = !display && part.length > 2 && part.startsWith('$') && part.endsWith('$');
    if (!display && !inline) { out.append(part); continue; }
    const span = el(display ? 'div' : 'span');
    katex.render(display ? part.slice(2, -2) : part.slice(1, -1), span, { displayMode: display, throwOnError: false, output: 'htmlAndMathml' });
    out.append(span);
  }
  return out;
}

// Plain text of a TeX-bearing string (captions, file names, the simulator's description).
function plain(text) {
  return String(text).replace(/\$/g, '').replace(/\\Sigma/g, 'Σ').replace(/\\(mathrm|text|bar|tilde|hat)\{([^}]*)\}/g, '$2')
    .replace(/\\[a-zA-Z]+/g, '').replace(/[{}]/g, '');
}

// Deep equality of two JSON values (a result's scenario against a step's).
function same(a, b) {
  if (a === b) return true;
  if (typeof a !== 'object' || typeof b !== 'object' || a === null || b === null) return false;
  if (Array.isArray(a) !== Array.isArray(b)) return false;
  const ka = Object.keys(a), kb = Object.keys(b);
  return ka.length === kb.length && ka.every((k) => Object.prototype.hasOwnProperty.call(b, k) && same(a[k], b[k]));
}

// ---------- progress (localStorage) ----------
function loadProgress() {
  const key = storeKey(labs.lab.id, labs.variant.seed);
  let p = null;
  try {
    p = JSON.parse(localStorage.getItem(key) || 'null');
  } catch (e) {
    showError(`The saved progress of this lab could not be read (${e.message}); starting afresh.`);
  }
  const fresh = { format: PROGRESS_FORMAT, lab: labs.lab.id, student: labs.variant.student || '', seed: labs.variant.seed, answers: {}, tries: {}, wrong: {}, steps_done: [] };
  if (!p || p.format !== PROGRESS_FORMAT || p.lab !== labs.lab.id || p.seed !== labs.variant.seed) return fresh;
  return { ...fresh, ...p, student: labs.variant.student || '' };
}
function saveProgress() {
  labs.progress.saved_at = new Date().toISOString();
  localStorage.setItem(storeKey(labs.lab.id, labs.variant.seed), JSON.stringify(labs.progress));
}

// The file to hand in: exactly the fields of coopsim_api::LabProgress, the seed written
// as its decimal digits (a 64-bit integer).
function progressFile() {
  if (!/^\d{1,20}$/.test(labs.progress.seed)) throw new Error(`the seed ${labs.progress.seed} is not a whole number`);
  const body = {
    answers: labs.progress.answers,
    tries: labs.progress.tries,
    steps_done: [...labs.progress.steps_done].sort((a, b) => a - b),
    saved_at: new Date().toISOString(),
  };
  const rest = JSON.stringify(body, null, 2).slice(1); // without its opening brace
  return `{\n  "format": ${JSON.stringify(PROGRESS_FORMAT)},\n  "lab": ${JSON.stringify(labs.lab.id)},\n  "student": ${JSON.stringify(labs.progress.student)},\n  "seed": ${labs.progress.seed},${rest}\n`;
}

// ---------- the answers, computed by the simulator (js/sim.js) ----------
function computeAnswers() {
  if (labs.answersJob) sim.cancel(labs.answersJob);
  labs.answersText = null;
  labs.answersError = null;
  labs.answersFraction = 0;
  const job = sim.start({ labAnswers: { lab: labs.lab.id, seed: labs.variant.seed } }, (fraction, step) => {
    labs.answersFraction = fraction;
    showAnswersStatus(step);
  });
  labs.answersJob = job;
  job.done.then((m) => {
    if (labs.answersJob !== job) return;
    labs.answersJob = null;
    labs.answersText = m.answers;
    showAnswersStatus();
  }, (e) => {
    if (labs.answersJob !== job) return;
    labs.answersJob = null;
    labs.answersError = e.workerFailed ? `the worker failed: ${e.message}` : e.message;
    showAnswersStatus();
  });
  showAnswersStatus();
}

function showAnswersStatus(step) {
  const bar = $('labs-answers-progress');
  const text = $('labs-answers-status');
  if (labs.answersError) {
    bar.hidden = true;
    text.textContent = `The answers of your variant could not be computed: ${labs.answersError}`;
    text.classList.add('labs-bad');
  } else if (labs.answersText) {
    bar.value = 1;
    bar.hidden = true;
    text.textContent = 'The answers of your variant are computed: "Check" compares yours with them.';
    text.classList.remove('labs-bad');
  } else {
    bar.hidden = false;
    bar.value = labs.answersFraction;
    text.textContent = `Computing the answers of your variant (in the background): ${Math.round(100 * labs.answersFraction)} %${step ? `, running step ${step}` : ''}…`;
  }
  document.querySelectorAll('.labs-check').forEach((b) => { b.disabled = !labs.answersText; });
}

// ---------- opening a lab ----------
function describeWho(v) {
  if (v.student) return `student ${v.student} (seed ${v.seed})`;
  return v.seed === '0' ? 'the reference variant (seed 0)' : `seed ${v.seed}`;
}

function openLab(id, student, seed) {
  clearError();
  // Both first: a refused seed leaves the open lab as it was.
  const nextLab = JSON.parse(lab_json(id));
  const nextVariant = JSON.parse(lab_variant(id, student, seed));
  labs.lab = nextLab;
  labs.variant = nextVariant;
  labs.who = describeWho(labs.variant);
  labs.progress = loadProgress();
  localStorage.setItem(STORE_CURRENT, JSON.stringify({ lab: id, student, seed }));
  labs.last = null;
  renderHandout();
  computeAnswers();
  $('labs-status').textContent = `${plain(labs.lab.title)}: the variant of ${labs.who}.`;
}

function fixed(value, i) {
  const d = labs.lab.variant[i] ? labs.lab.variant[i].decimals : 6;
  return Number(value).toFixed(Math.min(9, d));
}

function renderHandout() {
  const h = $('labs-handout');
  h.replaceChildren();
  h.hidden = false;
  h.append(tex('h3', labs.lab.title, { id: 'labs-title' }));
  h.append(el('p', { class: 'labs-meta', text: `${labs.lab.minutes[0]}-${labs.lab.minutes[1]} minutes · the paper's equations ${labs.lab.equations.map((e) => `(${e})`).join(', ')} · Caccavale, Chiacchio & Chiaverini, Automatica 36 (2000)` }));
  h.append(el('p', { class: 'labs-print-only labs-name-line', text: 'Name: ______________________________   Date: ______________' }));

  // The variant's parameters.
  const table = el('table', { class: 'labs-variant', id: 'labs-variant' },
    el('caption', { text: `Your variant: ${labs.who}` }),
    el('tr', {}, el('th', { scope: 'col', text: 'parameter' }), el('th', { scope: 'col', text: 'value' }), el('th', { scope: 'col', text: 'unit' })));
  labs.variant.values.forEach((v, i) => {
    table.append(el('tr', {}, el('td', { text: v.name }), el('td', { class: 'labs-num', text: fixed(v.value, i) }), el('td', { text: v.unit })));
  });
  const base = labs.variant.steps[0];
  if (!labs.variant.values.some((v) => v.path === '/object/mass') && base && base.object) {
    table.append(el('tr', {}, el('td', { text: 'object mass (the same for every student)' }), el('td', { class: 'labs-num', text: String(base.object.mass) }), el('td', { text: 'kg' })));
  }
  h.append(table);

  h.append(el('h4', { text: 'Learning goals' }));
  h.append(el('ul', {}, ...labs.lab.goals.map((g) => tex('li', g))));
  h.append(el('h4', { text: 'Theory' }));
  h.append(tex('p', labs.lab.theory, { class: 'labs-theory' }));

  // Steps.
  h.append(el('h4', { text: 'Steps' }));
  const steps = el('ol', { class: 'labs-steps' });
  labs.lab.steps.forEach((s, k) => {
    const n = k + 1;
    const edits = Object.entries(s.edits || {});
    const done = el('span', { class: 'labs-done', id: `labs-step-done-${n}`, text: labs.progress.steps_done.includes(n) ? 'run ✓' : '' });
    const apply = el('button', { type: 'button', class: 'labs-apply labs-screen-only', id: `labs-apply-${n}`, 'aria-describedby': `labs-step-title-${n}`, text: `Apply step ${n}` });
    on(apply, 'click', () => applyStep(n));
    steps.append(el('li', { class: 'labs-step' },
      el('div', { class: 'labs-step-head' }, tex('strong', s.title, { id: `labs-step-title-${n}` }), done),
      tex('p', s.text),
      s.reset ? el('p', { class: 'labs-edits', text: 'Starts again from your variant’s base scenario.' }) : null,
      edits.length ? el('p', { class: 'labs-edits' }, 'Edits: ', ...edits.flatMap(([p, v], i) => [i ? '; ' : '', el('code', { text: `${p} = ${JSON.stringify(v)}` })])) : null,
      el('p', { class: 'labs-screen-only labs-apply-row' }, apply, ' then “Run in browser” in the simulator.')));
  });
  h.append(steps);

  // Questions.
  h.append(el('h4', { text: 'Questions' }));
  const qs = el('ol', { class: 'labs-questions' });
  for (const q of labs.lab.questions) qs.append(renderQuestion(q));
  h.append(qs);
  h.append(el('p', { class: 'labs-answers-line labs-screen-only' },
    el('progress', { id: 'labs-answers-progress', max: 1, value: 0, 'aria-label': 'computing the answers of your variant' }),
    el('span', { id: 'labs-answers-status', role: 'status' })));

  // The figure to hand in, and the export of every plot of the last run.
  h.append(el('h4', { text: 'Figure to hand in' }));
  const fig = labs.lab.figure;
  h.append(el('p', {}, `Step ${fig.step}, plot “${PLOTS.find((p) => p.kind === fig.plot)?.title || fig.plot}”: `, tex('span', fig.caption), '.'));
  h.append(el('div', { class: 'labs-figures labs-screen-only', id: 'labs-figures' }));
  renderFigures();

  // Hand-in.
  const buttons = el('p', { class: 'labs-buttons labs-screen-only' });
  const exportBtn = el('button', { type: 'button', id: 'labs-export', text: 'Export my progress (JSON)' });
  on(exportBtn, 'click', () => {
    saveProgress();
    download(`${labs.lab.id}-${fileWho()}-progress.json`, 'application/json', progressFile());
    $('labs-status').textContent = 'Progress exported: hand the file in with your figure.';
  });
  const printBtn = el('button', { type: 'button', id: 'labs-print', text: 'Print the handout' });
  on(printBtn, 'click', () => window.print());
  buttons.append(exportBtn, printBtn);
  h.append(buttons);
  h.append(el('p', { class: 'labs-note labs-screen-only', text: 'Your answers and tries are kept in this browser (localStorage) for this lab and variant.' }));
}

function fileWho() {
  return (labs.variant.student ? labs.variant.student.replace(/[^A-Za-z0-9._-]+/g, '_') : `seed-${labs.variant.seed}`) || `seed-${labs.variant.seed}`;
}

function renderQuestion(q) {
  const choice = q.answer.kind === 'compare';
  const fieldId = `labs-answer-${q.id}`;
  const verdictId = `labs-verdict-${q.id}`;
  const label = tex('label', q.text, { for: fieldId, id: `labs-qtext-${q.id}` });
  let field;
  if (choice) {
    const a = q.answer;
    field = el('select', { id: fieldId, class: 'labs-field' },
      el('option', { value: '', text: 'choose' }),
      el('option', { value: 'A', text: `A: step ${a.a}` }),
      el('option', { value: 'B', text: `B: step ${a.b}` }));
  } else {
    field = el('input', { id: fieldId, class: 'labs-field', type: 'text', inputmode: 'decimal', autocomplete: 'off', spellcheck: 'false', 'aria-describedby': verdictId });
  }
  field.value = labs.progress.answers[q.id] || '';
  on(field, 'change', () => { labs.progress.answers[q.id] = field.value.trim(); saveProgress(); });
  const check = el('button', { type: 'button', class: 'labs-check', id: `labs-check-${q.id}`, text: 'Check', disabled: !labs.answersText });
  check.setAttribute('aria-label', `Check the answer to question ${q.id}`);
  on(check, 'click', () => checkAnswer(q, field));
  field.addEventListener('keydown', (e) => { if (e.key === 'Enter' && !check.disabled) { e.preventDefault(); check.click(); } });
  const tol = q.tolerance ? `within ${describeTolerance(q.tolerance, q.unit)} (${q.tolerance.reason})` : '';
  return el('li', { class: 'labs-question', id: `labs-question-${q.id}` },
    label,
    el('div', { class: 'labs-answer-row labs-screen-only' }, field, q.unit ? el('span', { class: 'labs-unit', text: q.unit }) : null, check),
    el('div', { class: 'labs-print-only labs-answer-box', 'aria-hidden': 'true' }, q.unit ? el('span', { class: 'labs-unit', text: q.unit }) : null),
    tol ? el('p', { class: 'labs-note', text: `Right ${tol}.` }) : null,
    el('p', { class: 'labs-verdict labs-screen-only', id: verdictId, 'aria-live': 'polite' }));
}

function describeTolerance(t, unit) {
  const parts = [];
  if (t.rel > 0) parts.push(`${+(100 * t.rel).toPrecision(3)} %`);
  if (t.abs > 0) parts.push(`${t.abs}${unit ? ` ${unit}` : ''}`);
  return parts.join(' + ') || 'exactly';
}

function checkAnswer(q, field) {
  const out = $(`labs-verdict-${q.id}`);
  if (!labs.answersText) {
    out.textContent = labs.answersError ? `Cannot check: ${labs.answersError}` : `The answers are still being computed (${Math.round(100 * labs.answersFraction)} %).`;
    return;
  }
  const given = field.value.trim();
  labs.progress.answers[q.id] = given;
  const wrongBefore = labs.progress.wrong[q.id] || 0;
  const r = JSON.parse(lab_check(labs.lab.id, q.id, labs.answersText, given, wrongBefore));
  if (r.verdict !== 'unreadable') labs.progress.tries[q.id] = (labs.progress.tries[q.id] || 0) + 1;
  labs.progress.wrong[q.id] = r.wrong_tries;
  saveProgress();
  out.classList.remove('labs-right', 'labs-wrong');
  let text;
  if (r.verdict === 'right') {
    text = 'Right.';
    out.classList.add('labs-right');
  } else if (r.verdict === 'unreadable') {
    text = q.answer.kind === 'compare' ? 'Choose A or B.' : `Not a number: write e.g. 0.0123${q.unit ? ` (in ${q.unit})` : ''}.`;
  } else {
    out.classList.add('labs-wrong');
    text = 'Wrong';
    if (r.deviation != null) {
      const pct = 100 * Math.abs(r.deviation);
      text += `: about ${pct >= 1 ? +pct.toPrecision(2) : +pct.toPrecision(1)} % too ${r.deviation > 0 ? 'high' : 'low'}`;
    }
    text += '.';
    if (r.reveal_after != null && !r.revealed) {
      const left = r.reveal_after - r.wrong_tries;
      text += ` ${left} more wrong ${left === 1 ? 'try' : 'tries'} before the answer is shown.`;
    }
  }
  if (r.revealed && r.answer != null) {
    const a = typeof r.answer === 'number' ? +r.answer.toPrecision(4) : r.answer;
    text += ` The answer: ${a}${q.unit ? ` ${q.unit}` : ''}.`;
  }
  out.textContent = text;
}

// ---------- steps and the simulator ----------
function applyStep(n) {
  const s = labs.variant.steps[n - 1];
  if (!s) throw new Error(`the lab has no step ${n}`);
  const step = labs.lab.steps[n - 1];
  showScenario(s, `${plain(labs.lab.title)}, step ${n}: ${plain(step.title)} (${labs.who}). ${plain(step.text)}`);
  $('labs-status').textContent = `Step ${n}'s scenario is in the simulator: press “Run in browser”.`;
}

function onResult(detail) {
  if (!labs.lab || !labs.variant) return;
  let scenario = null;
  try { scenario = JSON.parse(detail.scenarioText); } catch (e) { scenario = null; }
  const k = scenario ? labs.variant.steps.findIndex((s) => same(s, scenario)) : -1;
  labs.last = { ...detail, scenario, step: k >= 0 ? k + 1 : null };
  if (labs.last.step && !labs.progress.steps_done.includes(labs.last.step)) {
    labs.progress.steps_done.push(labs.last.step);
    labs.progress.steps_done.sort((a, b) => a - b);
    saveProgress();
    const mark = $(`labs-step-done-${labs.last.step}`);
    if (mark) mark.textContent = 'run ✓';
  }
  renderFigures();
}

// ---------- figures ----------
function caption(plot) {
  const isHandIn = labs.last.step === labs.lab.figure.step && plot.kind === labs.lab.figure.plot;
  const scenarioName = labs.last.scenario && labs.last.scenario.name ? labs.last.scenario.name : 'scenario';
  const what = labs.last.step
    ? `step ${labs.last.step} (“${plain(labs.lab.steps[labs.last.step - 1].title)}”) of the lab, scenario ${scenarioName}`
    : `scenario ${scenarioName}, edited in the page (not one of the lab's steps)`;
  return `${plain(labs.lab.title)}. ${plot.title}${isHandIn ? `: ${plain(labs.lab.figure.caption)}` : ''}.\n`
    + `Variant: ${labs.who}. Run: ${what}; its JSON: ${figureBase()}-scenario.json.`;
}

function figureBase() {
  return `${labs.lab.id}-${fileWho()}${labs.last && labs.last.step ? `-step${labs.last.step}` : '-edited'}`;
}

const pxAt = (cm, dpi) => Math.round((cm / 2.54) * dpi);

function renderFigures() {
  const box = $('labs-figures');
  if (!box) return;
  box.replaceChildren();
  if (!labs.last) {
    box.append(el('p', { class: 'labs-note', text: 'Apply a step and run it: its figures can then be exported here (SVG, and PNG at 300 dpi for a 16 cm wide figure).' }));
    return;
  }
  box.append(el('p', { class: 'labs-note', id: 'labs-figures-of', text: `Figures of the last run: ${labs.last.step ? `step ${labs.last.step} of your variant` : 'an edited scenario (not a step of the lab)'}, ${labs.last.source === 'local' ? 'run in the browser' : 'run on the server'}.` }));
  const list = el('ul', { class: 'labs-figure-list' });
  for (const plot of PLOTS) {
    const svg = el('button', { type: 'button', id: `labs-svg-${plot.kind}`, text: 'SVG' });
    const png = el('button', { type: 'button', id: `labs-png-${plot.kind}`, text: `PNG ${PNG_DPI} dpi` });
    svg.setAttribute('aria-label', `${plot.title}: SVG`);
    png.setAttribute('aria-label', `${plot.title}: PNG ${PNG_DPI} dpi`);
    on(svg, 'click', () => exportSvg(plot));
    on(png, 'click', () => exportPng(plot));
    const handIn = labs.last.step === labs.lab.figure.step && plot.kind === labs.lab.figure.plot;
    list.append(el('li', {}, el('span', { text: `${plot.title}${handIn ? ' (the figure to hand in)' : ''}` }), ' ', svg, ' ', png));
  }
  box.append(list);
  const json = el('button', { type: 'button', id: 'labs-scenario-json', text: 'Scenario JSON' });
  json.setAttribute('aria-label', 'Scenario JSON of the last run');
  on(json, 'click', () => download(`${figureBase()}-scenario.json`, 'application/json', `${JSON.stringify(labs.last.scenario, null, 2)}\n`));
  box.append(el('p', {}, json));
}

function withView(fn) {
  const view = new ResultView(labs.last.text);
  try { return fn(view); } finally { view.free(); }
}

function exportSvg(plot) {
  const scale = PNG_DPI / CSS_DPI;
  const w = Math.floor(pxAt(FIGURE_WIDTH_CM, PNG_DPI) / scale);
  const h = Math.floor(pxAt(plot.heightCm, PNG_DPI) / scale);
  let svg = withView((v) => v.figure_svg(plot.kind, w, h, caption(plot)));
  // Its printed size: the figure's centimetres (the drawing keeps its pixel viewBox).
  svg = svg.replace(/<svg([^>]*?) width="(\d+)" height="(\d+)"/, (m, pre) => `<svg${pre} width="${FIGURE_WIDTH_CM}cm" height="${plot.heightCm}cm"`);
  if (!/viewBox=/.test(svg.slice(0, svg.indexOf('>')))) svg = svg.replace('<svg', `<svg viewBox="0 0 ${w} ${h}"`);
  download(`${figureBase()}-${plot.kind}.svg`, 'image/svg+xml', svg);
  $('labs-status').textContent = `${plot.title}: SVG exported.`;
}

async function exportPng(plot) {
  const canvas = document.createElement('canvas');
  canvas.width = pxAt(FIGURE_WIDTH_CM, PNG_DPI);
  canvas.height = pxAt(plot.heightCm, PNG_DPI);
  withView((v) => v.figure(canvas, plot.kind, caption(plot), PNG_DPI / CSS_DPI));
  const blob = await new Promise((resolve, reject) => canvas.toBlob((b) => (b ? resolve(b) : reject(new Error('the PNG could not be encoded'))), 'image/png'));
  const png = withDpi(new Uint8Array(await blob.arrayBuffer()), PNG_DPI);
  download(`${figureBase()}-${plot.kind}.png`, 'image/png', new Blob([png], { type: 'image/png' }));
  $('labs-status').textContent = `${plot.title}: PNG exported (${canvas.width} x ${canvas.height} pixels, ${PNG_DPI} dpi).`;
}

// A PNG with a pHYs chunk (pixels per metre) after its header, so that it prints at its
// size: canvas.toBlob writes none.
const CRC_TABLE = Array.from({ length: 256 }, (_, n) => {
  let c = n;
  for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
  return c >>> 0;
});
function crc32(bytes) {
  let c = 0xffffffff;
  for (const b of bytes) c = CRC_TABLE[(c ^ b) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}
function withDpi(png, dpi) {
  const ihdrEnd = 8 + 4 + 4 + 13 + 4;
  if (png.length < ihdrEnd || String.fromCharCode(...png.slice(12, 16)) !== 'IHDR') throw new Error('the canvas did not give a PNG');
  const ppm = Math.round(dpi / 0.0254);
  const chunk = new Uint8Array(4 + 4 + 9 + 4);
  const dv = new DataView(chunk.buffer);
  dv.setUint32(0, 9);
  chunk.set([0x70, 0x48, 0x59, 0x73], 4); // "pHYs"
  dv.setUint32(8, ppm);
  dv.setUint32(12, ppm);
  chunk[16] = 1; // the unit is the metre
  dv.setUint32(17, crc32(chunk.subarray(4, 17)));
  const out = new Uint8Array(png.length + chunk.length);
  out.set(png.subarray(0, ihdrEnd), 0);
  out.set(chunk, ihdrEnd);
  out.set(png.subarray(ihdrEnd), ihdrEnd + chunk.length);
  return out;
}

// ---------- the view ----------
function setOpen(open) {
  $('labs-view').hidden = !open;
  document.body.classList.toggle('labs-open', open);
  $('labs-toggle').setAttribute('aria-expanded', String(open));
  $('labs-toggle').textContent = open ? 'Close labs' : 'Labs';
  localStorage.setItem(`${STORE_CURRENT}:open`, open ? '1' : '0');
}

function buildView() {
  const view = $('labs-view');
  const pick = el('select', { id: 'labs-pick' }, ...labs.list.map((l) => el('option', { value: l.id, text: `${plain(l.title)} (${l.minutes[0]}-${l.minutes[1]} min)` })));
  const student = el('input', { id: 'labs-student', type: 'text', autocomplete: 'off', spellcheck: 'false', 'aria-describedby': 'labs-id-note' });
  const seed = el('input', { id: 'labs-seed', type: 'text', inputmode: 'numeric', autocomplete: 'off', placeholder: '0 = the reference variant', 'aria-describedby': 'labs-id-note' });
  const form = el('form', { id: 'labs-form', class: 'labs-screen-only' },
    el('label', { for: 'labs-pick', text: 'Lab' }), pick,
    el('label', { for: 'labs-student', text: 'Student id' }), student,
    el('label', { for: 'labs-seed', text: 'or a seed (when no student id is given)' }), seed,
    el('p', { class: 'labs-note', id: 'labs-id-note', text: 'Your id gives your own variant of the lab (its parameters), the same on every machine and on the server.' }),
    el('button', { type: 'submit', id: 'labs-open', text: 'Open the lab' }));
  on(form, 'submit', (e) => {
    e.preventDefault();
    openLab(pick.value, student.value.trim(), seed.value.trim() || '0');
  });
  view.replaceChildren(
    el('h2', { id: 'labs-heading', text: 'Teaching labs' }),
    form,
    el('p', { id: 'labs-status', class: 'labs-status labs-screen-only', 'aria-live': 'polite' }),
    el('p', { id: 'labs-error', class: 'labs-error', role: 'alert', hidden: true }),
    el('article', { id: 'labs-handout', 'aria-labelledby': 'labs-title', hidden: true }));
  let current = null;
  try {
    current = JSON.parse(localStorage.getItem(STORE_CURRENT) || 'null');
  } catch (e) {
    showError(`The lab opened last could not be read from this browser's storage (${e.message}).`);
  }
  if (current && labs.list.some((l) => l.id === current.lab)) {
    pick.value = current.lab;
    student.value = current.student || '';
    seed.value = current.seed && current.seed !== '0' ? current.seed : '';
    if (localStorage.getItem(`${STORE_CURRENT}:open`) === '1') {
      try { openLab(current.lab, current.student || '', current.seed || '0'); } catch (e) { showError(e); }
    }
  }
}

async function main() {
  // The simulator view initialises the wasm module (one instance of it) and the form.
  await simulatorReady;
  labs.list = JSON.parse(labs_list());
  buildView();
  on($('labs-toggle'), 'click', () => setOpen($('labs-view').hidden));
  onSimulatorResult((detail) => { try { onResult(detail); } catch (err) { showError(err); } });
  setOpen(localStorage.getItem(`${STORE_CURRENT}:open`) === '1');
  $('labs-toggle').disabled = false;
  hook.labsReady = true;
}

main().catch((e) => {
  const view = $('labs-view');
  if (view) { view.hidden = false; view.textContent = `The Labs view failed to start: ${e.message}`; }
});
