//! The Python binding layer: the only code that knows PyO3. Exposed as `fvsa_env._core`.

mod convert;
mod envs;
mod errors;
mod serve;

use crate::model::formation::{Chain, coleaders};
use crate::model::sim;
use crate::scenario::Scenario;
use errors::IntoPy;
use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A validated scenario (immutable). Build it with `from_dict` or `from_text`.
#[pyclass(name = "CoreScenario", module = "fvsa_env._core", frozen)]
#[derive(Clone)]
pub struct PyScenario {
    pub(crate) inner: Scenario,
    /// Resolved co-leaders and chain orders, computed once.
    coleaders: Vec<usize>,
    chain_orders: (Vec<usize>, Vec<usize>),
}

impl PyScenario {
    pub(crate) fn wrap(inner: Scenario) -> Self {
        let chain = |axis| Chain::new(&inner.shape, axis, &inner.stiffness, &inner.damping).order;
        PyScenario {
            coleaders: coleaders(&inner.shape, &inner.coleaders),
            chain_orders: (chain(0), chain(1)),
            inner,
        }
    }

    /// The scenario of an episode whose model already holds its co-leaders and chains.
    pub(crate) fn of_episode(env: &crate::env::Env) -> Self {
        let [x, y] = &env.model.chains;
        PyScenario {
            inner: env.scenario.clone(),
            coleaders: env.model.coleaders.clone(),
            chain_orders: (x.order.clone(), y.order.clone()),
        }
    }
}

#[pymethods]
impl PyScenario {
    /// Validate a dict with the scenario keys.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        let v = convert::to_value(d, "").py()?;
        Ok(PyScenario::wrap(Scenario::from_value(&v).py()?))
    }

    /// Parse and validate TOML (`fmt="toml"`) or JSON (`fmt="json"`) text.
    #[staticmethod]
    fn from_text(text: &str, fmt: &str) -> PyResult<Self> {
        Ok(PyScenario::wrap(Scenario::from_text(text, fmt).py()?))
    }

    /// The canonical dict (every key, defaults filled in).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        convert::to_py(py, &self.inner.to_value())
    }

    /// TOML or JSON text.
    fn to_text(&self, fmt: &str) -> PyResult<String> {
        self.inner.to_text(fmt).py()
    }

    /// Number of agents.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }

    /// Co-leader indices (resolved).
    #[getter]
    fn coleaders(&self) -> Vec<usize> {
        self.coleaders.clone()
    }

    /// C_i, list of [x, y].
    #[getter]
    fn goals(&self) -> Vec<[f64; 2]> {
        self.inner.goals()
    }

    /// q_i(0), list of [x, y].
    #[getter]
    fn start_positions(&self) -> Vec<[f64; 2]> {
        self.inner.start_positions()
    }

    /// Chain orders (σ_X, σ_Y).
    #[getter]
    fn chain_orders(&self) -> (Vec<usize>, Vec<usize>) {
        self.chain_orders.clone()
    }

    /// The desired shape, list of [x, y] (m).
    #[getter]
    fn shape(&self) -> Vec<[f64; 2]> {
        self.inner.shape.clone()
    }

    /// Obstacles, list of (center [x, y], radius) (m).
    #[getter]
    fn obstacles(&self) -> Vec<([f64; 2], f64)> {
        self.inner
            .obstacles
            .iter()
            .map(|o| (o.center, o.radius))
            .collect()
    }

    /// The control step dt (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.sim.dt
    }

    /// The episode duration (s).
    #[getter]
    fn duration(&self) -> f64 {
        self.inner.sim.duration
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __getnewargs__(&self) -> PyResult<(String,)> {
        Ok((self.inner.to_value().to_json_string(),))
    }

    #[new]
    fn new(json: &str) -> PyResult<Self> {
        Self::from_text(json, "json")
    }
}

pub(crate) fn metrics_dict<'py>(
    py: Python<'py>,
    m: &crate::model::metrics::Metrics,
) -> PyResult<Bound<'py, PyDict>> {
    use crate::model::metrics::MetricValue;
    let d = PyDict::new(py);
    for (name, v) in m.entries() {
        match v {
            MetricValue::Real(x) => d.set_item(name, x)?,
            MetricValue::Count(k) => d.set_item(name, k)?,
            MetricValue::Maybe(x) => d.set_item(name, x)?,
        }
    }
    Ok(d)
}

/// Simulate the analytic closed loop. Returns a dict of numpy arrays and the metrics.
#[pyfunction]
#[pyo3(signature = (scenario, duration=None, dt=None, dense=false))]
fn simulate<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    duration: Option<f64>,
    dt: Option<f64>,
    dense: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let scn = scenario.inner.clone();
    let r = errors::detach(py, move || sim::simulate_dense(&scn, duration, dt, dense)).py()?;
    let n = r.n;
    let t1 = r.t.len();
    let d = PyDict::new(py);
    d.set_item("t", r.t.into_pyarray(py))?;
    let shape3 = [t1, n, 2];
    d.set_item("positions", r.positions.into_pyarray(py).reshape(shape3)?)?;
    d.set_item("velocities", r.velocities.into_pyarray(py).reshape(shape3)?)?;
    d.set_item("controls", r.controls.into_pyarray(py).reshape(shape3)?)?;
    d.set_item("goals", r.goals.into_pyarray(py).reshape([n, 2])?)?;
    let co: Bound<'py, PyArray1<i64>> = r
        .coleaders
        .iter()
        .map(|&i| i as i64)
        .collect::<Vec<_>>()
        .into_pyarray(py);
    d.set_item("coleaders", co)?;
    d.set_item("metrics", metrics_dict(py, &r.metrics)?)?;
    d.set_item("substeps", r.substeps)?;
    d.set_item("substeps_per_step", r.substeps_per_step.into_pyarray(py))?;
    if let Some(dn) = r.dense {
        let k = dn.t.len();
        d.set_item("dense_t", dn.t.into_pyarray(py))?;
        d.set_item(
            "dense_positions",
            dn.positions.into_pyarray(py).reshape([k, n, 2])?,
        )?;
        d.set_item(
            "dense_velocities",
            dn.velocities.into_pyarray(py).reshape([k, n, 2])?,
        )?;
    }
    Ok(d)
}

/// A random scenario: formation preset (name, shape or table), field preset (name or table).
#[pyfunction]
#[pyo3(signature = (seed, formation, field, n_agents=None, controller=None))]
fn random_scenario(
    seed: &Bound<'_, PyAny>,
    formation: &Bound<'_, PyAny>,
    field: &Bound<'_, PyAny>,
    n_agents: Option<&Bound<'_, PyAny>>,
    controller: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyScenario> {
    let seed = convert::int_arg(seed, "seed", 0, u64::MAX as i128)? as u64;
    let n_agents = match n_agents {
        Some(n) if !n.is_none() => Some(convert::int_arg(
            n,
            "n_agents",
            2,
            crate::scenario::limits::MAX_AGENTS as i128,
        )? as usize),
        _ => None,
    };
    let f = convert::to_value(formation, "formation").py()?;
    let fs = crate::presets::FormationSpec::from_value(&f, n_agents).py()?;
    let fl = convert::to_value(field, "field").py()?;
    let fd = crate::presets::FieldSpec::from_value(&fl).py()?;
    let ctl = match controller {
        Some(c) => {
            let v = convert::to_value(c, "controller").py()?;
            crate::scenario::Gains::from_value(&v, "controller", Default::default()).py()?
        }
        None => crate::scenario::Gains::default(),
    };
    let scn = crate::presets::random_scenario(seed, &fs, &fd, ctl).py()?;
    if let Some(note) = crate::presets::obstacle_note(&scn, &fs, &fd) {
        warn(formation.py(), &note)?;
    }
    Ok(PyScenario::wrap(scn))
}

/// A `UserWarning` with `message` (raised instead where warnings are errors).
pub(crate) fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    let text = std::ffi::CString::new(message.replace('\0', " ")).unwrap_or_default();
    let cat = py.get_type::<pyo3::exceptions::PyUserWarning>();
    PyErr::warn(py, &cat, &text, 1)
}

/// The best SIMD level this CPU has for the native batch: "scalar", "avx2" or "avx512"
/// (the batch uses "avx2" where available unless `FVSA_SIMD` says otherwise).
#[pyfunction]
fn simd_detected() -> &'static str {
    crate::Simd::detected().name()
}

/// The extension module `fvsa_env._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // NumPy's C API is loaded here, at import, not inside the first call that makes an array
    // (where a KeyboardInterrupt while numpy imports became a panic in rust-numpy)
    let _ = PyArray1::<f64>::zeros(m.py(), 0, false);
    crate::interrupt::set_hook(errors::check_signals);
    m.add_class::<PyScenario>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(random_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(simd_detected, m)?)?;
    envs::register(m)?;
    serve::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_AGENTS", crate::scenario::limits::MAX_AGENTS)?;
    Ok(())
}
