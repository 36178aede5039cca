//! The pyo3 module `phirl_gym._core`: converts numpy arrays, forwards to the core, maps errors.
//! Nothing here computes; every method is a conversion plus one call.

use std::collections::BTreeMap;
use std::path::PathBuf;

use ndarray::{Array1, Array2, ArrayD, Ix1, Ix2};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple, PyType};

use crate::airl::Batch;
use crate::error::CoreError;
use crate::io;
use crate::reward::{LevelThreshold, NetParams, PolicyReward, RewardNet as CoreRewardNet, LEGACY_LEVEL_WEIGHT};
use crate::sampler::Sampler as CoreSampler;
use crate::shaping::Demo;
use crate::trainer::{add_disc_metrics, add_shaping_metrics, Metrics, Trainer as CoreTrainer, TrainerConfig};

/// Calls shorter than this many rows keep the GIL (releasing it costs more than the work).
const DETACH_MIN_ROWS: usize = 64;

/// The one place core errors become Python exceptions (classes defined in `phirl_gym/errors.py`).
fn to_py_err(err: CoreError) -> PyErr {
    let class = match err {
        CoreError::Shape(_) => "ShapeError",
        CoreError::Value(_) => "InvalidValueError",
        CoreError::Config(_) => "ConfigError",
        CoreError::ModelFile(_) | CoreError::Io { .. } => "ModelFileError",
    };
    let message = err.to_string();
    Python::attach(|py| {
        match py.import("phirl_gym.errors").and_then(|m| m.getattr(class)).and_then(|c| Ok(c.cast_into::<PyType>()?)) {
            Ok(cls) => PyErr::from_type(cls, message),
            Err(import_error) => import_error,
        }
    })
}

trait OrPyErr<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> OrPyErr<T> for Result<T, CoreError> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py_err)
    }
}

/// Any array-like as a float32 (or int64) numpy array of exactly `ndim` dimensions, copied into Rust.
fn array_of<T: numpy::Element + Clone>(
    obj: &Bound<'_, PyAny>,
    field: &str,
    ndim: usize,
    dtype: &str,
) -> PyResult<ArrayD<T>> {
    let array = match obj.cast::<PyArrayDyn<T>>() {
        Ok(a) => a.clone(),
        Err(_) => {
            let np = obj.py().import("numpy")?;
            let converted = np.call_method1("asarray", (obj, dtype)).map_err(|e| {
                to_py_err(CoreError::Value(format!("{field} cannot be converted to a {dtype} array: {e}")))
            })?;
            converted.cast_into::<PyArrayDyn<T>>()?
        }
    };
    if array.ndim() != ndim {
        let expected = if ndim == 2 { "2-D (N, obs_dim)" } else { "1-D (N,)" };
        return Err(to_py_err(CoreError::Shape(format!("{field} must be {expected}, got shape {:?}", array.shape()))));
    }
    let view = array.try_readonly().map_err(|e| to_py_err(CoreError::Value(format!("{field} cannot be read: {e}"))))?;
    Ok(view.as_array().as_standard_layout().into_owned())
}

fn non_negative(value: i64, field: &str) -> PyResult<usize> {
    usize::try_from(value)
        .map_err(|_| to_py_err(CoreError::Config(format!("{field} must be non-negative, got {value}"))))
}

fn indices(values: &[i64]) -> PyResult<Vec<usize>> {
    values
        .iter()
        .map(|&i| {
            usize::try_from(i)
                .map_err(|_| to_py_err(CoreError::Value(format!("demo index {i} out of range (indices start at 0)"))))
        })
        .collect()
}

fn matrix(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Array2<f32>> {
    Ok(array_of::<f32>(obj, field, 2, "float32")?.into_dimensionality::<Ix2>().expect("ndim checked"))
}

fn vector(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Array1<f32>> {
    Ok(array_of::<f32>(obj, field, 1, "float32")?.into_dimensionality::<Ix1>().expect("ndim checked"))
}

fn tensors_dict<'py>(py: Python<'py>, params: &NetParams, prefix: &str, dict: &Bound<'py, PyDict>) -> PyResult<()> {
    for (name, shape, data) in params.named_tensors() {
        let array = ArrayD::from_shape_vec(shape, data.to_vec()).expect("tensor shape matches its data");
        dict.set_item(format!("{prefix}{name}"), array.into_pyarray(py))?;
    }
    Ok(())
}

fn net_state_dict<'py>(py: Python<'py>, net: &CoreRewardNet) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    tensors_dict(py, &net.params, "", &dict)?;
    dict.set_item("obs_mean", net.norm.mean.clone().into_pyarray(py))?;
    dict.set_item("obs_var", net.norm.var.clone().into_pyarray(py))?;
    Ok(dict)
}

/// Which head of the net [`eval_head`] evaluates.
#[derive(Clone, Copy)]
enum Head {
    Reward,
    Potential,
    ClippedPotential,
}

/// g, h or the clipped h on numpy input, shared by RewardNet and Trainer.
fn eval_head<'py>(
    py: Python<'py>,
    net: &CoreRewardNet,
    obs: &Bound<'py, PyAny>,
    head: Head,
) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
    let obs = matrix(obs, "obs")?;
    let run = || match head {
        Head::Reward => net.reward(&obs.view()),
        Head::Potential => net.potential(&obs.view()),
        Head::ClippedPotential => net.clipped_potential(&obs.view()),
    };
    let out = if obs.nrows() >= DETACH_MIN_ROWS { py.detach(run) } else { run() };
    Ok(out.py()?.into_pyarray(py))
}

/// A demonstrations' range as numpy `(low, high)`.
type RangeArrays<'py> = (Bound<'py, numpy::PyArray1<f32>>, Bound<'py, numpy::PyArray1<f32>>);
/// The `f_neg_top` threshold's anchor states `(start, end)`.
type AnchorArrays<'py> = (Bound<'py, numpy::PyArray2<f32>>, Bound<'py, numpy::PyArray2<f32>>);

/// The net's demonstrations' range as `(low, high)`, or None.
fn demo_range<'py>(py: Python<'py>, net: &CoreRewardNet) -> Option<RangeArrays<'py>> {
    net.demo_range.as_ref().map(|r| (r.low.clone().into_pyarray(py), r.high.clone().into_pyarray(py)))
}

/// The policy reward of `kind` on numpy input, shared by RewardNet and Trainer (`shaped` is kind `f`).
fn eval_policy_reward<'py>(
    py: Python<'py>,
    net: &CoreRewardNet,
    kind: PolicyReward,
    obs: &Bound<'py, PyAny>,
    next_obs: &Bound<'py, PyAny>,
    terminated: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
    let (obs, next_obs, terminated) =
        (matrix(obs, "obs")?, matrix(next_obs, "next_obs")?, vector(terminated, "terminated")?);
    let run = || net.policy_reward(kind, &obs.view(), &next_obs.view(), &terminated.view());
    let out = if obs.nrows() >= DETACH_MIN_ROWS { py.detach(run) } else { run() };
    Ok(out.py()?.into_pyarray(py))
}

/// AIRL state-only shaped reward net (see `_core.pyi`).
#[pyclass(module = "phirl_gym._core", frozen)]
pub struct RewardNet {
    inner: CoreRewardNet,
}

#[pymethods]
impl RewardNet {
    #[new]
    #[pyo3(signature = (obs_dim, hidden = vec![256, 256], gamma = 0.99, seed = 0, obs_keys = None, level_weight = LEGACY_LEVEL_WEIGHT))]
    fn new(
        obs_dim: i64,
        hidden: Vec<i64>,
        gamma: f32,
        seed: i64,
        obs_keys: Option<Vec<String>>,
        level_weight: f32,
    ) -> PyResult<Self> {
        let obs_dim = non_negative(obs_dim, "obs_dim")?;
        let hidden = hidden.into_iter().map(|h| non_negative(h, "hidden")).collect::<PyResult<Vec<_>>>()?;
        let seed = non_negative(seed, "seed")? as u64;
        let net = CoreRewardNet::new(obs_dim, &hidden, gamma, seed, obs_keys)
            .and_then(|net| net.with_level_weight(level_weight))
            .py()?;
        Ok(RewardNet { inner: net })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim
    }

    #[getter]
    fn hidden<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, &self.inner.hidden)
    }

    #[getter]
    fn gamma(&self) -> f32 {
        self.inner.gamma
    }

    #[getter]
    fn level_weight(&self) -> f32 {
        self.inner.level_weight
    }

    #[getter]
    fn obs_keys(&self) -> Option<Vec<String>> {
        self.inner.obs_keys.clone()
    }

    #[getter]
    fn obs_mean<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f32>> {
        self.inner.norm.mean.clone().into_pyarray(py)
    }

    #[getter]
    fn obs_var<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f32>> {
        self.inner.norm.var.clone().into_pyarray(py)
    }

    fn reward<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner, obs, Head::Reward)
    }

    fn potential<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner, obs, Head::Potential)
    }

    fn clipped_potential<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner, obs, Head::ClippedPotential)
    }

    #[getter]
    fn demo_range<'py>(&self, py: Python<'py>) -> Option<RangeArrays<'py>> {
        demo_range(py, &self.inner)
    }

    fn with_demo_range(&self, states: &Bound<'_, PyAny>) -> PyResult<RewardNet> {
        let states = matrix(states, "states")?;
        let mut inner = self.inner.clone();
        inner.set_demo_range(&states.view()).py()?;
        Ok(RewardNet { inner })
    }

    /// The potential above which `f_neg_top` pays the level, or None (no anchors were set).
    #[getter]
    fn level_threshold(&self) -> Option<f32> {
        self.inner.level_threshold_value()
    }

    /// A copy whose `f_neg_top` threshold is anchored (`Trainer.set_level_anchors`).
    fn with_level_anchors(
        &self,
        start: &Bound<'_, PyAny>,
        end: &Bound<'_, PyAny>,
        level_from: f32,
    ) -> PyResult<RewardNet> {
        let (start, end) = (matrix(start, "start")?, matrix(end, "end")?);
        let mut inner = self.inner.clone();
        inner.set_level_anchors(&start.view(), &end.view(), level_from).py()?;
        Ok(RewardNet { inner })
    }

    fn shaped<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        next_obs: &Bound<'py, PyAny>,
        terminated: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_policy_reward(py, &self.inner, PolicyReward::F, obs, next_obs, terminated)
    }

    fn policy_reward<'py>(
        &self,
        py: Python<'py>,
        kind: &str,
        obs: &Bound<'py, PyAny>,
        next_obs: &Bound<'py, PyAny>,
        terminated: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_policy_reward(py, &self.inner, PolicyReward::parse(kind).py()?, obs, next_obs, terminated)
    }

    fn moved_toward(&self, target: &RewardNet, rate: f32) -> PyResult<RewardNet> {
        Ok(RewardNet { inner: self.inner.moved_toward(&target.inner, rate).py()? })
    }

    fn state_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        net_state_dict(py, &self.inner)
    }

    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let bytes = io::net_to_bytes(&self.inner).py()?;
        py.detach(|| io::write_atomic(&path, &bytes)).py()
    }

    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let bytes = py.detach(|| io::read_file(&path)).py()?;
        Ok(RewardNet { inner: io::net_from_bytes(&bytes, &path.display().to_string()).py()? })
    }

    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        Ok(PyBytes::new(py, &io::net_to_bytes(&self.inner).py()?))
    }

    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        Ok(RewardNet { inner: io::net_from_bytes(data, "<bytes>").py()? })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        Ok((from_bytes, (slf.get().to_bytes(slf.py())?,)))
    }

    fn __repr__(&self) -> String {
        format!("RewardNet(obs_dim={}, hidden={:?}, gamma={})", self.inner.obs_dim, self.inner.hidden, self.inner.gamma)
    }
}

/// A validated batch of transitions (see `_core.pyi`).
#[pyclass(module = "phirl_gym._core", frozen)]
pub struct Transitions {
    inner: Batch,
}

#[pymethods]
impl Transitions {
    #[new]
    fn new(
        obs: &Bound<'_, PyAny>,
        next_obs: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        log_pi: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let batch = Batch::new(
            matrix(obs, "obs")?,
            matrix(next_obs, "next_obs")?,
            vector(terminated, "terminated")?,
            vector(log_pi, "log_pi")?,
        );
        Ok(Transitions { inner: batch.py()? })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// The validated arrays as float32 copies `(obs, next_obs, terminated, log_pi)`, for backends that
    /// compute outside the core.
    #[allow(clippy::type_complexity)]
    fn arrays<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, numpy::PyArray2<f32>>,
        Bound<'py, numpy::PyArray2<f32>>,
        Bound<'py, numpy::PyArray1<f32>>,
        Bound<'py, numpy::PyArray1<f32>>,
    ) {
        let b = &self.inner;
        (
            b.obs.clone().into_pyarray(py),
            b.next_obs.clone().into_pyarray(py),
            b.terminated.clone().into_pyarray(py),
            b.log_pi.clone().into_pyarray(py),
        )
    }
}

/// One demo with progress at its segment boundaries (see `_core.pyi`).
#[pyclass(module = "phirl_gym._core", frozen)]
pub struct AnnotatedDemo {
    inner: Demo,
}

#[pymethods]
impl AnnotatedDemo {
    #[new]
    fn new(states: &Bound<'_, PyAny>, boundaries: &Bound<'_, PyAny>, progress: &Bound<'_, PyAny>) -> PyResult<Self> {
        let bounds = array_of::<f64>(boundaries, "boundaries", 1, "float64")?;
        if let Some(b) = bounds.iter().find(|b| b.fract() != 0.0 || !b.is_finite()) {
            return Err(to_py_err(CoreError::Value(format!("boundaries must be integers (state indices), found {b}"))));
        }
        let progress = vector(progress, "progress")?;
        let demo = Demo::new(matrix(states, "states")?, bounds.iter().map(|&b| b as i64).collect(), progress.to_vec());
        Ok(AnnotatedDemo { inner: demo.py()? })
    }

    #[getter]
    fn n_segments(&self) -> usize {
        self.inner.n_segments()
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.inner.states.nrows()
    }

    #[getter]
    fn final_progress(&self) -> f32 {
        self.inner.final_progress()
    }

    /// The validated arrays as copies `(states, boundaries, progress)`: float32, int64, float32.
    #[allow(clippy::type_complexity)]
    fn arrays<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, numpy::PyArray2<f32>>, Bound<'py, numpy::PyArray1<i64>>, Bound<'py, numpy::PyArray1<f32>>) {
        let d = &self.inner;
        (
            d.states.clone().into_pyarray(py),
            Array1::from_iter(d.boundaries.iter().map(|&b| b as i64)).into_pyarray(py),
            Array1::from(d.progress.clone()).into_pyarray(py),
        )
    }
}

fn gradients_dict<'py>(py: Python<'py>, grads: &NetParams) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    tensors_dict(py, grads, "", &dict)?;
    Ok(dict)
}

/// The PHIRL reward trainer (see `_core.pyi`).
#[pyclass(module = "phirl_gym._core")]
pub struct Trainer {
    inner: CoreTrainer,
    /// The Python-only fields of the config it was built with (`TrainerConfig.python_only()`), which the
    /// core does not read; `config` gives them back as given (at their defaults after `load`).
    python_only: Py<PyDict>,
}

#[pymethods]
impl Trainer {
    #[new]
    #[pyo3(signature = (obs_dim, config = None, obs_keys = None))]
    fn new(
        py: Python<'_>,
        obs_dim: i64,
        config: Option<&Bound<'_, PyAny>>,
        obs_keys: Option<Vec<String>>,
    ) -> PyResult<Self> {
        let obs_dim = non_negative(obs_dim, "obs_dim")?;
        let config = match config {
            Some(c) => c.clone(),
            None => py.import("phirl_gym.config")?.getattr("TrainerConfig")?.call0()?,
        };
        let json: String = config.call_method0("core_json")?.extract()?;
        let python_only = config.call_method0("python_only")?.cast_into::<PyDict>()?.unbind();
        let config = TrainerConfig::from_json(&json).py()?;
        Ok(Trainer { inner: CoreTrainer::new(obs_dim, config, obs_keys).py()?, python_only })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.net.obs_dim
    }

    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let data = py.import("json")?.call_method1("loads", (self.inner.config.to_json().py()?,))?;
        data.call_method1("update", (self.python_only.bind(py),))?;
        py.import("phirl_gym.config")?.getattr("TrainerConfig")?.call_method1("from_dict", (data,))
    }

    #[getter]
    fn n_annotated(&self) -> usize {
        self.inner.n_annotated()
    }

    #[getter]
    fn n_rounds(&self) -> u64 {
        self.inner.n_rounds
    }

    #[pyo3(signature = (demos, online = false))]
    fn add_annotated_demos(&mut self, demos: Vec<PyRef<'_, AnnotatedDemo>>, online: bool) -> PyResult<()> {
        self.inner.add_demos(demos.iter().map(|d| d.inner.clone()).collect(), online).py()
    }

    fn train_round(
        &mut self,
        py: Python<'_>,
        expert: PyRef<'_, Transitions>,
        policy: PyRef<'_, Transitions>,
    ) -> PyResult<Metrics> {
        let (e, p) = (&expert.inner, &policy.inner);
        let trainer = &mut self.inner;
        py.detach(|| trainer.train_round(e, p)).py()
    }

    fn discriminator_step(
        &mut self,
        py: Python<'_>,
        expert: PyRef<'_, Transitions>,
        policy: PyRef<'_, Transitions>,
    ) -> PyResult<Metrics> {
        let (e, p) = (&expert.inner, &policy.inner);
        let trainer = &mut self.inner;
        let m = py.detach(|| trainer.discriminator_step(e, p)).py()?;
        let mut metrics = BTreeMap::new();
        add_disc_metrics(&mut metrics, &m, 1.0);
        Ok(metrics)
    }

    #[pyo3(signature = (demo_indices = None))]
    fn shaping_step(&mut self, py: Python<'_>, demo_indices: Option<Vec<i64>>) -> PyResult<Metrics> {
        let demo_indices = demo_indices.map(|d| indices(&d)).transpose()?;
        let trainer = &mut self.inner;
        let l = py.detach(|| trainer.shaping_step(demo_indices.as_deref())).py()?;
        let mut metrics = BTreeMap::new();
        add_shaping_metrics(&mut metrics, &l, 1.0);
        Ok(metrics)
    }

    fn warm_up(&mut self, py: Python<'_>, n_steps: i64) -> PyResult<Metrics> {
        let n_steps = non_negative(n_steps, "n_steps")?;
        let trainer = &mut self.inner;
        py.detach(|| trainer.warm_up(n_steps)).py()
    }

    fn discriminator_gradients<'py>(
        &self,
        py: Python<'py>,
        expert: PyRef<'py, Transitions>,
        policy: PyRef<'py, Transitions>,
    ) -> PyResult<(Metrics, Bound<'py, PyDict>)> {
        let (e, p) = (&expert.inner, &policy.inner);
        let trainer = &self.inner;
        let (m, grads) = py.detach(|| trainer.discriminator_gradients(e, p)).py()?;
        let mut metrics = BTreeMap::new();
        add_disc_metrics(&mut metrics, &m, 1.0);
        Ok((metrics, gradients_dict(py, &grads)?))
    }

    fn shaping_gradients<'py>(
        &self,
        py: Python<'py>,
        demo_indices: Vec<i64>,
    ) -> PyResult<(Metrics, Bound<'py, PyDict>)> {
        let demo_indices = indices(&demo_indices)?;
        let trainer = &self.inner;
        let (l, grads) = py.detach(|| trainer.shaping_gradients(&demo_indices)).py()?;
        let mut metrics = BTreeMap::new();
        add_shaping_metrics(&mut metrics, &l, 1.0);
        Ok((metrics, gradients_dict(py, &grads)?))
    }

    fn reward_net(&self) -> RewardNet {
        RewardNet { inner: self.inner.net.clone() }
    }

    fn reward<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner.net, obs, Head::Reward)
    }

    fn potential<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner.net, obs, Head::Potential)
    }

    fn clipped_potential<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_head(py, &self.inner.net, obs, Head::ClippedPotential)
    }

    #[getter]
    fn demo_range<'py>(&self, py: Python<'py>) -> Option<RangeArrays<'py>> {
        demo_range(py, &self.inner.net)
    }

    fn set_demo_range(&mut self, states: &Bound<'_, PyAny>) -> PyResult<()> {
        let states = matrix(states, "states")?;
        self.inner.net.set_demo_range(&states.view()).py()
    }

    fn set_level_anchors(&mut self, start: &Bound<'_, PyAny>, end: &Bound<'_, PyAny>) -> PyResult<()> {
        let (start, end) = (matrix(start, "start")?, matrix(end, "end")?);
        self.inner.set_level_anchors(&start.view(), &end.view()).py()
    }

    #[getter]
    fn level_threshold(&self) -> Option<f32> {
        self.inner.net.level_threshold_value()
    }

    fn shaped<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        next_obs: &Bound<'py, PyAny>,
        terminated: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_policy_reward(py, &self.inner.net, PolicyReward::F, obs, next_obs, terminated)
    }

    fn policy_reward<'py>(
        &self,
        py: Python<'py>,
        kind: &str,
        obs: &Bound<'py, PyAny>,
        next_obs: &Bound<'py, PyAny>,
        terminated: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f32>>> {
        eval_policy_reward(py, &self.inner.net, PolicyReward::parse(kind).py()?, obs, next_obs, terminated)
    }

    fn state_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = net_state_dict(py, &self.inner.net)?;
        dict.set_item("obs_count", Array1::from_elem(1, self.inner.net.norm.count).into_pyarray(py))?;
        for (prefix, opt) in [("disc_adam", &self.inner.disc_opt), ("shape_adam", &self.inner.shape_opt)] {
            tensors_dict(py, &opt.m, &format!("{prefix}.m."), &dict)?;
            tensors_dict(py, &opt.v, &format!("{prefix}.v."), &dict)?;
        }
        Ok(dict)
    }

    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let python_config: String =
            py.import("json")?.call_method1("dumps", (self.python_only.bind(py),))?.extract()?;
        let trainer = &self.inner;
        py.detach(|| io::write_atomic(&path, &io::trainer_to_bytes(trainer, &python_config)?)).py()
    }

    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let bytes = py.detach(|| io::read_file(&path)).py()?;
        let source = path.display().to_string();
        let (inner, python_config) = io::trainer_from_bytes(&bytes, &source).py()?;
        let python_only = match python_config {
            None => PyDict::new(py), // a file written before the Python-only fields were stored
            Some(text) => {
                py.import("json")?.call_method1("loads", (text,)).and_then(|v| Ok(v.cast_into::<PyDict>()?)).map_err(
                    |_| to_py_err(crate::file_err!("{source}: metadata 'python_config' is not a JSON object")),
                )?
            }
        };
        Ok(Trainer { inner, python_only: python_only.unbind() })
    }

    fn __repr__(&self) -> String {
        format!(
            "Trainer(obs_dim={}, rounds={}, annotated_demos={})",
            self.inner.net.obs_dim,
            self.inner.n_rounds,
            self.inner.n_annotated()
        )
    }

    // The torch backend (phirl_gym/torch_backend) keeps its state in torch and its draws in a Sampler;
    // it reads and writes the core's files through a trainer built for the purpose, with these.

    /// Steps taken so far by the discriminator and the shaping Adam optimisers.
    #[getter]
    fn adam_steps(&self) -> (u64, u64) {
        (self.inner.disc_opt.adam.step, self.inner.shape_opt.adam.step)
    }

    /// A copy of the trainer's draws, at their current position.
    #[getter]
    fn sampler(&self) -> Sampler {
        Sampler { inner: self.inner.sampler.clone() }
    }

    /// Continue from the draws of `sampler` (a copy of it).
    fn set_sampler(&mut self, sampler: PyRef<'_, Sampler>) {
        self.inner.sampler = sampler.inner.clone();
    }

    /// The `f_neg_top` threshold's anchors `(start, end)`, or None (unanchored, or a fixed threshold).
    #[getter]
    fn level_anchors<'py>(&self, py: Python<'py>) -> Option<AnchorArrays<'py>> {
        match &self.inner.net.level_threshold {
            Some(LevelThreshold::Anchored { start, end, .. }) => {
                Some((start.clone().into_pyarray(py), end.clone().into_pyarray(py)))
            }
            _ => None,
        }
    }

    /// Fix the `f_neg_top` threshold at `value` (as a net saved with an anchored one loads).
    fn set_fixed_level_threshold(&mut self, value: f32) {
        self.inner.net.level_threshold = Some(LevelThreshold::Fixed(value));
    }

    /// Replace the state: every tensor of `state_dict()` (all required, no others), the Adam step counts
    /// `(disc, shape)` and the round count. Nothing changes when any tensor is missing or malformed.
    fn load_state_dict(&mut self, state: &Bound<'_, PyDict>, adam_steps: (u64, u64), n_rounds: u64) -> PyResult<()> {
        let expected = self.state_dict(state.py())?;
        if let Some(key) = state.keys().iter().find(|k| !expected.contains(k).unwrap_or(false)) {
            return Err(to_py_err(CoreError::Value(format!("unknown tensor '{key}' in the state dict"))));
        }
        let mut trainer = self.inner.clone();
        let net = &mut trainer.net;
        fill_params_from_dict(state, "", &mut net.params)?;
        let dim = [net.obs_dim];
        net.norm.mean = Array1::from(state_tensor::<f32>(state, "obs_mean", &dim, "float32")?);
        net.norm.var = Array1::from(state_tensor::<f32>(state, "obs_var", &dim, "float32")?);
        if net.norm.var.iter().any(|&v| v < 0.0) {
            return Err(to_py_err(CoreError::Value("tensor 'obs_var' has negative entries".into())));
        }
        net.norm.count = state_tensor::<f64>(state, "obs_count", &[1], "float64")?[0];
        for (prefix, opt, step) in
            [("disc_adam", &mut trainer.disc_opt, adam_steps.0), ("shape_adam", &mut trainer.shape_opt, adam_steps.1)]
        {
            fill_params_from_dict(state, &format!("{prefix}.m."), &mut opt.m)?;
            fill_params_from_dict(state, &format!("{prefix}.v."), &mut opt.v)?;
            opt.adam.step = step;
        }
        trainer.n_rounds = n_rounds;
        self.inner = trainer;
        Ok(())
    }
}

/// The finite values of tensor `name` of a state dict, which must have exactly `shape`.
fn state_tensor<T: numpy::Element + Copy + Into<f64>>(
    state: &Bound<'_, PyDict>,
    name: &str,
    shape: &[usize],
    dtype: &str,
) -> PyResult<Vec<T>> {
    let value = state
        .get_item(name)?
        .ok_or_else(|| to_py_err(CoreError::Value(format!("the state dict lacks tensor '{name}'"))))?;
    let array = array_of::<T>(&value, name, shape.len(), dtype)?;
    if array.shape() != shape {
        let got = array.shape().to_vec();
        return Err(to_py_err(CoreError::Shape(format!("tensor '{name}' has shape {got:?}, expected {shape:?}"))));
    }
    let values: Vec<T> = array.iter().copied().collect();
    if let Some(v) = values.iter().find(|v| !(**v).into().is_finite()) {
        let v: f64 = (*v).into();
        return Err(to_py_err(CoreError::Value(format!("tensor '{name}' contains a non-finite value ({v})"))));
    }
    Ok(values)
}

/// Fills `into` (whose shapes are the expected ones) with the tensors named `prefix` + its names.
fn fill_params_from_dict(state: &Bound<'_, PyDict>, prefix: &str, into: &mut NetParams) -> PyResult<()> {
    let expected: Vec<(String, Vec<usize>)> = into.named_tensors().into_iter().map(|(n, s, _)| (n, s)).collect();
    for ((name, shape), slot) in expected.iter().zip(into.slices_mut()) {
        slot.copy_from_slice(&state_tensor::<f32>(state, &format!("{prefix}{name}"), shape, "float32")?);
    }
    Ok(())
}

/// The trainer's random draws (see `_core.pyi`): the demos of each shaping step, the rows of each
/// discriminator minibatch.
#[pyclass(module = "phirl_gym._core")]
#[derive(Clone)]
pub struct Sampler {
    inner: CoreSampler,
}

#[pymethods]
impl Sampler {
    #[new]
    fn new(seed: u64) -> Self {
        Sampler { inner: CoreSampler::new(seed) }
    }

    /// `per_step` indices into `n_data` dataset demos then `n_online` online ones, as a round draws them.
    fn demo_indices(&mut self, n_data: usize, n_online: usize, per_step: usize) -> Vec<usize> {
        self.inner.demos(n_data, n_online, per_step)
    }

    /// Rows of one minibatch of `size` of `n` transitions, as a round draws them; None: the whole set.
    fn minibatch_indices(&mut self, n: usize, size: usize) -> Option<Vec<usize>> {
        self.inner.minibatch(n, size)
    }

    fn __repr__(&self) -> String {
        format!("Sampler(word_pos={})", self.inner.rng.get_word_pos())
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("FORMAT_VERSION", io::FORMAT_VERSION)?;
    m.add("REWARD_KINDS", PolicyReward::ALL.map(|(name, _)| name))?;
    m.add_class::<RewardNet>()?;
    m.add_class::<Transitions>()?;
    m.add_class::<AnnotatedDemo>()?;
    m.add_class::<Trainer>()?;
    m.add_class::<Sampler>()?;
    Ok(())
}
