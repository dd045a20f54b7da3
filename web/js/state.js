// The simulator view's state, in one object: what is edited, what was run and what is
// shown. Modules read and write its fields; nothing of it lives on `window` (the tests'
// view of it is hook.js).

// Local runs are capped so that they finish in about a second (≈ 15 µs per RK4 step in
// wasm on a laptop-class core); longer ones go to the server.
export const LOCAL_MAX_STEPS = 60000;
// Browser sweeps: all runs together within a few seconds (the runs advance two at a time
// in simd128 lanes), at most as many runs as the server takes by default.
export const LOCAL_MAX_SWEEP_STEPS = 4 * LOCAL_MAX_STEPS;
export const LOCAL_MAX_SWEEP_RUNS = 100;

export const state = {
  presets: [], // presets() of the wasm module
  robots: [], // robots() of the wasm module
  // ---- the scenario being edited
  scenario: null, // (JS object)
  skeleton: null, // Skeleton of the scenario being edited (last one that compiled)
  skeletonCurrent: false, // whether `skeleton` is of the scenario as it is now
  // Per arm: the URDF document picked from a file (or found in the scenario), its link
  // tree and what the page says about the arm's defaults.
  urdfDocs: [null, null],
  armNotes: ['', ''],
  kdNote: '',
  qrdAxis: [0, 0, 1], // the axis the Q_rd fields use while the rotation is zero (it has none of its own)
  // ---- the result shown
  resultText: null, // its JSON text (the download)
  result: null, // parsed
  view: null, // its ResultView
  resultSkeleton: null, // Skeleton of the scenario it was run with
  resultArms: null, // its result.arms
  playing: false, // the motion is being played
  // ---- the local job (a run or a sweep in the worker, sim.js)
  busy: false, // a local run or sweep is in progress
  localJob: null, // its sim job (for Cancel)
  // ---- the 3D view
  azimuth: -0.6,
  elevation: 0.35,
  fit: { c: [0, 0, 0.4], r: 1.1 }, // what it is fitted to: a sphere around the arms and the object at t = 0
  viewShowsResult: false, // it shows a sample of the result (else the edited scenario at t = 0)
  // ---- the sweep shown
  sweep: null, // its table (coopsim-sweep-v1, parsed)
};
