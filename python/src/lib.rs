//! The Python binding, the extension module `coopsim._native` behind `import coopsim`.
//!
//! Like the browser's `wasm.rs` it converts and forwards, nothing more: scenarios are the
//! v1 JSON of the CLI and the server, results are the core's [`SimResult`] (its JSON is
//! `coopsim run`'s, bit for bit) with numpy views of its series, and a user's control law
//! is a Python callable behind the core's one [`Controller`] interface, which the paper's
//! laws go through too. The pure-Python package (`python/coopsim/`) wraps these in the
//! documented API (`Scenario`, `run`, `sweep`, `Simulation`, `Client`).
//!
//! Every long call releases the GIL (`py.detach`) and looks at Python's signals every
//! [`SIGNAL_CHECK`]: Ctrl-C cancels the run through the core's observer and raises
//! `KeyboardInterrupt`. Nothing here panics on what Python passes in.

use coopsim_api::{SimResult, ValidationErrors};
use coopsim_sim::analysis::energy::lyapunov;
use coopsim_sim::control::controller::{ControlContext, Controller, LawError, ZeroOrderHold};
use coopsim_sim::control::laws::{ControlAction, ControllerState, TaskSpaceLaw};
use coopsim_sim::control::taskspace::cooperative;
use coopsim_sim::dynamics::chain::{ChainAccel, ChainData, ChainModel};
use coopsim_sim::dynamics::spatial::{ChainVec, Quat};
use coopsim_sim::plot::{PlotKind, draw_run};
use coopsim_sim::sim::closed_loop::{Evaluation, SimError, State};
use coopsim_sim::sim::simulation::check_finite;
use coopsim_sim::{Simulation, presets, sweep};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyUntypedArrayMethods};
use plotters::prelude::IntoDrawingArea;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// How often a long call looks at Python's signals (Ctrl-C) and reports progress: well
/// within the 0.2 s a KeyboardInterrupt may take, and rare enough (a GIL round trip) to
/// cost nothing measurable.
const SIGNAL_CHECK: Duration = Duration::from_millis(50);

// ---------------------------------------------------------------- errors

/// `coopsim.ScenarioError(message, field, errors)` (defined in Python, `coopsim._errors`):
/// the message is the CLI's (one `field: problem` line per error), `field` the first
/// error's JSON pointer.
fn scenario_error(py: Python<'_>, e: &ValidationErrors) -> PyErr {
    let errors: Vec<(String, String)> =
        e.0.iter()
            .map(|f| (f.field.clone(), f.problem.clone()))
            .collect();
    let field = e.0.first().map(|f| f.field.clone()).unwrap_or_default();
    python_error(py, "ScenarioError", (e.to_string(), field, errors))
}

/// `coopsim.SimulationError(message, t)`: a run that failed (singular chain, divergence,
/// a law that failed); `t` the time it names.
fn simulation_error(py: Python<'_>, e: &SimError) -> PyErr {
    let t = match e {
        SimError::Singular { t, .. }
        | SimError::Diverged { t, .. }
        | SimError::Cancelled { t }
        | SimError::Law { t, .. } => *t,
    };
    python_error(py, "SimulationError", (e.to_string(), t))
}

/// An instance of the exception class `name` of `coopsim._errors`, called with `args`.
fn python_error<'py, A: pyo3::call::PyCallArgs<'py>>(
    py: Python<'py>,
    name: &str,
    args: A,
) -> PyErr {
    let made = py
        .import("coopsim._errors")
        .and_then(|m| m.getattr(name))
        .and_then(|cls| cls.call1(args));
    match made {
        Ok(obj) => PyErr::from_value(obj),
        Err(e) => e,
    }
}

fn parse(py: Python<'_>, json: &str) -> PyResult<coopsim_api::Scenario> {
    coopsim_api::parse_scenario(json).map_err(|e| scenario_error(py, &e))
}

fn compile(py: Python<'_>, json: &str) -> PyResult<Simulation> {
    let scenario = parse(py, json)?;
    Simulation::new(&scenario).map_err(|e| scenario_error(py, &e))
}

// ---------------------------------------------------------------- scenarios

/// The presets' names.
#[pyfunction]
fn preset_names() -> Vec<String> {
    presets::preset_names()
        .into_iter()
        .map(str::to_string)
        .collect()
}

/// A preset as JSON: `{"name", "title", "description", "scenario"}`.
#[pyfunction]
fn preset(name: &str) -> PyResult<String> {
    let p = presets::preset(name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "unknown preset {name:?}; available: {}",
            presets::preset_names().join(", ")
        ))
    })?;
    let doc = serde_json::json!({
        "name": p.name, "title": p.title, "description": p.description, "scenario": p.scenario,
    });
    Ok(doc.to_string())
}

/// Checks a scenario's structure (`parse_scenario`, as the CLI reads a file) and returns
/// it as the core re-serialises it (defaults filled in); raises `ScenarioError`.
#[pyfunction]
fn check_scenario(py: Python<'_>, json: &str) -> PyResult<String> {
    let s = parse(py, json)?;
    serde_json::to_string(&s).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Compiles a scenario as a run would (every check of `Simulation::new`: inertias,
/// grasp, inverse kinematics, ...); raises `ScenarioError`.
#[pyfunction]
fn compile_scenario(py: Python<'_>, json: &str) -> PyResult<()> {
    compile(py, json).map(|_| ())
}

/// Applies `{pointer: value}` overrides (JSON text) to a scenario document (JSON text),
/// by the server's rules for preset overrides; raises `ScenarioError` naming the
/// override.
#[pyfunction]
fn apply_overrides(py: Python<'_>, json: &str, overrides: &str) -> PyResult<String> {
    let bad = |field: &str, problem: String| {
        scenario_error(
            py,
            &ValidationErrors::one(coopsim_api::FieldError::new(field, problem)),
        )
    };
    let mut doc: serde_json::Value =
        serde_json::from_str(json).map_err(|e| bad("", format!("invalid JSON: {e}")))?;
    let map: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(overrides).map_err(|e| {
            bad(
                "",
                format!("the overrides are not an object of JSON values: {e}"),
            )
        })?;
    for (key, value) in map {
        sweep::set_pointer(&mut doc, &key, value).map_err(|p| bad(&key, p))?;
    }
    Ok(doc.to_string())
}

// ---------------------------------------------------------------- long calls

/// Observes a long call without the GIL: every [`SIGNAL_CHECK`] it takes the GIL, reports
/// progress to `progress(t, duration)` and looks at the signals; an exception there (a
/// KeyboardInterrupt, or raised by the callback) cancels the run and is kept.
struct Watch<'a> {
    progress: Option<&'a Py<PyAny>>,
    last: Instant,
    error: Option<PyErr>,
}

impl<'a> Watch<'a> {
    fn new(progress: Option<&'a Py<PyAny>>) -> Self {
        Self {
            progress,
            last: Instant::now(),
            error: None,
        }
    }

    fn check(&mut self, t: f64, duration: f64, last: bool) -> bool {
        if self.error.is_some() {
            return false;
        }
        if !last && self.last.elapsed() < SIGNAL_CHECK {
            return true;
        }
        self.last = Instant::now();
        let outcome = Python::attach(|py| -> PyResult<()> {
            py.check_signals()?;
            if let Some(cb) = self.progress {
                cb.call1(py, (t, duration))?;
            }
            Ok(())
        });
        match outcome {
            Ok(()) => true,
            Err(e) => {
                self.error = Some(e);
                false
            }
        }
    }
}

// ---------------------------------------------------------------- user laws

/// A Python callable `f(ctx) -> tau` as a [`Controller`]: called with the GIL at each
/// evaluation, its answer checked (shape `(n_1 + n_2,)`, finite) before the core uses it.
struct PyLaw {
    f: Py<PyAny>,
    /// The scenario's law: its gains, set-points and gravity model for the context.
    reference: TaskSpaceLaw,
    /// The first exception the callable raised (kept as the run's error's cause).
    raised: Option<PyErr>,
    calls: u64,
}

impl Controller for PyLaw {
    fn torques(
        &mut self,
        ctx: &ControlContext<'_>,
        _scratch: &mut ChainAccel,
        tau: &mut ChainVec,
    ) -> Result<(), LawError> {
        self.calls += 1;
        let nt = ctx.model.dofs();
        Python::attach(|py| {
            // SAFETY: the context object is invalidated (below) before `ctx` goes out of
            // scope, and every access checks that it is still valid.
            let view = LawContext {
                ctx: (ctx as *const ControlContext<'_>).cast(),
                reference: &self.reference as *const TaskSpaceLaw,
                valid: true,
            };
            let obj = Py::new(py, view).map_err(|e| LawError(e.to_string()))?;
            let answer = self.f.call1(py, (obj.clone_ref(py),));
            obj.borrow_mut(py).valid = false;
            let answer = match answer {
                Ok(a) => a,
                Err(e) => {
                    let what = format!("the law raised {}", describe(py, &e));
                    self.raised.get_or_insert(e);
                    return Err(LawError(what));
                }
            };
            read_torques(py, answer.bind(py), nt, tau)
        })
    }
}

/// `ExceptionType: message` of a Python exception.
fn describe(py: Python<'_>, e: &PyErr) -> String {
    let name = e
        .get_type(py)
        .name()
        .map_or_else(|_| "exception".to_string(), |n| n.to_string());
    format!("{name}: {}", e.value(py))
}

/// The law's answer into `tau`: any 1-D sequence of `nt` finite numbers.
fn read_torques(
    py: Python<'_>,
    answer: &Bound<'_, PyAny>,
    nt: usize,
    tau: &mut ChainVec,
) -> Result<(), LawError> {
    let wrong = |what: String| LawError(format!("{what}; a law returns n_1 + n_2 = {nt} torques"));
    let array = answer.extract::<numpy::PyArrayLike1<'_, f64, numpy::AllowTypeChange>>();
    let array = match array {
        Ok(a) => a,
        Err(_) => {
            let shape = py
                .import("numpy")
                .and_then(|np| np.call_method1("shape", (answer,)))
                .map_or_else(|_| "?".to_string(), |s| s.to_string());
            let kind = answer
                .get_type()
                .name()
                .map_or_else(|_| "?".to_string(), |n| n.to_string());
            return Err(wrong(format!(
                "the law returned a {kind} of shape {shape}, not a 1-D array of numbers"
            )));
        }
    };
    if array.len() != nt {
        return Err(wrong(format!(
            "the law returned {} torques (shape ({},))",
            array.len(),
            array.len()
        )));
    }
    let values = array.as_array();
    for (k, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(LawError(format!(
                "the law returned a non-finite torque {v} at entry {k}"
            )));
        }
        tau[k] = v;
    }
    for k in nt..tau.len() {
        tau[k] = 0.0;
    }
    Ok(())
}

/// What a user's law sees (`coopsim.LawContext`): the time, the state and the closed
/// chain's quantities at it, valid only during the call.
#[pyclass(unsendable, module = "coopsim._native")]
struct LawContext {
    ctx: *const ControlContext<'static>,
    reference: *const TaskSpaceLaw,
    valid: bool,
}

impl LawContext {
    fn get(&self) -> PyResult<(&ControlContext<'static>, &TaskSpaceLaw)> {
        if !self.valid {
            return Err(PyRuntimeError::new_err(
                "this LawContext belongs to a law call that has returned: read what you need during the call",
            ));
        }
        // SAFETY: valid is true only while the call that made this object runs, during
        // which both pointers point at live values (see PyLaw::torques).
        Ok(unsafe { (&*self.ctx, &*self.reference) })
    }

    fn quantities(&self) -> PyResult<Quantities<'_>> {
        let (ctx, law) = self.get()?;
        Ok(Quantities {
            model: ctx.model,
            data: ctx.data,
            law,
            qd: ctx.qd,
            action: ctx.action,
            cstate: ctx.cstate,
        })
    }
}

#[pymethods]
impl LawContext {
    /// Time of this evaluation [s].
    #[getter]
    fn t(&self) -> PyResult<f64> {
        Ok(self.get()?.0.t)
    }
    /// The integrator's stage: 0 at a step's start (the recorded state), then 1, 2, ...
    #[getter]
    fn stage(&self) -> PyResult<u8> {
        Ok(self.get()?.0.stage.index)
    }
    /// Joint positions q = [q_1; q_2] (n_1 + n_2,) [rad, m].
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.quantities()?;
        Ok(q.stacked(py, self.get()?.0.q))
    }
    /// Joint velocities (n_1 + n_2,) [rad/s, m/s].
    #[getter]
    fn qd<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.quantities()?;
        Ok(q.stacked(py, q.qd))
    }
    /// Joints of each arm (n_1, n_2).
    #[getter]
    fn n(&self) -> PyResult<(usize, usize)> {
        let m = self.get()?.0.model;
        Ok((m.arms[0].n, m.arms[1].n))
    }
    /// e = [e_1; e_2] (21) of the scenario's set-points (12,) [m; -].
    #[getter]
    fn errors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_slice(
            py,
            self.quantities()?.action.e.as_slice(),
        ))
    }
    /// M(q) = blockdiag(M_1, M_2) (n, n) of (8) [kg m^2, kg].
    fn mass_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.mass_matrix(py))
    }
    /// g(q) of both arms (n,) [N m, N] (the true model).
    fn gravity<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.quantities()?;
        Ok(q.per_arm(py, &q.data.gravity_torque))
    }
    /// C(q, qd) qd + g(q) of both arms (n,) (viscous friction not included).
    fn bias<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.quantities()?;
        Ok(q.per_arm(py, &q.data.bias))
    }
    /// J = blockdiag(J_1, J_2) (12, n): the tools' geometric Jacobians, world axes.
    fn jacobian<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.jacobian(py))
    }
    /// (J_1 (6, n_1), J_2 (6, n_2)).
    fn jacobians<'py>(&self, py: Python<'py>) -> PyResult<MatrixPair<'py>> {
        let q = self.quantities()?;
        Ok((q.arm_jacobian(py, 0), q.arm_jacobian(py, 1)))
    }
    /// W (6, 12) of (10): h_ext = W h.
    fn grasp_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.grasp(py, Grasp::W))
    }
    /// W^+ = 1/2 [G_1^-1; G_2^-1] (12, 6), SPEC's load distribution.
    fn w_plus<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.grasp(py, Grasp::WPlus))
    }
    /// V = [G_1^-1; -G_2^-1] (12, 6).
    fn v<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.grasp(py, Grasp::V))
    }
    /// V^+ = 1/2 [G_1, -G_2] (6, 12) of (11): h_int = V^+ h.
    fn v_plus<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.quantities()?.grasp(py, Grasp::VPlus))
    }
    /// The 12 contact wrenches h (acting on the object, world axes [N; N m]) that the
    /// torques `tau` would give at this state (the KKT system (8), (9), (12)).
    fn contact_wrenches<'py>(
        &self,
        py: Python<'py>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (ctx, _) = self.get()?;
        let accel = solve_for(py, ctx, tau)?;
        Ok(PyArray1::from_slice(py, accel.h.as_slice()))
    }
    /// The internal wrench h_int = V^+ h (6,) [N; N m] for the torques `tau`.
    fn h_int<'py>(
        &self,
        py: Python<'py>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (ctx, _) = self.get()?;
        let accel = solve_for(py, ctx, tau)?;
        Ok(PyArray1::from_slice(
            py,
            ctx.data.grasp.v_pinv(&accel.h).as_slice(),
        ))
    }
    /// Joint accelerations (n_1 + n_2,) the torques `tau` would give at this state.
    fn accelerations<'py>(
        &self,
        py: Python<'py>,
        tau: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (ctx, _) = self.get()?;
        let accel = solve_for(py, ctx, tau)?;
        Ok(self.quantities()?.stacked(py, &accel.qdd))
    }
    /// Tool positions `p` and signed quaternions `q` [w, x, y, z], the absolute and
    /// relative variables `p_a, q_a, p_r, q_r` (1)-(7), `errors` (21), `q_err`, the
    /// set-points `p_d, q_d` and the tool twists `v`.
    fn taskspace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities()?.taskspace(py)
    }
    /// The object's `position` [m], `orientation` [w, x, y, z] and `twist` (6,).
    fn object_pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities()?.object_pose(py)
    }
    /// V (44) of the scenario's gains at this state (+ U_g - U_g-hat (63)) [J].
    fn lyapunov(&self) -> PyResult<f64> {
        Ok(self.quantities()?.lyapunov())
    }
    /// The scenario's law: `kp` (12), `kd` (n), `sigma` (6), `gravity_compensation`,
    /// `object_mass_estimate`, `object_mass`, `g` (3), `h_int_measured` (6).
    fn law<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities()?.law(py)
    }
}

fn solve_for(
    py: Python<'_>,
    ctx: &ControlContext<'_>,
    tau: &Bound<'_, PyAny>,
) -> PyResult<ChainAccel> {
    let mut t = ChainVec::zeros();
    read_torques(py, tau, ctx.model.dofs(), &mut t)
        .map_err(|e| PyValueError::new_err(format!("tau: {e}")))?;
    let mut accel = ChainAccel::default();
    ctx.solve_into(&t, &mut accel);
    Ok(accel)
}

// ---------------------------------------------------------------- quantities

/// Two matrices (one per arm).
type MatrixPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

#[derive(Clone, Copy)]
enum Grasp {
    W,
    WPlus,
    V,
    VPlus,
}

/// The closed chain's quantities at one state, for the law's context and the stepped
/// simulation alike.
struct Quantities<'a> {
    model: &'a ChainModel,
    data: &'a ChainData,
    law: &'a TaskSpaceLaw,
    qd: &'a ChainVec,
    action: &'a ControlAction,
    cstate: &'a ControllerState,
}

fn matrix<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    f: impl Fn(usize, usize) -> f64,
) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((rows, cols), |(r, c)| f(r, c)).into_pyarray(py)
}

fn quat_wxyz(q: &Quat) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

impl Quantities<'_> {
    fn nt(&self) -> usize {
        self.model.dofs()
    }

    fn stacked<'py>(&self, py: Python<'py>, v: &ChainVec) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &v.as_slice()[..self.nt()])
    }

    fn per_arm<'py, const N: usize>(
        &self,
        py: Python<'py>,
        v: &[nalgebra::SVector<f64, N>; 2],
    ) -> Bound<'py, PyArray1<f64>> {
        let [n1, n2] = self.model.n();
        let mut out = Vec::with_capacity(n1 + n2);
        out.extend_from_slice(&v[0].as_slice()[..n1]);
        out.extend_from_slice(&v[1].as_slice()[..n2]);
        PyArray1::from_vec(py, out)
    }

    /// M = blockdiag(M_1, M_2) (n, n) [kg m^2, kg].
    fn mass_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n1 = self.model.arms[0].n;
        let nt = self.nt();
        let m = &self.data.mass;
        matrix(py, nt, nt, |r, c| match (r < n1, c < n1) {
            (true, true) => m[0][(r, c)],
            (false, false) => m[1][(r - n1, c - n1)],
            _ => 0.0,
        })
    }

    /// J_i (6, n_i): the tool's geometric Jacobian, rows [linear; angular], world axes.
    fn arm_jacobian<'py>(&self, py: Python<'py>, i: usize) -> Bound<'py, PyArray2<f64>> {
        let j = &self.data.kin[i].jacobian;
        matrix(py, 6, self.model.arms[i].n, |r, c| j[(r, c)])
    }

    /// J = blockdiag(J_1, J_2) (12, n).
    fn jacobian<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let n1 = self.model.arms[0].n;
        let k = &self.data.kin;
        matrix(py, 12, self.nt(), |r, c| match (r < 6, c < n1) {
            (true, true) => k[0].jacobian[(r, c)],
            (false, false) => k[1].jacobian[(r - 6, c - n1)],
            _ => 0.0,
        })
    }

    /// W (6, 12) (10), W^+ (12, 6), V (12, 6), V^+ (6, 12) (11) of SPEC's conventions.
    fn grasp<'py>(&self, py: Python<'py>, which: Grasp) -> Bound<'py, PyArray2<f64>> {
        let g = self.data.grasp.matrices();
        match which {
            Grasp::W => matrix(py, 6, 12, |r, c| g.w[(r, c)]),
            Grasp::WPlus => matrix(py, 12, 6, |r, c| g.w_pinv[(r, c)]),
            Grasp::V => matrix(py, 12, 6, |r, c| g.v[(r, c)]),
            Grasp::VPlus => matrix(py, 6, 12, |r, c| g.v_pinv[(r, c)]),
        }
    }

    /// The task-space variables: each tool's position and (signed) quaternion, the
    /// absolute and relative variables (1)-(7), the errors (21) and the set-points.
    fn taskspace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let (p1, p2) = (self.data.p(0), self.data.p(1));
        let (q1, q2) = (self.action.q[0], self.action.q[1]);
        let c =
            cooperative(&p1, &q1, &p2, &q2).map_err(|e| PyValueError::new_err(e.to_string()))?;
        d.set_item(
            "p",
            [p1.as_slice().to_vec(), p2.as_slice().to_vec()].to_vec(),
        )?;
        d.set_item("q", vec![quat_wxyz(&q1), quat_wxyz(&q2)])?;
        d.set_item("p_a", c.p_a.as_slice().to_vec())?;
        d.set_item("q_a", quat_wxyz(&c.q_a))?;
        d.set_item("p_r", c.p_r.as_slice().to_vec())?;
        d.set_item("q_r", quat_wxyz(&c.q_r))?;
        d.set_item("errors", PyArray1::from_slice(py, self.action.e.as_slice()))?;
        d.set_item(
            "q_err",
            vec![
                quat_wxyz(&self.action.q_err[0]),
                quat_wxyz(&self.action.q_err[1]),
            ],
        )?;
        let sp = &self.law.setpoints;
        d.set_item(
            "p_d",
            vec![sp.p_d[0].as_slice().to_vec(), sp.p_d[1].as_slice().to_vec()],
        )?;
        d.set_item("q_d", vec![quat_wxyz(&sp.q_d[0]), quat_wxyz(&sp.q_d[1])])?;
        d.set_item(
            "v",
            vec![
                self.data.v_ee[0].as_slice().to_vec(),
                self.data.v_ee[1].as_slice().to_vec(),
            ],
        )?;
        Ok(d)
    }

    fn object_pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("position", self.data.object.pos.as_slice().to_vec())?;
        d.set_item("orientation", quat_wxyz(&self.data.object.quat()))?;
        d.set_item("twist", self.data.v_o.as_slice().to_vec())?;
        Ok(d)
    }

    /// V (44) (+ U_g - U_g-hat (63) under imperfect compensation) of the scenario's gains.
    fn lyapunov(&self) -> f64 {
        lyapunov(self.model, self.law, self.qd, self.action, self.data)
    }

    /// The scenario law's parameters: K_p's diagonal (12), K_d's (n), Sigma's (6), the
    /// gravity model and the true object mass and gravity.
    fn law<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let l = self.law;
        d.set_item("kp", PyArray1::from_slice(py, l.kp.as_slice()))?;
        d.set_item("kd", self.stacked(py, &l.kd))?;
        d.set_item("sigma", PyArray1::from_slice(py, l.sigma.as_slice()))?;
        d.set_item("gravity_compensation", l.gravity.enabled)?;
        d.set_item("object_mass_estimate", l.gravity.object_mass)?;
        d.set_item("object_mass", self.model.object.mass)?;
        d.set_item("g", self.model.gravity.as_slice().to_vec())?;
        d.set_item(
            "h_int_measured",
            PyArray1::from_slice(py, self.cstate.h_int_meas.as_slice()),
        )?;
        Ok(d)
    }
}

// ---------------------------------------------------------------- results

/// A run's result (`coopsim_api::SimResult`): its JSON, series as numpy arrays, plots.
#[pyclass(frozen, module = "coopsim._native")]
struct RunResult {
    result: SimResult,
}

#[pymethods]
impl RunResult {
    /// The result's JSON, as `coopsim run` writes it (`pretty`: indented as `--pretty`).
    #[pyo3(signature = (pretty = false))]
    fn json(&self, pretty: bool) -> PyResult<String> {
        let s = if pretty {
            serde_json::to_string_pretty(&self.result)
        } else {
            serde_json::to_string(&self.result)
        };
        s.map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Everything but the series, as JSON (the summary, arms, warnings).
    fn head_json(&self) -> PyResult<String> {
        let r = &self.result;
        let doc = serde_json::json!({
            "format": r.format, "name": r.name, "description": r.description,
            "arms": r.arms, "summary": r.summary, "warnings": r.warnings,
        });
        Ok(doc.to_string())
    }

    /// The series as float64 arrays, one row per recorded sample.
    fn arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.result.series;
        let rows = s.len();
        let n = s.first().map_or(0, |x| x.q.len());
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&coopsim_api::Sample) -> f64| {
            PyArray1::from_vec(py, s.iter().map(f).collect())
        };
        let mat = |cols: usize, f: &dyn Fn(&coopsim_api::Sample, usize) -> f64| {
            Array2::from_shape_fn((rows, cols), |(r, c)| f(&s[r], c)).into_pyarray(py)
        };
        d.set_item("t", col(&|x| x.t))?;
        d.set_item("q", mat(n, &|x, c| x.q.get(c).copied().unwrap_or(f64::NAN)))?;
        d.set_item(
            "tau",
            mat(n, &|x, c| x.tau.get(c).copied().unwrap_or(f64::NAN)),
        )?;
        d.set_item("h_int", mat(6, &|x, c| x.h_int[c]))?;
        d.set_item("h_ext", mat(6, &|x, c| x.h_ext[c]))?;
        d.set_item("abs_pos_err_norm", col(&|x| x.abs_pos_err_norm))?;
        d.set_item("abs_ori_err_angle", col(&|x| x.abs_ori_err_angle))?;
        d.set_item("rel_pos_err_norm", col(&|x| x.rel_pos_err_norm))?;
        d.set_item("rel_ori_err_angle", col(&|x| x.rel_ori_err_angle))?;
        d.set_item("lyapunov", col(&|x| x.lyapunov))?;
        d.set_item(
            "constraint_drift",
            mat(2, &|x, c| {
                if c == 0 {
                    x.constraint_drift.position
                } else {
                    x.constraint_drift.orientation
                }
            }),
        )?;
        d.set_item("object_position", mat(3, &|x, c| x.object_position[c]))?;
        d.set_item(
            "object_orientation",
            mat(4, &|x, c| x.object_orientation[c]),
        )?;
        Ok(d)
    }

    /// One of the core's plots as SVG: `kind` is `abs_errors`, `rel_errors`,
    /// `internal_forces` or `lyapunov`.
    #[pyo3(signature = (kind, width = 720, height = 360))]
    fn svg(&self, kind: &str, width: u32, height: u32) -> PyResult<String> {
        let kind = match kind {
            "abs_errors" => PlotKind::AbsErrors,
            "rel_errors" => PlotKind::RelErrors,
            "internal_forces" => PlotKind::InternalForces,
            "lyapunov" => PlotKind::Lyapunov,
            other => {
                return Err(PyValueError::new_err(format!(
                    "kind: unknown plot {other:?}; one of abs_errors, rel_errors, internal_forces, lyapunov"
                )));
            }
        };
        if !(64..=8192).contains(&width) || !(64..=8192).contains(&height) {
            return Err(PyValueError::new_err(
                "width, height: each from 64 to 8192 pixels",
            ));
        }
        let mut svg = String::new();
        {
            let root = plotters::prelude::SVGBackend::with_string(&mut svg, (width, height))
                .into_drawing_area();
            draw_run(&root, &self.result, kind, None)
                .map_err(|e| PyRuntimeError::new_err(format!("plotting failed: {e}")))?;
            root.present()
                .map_err(|e| PyRuntimeError::new_err(format!("plotting failed: {e}")))?;
        }
        Ok(svg)
    }
}

// ---------------------------------------------------------------- runs

/// Checks a control period: positive, a whole number of the scenario's steps.
fn check_period(dt: f64, period: f64) -> PyResult<()> {
    // A whole number of steps, to 1e-9 of the ratio (the decimal periods users type, e.g.
    // 0.005 s of 0.001 s steps, are not exact multiples in binary).
    let ratio = period / dt;
    let whole = (ratio - ratio.round()).abs() <= 1e-9 * ratio.max(1.0);
    if period.is_nan() || period <= 0.0 || !period.is_finite() || !whole || ratio.round() < 1.0 {
        return Err(PyValueError::new_err(format!(
            "controller_dt: must be a positive multiple of the scenario's sim.dt = {dt} s, got {period}"
        )));
    }
    Ok(())
}

/// The error of a failed run: the kept Python exception (Ctrl-C, a callback's), or the
/// core's failure as `SimulationError` (caused by the law's exception, when it raised).
fn run_error(py: Python<'_>, e: SimError, watch: Option<PyErr>, law: Option<PyErr>) -> PyErr {
    if let Some(w) = watch {
        return w;
    }
    let err = simulation_error(py, &e);
    if let Some(cause) = law {
        err.set_cause(py, Some(cause));
    }
    err
}

/// Runs a scenario (JSON) to its end: under its own law, or under `law(ctx) -> tau`
/// (evaluated at every integrator stage, or every `controller_dt` with zero-order hold).
#[pyfunction]
#[pyo3(signature = (json, law = None, controller_dt = None, progress = None))]
fn run(
    py: Python<'_>,
    json: &str,
    law: Option<Py<PyAny>>,
    controller_dt: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<RunResult> {
    let sim = compile(py, json)?;
    let mut watch = Watch::new(progress.as_ref());
    let outcome = match law {
        None => {
            if controller_dt.is_some() {
                return Err(PyValueError::new_err(
                    "controller_dt: only with a controller (the scenario's own law is continuous)",
                ));
            }
            py.detach(|| sim.run(&mut |t, d| watch.check(t, d, false)))
                .map_err(|e| (e, None))
        }
        Some(f) => {
            let mut law = PyLaw {
                f,
                reference: sim.controller.clone(),
                raised: None,
                calls: 0,
            };
            let r = match controller_dt {
                None => py.detach(|| sim.run_with(&mut law, &mut |t, d| watch.check(t, d, false))),
                Some(period) => {
                    check_period(sim.dt, period)?;
                    let mut held = ZeroOrderHold::new(law, period, sim.dt);
                    let r =
                        py.detach(|| sim.run_with(&mut held, &mut |t, d| watch.check(t, d, false)));
                    law = held.law;
                    r
                }
            };
            r.map_err(|e| (e, law.raised.take()))
        }
    };
    match outcome {
        Ok(result) => Ok(RunResult { result }),
        Err((e, raised)) => Err(run_error(py, e, watch.error.take(), raised)),
    }
}

/// Runs a sweep (JSON: `{"sweep": {...}}` or the sweep itself) through the batch path as
/// `coopsim sweep` does; returns the table's JSON. `progress(done, total)` is called from
/// this thread as rows end.
#[pyfunction]
#[pyo3(signature = (json, lanes, threads, max_runs = 4096, progress = None))]
fn run_sweep(
    py: Python<'_>,
    json: &str,
    lanes: usize,
    threads: usize,
    max_runs: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    if ![1, 2, 4, 8].contains(&lanes) {
        return Err(PyValueError::new_err(format!(
            "lanes: must be 1, 2, 4 or 8, got {lanes}"
        )));
    }
    if threads == 0 {
        return Err(PyValueError::new_err("threads: must be at least 1"));
    }
    let mut doc: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| PyValueError::new_err(format!("the sweep is not JSON: {e}")))?;
    let doc = match doc.get_mut("sweep") {
        Some(inner) => inner.take(),
        None => doc,
    };
    let spec: coopsim_api::SweepSpec =
        sweep_spec(doc).map_err(|e| scenario_error(py, &ValidationErrors::one(e)))?;
    let plan = sweep::plan_sweep(&spec, max_runs, sweep::Check::Submission)
        .map_err(|e| scenario_error(py, &e))?;
    let total = plan.len();
    let done = AtomicUsize::new(0);
    let cancel = AtomicBool::new(false);
    let finished = AtomicBool::new(false);
    let mut raised: Option<PyErr> = None;
    let result = std::thread::scope(|s| {
        let worker = s.spawn(|| {
            let r = sweep::run_plan_until(
                &plan,
                lanes,
                threads,
                &|n| done.store(n, Ordering::Relaxed),
                &cancel,
            );
            finished.store(true, Ordering::Release);
            r
        });
        let mut last = usize::MAX;
        while !finished.load(Ordering::Acquire) {
            py.detach(|| {
                let until = Instant::now() + SIGNAL_CHECK;
                while Instant::now() < until && !finished.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(2));
                }
            });
            if raised.is_none() {
                let n = done.load(Ordering::Relaxed);
                let step = py.check_signals().and_then(|()| match &progress {
                    Some(cb) if n != last => cb.call1(py, (n, total)).map(|_| ()),
                    _ => Ok(()),
                });
                last = n;
                if let Err(e) = step {
                    raised = Some(e);
                    cancel.store(true, Ordering::Relaxed);
                }
            }
        }
        py.detach(|| worker.join())
    });
    if let Some(e) = raised {
        return Err(e);
    }
    let result = result.map_err(|_| PyRuntimeError::new_err("the sweep's thread panicked"))?;
    if let Some(cb) = &progress {
        cb.call1(py, (total, total))?;
    }
    serde_json::to_string(&result).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// A sweep spec from JSON, its error naming the field.
fn sweep_spec(doc: serde_json::Value) -> Result<coopsim_api::SweepSpec, coopsim_api::FieldError> {
    serde_json::from_value(doc)
        .map_err(|e| coopsim_api::FieldError::new("", format!("invalid sweep: {e}")))
}

// ---------------------------------------------------------------- stepping

/// A compiled scenario stepped from Python (`coopsim.Simulation`): the state, one step or
/// many, and the closed chain's quantities at the current state. The evaluation at the
/// current state is always up to date (it is the next step's first stage), so the
/// trajectory is the one `run` records, bit for bit.
#[pyclass(module = "coopsim._native")]
struct NativeSimulation {
    sim: Simulation,
    x: State,
    cstate: ControllerState,
    data: ChainData,
    eval: Evaluation,
    n: u64,
    law: Option<UserLaw>,
    error: Option<String>,
}

enum UserLaw {
    Continuous(PyLaw),
    Held(ZeroOrderHold<PyLaw>),
}

impl UserLaw {
    fn raised(&mut self) -> Option<PyErr> {
        match self {
            UserLaw::Continuous(l) => l.raised.take(),
            UserLaw::Held(h) => h.law.raised.take(),
        }
    }
}

impl NativeSimulation {
    fn evaluate(&mut self) -> Result<(), SimError> {
        let t = self.n as f64 * self.sim.dt;
        let (sim, x, cs, data) = (&self.sim, &self.x, &mut self.cstate, &mut self.data);
        self.eval = match &mut self.law {
            None => sim.evaluate_at(x, cs, t, data)?,
            Some(UserLaw::Continuous(l)) => sim.evaluate_at_with(l, x, cs, t, data)?,
            Some(UserLaw::Held(l)) => sim.evaluate_at_with(l, x, cs, t, data)?,
        };
        Ok(())
    }

    fn advance(&mut self) -> Result<(), SimError> {
        let t = self.n as f64 * self.sim.dt;
        let (sim, x, eval, cs, data) =
            (&self.sim, &self.x, &self.eval, &self.cstate, &mut self.data);
        let next = match &mut self.law {
            None => sim.step(x, eval, cs, t, data)?,
            Some(UserLaw::Continuous(l)) => sim.step_with(l, x, eval, cs, t, data)?,
            Some(UserLaw::Held(l)) => sim.step_with(l, x, eval, cs, t, data)?,
        };
        if self.law.is_none()
            && let Some(ff) = &sim.sampled_force_feedback()
        {
            self.cstate.measure(ff, &self.eval.h_int, sim.dt, false);
        }
        check_finite(&next, t)?;
        self.x = next;
        self.n += 1;
        self.evaluate()
    }

    fn quantities(&self) -> Quantities<'_> {
        Quantities {
            model: &self.sim.model,
            data: &self.data,
            law: &self.sim.controller,
            qd: &self.x.qd,
            action: &self.eval.action,
            cstate: &self.cstate,
        }
    }

    fn usable(&self) -> PyResult<()> {
        match &self.error {
            Some(e) => Err(PyRuntimeError::new_err(format!(
                "this simulation failed earlier ({e}); make a new one"
            ))),
            None => Ok(()),
        }
    }

    /// Steps `count` times (or until a step would pass `until`), without the GIL.
    fn steps(&mut self, py: Python<'_>, count: u64) -> PyResult<()> {
        self.usable()?;
        let mut watch = Watch::new(None);
        let duration = count as f64 * self.sim.dt;
        let r = py.detach(|| {
            for k in 0..count {
                if k % 32 == 0 && !watch.check(k as f64 * self.sim.dt, duration, false) {
                    return Err(SimError::Cancelled {
                        t: self.n as f64 * self.sim.dt,
                    });
                }
                self.advance()?;
            }
            Ok(())
        });
        if let Err(e) = r {
            let raised = self.law.as_mut().and_then(UserLaw::raised);
            let cancelled = matches!(e, SimError::Cancelled { .. });
            if !cancelled {
                self.error = Some(e.to_string());
            }
            return Err(run_error(py, e, watch.error.take(), raised));
        }
        Ok(())
    }
}

#[pymethods]
impl NativeSimulation {
    /// The user's law to Python's garbage collector: a law that refers back to its
    /// simulation makes a cycle that is collected only if the collector sees this edge.
    fn __traverse__(&self, visit: pyo3::PyVisit<'_>) -> Result<(), pyo3::PyTraverseError> {
        match &self.law {
            Some(UserLaw::Continuous(l)) => visit.call(&l.f),
            Some(UserLaw::Held(h)) => visit.call(&h.law.f),
            None => Ok(()),
        }
    }

    /// Breaks the cycle: the simulation forgets its law (it cannot step afterwards).
    fn __clear__(&mut self) {
        if self.law.take().is_some() {
            self.error = Some("its control law was cleared by the garbage collector".into());
        }
    }

    #[new]
    #[pyo3(signature = (json, law = None, controller_dt = None))]
    fn new(
        py: Python<'_>,
        json: &str,
        law: Option<Py<PyAny>>,
        controller_dt: Option<f64>,
    ) -> PyResult<Self> {
        let sim = compile(py, json)?;
        let mut data = ChainData::default();
        let law = match (law, controller_dt) {
            (None, Some(_)) => {
                return Err(PyValueError::new_err(
                    "controller_dt: only with a controller (the scenario's own law is continuous)",
                ));
            }
            (None, None) => None,
            (Some(f), period) => {
                let l = PyLaw {
                    f,
                    reference: sim.controller.clone(),
                    raised: None,
                    calls: 0,
                };
                Some(match period {
                    None => UserLaw::Continuous(l),
                    Some(p) => {
                        check_period(sim.dt, p)?;
                        UserLaw::Held(ZeroOrderHold::new(l, p, sim.dt))
                    }
                })
            }
        };
        let cstate = match law {
            None => sim.start_state(&mut data),
            Some(_) => Ok(sim.initial_controller_state(&mut data)),
        }
        .map_err(|e| simulation_error(py, &e))?;
        let mut me = Self {
            x: sim.x0,
            sim,
            cstate,
            data,
            eval: Evaluation::default(),
            n: 0,
            law,
            error: None,
        };
        if let Err(e) = me.evaluate() {
            let raised = me.law.as_mut().and_then(UserLaw::raised);
            return Err(run_error(py, e, None, raised));
        }
        Ok(me)
    }

    /// Simulated time [s].
    #[getter]
    fn t(&self) -> f64 {
        self.n as f64 * self.sim.dt
    }
    /// Steps taken.
    #[getter]
    fn step_count(&self) -> u64 {
        self.n
    }
    /// The scenario's step [s].
    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt
    }
    /// The scenario's duration [s].
    #[getter]
    fn duration(&self) -> f64 {
        self.sim.duration()
    }
    #[getter]
    fn n(&self) -> (usize, usize) {
        (self.sim.model.arms[0].n, self.sim.model.arms[1].n)
    }
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().stacked(py, &self.x.q)
    }
    #[getter]
    fn qd<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().stacked(py, &self.x.qd)
    }
    /// The applied torques of the evaluation at the current state.
    #[getter]
    fn tau<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().stacked(py, &self.eval.tau)
    }
    /// One step.
    fn step(&mut self, py: Python<'_>) -> PyResult<()> {
        self.steps(py, 1)
    }
    /// Steps until the time reaches `t` (the steps whose end is at or before `t`, within
    /// half a step).
    fn run_until(&mut self, py: Python<'_>, t: f64) -> PyResult<()> {
        if !t.is_finite() {
            return Err(PyValueError::new_err(format!("t: must be finite, got {t}")));
        }
        let target = ((t / self.sim.dt) + 1e-9).floor();
        let count = (target as i128 - self.n as i128).max(0) as u64;
        self.steps(py, count)
    }
    fn mass_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().mass_matrix(py)
    }
    fn gravity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().per_arm(py, &self.data.gravity_torque)
    }
    fn bias<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().per_arm(py, &self.data.bias)
    }
    fn jacobian<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().jacobian(py)
    }
    fn jacobians<'py>(&self, py: Python<'py>) -> MatrixPair<'py> {
        let q = self.quantities();
        (q.arm_jacobian(py, 0), q.arm_jacobian(py, 1))
    }
    fn grasp_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().grasp(py, Grasp::W)
    }
    fn w_plus<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().grasp(py, Grasp::WPlus)
    }
    fn v<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().grasp(py, Grasp::V)
    }
    fn v_plus<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.quantities().grasp(py, Grasp::VPlus)
    }
    /// The 12 contact wrenches h at the current state under the law (12,) [N; N m].
    fn contact_wrenches<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.eval.accel.h.as_slice())
    }
    /// h_int = V^+ h (6,).
    fn h_int<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.eval.h_int.as_slice())
    }
    /// The joint accelerations at the current state under the law.
    fn accelerations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.quantities().stacked(py, &self.eval.accel.qdd)
    }
    fn errors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.eval.action.e.as_slice())
    }
    fn taskspace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities().taskspace(py)
    }
    fn object_pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities().object_pose(py)
    }
    fn lyapunov(&self) -> f64 {
        self.quantities().lyapunov()
    }
    fn law<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.quantities().law(py)
    }
    /// Times the user's law was called (0 without one).
    fn law_calls(&self) -> u64 {
        match &self.law {
            None => 0,
            Some(UserLaw::Continuous(l)) => l.calls,
            Some(UserLaw::Held(h)) => h.law.calls,
        }
    }
}

/// Builds a result from a run's JSON (the job service's), for the client.
#[pyfunction]
fn result_from_json(json: &str) -> PyResult<RunResult> {
    let result: SimResult = serde_json::from_str(json)
        .map_err(|e| PyValueError::new_err(format!("not a coopsim-result-v1 document: {e}")))?;
    Ok(RunResult { result })
}

/// The lanes a sweep's batches have by default on this build (4 with AVX, else 2), as
/// `coopsim sweep --lanes`.
#[pyfunction]
fn default_lanes() -> usize {
    coopsim_sim::sim::batch::BATCH_LANES
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(preset_names, m)?)?;
    m.add_function(wrap_pyfunction!(preset, m)?)?;
    m.add_function(wrap_pyfunction!(check_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(compile_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(apply_overrides, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(run_sweep, m)?)?;
    m.add_function(wrap_pyfunction!(result_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(default_lanes, m)?)?;
    m.add_class::<RunResult>()?;
    m.add_class::<NativeSimulation>()?;
    m.add_class::<LawContext>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
