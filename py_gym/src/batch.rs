//! Bindings of `env_core::batch`: many environments stepped in Rust threads, writing into
//! preallocated numpy arrays with the GIL released.

use crate::config;
use crate::env::Field;
use crate::error::{VortexGymError, detached, to_py};
use env_core::batch::{AutoReset, Batch, PinThreads};
use env_core::env::{ResetOptions, StepInfo};
use numpy::{
    PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadwriteArray, PyReadwriteArray1, PyReadwriteArray2,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A batch of environments (the Rust core of the vector envs).
///
/// `Batch(configs, threads=0, autoreset="next_step", pin_threads="off")`: `configs` is a
/// list of config JSON texts (one per env, e.g. from `Env.config_json()`); `threads = 0`
/// uses one per core; `pin_threads` (`"off"`, `"auto"`, `"on"`) pins the pool's workers to
/// CPUs (`env_core::batch::PinThreads`; `"auto"`: when the pool has one worker per CPU the
/// process may run on).
#[pyclass(name = "Batch", module = "vortex_gym._core")]
pub struct PyBatch {
    pub(crate) inner: Batch,
}

/// The buffer of a writable array, which must be C-contiguous: `as_slice_mut` also accepts
/// Fortran order, whose flat layout would silently transpose rows and columns.
fn contiguous<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    array: &'a mut PyReadwriteArray<'_, T, D>,
    field: &str,
) -> PyResult<&'a mut [T]> {
    let bad =
        || to_py(env_core::Error::config(field, "a non-C-contiguous array", "a C-contiguous numpy array"));
    if !array.is_c_contiguous() {
        return Err(bad());
    }
    array.as_slice_mut().map_err(|_| bad())
}

/// Vectorised infos: every field of `StepInfo` as an array over the envs `idx`.
fn infos_dict<'py>(py: Python<'py>, infos: &[&StepInfo]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (key, field) in crate::env::info_fields(py) {
        let name = key.bind(py);
        match field {
            Field::Float(f) => {
                d.set_item(name, PyArray1::from_vec(py, infos.iter().map(|i| f(i)).collect()))?
            }
            Field::OptFloat(f) => {
                if infos.iter().any(|i| f(i).is_some()) {
                    let v = infos.iter().map(|i| f(i).unwrap_or(f64::NAN)).collect();
                    d.set_item(name, PyArray1::from_vec(py, v))?
                }
            }
            Field::Int(f) => {
                d.set_item(name, PyArray1::from_vec(py, infos.iter().map(|i| f(i)).collect()))?
            }
            Field::Vector(f) => {
                let m = infos.first().map_or(0, |i| f(i).len());
                let flat: Vec<f64> = infos.iter().flat_map(|i| f(i).iter().copied()).collect();
                d.set_item(name, PyArray1::from_vec(py, flat).reshape([infos.len(), m])?)?
            }
        }
    }
    Ok(d)
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (configs, threads = 0, autoreset = "next_step", pin_threads = "off"))]
    fn new(
        py: Python<'_>,
        configs: Vec<String>,
        threads: usize,
        autoreset: &str,
        pin_threads: &str,
    ) -> PyResult<Self> {
        let mode = match autoreset {
            "next_step" => AutoReset::NextStep,
            "same_step" => AutoReset::SameStep,
            "disabled" => AutoReset::Disabled,
            other => {
                return Err(to_py(env_core::Error::config(
                    "autoreset_mode",
                    other,
                    "`next_step`, `same_step` or `disabled`",
                )));
            }
        };
        let pin = PinThreads::from_name(pin_threads).map_err(to_py)?;
        let cfgs = configs.iter().map(|c| config::from_json(c)).collect::<PyResult<Vec<_>>>()?;
        let inner = detached(py, move || Batch::with_pinning(cfgs, threads, mode, pin))?;
        Ok(Self { inner })
    }

    /// Number of envs.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Observation length of every env.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Number of action components of every env (2, or 3 with `action.turn = "agent"`).
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// Threads of the pool.
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads()
    }

    /// Workers of the pool pinned to a CPU (0: none; see `pin_threads`).
    #[getter]
    fn pinned_threads(&self) -> usize {
        self.inner.pinned_threads()
    }

    /// `"next_step"`, `"same_step"` or `"disabled"`.
    #[getter]
    fn autoreset(&self) -> &'static str {
        match self.inner.autoreset() {
            AutoReset::NextStep => "next_step",
            AutoReset::SameStep => "same_step",
            _ => "disabled",
        }
    }

    /// Resets the envs selected by `mask` (all when None), writing their rows of `obs`
    /// `(n, obs_dim)` float32. `seeds`: one seed (or None) per env; `options`: a JSON object
    /// with the keys `truth` and `start`, applied to every reset env.
    #[pyo3(signature = (obs, seeds = None, mask = None, options = None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray2<'_, f32>,
        seeds: Option<Vec<Option<u64>>>,
        mask: Option<Vec<bool>>,
        options: Option<&str>,
    ) -> PyResult<()> {
        let n = self.inner.len();
        let options = match options {
            Some(text) => vec![ResetOptions::from_json(text).map_err(to_py)?; n],
            None => Vec::new(),
        };
        let seeds = seeds.unwrap_or_else(|| vec![None; n]);
        let obs = contiguous(&mut obs, "obs")?;
        let batch = &mut self.inner;
        detached(py, move || batch.reset_envs(&seeds, mask.as_deref(), &options, obs))
    }

    /// Which envs must be reset before they step (ended and not pending an autoreset, or
    /// failed part-way through a segment).
    fn needs_reset<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_vec(py, (0..self.inner.len()).map(|i| self.inner.needs_reset(i)).collect())
    }

    /// Steps every env; `actions` `(n, 2)` float64; writes `obs` `(n, obs_dim)` float32,
    /// `rewards` `(n,)` float64, `terminated`, `truncated` `(n,)` bool.
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f64>,
        mut obs: PyReadwriteArray2<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f64>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
    ) -> PyResult<()> {
        let ad = self.inner.action_dim();
        let bad_actions = || {
            to_py(env_core::Error::config(
                "actions",
                "a non-C-contiguous array",
                format!("a C-contiguous (n, {ad}) array"),
            ))
        };
        if !actions.is_c_contiguous() {
            return Err(bad_actions());
        }
        if actions.shape()[1] != ad {
            return Err(crate::error::ActionError::new_err(format!(
                "invalid `actions`: shape {:?}: allowed shape (n, {ad}) (action.turn = {})",
                actions.shape(),
                if ad == 3 { "agent" } else { "fixed" }
            )));
        }
        let actions = actions.as_slice().map_err(|_| bad_actions())?;
        let obs = contiguous(&mut obs, "obs")?;
        let rewards = contiguous(&mut rewards, "rewards")?;
        let terminated = contiguous(&mut terminated, "terminated")?;
        let truncated = contiguous(&mut truncated, "truncated")?;
        let batch = &mut self.inner;
        detached(py, move || batch.step(actions, obs, rewards, terminated, truncated))
    }

    /// Vectorised infos of the last call: a dict of arrays over the envs.
    fn infos<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let all: Vec<&StepInfo> = (0..self.inner.len()).map(|i| self.inner.info(i)).collect();
        infos_dict(py, &all)
    }

    /// Which envs were reset during the last call.
    fn was_reset<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_vec(py, (0..self.inner.len()).map(|i| self.inner.was_reset(i)).collect())
    }

    /// Same-step autoreset: which envs ended in the last call (their final obs/info kept).
    fn final_mask<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_vec(py, (0..self.inner.len()).map(|i| self.inner.final_obs(i).is_some()).collect())
    }

    /// Same-step autoreset: the final observation of env `i`, or None.
    fn final_obs<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Option<Bound<'py, PyArray1<f32>>>> {
        self.check_index(i)?;
        Ok(self.inner.final_obs(i).map(|o| PyArray1::from_slice(py, o)))
    }

    /// Same-step autoreset: the final info of env `i` (a dict), or None.
    fn final_info<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.check_index(i)?;
        self.inner.final_info(i).map(|info| crate::env::info_dict(py, info)).transpose()
    }

    /// Writes the 1-D marginal posteriors of every env after the last call into `out`
    /// `(n, n_1 + n_2 + ...)` float32: row `i` the marginals of env `i`, axis after axis
    /// (the `marginal_*` entries of the dict observation).
    fn marginals_into(&self, mut out: PyReadwriteArray2<'_, f32>) -> PyResult<()> {
        let n = self.inner.len();
        let width: usize =
            self.inner.envs().first().map_or(0, |e| e.summary().marginals.iter().map(Vec::len).sum());
        if out.shape() != [n, width] {
            return Err(to_py(env_core::Error::config(
                "marginals",
                format!("an array of shape {:?}", out.shape()),
                format!("shape ({n}, {width})"),
            )));
        }
        let out = contiguous(&mut out, "marginals")?;
        for (row, env) in out.chunks_exact_mut(width.max(1)).zip(self.inner.envs()) {
            for (o, &p) in row.iter_mut().zip(env.summary().marginals.iter().flatten()) {
                *o = p as f32;
            }
        }
        Ok(())
    }

    /// SameStep: the 1-D marginal posteriors (one float64 array per axis) at the end of env
    /// `i`'s episode if it ended in the last call, else None.
    fn final_marginals<'py>(
        &self,
        py: Python<'py>,
        i: usize,
    ) -> PyResult<Option<Vec<Bound<'py, PyArray1<f64>>>>> {
        self.check_index(i)?;
        Ok(self.inner.final_marginals(i).map(|ms| ms.iter().map(|m| PyArray1::from_slice(py, m)).collect()))
    }

    /// The info of env `i` as a dict.
    fn info<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_index(i)?;
        crate::env::info_dict(py, self.inner.info(i))
    }

    fn __repr__(&self) -> String {
        format!(
            "Batch(n_envs={}, threads={}, pinned_threads={}, autoreset={:?})",
            self.inner.len(),
            self.inner.threads(),
            self.inner.pinned_threads(),
            self.autoreset()
        )
    }
}

impl PyBatch {
    fn check_index(&self, i: usize) -> PyResult<()> {
        if i < self.inner.len() {
            Ok(())
        } else {
            Err(VortexGymError::new_err(format!("env index {i} out of range 0..{}", self.inner.len())))
        }
    }
}
