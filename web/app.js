// coopsim browser page: the lab form and the JSON editor edit one v1 scenario; runs go
// to a Web Worker (wasm) or to the server (REST + SSE); plots are drawn by the same Rust
// plotting code as the server's SVGs. window.coopsimResult holds the last result.
//
// Nothing here assumes a number of joints: arm i has n_i joints (6 to 10), known from the
// compiled scenario (Skeleton.dofs()) or, while the scenario does not compile, from its
// models (built-in robots, the chain cut out of a URDF document, an inline DH table).
import init, {
  presets, robots, inspect_urdf, urdf_chain, validate, ResultView, Skeleton, draw_sweep_plot,
} from './pkg/coopsim_sim.js';

// Local runs are capped so that they finish in about a second (≈ 15 µs per RK4 step in
// wasm on a laptop-class core); longer ones go to the server.
const LOCAL_MAX_STEPS = 60000;
// Browser sweeps: all runs together within a few seconds (the runs advance two at a time
// in simd128 lanes), at most as many runs as the server takes by default.
const LOCAL_MAX_SWEEP_STEPS = 4 * LOCAL_MAX_STEPS;
const LOCAL_MAX_SWEEP_RUNS = 100;
// K_D of a user's URDF arm, per joint, until the user sets it [N m s/rad].
const DEFAULT_CUSTOM_KD = 5;

const $ = (id) => document.getElementById(id);
let PRESETS = [];
let ROBOTS = [];
let scenario = null;       // the scenario being edited (JS object)
let view = null;           // ResultView of the last run result
let skeleton = null;       // Skeleton of the scenario being edited (last one that compiled)
let skeletonCurrent = false; // whether `skeleton` is of the scenario as it is now
let resultSkeleton = null; // Skeleton of the scenario the shown result was run with
let resultArms = null;     // result.arms of the shown result
let lastResultText = null;
let worker = null;         // the simulation Web Worker (kept between runs)
let busy = false;          // a local run is in progress
let runId = 0;
let runScenarioText = null; // the scenario of the local run in progress
let runIsSweep = false;    // the local job in progress is a sweep
let playing = false;
// Per arm: the URDF document picked from a file (or found in the scenario), its link tree
// and what the page says about the arm's defaults.
const urdfDocs = [null, null];
const armNotes = ['', ''];
let kdNote = '';

// ---------- JSON pointer helpers ----------
const unescapeToken = (t) => t.replace(/~1/g, '/').replace(/~0/g, '~');
function getPtr(obj, ptr) {
  return ptr.split('/').slice(1).map(unescapeToken).reduce((o, k) => (o == null ? undefined : o[k]), obj);
}
function setPtr(obj, ptr, value) {
  const keys = ptr.split('/').slice(1).map(unescapeToken);
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k];
  o[keys[keys.length - 1]] = value;
}

// ---------- URL sharing ----------
function encodeScenario(s) {
  const bytes = new TextEncoder().encode(JSON.stringify(s));
  let bin = '';
  bytes.forEach((b) => { bin += String.fromCharCode(b); });
  return btoa(bin).replace(/\+/g, '-').replace(/\//g, '_').replace(/=+$/, '');
}
function decodeScenario(text) {
  const bin = atob(text.replace(/-/g, '+').replace(/_/g, '/'));
  return JSON.parse(new TextDecoder().decode(Uint8Array.from(bin, (c) => c.charCodeAt(0))));
}

// ---------- small maths: quaternions {w, x, y, z} and roll/pitch/yaw ----------
const DEG = Math.PI / 180;
// R = Rz(yaw) Ry(pitch) Rx(roll), angles in degrees (the URDF rpy convention).
function quatFromRpy(rollDeg, pitchDeg, yawDeg) {
  const [r, p, y] = [rollDeg, pitchDeg, yawDeg].map((a) => (a * DEG) / 2);
  const [cr, sr, cp, sp, cy, sy] = [Math.cos(r), Math.sin(r), Math.cos(p), Math.sin(p), Math.cos(y), Math.sin(y)];
  return {
    w: cr * cp * cy + sr * sp * sy,
    x: sr * cp * cy - cr * sp * sy,
    y: cr * sp * cy + sr * cp * sy,
    z: cr * cp * sy - sr * sp * cy,
  };
}
function rpyFromQuat(q) {
  const n = Math.hypot(q.w, q.x, q.y, q.z) || 1;
  const [w, x, y, z] = [q.w / n, q.x / n, q.y / n, q.z / n];
  const roll = Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y));
  const pitch = Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x))));
  const yaw = Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
  return [roll, pitch, yaw].map((a) => a / DEG);
}
// The rotation of a unit quaternion as an angle in [0, 360] degrees and a unit axis:
// angle = 2 atan2(|(x, y, z)|, w). The axis of a zero rotation is undefined: `fallback`.
function angleAxisFromQuat(q, fallback) {
  const s = Math.hypot(q.x, q.y, q.z);
  const angle = (2 * Math.atan2(s, q.w)) / DEG;
  return { angle, axis: s > 1e-12 ? [q.x / s, q.y / s, q.z / s] : fallback.slice() };
}
function quatFromAngleAxis(angleDeg, axis) {
  const h = (angleDeg * DEG) / 2;
  const n = Math.hypot(...axis);
  return { w: Math.cos(h), x: (Math.sin(h) * axis[0]) / n, y: (Math.sin(h) * axis[1]) / n, z: (Math.sin(h) * axis[2]) / n };
}
// The axis the Q_rd fields use while the rotation is zero (and so has no axis of its own).
let qrdAxis = [0, 0, 1];

function quatRotate(q, v) {
  const [w, x, y, z] = q;
  const tx = 2 * (y * v[2] - z * v[1]), ty = 2 * (z * v[0] - x * v[2]), tz = 2 * (x * v[1] - y * v[0]);
  return [v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz), v[2] + w * tz + (x * ty - y * tx)];
}

// ---------- robots and the number of joints of each arm ----------
const fmt = (x) => (typeof x === 'number' ? String(Number(x.toPrecision(12))) : String(x));
// Angles for display: rounded to 1e-9 degree, so that 1e-15 noise reads as 0.
const fmtAngle = (a) => fmt(Math.abs(a) < 5e-10 ? 0 : Number(a.toFixed(9)));
const parseList = (text) => text.split(/[\s,;]+/).filter((t) => t !== '').map(Number);

function builtinName(model) {
  if (typeof model === 'string') return model;
  if (model && typeof model === 'object' && model.builtin && Object.keys(model).length === 1) return model.builtin;
  return null;
}

// What the robot picker shows for a model: a built-in name, 'urdf-file' (a URDF
// document), 'custom' (a built-in URDF robot with another chain) or 'dh' (inline table).
function modelKey(model) {
  const b = builtinName(model);
  if (b) return b;
  if (model && typeof model === 'object') {
    if (typeof model.urdf === 'string') return 'urdf-file';
    if (model.builtin || model.urdf_file) return 'custom';
    if (Array.isArray(model.joints)) return 'dh';
  }
  return 'custom';
}

const chainCache = new Map();
// The chain of a URDF model object, as the simulator builds it (memoised on the text).
function chainOf(model) {
  const locked = model.locked_joints ? JSON.stringify(model.locked_joints) : '';
  const key = `${model.urdf.length}:${model.base_link || ''}:${model.tip_link || ''}:${locked}`;
  const hit = chainCache.get(key);
  if (hit && hit.text === model.urdf) return hit.chain;
  const chain = JSON.parse(urdf_chain(model.urdf, model.base_link || '', model.tip_link || '', locked));
  chainCache.set(key, { text: model.urdf, chain });
  return chain;
}

// Number of joints of a model, or null when it cannot be told without compiling.
function modelDofs(model) {
  const b = builtinName(model);
  if (b) {
    const r = ROBOTS.find((x) => x.name === b);
    return r ? r.n : null;
  }
  if (model && typeof model === 'object') {
    if (typeof model.urdf === 'string') {
      const c = chainOf(model);
      return c.error ? null : c.n;
    }
    if (Array.isArray(model.joints)) return model.joints.length;
  }
  return null;
}

// [n_1, n_2] of the scenario being edited.
function dofs() {
  if (skeleton && skeletonCurrent) return Array.from(skeleton.dofs());
  return scenario.arms.map((a) => modelDofs(a.model) ?? a.q0?.length ?? a.q_seed?.length ?? a.qd0?.length ?? 6);
}

// K_D as one vector per arm (kd may list one arm's n values for two arms of n joints).
function splitKd(kd, n) {
  if (kd.length === n[0] + n[1]) return [kd.slice(0, n[0]), kd.slice(n[0])];
  if (n[0] === n[1] && kd.length === n[0]) return [kd.slice(), kd.slice()];
  return [null, null];
}

// What the built-in presets use for a built-in robot: its K_D, friction and tool frame
// (the first preset with that robot on arm `i`, else on the other arm).
function presetDefaults(name, i) {
  let found = null;
  for (const p of PRESETS) {
    const s = p.scenario;
    const n = s.arms.map((a) => modelDofs(a.model));
    if (n.some((x) => x == null)) continue;
    const kd = splitKd(s.controller.kd, n);
    s.arms.forEach((a, k) => {
      if (builtinName(a.model) !== name || !kd[k]) return;
      const d = { kd: kd[k], friction: a.friction, tool: a.tool, preset: p.name };
      if (!found || (k === i && found.arm !== i)) found = { ...d, arm: k };
    });
    if (found && found.arm === i) break;
  }
  return found;
}

// ---------- changing an arm's robot ----------
// Switches to the inverse-kinematics set-up: the object starts where it is now (the
// compiled scenario's object pose), and both arms' q0 are solved from it. The arms that
// keep their robot (all but `changed`) start the solver from their old q0, so that they
// keep their configuration.
function useObjectPose(changed = -1) {
  if (!scenario.object.pose0) {
    let pose = null;
    if (skeleton) {
      const p = skeleton.object_pose();
      const q = [p[3], p[4], p[5], p[6]].map((x) => Math.round(x * 1e9) / 1e9);
      const norm = Math.hypot(...q);
      pose = { position: [p[0], p[1], p[2]].map(round6), orientation: { w: q[0] / norm, x: q[1] / norm, y: q[2] / norm, z: q[3] / norm } };
    } else {
      pose = { position: scenario.setpoint.p_ad.slice(), orientation: { ...scenario.setpoint.q_ad } };
    }
    scenario.object.pose0 = pose;
  }
  scenario.arms.forEach((a, i) => {
    if (a.q0 && !a.q_seed && i !== changed) a.q_seed = a.q0.slice();
    delete a.q0;
  });
}
const round6 = (x) => Math.round(x * 1e6) / 1e6;

// Gives arm `i` a new model of `n` joints: q0 cannot be kept (the set-up switches to the
// object's pose), per-arm vectors keep their values when their length still fits and
// otherwise take the robot's default (the presets' K_D of a built-in robot; a uniform
// default for a user's URDF, said in the page).
function setArmModel(i, model, n, custom) {
  const oldN = dofs();
  const newN = oldN.slice();
  newN[i] = n;
  const arm = scenario.arms[i];
  const c = scenario.controller;
  const name = builtinName(model);
  const defaults = name ? presetDefaults(name, i) : null;
  const notes = [];
  // K_D: the other arm keeps its values; this arm keeps them only if they still fit.
  const kd = splitKd(c.kd, oldN);
  for (const k of [0, 1]) {
    if (kd[k] && kd[k].length === newN[k]) continue;
    if (k === i && defaults) {
      kd[k] = defaults.kd.slice();
      notes.push(`K_D of arm ${k + 1}: the ${defaults.preset} preset's values for ${name}`);
    } else {
      kd[k] = Array(newN[k]).fill(DEFAULT_CUSTOM_KD);
      notes.push(`K_D of arm ${k + 1}: a default of ${DEFAULT_CUSTOM_KD} N m s/rad per joint, not tuned for this robot: adjust it`);
    }
  }
  c.kd = newN[0] === newN[1] && kd[0].every((x, j) => x === kd[1][j]) ? kd[0] : [...kd[0], ...kd[1]];
  if (notes.length) kdNote = notes.join('; ');
  skeletonCurrent = false;
  // link-mass scale: keep a uniform factor, otherwise each arm's part when it fits.
  const g = c.gravity_compensation;
  if (g.link_mass_scale) {
    const s = g.link_mass_scale;
    const uniform = s.every((x) => x === s[0]) ? s[0] : null;
    const parts = s.length === oldN[0] + oldN[1] ? [s.slice(0, oldN[0]), s.slice(oldN[0])] : [null, null];
    const fit = [0, 1].map((k) => (parts[k] && parts[k].length === newN[k] ? parts[k] : Array(newN[k]).fill(uniform ?? 1)));
    g.link_mass_scale = [...fit[0], ...fit[1]];
  }
  // Friction, initial velocities, seed: kept when they fit.
  let presetFriction = false;
  if (!arm.friction || arm.friction.length !== n) {
    delete arm.friction;
    if (defaults && defaults.friction && defaults.friction.length === n) {
      arm.friction = defaults.friction.slice();
      presetFriction = true;
    }
  }
  if (arm.qd0 && arm.qd0.length !== n) delete arm.qd0;
  if (arm.q_seed && arm.q_seed.length !== n) delete arm.q_seed;
  // The tool frame is given in the robot's last link: a built-in robot takes its preset's.
  if (defaults && defaults.tool) arm.tool = structuredClone(defaults.tool);
  arm.model = model;
  useObjectPose(i);
  const said = [`now ${describeModel(model, n)}`];
  if (defaults) said.push(`tool frame${presetFriction ? ' and friction' : ''} from the ${defaults.preset} preset`);
  if (custom) said.push(`friction ${arm.friction ? 'kept' : "from the URDF's joint damping"}, tool frame unchanged (set it under "Base and tool poses")`);
  said.push("q0 of both arms is solved from the object's pose (Initial configuration)");
  armNotes[i] = `Arm ${i + 1}: ${said.join('; ')}.`;
}

function describeModel(model, n) {
  const b = builtinName(model);
  if (b) return `${b} (${n} joints)`;
  if (model.urdf) return `the URDF chain ${model.base_link || '(root)'} → ${model.tip_link} (${n} joints)`;
  return `a robot of ${n} joints`;
}

// ---------- URDF documents ----------
// The link tree of a document: children of each link, and depth-first order.
function linkTree(info) {
  const children = new Map(info.links.map((l) => [l.name, []]));
  for (const l of info.links) if (l.parent != null && children.has(l.parent)) children.get(l.parent).push(l.name);
  const order = [];
  const walk = (name, depth) => { order.push([name, depth]); for (const c of children.get(name)) walk(c, depth + 1); };
  for (const r of info.roots) walk(r, 0);
  return { children, order };
}

function descendants(doc, base) {
  const out = [];
  const walk = (name) => { for (const c of doc.tree.children.get(name) || []) { out.push(c); walk(c); } };
  walk(base);
  return out;
}

// Joints on the path base -> tip (undefined when tip is not below base).
function pathJoints(doc, base, tip) {
  const byChild = new Map(doc.info.joints.map((j) => [j.child, j]));
  const path = [];
  let link = tip;
  while (link !== base) {
    const j = byChild.get(link);
    if (!j) return undefined;
    path.unshift(j);
    link = j.parent;
  }
  return path;
}

// A sensible default tip below `base`: the most revolute joints on the path (up to the
// simulator's 10), then the fewest prismatic ones (a gripper's fingers), then the deepest.
function defaultTip(doc, base, locked) {
  let best = null;
  for (const tip of descendants(doc, base)) {
    const path = pathJoints(doc, base, tip) || [];
    const moving = path.filter((j) => j.type !== 'fixed' && !(locked && j.name in locked));
    const rev = moving.filter((j) => j.type === 'revolute' || j.type === 'continuous').length;
    const pri = moving.filter((j) => j.type === 'prismatic').length;
    if (moving.length > 10 || moving.some((j) => j.type === 'floating' || j.type === 'planar')) continue;
    const score = [rev, -pri, path.length];
    if (!best || score[0] > best.score[0] || (score[0] === best.score[0] && (score[1] > best.score[1] || (score[1] === best.score[1] && score[2] > best.score[2])))) {
      best = { tip, score };
    }
  }
  return best ? best.tip : null;
}

function parseLocked(text) {
  const t = text.trim();
  if (t === '') return { value: null };
  if (t.startsWith('{')) {
    let v;
    try { v = JSON.parse(t); } catch (e) { return { error: `not a JSON object: ${e.message}` }; }
    if (typeof v !== 'object' || Array.isArray(v) || v === null) return { error: 'give a JSON object {"joint": value}' };
    for (const [k, x] of Object.entries(v)) if (typeof x !== 'number' || !Number.isFinite(x)) return { error: `${k}: not a number` };
    return { value: Object.keys(v).length ? v : null };
  }
  const out = {};
  for (const part of t.split(/[,;\n]+/).map((p) => p.trim()).filter((p) => p !== '')) {
    const m = part.match(/^(.+?)\s*[=:]\s*(\S+)$/);
    if (!m) return { error: `"${part}": write name=value` };
    const x = Number(m[2]);
    if (!Number.isFinite(x)) return { error: `"${part}": ${m[2]} is not a number` };
    out[m[1].replace(/^["']|["']$/g, '')] = x;
  }
  return { value: Object.keys(out).length ? out : null };
}
const formatLocked = (l) => (l ? Object.entries(l).map(([k, v]) => `${k}=${fmt(v)}`).join(', ') : '');

function urdfErrorText(info) {
  const at = info.line != null && !info.error.includes(`line ${info.line}`) ? `line ${info.line}, column ${info.column}: ` : '';
  return `This URDF cannot be read: ${at}${info.error}`;
}

function showUrdfError(i, text) {
  const p = $(`urdf-error-${i}`);
  p.textContent = text || '';
  p.hidden = !text;
}

// A document for arm i (from a file or from the scenario); null when it does not parse.
function openUrdf(i, text, fileName) {
  const info = JSON.parse(inspect_urdf(text));
  if (info.error) return { error: urdfErrorText(info) };
  urdfDocs[i] = { text, fileName, info, tree: linkTree(info) };
  return { doc: urdfDocs[i] };
}

function fillLinkSelects(i) {
  const doc = urdfDocs[i];
  const model = scenario.arms[i].model;
  const baseSel = $(`base-link-${i}`);
  const tipSel = $(`tip-link-${i}`);
  if (!doc) { baseSel.replaceChildren(); tipSel.replaceChildren(); return; }
  const option = (name, depth) => {
    const o = document.createElement('option');
    o.value = name;
    o.textContent = `${'\u00a0'.repeat(Math.min(depth, 8))}${name}`;
    return o;
  };
  const base = doc.base;
  baseSel.replaceChildren(...doc.tree.order.map(([name, depth]) => option(name, depth)));
  baseSel.value = base;
  const depth = new Map(doc.tree.order);
  const below = descendants(doc, base);
  tipSel.replaceChildren(...below.map((name) => option(name, depth.get(name) - depth.get(base) - 1)));
  tipSel.value = doc.tip;
  const lockedEl = $(`locked-${i}`);
  if (document.activeElement !== lockedEl) lockedEl.value = formatLocked(doc.locked);
  const links = doc.info.links.length;
  const joints = doc.info.joints.length;
  const src = doc.fileName ? `${doc.fileName}: ` : '';
  $(`urdf-source-${i}`).textContent = `${src}robot "${doc.info.name}", ${links} links, ${joints} joints${model && model.urdf === doc.text ? '' : ' (not applied yet)'}`;
}

// Applies the chain picked in arm i's URDF panel; shows the problem next to the control
// it belongs to and leaves the scenario unchanged when the chain cannot be built.
function applyUrdfChain(i) {
  const doc = urdfDocs[i];
  if (!doc || !doc.tip) return;
  const model = { urdf: doc.text, base_link: doc.base, tip_link: doc.tip };
  if (doc.locked) model.locked_joints = doc.locked;
  const chain = chainOf(model);
  clearErrors();
  if (chain.error) {
    const el = chain.field === 'base_link' ? $(`base-link-${i}`) : chain.field.startsWith('locked_joints') ? $(`locked-${i}`) : chain.field === 'tip_link' ? $(`tip-link-${i}`) : $(`urdf-file-${i}`);
    showFieldError(el, chain.error);
    return;
  }
  setArmModel(i, model, chain.n, true);
  fillForm();
  onScenarioChanged();
}

async function onUrdfFile(i) {
  const input = $(`urdf-file-${i}`);
  const file = input.files && input.files[0];
  if (!file) return;
  const text = await file.text();
  // Picking the same file again (after fixing it) is a change too.
  input.value = '';
  const opened = openUrdf(i, text, file.name);
  if (opened.error) {
    showUrdfError(i, `${file.name}: ${opened.error} (arm ${i + 1} keeps its current robot)`);
    return;
  }
  showUrdfError(i, '');
  const doc = opened.doc;
  doc.locked = null;
  doc.base = doc.info.roots[0];
  doc.tip = defaultTip(doc, doc.base, null);
  $(`robot-${i}`).value = 'urdf-file';
  $(`urdf-chain-${i}`).hidden = false;
  fillLinkSelects(i);
  if (!doc.tip) {
    clearErrors();
    showFieldError($(`tip-link-${i}`), `no link below ${doc.base} ends a chain of 6 to 10 moving joints: choose another base link`);
    return;
  }
  applyUrdfChain(i);
}

// The URDF panel of arm i reflects the scenario's model (after loading a scenario).
function syncUrdfPanel(i) {
  const model = scenario.arms[i].model;
  const panel = $(`urdf-chain-${i}`);
  if (model && typeof model === 'object' && typeof model.urdf === 'string') {
    let doc = urdfDocs[i];
    if (!doc || doc.text !== model.urdf) {
      const opened = openUrdf(i, model.urdf, null);
      if (opened.error) { urdfDocs[i] = null; showUrdfError(i, opened.error); panel.hidden = true; return; }
      doc = opened.doc;
    }
    doc.base = model.base_link || doc.info.roots[0];
    doc.tip = model.tip_link || null;
    doc.locked = model.locked_joints || null;
    panel.hidden = false;
    fillLinkSelects(i);
  } else if ($(`robot-${i}`).value !== 'urdf-file') {
    panel.hidden = true;
  }
}

// ---------- form <-> scenario ----------
function buildSigmaSliders() {
  const box = $('sigma-sliders');
  const names = ['f_x', 'f_y', 'f_z', 'μ_x', 'μ_y', 'μ_z'];
  for (let k = 0; k < 6; k++) {
    const row = document.createElement('div');
    row.className = 'sigma';
    row.innerHTML = `<label for="sigma-${k}">Σ ${names[k]}</label><input type="range" id="sigma-${k}" min="0" max="1" step="0.05" data-path="/controller/sigma/${k}" data-kind="slider"><output id="sigma-${k}-value"></output>`;
    box.appendChild(row);
  }
}

function fillRobotPicker(i) {
  const sel = $(`robot-${i}`);
  const model = scenario.arms[i].model;
  const key = modelKey(model);
  const opts = ROBOTS.map((r) => [r.name, r.title || r.name]);
  if (key === 'custom') opts.push(['custom', `${model.builtin || 'URDF'}, another chain (from the JSON)`]);
  if (key === 'dh') opts.push(['dh', `inline DH robot${model.name ? ` ${model.name}` : ''} (from the JSON)`]);
  const doc = urdfDocs[i];
  opts.push(['urdf-file', key === 'urdf-file' && doc ? `URDF: ${doc.info.name} (change the file below)` : 'URDF file…']);
  const keep = sel.value === 'urdf-file' && key !== 'urdf-file' ? 'urdf-file' : key;
  sel.replaceChildren(...opts.map(([v, t]) => { const o = document.createElement('option'); o.value = v; o.textContent = t; return o; }));
  sel.value = keep;
}

function formFields() {
  return [...document.querySelectorAll('#lab [data-kind]')];
}

function poseAt(path) {
  return getPtr(scenario, path.replace(/\/(position|orientation)$/, ''));
}

function fillForm() {
  for (const i of [0, 1]) { fillRobotPicker(i); syncUrdfPanel(i); $(`arm-note-${i}`).textContent = armNotes[i]; }
  const ik = !!scenario.object.pose0;
  for (const el of formFields()) {
    const kind = el.dataset.kind;
    const c = scenario.controller;
    if (kind === 'slider') {
      el.value = getPtr(scenario, el.dataset.path);
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
    } else if (kind === 'num') el.value = fmt(getPtr(scenario, el.dataset.path));
    else if (kind === 'vec3' || kind === 'vec') el.value = getPtr(scenario, el.dataset.path).map(fmt).join(', ');
    else if (kind === 'linkscale') {
      const s = c.gravity_compensation.link_mass_scale;
      el.value = s && s.every((x) => x === s[0]) ? fmt(s[0]) : s ? 'mixed (see JSON)' : '1';
    } else if (kind === 'qrd' || kind === 'qrdaxis') {
      const r = angleAxisFromQuat(scenario.setpoint.q_rd, qrdAxis);
      qrdAxis = r.axis;
      el.value = kind === 'qrd' ? fmtAngle(r.angle) : r.axis.map(fmtAngle).join(', ');
    } else if (kind === 'ffmode') el.value = c.force_feedback ? c.force_feedback.mode : 'none';
    else if (kind === 'ffvec') {
      el.value = c.force_feedback ? c.force_feedback[el.dataset.key].map(fmt).join(', ') : '';
      el.disabled = !c.force_feedback;
    } else if (kind === 'pose-pos' || kind === 'pose-rpy') {
      const pose = poseAt(el.dataset.path);
      el.disabled = el.dataset.path.startsWith('/object/pose0') && !ik;
      if (!pose) el.value = ''; // the object's pose while q0 is given: fillDerived
      else if (kind === 'pose-pos') el.value = pose.position.map(fmt).join(', ');
      else el.value = rpyFromQuat(pose.orientation).map(fmtAngle).join(', ');
    } else if (kind === 'armvec') {
      const v = scenario.arms[Number(el.dataset.arm)][el.dataset.key];
      el.value = v ? v.map(fmt).join(', ') : '';
    } else if (kind === 'mode') {
      el.checked = el.value === (ik ? 'pose0' : 'q0');
    }
  }
  $('q0-fields').hidden = ik;
  $('pose0-note').textContent = ik
    ? "Both arms' q0 are solved by inverse kinematics so that each tool frame sits at its grasp of the object placed here."
    : 'The object starts where the given q0 put it (shown here; choose "set up from the object\'s pose" to move it).';
  for (const id of ['q-seed-0', 'q-seed-1']) $(id).closest('label').hidden = !ik;
  $('kd-note').textContent = kdNote;
  fillDerived();
  $('scenario-json').value = JSON.stringify(scenario, null, 2);
}

// The compiled scenario's object pose at t = 0 (shown while q0 is given).
function currentObjectPose() {
  if (!skeleton) return null;
  const p = skeleton.object_pose();
  return { position: [p[0], p[1], p[2]], orientation: { w: p[3], x: p[4], y: p[5], z: p[6] } };
}

// Applies one form field to the scenario; returns an error message or null.
function applyField(el) {
  const kind = el.dataset.kind;
  const c = scenario.controller;
  const v = el.value.trim();
  const num = Number(v);
  switch (kind) {
    case 'slider':
      setPtr(scenario, el.dataset.path, Number(el.value));
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
      return null;
    case 'num':
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      setPtr(scenario, el.dataset.path, num);
      return null;
    case 'vec3':
    case 'vec': {
      const xs = parseList(v);
      if (xs.some((x) => !Number.isFinite(x))) return 'give numbers separated by commas';
      if (kind === 'vec3' && xs.length !== 3) return `give 3 numbers, got ${xs.length}`;
      setPtr(scenario, el.dataset.path, xs);
      if (el.id === 'kd') kdNote = '';
      return null;
    }
    case 'linkscale': {
      if (v.startsWith('mixed')) return null;
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      const n = dofs();
      c.gravity_compensation.link_mass_scale = num === 1 ? null : Array(n[0] + n[1]).fill(num);
      return null;
    }
    case 'qrd': {
      // A new angle about the axis the field shows.
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      scenario.setpoint.q_rd = quatFromAngleAxis(num, angleAxisFromQuat(scenario.setpoint.q_rd, qrdAxis).axis);
      return null;
    }
    case 'qrdaxis': {
      // A new axis (any length but zero) for the angle the field shows.
      const xs = parseList(v);
      if (xs.length !== 3 || xs.some((x) => !Number.isFinite(x))) return `give 3 numbers, got ${xs.length}`;
      if (Math.hypot(...xs) < 1e-12) return 'the axis must not be zero';
      const n = Math.hypot(...xs);
      qrdAxis = xs.map((x) => x / n);
      scenario.setpoint.q_rd = quatFromAngleAxis(angleAxisFromQuat(scenario.setpoint.q_rd, qrdAxis).angle, qrdAxis);
      $('q_rd_axis').value = qrdAxis.map(fmtAngle).join(', ');
      return null;
    }
    case 'ffmode':
      if (v === 'none') c.force_feedback = null;
      else if (c.force_feedback) c.force_feedback.mode = v;
      else c.force_feedback = { kf: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5], h_int_d: [0, 0, 0, 0, 0, 0], mode: v };
      fillForm();
      return null;
    case 'ffvec': {
      if (!c.force_feedback) return null;
      const xs = parseList(v);
      if (xs.length !== 6 || xs.some((x) => !Number.isFinite(x))) return `give 6 numbers, got ${xs.length}`;
      c.force_feedback[el.dataset.key] = xs;
      return null;
    }
    case 'pose-pos':
    case 'pose-rpy': {
      const xs = parseList(v);
      if (xs.length !== 3 || xs.some((x) => !Number.isFinite(x))) return `give 3 numbers, got ${xs.length}`;
      const pose = poseAt(el.dataset.path);
      if (!pose) return null;
      if (kind === 'pose-pos') pose.position = xs;
      else pose.orientation = quatFromRpy(xs[0], xs[1], xs[2]);
      return null;
    }
    case 'armvec': {
      const arm = scenario.arms[Number(el.dataset.arm)];
      if (v === '' && el.dataset.key === 'q_seed') { delete arm.q_seed; return null; }
      const xs = parseList(v);
      if (xs.length === 0 || xs.some((x) => !Number.isFinite(x))) return 'give numbers separated by commas';
      arm[el.dataset.key] = xs;
      return null;
    }
    case 'mode':
      if (!el.checked) return null;
      if (el.value === 'pose0') useObjectPose();
      else {
        // Back to given angles: the solved configuration becomes q0.
        const q = skeleton && skeletonCurrent ? Array.from(skeleton.q0()) : null;
        const n = dofs();
        scenario.arms.forEach((a, i) => {
          if (q) a.q0 = i === 0 ? q.slice(0, n[0]) : q.slice(n[0], n[0] + n[1]);
          else if (!a.q0) a.q0 = a.q_seed ? a.q_seed.slice() : Array(n[i]).fill(0);
          delete a.q_seed;
        });
        delete scenario.object.pose0;
      }
      fillForm();
      return null;
    case 'robot': {
      const i = Number(el.dataset.arm);
      showUrdfError(i, '');
      if (v === 'urdf-file') {
        $(`urdf-chain-${i}`).hidden = false;
        if (!urdfDocs[i]) $(`urdf-source-${i}`).textContent = 'Choose a URDF file: the arm keeps its robot until a chain is picked.';
        // Opens the file dialog when the choice was the user's own gesture.
        if (navigator.userActivation && navigator.userActivation.isActive) $(`urdf-file-${i}`).click();
        else if (urdfDocs[i] && scenario.arms[i].model.urdf !== urdfDocs[i].text) applyUrdfChain(i);
        return 'unchanged';
      }
      if (v === 'custom' || v === 'dh' || v === modelKey(scenario.arms[i].model)) {
        $(`urdf-chain-${i}`).hidden = modelKey(scenario.arms[i].model) !== 'urdf-file';
        return 'unchanged';
      }
      const r = ROBOTS.find((x) => x.name === v);
      if (!r) return null;
      $(`urdf-chain-${i}`).hidden = true;
      setArmModel(i, r.name, r.n, false);
      fillForm();
      return null;
    }
    case 'baselink':
    case 'tiplink':
    case 'locked': {
      const i = Number(el.dataset.arm);
      const doc = urdfDocs[i];
      if (!doc) return null;
      if (kind === 'baselink') {
        doc.base = v;
        const below = descendants(doc, v);
        if (!below.includes(doc.tip)) doc.tip = defaultTip(doc, v, doc.locked);
        fillLinkSelects(i);
        if (!doc.tip) return `no link below ${v} ends a chain of 6 to 10 moving joints`;
      } else if (kind === 'tiplink') doc.tip = v;
      else {
        const parsed = parseLocked(el.value);
        if (parsed.error) return parsed.error;
        doc.locked = parsed.value;
      }
      applyUrdfChain(i);
      return 'unchanged';
    }
    default:
      return null;
  }
}

// Which form field shows the validator's message for a JSON pointer.
function fieldFor(pointer) {
  const arm = pointer.match(/^\/arms\/(\d)(\/.*)?$/);
  if (arm) {
    const i = arm[1];
    const rest = arm[2] || '';
    if (rest.startsWith('/model/urdf')) return $(`urdf-file-${i}`);
    if (rest.startsWith('/model/base_link')) return $(`base-link-${i}`);
    if (rest.startsWith('/model/tip_link')) return $(`tip-link-${i}`);
    if (rest.startsWith('/model/locked_joints')) return $(`locked-${i}`);
    if (rest.startsWith('/base/orientation')) return $(`base-rpy-${i}`);
    if (rest.startsWith('/base')) return $(`base-pos-${i}`);
    if (rest.startsWith('/tool/orientation')) return $(`tool-rpy-${i}`);
    if (rest.startsWith('/tool')) return $(`tool-pos-${i}`);
    if (rest.startsWith('/q0')) return scenario.object.pose0 ? $('mode-pose0') : $(`q0-${i}`);
    if (rest.startsWith('/q_seed')) return $(`q-seed-${i}`);
    return $(`robot-${i}`);
  }
  if (pointer.startsWith('/object/pose0/orientation')) return $('pose0-rpy');
  if (pointer.startsWith('/object/pose0')) return $('pose0-pos');
  let best = null;
  for (const el of formFields()) {
    const p = el.dataset.path;
    if (p && (pointer === p || pointer.startsWith(`${p}/`)) && (!best || p.length > best.dataset.path.length)) best = el;
  }
  if (best) return best;
  if (pointer.startsWith('/controller/force_feedback/kf')) return $('kf');
  if (pointer.startsWith('/controller/force_feedback/h_int_d')) return $('h_int_d');
  if (pointer.startsWith('/controller/gravity_compensation/link_mass_scale')) return $('link_mass_scale');
  if (pointer.startsWith('/setpoint/q_rd')) return $('q_rd_angle');
  return null;
}

// The form's messages (not the sweep panel's: it has its own, see sweepGrid).
function clearErrors() {
  document.querySelectorAll('.field-error').forEach((e) => { if (!e.closest('#sweep-panel')) e.remove(); });
  document.querySelectorAll('.invalid, [aria-invalid]').forEach((e) => { if (!e.closest('#sweep-panel')) unmarkInvalid(e); });
  $('errors').textContent = '';
}

function unmarkInvalid(el) {
  el.classList.remove('invalid');
  el.removeAttribute('aria-invalid');
  el.removeAttribute('aria-describedby');
}

// A message next to a field: the field is marked invalid, and the message is its
// description for assistive technology (aria-invalid, aria-describedby).
let fieldErrorCount = 0;
function showFieldError(el, message) {
  el.classList.add('invalid');
  const p = document.createElement('p');
  p.className = 'field-error';
  p.textContent = message;
  fieldErrorCount += 1;
  p.id = `field-error-${fieldErrorCount}`;
  el.setAttribute('aria-invalid', 'true');
  el.setAttribute('aria-describedby', [el.getAttribute('aria-describedby'), p.id].filter(Boolean).join(' '));
  // Errors about the object's pose belong to the whole set-up section.
  const anchor = el.id === 'pose0-pos' && message.includes('object.pose0') ? $('pose0-fields')
    : el.closest('.sigma') || el.closest('.modes') || el.closest('label') || el;
  if (anchor.id === 'pose0-fields') anchor.append(p); else anchor.after(p);
  // A message inside a closed "poses" box opens it.
  const box = anchor.closest('details');
  if (box) box.open = true;
}

// Validates the scenario with the same validator as the CLI and the server.
function check() {
  clearErrors();
  const text = JSON.stringify(scenario);
  const errors = JSON.parse(validate(text));
  const unplaced = [];
  for (const e of errors) {
    const el = fieldFor(e.field);
    if (el && !el.closest('[hidden]')) showFieldError(el, e.problem);
    else unplaced.push(`${e.field || '(scenario)'}: ${e.problem}`);
  }
  if (unplaced.length) $('errors').textContent = unplaced.join('\n');
  skeletonCurrent = false;
  if (errors.length === 0) {
    try {
      const s = new Skeleton(text);
      if (skeleton) skeleton.free();
      skeleton = s;
      skeletonCurrent = true;
    } catch (e) {
      $('errors').textContent = String(e && e.message ? e.message : e);
    }
  }
  const steps = Math.round(scenario.sim.duration / scenario.sim.dt);
  const tooLong = steps > LOCAL_MAX_STEPS;
  $('run-local').disabled = errors.length > 0 || tooLong || busy;
  $('run-sweep-local').disabled = errors.length > 0 || busy;
  $('run-server').disabled = errors.length > 0;
  $('run-local').title = tooLong ? `${steps} steps is more than a browser run should take (${LOCAL_MAX_STEPS}): run it on the server` : '';
  if (tooLong && errors.length === 0) setStatus(`This run has ${steps} steps (more than ${LOCAL_MAX_STEPS}, about a second in the browser): use "Run on server".`);
  return errors.length === 0;
}

// The URL carries the last valid scenario. A slider drag fires an input event per step
// and Safari allows 100 history.replaceState calls per 30 s (then it throws), so the URL
// is rewritten once the edits pause for this long (and at once when the page is left).
const URL_UPDATE_DELAY_MS = 300;
let urlTimer = null;
let pendingHash = null;
function flushUrl() {
  clearTimeout(urlTimer);
  urlTimer = null;
  if (pendingHash !== null) history.replaceState(null, '', pendingHash);
  pendingHash = null;
}
function scheduleUrl() {
  pendingHash = `#scenario=${encodeScenario(scenario)}`;
  clearTimeout(urlTimer);
  urlTimer = setTimeout(flushUrl, URL_UPDATE_DELAY_MS);
}

function onScenarioChanged() {
  const ok = check();
  if (ok) {
    scheduleUrl();
    $('scenario-json').value = JSON.stringify(scenario, null, 2);
    // Fields that show compiled values (the object's pose while q0 is given, the counts).
    fillDerived();
    drawInitial();
    showInitialConfiguration(JSON.parse(skeleton.arms()), 'this scenario');
  } else {
    $('q0-summary').replaceChildren();
  }
}

// Refreshes what the form shows from the compiled scenario without touching what the
// user is typing in.
function fillDerived() {
  const n = dofs();
  for (const i of [0, 1]) {
    $(`q0-count-${i}`).textContent = `${n[i]} values`;
    $(`seed-count-${i}`).textContent = String(n[i]);
  }
  $('kd-count').textContent = n[0] === n[1] ? `${n[0]} or ${n[0] + n[1]}` : `${n[0] + n[1]}: ${n[0]} for arm 1, then ${n[1]} for arm 2`;
  if (!scenario.object.pose0) {
    const pose = skeletonCurrent ? currentObjectPose() : null;
    if (pose) {
      $('pose0-pos').value = pose.position.map((x) => fmt(round6(x))).join(', ');
      $('pose0-rpy').value = rpyFromQuat(pose.orientation).map((a) => fmt(Number(a.toFixed(4)))).join(', ');
    }
  }
}

function loadScenario(s, description) {
  scenario = s;
  skeletonCurrent = false;
  armNotes[0] = armNotes[1] = '';
  kdNote = '';
  for (const i of [0, 1]) { showUrdfError(i, ''); $(`robot-${i}`).value = ''; }
  $('preset-description').textContent = description || scenario.description || '';
  fillForm();
  onScenarioChanged();
  fillForm();
}

// ---------- status, progress ----------
function setStatus(text) { $('status').textContent = text; }
function setProgress(f) { $('progress').value = Math.max(0, Math.min(1, f)); }

// ---------- results ----------
function showResult(text, source, extra, scenarioText) {
  lastResultText = text;
  const result = JSON.parse(text);
  window.coopsimResult = result;
  window.coopsimResultSource = source;
  if (view) view.free();
  view = new ResultView(text);
  const scrub = $('scrub');
  scrub.max = String(view.samples() - 1);
  scrub.value = scrub.max;
  drawPlots(null);
  if (resultSkeleton) resultSkeleton.free();
  try {
    resultSkeleton = new Skeleton(scenarioText);
  } catch (e) {
    resultSkeleton = null;
  }
  resultArms = result.arms && result.arms.length === 2 ? result.arms : null;
  fitView(resultSkeleton);
  scrubTo(view.samples() - 1, false);
  showSummary(result);
  showCaptions(result);
  if (resultArms) showInitialConfiguration(resultArms, `the ${source === 'local' ? 'browser' : 'server'} run`);
  $('download-json').disabled = false;
  $('download-csv').disabled = false;
  setProgress(1);
  setStatus(`${source === 'local' ? 'Browser' : 'Server'} run done: ${result.summary.steps} steps${extra ? `, ${extra}` : ''}. ${result.warnings.join(' ')}`);
  window.dispatchEvent(new CustomEvent('coopsim:result', { detail: { text, source, scenarioText } })); // for web/labs.js
}

// Canvases are drawn at their displayed size (CSS pixels), so that the plot's text
// keeps a readable size on a phone instead of being scaled down with the picture.
function fitCanvas(c) {
  if (!c.dataset.aspect) c.dataset.aspect = String(c.height / c.width);
  const w = Math.max(280, Math.round(c.clientWidth || c.width));
  const h = Math.round(w * Number(c.dataset.aspect) * (w < 500 ? 1.3 : 1));
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  return c;
}

function drawPlots(cursor) {
  if (!view) return;
  for (const [id, kind] of [['plot-abs', 'abs-errors'], ['plot-rel', 'rel-errors'], ['plot-hint', 'internal-forces'], ['plot-lyapunov', 'lyapunov']]) {
    view.draw(fitCanvas($(id)), kind, cursor);
  }
}

// Each plot's text alternative (its caption): what it shows and the final values.
function showCaptions(r) {
  const s = r.series;
  if (!s || s.length === 0) return;
  const last = s[s.length - 1];
  const f = r.summary.final;
  const e = (x) => x.toExponential(3);
  const span = `t = ${fmt(s[0].t)} to ${fmt(last.t)} s, ${s.length} samples`;
  const peak = (key) => Math.max(...s.map((x) => x[key]));
  $('plot-abs-caption').textContent = `Absolute errors against time (${span}): position error |p_ad − p_a| `
    + `${e(last.abs_pos_err_norm)} m at the end (largest ${e(peak('abs_pos_err_norm'))} m), orientation error angle ${e(last.abs_ori_err_angle)} rad at the end (largest ${e(peak('abs_ori_err_angle'))} rad).`;
  $('plot-rel-caption').textContent = `Relative errors against time (${span}): position error |p_rd − p_r| `
    + `${e(last.rel_pos_err_norm)} m at the end (largest ${e(peak('rel_pos_err_norm'))} m), orientation error angle ${e(last.rel_ori_err_angle)} rad at the end (largest ${e(peak('rel_ori_err_angle'))} rad).`;
  const p = r.summary.prediction;
  const vec = (v) => `(${v.map((x) => x.toPrecision(4)).join(', ')})`;
  $('plot-hint-caption').textContent = `Internal forces and moments against time (${span}): at the end f_int = ${vec(f.h_int.slice(0, 3))} N, `
    + `μ_int = ${vec(f.h_int.slice(3))} N m${p ? `; predicted (${p.method.replace(/_/g, ' ')}) f_int = ${vec(p.h_int.slice(0, 3))} N, μ_int = ${vec(p.h_int.slice(3))} N m` : ''}.`;
  $('plot-lyapunov-caption').textContent = `The Lyapunov function V against time (${span}): from ${e(s[0].lyapunov)} J to ${e(last.lyapunov)} J at the end.`;
}

const escapeHtml = (t) => String(t).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));

function showSummary(r) {
  const f = r.summary.final;
  const p = r.summary.prediction;
  const rows = [['', 'f_x', 'f_y', 'f_z', 'μ_x', 'μ_y', 'μ_z']];
  rows.push(['h_int final [N, N m]', ...f.h_int]);
  if (p) rows.push([`h_int predicted (${p.method.replace(/_/g, ' ')})`, ...p.h_int]);
  const norm = (v) => Math.hypot(...v);
  let html = rows.map((row, i) => `<tr>${row.map((c) => (i === 0 ? `<th>${c}</th>` : `<td>${typeof c === 'number' ? c.toPrecision(5) : c}</td>`)).join('')}</tr>`).join('');
  html += `<tr><td>|abs pos err| [m]</td><td colspan="2">${norm(f.abs_pos_err).toExponential(3)}</td><td>abs ori [rad]</td><td colspan="3">${f.abs_ori_err_angle.toExponential(3)}</td></tr>`;
  html += `<tr><td>|rel pos err| [m]</td><td colspan="2">${norm(f.rel_pos_err).toExponential(3)}</td><td>rel ori [rad]</td><td colspan="3">${f.rel_ori_err_angle.toExponential(3)}</td></tr>`;
  $('summary').innerHTML = html;
}

// Each arm's initial configuration (given, or solved by inverse kinematics) with its
// joint names: `arms` is a result's `arms` (or Skeleton.arms()).
function showInitialConfiguration(arms, what) {
  const source = (a) => (a.q0_source === 'inverse_kinematics' ? 'solved by inverse kinematics' : 'given');
  const tables = arms.map((a, i) => {
    const rows = a.q0.map((q0, k) => {
      const q = Math.abs(q0) < 5e-6 ? 0 : q0;
      const value = a.joint_types[k] === 'prismatic' ? `${q.toFixed(5)} m` : `${q.toFixed(5)} rad (${(q / DEG).toFixed(2)}°)`;
      return `<tr><td>${k + 1}</td><td class="joint-name">${escapeHtml(a.joint_names[k])}</td><td class="value">${value}</td></tr>`;
    }).join('');
    return `<table><caption>arm ${i + 1}: ${escapeHtml(a.model)}, ${a.n} joints, ${source(a)}</caption><tr><th>#</th><th>joint</th><th>q<sub>0</sub></th></tr>${rows}</table>`;
  });
  $('q0-summary').innerHTML = `<h2>Initial configuration q<sub>0</sub> of ${escapeHtml(what)}</h2><div class="q0-tables">${tables.join('')}</div>`;
}

// ---------- 3D view (orthographic projection, drag to rotate) ----------
let azimuth = -0.6;
let elevation = 0.35;
// What the view is fitted to: a sphere around the arms and the object at t = 0.
let fit = { c: [0, 0, 0.4], r: 1.1 };

function fitView(sk) {
  if (!sk) return;
  const n = Array.from(sk.dofs());
  const pts = Array.from(sk.points(sk.q0()));
  const o = sk.object_pose();
  const all = [];
  for (let k = 0; k < pts.length; k += 3) all.push(pts.slice(k, k + 3));
  all.push([o[0], o[1], o[2]]);
  // Bases on the floor: include their projection so that the grid is in the picture.
  for (let arm = 0, off = 0; arm < 2; off += 3 * (n[arm] + 2), arm++) all.push([pts[off], pts[off + 1], 0]);
  const lo = [0, 1, 2].map((d) => Math.min(...all.map((p) => p[d])));
  const hi = [0, 1, 2].map((d) => Math.max(...all.map((p) => p[d])));
  const c = lo.map((l, d) => (l + hi[d]) / 2);
  const r = Math.max(0.3, ...all.map((p) => Math.hypot(p[0] - c[0], p[1] - c[1], p[2] - c[2])));
  fit = { c, r: r * 1.15 };
}

function project(p, w, h, scale) {
  const x = p[0] - fit.c[0], y = p[1] - fit.c[1], z = p[2] - fit.c[2];
  const ca = Math.cos(azimuth), sa = Math.sin(azimuth), ce = Math.cos(elevation), se = Math.sin(elevation);
  const xr = ca * x - sa * y;
  const yr = sa * x + ca * y;
  return [w / 2 + scale * xr, h / 2 - scale * (ce * z - se * yr)];
}

function niceStep(x) {
  const e = 10 ** Math.floor(Math.log10(x));
  const m = x / e;
  return (m < 2 ? 1 : m < 5 ? 2 : 5) * e;
}

// Draws both arms at q (n_1 + n_2): each a polyline through its base, every body frame
// origin and its tool origin; small RGB axes for the tool frames; the object's box.
function drawView(sk, q, object) {
  const c = $('view3d');
  c.width = c.clientWidth || 640;
  c.height = Math.round(c.width * 0.5);
  const g = c.getContext('2d');
  g.fillStyle = '#fff';
  g.fillRect(0, 0, c.width, c.height);
  if (!sk) return;
  const scale = (0.6 * Math.min(c.width, c.height)) / fit.r;
  const P = (p) => project(p, c.width, c.height, scale);
  const line = (a, b) => { const [x0, y0] = P(a), [x1, y1] = P(b); g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); };
  // Floor grid (z = 0) under the scene.
  const step = niceStep(fit.r / 3);
  const half = Math.ceil(fit.r / step) * step;
  const gx = Math.round(fit.c[0] / step) * step, gy = Math.round(fit.c[1] / step) * step;
  g.strokeStyle = '#e3e3e3';
  g.lineWidth = 1;
  for (let t = -half; t <= half + 1e-9; t += step) {
    line([gx + t, gy - half, 0], [gx + t, gy + half, 0]);
    line([gx - half, gy + t, 0], [gx + half, gy + t, 0]);
  }
  const n = Array.from(sk.dofs());
  const qv = new Float64Array(q);
  const pts = sk.points(qv);
  const tools = sk.tools(qv);
  const colors = ['#1f77b4', '#d62728'];
  g.lineCap = 'round';
  g.lineJoin = 'round';
  for (let arm = 0, off = 0; arm < 2; off += 3 * (n[arm] + 2), arm++) {
    const pt = (k) => [pts[off + 3 * k], pts[off + 3 * k + 1], pts[off + 3 * k + 2]];
    g.strokeStyle = colors[arm];
    g.lineWidth = 5;
    g.beginPath();
    for (let k = 0; k < n[arm] + 2; k++) {
      const [x, y] = P(pt(k));
      if (k === 0) g.moveTo(x, y); else g.lineTo(x, y);
    }
    g.stroke();
    // Joints (body frame origins) as dots, the base as a square.
    g.fillStyle = '#333';
    for (let k = 1; k <= n[arm]; k++) {
      const [x, y] = P(pt(k));
      g.beginPath(); g.arc(x, y, 2.5, 0, 2 * Math.PI); g.fill();
    }
    const [bx, by] = P(pt(0));
    g.fillStyle = colors[arm];
    g.fillRect(bx - 6, by - 4, 12, 8);
  }
  // Tool frames: x red, y green, z blue.
  const axis = Math.max(0.04, 0.12 * fit.r);
  g.lineWidth = 2;
  for (let arm = 0; arm < 2; arm++) {
    const t = tools.slice(12 * arm, 12 * arm + 12);
    const o = [t[0], t[1], t[2]];
    ['#e41a1c', '#2ca02c', '#1f3fff'].forEach((col, k) => {
      g.strokeStyle = col;
      line(o, [o[0] + axis * t[3 + 3 * k], o[1] + axis * t[4 + 3 * k], o[2] + axis * t[5 + 3 * k]]);
    });
  }
  if (object) {
    const he = sk.object_half_extents();
    const corners = [];
    for (const sx of [-1, 1]) for (const sy of [-1, 1]) for (const sz of [-1, 1]) {
      const r = quatRotate(object.q, [sx * he[0], sy * he[1], sz * he[2]]);
      corners.push(P([object.p[0] + r[0], object.p[1] + r[1], object.p[2] + r[2]]));
    }
    g.strokeStyle = '#333';
    g.lineWidth = 1.5;
    for (let a = 0; a < 8; a++) for (let b = a + 1; b < 8; b++) {
      const d = (a ^ b);
      if (d === 1 || d === 2 || d === 4) {
        g.beginPath(); g.moveTo(...corners[a]); g.lineTo(...corners[b]); g.stroke();
      }
    }
  }
  // Legend.
  const names = (sk === resultSkeleton && resultArms ? resultArms : JSON.parse(sk.arms())).map((a) => a.model);
  g.font = '12px system-ui, sans-serif';
  g.textBaseline = 'top';
  names.forEach((name, arm) => {
    g.fillStyle = colors[arm];
    g.fillRect(8, 8 + 16 * arm, 14, 4);
    g.fillStyle = '#333';
    g.fillText(`arm ${arm + 1}: ${name} (${n[arm]} joints)`, 28, 3 + 16 * arm);
  });
  g.fillText('tool axes', 8, 40);
  ['x', 'y', 'z'].forEach((a, k) => { g.fillStyle = ['#e41a1c', '#2ca02c', '#1f3fff'][k]; g.fillText(a, 66 + 12 * k, 40); });
}

// The edited scenario at t = 0.
function drawInitial() {
  if (!skeleton) { drawView(null); return; }
  if (skeletonCurrent) fitView(skeleton);
  const o = skeleton.object_pose();
  drawView(skeleton, Array.from(skeleton.q0()), { p: [o[0], o[1], o[2]], q: [o[3], o[4], o[5], o[6]] });
  viewShowsResult = false;
}
let viewShowsResult = false;

function scrubTo(i, redrawPlots = true) {
  if (!view) return;
  const s = view.state(i);
  const t = view.time(i);
  $('scrub-time').textContent = `t = ${t.toFixed(2)} s`;
  const sk = resultSkeleton;
  if (sk) {
    const n = Array.from(sk.dofs());
    const N = n[0] + n[1];
    if (s.length === N + 7) {
      if (!viewShowsResult) fitView(sk);
      drawView(sk, Array.from(s.slice(0, N)), { p: Array.from(s.slice(N, N + 3)), q: Array.from(s.slice(N + 3, N + 7)) });
      viewShowsResult = true;
    }
  }
  if (redrawPlots) drawPlots(t);
}

function redrawView() {
  if (viewShowsResult && view) scrubTo(Number($('scrub').value), false); else drawInitial();
}

function enableViewRotation() {
  const c = $('view3d');
  let drag = null;
  c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY, azimuth, elevation]; c.setPointerCapture(e.pointerId); });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    azimuth = drag[2] + (e.clientX - drag[0]) * 0.01;
    elevation = Math.max(-1.2, Math.min(1.2, drag[3] + (e.clientY - drag[1]) * 0.01));
    redrawView();
  });
  c.addEventListener('pointerup', () => { drag = null; });
}

// ---------- runs ----------
// The worker is started at page load and warmed with a short run, so that the first
// real run already uses the engine's optimised code (the first call runs about 1.6x
// slower while it tiers up).
function ensureWorker() {
  if (worker) return worker;
  worker = new Worker('worker.js', { type: 'module' });
  worker.onmessage = onWorkerMessage;
  worker.onerror = (e) => { stopWorker(); setStatus(`Browser run failed: ${e.message}`); };
  const warm = structuredClone(PRESETS[0].scenario);
  warm.sim.duration = warm.sim.record_dt * 20;
  worker.postMessage({ id: 'warm-up', scenario: JSON.stringify(warm) });
  return worker;
}

function stopWorker() {
  if (worker) worker.terminate();
  worker = null;
  busy = false;
  runIsSweep = false;
  $('cancel').disabled = true;
  check();
}

let runStarted = 0;
function onWorkerMessage(e) {
  const m = e.data;
  if (m.id !== runId) return; // the warm-up, or a cancelled run
  if (m.progress) {
    setProgress(m.progress[0] / m.progress[1]);
    return;
  }
  busy = false;
  $('cancel').disabled = true;
  check();
  if (runIsSweep) {
    runIsSweep = false;
    if (m.sweepResult) {
      showSweep(JSON.parse(m.sweepResult), `Browser sweep done in ${(m.wallMs / 1000).toFixed(2)} s`);
    } else {
      // A fresh worker for what follows (an error may have been a trap in the module).
      stopWorker();
      showSweepProblems(sweepError(m.error), 'Browser sweep failed');
    }
    return;
  }
  if (m.result) {
    showResult(m.result, 'local', `${(m.wallMs / 1000).toFixed(2)} s of simulation`, runScenarioText);
    window.coopsimTiming = { simulateMs: m.wallMs, totalMs: performance.now() - runStarted };
  } else if (m.error) {
    setStatus(`Browser run failed: ${m.error}`);
  }
}

function runLocal() {
  if (!check()) return;
  runId += 1;
  busy = true;
  $('run-local').disabled = true;
  $('cancel').disabled = false;
  setProgress(0);
  setStatus('Running in the browser…');
  runStarted = performance.now();
  runScenarioText = JSON.stringify(scenario);
  ensureWorker().postMessage({ id: runId, scenario: runScenarioText });
}

function cancelLocal() {
  runId += 1;
  stopWorker();
  ensureWorker();
  setProgress(0);
  setStatus('Cancelled.');
}

async function problemText(r) {
  return (await problemError(r)).message;
}

// A problem document as an Error whose `problems` are its [{field, problem}].
async function problemError(r) {
  let p = null;
  try { p = await r.json(); } catch (e) { p = null; }
  if (p && p.errors && p.errors.length) return Object.assign(new Error(p.errors.map((e) => `${e.field}: ${e.problem}`).join('\n')), { problems: p.errors });
  return new Error((p && (p.detail || p.title)) || `HTTP ${r.status}`);
}

// Submits a job and follows it over SSE; resolves with the finished job.
async function submitAndFollow(body) {
  let r;
  try {
    r = await fetch('v1/jobs', { method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify(body) });
  } catch (e) {
    throw new Error('no coopsim server answers here (serve the page with `coopsim serve` to run on the server)');
  }
  if (r.status !== 202) throw await problemError(r);
  const job = await r.json();
  setStatus(`Job ${job.id} queued on the server…`);
  return followJob(job.id);
}

// Following a job's event stream. After a dropped connection the browser reconnects by
// itself (readyState CONNECTING); after an HTTP error or a wrong content type it closes
// the stream (CLOSED), and the page opens a new one, waiting longer each time. A job's
// stream starts with its current state (its progress, or its final status when it has
// ended), so nothing is lost in between. Without a connection for SSE_GIVE_UP_MS the page
// stops following and says so (the job itself goes on on the server).
const SSE_RETRY_FIRST_MS = 500;
const SSE_RETRY_MAX_MS = 4000;
// Long enough for a server restart, short enough that a user is not left waiting.
const SSE_GIVE_UP_MS = 20000;

function followJob(id) {
  return new Promise((resolve, reject) => {
    let es = null;
    let retryMs = SSE_RETRY_FIRST_MS;
    let retryTimer = null;
    let giveUpTimer = null;
    let done = false;
    const stop = () => {
      done = true;
      clearTimeout(retryTimer);
      clearTimeout(giveUpTimer);
      if (es) es.close();
    };
    const giveUp = () => {
      stop();
      reject(new Error(`lost the event stream of job ${id}: no connection for ${SSE_GIVE_UP_MS / 1000} s. `
        + `The job may still be running on the server: its status is at v1/jobs/${id}`));
    };
    const connect = () => {
      retryTimer = null;
      es = new EventSource(`v1/jobs/${id}/events`);
      es.onopen = () => {
        retryMs = SSE_RETRY_FIRST_MS;
        clearTimeout(giveUpTimer);
        giveUpTimer = null;
      };
      es.addEventListener('progress', (e) => {
        const p = JSON.parse(e.data);
        setProgress(p.fraction);
        setStatus(`Job ${id} running on the server: ${(100 * p.fraction).toFixed(0)} %`);
      });
      es.addEventListener('status', (e) => {
        stop();
        const j = JSON.parse(e.data);
        if (j.status === 'succeeded') resolve(j);
        else reject(new Error(`job ${j.id} ${j.status}${j.error ? `: ${j.error.message}` : ''}`));
      });
      es.onerror = () => {
        if (done) return;
        if (giveUpTimer === null) giveUpTimer = setTimeout(giveUp, SSE_GIVE_UP_MS);
        setStatus(`Job ${id}: the event stream was interrupted, reconnecting…`);
        if (es.readyState === EventSource.CLOSED && retryTimer === null) {
          retryTimer = setTimeout(connect, retryMs);
          retryMs = Math.min(2 * retryMs, SSE_RETRY_MAX_MS);
        }
      };
    };
    connect();
  });
}

async function runServer() {
  if (!check()) return;
  $('run-server').disabled = true;
  setProgress(0);
  const text = JSON.stringify(scenario);
  try {
    const job = await submitAndFollow({ scenario: JSON.parse(text), label: 'browser' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    showResult(await r.text(), 'server', `job ${job.id}`, text);
  } catch (e) {
    setStatus(`Server run failed: ${e.message}`);
  } finally {
    check();
  }
}

// A sweep's values: decimal numbers separated by commas or spaces. An empty entry (two
// commas in a row), a word or a number out of range is refused with its position.
const DECIMAL = /^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$/;
function parseSweepValues(text) {
  const t = text.trim();
  if (t === '') return { error: 'give at least one value (numbers separated by commas)' };
  const parts = t.split(/\s*[,;]\s*|\s+/);
  const values = [];
  for (const [k, part] of parts.entries()) {
    if (part === '') return { error: `value ${k + 1} is empty (two commas in a row, or a comma at an end)` };
    const x = Number(part);
    if (!DECIMAL.test(part) || !Number.isFinite(x)) return { error: `value ${k + 1}, "${part}", is not a number` };
    values.push(x);
  }
  return { values };
}

// The sweep's axes from its panel, each field's problem shown at the field; null when
// one is wrong.
function sweepGrid() {
  clearSweepErrors();
  const axes = [];
  let ok = true;
  for (const [pathId, valuesId, optional] of [['sweep-path', 'sweep-values', false], ['sweep-path-2', 'sweep-values-2', true]]) {
    const path = $(pathId).value.trim();
    const text = $(valuesId).value;
    if (optional && path === '' && text.trim() === '') continue;
    if (!path.startsWith('/')) {
      showFieldError($(pathId), path === '' ? 'give the parameter as a JSON pointer, e.g. /controller/sigma/0' : `"${path}" is not a JSON pointer: it starts with /`);
      ok = false;
    } else if (axes.some((a) => a.path === path)) {
      showFieldError($(pathId), `${path} is already the first parameter`);
      ok = false;
    }
    const parsed = parseSweepValues(text);
    if (parsed.error) { showFieldError($(valuesId), parsed.error); ok = false; }
    axes.push({ path, values: parsed.values });
  }
  return ok ? axes : null;
}

function clearFieldError(el) {
  for (const id of (el.getAttribute('aria-describedby') || '').split(' ')) if (id.startsWith('field-error-')) $(id)?.remove();
  unmarkInvalid(el);
}

function clearSweepErrors() {
  document.querySelectorAll('#sweep-panel .field-error').forEach((e) => e.remove());
  document.querySelectorAll('#sweep-panel [aria-invalid]').forEach(unmarkInvalid);
}

// The sweep's plot against the parameter picked under "plot against", and its caption:
// the plotted points as text.
function drawSweep() {
  const r = window.coopsimSweep;
  if (!r) return;
  const against = $('sweep-against');
  const parameter = Math.min(Number(against.value) || 0, r.parameters.length - 1);
  const quantity = $('sweep-quantity').value;
  draw_sweep_plot(fitCanvas($('plot-sweep')), JSON.stringify(r), parameter, quantity);
  const value = (summary) => {
    const m = quantity.match(/^h_int_(\d)$/);
    return m ? summary.h_int[Number(m[1])] : summary[quantity];
  };
  const rows = r.rows.filter((row) => row.summary).sort((a, b) => a.values[parameter] - b.values[parameter]);
  const points = rows.map((row) => [row.values[parameter], value(row.summary)]);
  const failed = r.rows.length - points.length;
  window.coopsimSweepPlot = { parameter, path: r.parameters[parameter], quantity, points };
  // Each point with the other parameters' values, so that the text tells the runs apart.
  const others = (row) => r.parameters.map((p, k) => (k === parameter ? null : `${p} = ${fmt(row.values[k])}`)).filter(Boolean).join(', ');
  $('plot-sweep-caption').textContent = `${quantity} against ${r.parameters[parameter]} (${points.length} runs${failed ? `, ${failed} failed` : ''}): `
    + rows.map((row, k) => `${fmt(points[k][0])}${r.parameters.length > 1 ? ` (${others(row)})` : ''} → ${points[k][1].toPrecision(4)}`).join('; ');
}

// The "plot against" picker lists the sweep's parameters.
function fillSweepAgainst(parameters) {
  const sel = $('sweep-against');
  const keep = Number(sel.value) || 0;
  sel.replaceChildren(...parameters.map((p, k) => { const o = document.createElement('option'); o.value = String(k); o.textContent = p; return o; }));
  sel.value = String(Math.min(keep, parameters.length - 1));
}

// A finished sweep's table: plotted, with `what` and its counts in the status line.
function showSweep(table, what) {
  window.coopsimSweep = table;
  fillSweepAgainst(table.parameters);
  drawSweep();
  setStatus(`${what}: ${table.succeeded} of ${table.runs} runs succeeded.`);
}

// The objections to a sweep (the server's problem document, or the browser's) go to the
// fields of the grid axis they name; the status line says `what` and why.
function showSweepProblems(e, what) {
  for (const p of e.problems || []) {
    const m = p.field.match(/^\/sweep\/grid\/([01])\/(path|values)/);
    if (m) showFieldError($(`sweep-${m[2]}${m[1] === '1' ? '-2' : ''}`), p.problem);
  }
  setStatus(`${what}: ${e.message}`);
}

// A browser sweep's error (the wasm binding's message; `{"problems": [...]}` for a sweep
// that does not plan) as an Error with its `problems`.
function sweepError(message) {
  try {
    const problems = JSON.parse(message).problems;
    if (Array.isArray(problems)) {
      const err = new Error(problems.map((p) => `${p.field}: ${p.problem}`).join('; '));
      err.problems = problems;
      return err;
    }
  } catch { /* a plain message */ }
  return new Error(message);
}

async function runSweep() {
  if (!check()) return;
  const grid = sweepGrid();
  if (!grid) { setStatus('The sweep is not submitted: see the messages at its fields.'); return; }
  $('run-sweep').disabled = true;
  try {
    const job = await submitAndFollow({ sweep: { base: { scenario }, grid }, label: 'browser sweep' });
    const r = await fetch(`v1/jobs/${job.id}/result`);
    if (!r.ok) throw new Error(await problemText(r));
    showSweep(JSON.parse(await r.text()), `Sweep job ${job.id} done`);
  } catch (e) {
    showSweepProblems(e, 'Sweep failed');
  } finally {
    $('run-sweep').disabled = false;
  }
}

// A small sweep runs in the browser's worker, in SIMD batches, with the same table as
// the server's; a larger one is left to the server.
function runSweepLocal() {
  if (!check() || busy) return;
  const grid = sweepGrid();
  if (!grid) { setStatus('The sweep is not run: see the messages at its fields.'); return; }
  const runs = grid.reduce((n, a) => n * a.values.length, 1);
  // At most the longest duration over the smallest step, when an axis sweeps them.
  const axis = (path, fallback, pick) => {
    const a = grid.find((g) => g.path === path);
    return a ? pick(...a.values) : fallback;
  };
  const duration = axis('/sim/duration', scenario.sim.duration, Math.max);
  const dt = axis('/sim/dt', scenario.sim.dt, Math.min);
  const steps = runs * Math.round(duration / dt);
  // (A step of zero or less is left to the planner, which names its field.)
  if (runs > LOCAL_MAX_SWEEP_RUNS || (dt > 0 && steps > LOCAL_MAX_SWEEP_STEPS)) {
    setStatus(`This sweep has ${runs} runs and ${steps} steps in all (more than ${LOCAL_MAX_SWEEP_RUNS} runs or ${LOCAL_MAX_SWEEP_STEPS} steps, a few seconds in the browser): use "Run sweep on server".`);
    return;
  }
  runId += 1;
  busy = true;
  runIsSweep = true;
  $('run-local').disabled = true;
  $('run-sweep-local').disabled = true;
  $('cancel').disabled = false;
  setProgress(0);
  setStatus(`Running ${runs} runs in the browser…`);
  const sweep = JSON.stringify({ sweep: { base: { scenario }, grid } });
  ensureWorker().postMessage({ id: runId, sweep, maxRuns: LOCAL_MAX_SWEEP_RUNS });
}

// ---------- downloads ----------
function download(name, type, text) {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([text], { type }));
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// The series as CSV: joint columns q1..qN and tau1..tauN (N = n_1 + n_2, arm 1 first).
function seriesCsv(r) {
  const axes = ['fx', 'fy', 'fz', 'mx', 'my', 'mz'];
  const N = r.arms && r.arms.length === 2 ? r.arms[0].n + r.arms[1].n : (r.series[0] ? r.series[0].q.length : 0);
  const head = ['t', ...Array.from({ length: N }, (_, i) => `q${i + 1}`), ...axes.map((a) => `h_int_${a}`), ...axes.map((a) => `h_ext_${a}`),
    'abs_pos_err_norm', 'abs_ori_err_angle', 'rel_pos_err_norm', 'rel_ori_err_angle', 'lyapunov', 'drift_position', 'drift_orientation',
    ...Array.from({ length: N }, (_, i) => `tau${i + 1}`)];
  const lines = [head.join(',')];
  for (const s of r.series) {
    lines.push([s.t, ...s.q, ...s.h_int, ...s.h_ext, s.abs_pos_err_norm, s.abs_ori_err_angle, s.rel_pos_err_norm, s.rel_ori_err_angle,
      s.lyapunov, s.constraint_drift.position, s.constraint_drift.orientation, ...s.tau].join(','));
  }
  return `${lines.join('\n')}\n`;
}

// ---------- start ----------
function onFieldEvent(el) {
  const err = applyField(el);
  if (err === 'unchanged') return;
  if (err) { clearErrors(); showFieldError(el, err); return; }
  skeletonCurrent = false;
  onScenarioChanged();
  if (['robot', 'mode'].includes(el.dataset.kind)) fillForm();
}

async function main() {
  await init();
  PRESETS = JSON.parse(presets());
  ROBOTS = JSON.parse(robots());
  const sel = $('preset');
  for (const p of PRESETS) {
    const o = document.createElement('option');
    o.value = p.name;
    o.textContent = `${p.name}: ${p.title}`;
    sel.appendChild(o);
  }
  buildSigmaSliders();
  for (const el of formFields()) {
    el.addEventListener(el.dataset.kind === 'slider' ? 'input' : 'change', () => onFieldEvent(el));
  }
  for (const i of [0, 1]) $(`urdf-file-${i}`).addEventListener('change', () => { onUrdfFile(i).catch((e) => showUrdfError(i, `The file cannot be read: ${e.message}`)); });
  sel.addEventListener('change', () => {
    const p = PRESETS.find((x) => x.name === sel.value);
    loadScenario(structuredClone(p.scenario), p.description);
  });
  $('apply-json').addEventListener('click', () => {
    clearErrors();
    let s;
    try {
      s = JSON.parse($('scenario-json').value);
    } catch (e) {
      $('errors').textContent = `The JSON does not parse: ${e.message}`;
      return;
    }
    // The edited JSON replaces the scenario only when it is valid; otherwise its errors
    // are listed under the editor and the form keeps the last valid scenario.
    const errors = JSON.parse(validate(JSON.stringify(s)));
    if (errors.length) {
      $('errors').textContent = errors.map((e) => `${e.field || '(scenario)'}: ${e.problem}`).join('\n');
      return;
    }
    loadScenario(s, $('preset-description').textContent);
  });
  $('run-local').addEventListener('click', runLocal);
  $('cancel').addEventListener('click', cancelLocal);
  $('run-server').addEventListener('click', runServer);
  $('run-sweep').addEventListener('click', runSweep);
  $('run-sweep-local').addEventListener('click', runSweepLocal);
  $('sweep-quantity').addEventListener('change', drawSweep);
  $('sweep-against').addEventListener('change', drawSweep);
  // The sweep's fields are checked when it is submitted; typing in a field takes its message
  // away (checking on "change" would move the button under a click that blurs the field).
  for (const id of ['sweep-path', 'sweep-values', 'sweep-path-2', 'sweep-values-2']) $(id).addEventListener('input', () => clearFieldError($(id)));
  $('scrub').addEventListener('input', () => scrubTo(Number($('scrub').value)));
  $('play').addEventListener('click', () => {
    if (!view) return;
    playing = !playing;
    $('play').textContent = playing ? '⏸' : '▶';
    $('play').setAttribute('aria-label', playing ? 'pause the motion' : 'play the motion');
    const n = view.samples();
    if (Number($('scrub').value) >= n - 1) $('scrub').value = '0';
    const tick = () => {
      if (!playing || !view) return;
      const i = Math.min(n - 1, Number($('scrub').value) + Math.max(1, Math.round(n / 240)));
      $('scrub').value = String(i);
      scrubTo(i, i === n - 1);
      if (i < n - 1) requestAnimationFrame(tick);
      else { playing = false; $('play').textContent = '▶'; $('play').setAttribute('aria-label', 'play the motion'); }
    };
    requestAnimationFrame(tick);
  });
  $('download-json').addEventListener('click', () => download('coopsim-result.json', 'application/json', lastResultText));
  $('download-csv').addEventListener('click', () => download('coopsim-series.csv', 'text/csv', seriesCsv(window.coopsimResult)));
  $('share').addEventListener('click', async () => {
    const url = `${location.origin}${location.pathname}#scenario=${encodeScenario(scenario)}`;
    try { await navigator.clipboard.writeText(url); setStatus('Link copied.'); } catch (e) { setStatus(url); }
  });
  enableViewRotation();
  window.addEventListener('pagehide', flushUrl);
  let resizeTimer = null;
  window.addEventListener('resize', () => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(() => { if (viewShowsResult && view) scrubTo(Number($('scrub').value)); else drawInitial(); }, 150);
  });

  const m = location.hash.match(/^#scenario=(.+)$/);
  let loaded = false;
  if (m) {
    try {
      const s = decodeScenario(m[1]);
      const match = PRESETS.find((p) => p.name === s.name);
      if (match) sel.value = match.name;
      loadScenario(s, match ? match.description : s.description);
      loaded = true;
    } catch (e) {
      setStatus(`The link's scenario does not decode (${e.message}); showing a preset.`);
    }
  }
  if (!loaded) {
    sel.value = PRESETS.some((p) => p.name === 'inconsistent_pd') ? 'inconsistent_pd' : PRESETS[0].name;
    const p = PRESETS.find((x) => x.name === sel.value);
    loadScenario(structuredClone(p.scenario), p.description);
  }
  ensureWorker();
  // The Labs view's hook (web/labs.js): load a scenario into the simulator.
  window.coopsimLoadScenario = (s, description) => {
    if (PRESETS.some((p) => p.name === s.name)) sel.value = s.name;
    loadScenario(structuredClone(s), description);
  };
  window.coopsimReady = true;
  window.dispatchEvent(new Event('coopsim:ready'));
}

main().catch((e) => { setStatus(`The page failed to start: ${e.message}`); console.error(e); });
