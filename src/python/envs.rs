//! `CoreEnv` (one episode) and `CoreBatch` (many, stepped with the GIL released).

use super::PyScenario;
use super::convert;
use super::errors::{IntoPy, borrow, borrow_mut, detach};
use crate::env::Batch;
use crate::env::{AGENT_FEATURES, Env, EnvConfig, REWARD_TERM_COUNT, REWARD_TERMS};
use crate::model::metrics::{METRIC_COUNT, METRIC_NAMES, metrics_vector};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Arc;

fn config(cfg: &Bound<'_, PyAny>, scenario: Option<&PyScenario>) -> PyResult<EnvConfig> {
    let v = convert::to_value(cfg, "").py()?;
    EnvConfig::from_value(&v, scenario.map(|s| s.inner.clone())).py()
}

/// Largest thread count of a batch.
const MAX_THREADS: i128 = 1024;

/// Warn when the first episode of a random field got none of the field's obstacles
/// (`crate::presets::obstacle_note`: the formation leaves them no room).
fn warn_field(py: Python<'_>, env: &Env) -> PyResult<()> {
    if let crate::env::Source::Random { formation, field } = &env.config().source
        && let Some(note) = crate::presets::obstacle_note(&env.scenario, formation, field)
    {
        super::warn(py, &note)?;
    }
    Ok(())
}

fn seed_arg(seed: Option<&Bound<'_, PyAny>>) -> PyResult<Option<u64>> {
    match seed {
        Some(s) if !s.is_none() => Ok(Some(
            convert::int_arg(s, "seed", 0, u64::MAX as i128)? as u64
        )),
        _ => Ok(None),
    }
}

fn metrics_py<'py>(
    py: Python<'py>,
    m: &crate::model::metrics::Metrics,
) -> PyResult<Bound<'py, PyDict>> {
    super::metrics_dict(py, m)
}

fn xy<'py>(py: Python<'py>, a: &[Vec<f64>; 2]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = a[0].len();
    let v: Vec<f64> = (0..n).flat_map(|i| [a[0][i], a[1][i]]).collect();
    v.into_pyarray(py).reshape([n, 2])
}

/// Largest number of action values of one episode kept for pickling (40 MB).
const MAX_LOGGED_ACTIONS: usize = 10_000_000;

/// How an environment reached its current state, in terms of its public API: the last
/// seeded reset (None: none since construction), the unseeded resets since, and the
/// actions of the current episode. Replaying it on a new environment of the same
/// configuration gives the same state bit for bit (the engine is deterministic), whatever
/// the integrator and the metrics keep inside; pickling relies on it.
#[derive(Debug, Clone, Default)]
struct History {
    base: Option<u64>,
    draws: u64,
    actions: Vec<f32>,
    /// The episode is longer than [`MAX_LOGGED_ACTIONS`], or a step failed midway.
    unreplayable: Option<String>,
}

impl History {
    fn reset(&mut self, seed: Option<u64>) {
        match seed {
            Some(s) => {
                self.base = Some(s);
                self.draws = 0;
            }
            None => self.draws += 1,
        }
        self.actions.clear();
        self.unreplayable = None;
    }

    fn record(&mut self, a: &[f32]) {
        if self.unreplayable.is_some() {
            return;
        }
        if self.actions.len() + a.len() > MAX_LOGGED_ACTIONS {
            self.actions = Vec::new();
            self.unreplayable = Some(format!(
                "the episode has more than {MAX_LOGGED_ACTIONS} action values; reset it first"
            ));
        } else {
            self.actions.extend_from_slice(a);
        }
    }

    fn replay(&self, env: &mut Env) -> crate::Result<()> {
        env.reset_after(self.base, self.draws)?;
        let ad = env.config().act_dim();
        for a in self.actions.chunks(ad.max(1)) {
            env.step(a)?;
        }
        Ok(())
    }

    fn to_py<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        if let Some(why) = &self.unreplayable {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "cannot pickle this environment: {why} (copy.deepcopy works)"
            )));
        }
        let bytes: Vec<u8> = self.actions.iter().flat_map(|a| a.to_le_bytes()).collect();
        (self.base, self.draws, pyo3::types::PyBytes::new(py, &bytes))
            .into_pyobject(py)
            .map(|t| t.into_any())
    }

    fn from_py(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (base, draws, bytes): (Option<u64>, u64, Vec<u8>) = obj.extract()?;
        if bytes.len() % 4 != 0 {
            return Err(pyo3::exceptions::PyValueError::new_err(
                "pickled environment: corrupt action log",
            ));
        }
        let actions = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(History {
            base,
            draws,
            actions,
            unreplayable: None,
        })
    }
}

/// One environment (one episode at a time).
#[pyclass(name = "CoreEnv", module = "fvsa_env._core")]
pub struct PyEnv {
    env: Env,
    cfg: Py<PyAny>,
    fixed: Option<PyScenario>,
    hist: History,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (cfg, scenario=None))]
    fn new(cfg: &Bound<'_, PyAny>, scenario: Option<PyRef<'_, PyScenario>>) -> PyResult<Self> {
        let config = config(cfg, scenario.as_deref())?;
        let env = crate::interrupt::owned(|| Env::new(Arc::new(config))).py()?;
        warn_field(cfg.py(), &env)?;
        Ok(PyEnv {
            env,
            cfg: cfg.clone().unbind(),
            fixed: scenario.map(|s| s.clone()),
            hist: History::default(),
        })
    }

    /// An exact, independent copy (the episode continues identically in both).
    fn __copy__(slf: &Bound<'_, Self>, py: Python<'_>) -> PyResult<Self> {
        let me = borrow(slf)?;
        Ok(PyEnv {
            env: me.env.clone(),
            cfg: me.cfg.clone_ref(py),
            fixed: me.fixed.clone(),
            hist: me.hist.clone(),
        })
    }

    fn __deepcopy__(
        slf: &Bound<'_, Self>,
        py: Python<'_>,
        _memo: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        Self::__copy__(slf, py)
    }

    /// Pickle as (config, scenario, history): unpickling replays the history.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let me = borrow(slf)?;
        let restore = py.get_type::<PyEnv>().getattr("_restore")?;
        let args = (me.cfg.clone_ref(py), me.fixed.clone(), me.hist.to_py(py)?);
        (restore, args).into_pyobject(py).map(|t| t.into_any())
    }

    #[staticmethod]
    #[pyo3(signature = (cfg, scenario, history))]
    fn _restore(
        py: Python<'_>,
        cfg: &Bound<'_, PyAny>,
        scenario: Option<PyRef<'_, PyScenario>>,
        history: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let mut me = Self::new(cfg, scenario)?;
        let hist = History::from_py(history)?;
        let env = &mut me.env;
        detach(py, || hist.replay(env)).py()?;
        me.hist = hist;
        Ok(me)
    }

    /// Start an episode; returns the observation.
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let mut me = borrow_mut(slf)?;
        let seed = seed_arg(seed)?;
        let env = &mut me.env;
        super::errors::detach(py, || env.reset(seed)).py()?;
        me.hist.reset(seed);
        let mut o = vec![0.0f32; me.env.config().obs_dim()];
        me.env.observe(&mut o);
        Ok(o.into_pyarray(py))
    }

    /// One control step: (obs, reward, terminated, success, collided, terms, contacts), contacts
    /// the contact events of the episode so far.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        bool,
        [f64; REWARD_TERM_COUNT],
        u64,
    )> {
        let mut me = borrow_mut(slf)?;
        let a = action.as_slice()?;
        me.env.check_action(a).py()?;
        let env = &mut me.env;
        // the GIL is released while the engine steps (a long control step does not stop
        // the process's other threads; another call on this env meanwhile is refused)
        let out = match super::errors::detach(py, || env.step(a)) {
            Ok(out) => out,
            Err(e) => {
                me.hist.unreplayable = Some(format!("a step failed: {e}"));
                return Err(super::errors::to_py(e));
            }
        };
        me.hist.record(a);
        let mut o = vec![0.0f32; me.env.config().obs_dim()];
        me.env.observe(&mut o);
        Ok((
            o.into_pyarray(py),
            out.reward,
            out.terminated,
            out.success,
            out.collided,
            out.terms,
            out.contacts,
        ))
    }

    /// Every agent's goal error and velocity, scaled and clipped like the observation:
    /// (e_x, e_y, v_x, v_y) per agent, agent order, flat.
    fn agent_features<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let me = borrow(slf)?;
        let mut o = vec![0.0f32; me.env.model.n * AGENT_FEATURES];
        me.env.agent_features(&mut o);
        Ok(o.into_pyarray(py))
    }

    /// The current observation.
    fn observe<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let me = borrow(slf)?;
        let mut o = vec![0.0f32; me.env.config().obs_dim()];
        me.env.observe(&mut o);
        Ok(o.into_pyarray(py))
    }

    /// The episode's metrics so far.
    fn metrics<'py>(slf: &Bound<'py, Self>, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let me = borrow(slf)?;
        metrics_py(py, &me.env.metrics())
    }

    /// Last sample: (agents in obstacle, pairs in contact, formation error, max goal error, max speed, min clearance).
    fn last_sample(slf: &Bound<'_, Self>) -> PyResult<(u32, u32, f64, f64, f64, f64)> {
        let me = borrow(slf)?;
        let s = me.env.last_sample();
        Ok((
            s.agents_in_obstacle,
            s.pairs_in_contact,
            s.formation_error,
            s.max_goal_error,
            s.max_speed,
            s.min_clearance,
        ))
    }

    #[getter]
    fn obs_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.config().obs_dim())
    }
    #[getter]
    fn obs_per_slot(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.config().obs_per_slot())
    }
    #[getter]
    fn act_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.config().act_dim())
    }
    #[getter]
    fn n_slots(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.config().slots)
    }
    /// Agent index per slot (-1 for padding).
    #[getter]
    fn slot_agents(slf: &Bound<'_, Self>) -> PyResult<Vec<i64>> {
        let me = borrow(slf)?;
        Ok(me
            .env
            .slots
            .iter()
            .map(|&i| i.map_or(-1, |i| i as i64))
            .collect())
    }
    #[getter]
    fn n(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.model.n)
    }
    #[getter]
    fn steps(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.steps)
    }
    #[getter]
    fn time(slf: &Bound<'_, Self>) -> PyResult<f64> {
        let me = borrow(slf)?;
        Ok(me.env.state.t)
    }
    /// Steps in the scenario's duration (round(duration/dt)).
    #[getter]
    fn horizon(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.scenario.steps())
    }
    #[getter]
    fn episode_seed(slf: &Bound<'_, Self>) -> PyResult<u64> {
        let me = borrow(slf)?;
        Ok(me.env.episode_seed)
    }
    #[getter]
    fn last_substeps(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.env.last_substeps())
    }
    #[getter]
    fn scenario(slf: &Bound<'_, Self>) -> PyResult<PyScenario> {
        let me = borrow(slf)?;
        Ok(PyScenario::of_episode(&me.env))
    }
    #[getter]
    fn positions<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        xy(py, &me.env.state.x)
    }
    #[getter]
    fn velocities<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        xy(py, &me.env.state.v)
    }
    #[getter]
    fn goals<'py>(slf: &Bound<'py, Self>, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        xy(py, &me.env.model.goal)
    }
    /// The analytic ν per agent now (0 for agents without avoidance).
    #[getter]
    fn nu<'py>(slf: &Bound<'py, Self>, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let me = borrow(slf)?;
        let m = &me.env.model;
        Ok((0..m.n)
            .map(|i| m.nu(i, me.env.state.pos(i)))
            .collect::<Vec<_>>()
            .into_pyarray(py))
    }
}

/// N environments stepped together (GIL released, threads across environments).
#[pyclass(name = "CoreBatch", module = "fvsa_env._core")]
pub struct PyBatch {
    batch: Batch,
    cfg: Py<PyAny>,
    fixed: Option<PyScenario>,
    threads: usize,
    hist: Vec<History>,
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (cfg, num_envs, scenario=None, threads=None, max_episode_steps=None))]
    fn new(
        cfg: &Bound<'_, PyAny>,
        num_envs: &Bound<'_, PyAny>,
        scenario: Option<PyRef<'_, PyScenario>>,
        threads: Option<&Bound<'_, PyAny>>,
        max_episode_steps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let num_envs = convert::int_arg(
            num_envs,
            "num_envs",
            1,
            crate::scenario::limits::MAX_ENVS as i128,
        )? as usize;
        let threads = match threads {
            Some(t) if !t.is_none() => convert::int_arg(t, "threads", 0, MAX_THREADS)? as usize,
            _ => 0,
        };
        let max_episode_steps = match max_episode_steps {
            Some(m) if !m.is_none() => Some(convert::int_arg(
                m,
                "max_episode_steps",
                1,
                crate::scenario::limits::MAX_STEPS as i128,
            )? as usize),
            _ => None,
        };
        let config = config(cfg, scenario.as_deref())?;
        let batch = detach(cfg.py(), || {
            Batch::new(config, num_envs, threads, max_episode_steps)
        })
        .py()?;
        warn_field(cfg.py(), batch.env(0))?;
        Ok(PyBatch {
            batch,
            cfg: cfg.clone().unbind(),
            fixed: scenario.map(|s| s.clone()),
            threads,
            hist: vec![History::default(); num_envs],
        })
    }

    /// An exact, independent copy (every sub-environment continues identically).
    fn __copy__(slf: &Bound<'_, Self>, py: Python<'_>) -> PyResult<Self> {
        let me = borrow(slf)?;
        let b = &me.batch;
        let envs = (0..b.len()).map(|i| b.env(i).clone()).collect();
        let needs = (0..b.len()).map(|i| b.needs_reset(i)).collect();
        let cfg = Arc::new(b.config().clone());
        let mut batch = Batch::from_envs(cfg, envs, needs, me.threads, b.max_steps()).py()?;
        batch.set_simd(b.simd());
        Ok(PyBatch {
            batch,
            cfg: me.cfg.clone_ref(py),
            fixed: me.fixed.clone(),
            threads: me.threads,
            hist: me.hist.clone(),
        })
    }

    fn __deepcopy__(
        slf: &Bound<'_, Self>,
        py: Python<'_>,
        _memo: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        Self::__copy__(slf, py)
    }

    /// Pickle as (config, scenario, threads, time limit, histories, pending resets).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyAny>> {
        let py = slf.py();
        let me = borrow(slf)?;
        let restore = py.get_type::<PyBatch>().getattr("_restore")?;
        let hist = me
            .hist
            .iter()
            .map(|h| h.to_py(py))
            .collect::<PyResult<Vec<_>>>()?;
        let needs: Vec<bool> = (0..me.batch.len())
            .map(|i| me.batch.needs_reset(i))
            .collect();
        let args = (
            me.cfg.clone_ref(py),
            me.fixed.clone(),
            me.threads,
            me.batch.max_steps(),
            hist,
            needs,
        );
        (restore, args).into_pyobject(py).map(|t| t.into_any())
    }

    #[staticmethod]
    fn _restore(
        py: Python<'_>,
        cfg: &Bound<'_, PyAny>,
        scenario: Option<PyRef<'_, PyScenario>>,
        threads: usize,
        max_episode_steps: Option<usize>,
        histories: Vec<Bound<'_, PyAny>>,
        needs_reset: Vec<bool>,
    ) -> PyResult<Self> {
        let config = Arc::new(config(cfg, scenario.as_deref())?);
        let hist = histories
            .iter()
            .map(History::from_py)
            .collect::<PyResult<Vec<_>>>()?;
        if hist.is_empty() || hist.len() != needs_reset.len() {
            return Err(pyo3::exceptions::PyValueError::new_err(
                "pickled batch: corrupt state",
            ));
        }
        // replayed on this thread, not the pool's: allocations stay in one malloc arena,
        // so repeated pickles keep the RSS flat (benchmarks/soak.py)
        let envs = detach(py, || {
            hist.iter()
                .map(|h| {
                    let mut e = Env::new(config.clone())?;
                    h.replay(&mut e)?;
                    Ok(e)
                })
                .collect::<crate::Result<Vec<_>>>()
        })
        .py()?;
        Ok(PyBatch {
            batch: Batch::from_envs(config, envs, needs_reset, threads, max_episode_steps).py()?,
            cfg: cfg.clone().unbind(),
            fixed: scenario.map(|s| s.clone()),
            threads,
            hist,
        })
    }

    /// The episode seed of every sub-environment's current episode.
    fn episode_seeds<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray1<u64>>> {
        let me = borrow(slf)?;
        Ok((0..me.batch.len())
            .map(|i| me.batch.env(i).episode_seed)
            .collect::<Vec<_>>()
            .into_pyarray(py))
    }

    /// Reset all: sub-env i gets seed + i. Returns obs (N, obs_dim).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let mut me = borrow_mut(slf)?;
        let seed = seed_arg(seed)?;
        let n = me.batch.len();
        let od = me.batch.config().obs_dim();
        let b = &mut me.batch;
        let obs = detach(py, || b.reset(seed)).py()?;
        for (i, h) in me.hist.iter_mut().enumerate() {
            h.reset(seed.map(|s| s + i as u64));
        }
        obs.into_pyarray(py).reshape([n, od])
    }

    /// Step all. Returns a dict of arrays: obs, reward, terminated, truncated, success,
    /// reset, ended, terms (N, 6), metrics (N, METRIC_COUNT; NaN rows where no episode ended).
    fn step<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mut me = borrow_mut(slf)?;
        let n = me.batch.len();
        let od = me.batch.config().obs_dim();
        let ad = me.batch.config().act_dim();
        let shape = actions.shape();
        if shape != [n, ad] {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "actions: must have shape ({n}, {ad}), got {shape:?}"
            )));
        }
        let a = actions.as_slice()?;
        let needs_before: Vec<bool> = (0..n).map(|i| me.batch.needs_reset(i)).collect();
        let b = &mut me.batch;
        let out = match detach(py, || b.step(a)) {
            Ok(out) => out,
            Err(crate::Error::Interrupted) => {
                // Ctrl-C: no replay of every episode (it would take as long as they did);
                // the sub-environments stopped mid-step, and the batch needs a reset
                for h in &mut me.hist {
                    h.unreplayable = Some("a step was interrupted; reset the batch".into());
                }
                return Err(super::errors::to_py(crate::Error::Interrupted));
            }
            Err(e) => {
                // Some sub-environments may have advanced before one failed: put every one
                // back where it was (replaying its history), so a failed step changes nothing.
                if let Err(why) = me.rebuild(py, needs_before) {
                    for h in &mut me.hist {
                        h.unreplayable = Some(format!("a step failed: {e}; {why}"));
                    }
                }
                return Err(super::errors::to_py(e));
            }
        };
        for (i, h) in me.hist.iter_mut().enumerate() {
            if out.reset[i] {
                h.reset(None);
            } else {
                h.record(&a[i * ad..(i + 1) * ad]);
            }
        }
        let d = PyDict::new(py);
        d.set_item("obs", out.obs.into_pyarray(py).reshape([n, od])?)?;
        d.set_item("reward", out.reward.into_pyarray(py))?;
        d.set_item("terminated", out.terminated.into_pyarray(py))?;
        d.set_item("truncated", out.truncated.into_pyarray(py))?;
        d.set_item("success", out.success.into_pyarray(py))?;
        d.set_item("collided", out.collided.into_pyarray(py))?;
        d.set_item("contacts", out.contacts.into_pyarray(py))?;
        d.set_item("reset", out.reset.into_pyarray(py))?;
        d.set_item("ended", out.ended.into_pyarray(py))?;
        d.set_item(
            "terms",
            out.terms.into_pyarray(py).reshape([n, REWARD_TERM_COUNT])?,
        )?;
        d.set_item(
            "metrics",
            out.metrics.into_pyarray(py).reshape([n, METRIC_COUNT])?,
        )?;
        Ok(d)
    }

    /// Reset now where `mask` is true; returns every sub-env's observation (N, obs_dim).
    fn reset_where<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        mask: PyReadonlyArray1<'py, bool>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let mut me = borrow_mut(slf)?;
        let n = me.batch.len();
        let od = me.batch.config().obs_dim();
        let m = mask.as_slice()?;
        let b = &mut me.batch;
        let obs = detach(py, || b.reset_where(m)).py()?;
        for (h, &reset) in me.hist.iter_mut().zip(m) {
            if reset {
                h.reset(None);
            }
        }
        obs.into_pyarray(py).reshape([n, od])
    }

    /// The estimated memory of the batch (bytes), checked against the available memory
    /// before it was built.
    fn memory_estimate(slf: &Bound<'_, Self>) -> PyResult<f64> {
        Ok(borrow(slf)?.batch.memory_estimate())
    }

    fn __len__(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.len())
    }
    #[getter]
    fn obs_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.config().obs_dim())
    }
    /// The instruction set the batch integrates with: "scalar" (one environment at a time),
    /// "avx2" (4 SIMD lanes) or "avx512" (8), chosen at run time (`FVSA_SIMD` overrides).
    #[getter]
    fn simd(slf: &Bound<'_, Self>) -> PyResult<&'static str> {
        let me = borrow(slf)?;
        Ok(me.batch.simd().name())
    }
    /// Environments integrated side by side at that level (1, 4 or 8).
    #[getter]
    fn lanes(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.simd().lanes())
    }
    #[getter]
    fn obs_per_slot(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.config().obs_per_slot())
    }
    #[getter]
    fn act_dim(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.config().act_dim())
    }
    #[getter]
    fn n_slots(slf: &Bound<'_, Self>) -> PyResult<usize> {
        let me = borrow(slf)?;
        Ok(me.batch.config().slots)
    }
    /// Scenario of sub-env i.
    fn scenario(slf: &Bound<'_, Self>, i: usize) -> PyResult<PyScenario> {
        let me = borrow(slf)?;
        me.check(i)?;
        Ok(PyScenario::of_episode(me.batch.env(i)))
    }
    /// Positions of sub-env i, (n, 2).
    fn positions<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        me.check(i)?;
        xy(py, &me.batch.env(i).state.x)
    }
    /// Velocities of sub-env i, (n, 2).
    fn velocities<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        me.check(i)?;
        xy(py, &me.batch.env(i).state.v)
    }
    /// Slot → agent of sub-env i (-1 for padding).
    fn slot_agents(slf: &Bound<'_, Self>, i: usize) -> PyResult<Vec<i64>> {
        let me = borrow(slf)?;
        me.check(i)?;
        Ok(me
            .batch
            .env(i)
            .slots
            .iter()
            .map(|&a| a.map_or(-1, |a| a as i64))
            .collect())
    }
    /// Current metrics of sub-env i.
    fn metrics<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let me = borrow(slf)?;
        me.check(i)?;
        metrics_py(py, &me.batch.env(i).metrics())
    }
    /// Current metrics of every sub-env as (N, METRIC_COUNT).
    fn metrics_all<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let me = borrow(slf)?;
        let n = me.batch.len();
        let v: Vec<f64> = (0..n)
            .flat_map(|i| metrics_vector(&me.batch.env(i).metrics()))
            .collect();
        v.into_pyarray(py).reshape([n, METRIC_COUNT])
    }
}

impl PyBatch {
    /// Rebuild every sub-environment from its history (the state before the last step).
    fn rebuild(&mut self, py: Python<'_>, needs_reset: Vec<bool>) -> crate::Result<()> {
        if let Some(why) = self.hist.iter().find_map(|h| h.unreplayable.clone()) {
            return Err(crate::Error::value("batch", why));
        }
        let cfg = Arc::new(self.batch.config().clone());
        let hist = &self.hist;
        // on this thread, as in `_restore`: one malloc arena keeps the RSS flat
        let envs = detach(py, || {
            hist.iter()
                .map(|h| {
                    let mut e = Env::new(cfg.clone())?;
                    h.replay(&mut e)?;
                    Ok(e)
                })
                .collect::<crate::Result<Vec<_>>>()
        })?;
        self.batch =
            Batch::from_envs(cfg, envs, needs_reset, self.threads, self.batch.max_steps())?;
        Ok(())
    }

    fn check(&self, i: usize) -> PyResult<()> {
        if i >= self.batch.len() {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "env index {i} out of range (num_envs = {})",
                self.batch.len()
            )));
        }
        Ok(())
    }
}

/// The env keyword arguments with their defaults, in order (None: the engine decides).
#[pyfunction]
fn env_defaults<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in crate::env::env_defaults() {
        d.set_item(k, convert::to_py(py, &v)?)?;
    }
    Ok(d)
}

/// The analytic gains {nu_gain, alpha, b} for a formation and field preset (names; anything
/// else gets the tuned table's default entry).
#[pyfunction]
fn tuned_gains<'py>(
    py: Python<'py>,
    formation: &Bound<'py, PyAny>,
    field: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let name = |x: &Bound<'py, PyAny>| x.extract::<String>().ok();
    let c = crate::presets::tuned_gains(name(formation).as_deref(), name(field).as_deref());
    let d = PyDict::new(py);
    d.set_item("nu_gain", c.nu_gain)?;
    d.set_item("alpha", c.alpha)?;
    d.set_item("b", c.b)?;
    Ok(d)
}

/// The `formation/field` presets with gains of their own in the tuned table.
#[pyfunction]
fn tuned_presets() -> Vec<String> {
    crate::presets::tuned_presets()
}

/// Register the classes and constants.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_class::<PyBatch>()?;
    m.add("REWARD_TERMS", REWARD_TERMS.to_vec())?;
    m.add("METRIC_NAMES", METRIC_NAMES.to_vec())?;
    m.add("METRIC_INFO", crate::model::metrics::METRIC_INFO.to_vec())?;
    m.add("METRIC_KINDS", crate::model::metrics::METRIC_KINDS.to_vec())?;
    m.add("OBS_BOUND", crate::env::OBS_BOUND)?;
    // the observation's scales (a feature is its quantity divided by the scale)
    let scales = pyo3::types::PyDict::new(m.py());
    scales.set_item("length", crate::env::OBS_LENGTH_SCALE)?;
    scales.set_item("speed", crate::env::OBS_SPEED_SCALE)?;
    scales.set_item("combined", crate::env::OBS_COMBINED_SCALE)?;
    scales.set_item("nu", crate::env::OBS_NU_SCALE)?;
    scales.set_item("size", crate::env::OBS_SIZE_SCALE)?;
    m.add("OBS_SCALES", scales)?;
    // each action mode's residual per unit action when the env's residual_scale is not given
    let residual = PyDict::new(m.py());
    residual.set_item("nu", crate::env::DEFAULT_NU_RESIDUAL_SCALE)?;
    residual.set_item("accel", crate::env::DEFAULT_ACCEL_RESIDUAL_SCALE)?;
    m.add("RESIDUAL_SCALES", residual)?;
    // the observation's layout: every feature's name, offset and width
    let layout = PyDict::new(m.py());
    for (part, features) in [
        ("slot", crate::env::OBS_SLOT_FEATURES),
        ("obstacle", crate::env::OBS_OBSTACLE_FEATURES),
    ] {
        let d = PyDict::new(m.py());
        for &(name, offset, width) in features {
            d.set_item(name, (offset, width))?;
        }
        layout.set_item(part, d)?;
    }
    layout.set_item("base", crate::env::OBS_BASE)?;
    layout.set_item("per_obstacle", crate::env::OBS_PER_OBSTACLE)?;
    m.add("OBS_LAYOUT", layout)?;
    m.add(
        "FORMATION_PRESETS",
        crate::presets::FORMATION_PRESETS.to_vec(),
    )?;
    m.add("FIELD_PRESETS", crate::presets::FIELD_PRESETS.to_vec())?;
    m.add("AGENT_FEATURES", AGENT_FEATURES)?;
    m.add("MAX_EPISODE_STEPS", crate::env::DEFAULT_MAX_EPISODE_STEPS)?;
    // the integrator's tableaux, for cost models that follow their structure: every pair by
    // its `sim.method` name, and the default pair's
    let all = PyDict::new(m.py());
    all.set_item(crate::ARK3.name, pair_dict(m.py(), &crate::ARK3)?)?;
    all.set_item(crate::ARK4.name, pair_dict(m.py(), &crate::ARK4)?)?;
    all.set_item(crate::ARK5.name, pair_dict(m.py(), &crate::ARK5)?)?;
    m.add(
        "ARK_TABLEAU",
        all.get_item(crate::scenario::DEFAULT_METHOD.name())?,
    )?;
    m.add("ARK_TABLEAUS", all)?;
    m.add_function(wrap_pyfunction!(env_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(tuned_gains, m)?)?;
    m.add_function(wrap_pyfunction!(tuned_presets, m)?)?;
    Ok(())
}

/// One ARK pair as a dict: its name, stages, orders, γ and the two tableaux.
fn pair_dict<'py, const S: usize>(
    py: Python<'py>,
    p: &crate::Pair<S>,
) -> PyResult<Bound<'py, PyDict>> {
    let t = PyDict::new(py);
    t.set_item("name", p.name)?;
    t.set_item("stages", S)?;
    t.set_item("order", p.order)?;
    t.set_item("embedded_order", p.embedded)?;
    t.set_item("gamma", p.gamma)?;
    t.set_item("ae", p.ae.map(|r| r.to_vec()).to_vec())?;
    t.set_item("ai", p.ai.map(|r| r.to_vec()).to_vec())?;
    Ok(t)
}
