//! First-order joint trajectories: a candidate whose tool poses differ from a reference
//! trajectory's by small offsets gets the reference plus the damped pseudo-inverse of each
//! waypoint's tool Jacobian applied to its offset (cheaper than IK by ~50x, exact to first
//! order for the bounded offsets of jitter, refinement and recovery probes).

use nalgebra::Isometry3;

use super::{Infeasibility, Trajectory};
use crate::robot::{Arm, Robot};

/// Per waypoint and arm, the damped pseudo-inverse `J^T (J J^T + l^2 I)^-1` (6x6 for a
/// 6-joint arm; zero-padded rows beyond) of the tool Jacobian along `reference`, into
/// `maps` (its buffers and `poses`' are reused: no allocation once they have grown).
pub(crate) fn jacobian_maps_into(
    robot: &Robot,
    reference: &[f64],
    h: usize,
    poses: &mut Vec<Isometry3<f64>>,
    maps: &mut Vec<[nalgebra::Matrix6<f64>; 2]>,
) {
    let dof = robot.dof();
    poses.resize(robot.num_links(), Isometry3::identity());
    let mut cols = [[0.0; 6]; crate::robot::MAX_ARM_JOINTS];
    maps.clear();
    for s in 0..h {
        let q = &reference[s * dof..(s + 1) * dof];
        robot.fk_links_into(q, poses);
        let mut out = [nalgebra::Matrix6::zeros(); 2];
        for (a, arm) in Arm::BOTH.iter().enumerate() {
            out[a] = tip_pinv(robot, *arm, poses, &mut cols, 1e-4);
        }
        maps.push(out);
    }
}

/// The damped pseudo-inverse `J^T (J J^T + l^2 I)^-1` (`l^2` = `damping_sq`) of `arm`'s tool
/// Jacobian at the link `poses` (6x6; rows beyond the arm's joints zero; zero where singular
/// beyond damping). `cols` is scratch.
pub(crate) fn tip_pinv(
    robot: &Robot,
    arm: Arm,
    poses: &[Isometry3<f64>],
    cols: &mut [[f64; 6]; crate::robot::MAX_ARM_JOINTS],
    damping_sq: f64,
) -> nalgebra::Matrix6<f64> {
    let joints = robot.arm(arm).joint_dofs.len();
    let n = joints.min(6);
    robot.tip_jacobian_into(arm, poses, &mut cols[..joints]);
    let mut j = nalgebra::Matrix6::<f64>::zeros();
    for c in 0..n {
        for r in 0..6 {
            j[(r, c)] = cols[c][r];
        }
    }
    let jjt = j * j.transpose() + nalgebra::Matrix6::identity() * damping_sq;
    jjt.try_inverse()
        .map_or_else(nalgebra::Matrix6::zeros, |inv| j.transpose() * inv)
}

/// A candidate's joint trajectory to first order around `reference`: waypoint `s` gets
/// `J_s^+ ((s + 1) offset)` per arm; gripper targets come from the actions. Limits are
/// checked as in IK: a violation makes the candidate infeasible.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linearized(
    robot: &Robot,
    base: &[f64],
    reference: &[f64],
    maps: &[[nalgebra::Matrix6<f64>; 2]],
    params: &[f64],
    actions: &[f64],
    dt: f64,
    enforce_velocity: bool,
    out: &mut Trajectory,
) {
    let dof = robot.dof();
    let h = maps.len();
    let width = actions.len() / h.max(1);
    out.q.clear();
    out.q.extend_from_slice(&reference[..h * dof]);
    out.steps = h;
    out.infeasible = None;
    out.max_position_error = 0.0;
    out.max_rotation_error = 0.0;
    out.ik_iterations = 0;
    for s in 0..h {
        let mut col = 0;
        for (a, arm) in Arm::BOTH.iter().enumerate() {
            let chain = robot.arm(*arm);
            let off =
                nalgebra::Vector6::from_column_slice(&params[a * 6..a * 6 + 6]) * (s + 1) as f64;
            let dq = maps[s][a] * off;
            for (k, &d) in chain.joint_dofs.iter().enumerate().take(6) {
                out.q[s * dof + d] += dq[k];
            }
            for (g, &d) in chain.gripper_dofs.iter().enumerate() {
                let j = &robot.joints()[d];
                let prev = if s == 0 {
                    base[d]
                } else {
                    out.q[(s - 1) * dof + d]
                };
                let step = j.velocity * dt;
                out.q[s * dof + d] = actions[s * width + col + 6 + g]
                    .clamp(j.lower, j.upper)
                    .clamp(prev - step, prev + step);
            }
            col += 6 + chain.gripper_dofs.len();
        }
        for (d, j) in robot.joints().iter().enumerate() {
            if j.gripper || out.infeasible.is_some() {
                continue;
            }
            let v = out.q[s * dof + d];
            let prev = if s == 0 {
                base[d]
            } else {
                out.q[(s - 1) * dof + d]
            };
            if v < j.lower || v > j.upper {
                out.infeasible = Some(Infeasibility::PositionLimit {
                    step: s,
                    dof: d,
                    value: v,
                });
            } else if enforce_velocity && (v - prev).abs() > j.velocity * dt * (1.0 + 1e-9) {
                out.infeasible = Some(Infeasibility::VelocityLimit {
                    step: s,
                    dof: d,
                    speed: (v - prev).abs() / dt,
                });
            }
        }
        for (d, j) in robot.joints().iter().enumerate() {
            out.q[s * dof + d] = out.q[s * dof + d].clamp(j.lower, j.upper);
        }
    }
}
