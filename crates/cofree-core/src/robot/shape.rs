//! Collision shapes: what a URDF `<collision>` or a grasped object can be.

use std::path::Path;
use std::sync::Arc;

use parry3d_f64::math::Vector as PVec;
use parry3d_f64::shape::{Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, Shape as PShape};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};

/// A convex collision shape in its own frame. Cylinders and capsules lie along local +Z (URDF).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// Axis-aligned box centred on the origin; `size` is the full extent (m).
    Box {
        /// Full extents along x, y, z (m).
        size: [f64; 3],
    },
    /// Sphere centred on the origin.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// Cylinder along Z, centred on the origin.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Full length along Z (m).
        length: f64,
    },
    /// Capsule along Z, centred on the origin; `length` is the distance between the centres
    /// of its two hemispheres (URDF convention).
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Distance between the hemisphere centres (m).
        length: f64,
    },
    /// Convex hull of a point set (meshes are loaded as their convex hull).
    ConvexHull {
        /// The points (m), in the shape frame.
        points: Vec<[f64; 3]>,
    },
}

impl Shape {
    /// Builds a shape from a kind name and its size vector, as the Python API passes them:
    /// `box` (x, y, z full extents), `sphere` (r), `cylinder` (r, length), `capsule` (r, length).
    pub fn from_kind(kind: &str, size: &[f64]) -> Result<Self> {
        let need = |n: usize| -> Result<()> {
            if size.len() != n {
                return Err(CoreError::InvalidArgument {
                    what: "size",
                    message: format!("shape `{kind}` takes {n} values, got {}", size.len()),
                });
            }
            Ok(())
        };
        let shape = match kind {
            "box" => {
                need(3)?;
                Shape::Box {
                    size: [size[0], size[1], size[2]],
                }
            }
            "sphere" => {
                need(1)?;
                Shape::Sphere { radius: size[0] }
            }
            "cylinder" => {
                need(2)?;
                Shape::Cylinder {
                    radius: size[0],
                    length: size[1],
                }
            }
            "capsule" => {
                need(2)?;
                Shape::Capsule {
                    radius: size[0],
                    length: size[1],
                }
            }
            other => {
                return Err(CoreError::InvalidArgument {
                    what: "shape",
                    message: format!(
                        "unknown shape `{other}` (expected box, sphere, cylinder, capsule or mesh)"
                    ),
                });
            }
        };
        shape.validate()?;
        Ok(shape)
    }

    /// Loads a mesh file (binary or ASCII STL, or OBJ) as the convex hull of its vertices,
    /// scaled per axis.
    pub fn from_mesh_file(path: &Path, scale: [f64; 3]) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let io_err = |source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut points: Vec<[f64; 3]> = Vec::new();
        match ext.as_str() {
            "stl" => {
                let mut file = std::fs::File::open(path).map_err(io_err)?;
                let mesh = stl_io::read_stl(&mut file).map_err(io_err)?;
                points.extend(
                    mesh.vertices
                        .iter()
                        .map(|v| [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]),
                );
            }
            "obj" => {
                let (models, _) =
                    tobj::load_obj(path, &tobj::LoadOptions::default()).map_err(|e| {
                        CoreError::UnsupportedGeometry {
                            link: String::new(),
                            path: path.to_path_buf(),
                            message: format!("cannot read OBJ: {e}"),
                        }
                    })?;
                for m in &models {
                    points.extend(
                        m.mesh
                            .positions
                            .chunks_exact(3)
                            .map(|c| [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]),
                    );
                }
            }
            _ => {
                return Err(CoreError::UnsupportedGeometry {
                    link: String::new(),
                    path: path.to_path_buf(),
                    message: format!("mesh format `{ext}` (supported: stl, obj)"),
                });
            }
        }
        for p in &mut points {
            for (c, s) in p.iter_mut().zip(scale) {
                *c *= s;
            }
        }
        let shape = Shape::ConvexHull { points };
        shape
            .validate()
            .map_err(|e| CoreError::UnsupportedGeometry {
                link: String::new(),
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(shape)
    }

    /// Checks that every dimension is finite and positive (and a hull is not degenerate).
    pub fn validate(&self) -> Result<()> {
        let bad = |message: String| {
            Err(CoreError::InvalidArgument {
                what: "size",
                message,
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        match self {
            Shape::Box { size } if !size.iter().all(|&v| pos(v)) => bad(format!(
                "box size must be positive and finite, got {size:?}"
            )),
            Shape::Sphere { radius } if !pos(*radius) => bad(format!(
                "sphere radius must be positive and finite, got {radius}"
            )),
            Shape::Cylinder { radius, length } if !(pos(*radius) && pos(*length)) => bad(format!(
                "cylinder radius/length must be positive and finite, got {radius}/{length}"
            )),
            Shape::Capsule { radius, length }
                if !(pos(*radius) && length.is_finite() && *length >= 0.0) =>
            {
                bad(format!(
                    "capsule radius must be positive, length >= 0, got {radius}/{length}"
                ))
            }
            Shape::ConvexHull { points } => {
                if points.len() < 4 || points.iter().flatten().any(|v| !v.is_finite()) {
                    return bad(format!(
                        "convex hull needs >= 4 finite points, got {}",
                        points.len()
                    ));
                }
                let volume = self
                    .to_parry()
                    .map_or(0.0, |s| s.mass_properties(1.0).mass());
                if volume.is_nan() || volume <= 1e-12 {
                    return bad("convex hull is degenerate (flat or collinear points)".into());
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// The parry shape in the shape's frame. parry's cylinder lies along Y: the body that
    /// holds a cylinder rotates its pose by +90 deg about X (see `clearance`).
    pub(crate) fn to_parry(&self) -> Option<Arc<dyn PShape>> {
        Some(match self {
            Shape::Box { size } => Arc::new(Cuboid::new(PVec::new(
                size[0] / 2.0,
                size[1] / 2.0,
                size[2] / 2.0,
            ))),
            Shape::Sphere { radius } => Arc::new(Ball::new(*radius)),
            // parry's cylinder is along Y; callers rotate its pose (see `parry_local_fix`).
            Shape::Cylinder { radius, length } => Arc::new(Cylinder::new(length / 2.0, *radius)),
            Shape::Capsule { radius, length } => Arc::new(Capsule::new_z(length / 2.0, *radius)),
            Shape::ConvexHull { points } => {
                let pts: Vec<PVec> = points.iter().map(|p| PVec::new(p[0], p[1], p[2])).collect();
                Arc::new(ConvexPolyhedron::from_convex_hull(&pts)?)
            }
        })
    }

    /// Radius (m) of a sphere about `bounding_center()` that encloses the shape.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Shape::Box { size } => {
                0.5 * (size[0].powi(2) + size[1].powi(2) + size[2].powi(2)).sqrt()
            }
            Shape::Sphere { radius } => *radius,
            Shape::Cylinder { radius, length } => (radius.powi(2) + (length / 2.0).powi(2)).sqrt(),
            Shape::Capsule { radius, length } => radius + length / 2.0,
            Shape::ConvexHull { points } => {
                let c = self.bounding_center();
                points
                    .iter()
                    .map(|p| {
                        ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2))
                            .sqrt()
                    })
                    .fold(0.0, f64::max)
            }
        }
    }

    /// A hull's axis-aligned bounds `(lo, hi)` in the shape frame (m); `None` for the other
    /// shapes. An empty hull has infinite bounds (`lo` +inf, `hi` -inf).
    pub fn hull_bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let Shape::ConvexHull { points } = self else {
            return None;
        };
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Some((lo, hi))
    }

    /// Centre (shape frame, m) of the bounding sphere: the origin, or a hull's AABB centre.
    pub fn bounding_center(&self) -> [f64; 3] {
        match self.hull_bounds() {
            Some((lo, hi)) => [
                (lo[0] + hi[0]) / 2.0,
                (lo[1] + hi[1]) / 2.0,
                (lo[2] + hi[2]) / 2.0,
            ],
            None => [0.0; 3],
        }
    }

    /// Short name of the shape kind (`box`, `sphere`, `cylinder`, `capsule`, `hull`).
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Box { .. } => "box",
            Shape::Sphere { .. } => "sphere",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Capsule { .. } => "capsule",
            Shape::ConvexHull { .. } => "hull",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_kind_checks_sizes() {
        assert!(Shape::from_kind("box", &[0.1, 0.2]).is_err());
        assert!(Shape::from_kind("sphere", &[-1.0]).is_err());
        assert!(Shape::from_kind("torus", &[1.0]).is_err());
        assert_eq!(
            Shape::from_kind("capsule", &[0.02, 0.1]).ok(),
            Some(Shape::Capsule {
                radius: 0.02,
                length: 0.1
            })
        );
    }

    #[test]
    fn degenerate_hull_is_rejected() {
        let flat = Shape::ConvexHull {
            points: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [1.0, 1.0, 0.0],
            ],
        };
        assert!(flat.validate().is_err());
    }

    #[test]
    fn bounding_radius_encloses_box() {
        let b = Shape::Box {
            size: [0.2, 0.4, 0.4],
        };
        assert!((b.bounding_radius() - 0.3).abs() < 1e-12);
    }
}
