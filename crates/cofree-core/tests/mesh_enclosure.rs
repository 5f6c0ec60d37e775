//! The collision model encloses the real arm: every vertex of AgileX's PiPER meshes
//! (`urdf/meshes/`, the original files), and points on a grid of at most 4 mm over every
//! longer triangle (a triangle can leave the bodies between vertices that lie inside them),
//! placed by FK at random configurations of both arms, lie inside the collision bodies the
//! shipped model loads (protrusion <= 0.5 mm, measured with the checker's own parry shapes). Also reports how tight the bodies are: the distance
//! from points on the outer surface of each link's bodies to the mesh surface.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] functions

use std::path::PathBuf;

use cofree_core::clearance::CollisionChecker;
use cofree_core::robot::{Arm, Robot, Shape};
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::{Pose, Vector as PVec};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::TriMesh;

/// Largest allowed protrusion of a mesh vertex outside its link's collision bodies (m).
const MAX_PROTRUSION: f64 = 0.5e-3;

/// Mesh file (in `urdf/meshes/`, in the frame of link `<arm>_<mesh>`) -> the links whose
/// bodies must enclose it. link6, the flange disc, is enclosed by gripper_base's bodies.
const MESHES: [(&str, &[&str]); 10] = [
    ("base_link", &["base_link"]),
    ("link1", &["link1"]),
    ("link2", &["link2"]),
    ("link3", &["link3"]),
    ("link4", &["link4"]),
    ("link5", &["link5"]),
    ("link6", &["link6", "gripper_base"]),
    ("gripper_base", &["gripper_base"]),
    ("link7", &["link7"]),
    ("link8", &["link8"]),
];

/// Spacing (m) of the points checked on the mesh triangles, besides their vertices.
const SURFACE_STEP: f64 = 4e-3;

struct Mesh {
    vertices: Vec<Point3<f64>>,
    /// Points inside the triangles (not their vertices), at most SURFACE_STEP apart.
    surface: Vec<Point3<f64>>,
    tri: TriMesh,
}

/// Points of a barycentric grid over each triangle longer than `step`, at most `step` apart
/// along its edges (the corners left out: they are the mesh's vertices).
fn triangle_points(vertices: &[Point3<f64>], faces: &[[usize; 3]], step: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for f in faces {
        let [a, b, c] = f.map(|i| vertices[i]);
        let edge = (b - a).norm().max((c - b).norm()).max((a - c).norm());
        let k = (edge / step).ceil() as usize;
        if k < 2 {
            continue;
        }
        for i in 0..=k {
            for j in 0..=(k - i) {
                if (i == 0 && (j == 0 || j == k)) || i == k {
                    continue;
                }
                let (u, v) = (i as f64 / k as f64, j as f64 / k as f64);
                out.push(a + (b - a) * u + (c - a) * v);
            }
        }
    }
    out
}

fn load_mesh(name: &str) -> Mesh {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../urdf/meshes/{name}.STL"));
    let mut file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mesh = stl_io::read_stl(&mut file).unwrap();
    let vertices: Vec<Point3<f64>> = mesh
        .vertices
        .iter()
        .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
        .collect();
    let faces: Vec<[usize; 3]> = mesh.faces.iter().map(|f| f.vertices).collect();
    let surface = triangle_points(&vertices, &faces, SURFACE_STEP);
    let tri = TriMesh::new(
        vertices.iter().map(|p| PVec::new(p.x, p.y, p.z)).collect(),
        faces.iter().map(|f| f.map(|i| i as u32)).collect(),
    )
    .unwrap();
    Mesh {
        vertices,
        surface,
        tri,
    }
}

/// Deterministic configurations within the limits (grippers included): the middle of every
/// range, then pseudo-random ones (xorshift, fixed seed).
fn configurations(robot: &Robot, n: usize) -> Vec<Vec<f64>> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = vec![robot.mid_configuration()];
    while out.len() < n {
        out.push(
            robot
                .joints()
                .iter()
                .map(|j| j.lower + (j.upper - j.lower) * next())
                .collect(),
        );
    }
    out
}

fn bodies_of(checker: &CollisionChecker, arm: Arm, links: &[&str]) -> Vec<usize> {
    let robot = checker.robot();
    (0..checker.num_bodies())
        .filter(|&i| {
            let name = robot.link_name(checker.body_link(i));
            links.iter().any(|l| name == format!("{}_{l}", arm.name()))
        })
        .collect()
}

#[test]
fn meshes_lie_inside_the_collision_bodies() {
    let robot = Robot::piper_dual().unwrap();
    let checker = CollisionChecker::new(robot.clone(), 0.0).unwrap();
    let configs = configurations(&robot, 6);
    let mut worst = (f64::NEG_INFINITY, String::new());
    let mut checked = 0usize;
    for (mesh_name, links) in MESHES {
        let mesh = load_mesh(mesh_name);
        for arm in Arm::BOTH {
            let link = robot
                .link_index(&format!("{}_{mesh_name}", arm.name()))
                .unwrap();
            let bodies = bodies_of(&checker, arm, links);
            assert!(
                !bodies.is_empty(),
                "{} {mesh_name}: no collision body",
                arm.name()
            );
            let mut link_worst = f64::NEG_INFINITY;
            for q in &configs {
                let poses = robot.fk_links(q);
                for v in mesh.vertices.iter().chain(&mesh.surface) {
                    let w = poses[link] * v;
                    let d = bodies
                        .iter()
                        .map(|&i| checker.body_point_distance(i, &poses, &w))
                        .fold(f64::INFINITY, f64::min);
                    link_worst = link_worst.max(d);
                    checked += 1;
                }
            }
            println!(
                "{:>5} {mesh_name:12} {:5} vertices + {:7} triangle points, {} bodies, max signed distance {:+.4} mm",
                arm.name(),
                mesh.vertices.len(),
                mesh.surface.len(),
                bodies.len(),
                link_worst * 1e3
            );
            if link_worst > worst.0 {
                worst = (link_worst, format!("{} {mesh_name}", arm.name()));
            }
        }
    }
    println!(
        "checked {checked} vertex and triangle-point placements; largest signed distance {:+.4} mm ({})",
        worst.0 * 1e3,
        worst.1
    );
    assert!(checked > 1_000_000, "{checked}");
    assert!(
        worst.0 <= MAX_PROTRUSION,
        "{}: a point of the mesh lies {:.3} mm outside the collision bodies",
        worst.1,
        worst.0 * 1e3
    );
}

/// Points on the surface of a URDF primitive (its frame; cylinders and capsules along Z),
/// about one per `step` metres in each surface direction.
fn surface_points(shape: &Shape, step: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    let ring = |r: f64, z: f64, out: &mut Vec<Point3<f64>>| {
        let n = ((std::f64::consts::TAU * r / step).ceil() as usize).max(8);
        for k in 0..n {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            out.push(Point3::new(r * a.cos(), r * a.sin(), z));
        }
    };
    // hemisphere (or sphere) of radius r about z = z0, on the side `sign`
    let cap = |r: f64, z0: f64, sign: f64, full: bool, out: &mut Vec<Point3<f64>>| {
        let n = ((std::f64::consts::FRAC_PI_2 * r / step).ceil() as usize).max(4);
        let lo = if full { -(n as i64) } else { 0 };
        for k in lo..=(n as i64) {
            let phi = std::f64::consts::FRAC_PI_2 * k as f64 / n as f64;
            ring(r * phi.cos(), z0 + sign * r * phi.sin(), out);
        }
    };
    match shape {
        Shape::Sphere { radius } => cap(*radius, 0.0, 1.0, true, &mut out),
        Shape::Capsule { radius, length } => {
            let h = length / 2.0;
            let n = (length / step).ceil() as usize;
            for k in 0..=n {
                ring(*radius, -h + length * k as f64 / n.max(1) as f64, &mut out);
            }
            cap(*radius, h, 1.0, false, &mut out);
            cap(*radius, -h, -1.0, false, &mut out);
        }
        Shape::Cylinder { radius, length } => {
            let h = length / 2.0;
            let n = (length / step).ceil() as usize;
            for k in 0..=n {
                ring(*radius, -h + length * k as f64 / n.max(1) as f64, &mut out);
            }
            let m = (radius / step).ceil() as usize;
            for k in 0..m {
                for z in [-h, h] {
                    ring(radius * k as f64 / m as f64, z, &mut out);
                }
            }
        }
        Shape::Box { size } => {
            let h = Vector3::new(size[0], size[1], size[2]) / 2.0;
            let n: Vec<usize> = (0..3)
                .map(|i| ((size[i] / step).ceil() as usize).max(1))
                .collect();
            for face in 0..3 {
                let (u, v) = ((face + 1) % 3, (face + 2) % 3);
                for s in [-1.0, 1.0] {
                    for a in 0..=n[u] {
                        for b in 0..=n[v] {
                            let mut p = Vector3::zeros();
                            p[face] = s * h[face];
                            p[u] = -h[u] + size[u] * a as f64 / n[u] as f64;
                            p[v] = -h[v] + size[v] * b as f64 / n[v] as f64;
                            out.push(Point3::from(p));
                        }
                    }
                }
            }
        }
        Shape::ConvexHull { points } => {
            out.extend(points.iter().map(|p| Point3::new(p[0], p[1], p[2])));
        }
    }
    out
}

/// Tightness: for points on the outer surface of each link's bodies (not inside another
/// body of the same link), the distance to the mesh surface. Printed per link; the test
/// fails only if a body lies nowhere near its mesh (mean gap > 20 mm), which would mean a
/// mis-placed or grossly oversized primitive.
#[test]
fn collision_bodies_are_tight() {
    let robot = Robot::piper_dual().unwrap();
    let checker = CollisionChecker::new(robot.clone(), 0.0).unwrap();
    let poses = robot.fk_links(&robot.mid_configuration());
    let arm = Arm::Left;
    println!("| link | bodies | mean gap (mm) | p90 gap (mm) | max gap (mm) |");
    println!("|---|---:|---:|---:|---:|");
    let (mut total, mut count) = (0.0, 0usize);
    for (mesh_name, links) in MESHES {
        if mesh_name == "link6" {
            continue; // measured together with gripper_base below
        }
        let names: Vec<&str> = if mesh_name == "gripper_base" {
            vec!["gripper_base", "link6"]
        } else {
            vec![mesh_name]
        };
        let meshes: Vec<(usize, Mesh)> = names
            .iter()
            .map(|n| {
                (
                    robot.link_index(&format!("{}_{n}", arm.name())).unwrap(),
                    load_mesh(n),
                )
            })
            .collect();
        let bodies = bodies_of(&checker, arm, links);
        let mut gaps = Vec::new();
        for &i in &bodies {
            let lb = &robot.bodies()[i];
            assert_eq!(lb.name, checker.body_name(i));
            let placed: Isometry3<f64> = poses[lb.link] * lb.local;
            for p in surface_points(&lb.shape, 0.002) {
                let w = placed * p;
                let outer = bodies
                    .iter()
                    .filter(|&&j| j != i)
                    .all(|&j| checker.body_point_distance(j, &poses, &w) > -1e-9);
                if !outer {
                    continue;
                }
                let gap = meshes
                    .iter()
                    .map(|(link, m)| {
                        let pose = poses[*link];
                        let t = pose.translation.vector;
                        let q = pose.rotation.quaternion();
                        let pp = Pose::from_parts(
                            PVec::new(t.x, t.y, t.z),
                            parry3d_f64::math::Rot3::from_xyzw(q.i, q.j, q.k, q.w),
                        );
                        m.tri
                            .distance_to_point(&pp, PVec::new(w.x, w.y, w.z), false)
                    })
                    .fold(f64::INFINITY, f64::min);
                gaps.push(gap);
            }
        }
        gaps.sort_by(f64::total_cmp);
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        println!(
            "| {mesh_name} | {} | {:.2} | {:.2} | {:.2} |",
            bodies.len(),
            mean * 1e3,
            gaps[gaps.len() * 9 / 10] * 1e3,
            gaps[gaps.len() - 1] * 1e3
        );
        total += gaps.iter().sum::<f64>();
        count += gaps.len();
        assert!(mean < 0.020, "{mesh_name}: mean gap {:.1} mm", mean * 1e3);
    }
    println!(
        "all links: mean gap {:.2} mm over {count} surface points",
        total / count as f64 * 1e3
    );
}
