//! The collision checker: enabled pairs, grasped objects, broad phase and minimum distance.

use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::body::{Body, Owner, chain_axes};
use super::contact::AllowedContact;
use super::pair::{PairDistance, Placed, pair_distance, point_distance};
use crate::error::{CoreError, Result};
use crate::robot::{Arm, Robot, Shape};

/// Witness-point detail of one pair: (signed distance incl. margin, point on the first body,
/// point on the second, unit normal first -> second), world frame.
pub type PairDetail = (f64, Point3<f64>, Point3<f64>, nalgebra::Vector3<f64>);

/// An object held by a gripper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct AttachedObject {
    /// Its shape.
    pub shape: Shape,
    /// Pose of the shape frame in the arm's tip frame.
    #[cfg_attr(feature = "schemars", schemars(with = "PoseForm"))]
    pub pose: Isometry3<f64>,
}

/// How `nalgebra` serializes an `Isometry3` (the schema of [`AttachedObject::pose`]).
#[cfg(feature = "schemars")]
#[derive(schemars::JsonSchema)]
#[allow(dead_code)] // only its schema is used
struct PoseForm {
    /// Unit quaternion `[i, j, k, w]`.
    rotation: [f64; 4],
    /// Translation (m).
    translation: [f64; 3],
}

/// A close pair with its witness points (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairWitness {
    /// Pair index (see [`CollisionChecker::pairs`]).
    pub pair: usize,
    /// Body indices.
    pub bodies: (usize, usize),
    /// Link indices of the two bodies (objects: their holder's tip link).
    pub links: (usize, usize),
    /// Signed distance (m, margin included).
    pub distance: f64,
    /// Witness point on the first body.
    pub p1: Point3<f64>,
    /// Witness point on the second body.
    pub p2: Point3<f64>,
    /// Unit normal from the first body towards the second.
    pub normal: nalgebra::Vector3<f64>,
}

/// The result of a clearance query for one configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    /// Signed minimum distance over the enabled pairs (m), inflation margin included;
    /// negative = penetration depth. `+inf` when the model has no enabled pair.
    pub distance: f64,
    /// Body indices of the closest pair.
    pub bodies: Option<(usize, usize)>,
    /// Names of the closest pair's bodies (link names, or `left_object` / `right_object`).
    pub pair: Option<(String, String)>,
    /// Witness points on the two bodies (world, m).
    pub witness: [[f64; 3]; 2],
    /// Unit normal from the first body towards the second (world).
    pub normal: [f64; 3],
}

/// One configuration's link poses and bounding-sphere centres, with bodies placed and pair
/// distances computed lazily.
#[derive(Clone, Debug)]
pub(crate) struct Snapshot {
    pub poses: Vec<Isometry3<f64>>,
    placed: Vec<Placed>,
    /// Bounding-sphere centres (world), set by [`CollisionChecker::place`] for every body.
    centers: Vec<Point3<f64>>,
    placed_at: Vec<u64>,
    /// Raw signed distance per pair, valid where `exact_at == stamp`.
    exact: Vec<f64>,
    exact_at: Vec<u64>,
    stamp: u64,
}

impl Snapshot {
    fn new(links: usize, bodies: usize, pairs: usize) -> Snapshot {
        let id = Isometry3::identity();
        let o = Point3::origin();
        Snapshot {
            poses: vec![id; links],
            placed: vec![
                Placed {
                    pose: id,
                    a: o,
                    b: o
                };
                bodies
            ],
            centers: vec![o; bodies],
            placed_at: vec![0; bodies],
            exact: vec![0.0; pairs],
            exact_at: vec![0; pairs],
            stamp: 0,
        }
    }

    /// Marks every lazily computed value stale (call after changing `poses`).
    pub(crate) fn invalidate(&mut self) {
        self.stamp += 1;
    }

    /// Places every body's bounding-sphere centre at `poses` (one pass: every broad-phase
    /// test reads them).
    fn place_centers(&mut self, bodies: &[Body]) {
        for (c, b) in self.centers.iter_mut().zip(bodies) {
            *c = self.poses[b.link] * b.center;
        }
    }

    /// Bounding-sphere centre of body `i` (valid after [`CollisionChecker::place`]).
    #[inline]
    pub(crate) fn center(&self, i: usize) -> Point3<f64> {
        self.centers[i]
    }

    #[inline]
    pub(crate) fn placed(&mut self, bodies: &[Body], i: usize) -> Placed {
        if self.placed_at[i] != self.stamp {
            self.placed[i] = Placed::new(&bodies[i], &self.poses[bodies[i].link]);
            self.placed_at[i] = self.stamp;
        }
        self.placed[i]
    }

    /// Squared distance between the bounding-sphere centres of bodies `i` and `j`.
    #[inline]
    pub(crate) fn center_dist2(&self, i: usize, j: usize) -> f64 {
        (self.centers[i] - self.centers[j]).norm_squared()
    }
}

/// Reusable buffers for queries; make one per thread with [`CollisionChecker::workspace`].
/// Queries through a workspace do not allocate.
#[derive(Clone, Debug)]
pub struct Workspace {
    pub(crate) a: Snapshot,
    pub(crate) b: Snapshot,
    pub(crate) mid: Snapshot,
    pub(crate) q_mid: Vec<f64>,
    pub(crate) dq: Vec<f64>,
    /// Per-body motion bound of the current interval (m).
    pub(crate) motion: Vec<f64>,
    /// World axis of every link's revolute joint at the interval's start (see
    /// [`Body::tight_motion`]); only the links of [`CollisionChecker::axes`] are set.
    pub(crate) axes: Vec<Vector3<f64>>,
    /// Per-pair distance lower bound (m, margin included) maintained along a horizon.
    pub(crate) lb: Vec<f64>,
    /// The start state of the last horizon label and its pairs' bounding-sphere bounds:
    /// the candidates of one cycle share their start, so only the first computes them.
    pub(crate) start_q: Vec<f64>,
    pub(crate) start_lb: Vec<f64>,
    pub(crate) start_valid: bool,
    pub(crate) hint: Option<usize>,
    pub(crate) stamp: u64,
}

/// Signed-distance checker over the enabled body pairs of a [`Robot`] plus grasped objects.
///
/// Enabled pairs: bodies on different links, except link pairs the SRDF disables, pairs of
/// two world bodies, a grasped object against its own arm's hand (the gripper holding it),
/// and the contacts the current [`AllowedContact`] allows (a gripper's fingers closing on the
/// object the other arm holds).
#[derive(Clone, Debug)]
pub struct CollisionChecker {
    robot: Robot,
    margin: f64,
    objects: [Option<AttachedObject>; 2],
    allowed: AllowedContact,
    pub(crate) bodies: Vec<Body>,
    pub(crate) pairs: Vec<(u32, u32)>,
    /// Per pair: the two bounding-sphere radii plus twice the margin (the broad phase's
    /// offset), in the order `r_i + r_j + 2 margin`.
    pub(crate) pair_reach: Vec<f64>,
    /// Per pair: both bodies are spheres or capsules (their exact distance is cheap).
    pub(crate) pair_round: Vec<bool>,
    /// Pairs by first body: the pairs of body `i` are `pair_rows[i]..pair_rows[i + 1]`
    /// (`pairs` is sorted), and `pair_j` holds their second bodies.
    pub(crate) pair_rows: Vec<u32>,
    pub(crate) pair_j: Vec<u32>,
    /// The revolute joints the motion bounds use: (link, axis in the link frame).
    pub(crate) axes: Vec<(usize, Vector3<f64>)>,
    /// Per pair: the range of `path_links` that places its two bodies (their links and
    /// ancestors, see [`Robot::fk_path_into`]).
    pub(crate) pair_path: Vec<(u32, u32)>,
    pub(crate) path_links: Vec<u32>,
    /// Identifies this model and pair set among all checkers (a workspace made for another
    /// one, or before a change, is rebuilt on use).
    generation: u64,
}

/// A process-wide unique checker generation: two checkers (or a checker and its clone,
/// changed apart) never share one, so a workspace's cached start state is never used
/// with a model it was not computed on.
fn next_generation() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl CollisionChecker {
    /// Builds a checker; `margin` (m, >= 0) inflates every body, so a pair's distance is
    /// reduced by twice the margin (exact for separated shapes).
    pub fn new(robot: Robot, margin: f64) -> Result<CollisionChecker> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(CoreError::InvalidArgument {
                what: "margin",
                message: format!("inflation margin must be finite and >= 0, got {margin}"),
            });
        }
        let mut c = CollisionChecker {
            robot,
            margin,
            objects: [None, None],
            allowed: AllowedContact::NONE,
            bodies: Vec::new(),
            pairs: Vec::new(),
            pair_reach: Vec::new(),
            pair_round: Vec::new(),
            pair_rows: Vec::new(),
            pair_j: Vec::new(),
            axes: Vec::new(),
            pair_path: Vec::new(),
            path_links: Vec::new(),
            generation: 0,
        };
        c.rebuild()?;
        Ok(c)
    }

    fn rebuild(&mut self) -> Result<()> {
        let r = &self.robot;
        let mut bodies = Vec::new();
        for lb in r.bodies() {
            let owner = match r.link_arm(lb.link) {
                Some(a) => Owner::Arm(a),
                None => Owner::World,
            };
            bodies.push(Body::new(
                r,
                lb.name.clone(),
                lb.link,
                owner,
                &lb.shape,
                lb.local,
            )?);
        }
        for arm in Arm::BOTH {
            if let Some(o) = &self.objects[arm.index()] {
                let tip = r.arm(arm).tip;
                bodies.push(Body::new(
                    r,
                    format!("{}_object", arm.name()),
                    tip,
                    Owner::Object(arm),
                    &o.shape,
                    o.pose,
                )?);
            }
        }
        let mut pairs = Vec::new();
        for i in 0..bodies.len() {
            for j in (i + 1)..bodies.len() {
                if self.pair_enabled(&bodies[i], &bodies[j]) {
                    pairs.push((i as u32, j as u32));
                }
            }
        }
        let m2 = 2.0 * self.margin;
        self.pair_reach = pairs
            .iter()
            .map(|&(i, j)| bodies[i as usize].radius + bodies[j as usize].radius + m2)
            .collect();
        self.pair_round = pairs
            .iter()
            .map(|&(i, j)| bodies[i as usize].is_round() && bodies[j as usize].is_round())
            .collect();
        self.pair_j = pairs.iter().map(|&(_, j)| j).collect();
        self.pair_rows = (0..=bodies.len())
            .map(|i| pairs.partition_point(|&(a, _)| (a as usize) < i) as u32)
            .collect();
        self.axes = chain_axes(&bodies);
        let mut path_links = Vec::new();
        self.pair_path = pairs
            .iter()
            .map(|&(i, j)| {
                let start = path_links.len() as u32;
                let links = [bodies[i as usize].link, bodies[j as usize].link];
                path_links.extend(self.robot.ancestor_path(&links));
                (start, path_links.len() as u32)
            })
            .collect();
        self.path_links = path_links;
        self.bodies = bodies;
        self.pairs = pairs;
        self.generation = next_generation();
        Ok(())
    }

    fn pair_enabled(&self, a: &Body, b: &Body) -> bool {
        let r = &self.robot;
        match (a.owner, b.owner) {
            (Owner::World, Owner::World) => false,
            (Owner::Object(x), Owner::Object(y)) => x != y && !self.allowed.objects_joined,
            (Owner::Object(arm), Owner::Arm(other)) => {
                !r.arm(arm).hand_links.contains(&b.link)
                    && !self.allowed.allows(r, other, b.link, arm)
            }
            (Owner::Arm(other), Owner::Object(arm)) => {
                !r.arm(arm).hand_links.contains(&a.link)
                    && !self.allowed.allows(r, other, a.link, arm)
            }
            (Owner::Object(arm), _) => !r.arm(arm).hand_links.contains(&b.link),
            (_, Owner::Object(arm)) => !r.arm(arm).hand_links.contains(&a.link),
            _ => a.link != b.link && !r.is_disabled(a.link, b.link),
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The inflation margin (m).
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// Sets a mounting calibration offset of one arm (see [`Robot::set_base_offset`]).
    pub fn set_base_offset(&mut self, arm: Arm, offset: Isometry3<f64>) {
        self.robot.set_base_offset(arm, offset);
        // the link poses change: workspaces drop what they keep of the last start state
        self.generation = next_generation();
    }

    /// Attaches an object to `arm`'s tip frame at `pose`, replacing any held object.
    pub fn attach(&mut self, arm: Arm, shape: Shape, pose: Isometry3<f64>) -> Result<()> {
        shape.validate()?;
        let old = self.objects[arm.index()].replace(AttachedObject { shape, pose });
        if let Err(e) = self.rebuild() {
            self.objects[arm.index()] = old;
            self.rebuild()?;
            return Err(e);
        }
        Ok(())
    }

    /// Removes the object held by `arm`, if any.
    pub fn detach(&mut self, arm: Arm) -> Result<()> {
        if self.objects[arm.index()].take().is_some() {
            self.rebuild()?;
        }
        Ok(())
    }

    /// Sets the intended contacts of this cycle (see [`AllowedContact`]); the enabled pairs
    /// change with it, so workspaces are rebuilt on their next use.
    pub fn set_allowed_contact(&mut self, allowed: AllowedContact) -> Result<()> {
        if allowed != self.allowed {
            self.allowed = allowed;
            self.rebuild()?;
        }
        Ok(())
    }

    /// The intended contacts in force.
    pub fn allowed_contact(&self) -> AllowedContact {
        self.allowed
    }

    /// The object held by `arm`.
    pub fn object(&self, arm: Arm) -> Option<&AttachedObject> {
        self.objects[arm.index()].as_ref()
    }

    /// Number of bodies (link bodies, then objects).
    pub fn num_bodies(&self) -> usize {
        self.bodies.len()
    }

    /// Name of body `i`.
    pub fn body_name(&self, i: usize) -> &str {
        &self.bodies[i].name
    }

    /// Link index of body `i`.
    pub fn body_link(&self, i: usize) -> usize {
        self.bodies[i].link
    }

    /// Owner of body `i`.
    pub fn body_owner(&self, i: usize) -> Owner {
        self.bodies[i].owner
    }

    /// Shape of body `i`.
    pub fn body_shape(&self, i: usize) -> &Shape {
        &self.bodies[i].shape
    }

    /// Signed distance (m; negative inside, inflation margin not applied) from the world
    /// point `p` to body `i`, with the link poses `poses` of one configuration (from
    /// [`Robot::fk_links`]). Measures exactly the geometry the distance queries use.
    pub fn body_point_distance(&self, i: usize, poses: &[Isometry3<f64>], p: &Point3<f64>) -> f64 {
        let b = &self.bodies[i];
        point_distance(b, &poses[b.link], p)
    }

    /// The enabled pairs as body indices.
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.pairs.iter().map(|&(a, b)| (a as usize, b as usize))
    }

    /// A workspace sized for this checker (rebuild it after attach/detach).
    pub fn workspace(&self) -> Workspace {
        let (l, b, p) = (self.robot.num_links(), self.bodies.len(), self.pairs.len());
        Workspace {
            a: Snapshot::new(l, b, p),
            b: Snapshot::new(l, b, p),
            mid: Snapshot::new(l, b, p),
            q_mid: vec![0.0; self.robot.dof()],
            dq: vec![0.0; self.robot.dof()],
            motion: vec![0.0; b],
            axes: vec![Vector3::zeros(); l],
            lb: vec![0.0; p],
            start_q: Vec::new(),
            start_lb: vec![0.0; p],
            start_valid: false,
            hint: None,
            stamp: self.generation,
        }
    }

    pub(crate) fn check_workspace(&self, ws: &mut Workspace) {
        if ws.stamp != self.generation || ws.lb.len() != self.pairs.len() {
            *ws = self.workspace();
        }
    }

    /// Computes the link poses of configuration `q` into `snap`; bodies are placed lazily.
    pub(crate) fn place(&self, q: &[f64], snap: &mut Snapshot) {
        self.robot.fk_links_into(q, &mut snap.poses);
        snap.invalidate();
        snap.place_centers(&self.bodies);
    }

    /// Raw signed distance of pair `p` in `snap` (cached). A failed query returns
    /// `-inf` (fail closed: treated as contact) and is reported through `failed`.
    #[inline]
    pub(crate) fn exact(&self, snap: &mut Snapshot, p: usize, failed: &mut bool) -> f64 {
        if snap.exact_at[p] == snap.stamp {
            return snap.exact[p];
        }
        let d = self.pair_full(snap, p).map_or_else(
            |_| {
                *failed = true;
                f64::NEG_INFINITY
            },
            |pd| pd.dist,
        );
        snap.exact[p] = d;
        snap.exact_at[p] = snap.stamp;
        d
    }

    /// `f` on pair `p`'s two bodies, placed in `snap`.
    #[inline]
    fn on_placed<R>(
        &self,
        snap: &mut Snapshot,
        p: usize,
        f: impl FnOnce(&Body, &Placed, &Body, &Placed) -> R,
    ) -> R {
        let (i, j) = self.pairs[p];
        let (i, j) = (i as usize, j as usize);
        let pi = snap.placed(&self.bodies, i);
        let pj = snap.placed(&self.bodies, j);
        f(&self.bodies[i], &pi, &self.bodies[j], &pj)
    }

    /// Enclosing-capsule lower bound (raw, m) of pair `p` in `snap`.
    #[inline]
    pub(crate) fn capsule_bound(&self, snap: &mut Snapshot, p: usize) -> f64 {
        self.on_placed(snap, p, super::pair::capsule_bound)
    }

    /// Separating-axis lower bound (raw, m) of pair `p` in `snap` when both its bodies are
    /// boxes (see [`super::pair::box_bound`]).
    #[inline]
    pub(crate) fn box_bound(&self, snap: &mut Snapshot, p: usize) -> Option<f64> {
        self.on_placed(snap, p, super::pair::box_bound)
    }

    fn pair_full(
        &self,
        snap: &mut Snapshot,
        p: usize,
    ) -> std::result::Result<PairDistance, String> {
        self.on_placed(snap, p, |b1, p1, b2, p2| {
            pair_distance(b1, p1, b2, p2, f64::MAX / 4.0)?.ok_or_else(|| "no result".to_owned())
        })
    }

    /// Exact minimum over the enabled pairs of `snap` with a bounding-sphere broad phase (and
    /// a separating-axis bound for two boxes): pairs whose bound exceeds the best distance so
    /// far cost a few flops. Returns the signed distance (margin included) and the pair index.
    pub(crate) fn min_distance_snapshot(
        &self,
        snap: &mut Snapshot,
        hint: &mut Option<usize>,
        failed: &mut bool,
    ) -> (f64, Option<usize>) {
        let m2 = 2.0 * self.margin;
        let mut best = f64::INFINITY;
        let mut arg = None;
        if let Some(h) = *hint
            && h < self.pairs.len()
        {
            best = self.exact(snap, h, failed) - m2;
            arg = Some(h);
        }
        for p in 0..self.pairs.len() {
            let (i, j) = self.pairs[p];
            let (i, j) = (i as usize, j as usize);
            let reach = best + m2 + self.bodies[i].radius + self.bodies[j].radius;
            if reach.is_finite() {
                if reach < 0.0 {
                    continue;
                }
                if snap.center_dist2(i, j) > reach * reach {
                    continue;
                }
            }
            // two boxes: their separating-axis bound first (the exact query is GJK)
            if !self.pair_round[p]
                && let Some(s) = self.box_bound(snap, p)
                && s - m2 > best
            {
                continue;
            }
            let d = self.exact(snap, p, failed) - m2;
            // equal distances go to the lower pair index, whichever pair was tried first
            // (the hint): the closest pair does not depend on what the workspace saw before
            if d < best || (d == best && arg.is_some_and(|a| p < a)) {
                best = d;
                arg = Some(p);
            }
        }
        *hint = arg;
        (best, arg)
    }

    /// Signed minimum distance (m) at configuration `q`: negative = penetration depth.
    pub fn min_distance(&self, q: &[f64], ws: &mut Workspace) -> Result<f64> {
        self.closest(q, ws).map(|(d, _)| d)
    }

    /// The bodies placed at `q` in `ws.a`, and the minimum distance with its pair index.
    fn closest(&self, q: &[f64], ws: &mut Workspace) -> Result<(f64, Option<usize>)> {
        crate::error::check_finite("q", q, self.robot.dof())?;
        self.check_workspace(ws);
        self.place(q, &mut ws.a);
        let mut failed = false;
        let (d, arg) = self.min_distance_snapshot(&mut ws.a, &mut ws.hint, &mut failed);
        if failed {
            return Err(self.query_error(arg));
        }
        Ok((d, arg))
    }

    fn query_error(&self, arg: Option<usize>) -> CoreError {
        let (a, b) = arg
            .map(|p| {
                let (i, j) = self.pairs[p];
                (
                    self.bodies[i as usize].name.clone(),
                    self.bodies[j as usize].name.clone(),
                )
            })
            .unwrap_or_default();
        CoreError::Query {
            a,
            b,
            message: "parry query failed (unsupported shape pair)".into(),
        }
    }

    /// Minimum distance with the closest pair's names, witness points and normal.
    pub fn clearance(&self, q: &[f64], ws: &mut Workspace) -> Result<Clearance> {
        let (d, arg) = self.closest(q, ws)?;
        let Some(p) = arg else {
            return Ok(Clearance {
                distance: d,
                bodies: None,
                pair: None,
                witness: [[f64::NAN; 3]; 2],
                normal: [f64::NAN; 3],
            });
        };
        let pd = self
            .pair_full(&mut ws.a, p)
            .map_err(|_| self.query_error(Some(p)))?;
        let (i, j) = self.pairs[p];
        let (i, j) = (i as usize, j as usize);
        Ok(Clearance {
            distance: d,
            bodies: Some((i, j)),
            pair: Some((self.bodies[i].name.clone(), self.bodies[j].name.clone())),
            witness: [pd.p1.coords.into(), pd.p2.coords.into()],
            normal: pd.normal.into(),
        })
    }

    /// Signed distance (m, margin included) of every enabled pair at `q`, in [`Self::pairs`]
    /// order (no broad phase; for tests and diagnostics).
    pub fn pair_distances(&self, q: &[f64], ws: &mut Workspace) -> Result<Vec<f64>> {
        crate::error::check_finite("q", q, self.robot.dof())?;
        self.check_workspace(ws);
        self.place(q, &mut ws.a);
        let mut failed = false;
        let out = (0..self.pairs.len())
            .map(|p| self.exact(&mut ws.a, p, &mut failed) - 2.0 * self.margin)
            .collect();
        if failed {
            return Err(self.query_error(None));
        }
        Ok(out)
    }

    /// The closest enabled pairs at `q` with their witness points: every pair closer than
    /// `within` (m, margin included), nearest first, at most `max` of them.
    pub fn closest_pairs(
        &self,
        q: &[f64],
        within: f64,
        max: usize,
        ws: &mut Workspace,
    ) -> Result<Vec<PairWitness>> {
        crate::error::check_finite("q", q, self.robot.dof())?;
        self.check_workspace(ws);
        self.place(q, &mut ws.a);
        let m2 = 2.0 * self.margin;
        let mut out: Vec<PairWitness> = Vec::new();
        for p in 0..self.pairs.len() {
            let (i, j) = self.pairs[p];
            let (i, j) = (i as usize, j as usize);
            let reach = within + m2 + self.bodies[i].radius + self.bodies[j].radius;
            if ws.a.center_dist2(i, j) > reach * reach {
                continue;
            }
            let pd = self
                .pair_full(&mut ws.a, p)
                .map_err(|_| self.query_error(Some(p)))?;
            let d = pd.dist - m2;
            if d < within {
                out.push(PairWitness {
                    pair: p,
                    bodies: (i, j),
                    links: (self.bodies[i].link, self.bodies[j].link),
                    distance: d,
                    p1: pd.p1,
                    p2: pd.p2,
                    normal: pd.normal,
                });
            }
        }
        out.sort_by(|a, b| a.distance.total_cmp(&b.distance));
        out.truncate(max);
        Ok(out)
    }

    /// Witness-point detail of pair `p` at `q`: (signed distance incl. margin, point on the
    /// first body, point on the second, unit normal first -> second), world frame.
    pub fn pair_detail(&self, q: &[f64], p: usize, ws: &mut Workspace) -> Result<PairDetail> {
        crate::error::check_finite("q", q, self.robot.dof())?;
        self.check_workspace(ws);
        self.place(q, &mut ws.a);
        let pd = self
            .pair_full(&mut ws.a, p)
            .map_err(|_| self.query_error(Some(p)))?;
        Ok((pd.dist - 2.0 * self.margin, pd.p1, pd.p2, pd.normal))
    }
}
