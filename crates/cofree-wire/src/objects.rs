//! The held-object declaration: what each gripper holds, as the VLA (or its perception)
//! says, validated into the objects of the control step's collision model.

use cofree_core::clearance::AttachedObject;
use cofree_core::robot::Shape;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::{
    MAX_OBJECT_EXTENT_M, OBJECT_BOX, OBJECT_CAPSULE, OBJECT_CYLINDER, OBJECT_NONE, OBJECT_SPHERE,
    OBJECTS_FLAG_JOINED, OBJECTS_MAGIC, OBJECTS_VERSION, ObjectsPayload,
};

/// A valid declaration.
#[derive(Clone, Debug, PartialEq)]
pub struct Declaration {
    /// Its sequence number.
    pub seq: u64,
    /// Its stamp (s, `CLOCK_MONOTONIC`).
    pub stamp: f64,
    /// Its publisher session.
    pub session: u32,
    /// The objects held by the left and right gripper (tool frame).
    pub objects: [Option<AttachedObject>; 2],
    /// The two objects are the two grasps of one object, or a cap still on its pen
    /// ([`OBJECTS_FLAG_JOINED`]).
    pub joined: bool,
}

/// Why a declaration was refused (the previous one stays in force; the daemon holds the
/// arms until a valid one arrives).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObjectsRejection {
    /// `magic` is not [`OBJECTS_MAGIC`].
    #[error("bad magic {0:#010x}")]
    BadMagic(u32),
    /// `version` is not [`OBJECTS_VERSION`].
    #[error("unsupported version {0}")]
    UnsupportedVersion(u32),
    /// `flags` has bits this version does not define.
    #[error("unknown flags {0:#x}")]
    UnknownFlags(u32),
    /// `kind` of an arm is not one of the `OBJECT_*` codes.
    #[error("{arm}: unknown object kind {kind}")]
    UnknownKind {
        /// `left` or `right`.
        arm: &'static str,
        /// The code.
        kind: u32,
    },
    /// A size or pose value of an arm is not finite, a size is not positive, a size or an
    /// offset exceeds [`MAX_OBJECT_EXTENT_M`], or a rotation exceeds one turn.
    #[error("{arm}: {what} value {value} out of range or not finite")]
    BadGeometry {
        /// `left` or `right`.
        arm: &'static str,
        /// `size` or `pose`.
        what: &'static str,
        /// The offending value.
        value: f32,
    },
    /// `joined` without an object in both grippers.
    #[error("joined, but a gripper holds nothing")]
    JoinedWithoutObjects,
    /// The sequence number is not after the last accepted one of the same session.
    #[error("replayed seq {seq} (last accepted {last})")]
    ReplayedSeq {
        /// The declaration's seq.
        seq: u64,
        /// The last accepted seq.
        last: u64,
    },
}

impl ObjectsRejection {
    /// A stable snake_case code (logs, counters).
    pub fn code(&self) -> &'static str {
        match self {
            ObjectsRejection::BadMagic(_) => "bad_magic",
            ObjectsRejection::UnsupportedVersion(_) => "unsupported_version",
            ObjectsRejection::UnknownFlags(_) => "unknown_flags",
            ObjectsRejection::UnknownKind { .. } => "unknown_kind",
            ObjectsRejection::BadGeometry { .. } => "bad_geometry",
            ObjectsRejection::JoinedWithoutObjects => "joined_without_objects",
            ObjectsRejection::ReplayedSeq { .. } => "replayed_seq",
        }
    }
}

const ARMS: [&str; 2] = ["left", "right"];

impl ObjectsPayload {
    /// All zero (not valid: magic and version unset).
    pub const ZEROED: ObjectsPayload = ObjectsPayload {
        magic: 0,
        version: 0,
        seq: 0,
        stamp: 0.0,
        session: 0,
        flags: 0,
        kind: [OBJECT_NONE; 2],
        size: [[0.0; 3]; 2],
        pose: [[0.0; 6]; 2],
    };

    /// Validates the declaration. `last` is the (session, seq) of the last accepted one: a
    /// declaration of the same session must have a later seq; another session starts over.
    /// Checks in order: magic, version, flags, then per arm (left first) kind, size, pose,
    /// then `joined`, then the sequence.
    pub fn validate(&self, last: Option<(u32, u64)>) -> Result<Declaration, ObjectsRejection> {
        if self.magic != OBJECTS_MAGIC {
            return Err(ObjectsRejection::BadMagic(self.magic));
        }
        if self.version != OBJECTS_VERSION {
            return Err(ObjectsRejection::UnsupportedVersion(self.version));
        }
        if self.flags & !OBJECTS_FLAG_JOINED != 0 {
            return Err(ObjectsRejection::UnknownFlags(self.flags));
        }
        let mut objects = [None, None];
        for (i, slot) in objects.iter_mut().enumerate() {
            *slot = self.object(i)?;
        }
        let joined = self.flags & OBJECTS_FLAG_JOINED != 0;
        if joined && objects.iter().any(Option::is_none) {
            return Err(ObjectsRejection::JoinedWithoutObjects);
        }
        if let Some((session, seq)) = last
            && session == self.session
            && self.seq <= seq
        {
            return Err(ObjectsRejection::ReplayedSeq {
                seq: self.seq,
                last: seq,
            });
        }
        Ok(Declaration {
            seq: self.seq,
            stamp: self.stamp,
            session: self.session,
            objects,
            joined,
        })
    }

    fn object(&self, i: usize) -> Result<Option<AttachedObject>, ObjectsRejection> {
        let arm = ARMS[i];
        let (kind, size, pose) = (self.kind[i], self.size[i], self.pose[i]);
        let used = match kind {
            OBJECT_NONE => return Ok(None),
            OBJECT_BOX => 3,
            OBJECT_SPHERE => 1,
            OBJECT_CYLINDER | OBJECT_CAPSULE => 2,
            _ => return Err(ObjectsRejection::UnknownKind { arm, kind }),
        };
        for &v in &size[..used] {
            if !(v.is_finite() && v > 0.0 && v <= MAX_OBJECT_EXTENT_M) {
                return Err(ObjectsRejection::BadGeometry {
                    arm,
                    what: "size",
                    value: v,
                });
            }
        }
        // translation within the extent, rotation vector within one turn
        for (j, &v) in pose.iter().enumerate() {
            let bound = if j < 3 {
                MAX_OBJECT_EXTENT_M
            } else {
                std::f32::consts::TAU
            };
            if !(v.is_finite() && v.abs() <= bound) {
                return Err(ObjectsRejection::BadGeometry {
                    arm,
                    what: "pose",
                    value: v,
                });
            }
        }
        let s = size.map(f64::from);
        let shape = match kind {
            OBJECT_BOX => Shape::Box { size: s },
            OBJECT_SPHERE => Shape::Sphere { radius: s[0] },
            OBJECT_CYLINDER => Shape::Cylinder {
                radius: s[0],
                length: s[1],
            },
            _ => Shape::Capsule {
                radius: s[0],
                length: s[1],
            },
        };
        let p = pose.map(f64::from);
        let pose = Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(p[3], p[4], p[5])),
        );
        Ok(Some(AttachedObject { shape, pose }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn valid() -> ObjectsPayload {
        let mut p = ObjectsPayload::ZEROED;
        p.magic = OBJECTS_MAGIC;
        p.version = OBJECTS_VERSION;
        p.seq = 5;
        p.kind = [OBJECT_CYLINDER, OBJECT_BOX];
        p.size = [[0.03, 0.1, 0.0], [0.02, 0.04, 0.06]];
        p.pose = [
            [0.0, 0.0, 0.05, 0.0, 0.0, 0.0],
            [0.01, 0.0, 0.04, 0.0, 1.5707964, 0.0],
        ];
        p
    }

    #[test]
    fn a_valid_declaration_gives_the_tool_frame_objects() {
        let d = valid().validate(None).unwrap();
        let [Some(l), Some(r)] = &d.objects else {
            panic!("two objects expected: {d:?}")
        };
        assert_eq!(
            l.shape,
            Shape::Cylinder {
                radius: 0.03f32 as f64,
                length: 0.1f32 as f64
            }
        );
        assert!((l.pose.translation.z - 0.05).abs() < 1e-7);
        assert!(matches!(r.shape, Shape::Box { size } if (size[2] - 0.06).abs() < 1e-7));
        // the rotation vector turns the box's z onto the tool's -x
        let z = r.pose.rotation * Vector3::z();
        assert!((z.x - 1.0).abs() < 1e-6, "{z:?}");
        assert!(!d.joined);
        let mut p = valid();
        p.kind[1] = OBJECT_NONE;
        let d = p.validate(Some((0, 4))).unwrap();
        assert!(d.objects[1].is_none());
    }

    #[test]
    fn every_defect_is_refused_with_its_code() {
        type Edit = Box<dyn Fn(&mut ObjectsPayload)>;
        let cases: Vec<(Edit, &str)> = vec![
            (Box::new(|p| p.magic = 1), "bad_magic"),
            (Box::new(|p| p.version = 2), "unsupported_version"),
            (Box::new(|p| p.flags = 4), "unknown_flags"),
            (Box::new(|p| p.kind[1] = 9), "unknown_kind"),
            (Box::new(|p| p.size[0][0] = f32::NAN), "bad_geometry"),
            (Box::new(|p| p.size[0][1] = 0.0), "bad_geometry"),
            (Box::new(|p| p.size[1][2] = 2.0), "bad_geometry"),
            (Box::new(|p| p.pose[1][0] = 1.5), "bad_geometry"),
            (Box::new(|p| p.pose[0][4] = f32::INFINITY), "bad_geometry"),
            (
                Box::new(|p| {
                    p.flags = OBJECTS_FLAG_JOINED;
                    p.kind[0] = OBJECT_NONE;
                }),
                "joined_without_objects",
            ),
        ];
        for (edit, code) in cases {
            let mut p = valid();
            edit(&mut p);
            let e = p.validate(None).unwrap_err();
            assert_eq!(e.code(), code, "{e}");
        }
        // an unused size value is not read
        let mut p = valid();
        p.size[0][2] = f32::NAN;
        assert!(p.validate(None).is_ok());
    }

    #[test]
    fn a_seq_must_advance_within_a_session() {
        let p = valid();
        assert_eq!(p.validate(Some((0, 5))).unwrap_err().code(), "replayed_seq");
        assert!(p.validate(Some((0, 4))).is_ok());
        // another session starts over
        assert!(p.validate(Some((7, 100))).is_ok());
        let mut j = valid();
        j.flags = OBJECTS_FLAG_JOINED;
        assert!(j.validate(None).unwrap().joined);
    }
}
