//! The dual-arm robot model: a kinematic tree loaded from URDF (+ SRDF) with two serial arms.

use std::collections::HashSet;
use std::path::Path;

use nalgebra::{Isometry3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use super::shape::Shape;
use super::srdf::Srdf;
use crate::error::{CoreError, Result};

// `model/` holds links to `urdf/` at the repository root: inside the crate, so that `cargo
// package` and `maturin sdist` (which follow links) carry the files.
/// The shipped dual-PiPER URDF (`urdf/piper_dual.urdf`).
pub const PIPER_DUAL_URDF: &str = include_str!("../../model/piper_dual.urdf");
/// The shipped dual-PiPER SRDF (`urdf/piper_dual.srdf`).
pub const PIPER_DUAL_SRDF: &str = include_str!("../../model/piper_dual.srdf");

/// Most joints one arm may have (IK keeps per-arm buffers on the stack).
pub const MAX_ARM_JOINTS: usize = 32;

/// One of the two arms.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Arm {
    /// The left arm (index 0).
    Left = 0,
    /// The right arm (index 1).
    Right = 1,
}

impl Arm {
    /// Both arms, left first.
    pub const BOTH: [Arm; 2] = [Arm::Left, Arm::Right];

    /// 0 for left, 1 for right.
    pub fn index(self) -> usize {
        self as usize
    }

    /// `"left"` or `"right"`.
    pub fn name(self) -> &'static str {
        match self {
            Arm::Left => "left",
            Arm::Right => "right",
        }
    }

    /// The other arm.
    pub fn other(self) -> Arm {
        match self {
            Arm::Left => Arm::Right,
            Arm::Right => Arm::Left,
        }
    }

    /// Parses `"left"`/`"right"` (also `"l"`/`"r"`).
    pub fn parse(name: &str) -> Result<Arm> {
        match name {
            "left" | "l" => Ok(Arm::Left),
            "right" | "r" => Ok(Arm::Right),
            other => Err(CoreError::InvalidArgument {
                what: "arm",
                message: format!("unknown arm `{other}` (expected `left` or `right`)"),
            }),
        }
    }
}

/// Base and tip link names of one arm's serial chain.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArmSpec {
    /// The chain's base link (its mount; calibration offsets apply here).
    pub base: String,
    /// The chain's tip link (the end-effector frame that IK controls).
    pub tip: String,
}

impl ArmSpec {
    /// Builds a spec from two link names.
    pub fn new(base: impl Into<String>, tip: impl Into<String>) -> Self {
        Self {
            base: base.into(),
            tip: tip.into(),
        }
    }
}

/// How a link moves relative to its parent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Motion {
    /// Rigidly attached.
    Fixed,
    /// Rotation about a unit axis of the joint frame by the joint value (rad).
    Revolute(Unit<Vector3<f64>>),
    /// Translation along a unit axis of the joint frame by the joint value (m).
    Prismatic(Unit<Vector3<f64>>),
}

/// Which degree of freedom drives a joint: value = multiplier * q[dof] + offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct DofRef {
    pub dof: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// A link of the kinematic tree, in topological order (parents first).
#[derive(Clone, Debug)]
pub(crate) struct LinkNode {
    pub name: String,
    pub parent: Option<usize>,
    /// Parent link frame -> joint frame (the URDF joint `<origin>`).
    pub origin: Isometry3<f64>,
    pub motion: Motion,
    pub dof: Option<DofRef>,
    /// Which arm's subtree holds the link (None: the fixed world part).
    pub arm: Option<Arm>,
}

/// A degree of freedom of the model, in the order of the joint vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointInfo {
    /// URDF joint name.
    pub name: String,
    /// Lower position limit (rad or m).
    pub lower: f64,
    /// Upper position limit (rad or m).
    pub upper: f64,
    /// Velocity limit (rad/s or m/s).
    pub velocity: f64,
    /// The arm that owns it.
    pub arm: Arm,
    /// True for a gripper joint, false for an arm joint.
    pub gripper: bool,
    /// True for a prismatic joint (m), false for a revolute one (rad).
    pub prismatic: bool,
}

/// One serial arm of the model.
#[derive(Clone, Debug)]
pub struct ArmChain {
    /// Base link index.
    pub base: usize,
    /// Tip (end-effector) link index.
    pub tip: usize,
    /// Degrees of freedom of the arm joints, base to tip.
    pub joint_dofs: Vec<usize>,
    /// For each arm joint, the index of the link that it moves (its child link).
    pub joint_links: Vec<usize>,
    /// Degrees of freedom of the gripper joints (may be empty).
    pub gripper_dofs: Vec<usize>,
    /// Link indices from the root to the tip (FK of the tip needs only these).
    pub tip_path: Vec<usize>,
    /// Links of the hand: the child link of the last arm joint and everything below it. A
    /// grasped object is not checked against these.
    pub hand_links: Vec<usize>,
    /// The finger links: the hand links a gripper joint moves (the palm is not one). The
    /// allowed-contact model lets them touch the object the gripper closes on.
    pub finger_links: Vec<usize>,
}

/// A collision body of a link, from a URDF `<collision>` element.
#[derive(Clone, Debug)]
pub struct LinkBody {
    /// Body name (the link name, with `#k` for the k-th element after the first).
    pub name: String,
    /// The link it belongs to.
    pub link: usize,
    /// Link frame -> shape frame.
    pub local: Isometry3<f64>,
    /// The shape.
    pub shape: Shape,
}

/// A dual-arm robot: kinematic tree, two serial arms, limits, collision bodies and the
/// SRDF's disabled pairs.
#[derive(Clone, Debug)]
pub struct Robot {
    pub(crate) links: Vec<LinkNode>,
    pub(crate) joints: Vec<JointInfo>,
    pub(crate) arms: [ArmChain; 2],
    pub(crate) bodies: Vec<LinkBody>,
    pub(crate) disabled: HashSet<(usize, usize)>,
    pub(crate) base_offsets: [Isometry3<f64>; 2],
    pub(crate) name: String,
}

pub(super) fn ordered(a: usize, b: usize) -> (usize, usize) {
    if a < b { (a, b) } else { (b, a) }
}

impl Robot {
    /// The shipped dual PiPER (`urdf/piper_dual.urdf` + `.srdf`, compiled in).
    pub fn piper_dual() -> Result<Robot> {
        Self::from_strings(
            PIPER_DUAL_URDF,
            Some(PIPER_DUAL_SRDF),
            None,
            Path::new("urdf/piper_dual.urdf"),
        )
    }

    /// Loads a URDF file and an optional SRDF. `arms` names each arm's base and tip link;
    /// `None` takes them from the SRDF's `left_arm` / `right_arm` chain groups.
    pub fn from_files(
        urdf: &Path,
        srdf: Option<&Path>,
        arms: Option<[ArmSpec; 2]>,
    ) -> Result<Robot> {
        let read = |p: &Path| {
            std::fs::read_to_string(p).map_err(|source| CoreError::Io {
                path: p.to_path_buf(),
                source,
            })
        };
        let urdf_text = read(urdf)?;
        let srdf_text = srdf.map(read).transpose()?;
        let srdf = match (&srdf_text, srdf) {
            (Some(t), Some(p)) => Some(Srdf::parse(t, p)?),
            _ => None,
        };
        Self::build(&urdf_text, srdf.as_ref(), arms, urdf)
    }

    /// Like [`Robot::from_files`] from strings; `urdf_path` labels errors and resolves mesh paths.
    pub fn from_strings(
        urdf: &str,
        srdf: Option<&str>,
        arms: Option<[ArmSpec; 2]>,
        urdf_path: &Path,
    ) -> Result<Robot> {
        let srdf = srdf
            .map(|t| Srdf::parse(t, &urdf_path.with_extension("srdf")))
            .transpose()?;
        Self::build(urdf, srdf.as_ref(), arms, urdf_path)
    }

    /// Number of degrees of freedom: arm joints (left, then right), then gripper joints
    /// (left, then right).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The degrees of freedom in joint-vector order.
    pub fn joints(&self) -> &[JointInfo] {
        &self.joints
    }

    /// Names of the degrees of freedom in joint-vector order.
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// Lower position limits in joint-vector order (rad or m).
    pub fn lower(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.lower).collect()
    }

    /// Upper position limits in joint-vector order (rad or m).
    pub fn upper(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.upper).collect()
    }

    /// Velocity limits in joint-vector order (rad/s or m/s).
    pub fn velocity_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.velocity).collect()
    }

    /// The chain of one arm.
    pub fn arm(&self, arm: Arm) -> &ArmChain {
        &self.arms[arm.index()]
    }

    /// Each arm's gripper opening in `q` (left, right): its first gripper joint; None for an
    /// arm without a gripper.
    pub fn gripper_openings(&self, q: &[f64]) -> [Option<f64>; 2] {
        Arm::BOTH.map(|a| self.arm(a).gripper_dofs.first().map(|&d| q[d]))
    }

    /// Number of links in the tree.
    pub fn num_links(&self) -> usize {
        self.links.len()
    }

    /// Name of link `index`.
    pub fn link_name(&self, index: usize) -> &str {
        &self.links[index].name
    }

    /// Index of the link with this name.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The arm whose subtree holds link `index` (None for the fixed world part).
    pub fn link_arm(&self, index: usize) -> Option<Arm> {
        self.links[index].arm
    }

    /// Parent of link `index`.
    pub fn link_parent(&self, index: usize) -> Option<usize> {
        self.links[index].parent
    }

    /// The links' collision bodies.
    pub fn bodies(&self) -> &[LinkBody] {
        &self.bodies
    }

    /// True if the SRDF disables collision checking between links `a` and `b`.
    pub fn is_disabled(&self, a: usize, b: usize) -> bool {
        self.disabled.contains(&ordered(a, b))
    }

    /// The URDF robot name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Sets a mounting calibration offset of one arm: the base link's pose becomes
    /// `nominal mount * offset`.
    pub fn set_base_offset(&mut self, arm: Arm, offset: Isometry3<f64>) {
        let base = self.arms[arm.index()].base;
        let node = &mut self.links[base];
        // The base link is fixed to its parent: fold the offset into its origin.
        node.origin = node.origin * self.base_offsets[arm.index()].inverse() * offset;
        self.base_offsets[arm.index()] = offset;
    }

    /// The mounting calibration offset of one arm.
    pub fn base_offset(&self, arm: Arm) -> Isometry3<f64> {
        self.base_offsets[arm.index()]
    }

    /// Clamps `q` into the position limits, in place.
    pub fn clamp(&self, q: &mut [f64]) {
        for (v, j) in q.iter_mut().zip(&self.joints) {
            *v = v.clamp(j.lower, j.upper);
        }
    }

    /// A configuration in the middle of every joint's range.
    pub fn mid_configuration(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| 0.5 * (j.lower + j.upper))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn piper_dual_loads() {
        let r = Robot::piper_dual().unwrap();
        assert_eq!(r.dof(), 14);
        let names = r.joint_names();
        assert_eq!(names[0], "left_joint1");
        assert_eq!(names[6], "right_joint1");
        assert_eq!(names[12], "left_joint7");
        assert_eq!(names[13], "right_joint7");
        assert_eq!(r.arm(Arm::Left).joint_dofs, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(r.arm(Arm::Right).gripper_dofs, vec![13]);
        assert!((r.upper()[0] - 2.618).abs() < 1e-9);
        // hand: link6, gripper_base, fingers, tcp
        let hand: Vec<&str> = r
            .arm(Arm::Left)
            .hand_links
            .iter()
            .map(|&k| r.link_name(k))
            .collect();
        for l in [
            "left_link6",
            "left_gripper_base",
            "left_link7",
            "left_link8",
            "left_tcp",
        ] {
            assert!(hand.contains(&l), "{hand:?}");
        }
        assert_eq!(r.bodies().len(), 42);
    }

    fn tiny(extra: &str) -> String {
        format!(
            r#"<robot name="t">
            <link name="w"/><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
            <joint name="ja" type="fixed"><parent link="w"/><child link="a"/></joint>
            <joint name="jb" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
              <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
            <joint name="jc" type="fixed"><parent link="w"/><child link="c"/></joint>
            <joint name="jd" type="revolute"><parent link="c"/><child link="d"/><axis xyz="0 0 1"/>
              {extra}</joint>
            </robot>"#
        )
    }

    fn specs() -> Option<[ArmSpec; 2]> {
        Some([ArmSpec::new("a", "b"), ArmSpec::new("c", "d")])
    }

    #[test]
    fn missing_limits_name_the_joint() {
        let e = Robot::from_strings(&tiny(""), None, specs(), Path::new("t.urdf")).unwrap_err();
        assert!(
            matches!(&e, CoreError::MissingLimits { joint, .. } if joint == "jd"),
            "{e}"
        );
    }

    #[test]
    fn unknown_link_is_reported() {
        let lim = r#"<limit lower="-1" upper="1" velocity="1" effort="1"/>"#;
        let e = Robot::from_strings(
            &tiny(lim),
            None,
            Some([ArmSpec::new("a", "b"), ArmSpec::new("c", "nope")]),
            Path::new("t.urdf"),
        )
        .unwrap_err();
        assert!(
            matches!(&e, CoreError::UnknownLink { link, .. } if link == "nope"),
            "{e}"
        );
    }

    #[test]
    fn chain_must_be_serial() {
        let lim = r#"<limit lower="-1" upper="1" velocity="1" effort="1"/>"#;
        let e = Robot::from_strings(
            &tiny(lim),
            None,
            Some([ArmSpec::new("b", "a"), ArmSpec::new("c", "d")]),
            Path::new("t.urdf"),
        )
        .unwrap_err();
        assert!(matches!(e, CoreError::BadChain { arm: "left", .. }), "{e}");
    }

    #[test]
    fn bad_urdf_names_the_file() {
        let e = Robot::from_strings("<robot", None, specs(), Path::new("bad.urdf")).unwrap_err();
        assert!(e.to_string().contains("bad.urdf"), "{e}");
    }

    #[test]
    fn missing_file_is_io_error() {
        let e = Robot::from_files(Path::new("/nonexistent/x.urdf"), None, specs()).unwrap_err();
        assert!(matches!(e, CoreError::Io { .. }), "{e}");
    }

    #[test]
    fn missing_mesh_is_reported() {
        let lim = r#"<limit lower="-1" upper="1" velocity="1" effort="1"/>"#;
        let text = tiny(lim).replace(
            r#"<link name="b"/>"#,
            r#"<link name="b"><collision><geometry><mesh filename="package://p/nope.stl"/></geometry></collision></link>"#,
        );
        let e = Robot::from_strings(&text, None, specs(), Path::new("t.urdf")).unwrap_err();
        assert!(
            matches!(&e, CoreError::UnsupportedGeometry { link, .. } if link == "b"),
            "{e}"
        );
    }
}
