//! Loads the real MuJoCo: a ball dropped from rest falls as ½·g·t² says.

use mujoco_rs::prelude::*;

const FALLING_BALL: &str = r#"
<mujoco>
  <option timestep="0.001" integrator="RK4"/>
  <worldbody>
    <body name="ball" pos="0 0 10">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"#;

#[test]
fn free_fall_matches_kinematics() {
    let model = MjModel::from_xml_string(FALLING_BALL).expect("model loads");
    let mut data = MjData::new(&model);
    let z0 = data.qpos()[2];
    for _ in 0..1000 {
        data.step();
    }
    // After 1 s of free fall from rest: Δz = −½·9.81·1² = −4.905 m, v_z = −9.81 m/s.
    let dz = data.qpos()[2] - z0;
    assert!((dz + 4.905).abs() < 1e-6, "fell {dz} m");
    assert!((data.qvel()[2] + 9.81).abs() < 1e-6, "vz = {}", data.qvel()[2]);
}
