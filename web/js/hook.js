// The page's only global, `window.coopsim`: what the end-to-end tests (web/tests) and the
// page benchmark (web/bench) read, and what a user may look at in the console. The page
// writes it and never reads it (its state is state.js); a test may set a field to null
// to wait for the next value.
//   ready        the simulator view has started (app.js)
//   labsReady    the Labs view has started (labs.js)
//   result       the last result shown (its JSON, parsed); resultSource: 'local' or 'server'
//   timing       {simulateMs, totalMs} of the last browser run
//   sweep        the last sweep table shown (coopsim-sweep-v1, parsed)
//   sweepPlot    {parameter, path, quantity, points} of the sweep plot drawn
export const hook = Object.seal({
  ready: false,
  labsReady: false,
  result: null,
  resultSource: null,
  timing: null,
  sweep: null,
  sweepPlot: null,
});
window.coopsim = hook;
