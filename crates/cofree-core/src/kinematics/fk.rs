//! Forward kinematics and Jacobians.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::robot::{Arm, Motion, Robot};

impl Robot {
    /// Parent link frame -> link frame for link `k` at configuration `q`.
    #[inline]
    pub(crate) fn link_local(&self, k: usize, q: &[f64]) -> Isometry3<f64> {
        let node = &self.links[k];
        match (node.motion, node.dof) {
            (Motion::Revolute(axis), Some(d)) => {
                let angle = d.multiplier * q[d.dof] + d.offset;
                node.origin * UnitQuaternion::from_axis_angle(&axis, angle)
            }
            (Motion::Prismatic(axis), Some(d)) => {
                let s = d.multiplier * q[d.dof] + d.offset;
                node.origin * Translation3::from(axis.into_inner() * s)
            }
            _ => node.origin,
        }
    }

    /// World poses of every link at configuration `q` (joint-vector order, see
    /// [`Robot::joint_names`]) into `out` (length [`Robot::num_links`]).
    pub fn fk_links_into(&self, q: &[f64], out: &mut [Isometry3<f64>]) {
        debug_assert_eq!(q.len(), self.dof());
        debug_assert_eq!(out.len(), self.links.len());
        for k in 0..self.links.len() {
            let local = self.link_local(k, q);
            out[k] = match self.links[k].parent {
                Some(p) => out[p] * local,
                None => local,
            };
        }
    }

    /// World poses of the links `path` at configuration `q` into `out` (length
    /// [`Robot::num_links`]); the other entries are left as they are. `path` lists link
    /// indices in ascending order and holds every ancestor of each of its links (see
    /// [`Robot::ancestor_path`]): each pose is then the one [`Robot::fk_links_into`] gives.
    pub(crate) fn fk_path_into(&self, q: &[f64], path: &[u32], out: &mut [Isometry3<f64>]) {
        debug_assert_eq!(out.len(), self.links.len());
        for &k in path {
            let k = k as usize;
            let local = self.link_local(k, q);
            out[k] = match self.links[k].parent {
                Some(p) => out[p] * local,
                None => local,
            };
        }
    }

    /// The links whose poses place links `of`: each of them and all their ancestors,
    /// ascending (an argument for [`Robot::fk_path_into`]).
    pub(crate) fn ancestor_path(&self, of: &[usize]) -> Vec<u32> {
        let mut path = Vec::new();
        for &l in of {
            let mut k = Some(l);
            while let Some(i) = k {
                path.push(i as u32);
                k = self.links[i].parent;
            }
        }
        path.sort_unstable();
        path.dedup();
        path
    }

    /// World poses of every link at configuration `q`.
    pub fn fk_links(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out = vec![Isometry3::identity(); self.links.len()];
        self.fk_links_into(q, &mut out);
        out
    }

    /// World pose of one arm's tip link (its end-effector) at `q`.
    pub fn fk_tip(&self, arm: Arm, q: &[f64]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for &k in &self.arms[arm.index()].tip_path {
            t *= self.link_local(k, q);
        }
        t
    }

    /// World poses of both end-effectors, left first.
    pub fn ee_poses(&self, q: &[f64]) -> [Isometry3<f64>; 2] {
        [self.fk_tip(Arm::Left, q), self.fk_tip(Arm::Right, q)]
    }

    /// Linear-velocity Jacobian of a world point rigidly attached to link `link`:
    /// `out[d]` = d(point)/d(q[d]) (m/rad or m/m), for every degree of freedom. `poses` are
    /// the link poses from [`Robot::fk_links_into`] at the same configuration.
    pub fn point_jacobian_into(
        &self,
        link: usize,
        point: &Point3<f64>,
        poses: &[Isometry3<f64>],
        out: &mut [Vector3<f64>],
    ) {
        out.iter_mut().for_each(|c| *c = Vector3::zeros());
        let mut k = Some(link);
        while let Some(i) = k {
            let node = &self.links[i];
            if let Some(d) = node.dof {
                let pose = &poses[i];
                match node.motion {
                    Motion::Revolute(axis) => {
                        let a = pose.rotation * axis.into_inner();
                        let r = point - Point3::from(pose.translation.vector);
                        out[d.dof] += d.multiplier * a.cross(&r);
                    }
                    Motion::Prismatic(axis) => {
                        out[d.dof] += d.multiplier * (pose.rotation * axis.into_inner());
                    }
                    Motion::Fixed => {}
                }
            }
            k = node.parent;
        }
    }

    /// Geometric Jacobian of one arm's tip w.r.t. its arm joints (world frame): column `j` is
    /// `[linear (m/rad); angular (rad/rad)]` for arm joint `j`, written to `out[j]`.
    pub fn tip_jacobian_into(&self, arm: Arm, poses: &[Isometry3<f64>], out: &mut [[f64; 6]]) {
        let chain = &self.arms[arm.index()];
        let p = poses[chain.tip].translation.vector;
        for (col, &k) in out.iter_mut().zip(&chain.joint_links) {
            let pose = &poses[k];
            *col = match self.links[k].motion {
                Motion::Revolute(axis) => {
                    let a = pose.rotation * axis.into_inner();
                    let v = a.cross(&(p - pose.translation.vector));
                    [v.x, v.y, v.z, a.x, a.y, a.z]
                }
                Motion::Prismatic(axis) => {
                    let a = pose.rotation * axis.into_inner();
                    [a.x, a.y, a.z, 0.0, 0.0, 0.0]
                }
                Motion::Fixed => [0.0; 6],
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::Robot;

    fn robot() -> Robot {
        Robot::piper_dual().unwrap()
    }

    /// SDK DH (firmware >= S-V1.6-3, `dh_is_offset=1`): flange at q = 0 is
    /// (56.128, 0, 213.266) mm in the base frame, tilted 85 deg about Y.
    #[test]
    fn flange_at_zero_matches_sdk_dh() {
        let r = robot();
        let q = vec![0.0; r.dof()];
        let poses = r.fk_links(&q);
        let base = poses[r.link_index("left_base_link").unwrap()];
        let flange = poses[r.link_index("left_link6").unwrap()];
        let rel = base.inverse() * flange;
        let p = rel.translation.vector * 1000.0;
        assert!(
            (p.x - 56.128).abs() < 0.2 && p.y.abs() < 0.2 && (p.z - 213.266).abs() < 0.2,
            "{p}"
        );
        let (r_, pi, y) = rel.rotation.euler_angles();
        assert!(r_.abs() < 1e-3 && (pi.to_degrees() - 85.0).abs() < 0.05 && y.abs() < 1e-3);
    }

    #[test]
    fn tip_matches_full_fk() {
        let r = robot();
        let mut q = r.mid_configuration();
        q[3] = 0.4;
        let poses = r.fk_links(&q);
        for arm in Arm::BOTH {
            let a = r.fk_tip(arm, &q);
            let b = poses[r.arm(arm).tip];
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let r = robot();
        let q: Vec<f64> = r
            .joints()
            .iter()
            .enumerate()
            .map(|(i, j)| j.lower + (j.upper - j.lower) * (0.3 + 0.03 * i as f64))
            .collect();
        let poses = r.fk_links(&q);
        let mut jac = vec![[0.0; 6]; 6];
        r.tip_jacobian_into(Arm::Right, &poses, &mut jac);
        let h = 1e-7;
        for (j, &dof) in r.arm(Arm::Right).joint_dofs.iter().enumerate() {
            let mut qp = q.clone();
            qp[dof] += h;
            let a = r.fk_tip(Arm::Right, &q);
            let b = r.fk_tip(Arm::Right, &qp);
            let dv = (b.translation.vector - a.translation.vector) / h;
            let dw = (b.rotation * a.rotation.inverse()).scaled_axis() / h;
            for k in 0..3 {
                assert!((dv[k] - jac[j][k]).abs() < 1e-5, "lin {j} {k}");
                assert!((dw[k] - jac[j][3 + k]).abs() < 1e-5, "ang {j} {k}");
            }
        }
        // point Jacobian of the tip equals the linear part
        let tip = r.arm(Arm::Right).tip;
        let mut pj = vec![Vector3::zeros(); r.dof()];
        r.point_jacobian_into(
            tip,
            &Point3::from(poses[tip].translation.vector),
            &poses,
            &mut pj,
        );
        for (j, &dof) in r.arm(Arm::Right).joint_dofs.iter().enumerate() {
            for k in 0..3 {
                assert!((pj[dof][k] - jac[j][k]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn base_offset_moves_the_arm() {
        let mut r = robot();
        let q = r.mid_configuration();
        let before = r.fk_tip(Arm::Left, &q);
        r.set_base_offset(Arm::Left, Isometry3::translation(0.01, 0.0, 0.0));
        let after = r.fk_tip(Arm::Left, &q);
        assert!(((after.translation.vector - before.translation.vector).x - 0.01).abs() < 1e-12);
        assert_eq!(r.fk_tip(Arm::Right, &q), robot().fk_tip(Arm::Right, &q));
    }
}
