//! Bindings of `baselines`: the observability planner and the simple policies, acting on
//! the agent-side view of a core env or of one env of a batch.

use crate::batch::PyBatch;
use crate::env::PyEnv;
use crate::error::{VortexGymError, detached, to_py};
use baselines::planner::{ObservabilityPlanner, Plan, PlannerConfig};
use baselines::policy::{FixedPolicy, RandomPolicy};
use baselines::{Policy, parse_policy};
use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;

/// The scenarios with a shipped formation table (`ce:` / `bayes:` specs).
#[pyfunction]
pub fn formation_tables() -> Vec<&'static str> {
    baselines::FormationTable::shipped()
}

/// A baseline policy (the Rust core of `vortex_gym.baselines`).
///
/// Built with `Policy.planner(config_json=None)`, `Policy.fixed(rho, radius)`,
/// `Policy.random(seed)` or `Policy.parse(spec)` (`"planner"`, `"planner:METRIC"`,
/// `"fixed:RHO,R"`, `"random[:SEED]"`, `"ce:TABLE"`, `"bayes:TABLE"`, `"eig[:K]"`,
/// `"planner_avg[:K]"`: `baselines::parse_policy`).
#[pyclass(name = "Policy", module = "vortex_gym._core")]
pub struct PyPolicy {
    /// `dyn Policy` is `Send`, not `Sync`: the mutex makes the Python object shareable (the
    /// GIL / `&mut self` already serialise calls, so it is never contended).
    inner: Mutex<Box<dyn Policy>>,
}

impl PyPolicy {
    fn wrap(policy: Box<dyn Policy>) -> Self {
        Self { inner: Mutex::new(policy) }
    }

    fn policy(&mut self) -> &mut Box<dyn Policy> {
        self.inner.get_mut().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

fn plan_dict<'py>(py: Python<'py>, plan: &Plan) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&baselines::planner::CandidateResult) -> f64| {
        PyArray1::from_vec(py, plan.candidates.iter().map(f).collect::<Vec<f64>>())
    };
    d.set_item("time", plan.time)?;
    d.set_item("estimate", PyArray1::from_slice(py, &plan.estimate))?;
    d.set_item("metric", plan.metric.name())?;
    d.set_item("rho", col(&|c| c.rho))?;
    d.set_item("radius", col(&|c| c.radius))?;
    d.set_item("xi", col(&|c| c.metrics.xi))?;
    d.set_item("score", col(&|c| c.score))?;
    d.set_item("chosen", plan.chosen)?;
    d.set_item("fallback", plan.fallback)?;
    d.set_item("action", PyArray1::from_slice(py, plan.action.as_slice()))?;
    Ok(d)
}

#[pymethods]
impl PyPolicy {
    /// The paper's observability planner (Table 1); `config_json` overrides its settings.
    #[staticmethod]
    #[pyo3(signature = (config_json = None))]
    fn planner(config_json: Option<&str>) -> PyResult<Self> {
        let cfg = match config_json {
            None => PlannerConfig::paper(),
            Some(text) => {
                let value: serde_json::Value = serde_json::from_str(text)
                    .map_err(|e| to_py(env_core::Error::Parse { format: "JSON", message: e.to_string() }))?;
                env_core::config::with_overrides(&PlannerConfig::paper(), &value).map_err(to_py)?
            }
        };
        let planner = ObservabilityPlanner::new(cfg).map_err(to_py)?;
        Ok(Self::wrap(Box::new(planner)))
    }

    /// Always the formation `(rho, radius)` (physical units).
    #[staticmethod]
    fn fixed(rho: f64, radius: f64) -> PyResult<Self> {
        Ok(Self::wrap(Box::new(FixedPolicy::new(rho, radius).map_err(to_py)?)))
    }

    /// Uniform random actions, reproducible from `seed`.
    #[staticmethod]
    #[pyo3(signature = (seed = 0))]
    fn random(seed: u64) -> Self {
        Self::wrap(Box::new(RandomPolicy::new(seed)))
    }

    /// A policy from its command-line spec.
    #[staticmethod]
    fn parse(spec: &str) -> PyResult<Self> {
        Ok(Self::wrap(parse_policy(spec).map_err(to_py)?))
    }

    /// The policy's name.
    #[getter]
    fn name(&mut self) -> String {
        self.policy().name()
    }

    /// Starts an episode (random policies restart their stream from `seed`).
    #[pyo3(signature = (seed = None))]
    fn reset(&mut self, seed: Option<u64>) {
        self.policy().reset(seed);
    }

    /// The action for `env` now (its agent-side view; never the truth).
    fn act_env<'py>(
        &mut self,
        py: Python<'py>,
        env: PyRef<'py, PyEnv>,
        obs: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let obs = obs.as_slice()?;
        let view = env.inner.agent_view();
        let policy = self.policy();
        let a = detached(py, move || policy.act(obs, &view))?;
        Ok(PyArray1::from_slice(py, a.as_slice()))
    }

    /// The action for env `i` of `batch` now.
    fn act_batch<'py>(
        &mut self,
        py: Python<'py>,
        batch: PyRef<'py, PyBatch>,
        i: usize,
        obs: PyReadonlyArray1<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let envs = batch.inner.envs();
        let env = envs.get(i).ok_or_else(|| {
            VortexGymError::new_err(format!("env index {i} out of range 0..{}", envs.len()))
        })?;
        let obs = obs.as_slice()?;
        let view = env.agent_view();
        let policy = self.policy();
        let a = detached(py, move || policy.act(obs, &view))?;
        Ok(PyArray1::from_slice(py, a.as_slice()))
    }

    /// The planner's last analysis (a dict of arrays: rho, radius, xi, score, chosen,
    /// fallback, action, ...), or None for other policies / before the first call.
    fn last_plan<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.policy().last_plan().map(|p| plan_dict(py, p)).transpose()
    }

    fn __repr__(&mut self) -> String {
        format!("Policy({})", self.policy().name())
    }
}
