//! Loading a [`Robot`] from URDF (+ SRDF) in small loaders: the arms' base and tip links,
//! the kinematic tree, the chains (arm joints, grippers, mimic joints), the collision bodies
//! and the SRDF's disabled pairs.

use std::collections::{HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::model::{
    Arm, ArmChain, ArmSpec, DofRef, JointInfo, LinkBody, LinkNode, MAX_ARM_JOINTS, Motion, Robot,
    ordered,
};
use super::shape::Shape;
use super::srdf::Srdf;
use crate::error::{CoreError, Result};

fn iso_from_pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

/// True when `anc` is `k` or one of its ancestors.
fn is_ancestor(links: &[LinkNode], anc: usize, mut k: usize) -> bool {
    loop {
        if k == anc {
            return true;
        }
        match links[k].parent {
            Some(p) => k = p,
            None => return false,
        }
    }
}

/// The arms' base and tip links: given, or the SRDF's `left_arm` / `right_arm` chain groups.
fn arm_specs(arms: Option<[ArmSpec; 2]>, srdf: Option<&Srdf>, path: &Path) -> Result<[ArmSpec; 2]> {
    if let Some(a) = arms {
        return Ok(a);
    }
    let chain = |name: &str| -> Result<ArmSpec> {
        let c = srdf
            .and_then(|s| s.chain(name))
            .ok_or_else(|| CoreError::Srdf {
                path: path.with_extension("srdf"),
                message: format!("no arms were given and the SRDF has no `{name}` chain group"),
            })?;
        Ok(ArmSpec::new(&c.base, &c.tip))
    };
    Ok([chain("left_arm")?, chain("right_arm")?])
}

impl Robot {
    /// The robot of a URDF text and its parsed SRDF; `path` labels errors and resolves mesh
    /// paths.
    pub(super) fn build(
        urdf_text: &str,
        srdf: Option<&Srdf>,
        arms: Option<[ArmSpec; 2]>,
        path: &Path,
    ) -> Result<Robot> {
        let urdf = urdf_rs::read_from_string(urdf_text).map_err(|e| CoreError::Urdf {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let specs = arm_specs(arms, srdf, path)?;
        let mut tree = Tree::load(&urdf, path)?;
        let (joints, arms) = tree.chains(&specs)?;
        let bodies = load_bodies(&urdf, &tree.order, path)?;
        let disabled = disabled_pairs(srdf, &tree, path)?;
        Ok(Robot {
            links: tree.links,
            joints,
            arms,
            bodies,
            disabled,
            base_offsets: [Isometry3::identity(); 2],
            name: urdf.name.clone(),
        })
    }
}

/// The kinematic tree of a URDF, links in breadth-first order (parents first).
struct Tree<'u> {
    urdf: &'u urdf_rs::Robot,
    path: &'u Path,
    links: Vec<LinkNode>,
    /// Breadth-first position -> URDF link index.
    order: Vec<usize>,
    /// URDF link index -> its parent joint (URDF joint index).
    parent_joint: Vec<Option<usize>>,
    /// URDF link name -> URDF link index.
    link_names: HashMap<&'u str, usize>,
    /// URDF link index -> breadth-first position.
    new_index: Vec<usize>,
}

impl<'u> Tree<'u> {
    /// The tree: one root, no cycles, no link with two parents, supported joint types.
    fn load(urdf: &'u urdf_rs::Robot, path: &'u Path) -> Result<Tree<'u>> {
        let tree_err = |message: String| CoreError::NotATree {
            path: path.to_path_buf(),
            message,
        };
        let link_names: HashMap<&str, usize> = urdf
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        if link_names.len() != urdf.links.len() {
            return Err(tree_err("duplicate link names".into()));
        }
        let mut parent_joint: Vec<Option<usize>> = vec![None; urdf.links.len()];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); urdf.links.len()];
        for (ji, j) in urdf.joints.iter().enumerate() {
            let unknown = |l: &str| CoreError::UnknownLink {
                link: format!("{l} (joint `{}`)", j.name),
                path: path.to_path_buf(),
            };
            let p = *link_names
                .get(j.parent.link.as_str())
                .ok_or_else(|| unknown(&j.parent.link))?;
            let c = *link_names
                .get(j.child.link.as_str())
                .ok_or_else(|| unknown(&j.child.link))?;
            if parent_joint[c].is_some() {
                return Err(tree_err(format!(
                    "link `{}` has two parent joints",
                    j.child.link
                )));
            }
            parent_joint[c] = Some(ji);
            children[p].push(c);
        }
        let roots: Vec<usize> = (0..urdf.links.len())
            .filter(|&i| parent_joint[i].is_none())
            .collect();
        let [root] = roots.as_slice() else {
            let names: Vec<&str> = roots.iter().map(|&i| urdf.links[i].name.as_str()).collect();
            return Err(tree_err(format!("expected one root link, found {names:?}")));
        };
        // BFS order.
        let mut order = Vec::with_capacity(urdf.links.len());
        let mut queue = VecDeque::from([*root]);
        while let Some(i) = queue.pop_front() {
            order.push(i);
            queue.extend(children[i].iter().copied());
        }
        if order.len() != urdf.links.len() {
            return Err(tree_err("the joints contain a cycle".into()));
        }
        let mut new_index = vec![0usize; urdf.links.len()];
        for (k, &i) in order.iter().enumerate() {
            new_index[i] = k;
        }
        let links: Vec<LinkNode> = order
            .iter()
            .map(|&i| {
                let (parent, origin, motion) = match parent_joint[i] {
                    None => (None, Isometry3::identity(), Motion::Fixed),
                    Some(ji) => {
                        let j = &urdf.joints[ji];
                        let axis = Unit::try_new(Vector3::from(j.axis.xyz.0), 1e-9)
                            .unwrap_or(Vector3::x_axis());
                        let motion = match j.joint_type {
                            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                                Motion::Revolute(axis)
                            }
                            urdf_rs::JointType::Prismatic => Motion::Prismatic(axis),
                            _ => Motion::Fixed,
                        };
                        let p = link_names
                            .get(j.parent.link.as_str())
                            .map(|&p| new_index[p]);
                        (p, iso_from_pose(&j.origin), motion)
                    }
                };
                LinkNode {
                    name: urdf.links[i].name.clone(),
                    parent,
                    origin,
                    motion,
                    dof: None,
                    arm: None,
                }
            })
            .collect();
        let joint_of = |k: usize| parent_joint[order[k]].map(|ji| &urdf.joints[ji]);
        let unsupported = |k: usize| {
            joint_of(k).is_some_and(|j| {
                matches!(
                    j.joint_type,
                    urdf_rs::JointType::Floating
                        | urdf_rs::JointType::Planar
                        | urdf_rs::JointType::Spherical
                )
            })
        };
        if let Some(k) = (0..links.len()).find(|&k| unsupported(k)) {
            return Err(tree_err(format!(
                "joint `{}`: floating, planar and spherical joints are not supported",
                joint_of(k).map(|j| j.name.as_str()).unwrap_or("?")
            )));
        }
        Ok(Tree {
            urdf,
            path,
            links,
            order,
            parent_joint,
            link_names,
            new_index,
        })
    }

    fn err(&self, message: String) -> CoreError {
        CoreError::NotATree {
            path: self.path.to_path_buf(),
            message,
        }
    }

    /// The breadth-first index of link `name`.
    fn find(&self, name: &str) -> Result<usize> {
        self.link_names
            .get(name)
            .map(|&i| self.new_index[i])
            .ok_or_else(|| CoreError::UnknownLink {
                link: name.to_owned(),
                path: self.path.to_path_buf(),
            })
    }

    /// The URDF joint that moves link `k` (None: the root).
    fn joint_of(&self, k: usize) -> Option<&'u urdf_rs::Joint> {
        let urdf: &'u urdf_rs::Robot = self.urdf;
        self.parent_joint[self.order[k]].map(|ji| &urdf.joints[ji])
    }

    /// Position and velocity limits of the joint that moves link `k` (continuous joints: +-4 pi).
    /// Makes the joint of link `k` the next dof of `joints` (an arm joint of `arm`, or its
    /// gripper joint), with its limits, and records its name.
    fn add_dof(
        &mut self,
        k: usize,
        arm: Arm,
        gripper: bool,
        joints: &mut Vec<JointInfo>,
        dof_of_joint: &mut HashMap<String, usize>,
    ) -> Result<()> {
        let (lower, upper, velocity) = self.limits(k)?;
        let name = self.joint_of(k).map(|j| j.name.clone()).unwrap_or_default();
        dof_of_joint.insert(name.clone(), joints.len());
        self.links[k].dof = Some(DofRef {
            dof: joints.len(),
            multiplier: 1.0,
            offset: 0.0,
        });
        joints.push(JointInfo {
            name,
            lower,
            upper,
            velocity,
            arm,
            gripper,
            prismatic: matches!(self.links[k].motion, Motion::Prismatic(_)),
        });
        Ok(())
    }

    fn limits(&self, k: usize) -> Result<(f64, f64, f64)> {
        let j = self
            .joint_of(k)
            .ok_or_else(|| self.err("root link has no joint".into()))?;
        if j.joint_type == urdf_rs::JointType::Continuous {
            let v = j.limit.velocity;
            if !(v.is_finite() && v > 0.0) {
                return Err(CoreError::MissingLimits {
                    joint: j.name.clone(),
                    path: self.path.to_path_buf(),
                });
            }
            return Ok((-std::f64::consts::PI * 4.0, std::f64::consts::PI * 4.0, v));
        }
        let (lo, hi, v) = (j.limit.lower, j.limit.upper, j.limit.velocity);
        if !(lo.is_finite() && hi.is_finite() && lo < hi && v.is_finite() && v > 0.0) {
            return Err(CoreError::MissingLimits {
                joint: j.name.clone(),
                path: self.path.to_path_buf(),
            });
        }
        Ok((lo, hi, v))
    }

    /// The two arms' chains and the joint vector: arm joints (left, then right), then gripper
    /// joints (left, then right); mimic joints follow their master's dof.
    fn chains(&mut self, specs: &[ArmSpec; 2]) -> Result<(Vec<JointInfo>, [ArmChain; 2])> {
        let mut joints: Vec<JointInfo> = Vec::new();
        let mut dof_of_joint: HashMap<String, usize> = HashMap::new();
        let mut arm_chains = Vec::with_capacity(2);
        let mut gripper_joint_links: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        for (arm, spec) in Arm::BOTH.iter().zip(specs.iter()) {
            let bad = |message: String| CoreError::BadChain {
                arm: arm.name(),
                message,
            };
            let base = self.find(&spec.base)?;
            let tip = self.find(&spec.tip)?;
            if !is_ancestor(&self.links, base, tip) {
                return Err(bad(format!(
                    "base `{}` is not an ancestor of tip `{}`",
                    spec.base, spec.tip
                )));
            }
            // path base..tip
            let mut chain = vec![tip];
            while let Some(&last) = chain.last() {
                if last == base {
                    break;
                }
                let Some(p) = self.links[last].parent else {
                    break;
                };
                chain.push(p);
            }
            chain.reverse();
            let mut joint_links = Vec::new();
            for &k in &chain[1..] {
                if self.links[k].motion != Motion::Fixed {
                    if self.joint_of(k).is_some_and(|j| j.mimic.is_some()) {
                        return Err(bad(format!(
                            "chain joint of link `{}` is a mimic joint",
                            self.links[k].name
                        )));
                    }
                    joint_links.push(k);
                }
            }
            if joint_links.len() > MAX_ARM_JOINTS {
                return Err(bad(format!(
                    "{} joints between `{}` and `{}` (at most {MAX_ARM_JOINTS})",
                    joint_links.len(),
                    spec.base,
                    spec.tip
                )));
            }
            let Some(&last_joint_link) = joint_links.last() else {
                return Err(bad(format!(
                    "no movable joint between `{}` and `{}`",
                    spec.base, spec.tip
                )));
            };
            // subtree of base
            let subtree: Vec<usize> = (0..self.links.len())
                .filter(|&k| is_ancestor(&self.links, base, k))
                .collect();
            for &k in &subtree {
                if self.links[k].arm.is_some() {
                    return Err(bad(format!(
                        "link `{}` belongs to both arms",
                        self.links[k].name
                    )));
                }
                self.links[k].arm = Some(*arm);
            }
            let hand_links: Vec<usize> = subtree
                .iter()
                .copied()
                .filter(|&k| is_ancestor(&self.links, last_joint_link, k))
                .collect();
            // movable joints off the chain must be in the hand (grippers)
            let mut finger_roots = Vec::new();
            for &k in &subtree {
                if self.links[k].motion == Motion::Fixed || joint_links.contains(&k) {
                    continue;
                }
                finger_roots.push(k);
                if !hand_links.contains(&k) || k == last_joint_link {
                    return Err(bad(format!(
                        "movable joint of link `{}` branches off the chain before the hand",
                        self.links[k].name
                    )));
                }
                if is_ancestor(&self.links, k, tip) {
                    return Err(bad(format!(
                        "tip `{}` lies below gripper joint of link `{}`",
                        spec.tip, self.links[k].name
                    )));
                }
                if self.joint_of(k).is_some_and(|j| j.mimic.is_none()) {
                    gripper_joint_links[arm.index()].push(k);
                }
            }
            for &k in &joint_links {
                self.add_dof(k, *arm, false, &mut joints, &mut dof_of_joint)?;
            }
            // the fingers: every hand link a gripper joint moves
            let finger_links: Vec<usize> = hand_links
                .iter()
                .copied()
                .filter(|&k| finger_roots.iter().any(|&r| is_ancestor(&self.links, r, k)))
                .collect();
            let mut tip_path = vec![tip];
            while let Some(p) = tip_path.last().and_then(|&l| self.links[l].parent) {
                tip_path.push(p);
            }
            tip_path.reverse();
            arm_chains.push(ArmChain {
                base,
                tip,
                joint_dofs: joint_links
                    .iter()
                    .filter_map(|&k| self.links[k].dof.map(|d| d.dof))
                    .collect(),
                joint_links,
                gripper_dofs: Vec::new(),
                tip_path,
                hand_links,
                finger_links,
            });
        }
        // gripper dofs after all arm joints
        for arm in Arm::BOTH {
            for &k in &gripper_joint_links[arm.index()] {
                arm_chains[arm.index()].gripper_dofs.push(joints.len());
                self.add_dof(k, arm, true, &mut joints, &mut dof_of_joint)?;
            }
        }
        // mimic joints and the rest: every movable link needs a dof
        #[allow(clippy::needless_range_loop)] // `k` is also the link id `joint_of` takes
        for k in 0..self.links.len() {
            if self.links[k].motion == Motion::Fixed || self.links[k].dof.is_some() {
                continue;
            }
            let j = self
                .joint_of(k)
                .ok_or_else(|| self.err("movable root".into()))?;
            let Some(m) = &j.mimic else {
                return Err(self.err(format!(
                    "movable joint `{}` is in neither arm's chain or hand",
                    j.name
                )));
            };
            let master = *dof_of_joint.get(&m.joint).ok_or_else(|| {
                self.err(format!(
                    "mimic joint `{}` follows `{}`, which is not an arm or gripper joint",
                    j.name, m.joint
                ))
            })?;
            self.links[k].dof = Some(DofRef {
                dof: master,
                multiplier: m.multiplier.unwrap_or(1.0),
                offset: m.offset.unwrap_or(0.0),
            });
        }
        let arms_arr: [ArmChain; 2] = arm_chains
            .try_into()
            .map_err(|_| self.err("expected two arms".into()))?;
        Ok((joints, arms_arr))
    }
}

/// The collision bodies of every link (breadth-first), meshes resolved against `path`.
fn load_bodies(urdf: &urdf_rs::Robot, order: &[usize], path: &Path) -> Result<Vec<LinkBody>> {
    let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut bodies = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        let link = &urdf.links[i];
        for (e, c) in link.collision.iter().enumerate() {
            let geom_err = |message: String| CoreError::UnsupportedGeometry {
                link: link.name.clone(),
                path: path.to_path_buf(),
                message,
            };
            let shape = match &c.geometry {
                urdf_rs::Geometry::Box { size } => Shape::Box { size: size.0 },
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                    radius: *radius,
                    length: *length,
                },
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let file = resolve_mesh(filename, &base_dir)
                        .ok_or_else(|| geom_err(format!("mesh `{filename}` not found")))?;
                    let s = scale.map(|s| s.0).unwrap_or([1.0; 3]);
                    Shape::from_mesh_file(&file, s).map_err(|e| geom_err(e.to_string()))?
                }
            };
            shape.validate().map_err(|e| geom_err(e.to_string()))?;
            let name = if e == 0 {
                link.name.clone()
            } else {
                format!("{}#{e}", link.name)
            };
            bodies.push(LinkBody {
                name,
                link: k,
                local: iso_from_pose(&c.origin),
                shape,
            });
        }
    }
    Ok(bodies)
}

/// The SRDF's disabled pairs, as ordered link-index pairs.
fn disabled_pairs(
    srdf: Option<&Srdf>,
    tree: &Tree<'_>,
    path: &Path,
) -> Result<HashSet<(usize, usize)>> {
    let mut disabled = HashSet::new();
    if let Some(s) = srdf {
        for d in &s.disabled {
            let srdf_err = |l: &str| CoreError::Srdf {
                path: path.with_extension("srdf"),
                message: format!(
                    "<disable_collisions link1=\"{}\" link2=\"{}\">: unknown link `{l}`",
                    d.link1, d.link2
                ),
            };
            let a = tree.find(&d.link1).map_err(|_| srdf_err(&d.link1))?;
            let b = tree.find(&d.link2).map_err(|_| srdf_err(&d.link2))?;
            disabled.insert(ordered(a, b));
        }
    }
    Ok(disabled)
}

fn resolve_mesh(filename: &str, base_dir: &Path) -> Option<PathBuf> {
    let rest = filename
        .strip_prefix("file://")
        .map(str::to_owned)
        .or_else(|| {
            filename
                .strip_prefix("package://")
                .and_then(|r| r.split_once('/').map(|(_, p)| p.to_owned()))
        })
        .unwrap_or_else(|| filename.to_owned());
    let direct = PathBuf::from(&rest);
    let candidates = [
        direct.clone(),
        base_dir.join(&rest),
        base_dir.join("..").join(&rest),
    ];
    candidates.into_iter().find(|p| p.is_file())
}
