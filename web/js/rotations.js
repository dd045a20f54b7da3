// Small maths: quaternions {w, x, y, z} (or [w, x, y, z] for quatRotate), roll/pitch/yaw
// and angle-axis, in degrees where the form shows them.

export const DEG = Math.PI / 180;
// R = Rz(yaw) Ry(pitch) Rx(roll), angles in degrees (the URDF rpy convention).
export function quatFromRpy(rollDeg, pitchDeg, yawDeg) {
  const [r, p, y] = [rollDeg, pitchDeg, yawDeg].map((a) => (a * DEG) / 2);
  const [cr, sr, cp, sp, cy, sy] = [Math.cos(r), Math.sin(r), Math.cos(p), Math.sin(p), Math.cos(y), Math.sin(y)];
  return {
    w: cr * cp * cy + sr * sp * sy,
    x: sr * cp * cy - cr * sp * sy,
    y: cr * sp * cy + sr * cp * sy,
    z: cr * cp * sy - sr * sp * cy,
  };
}
export function rpyFromQuat(q) {
  const n = Math.hypot(q.w, q.x, q.y, q.z) || 1;
  const [w, x, y, z] = [q.w / n, q.x / n, q.y / n, q.z / n];
  const roll = Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y));
  const pitch = Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x))));
  const yaw = Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
  return [roll, pitch, yaw].map((a) => a / DEG);
}
// The rotation of a unit quaternion as an angle in [0, 360] degrees and a unit axis:
// angle = 2 atan2(|(x, y, z)|, w). The axis of a zero rotation is undefined: `fallback`.
export function angleAxisFromQuat(q, fallback) {
  const s = Math.hypot(q.x, q.y, q.z);
  const angle = (2 * Math.atan2(s, q.w)) / DEG;
  return { angle, axis: s > 1e-12 ? [q.x / s, q.y / s, q.z / s] : fallback.slice() };
}
export function quatFromAngleAxis(angleDeg, axis) {
  const h = (angleDeg * DEG) / 2;
  const n = Math.hypot(...axis);
  return { w: Math.cos(h), x: (Math.sin(h) * axis[0]) / n, y: (Math.sin(h) * axis[1]) / n, z: (Math.sin(h) * axis[2]) / n };
}
export function quatRotate(q, v) {
  const [w, x, y, z] = q;
  const tx = 2 * (y * v[2] - z * v[1]), ty = 2 * (z * v[0] - x * v[2]), tz = 2 * (x * v[1] - y * v[0]);
  return [v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz), v[2] + w * tz + (x * ty - y * tx)];
}
