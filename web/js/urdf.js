// URDF documents of the arms: their link trees, a default chain, the locked joints' text,
// and the URDF panel of each arm (base and tip pickers, the document's summary).
import { inspect_urdf } from '../pkg/coopsim_sim.js';
import { $ } from './dom.js';
import { state } from './state.js';
import { fmt } from './format.js';

// The link tree of a document: children of each link, and depth-first order.
export function linkTree(info) {
  const children = new Map(info.links.map((l) => [l.name, []]));
  for (const l of info.links) if (l.parent != null && children.has(l.parent)) children.get(l.parent).push(l.name);
  const order = [];
  const walk = (name, depth) => { order.push([name, depth]); for (const c of children.get(name)) walk(c, depth + 1); };
  for (const r of info.roots) walk(r, 0);
  return { children, order };
}

export function descendants(doc, base) {
  const out = [];
  const walk = (name) => { for (const c of doc.tree.children.get(name) || []) { out.push(c); walk(c); } };
  walk(base);
  return out;
}

// Joints on the path base -> tip (undefined when tip is not below base).
export function pathJoints(doc, base, tip) {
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
export function defaultTip(doc, base, locked) {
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

export function parseLocked(text) {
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
export const formatLocked = (l) => (l ? Object.entries(l).map(([k, v]) => `${k}=${fmt(v)}`).join(', ') : '');

export function urdfErrorText(info) {
  const at = info.line != null && !info.error.includes(`line ${info.line}`) ? `line ${info.line}, column ${info.column}: ` : '';
  return `This URDF cannot be read: ${at}${info.error}`;
}

export function showUrdfError(i, text) {
  const p = $(`urdf-error-${i}`);
  p.textContent = text || '';
  p.hidden = !text;
}

// A document for arm i (from a file or from the scenario); null when it does not parse.
export function openUrdf(i, text, fileName) {
  const info = JSON.parse(inspect_urdf(text));
  if (info.error) return { error: urdfErrorText(info) };
  state.urdfDocs[i] = { text, fileName, info, tree: linkTree(info) };
  return { doc: state.urdfDocs[i] };
}

export function fillLinkSelects(i) {
  const doc = state.urdfDocs[i];
  const model = state.scenario.arms[i].model;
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

// The URDF panel of arm i reflects the scenario's model (after loading a scenario).
export function syncUrdfPanel(i) {
  const model = state.scenario.arms[i].model;
  const panel = $(`urdf-chain-${i}`);
  if (model && typeof model === 'object' && typeof model.urdf === 'string') {
    let doc = state.urdfDocs[i];
    if (!doc || doc.text !== model.urdf) {
      const opened = openUrdf(i, model.urdf, null);
      if (opened.error) { state.urdfDocs[i] = null; showUrdfError(i, opened.error); panel.hidden = true; return; }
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
