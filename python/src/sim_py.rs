//! `koopman_mpc.sim`: the plant, references and data sets of the `sim` crate.
use crate::arrays::{Dim, array_arg, asarray_f64, finite_arg, to_numpy};
use crate::config::{config_arg, parse_config, to_python};
use crate::errors::{SimError, sim_err};
use numpy::{PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim::{
    BicycleParams, Dataset, DatasetConfig, DisturbanceConfig, FarTestConfig, Input, InputLimits,
    PlantConfig, ReferenceConfig, State,
};

/// The simulated robot (`sim::Plant`): true parameters, saturation, optional disturbance.
#[pyclass(module = "koopman_mpc._native", name = "Plant", frozen)]
pub struct PyPlant {
    plant: sim::Plant,
    disturbance: DisturbanceConfig,
}

#[pymethods]
impl PyPlant {
    /// `Plant(dt, config=None, disturbance=None)`: `config` is a `PlantConfig` table (dict or
    /// TOML text: `params`, `limits`, `substeps`), `disturbance` a `DisturbanceConfig` table.
    #[new]
    #[pyo3(signature = (dt, config=None, disturbance=None))]
    fn new(
        dt: f64,
        config: Option<&Bound<'_, PyAny>>,
        disturbance: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let config: PlantConfig = config_arg(config, "config")?;
        let disturbance: DisturbanceConfig = config_arg(disturbance, "disturbance")?;
        let d = disturbance.build().map_err(sim_err)?;
        let plant = sim::Plant::new(config, dt)
            .map_err(sim_err)?
            .with_disturbance(d);
        Ok(Self { plant, disturbance })
    }

    /// Sample time (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.plant.dt()
    }

    /// The plant configuration as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.plant.config())
    }

    /// The disturbance configuration as a dict.
    #[getter]
    fn disturbance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.disturbance)
    }

    /// One sample from state `x` (3,) under the command `u` (2,) at time `t`.
    #[pyo3(signature = (x, u, t=0.0))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        t: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let x = state_arg(x, "x")?;
        let u = input_arg(u, "u")?;
        let t = finite_arg(t, "t")?;
        let next = self.plant.step(&x, &u, t);
        to_numpy(py, next.as_slice().to_vec(), &[3])
    }

    /// The input the wheels see for the command `u` (2,) at time `t` (disturbed, saturated).
    #[pyo3(signature = (u, t=0.0))]
    fn applied_input<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        t: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let u = input_arg(u, "u")?;
        let t = finite_arg(t, "t")?;
        to_numpy(
            py,
            self.plant.applied_input(&u, t).as_slice().to_vec(),
            &[2],
        )
    }

    /// Open loop from `x0` (3,) under the inputs `u` (S, 2), the first at time `t0`:
    /// returns the states (S+1, 3), `x0` first.
    #[pyo3(signature = (x0, u, t0=0.0))]
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        t0: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let x0 = state_arg(x0, "x0")?;
        let u = array_arg(u, "u", &[Dim::Any("S"), Dim::Is(2)])?;
        let t0 = finite_arg(t0, "t0")?;
        let steps = u.shape[0];
        let dt = self.plant.dt();
        let out = py.detach(|| {
            let mut out = Vec::with_capacity((steps + 1) * 3);
            let mut x = x0;
            out.extend_from_slice(x.as_slice());
            for k in 0..steps {
                let uk = Input::new(u.data[2 * k], u.data[2 * k + 1]);
                x = self.plant.step(&x, &uk, t0 + k as f64 * dt);
                out.extend_from_slice(x.as_slice());
            }
            out
        });
        to_numpy(py, out, &[steps + 1, 3])
    }

    fn __repr__(&self) -> String {
        let c = self.plant.config();
        format!(
            "Plant(dt={}, wheelbase={}, rear_axle_distance={}, understeer_gain={}, substeps={})",
            self.plant.dt(),
            c.params.wheelbase,
            c.params.rear_axle_distance,
            c.params.understeer_gain,
            c.substeps
        )
    }
}

/// The simulated robot as a real one is (`sim::Robot`): the plant of `config` behind its
/// command delay, lagging actuators and pose measurement (all off by default: then it is
/// `Plant` stepped in place).
#[pyclass(module = "koopman_mpc._native", name = "Robot")]
pub struct PyRobot {
    robot: sim::Robot,
    k: usize,
}

#[pymethods]
impl PyRobot {
    /// `Robot(dt, config=None, disturbance=None, x0=None)`: `config` is a `PlantConfig` table
    /// (dict or TOML text: `params`, `limits`, `substeps`, `robot` = `"ideal"` or
    /// `"realistic"`, `measurement`, `delay`, `actuators`, `seed`), `disturbance` a
    /// `DisturbanceConfig` table, `x0` the initial true state (3,) (default the origin).
    #[new]
    #[pyo3(signature = (dt, config=None, disturbance=None, x0=None))]
    fn new(
        dt: f64,
        config: Option<&Bound<'_, PyAny>>,
        disturbance: Option<&Bound<'_, PyAny>>,
        x0: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let plant = PyPlant::new(dt, config, disturbance)?.plant;
        let x0 = match x0 {
            Some(x) if !x.is_none() => state_arg(x, "x0")?,
            _ => State::zeros(),
        };
        Ok(Self {
            robot: sim::Robot::new(plant, x0),
            k: 0,
        })
    }

    /// Steps taken so far.
    #[getter]
    fn k(&self) -> usize {
        self.k
    }

    /// The true state `x_k` (3,).
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.robot.state().as_slice().to_vec(), &[3])
    }

    /// The reported pose `y_k` (3,): noisy, its heading wrapped where configured.
    #[getter]
    fn measured<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.robot.measured().as_slice().to_vec(), &[3])
    }

    /// The actuators' value `a_k` (2,): the reported `v, δ`.
    #[getter]
    fn actuators<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        to_numpy(py, self.robot.actuators().as_slice().to_vec(), &[2])
    }

    /// The commands sent but not yet arrived (d, 2), oldest first.
    #[getter]
    fn in_flight<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let data: Vec<f64> = self.robot.in_flight().flat_map(|u| [u[0], u[1]]).collect();
        let d = data.len() / 2;
        to_numpy(py, data, &[d, 2])
    }

    /// The imperfections, resolved from the preset and the tables, as a dict.
    #[getter]
    fn parts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.robot.parts())
    }

    /// Sends the command `u` (2,) at step k (time `t`, default `k · dt`) and advances to
    /// k + 1; returns the new reported pose (3,).
    #[pyo3(signature = (u, t=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        t: Option<f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let u = input_arg(u, "u")?;
        let t = match t {
            Some(t) => finite_arg(t, "t")?,
            None => self.k as f64 * self.robot.plant().dt(),
        };
        self.robot.step(&u, t);
        self.k += 1;
        self.measured(py)
    }

    fn __repr__(&self) -> String {
        let p = self.robot.parts();
        format!(
            "Robot(dt={}, k={}, position_std={}, heading_std={}, heading={:?}, delay={}, \
             time_constant={:?}, rate_limit={:?})",
            self.robot.plant().dt(),
            self.k,
            p.measurement.position_std,
            p.measurement.heading_std,
            p.measurement.heading,
            p.delay,
            p.actuators.time_constant,
            p.actuators.rate_limit
        )
    }
}

/// Reads a state argument of shape (3,).
pub fn state_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<State> {
    let a = array_arg(obj, name, &[Dim::Is(3)])?;
    Ok(State::new(a.data[0], a.data[1], a.data[2]))
}

/// Reads an input argument of shape (2,).
pub fn input_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Input> {
    let a = array_arg(obj, name, &[Dim::Is(2)])?;
    Ok(Input::new(a.data[0], a.data[1]))
}

/// Wraps an angle (or each angle of an array) to (−π, π].
#[pyfunction]
pub fn wrap_angle<'py>(py: Python<'py>, angle: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(a) = angle.extract::<f64>() {
        return Ok(sim::wrap_angle(a).into_pyobject(py)?.into_any());
    }
    let arr = asarray_f64(angle, "angle", "a float or a float array")?;
    let out = arr.readonly().as_array().mapv(sim::wrap_angle);
    Ok(numpy::IntoPyArray::into_pyarray(out, py).into_any())
}

/// The simulated robot's true parameters (hidden from the controller) as a dict.
#[pyfunction]
pub fn plant_params(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &BicycleParams::plant())
}

/// The parameters the controller believes as a dict.
#[pyfunction]
pub fn nominal_params(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &BicycleParams::nominal())
}

/// The default plant configuration as a dict.
#[pyfunction]
pub fn default_plant_config(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &PlantConfig::default())
}

/// The default data set configuration as a dict (the paper's: 20,000 × 200 at 0.02 s).
#[pyfunction]
pub fn default_dataset_config(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, &DatasetConfig::default())
}

fn reference_config(spec: &Bound<'_, PyAny>) -> PyResult<ReferenceConfig> {
    if let Ok(name) = spec.extract::<String>() {
        if let Some(path) = name.strip_prefix("csv:") {
            let text = std::fs::read_to_string(path).map_err(|e| {
                pyo3::exceptions::PyOSError::new_err(format!(
                    "reference `{name}`: cannot read `{path}`: {e}"
                ))
            })?;
            let points = sim::reference::parse_points_csv(&text).map_err(sim_err)?;
            return Ok(ReferenceConfig::Points { points });
        }
        return ReferenceConfig::by_name(&name).map_err(sim_err);
    }
    if spec.cast::<PyDict>().is_ok() {
        return parse_config(spec, "reference");
    }
    let a = array_arg(spec, "reference", &[Dim::Any("K"), Dim::Is(3)])?;
    let points = a.data.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(ReferenceConfig::Points { points })
}

/// A sampled reference from the arguments of [`reference`].
pub fn reference_trajectory(
    spec: &Bound<'_, PyAny>,
    dt: f64,
    duration: f64,
    nominal: Option<&Bound<'_, PyAny>>,
    limits: Option<&Bound<'_, PyAny>>,
) -> PyResult<sim::ReferenceTrajectory> {
    let config = reference_config(spec)?;
    let nominal: BicycleParams = match nominal {
        Some(n) if !n.is_none() => parse_config(n, "nominal")?,
        _ => BicycleParams::nominal(),
    };
    nominal.validate("nominal").map_err(sim_err)?;
    let limits: InputLimits = config_arg(limits, "limits")?;
    limits.validate().map_err(sim_err)?;
    config
        .build()
        .map_err(sim_err)?
        .sample(dt, duration, &nominal, &limits)
        .map_err(sim_err)
}

/// `reference(spec, dt, duration, nominal=None, limits=None)`: samples a reference at `dt`
/// for `t ∈ [0, duration]`. `spec` is a name (`circle`, `double-lane-change`, `square`,
/// `figure-eight`), `csv:PATH`, a `ReferenceConfig` dict (`kind = ...`) or points `(K, 3)` of
/// `t, X, Y`. Returns a dict of arrays `t` (K,), `x_r` (K, 3), `u_r` (K, 2), `curvature` (K,).
#[pyfunction]
#[pyo3(signature = (spec, dt, duration, nominal=None, limits=None))]
pub fn reference<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    dt: f64,
    duration: f64,
    nominal: Option<&Bound<'py, PyAny>>,
    limits: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let trajectory = reference_trajectory(spec, dt, duration, nominal, limits)?;
    let k = trajectory.points.len();
    let mut t = Vec::with_capacity(k);
    let mut x = Vec::with_capacity(3 * k);
    let mut u = Vec::with_capacity(2 * k);
    let mut curvature = Vec::with_capacity(k);
    for p in &trajectory.points {
        t.push(p.t);
        x.extend_from_slice(p.state.as_slice());
        u.extend_from_slice(p.input.as_slice());
        curvature.push(p.curvature);
    }
    let d = PyDict::new(py);
    d.set_item("t", to_numpy(py, t, &[k])?)?;
    d.set_item("x_r", to_numpy(py, x, &[k, 3])?)?;
    d.set_item("u_r", to_numpy(py, u, &[k, 2])?)?;
    d.set_item("curvature", to_numpy(py, curvature, &[k])?)?;
    d.set_item("dt", trajectory.dt)?;
    Ok(d)
}

/// A data set as the dict that `numpy.load` gives for a `kmpc dataset` file.
pub fn dataset_to_dict<'py>(
    py: Python<'py>,
    data: Dataset,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let p = data.plant;
    d.set_item("x", to_numpy(py, data.x, &[data.n, data.steps + 1, 3])?)?;
    d.set_item("u", to_numpy(py, data.u, &[data.n, data.steps, 2])?)?;
    d.set_item("dt", data.dt)?;
    d.set_item("wheelbase", p.params.wheelbase)?;
    d.set_item("rear_axle_distance", p.params.rear_axle_distance)?;
    d.set_item("understeer_gain", p.params.understeer_gain)?;
    d.set_item("substeps", p.substeps as f64)?;
    d.set_item("v_max", p.limits.v_max)?;
    d.set_item("delta_max", p.limits.delta_max)?;
    d.set_item("seed", seed as f64)?;
    Ok(d)
}

fn scalar_item(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Option<f64>> {
    match d.get_item(key)? {
        None => Ok(None),
        Some(v) => {
            let a = array_arg(&v, &format!("data[\"{key}\"]"), &[])?;
            Ok(Some(a.data[0]))
        }
    }
}

/// Reads a data set dict (`x` (N, S+1, 3), `u` (N, S, 2), `dt`, optional plant parameters).
pub fn dataset_from_dict(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Dataset> {
    let d = obj.cast::<PyDict>().map_err(|_| {
        PyValueError::new_err(format!(
            "argument `{name}`: expected a dict with arrays `x`, `u` and `dt`"
        ))
    })?;
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(key)?
            .ok_or_else(|| PyValueError::new_err(format!("argument `{name}`: missing key `{key}`")))
    };
    let x = array_arg(
        &get("x")?,
        &format!("{name}[\"x\"]"),
        &[Dim::Any("N"), Dim::Any("S+1"), Dim::Is(3)],
    )?;
    let (n, steps) = (x.shape[0], x.shape[1].saturating_sub(1));
    if steps == 0 {
        return Err(PyValueError::new_err(format!(
            "argument `{name}[\"x\"]`: needs at least 2 states per trajectory"
        )));
    }
    let u = array_arg(
        &get("u")?,
        &format!("{name}[\"u\"]"),
        &[Dim::Is(n), Dim::Is(steps), Dim::Is(2)],
    )?;
    let dt = array_arg(&get("dt")?, &format!("{name}[\"dt\"]"), &[])?.data[0];
    let mut plant = PlantConfig::default();
    if let Some(v) = scalar_item(d, "wheelbase")? {
        plant.params.wheelbase = v;
    }
    if let Some(v) = scalar_item(d, "rear_axle_distance")? {
        plant.params.rear_axle_distance = v;
    }
    if let Some(v) = scalar_item(d, "understeer_gain")? {
        plant.params.understeer_gain = v;
    }
    if let Some(v) = scalar_item(d, "substeps")? {
        plant.substeps = v.max(1.0) as usize;
    }
    if let Some(v) = scalar_item(d, "v_max")? {
        plant.limits.v_max = v;
    }
    if let Some(v) = scalar_item(d, "delta_max")? {
        plant.limits.delta_max = v;
    }
    let data = Dataset {
        n,
        steps,
        dt,
        plant,
        x: x.data,
        u: u.data,
    };
    data.validate()
        .map_err(|e| SimError::new_err(format!("argument `{name}`: {e}")))?;
    Ok(data)
}

/// `generate_dataset(config=None)`: the paper's data set in memory (every trajectory from the
/// zero state); `config` is a `DatasetConfig` dict or TOML text. Returns a dict like a
/// `kmpc dataset` file.
#[pyfunction]
#[pyo3(signature = (config=None))]
pub fn generate_dataset<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config: DatasetConfig = config_arg(config, "config")?;
    let data = py
        .detach(|| sim::dataset::generate(&config, &|_| {}))
        .map_err(sim_err)?;
    dataset_to_dict(py, data, config.seed)
}

/// `split_dataset(data, config=None)`: the seeded 80/10/10 split of `sim::dataset::split`.
/// Returns `{"train": ..., "val": ..., "test": ...}`.
#[pyfunction]
#[pyo3(signature = (data, config=None))]
pub fn split_dataset<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyAny>,
    config: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config: DatasetConfig = config_arg(config, "config")?;
    config.validate().map_err(sim_err)?;
    let data = dataset_from_dict(data, "data")?;
    let splits = py.detach(|| sim::dataset::split(&data, &config));
    let d = PyDict::new(py);
    d.set_item("train", dataset_to_dict(py, splits.train, config.seed)?)?;
    d.set_item("val", dataset_to_dict(py, splits.val, config.seed)?)?;
    d.set_item("test", dataset_to_dict(py, splits.test, config.seed)?)?;
    Ok(d)
}

/// `generate_far_test(config=None, far=None)`: the far-from-origin test set (random start
/// poses) with the inputs of `config` (`DatasetConfig`) and `far` (`FarTestConfig`).
#[pyfunction]
#[pyo3(signature = (config=None, far=None))]
pub fn generate_far_test<'py>(
    py: Python<'py>,
    config: Option<&Bound<'py, PyAny>>,
    far: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let config: DatasetConfig = config_arg(config, "config")?;
    let far: FarTestConfig = config_arg(far, "far")?;
    let data = py
        .detach(|| sim::dataset::generate_far_test(&config, &far, &|_| {}))
        .map_err(sim_err)?;
    dataset_to_dict(py, data, far.seed)
}

/// Registers the sim functions and classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlant>()?;
    m.add_class::<PyRobot>()?;
    m.add_function(wrap_pyfunction!(wrap_angle, m)?)?;
    m.add_function(wrap_pyfunction!(plant_params, m)?)?;
    m.add_function(wrap_pyfunction!(nominal_params, m)?)?;
    m.add_function(wrap_pyfunction!(default_plant_config, m)?)?;
    m.add_function(wrap_pyfunction!(default_dataset_config, m)?)?;
    m.add_function(wrap_pyfunction!(reference, m)?)?;
    m.add_function(wrap_pyfunction!(generate_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(split_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(generate_far_test, m)?)?;
    Ok(())
}
