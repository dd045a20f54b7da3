// Numbers as the form shows and reads them.

export const fmt = (x) => (typeof x === 'number' ? String(Number(x.toPrecision(12))) : String(x));
// Angles for display: rounded to 1e-9 degree, so that 1e-15 noise reads as 0.
export const fmtAngle = (a) => fmt(Math.abs(a) < 5e-10 ? 0 : Number(a.toFixed(9)));
export const parseList = (text) => text.split(/[\s,;]+/).filter((t) => t !== '').map(Number);

export const round6 = (x) => Math.round(x * 1e6) / 1e6;
