//! `Reacher-v5` on MuJoCo, as in Gymnasium 1.x `reacher_v5.py`: frame skip 2, reward from the state after
//! the step, observation from `qpos`, `qvel` and body positions.
//!
//! After `mj_step`, MuJoCo's body positions are those computed at the start of the last sub-step, and
//! Gymnasium reads them as they are; so do we. Gymnasium's `mj_rnePostConstraint` after each step only
//! fills force outputs nothing here reads, so it is skipped.

use std::sync::{Arc, OnceLock};

use mujoco_rs::prelude::*;
use rand::Rng;

use crate::classic::{ResetRng, check_state};
use crate::{Env, EnvError, Space, Spaces, Step};

/// The MJCF model of Reacher (public for benchmarks that step raw MuJoCo on the same model).
pub const REACHER_XML: &str = include_str!("../assets/reacher.xml");
const FRAME_SKIP: usize = 2;
const NQ: usize = 4;

/// The model is compiled once per process and shared by every copy of the environment.
fn shared_model() -> Arc<MjModel> {
    static MODEL: OnceLock<Arc<MjModel>> = OnceLock::new();
    MODEL.get_or_init(|| Arc::new(MjModel::from_xml_string(REACHER_XML).expect("bundled reacher.xml compiles"))).clone()
}

/// Move a two-link arm's fingertip to a target: reward −‖fingertip − target‖ − ‖a‖², 10-value observation.
pub struct Reacher {
    data: MjData<Arc<MjModel>>,
    fingertip: usize,
    target: usize,
    rng: ResetRng,
    spaces: Spaces,
}

impl std::fmt::Debug for Reacher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reacher").field("qpos", &self.data.qpos()).finish()
    }
}

impl Default for Reacher {
    fn default() -> Self {
        let model = shared_model();
        let body = |name| model.name_to_id(MjtObjBase::mjOBJ_BODY, name).expect("body in reacher.xml");
        let (fingertip, target) = (body("fingertip"), body("target"));
        Self {
            data: MjData::new(model),
            fingertip,
            target,
            rng: ResetRng::default(),
            spaces: Spaces {
                observation: Space::uniform_box(10, f32::NEG_INFINITY, f32::INFINITY),
                action: Space::uniform_box(2, -1.0, 1.0),
            },
        }
    }
}

impl Reacher {
    /// Fingertip minus target, in world coordinates.
    fn offset(&self) -> [f64; 3] {
        let xpos = self.data.xpos();
        let (f, t) = (xpos[self.fingertip], xpos[self.target]);
        [f[0] - t[0], f[1] - t[1], f[2] - t[2]]
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let offset = self.offset();
        let values = [
            qpos[0].cos(),
            qpos[1].cos(),
            qpos[0].sin(),
            qpos[1].sin(),
            qpos[2],
            qpos[3],
            qvel[0],
            qvel[1],
            offset[0],
            offset[1],
        ];
        for (o, v) in obs.iter_mut().zip(values) {
            *o = v as f32;
        }
    }

    fn set_qpos_qvel(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }
}

impl Env for Reacher {
    fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = self.rng.get(seed);
        let mut qpos: [f64; NQ] = std::array::from_fn(|_| rng.random_range(-0.1..0.1));
        let goal = loop {
            let g: [f64; 2] = std::array::from_fn(|_| rng.random_range(-0.2..0.2));
            if g[0].hypot(g[1]) < 0.2 {
                break g;
            }
        };
        qpos[2..].copy_from_slice(&goal);
        let mut qvel: [f64; NQ] = std::array::from_fn(|_| rng.random_range(-0.005..0.005));
        qvel[2..].fill(0.0);
        self.data.reset();
        self.set_qpos_qvel(&qpos, &qvel);
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..FRAME_SKIP {
            self.data.step();
        }
        self.write_obs(obs);
        let [dx, dy, dz] = self.offset();
        // numpy: the control cost of a float32 action is summed in float32.
        let ctrl_cost: f32 = action.iter().map(|a| a * a).sum();
        let reward = -(dx * dx + dy * dy + dz * dz).sqrt() - f64::from(ctrl_cost);
        Step { reward, terminated: false, truncated: false }
    }

    fn state(&self) -> Vec<f64> {
        self.data.qpos().iter().chain(self.data.qvel()).copied().collect()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_state(state, 2 * NQ)?;
        self.data.reset();
        self.set_qpos_qvel(&state[..NQ], &state[NQ..]);
        self.write_obs(obs);
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let [dx, dy, dz] = self.offset();
        let xpos = self.data.xpos();
        let (tip, target) = (xpos[self.fingertip], xpos[self.target]);
        out.copy_from_slice(&[
            (dx * dx + dy * dy + dz * dz).sqrt(),
            dx,
            dy,
            tip[0],
            tip[1],
            target[0],
            target[1],
            qpos[0],
            qpos[1],
            qvel[0],
            qvel[1],
        ]);
    }
}
