//! Shared scene and trajectories for the benches: the shipped dual PiPER holding a cup
//! (cylinder) in the left gripper, arms reaching into the shared workspace, and smooth
//! 16-step joint chunks at 30 Hz.

#![allow(
    dead_code,
    missing_docs,
    clippy::expect_used,
    clippy::unwrap_used,
    clippy::should_implement_trait
)]

use cofree_core::clearance::CollisionChecker;
use cofree_core::robot::{Arm, Robot, Shape};
use nalgebra::Isometry3;

pub const H: usize = 16;
pub const DT: f64 = 1.0 / 30.0;

pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn sym(&mut self) -> f64 {
        2.0 * self.next() - 1.0
    }
}

/// The shipped robot with a cup in the left gripper (None, with the reason printed, when
/// it cannot be built: the bench is then skipped).
pub fn checker() -> Option<CollisionChecker> {
    let built = Robot::piper_dual().and_then(|robot| CollisionChecker::new(robot, 0.0));
    let mut c = ok_or_skip(built, "checker")?;
    let attached = c.attach(
        Arm::Left,
        Shape::Cylinder {
            radius: 0.03,
            length: 0.1,
        },
        Isometry3::translation(0.0, 0.0, 0.02),
    );
    ok_or_skip(attached, "attach")?;
    Some(c)
}

/// The value, or None with the error printed (the bench that needs it is skipped).
pub fn ok_or_skip<T, E: std::fmt::Display>(r: Result<T, E>, what: &str) -> Option<T> {
    r.map_err(|e| eprintln!("bench skipped: {what}: {e}")).ok()
}

/// A configuration with both arms reaching forward and inward.
pub fn reach_pose(robot: &Robot, rng: &mut Rng) -> Vec<f64> {
    let mut q = vec![0.0; robot.dof()];
    // left arm yaws right (-), right arm yaws left (+)
    q[0] = -0.5 + 0.3 * rng.sym();
    q[1] = 1.2 + 0.3 * rng.sym();
    q[2] = -1.1 + 0.3 * rng.sym();
    q[3] = 0.3 * rng.sym();
    q[4] = 0.5 + 0.3 * rng.sym(); // wrist away from its J5 = 0 singularity
    q[5] = 0.5 * rng.sym();
    q[6] = 0.5 + 0.3 * rng.sym();
    q[7] = 1.2 + 0.3 * rng.sym();
    q[8] = -1.1 + 0.3 * rng.sym();
    q[9] = 0.3 * rng.sym();
    q[10] = -0.5 + 0.3 * rng.sym();
    q[11] = 0.5 * rng.sym();
    q[12] = 0.02;
    q[13] = 0.02;
    robot.clamp(&mut q);
    q
}

/// `n` (start, 16-step joint chunk) pairs: constant random joint velocity up to 1 rad/s.
pub fn joint_chunks(robot: &Robot, n: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Rng(seed | 1);
    let dof = robot.dof();
    (0..n)
        .map(|_| {
            let q0 = reach_pose(robot, &mut rng);
            let v: Vec<f64> = (0..dof)
                .map(|i| if i < 12 { rng.sym() } else { 0.0 })
                .collect();
            let mut chunk = Vec::with_capacity(H * dof);
            for k in 1..=H {
                let mut q: Vec<f64> = q0
                    .iter()
                    .zip(&v)
                    .map(|(a, b)| a + b * DT * k as f64)
                    .collect();
                robot.clamp(&mut q);
                chunk.extend(q);
            }
            (q0, chunk)
        })
        .collect()
}

/// `n` (start, 16-step Cartesian chunk): each arm translates up to 5 mm and rotates up to
/// 0.005 rad per step (0.15 m/s, 0.15 rad/s at 30 Hz).
pub fn cartesian_chunks(robot: &Robot, n: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = Rng(seed | 1);
    (0..n)
        .map(|_| {
            let q0 = reach_pose(robot, &mut rng);
            let mut row = [0.0; 14];
            for a in 0..2 {
                for k in 0..3 {
                    row[a * 7 + k] = 0.005 * rng.sym();
                    row[a * 7 + 3 + k] = 0.005 * rng.sym();
                }
                row[a * 7 + 6] = 0.02;
            }
            let chunk: Vec<f64> = (0..H).flat_map(|_| row).collect();
            (q0, chunk)
        })
        .collect()
}
