//! Where each PiPER motor sits in the robot model's joint vector, found by joint name.
//!
//! The control step works on the model's joint vector (the order `cofree_core` derives from
//! the URDF and SRDF); the arms take six joint targets and a jaw opening each. A
//! [`JointLayout`] maps one onto the other by name: arm `left` drives `left_joint1` ..
//! `left_joint6` (motors 1..6, base to tip) and `left_joint7` (the gripper, half the jaw
//! opening), `right` likewise. [`JointLayout::from_robot`] refuses a model that is not two
//! such PiPER arms, with an error that names the joint, so `cofreed` stops before any motor
//! is enabled.

use cofree_core::robot::{Arm, Robot};

use crate::arm::ArmSample;

/// Arm joints of a PiPER (motors 1..6).
pub const ARM_JOINTS: usize = 6;

/// Values of [`JointLayout::status_order`]: both arms' joints, then both gripper joints.
pub const STATUS_ORDER_LEN: usize = 2 * ARM_JOINTS + 2;

/// Why a model is not two PiPER arms.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum LayoutError {
    /// A joint a PiPER arm needs is not a degree of freedom of the model.
    #[error(
        "robot model: no movable joint `{name}` (a PiPER arm needs {arm}_joint1..6 and {arm}_joint7)"
    )]
    Missing {
        /// The joint name.
        name: String,
        /// The arm.
        arm: &'static str,
    },
    /// A joint belongs to the other arm of the model, or is of the wrong kind.
    #[error("robot model: joint `{name}` {problem}")]
    Wrong {
        /// The joint name.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// The model's arm chain does not run through joint1..6 in order.
    #[error(
        "robot model: the {arm} arm's chain is {chain:?}, a PiPER arm is {arm}_joint1..6 from base to tip"
    )]
    Chain {
        /// The arm.
        arm: &'static str,
        /// The chain's joint names, base to tip.
        chain: Vec<String>,
    },
    /// The model has degrees of freedom no motor drives.
    #[error(
        "robot model: {dof} degrees of freedom, two PiPER arms have 14; not driven by any motor: {extra:?}"
    )]
    Extra {
        /// Degrees of freedom of the model.
        dof: usize,
        /// The joints no motor drives.
        extra: Vec<String>,
    },
}

/// One arm's entries in the joint vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmLayout {
    /// Index of joint1..6 (motors 1..6).
    pub joints: [usize; ARM_JOINTS],
    /// Index of joint7 (the gripper: half the jaw opening, m).
    pub gripper: usize,
}

/// Both arms' entries in the model's joint vector.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointLayout {
    arms: [ArmLayout; 2],
    dof: usize,
}

impl JointLayout {
    /// The layout of `robot`, or why it is not two PiPER arms.
    pub fn from_robot(robot: &Robot) -> Result<JointLayout, LayoutError> {
        let joints = robot.joints();
        let mut used = vec![false; joints.len()];
        let mut arms = [ArmLayout {
            joints: [0; ARM_JOINTS],
            gripper: 0,
        }; 2];
        for arm in Arm::BOTH {
            let side = arm.name();
            let find = |name: String, gripper: bool| -> Result<usize, LayoutError> {
                let Some(i) = joints.iter().position(|j| j.name == name) else {
                    return Err(LayoutError::Missing { name, arm: side });
                };
                let j = &joints[i];
                let wrong = |problem: String| {
                    Err(LayoutError::Wrong {
                        name: name.clone(),
                        problem,
                    })
                };
                if j.arm != arm {
                    return wrong(format!("belongs to the model's {} arm", j.arm.name()));
                }
                if gripper && !(j.gripper && j.prismatic) {
                    return wrong("must be the arm's prismatic gripper joint".into());
                }
                if !gripper && (j.gripper || j.prismatic) {
                    return wrong("must be a revolute joint of the arm chain".into());
                }
                Ok(i)
            };
            let mut l = ArmLayout {
                joints: [0; ARM_JOINTS],
                gripper: 0,
            };
            for (k, slot) in l.joints.iter_mut().enumerate() {
                *slot = find(format!("{side}_joint{}", k + 1), false)?;
            }
            l.gripper = find(format!("{side}_joint7"), true)?;
            let chain = &robot.arm(arm).joint_dofs;
            if chain.as_slice() != l.joints.as_slice() {
                return Err(LayoutError::Chain {
                    arm: side,
                    chain: chain.iter().map(|&d| joints[d].name.clone()).collect(),
                });
            }
            for &i in l.joints.iter().chain([&l.gripper]) {
                used[i] = true;
            }
            arms[arm.index()] = l;
        }
        let extra: Vec<String> = joints
            .iter()
            .zip(&used)
            .filter(|(_, u)| !**u)
            .map(|(j, _)| j.name.clone())
            .collect();
        if !extra.is_empty() {
            return Err(LayoutError::Extra {
                dof: joints.len(),
                extra,
            });
        }
        Ok(JointLayout {
            arms,
            dof: joints.len(),
        })
    }

    /// Length of the joint vector.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// One arm's entries.
    pub fn arm(&self, arm: Arm) -> &ArmLayout {
        &self.arms[arm.index()]
    }

    /// The model's joint vector of both arms' feedback (gripper joint = jaw opening / 2).
    pub fn joint_vector(&self, samples: &[ArmSample; 2]) -> Vec<f64> {
        let mut q = Vec::with_capacity(self.dof);
        self.joint_vector_into(samples, &mut q);
        q
    }

    /// [`joint_vector`](Self::joint_vector) into `q` (its buffer reused).
    pub fn joint_vector_into(&self, samples: &[ArmSample; 2], q: &mut Vec<f64>) {
        q.clear();
        q.resize(self.dof, f64::NAN);
        for (l, s) in self.arms.iter().zip(samples) {
            for (&i, v) in l.joints.iter().zip(s.q) {
                q[i] = v;
            }
            q[l.gripper] = s.gripper_m / 2.0;
        }
    }

    /// One arm's joint targets (motors 1..6) and jaw opening (2 x the gripper joint) of a
    /// command in the model's order; `None` if `cmd` is shorter than the joint vector.
    pub fn split(&self, cmd: &[f64], arm: Arm) -> Option<([f64; ARM_JOINTS], f64)> {
        if cmd.len() < self.dof {
            return None;
        }
        let l = self.arm(arm);
        Some((l.joints.map(|i| cmd[i]), cmd[l.gripper] * 2.0))
    }

    /// A joint vector in the model's order rearranged as the status carries it: left
    /// joint1..6, right joint1..6, left gripper joint, right gripper joint.
    pub fn status_order(&self, q: &[f64]) -> [f64; STATUS_ORDER_LEN] {
        let at = |i: usize| q.get(i).copied().unwrap_or(f64::NAN);
        let mut out = [f64::NAN; STATUS_ORDER_LEN];
        for (a, l) in self.arms.iter().enumerate() {
            for (k, &i) in l.joints.iter().enumerate() {
                out[a * ARM_JOINTS + k] = at(i);
            }
            out[2 * ARM_JOINTS + a] = at(l.gripper);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cofree_core::robot::{PIPER_DUAL_SRDF, PIPER_DUAL_URDF};
    use std::path::Path;

    fn robot(urdf: &str) -> Result<Robot, cofree_core::CoreError> {
        Robot::from_strings(urdf, Some(PIPER_DUAL_SRDF), None, Path::new("test.urdf"))
    }

    /// The shipped URDF with its `<joint>` elements in reverse order, the right arm's first.
    pub(crate) fn permuted_urdf() -> String {
        let text = PIPER_DUAL_URDF;
        let mut joints = Vec::new();
        let mut rest = String::new();
        let mut pos = 0;
        while let Some(start) = text[pos..].find("<joint ").map(|s| s + pos) {
            let end = text[start..]
                .find("</joint>")
                .map(|e| start + e + "</joint>".len())
                .unwrap_or(text.len());
            rest.push_str(&text[pos..start]);
            joints.push(&text[start..end]);
            pos = end;
        }
        let close = text[pos..]
            .rfind("</robot>")
            .map_or(text.len(), |c| pos + c);
        rest.push_str(&text[pos..close]);
        joints.reverse();
        format!("{rest}{}\n</robot>\n", joints.join("\n"))
    }

    #[test]
    fn shipped_model_is_two_piper_arms() {
        let r = Robot::piper_dual().unwrap();
        let l = JointLayout::from_robot(&r).unwrap();
        assert_eq!(l.dof(), 14);
        let names = r.joint_names();
        for arm in Arm::BOTH {
            let a = l.arm(arm);
            for (k, &i) in a.joints.iter().enumerate() {
                assert_eq!(names[i], format!("{}_joint{}", arm.name(), k + 1));
            }
            assert_eq!(names[a.gripper], format!("{}_joint7", arm.name()));
        }
    }

    #[test]
    fn permuted_urdf_routes_every_joint_by_name() {
        let text = permuted_urdf();
        assert!(text.find("right_joint1").unwrap() < text.find("left_joint1").unwrap());
        let r = robot(&text).unwrap();
        let l = JointLayout::from_robot(&r).unwrap();
        // a command whose every entry encodes its joint: arm*100 + joint number
        let names = r.joint_names();
        let cmd: Vec<f64> = names
            .iter()
            .map(|n| {
                let arm = if n.starts_with("left_") { 100.0 } else { 200.0 };
                arm + n
                    .trim_start_matches(|c: char| !c.is_ascii_digit())
                    .parse::<f64>()
                    .unwrap()
            })
            .collect();
        let (lq, ljaw) = l.split(&cmd, Arm::Left).unwrap();
        let (rq, rjaw) = l.split(&cmd, Arm::Right).unwrap();
        assert_eq!(lq, [101.0, 102.0, 103.0, 104.0, 105.0, 106.0]);
        assert_eq!(rq, [201.0, 202.0, 203.0, 204.0, 205.0, 206.0]);
        assert_eq!((ljaw, rjaw), (2.0 * 107.0, 2.0 * 207.0));
        let status = l.status_order(&cmd);
        assert_eq!(status[..6], lq);
        assert_eq!(status[6..12], rq);
        assert_eq!(status[12..], [107.0, 207.0]);
        // feedback lands where the step expects it
        let s = |base: f64| ArmSample {
            q: std::array::from_fn(|k| base + k as f64 + 1.0),
            gripper_m: 2.0 * (base + 7.0),
            ..ArmSample::default()
        };
        assert_eq!(l.joint_vector(&[s(100.0), s(200.0)]), cmd);
    }

    #[test]
    fn refuses_models_that_are_not_two_piper_arms() {
        // independent fingers: 16 degrees of freedom
        let no_mimic = PIPER_DUAL_URDF
            .replace(
                r#"<mimic joint="left_joint7" multiplier="-1" offset="0"/>"#,
                "",
            )
            .replace(
                r#"<mimic joint="right_joint7" multiplier="-1" offset="0"/>"#,
                "",
            );
        let e = JointLayout::from_robot(&robot(&no_mimic).unwrap()).unwrap_err();
        assert!(
            matches!(&e, LayoutError::Extra { dof: 16, extra } if extra.contains(&"left_joint8".to_string())),
            "{e}"
        );
        // a renamed joint
        let renamed = PIPER_DUAL_URDF.replace("\"right_joint4\"", "\"right_wrist_roll\"");
        let e = JointLayout::from_robot(&robot(&renamed).unwrap()).unwrap_err();
        assert_eq!(
            e,
            LayoutError::Missing {
                name: "right_joint4".into(),
                arm: "right"
            }
        );
        assert!(e.to_string().contains("right_joint4"), "{e}");
        // names swapped along the chain
        let swapped = PIPER_DUAL_URDF
            .replace("\"left_joint2\"", "\"tmp\"")
            .replace("\"left_joint3\"", "\"left_joint2\"")
            .replace("\"tmp\"", "\"left_joint3\"");
        let e = JointLayout::from_robot(&robot(&swapped).unwrap()).unwrap_err();
        assert!(matches!(e, LayoutError::Chain { arm: "left", .. }), "{e}");
        // left names on the right arm
        let crossed = PIPER_DUAL_URDF
            .replace("\"left_joint5\"", "\"tmp\"")
            .replace("\"right_joint5\"", "\"left_joint5\"")
            .replace("\"tmp\"", "\"right_joint5\"");
        let e = JointLayout::from_robot(&robot(&crossed).unwrap()).unwrap_err();
        assert!(
            matches!(&e, LayoutError::Wrong { name, .. } if name == "left_joint5"),
            "{e}"
        );
    }
}
