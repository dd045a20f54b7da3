// Robots and the number of joints of each arm: what the robot picker shows for a model,
// the chain a URDF model describes, and changing an arm's robot (per-arm vectors kept
// when they fit, the presets' defaults otherwise).
import { urdf_chain } from '../pkg/coopsim_sim.js';
import { state } from './state.js';
import { round6 } from './format.js';

// K_D of a user's URDF arm, per joint, until the user sets it [N m s/rad].
const DEFAULT_CUSTOM_KD = 5;

export function builtinName(model) {
  if (typeof model === 'string') return model;
  if (model && typeof model === 'object' && model.builtin && Object.keys(model).length === 1) return model.builtin;
  return null;
}

// What the robot picker shows for a model: a built-in name, 'urdf-file' (a URDF
// document), 'custom' (a built-in URDF robot with another chain) or 'dh' (inline table).
export function modelKey(model) {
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
export function chainOf(model) {
  const locked = model.locked_joints ? JSON.stringify(model.locked_joints) : '';
  const key = `${model.urdf.length}:${model.base_link || ''}:${model.tip_link || ''}:${locked}`;
  const hit = chainCache.get(key);
  if (hit && hit.text === model.urdf) return hit.chain;
  const chain = JSON.parse(urdf_chain(model.urdf, model.base_link || '', model.tip_link || '', locked));
  chainCache.set(key, { text: model.urdf, chain });
  return chain;
}

// Number of joints of a model, or null when it cannot be told without compiling.
export function modelDofs(model) {
  const b = builtinName(model);
  if (b) {
    const r = state.robots.find((x) => x.name === b);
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
export function dofs() {
  if (state.skeleton && state.skeletonCurrent) return Array.from(state.skeleton.dofs());
  return state.scenario.arms.map((a) => modelDofs(a.model) ?? a.q0?.length ?? a.q_seed?.length ?? a.qd0?.length ?? 6);
}

// K_D as one vector per arm (kd may list one arm's n values for two arms of n joints).
export function splitKd(kd, n) {
  if (kd.length === n[0] + n[1]) return [kd.slice(0, n[0]), kd.slice(n[0])];
  if (n[0] === n[1] && kd.length === n[0]) return [kd.slice(), kd.slice()];
  return [null, null];
}

// What the built-in presets use for a built-in robot: its K_D, friction and tool frame
// (the first preset with that robot on arm `i`, else on the other arm).
export function presetDefaults(name, i) {
  let found = null;
  for (const p of state.presets) {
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

// Switches to the inverse-kinematics set-up: the object starts where it is now (the
// compiled scenario's object pose), and both arms' q0 are solved from it. The arms that
// keep their robot (all but `changed`) start the solver from their old q0, so that they
// keep their configuration.
export function useObjectPose(changed = -1) {
  if (!state.scenario.object.pose0) {
    let pose = null;
    if (state.skeleton) {
      const p = state.skeleton.object_pose();
      const q = [p[3], p[4], p[5], p[6]].map((x) => Math.round(x * 1e9) / 1e9);
      const norm = Math.hypot(...q);
      pose = { position: [p[0], p[1], p[2]].map(round6), orientation: { w: q[0] / norm, x: q[1] / norm, y: q[2] / norm, z: q[3] / norm } };
    } else {
      pose = { position: state.scenario.setpoint.p_ad.slice(), orientation: { ...state.scenario.setpoint.q_ad } };
    }
    state.scenario.object.pose0 = pose;
  }
  state.scenario.arms.forEach((a, i) => {
    if (a.q0 && !a.q_seed && i !== changed) a.q_seed = a.q0.slice();
    delete a.q0;
  });
}

// Gives arm `i` a new model of `n` joints: q0 cannot be kept (the set-up switches to the
// object's pose), per-arm vectors keep their values when their length still fits and
// otherwise take the robot's default (the presets' K_D of a built-in robot; a uniform
// default for a user's URDF, said in the page).
export function setArmModel(i, model, n, custom) {
  const oldN = dofs();
  const newN = oldN.slice();
  newN[i] = n;
  const arm = state.scenario.arms[i];
  const c = state.scenario.controller;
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
  if (notes.length) state.kdNote = notes.join('; ');
  state.skeletonCurrent = false;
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
  state.armNotes[i] = `Arm ${i + 1}: ${said.join('; ')}.`;
}

export function describeModel(model, n) {
  const b = builtinName(model);
  if (b) return `${b} (${n} joints)`;
  if (model.urdf) return `the URDF chain ${model.base_link || '(root)'} → ${model.tip_link} (${n} joints)`;
  return `a robot of ${n} joints`;
}
