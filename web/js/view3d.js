// The 3D view (orthographic projection, drag to rotate): both arms, their tool frames
// and the object's box, at t = 0 of the edited scenario or at a sample of a result.
import { $ } from './dom.js';
import { state } from './state.js';
import { quatRotate } from './rotations.js';

export function fitView(sk) {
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
  state.fit = { c, r: r * 1.15 };
}

function project(p, w, h, scale) {
  const x = p[0] - state.fit.c[0], y = p[1] - state.fit.c[1], z = p[2] - state.fit.c[2];
  const ca = Math.cos(state.azimuth), sa = Math.sin(state.azimuth), ce = Math.cos(state.elevation), se = Math.sin(state.elevation);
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
export function drawView(sk, q, object) {
  const c = $('view3d');
  c.width = c.clientWidth || 640;
  c.height = Math.round(c.width * 0.5);
  const g = c.getContext('2d');
  g.fillStyle = '#fff';
  g.fillRect(0, 0, c.width, c.height);
  if (!sk) return;
  const scale = (0.6 * Math.min(c.width, c.height)) / state.fit.r;
  const P = (p) => project(p, c.width, c.height, scale);
  const line = (a, b) => { const [x0, y0] = P(a), [x1, y1] = P(b); g.beginPath(); g.moveTo(x0, y0); g.lineTo(x1, y1); g.stroke(); };
  // Floor grid (z = 0) under the scene.
  const step = niceStep(state.fit.r / 3);
  const half = Math.ceil(state.fit.r / step) * step;
  const gx = Math.round(state.fit.c[0] / step) * step, gy = Math.round(state.fit.c[1] / step) * step;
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
  const axis = Math.max(0.04, 0.12 * state.fit.r);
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
  const names = (sk === state.resultSkeleton && state.resultArms ? state.resultArms : JSON.parse(sk.arms())).map((a) => a.model);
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
export function drawInitial() {
  if (!state.skeleton) { drawView(null); return; }
  if (state.skeletonCurrent) fitView(state.skeleton);
  const o = state.skeleton.object_pose();
  drawView(state.skeleton, Array.from(state.skeleton.q0()), { p: [o[0], o[1], o[2]], q: [o[3], o[4], o[5], o[6]] });
  state.viewShowsResult = false;
}

// Dragging on the view turns it; `redraw()` draws it again.
export function enableViewRotation(redraw) {
  const c = $('view3d');
  let drag = null;
  c.addEventListener('pointerdown', (e) => { drag = [e.clientX, e.clientY, state.azimuth, state.elevation]; c.setPointerCapture(e.pointerId); });
  c.addEventListener('pointermove', (e) => {
    if (!drag) return;
    state.azimuth = drag[2] + (e.clientX - drag[0]) * 0.01;
    state.elevation = Math.max(-1.2, Math.min(1.2, drag[3] + (e.clientY - drag[1]) * 0.01));
    redraw();
  });
  c.addEventListener('pointerup', () => { drag = null; });
}
