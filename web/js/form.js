// The form and the scenario it edits: the arms' fieldsets (built here, once for both
// arms), filling the fields from the scenario, applying a field's edit, the validator's
// messages at the fields they name, and loading a scenario.
import { validate, Skeleton } from '../pkg/coopsim_sim.js';
import { $ } from './dom.js';
import { state, LOCAL_MAX_STEPS } from './state.js';
import { getPtr, setPtr } from './pointer.js';
import { quatFromRpy, rpyFromQuat, angleAxisFromQuat, quatFromAngleAxis } from './rotations.js';
import { fmt, fmtAngle, parseList, round6 } from './format.js';
import { modelKey, chainOf, dofs, setArmModel, useObjectPose } from './robots.js';
import { descendants, defaultTip, parseLocked, showUrdfError, openUrdf, fillLinkSelects, syncUrdfPanel } from './urdf.js';
import { setStatus, clearErrors, showFieldError } from './messages.js';
import { scheduleUrl } from './share.js';
import { drawInitial } from './view3d.js';
import { showInitialConfiguration } from './results.js';

// The fieldset of arm `i` (0 or 1): its robot, URDF chain, notes and poses. Both arms'
// are built from this one template, before the "Initial configuration" fieldset.
function armFieldset(i) {
  const n = i + 1;
  const box = document.createElement('fieldset');
  box.className = 'arm';
  box.id = `arm-${i}`;
  box.innerHTML = `
      <legend>Arm ${n}</legend>
      <label>robot <select id="robot-${i}" data-kind="robot" data-arm="${i}" data-path="/arms/${i}/model"></select></label>
      <p class="urdf-error" id="urdf-error-${i}" role="alert" hidden></p>
      <div class="urdf-chain" id="urdf-chain-${i}" hidden>
        <label>URDF file (read here, sent only inside the scenario) <input type="file" id="urdf-file-${i}" accept=".urdf,.xml,text/xml,application/xml"></label>
        <p class="note" id="urdf-source-${i}"></p>
        <label>base link <select id="base-link-${i}" data-kind="baselink" data-arm="${i}" data-path="/arms/${i}/model/base_link"></select></label>
        <label>tip link (descends from the base) <select id="tip-link-${i}" data-kind="tiplink" data-arm="${i}" data-path="/arms/${i}/model/tip_link"></select></label>
        <label>locked joints (name=value, … or a JSON object) <input id="locked-${i}" data-kind="locked" data-arm="${i}" data-path="/arms/${i}/model/locked_joints" placeholder="joint_name=value, …"></label>
      </div>
      <p class="note" id="arm-note-${i}" aria-live="polite"></p>
      <details class="poses">
        <summary>Base and tool poses of arm ${n}</summary>
        <label>base position in the world [m] (x, y, z) <input id="base-pos-${i}" data-kind="pose-pos" data-path="/arms/${i}/base/position"></label>
        <label>base orientation: roll, pitch, yaw [deg] <input id="base-rpy-${i}" data-kind="pose-rpy" data-path="/arms/${i}/base/orientation"></label>
        <label>tool position in the tip link [m] (x, y, z) <input id="tool-pos-${i}" data-kind="pose-pos" data-path="/arms/${i}/tool/position"></label>
        <label>tool orientation: roll, pitch, yaw [deg] <input id="tool-rpy-${i}" data-kind="pose-rpy" data-path="/arms/${i}/tool/orientation"></label>
      </details>
    `;
  return box;
}

export function buildArmFieldsets() {
  $('setup').before(armFieldset(0), armFieldset(1));
}

export function buildSigmaSliders() {
  const box = $('sigma-sliders');
  const names = ['f_x', 'f_y', 'f_z', 'μ_x', 'μ_y', 'μ_z'];
  for (let k = 0; k < 6; k++) {
    const row = document.createElement('div');
    row.className = 'sigma';
    row.innerHTML = `<label for="sigma-${k}">Σ ${names[k]}</label><input type="range" id="sigma-${k}" min="0" max="1" step="0.05" data-path="/controller/sigma/${k}" data-kind="slider"><output id="sigma-${k}-value"></output>`;
    box.appendChild(row);
  }
}

export function fillRobotPicker(i) {
  const sel = $(`robot-${i}`);
  const model = state.scenario.arms[i].model;
  const key = modelKey(model);
  const opts = state.robots.map((r) => [r.name, r.title || r.name]);
  if (key === 'custom') opts.push(['custom', `${model.builtin || 'URDF'}, another chain (from the JSON)`]);
  if (key === 'dh') opts.push(['dh', `inline DH robot${model.name ? ` ${model.name}` : ''} (from the JSON)`]);
  const doc = state.urdfDocs[i];
  opts.push(['urdf-file', key === 'urdf-file' && doc ? `URDF: ${doc.info.name} (change the file below)` : 'URDF file…']);
  const keep = sel.value === 'urdf-file' && key !== 'urdf-file' ? 'urdf-file' : key;
  sel.replaceChildren(...opts.map(([v, t]) => { const o = document.createElement('option'); o.value = v; o.textContent = t; return o; }));
  sel.value = keep;
}

export function formFields() {
  return [...document.querySelectorAll('#lab [data-kind]')];
}

export function poseAt(path) {
  return getPtr(state.scenario, path.replace(/\/(position|orientation)$/, ''));
}

export function fillForm() {
  for (const i of [0, 1]) { fillRobotPicker(i); syncUrdfPanel(i); $(`arm-note-${i}`).textContent = state.armNotes[i]; }
  const ik = !!state.scenario.object.pose0;
  for (const el of formFields()) {
    const kind = el.dataset.kind;
    const c = state.scenario.controller;
    if (kind === 'slider') {
      el.value = getPtr(state.scenario, el.dataset.path);
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
    } else if (kind === 'num') el.value = fmt(getPtr(state.scenario, el.dataset.path));
    else if (kind === 'vec3' || kind === 'vec') el.value = getPtr(state.scenario, el.dataset.path).map(fmt).join(', ');
    else if (kind === 'linkscale') {
      const s = c.gravity_compensation.link_mass_scale;
      el.value = s && s.every((x) => x === s[0]) ? fmt(s[0]) : s ? 'mixed (see JSON)' : '1';
    } else if (kind === 'qrd' || kind === 'qrdaxis') {
      const r = angleAxisFromQuat(state.scenario.setpoint.q_rd, state.qrdAxis);
      state.qrdAxis = r.axis;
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
      const v = state.scenario.arms[Number(el.dataset.arm)][el.dataset.key];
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
  $('kd-note').textContent = state.kdNote;
  fillDerived();
  $('scenario-json').value = JSON.stringify(state.scenario, null, 2);
}

// The compiled scenario's object pose at t = 0 (shown while q0 is given).
export function currentObjectPose() {
  if (!state.skeleton) return null;
  const p = state.skeleton.object_pose();
  return { position: [p[0], p[1], p[2]], orientation: { w: p[3], x: p[4], y: p[5], z: p[6] } };
}

// Applies one form field to the scenario; returns an error message or null.
export function applyField(el) {
  const kind = el.dataset.kind;
  const c = state.scenario.controller;
  const v = el.value.trim();
  const num = Number(v);
  switch (kind) {
    case 'slider':
      setPtr(state.scenario, el.dataset.path, Number(el.value));
      $(`${el.id}-value`).textContent = fmt(Number(el.value));
      return null;
    case 'num':
      if (v === '' || !Number.isFinite(num)) return `not a number: "${v}"`;
      setPtr(state.scenario, el.dataset.path, num);
      return null;
    case 'vec3':
    case 'vec': {
      const xs = parseList(v);
      if (xs.some((x) => !Number.isFinite(x))) return 'give numbers separated by commas';
      if (kind === 'vec3' && xs.length !== 3) return `give 3 numbers, got ${xs.length}`;
      setPtr(state.scenario, el.dataset.path, xs);
      if (el.id === 'kd') state.kdNote = '';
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
      state.scenario.setpoint.q_rd = quatFromAngleAxis(num, angleAxisFromQuat(state.scenario.setpoint.q_rd, state.qrdAxis).axis);
      return null;
    }
    case 'qrdaxis': {
      // A new axis (any length but zero) for the angle the field shows.
      const xs = parseList(v);
      if (xs.length !== 3 || xs.some((x) => !Number.isFinite(x))) return `give 3 numbers, got ${xs.length}`;
      if (Math.hypot(...xs) < 1e-12) return 'the axis must not be zero';
      const n = Math.hypot(...xs);
      state.qrdAxis = xs.map((x) => x / n);
      state.scenario.setpoint.q_rd = quatFromAngleAxis(angleAxisFromQuat(state.scenario.setpoint.q_rd, state.qrdAxis).angle, state.qrdAxis);
      $('q_rd_axis').value = state.qrdAxis.map(fmtAngle).join(', ');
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
      const arm = state.scenario.arms[Number(el.dataset.arm)];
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
        const q = state.skeleton && state.skeletonCurrent ? Array.from(state.skeleton.q0()) : null;
        const n = dofs();
        state.scenario.arms.forEach((a, i) => {
          if (q) a.q0 = i === 0 ? q.slice(0, n[0]) : q.slice(n[0], n[0] + n[1]);
          else if (!a.q0) a.q0 = a.q_seed ? a.q_seed.slice() : Array(n[i]).fill(0);
          delete a.q_seed;
        });
        delete state.scenario.object.pose0;
      }
      fillForm();
      return null;
    case 'robot': {
      const i = Number(el.dataset.arm);
      showUrdfError(i, '');
      if (v === 'urdf-file') {
        $(`urdf-chain-${i}`).hidden = false;
        if (!state.urdfDocs[i]) $(`urdf-source-${i}`).textContent = 'Choose a URDF file: the arm keeps its robot until a chain is picked.';
        // Opens the file dialog when the choice was the user's own gesture.
        if (navigator.userActivation && navigator.userActivation.isActive) $(`urdf-file-${i}`).click();
        else if (state.urdfDocs[i] && state.scenario.arms[i].model.urdf !== state.urdfDocs[i].text) applyUrdfChain(i);
        return 'unchanged';
      }
      if (v === 'custom' || v === 'dh' || v === modelKey(state.scenario.arms[i].model)) {
        $(`urdf-chain-${i}`).hidden = modelKey(state.scenario.arms[i].model) !== 'urdf-file';
        return 'unchanged';
      }
      const r = state.robots.find((x) => x.name === v);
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
      const doc = state.urdfDocs[i];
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
export function fieldFor(pointer) {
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
    if (rest.startsWith('/q0')) return state.scenario.object.pose0 ? $('mode-pose0') : $(`q0-${i}`);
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

// Validates the scenario with the same validator as the CLI and the server.
export function check() {
  clearErrors();
  const text = JSON.stringify(state.scenario);
  const errors = JSON.parse(validate(text));
  const unplaced = [];
  for (const e of errors) {
    const el = fieldFor(e.field);
    if (el && !el.closest('[hidden]')) showFieldError(el, e.problem);
    else unplaced.push(`${e.field || '(scenario)'}: ${e.problem}`);
  }
  if (unplaced.length) $('errors').textContent = unplaced.join('\n');
  state.skeletonCurrent = false;
  if (errors.length === 0) {
    try {
      const s = new Skeleton(text);
      if (state.skeleton) state.skeleton.free();
      state.skeleton = s;
      state.skeletonCurrent = true;
    } catch (e) {
      $('errors').textContent = String(e && e.message ? e.message : e);
    }
  }
  const steps = Math.round(state.scenario.sim.duration / state.scenario.sim.dt);
  const tooLong = steps > LOCAL_MAX_STEPS;
  $('run-local').disabled = errors.length > 0 || tooLong || state.busy;
  $('run-sweep-local').disabled = errors.length > 0 || state.busy;
  $('run-server').disabled = errors.length > 0;
  $('run-local').title = tooLong ? `${steps} steps is more than a browser run should take (${LOCAL_MAX_STEPS}): run it on the server` : '';
  if (tooLong && errors.length === 0) setStatus(`This run has ${steps} steps (more than ${LOCAL_MAX_STEPS}, about a second in the browser): use "Run on server".`);
  return errors.length === 0;
}

export function onScenarioChanged() {
  const ok = check();
  if (ok) {
    scheduleUrl();
    $('scenario-json').value = JSON.stringify(state.scenario, null, 2);
    // Fields that show compiled values (the object's pose while q0 is given, the counts).
    fillDerived();
    drawInitial();
    showInitialConfiguration(JSON.parse(state.skeleton.arms()), 'this scenario');
  } else {
    $('q0-summary').replaceChildren();
  }
}

// Refreshes what the form shows from the compiled scenario without touching what the
// user is typing in.
export function fillDerived() {
  const n = dofs();
  for (const i of [0, 1]) {
    $(`q0-count-${i}`).textContent = `${n[i]} values`;
    $(`seed-count-${i}`).textContent = String(n[i]);
  }
  $('kd-count').textContent = n[0] === n[1] ? `${n[0]} or ${n[0] + n[1]}` : `${n[0] + n[1]}: ${n[0]} for arm 1, then ${n[1]} for arm 2`;
  if (!state.scenario.object.pose0) {
    const pose = state.skeletonCurrent ? currentObjectPose() : null;
    if (pose) {
      $('pose0-pos').value = pose.position.map((x) => fmt(round6(x))).join(', ');
      $('pose0-rpy').value = rpyFromQuat(pose.orientation).map((a) => fmt(Number(a.toFixed(4)))).join(', ');
    }
  }
}

export function loadScenario(s, description) {
  state.scenario = s;
  state.skeletonCurrent = false;
  state.armNotes[0] = state.armNotes[1] = '';
  state.kdNote = '';
  for (const i of [0, 1]) { showUrdfError(i, ''); $(`robot-${i}`).value = ''; }
  $('preset-description').textContent = description || state.scenario.description || '';
  fillForm();
  onScenarioChanged();
  fillForm();
}

// Applies the chain picked in arm i's URDF panel; shows the problem next to the control
// it belongs to and leaves the scenario unchanged when the chain cannot be built.
export function applyUrdfChain(i) {
  const doc = state.urdfDocs[i];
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

export async function onUrdfFile(i) {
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

// A form field's edit: applied to the scenario, or its message shown at the field.
export function onFieldEvent(el) {
  const err = applyField(el);
  if (err === 'unchanged') return;
  if (err) { clearErrors(); showFieldError(el, err); return; }
  state.skeletonCurrent = false;
  onScenarioChanged();
  if (['robot', 'mode'].includes(el.dataset.kind)) fillForm();
}

// A scenario from elsewhere (a lab's step): loaded as given, its preset picked when it
// has a preset's name.
export function showScenario(s, description) {
  if (state.presets.some((p) => p.name === s.name)) $('preset').value = s.name;
  loadScenario(structuredClone(s), description);
}
