//! Bindings of `env_core::env`: one environment.

use crate::config;
use crate::error::{ActionError, detached, guarded, to_py};
use env_core::env::{Env, EnvSnapshot, ResetOptions, StepInfo};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString, PyTuple};

/// One vortex-sampling environment (the Rust core of `vortex_gym.VortexSamplingEnv`).
///
/// `Env(scenario="paper", config_path=None, overrides=None)`: `overrides` is a JSON object
/// of config fields merged into the scenario (or the file at `config_path`).
#[pyclass(name = "Env", module = "vortex_gym._core")]
pub struct PyEnv {
    pub(crate) inner: Env,
}

/// How one field of `StepInfo` is read: a float, an integer, or a parameter vector.
pub(crate) enum Field {
    /// A float (Python `float`; `float64` arrays in batches).
    Float(fn(&StepInfo) -> f64),
    /// A float computed only on request (absent from the dict when `None`; in batches
    /// present when any env has it, NaN for those that do not).
    OptFloat(fn(&StepInfo) -> Option<f64>),
    /// A count (Python `int`; `int64` arrays in batches).
    Int(fn(&StepInfo) -> i64),
    /// A parameter vector (`float64` arrays; `(n, M)` in batches).
    Vector(fn(&StepInfo) -> &[f64]),
}

/// The one table of the info fields, shared by single envs and batches: a field added to
/// `StepInfo` is added here only.
pub(crate) const INFO_FIELDS: [(&str, Field); 13] = [
    ("time", Field::Float(|i| i.time)),
    ("decision", Field::Int(|i| i.decision as i64)),
    ("truth", Field::Vector(|i| &i.truth)),
    ("map", Field::Vector(|i| &i.map)),
    ("rho", Field::Float(|i| i.rho)),
    ("radius", Field::Float(|i| i.radius)),
    ("action_clipped", Field::Int(|i| i64::from(i.action_clipped))),
    ("estimate_error", Field::Float(|i| i.estimate_error)),
    ("entropy", Field::Float(|i| i.entropy)),
    ("information_gain", Field::Float(|i| i.information_gain)),
    ("xi_true", Field::OptFloat(|i| i.xi_true)),
    ("saturated", Field::Int(|i| i.saturated as i64)),
    ("clipped", Field::Int(|i| i.clipped as i64)),
];

/// The info dict's keys as Python strings, made once per interpreter (a dict built per
/// step then allocates no key).
static INFO_KEYS: PyOnceLock<Vec<Py<PyString>>> = PyOnceLock::new();

/// [`INFO_FIELDS`] with their interned keys.
pub(crate) fn info_fields<'py>(py: Python<'py>) -> impl Iterator<Item = (&'py Py<PyString>, &'static Field)> {
    let keys = INFO_KEYS
        .get_or_init(py, || INFO_FIELDS.iter().map(|(n, _)| PyString::intern(py, n).unbind()).collect());
    keys.iter().zip(INFO_FIELDS.iter().map(|(_, f)| f))
}

/// The info dict of a reset or step.
pub fn info_dict<'py>(py: Python<'py>, info: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (key, field) in info_fields(py) {
        let name = key.bind(py);
        match field {
            Field::Float(f) => d.set_item(name, f(info))?,
            Field::OptFloat(f) => {
                if let Some(x) = f(info) {
                    d.set_item(name, x)?
                }
            }
            Field::Int(f) => d.set_item(name, f(info))?,
            Field::Vector(f) => d.set_item(name, PyArray1::from_slice(py, f(info)))?,
        }
    }
    Ok(d)
}

/// Extracts an action of shape `(action_dim,)` or raises `ActionError` naming the problem
/// (the values are checked by the env).
pub fn action_of(action: &PyReadonlyArray1<'_, f64>, action_dim: usize) -> PyResult<env_core::env::Action> {
    let a = action.as_slice().map_err(|_| ActionError::new_err("action: a contiguous array is needed"))?;
    if a.len() != action_dim {
        let what = if action_dim == 3 { "(rho, radius, turn)" } else { "(rho, radius)" };
        return Err(ActionError::new_err(format!(
            "invalid `action`: shape ({},): allowed shape ({action_dim},) = {what} in [-1, 1]",
            a.len()
        )));
    }
    env_core::env::Action::from_slice(a).map_err(to_py)
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (scenario = "paper", config_path = None, overrides = None))]
    fn new(
        py: Python<'_>,
        scenario: &str,
        config_path: Option<&str>,
        overrides: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = config::env_config(scenario, config_path, overrides)?;
        let inner = detached(py, || Env::new(cfg))?;
        Ok(Self { inner })
    }

    /// Length of the observation vector, 13 + 4 N (11 + 4 N + action_dim).
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Number of action components: 2 `(rho, radius)`, or 3 with `action.turn = "agent"`.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// Number of vehicles N.
    #[getter]
    fn n_vehicles(&self) -> usize {
        self.inner.config().n_vehicles
    }

    /// Number of decisions per episode, T_final / T_opt.
    #[getter]
    fn decisions(&self) -> usize {
        self.inner.config().decisions()
    }

    /// Whether the episode has ended.
    #[getter]
    fn done(&self) -> bool {
        self.inner.is_done()
    }

    /// The config as JSON text.
    fn config_json(&self) -> String {
        config::to_json(self.inner.config())
    }

    /// `(low, high)` float32 arrays bounding every observation entry.
    fn observation_bounds<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        let (lo, hi) = self.inner.observation_bounds();
        (PyArray1::from_vec(py, lo), PyArray1::from_vec(py, hi))
    }

    /// Starts an episode (re-seeded when `seed` is given; `options`: a JSON object with the
    /// keys `truth` and `start`): `(obs, info)`.
    #[pyo3(signature = (seed = None, options = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        options: Option<&str>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let options = options.map(ResetOptions::from_json).transpose().map_err(to_py)?.unwrap_or_default();
        let mut obs = vec![0.0_f32; self.inner.obs_dim()];
        let env = &mut self.inner;
        let obs = detached(py, move || env.reset_with(seed, &options, &mut obs).map(|()| obs))?;
        Ok((PyArray1::from_vec(py, obs), info_dict(py, self.inner.info())?))
    }

    /// One decision: `(obs, reward, terminated, truncated, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let a = action_of(&action, self.inner.action_dim())?;
        let mut obs = vec![0.0_f32; self.inner.obs_dim()];
        let env = &mut self.inner;
        let (obs, (reward, terminated, truncated)) =
            detached(py, move || env.step(&a, &mut obs).map(|r| (obs, r)))?;
        let info = info_dict(py, self.inner.info())?;
        (PyArray1::from_vec(py, obs), reward, terminated, truncated, info).into_pyobject(py)
    }

    /// The info of the last reset or step.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        info_dict(py, self.inner.info())
    }

    /// Vehicle states `(N, 3)`: x, y, heading θ.
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rows: Vec<Vec<f64>> =
            self.inner.closed_loop().states().iter().map(|s| vec![s.x, s.y, s.theta]).collect();
        PyArray2::from_vec2(py, &rows).map_err(|e| crate::error::VortexGymError::new_err(e.to_string()))
    }

    /// Grid nodes of parameter axis `axis`.
    fn grid_nodes<'py>(&self, py: Python<'py>, axis: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let f = self.inner.filter();
        if axis >= f.shape().len() {
            return Err(to_py(env_core::Error::config("axis", axis, format!("0..{}", f.shape().len()))));
        }
        Ok(PyArray1::from_slice(py, f.axis_nodes(axis)))
    }

    /// Names of the flow parameters, in the order of Ω.
    fn param_names(&self) -> Vec<&'static str> {
        use env_core::flow::FlowModel;
        self.inner.closed_loop().model().params().iter().map(|p| p.name).collect()
    }

    /// The 1-D marginal posteriors of the last reset or step, one array per parameter axis
    /// (computed once per step by the core).
    fn marginals<'py>(&self, py: Python<'py>) -> Vec<Bound<'py, PyArray1<f64>>> {
        self.inner.summary().marginals.iter().map(|m| PyArray1::from_slice(py, m)).collect()
    }

    /// Whether a step now would be refused until `reset()` (ended, never reset, or failed).
    #[getter]
    fn needs_reset(&self) -> bool {
        self.inner.needs_reset()
    }

    /// The natural log of the 2-D marginal posterior over axes `(i, j)`, shape `(n_i, n_j)`.
    fn log_marginal_2d<'py>(
        &self,
        py: Python<'py>,
        i: usize,
        j: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.inner.log_marginal_2d(i, j).map_err(to_py)?;
        let shape = self.inner.filter().shape();
        let arr = PyArray1::from_vec(py, m);
        arr.reshape([shape[i], shape[j]])
    }

    /// The flow of the env's model under parameters `omega` at `points` `(k, 2)`: `(k, 2)`.
    fn flow_at<'py>(
        &self,
        py: Python<'py>,
        omega: PyReadonlyArray1<'py, f64>,
        points: numpy::PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        use env_core::flow::{FlowModel, Vec2};
        let model = self.inner.closed_loop().model();
        let omega = omega.as_slice()?;
        model.validate(omega).map_err(to_py)?;
        let pts = points.as_array();
        if pts.ncols() != 2 {
            return Err(to_py(env_core::Error::config(
                "points",
                format!("{} columns", pts.ncols()),
                "shape (k, 2)",
            )));
        }
        let mut out = Vec::with_capacity(2 * pts.nrows());
        for row in pts.rows() {
            let f = model.velocity(omega, Vec2::new(row[0], row[1]));
            out.push(f.x);
            out.push(f.y);
        }
        PyArray1::from_vec(py, out).reshape([pts.nrows(), 2])
    }

    /// Turns recording of the trajectories on or off (from the next reset).
    fn set_record_trajectory(&mut self, on: bool) {
        self.inner.set_record_trajectory(on);
    }

    /// The recorded trajectories `(steps, N, 2)`, or None when recording is off.
    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray3<f32>>>> {
        let n = self.inner.config().n_vehicles;
        match self.inner.trajectory() {
            None => Ok(None),
            Some(t) => Ok(Some(PyArray1::from_slice(py, t).reshape([t.len() / (2 * n), n, 2])?)),
        }
    }

    /// The env's full state as JSON (config, episode stream, actions).
    fn snapshot_json(&self) -> String {
        serde_json::to_string(&self.inner.snapshot()).expect("snapshots always serialise")
    }

    /// Rebuilds an env from `snapshot_json()` (replaying its episode).
    #[staticmethod]
    fn restore(py: Python<'_>, snapshot: &str) -> PyResult<Self> {
        let snap: EnvSnapshot = serde_json::from_str(snapshot)
            .map_err(|e| to_py(env_core::Error::Parse { format: "JSON", message: e.to_string() }))?;
        let inner = detached(py, move || Env::restore(&snap))?;
        Ok(Self { inner })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        guarded(|| {
            let py = slf.py();
            let restore = slf.get_type().getattr("restore")?;
            let state = slf.borrow().snapshot_json();
            (restore, (state,)).into_pyobject(py)
        })
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "Env(n_vehicles={}, t_opt={}, t_final={}, reward={:?})",
            c.n_vehicles, c.t_opt, c.t_final, c.reward
        )
    }
}
