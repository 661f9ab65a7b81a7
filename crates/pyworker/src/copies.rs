//! Gymnasium's copies as the acting loop's [`VectorEnv`]: each step holds the GIL for the Python
//! `GymCopies.step` call and the two arrays it returns (the rows in f32, the rewards as Gymnasium gave
//! them, in f64), and checks here whether φ is finite, as [`rewardmux_envs::VecEnv`] does for the
//! built-in copies. The episodes' returns and lengths are the acting loop's, as for the built-in ones.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rewardmux_envs::{EnvError, SignalSet, VecStep, VectorEnv};

/// K copies behind a Python `GymCopies`.
pub(crate) struct PyCopies {
    object: Py<PyAny>,
    obs_dim: usize,
    num_signals: usize,
    /// The run's expressions, evaluated here on each observation; `None`: Python's functions.
    expressions: Option<SignalSet>,
    /// An observation in double precision, for the expressions.
    features: Vec<f64>,
    /// The states to act on next and their φ (after any reset).
    obs: Vec<f32>,
    phi: Vec<f32>,
    copies: usize,
    step: VecStep,
}

/// `array`'s numbers, which must be `len` of them in one contiguous block.
fn numbers<'a, T: numpy::Element>(
    array: &'a numpy::PyReadonlyArray<'_, T, impl numpy::ndarray::Dimension>,
    len: usize,
    what: &str,
) -> PyResult<&'a [T]> {
    let slice = array.as_slice().map_err(|e| PyValueError::new_err(format!("{what}: {e}")))?;
    if slice.len() != len {
        return Err(PyValueError::new_err(format!("{what} has {} numbers, not {len}", slice.len())));
    }
    Ok(slice)
}

/// φ of every expression at `obs` into `out`, through `features` (the observation in f64).
fn evaluate(set: &SignalSet, obs: &[f32], features: &mut [f64], out: &mut [f32]) {
    for (f, &o) in features.iter_mut().zip(obs) {
        *f = f64::from(o);
    }
    set.evaluate(features, out);
}

impl PyCopies {
    /// Wraps `object` (reset already), reading its first observations and potentials; with
    /// `expressions`, the potentials are theirs (Python's copies then evaluate none).
    pub(crate) fn new(object: Bound<'_, PyAny>, expressions: Option<SignalSet>) -> PyResult<Self> {
        let copies: usize = object.getattr("copies")?.extract()?;
        let obs_dim: usize = object.getattr("obs_dim")?.extract()?;
        let python_signals: usize = object.getattr("num_signals")?.extract()?;
        let (obs, phi): (PyReadonlyArray2<'_, f32>, PyReadonlyArray2<'_, f32>) =
            object.call_method0("observations")?.extract()?;
        let obs = numbers(&obs, copies * obs_dim, "observations")?.to_vec();
        let mut phi = numbers(&phi, copies * python_signals, "potentials")?.to_vec();
        let num_signals = expressions.as_ref().map_or(python_signals, SignalSet::len);
        let mut features = vec![0.0; obs_dim];
        if let Some(set) = &expressions {
            phi = vec![0.0; copies * num_signals];
            for (o, p) in obs.chunks_exact(obs_dim).zip(phi.chunks_exact_mut(num_signals)) {
                evaluate(set, o, &mut features, p);
            }
        }
        let step = VecStep::zeroed(copies, obs_dim, num_signals);
        let object = object.unbind();
        Ok(Self { object, obs_dim, num_signals, expressions, features, obs, phi, copies, step })
    }

    /// Calls `GymCopies.step` and copies the row it returns per copy into the step's columns (s′,
    /// φ(s′), the next s, its φ, terminated, truncated), and its rewards.
    fn step_in_python(&mut self, py: Python<'_>, actions: &[f32]) -> PyResult<()> {
        let copies = self.copies;
        let d = self.obs_dim;
        // Python's own potentials, when it has them; the expressions' are filled in after.
        let n = if self.expressions.is_some() { 0 } else { self.num_signals };
        let width = 2 * d + 2 * n + 2;
        let out = self.object.bind(py).call_method1("step", (PyArray1::from_slice(py, actions),))?;
        let (rows, rewards): (PyReadonlyArray2<'_, f32>, PyReadonlyArray1<'_, f64>) = out.extract()?;
        let rows = numbers(&rows, copies * width, "a step's rows")?;
        let rewards = numbers(&rewards, copies, "a step's rewards")?;
        self.step.env_reward.copy_from_slice(rewards);
        for (trained, &reward) in self.step.reward.iter_mut().zip(rewards) {
            *trained = reward as f32;
        }
        for (k, row) in rows.chunks_exact(width).enumerate() {
            let (next_obs, rest) = row.split_at(d);
            let (next_phi, rest) = rest.split_at(n);
            let (obs, rest) = rest.split_at(d);
            let (phi, flags) = rest.split_at(n);
            self.step.next_obs[k * d..(k + 1) * d].copy_from_slice(next_obs);
            self.step.next_phi[k * n..(k + 1) * n].copy_from_slice(next_phi);
            self.obs[k * d..(k + 1) * d].copy_from_slice(obs);
            self.phi[k * n..(k + 1) * n].copy_from_slice(phi);
            (self.step.terminated[k], self.step.truncated[k]) = (flags[0] != 0.0, flags[1] != 0.0);
        }
        Ok(())
    }

    /// The expressions' φ(s′) and φ of the next s, per copy (no Python is involved: after the GIL is
    /// given back).
    fn evaluate_expressions(&mut self) {
        let Some(set) = &self.expressions else { return };
        let (d, n) = (self.obs_dim, self.num_signals);
        for k in 0..self.copies {
            let rows = k * n..(k + 1) * n;
            let next_obs = &self.step.next_obs[k * d..(k + 1) * d];
            evaluate(set, next_obs, &mut self.features, &mut self.step.next_phi[rows.clone()]);
            evaluate(set, &self.obs[k * d..(k + 1) * d], &mut self.features, &mut self.phi[rows]);
        }
    }
}

impl Drop for PyCopies {
    /// A session's copies are closed when it ends (a reconnect makes new ones).
    fn drop(&mut self) {
        Python::attach(|py| {
            if let Err(e) = self.object.bind(py).call_method0("close") {
                super::described(py, &e);
            }
        });
    }
}

impl VectorEnv for PyCopies {
    fn len(&self) -> usize {
        self.copies
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn obs(&self) -> &[f32] {
        &self.obs
    }

    fn step(&mut self, actions: &[f32]) -> Result<&VecStep, EnvError> {
        let n = self.num_signals;
        self.step.obs.copy_from_slice(&self.obs);
        self.step.phi.copy_from_slice(&self.phi);
        Python::attach(|py| self.step_in_python(py, actions).map_err(|e| EnvError::Failed(super::described(py, &e))))?;
        self.evaluate_expressions();
        for k in 0..self.copies {
            let signals = k * n..(k + 1) * n;
            let finite = |phi: &[f32]| phi[signals.clone()].iter().all(|p| p.is_finite());
            self.step.phi_finite[k] = finite(&self.step.phi) && finite(&self.step.next_phi);
        }
        Ok(&self.step)
    }
}
