//! The 3D view of the log: what a cycle saw, in the well-known Foxglove schemas, built on the
//! journal thread (never the control thread) at most every [`LoopConfig::scene_period_s`]
//! (`log.scene_hz`).
//!
//! * [`topics::TRANSFORMS`] (`foxglove.FrameTransforms`): every link frame at the measured
//!   joints, parent to child as in the URDF (root `world`), so Foxglove's 3D panel places
//!   the attached URDF's meshes and the entities below.
//! * [`topics::SCENE`] (`foxglove.SceneUpdate`):
//!   - `body/<name>`: each collision body of the model (boxes, spheres, cylinders, capsules as
//!     a cylinder and two spheres; a convex hull as its bounding box) and each held object,
//!     in its link frame, coloured by its clearance to everything it is checked against:
//!     red at contact, yellow at 25 mm, green from [`CLEAR_M`] on, grey when nothing is
//!     checked against it (its clearance is in the entity's metadata, `clearance_mm`);
//!   - `closest`: the witness segment of the closest pair, with its distance as text;
//!   - `plan/left`, `plan/right`: the tool path of the candidate the cycle chose (from the
//!     measured tool position), removed while no candidate is chosen.
//!
//!   - `visual/<link>`: the arms' visual meshes ([`visual_scene`]), once at the start of every
//!     file when the config names them (`robot.mesh_dir`), locked to their link frames, so
//!     the log alone shows the real arm around its collision model.
//!
//! [`LoopConfig::scene_period_s`]: super::LoopConfig::scene_period_s

use cofree_core::clearance::{AttachedObject, CollisionChecker, Workspace};
use cofree_core::robot::{Arm, Robot, Shape};
use foxglove::schemas::{
    Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, KeyValuePair,
    LinePrimitive, ModelPrimitive, Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3, line_primitive,
    scene_entity_deletion,
};
use nalgebra::{Isometry3, Translation3};

use super::journal::CycleLog;
use crate::logging::McapLogger;
use crate::records::topics;
use crate::service::VisualMesh;

/// Clearance (m) from which a body is drawn green.
pub const CLEAR_M: f64 = 0.05;

/// The scene's state on the journal thread: its own copy of the collision model (with the
/// held objects of the last cycle drawn) and when it last wrote.
pub(super) struct Scene {
    checker: CollisionChecker,
    ws: Workspace,
    period_s: f64,
    last_t: Option<f64>,
    /// Plan entities were drawn by the last update (so that a cycle without a plan removes
    /// them once).
    drew_plan: bool,
}

impl Scene {
    /// A scene over `checker` (the pipeline's model), written at most every `period_s`.
    pub(super) fn new(checker: CollisionChecker, period_s: f64) -> Scene {
        Scene {
            ws: checker.workspace(),
            checker,
            period_s,
            last_t: None,
            drew_plan: false,
        }
    }

    /// Writes the scene of `c` when its period has passed since the last one (cycle time).
    pub(super) fn maybe_write(&mut self, c: &CycleLog, log: &McapLogger) {
        if self
            .last_t
            .is_some_and(|t| c.t - t < self.period_s && c.t >= t)
        {
            return;
        }
        if c.input.q.len() != self.checker.robot().dof() || c.input.q.iter().any(|v| !v.is_finite())
        {
            return;
        }
        self.last_t = Some(c.t);
        self.sync(c);
        let stamp = timestamp(c.t_ns);
        let poses = self.checker.robot().fk_links(&c.input.q);
        let _ = log.log_encoded(
            topics::TRANSFORMS,
            c.t_ns,
            &transforms(self.checker.robot(), &poses, stamp),
        );
        let update = self.update(c, stamp);
        let _ = log.log_encoded(topics::SCENE, c.t_ns, &update);
    }

    /// The held objects and the allowed contacts of the cycle.
    fn sync(&mut self, c: &CycleLog) {
        for arm in Arm::BOTH {
            let want: &Option<AttachedObject> = &c.input.objects[arm.index()];
            if self.checker.object(arm) != want.as_ref() {
                let r = match want {
                    Some(o) => self.checker.attach(arm, o.shape.clone(), o.pose),
                    None => self.checker.detach(arm),
                };
                if r.is_err() {
                    let _ = self.checker.detach(arm);
                }
                self.ws = self.checker.workspace();
            }
        }
        let allowed = c.out.decision.contact;
        if allowed != self.checker.allowed_contact()
            && self.checker.set_allowed_contact(allowed).is_ok()
        {
            self.ws = self.checker.workspace();
        }
    }

    fn update(&mut self, c: &CycleLog, stamp: Timestamp) -> SceneUpdate {
        let q = &c.input.q;
        let n = self.checker.num_bodies();
        // each body's clearance: the nearest enabled pair it is part of
        let mut clearance = vec![f64::INFINITY; n];
        if let Ok(d) = self.checker.pair_distances(q, &mut self.ws) {
            for ((i, j), d) in self.checker.pairs().zip(d) {
                clearance[i] = clearance[i].min(d);
                clearance[j] = clearance[j].min(d);
            }
        }
        let robot = self.checker.robot();
        let link_bodies = robot.bodies().len();
        let mut entities = Vec::with_capacity(n + 3);
        for (i, &d) in clearance.iter().enumerate() {
            let link = self.checker.body_link(i);
            let local = if i < link_bodies {
                robot.bodies()[i].local
            } else {
                // the objects follow the link bodies, left before right
                let holder = robot.link_arm(link).unwrap_or(Arm::Left);
                match self.checker.object(holder) {
                    Some(o) => o.pose,
                    None => continue,
                }
            };
            let mut e = entity(
                stamp,
                robot.link_name(link),
                format!("body/{}", self.checker.body_name(i)),
            );
            e.frame_locked = true;
            let mm = if d.is_finite() {
                format!("{:.1}", d * 1e3)
            } else {
                "unchecked".into()
            };
            e.metadata.push(KeyValuePair {
                key: "clearance_mm".into(),
                value: mm,
            });
            add_shape(
                &mut e,
                self.checker.body_shape(i),
                &local,
                clearance_color(d),
            );
            entities.push(e);
        }
        if let Ok(cl) = self.checker.clearance(q, &mut self.ws)
            && cl.bodies.is_some()
            && cl.witness.iter().flatten().all(|v| v.is_finite())
        {
            let mut e = entity(stamp, "world", "closest".into());
            let color = clearance_color(cl.distance);
            let [a, b] = cl.witness;
            e.lines.push(LinePrimitive {
                r#type: line_primitive::Type::LineList as i32,
                pose: Some(identity_pose()),
                thickness: 3.0,
                scale_invariant: true,
                points: vec![point(a), point(b)],
                color: Some(color),
                ..LinePrimitive::default()
            });
            let mid = [
                (a[0] + b[0]) / 2.0,
                (a[1] + b[1]) / 2.0,
                (a[2] + b[2]) / 2.0 + 0.02,
            ];
            let (x, y) = cl.pair.unwrap_or_default();
            e.texts.push(TextPrimitive {
                pose: Some(pose(&Isometry3::from_parts(
                    Translation3::new(mid[0], mid[1], mid[2]),
                    nalgebra::UnitQuaternion::identity(),
                ))),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(color),
                text: format!("{:.1} mm  {x} / {y}", cl.distance * 1e3),
            });
            entities.push(e);
        }
        let mut deletions = Vec::new();
        let plan = c.plan_steps > 0 && c.plan.len() == c.plan_steps * q.len();
        if plan {
            for arm in Arm::BOTH {
                let mut points = vec![point(robot.fk_tip(arm, q).translation.vector.into())];
                for k in 0..c.plan_steps {
                    let row = &c.plan[k * q.len()..(k + 1) * q.len()];
                    points.push(point(robot.fk_tip(arm, row).translation.vector.into()));
                }
                let mut e = entity(stamp, "world", format!("plan/{}", arm.name()));
                e.metadata.push(KeyValuePair {
                    key: "risk".into(),
                    value: format!("{:.3}", c.out.decision.risk),
                });
                e.lines.push(LinePrimitive {
                    r#type: line_primitive::Type::LineStrip as i32,
                    pose: Some(identity_pose()),
                    thickness: 2.0,
                    scale_invariant: true,
                    points,
                    color: Some(Color {
                        r: 0.2,
                        g: 0.5,
                        b: 1.0,
                        a: 1.0,
                    }),
                    ..LinePrimitive::default()
                });
                entities.push(e);
            }
        } else if self.drew_plan {
            for arm in Arm::BOTH {
                deletions.push(SceneEntityDeletion {
                    timestamp: Some(stamp),
                    r#type: scene_entity_deletion::Type::MatchingId as i32,
                    id: format!("plan/{}", arm.name()),
                });
            }
        }
        self.drew_plan = plan;
        SceneUpdate {
            deletions,
            entities,
        }
    }
}

/// Every link frame relative to its parent (the root, `world`, has none).
pub(super) fn transforms(
    robot: &Robot,
    poses: &[Isometry3<f64>],
    stamp: Timestamp,
) -> FrameTransforms {
    let transforms = (0..robot.num_links())
        .filter_map(|i| {
            let p = robot.link_parent(i)?;
            let rel = poses[p].inverse() * poses[i];
            let t = rel.translation.vector;
            let r = rel.rotation.coords;
            Some(FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: robot.link_name(p).to_string(),
                child_frame_id: robot.link_name(i).to_string(),
                translation: Some(Vector3 {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                }),
                rotation: Some(Quaternion {
                    x: r[0],
                    y: r[1],
                    z: r[2],
                    w: r[3],
                }),
            })
        })
        .collect();
    FrameTransforms { transforms }
}

/// Colour of a clearance `d` (m): red at contact or inside, yellow at half of [`CLEAR_M`],
/// green from it on; grey when nothing is checked (infinite or NaN).
pub(super) fn clearance_color(d: f64) -> Color {
    if !d.is_finite() {
        return Color {
            r: 0.6,
            g: 0.6,
            b: 0.6,
            a: 0.35,
        };
    }
    let t = (d / CLEAR_M).clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 {
        (1.0, 2.0 * t)
    } else {
        (2.0 - 2.0 * t, 1.0)
    };
    Color {
        r,
        g,
        b: 0.0,
        a: 0.6,
    }
}

/// The visual meshes as entities `visual/<link>` (one per link, its meshes as models in the
/// link frame, light grey and partly transparent so the clearance colours inside show),
/// frame-locked and without a lifetime: drawn wherever the link's transform puts it, for
/// as long as the file is open.
pub fn visual_scene(meshes: &[VisualMesh]) -> SceneUpdate {
    let mut entities: Vec<SceneEntity> = Vec::new();
    for m in meshes {
        let id = format!("visual/{}", m.link);
        if entities.last().is_none_or(|e| e.id != id) {
            entities.push(SceneEntity {
                frame_id: m.link.clone(),
                id,
                frame_locked: true,
                ..SceneEntity::default()
            });
        }
        if let Some(e) = entities.last_mut() {
            e.models.push(ModelPrimitive {
                pose: Some(pose(&m.origin)),
                scale: vec3(m.scale[0], m.scale[1], m.scale[2]),
                color: Some(Color {
                    r: 0.8,
                    g: 0.8,
                    b: 0.82,
                    a: 0.45,
                }),
                override_color: true,
                url: String::new(),
                media_type: m.media_type.to_string(),
                data: m.data.clone(),
            });
        }
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

fn timestamp(t_ns: u64) -> Timestamp {
    Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32)
}

fn entity(stamp: Timestamp, frame: &str, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: Some(stamp),
        frame_id: frame.to_string(),
        id,
        ..SceneEntity::default()
    }
}

fn point(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let r = iso.rotation.coords;
    Pose {
        position: Some(Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(Quaternion {
            x: r[0],
            y: r[1],
            z: r[2],
            w: r[3],
        }),
    }
}

fn identity_pose() -> Pose {
    pose(&Isometry3::identity())
}

fn vec3(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

/// The primitives of `shape` at `local` (link frame -> shape frame; Z is the axis of
/// cylinders and capsules, as in the URDF and [`Shape`]).
fn add_shape(e: &mut SceneEntity, shape: &Shape, local: &Isometry3<f64>, color: Color) {
    match shape {
        Shape::Box { size } => e.cubes.push(CubePrimitive {
            pose: Some(pose(local)),
            size: vec3(size[0], size[1], size[2]),
            color: Some(color),
        }),
        Shape::Sphere { radius } => e.spheres.push(sphere(local, *radius, color)),
        Shape::Cylinder { radius, length } => {
            e.cylinders.push(cylinder(local, *radius, *length, color))
        }
        Shape::Capsule { radius, length } => {
            e.cylinders.push(cylinder(local, *radius, *length, color));
            for s in [-0.5, 0.5] {
                let end = local * Translation3::new(0.0, 0.0, s * length);
                e.spheres.push(sphere(&end, *radius, color));
            }
        }
        Shape::ConvexHull { .. } => {
            let Some((lo, hi)) = shape.hull_bounds() else {
                return;
            };
            if lo.iter().chain(&hi).all(|v| v.is_finite()) {
                let centre = local
                    * Translation3::new(
                        (lo[0] + hi[0]) / 2.0,
                        (lo[1] + hi[1]) / 2.0,
                        (lo[2] + hi[2]) / 2.0,
                    );
                e.cubes.push(CubePrimitive {
                    pose: Some(pose(&centre)),
                    size: vec3(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]),
                    color: Some(color),
                });
            }
        }
    }
}

fn sphere(at: &Isometry3<f64>, radius: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(pose(at)),
        size: vec3(2.0 * radius, 2.0 * radius, 2.0 * radius),
        color: Some(color),
    }
}

fn cylinder(at: &Isometry3<f64>, radius: f64, length: f64, color: Color) -> CylinderPrimitive {
    CylinderPrimitive {
        pose: Some(pose(at)),
        size: vec3(2.0 * radius, 2.0 * radius, length),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(color),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    #[test]
    fn colours_run_from_red_at_contact_to_green_when_clear() {
        let c = clearance_color(-0.001);
        assert_eq!((c.r, c.g), (1.0, 0.0));
        let c = clearance_color(CLEAR_M / 2.0);
        assert_eq!((c.r, c.g), (1.0, 1.0));
        let c = clearance_color(CLEAR_M * 2.0);
        assert_eq!((c.r, c.g), (0.0, 1.0));
        assert_eq!(clearance_color(f64::INFINITY).b, 0.6);
    }

    #[test]
    fn transforms_rebuild_every_link_pose_from_the_root() {
        let robot = Robot::piper_dual().unwrap();
        let q = robot.mid_configuration();
        let poses = robot.fk_links(&q);
        let tf = transforms(&robot, &poses, Timestamp::new(1, 2));
        // decode what was encoded: the message round-trips through its published schema
        let mut buf = Vec::new();
        foxglove::Encode::encode(&tf, &mut buf).unwrap();
        let tf = FrameTransforms::decode(buf.as_slice()).unwrap();
        assert_eq!(tf.transforms.len(), robot.num_links() - 1);
        // chain the transforms from `world` and compare with the forward kinematics
        let mut world: std::collections::HashMap<String, Isometry3<f64>> =
            [("world".to_string(), Isometry3::identity())].into();
        for _ in 0..robot.num_links() {
            for t in &tf.transforms {
                if let Some(parent) = world.get(&t.parent_frame_id).copied() {
                    let v = t.translation.unwrap();
                    let r = t.rotation.unwrap();
                    let rel = Isometry3::from_parts(
                        Translation3::new(v.x, v.y, v.z),
                        nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
                            r.w, r.x, r.y, r.z,
                        )),
                    );
                    world.insert(t.child_frame_id.clone(), parent * rel);
                }
            }
        }
        for i in 0..robot.num_links() {
            let got = world[robot.link_name(i)];
            let d = (got.translation.vector - poses[i].translation.vector).norm();
            assert!(d < 1e-12, "{}: {d}", robot.link_name(i));
            assert!(got.rotation.angle_to(&poses[i].rotation) < 1e-9);
        }
    }
}
