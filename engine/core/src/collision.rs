//! Collision checking between a robot's links and scene obstacles (parry),
//! the closest link-obstacle pair, and distance-based velocity dampers.
//!
//! ## Model / Data
//!
//! A [`CollisionModel`] is built once from a [`RobotModel`]: one convex parry
//! shape per URDF `<collision>` geometry on the chain, each with its pose in
//! its link frame. A [`CollisionData`] workspace holds the per-cycle scratch
//! (GJK simplex, EPA buffers, every pair's result). [`check_collisions`] reads
//! the link poses of a [`KinematicsData`] after
//! [`forward_kinematics`](crate::robot::forward_kinematics) and does not
//! allocate (see its doc for EPA's buffers).
//!
//! ## Frames
//!
//! ```text
//! world_T_shape = world_T_base * base_T_link[k] * link_T_shape
//! link_T_shape  = link_T_geom                 box, sphere, capsule, mesh
//!               = link_T_geom * Rx(pi/2)      cylinder (URDF axis z, parry axis y)
//! ```
//!
//! Obstacles are given in the world frame (`world_T_obstacle`); a cylinder
//! obstacle has its axis along its frame's z, like URDF.
//!
//! ## Signed distance
//!
//! For a link shape `A` and an obstacle `B`,
//!
//! ```text
//! d(A, B) =  min |a - b|,  a in A, b in B               A, B disjoint
//!         = -min |t| such that A + t and B are disjoint  A, B overlapping
//! ```
//!
//! computed in closed form for two spheres, by exact point projection for a
//! sphere against a box, cylinder or capsule, and otherwise by GJK when
//! disjoint and EPA when overlapping; the unit normal `n` points from the
//! obstacle to the link:
//! `p_link - p_obstacle = d n`. A pair is *in collision* when `d <= 0`.
//!
//! ## Meshes: convex hulls
//!
//! A URDF collision mesh (STL binary or ASCII, OBJ, COLLADA `.dae` with its `<unit>`; read by mesh-loader) is loaded, scaled by the
//! URDF `scale` (per axis, in the geometry frame) and replaced by its **convex
//! hull** (parry `ConvexPolyhedron`). Hulls make every shape a support map, so
//! one GJK/EPA path serves every pair: distances are well defined inside as
//! well as outside (a triangle soup has no inside, hence no penetration
//! depth), the query walks no BVH and allocates nothing, and the distance is
//! conservative (a hull contains its mesh). The price is lost concavity (a
//! gripper's hull fills the space between its fingers); split such a link into
//! several collision meshes in the URDF.
//!
//! ## Velocity dampers
//!
//! [`velocity_dampers`] turns every pair closer than an influence distance
//! `d_i` into one linear inequality on the joint rates (Faverjon and
//! Tournassoud 1987; Kanoun et al. 2011):
//!
//! ```text
//! d_dot >= -xi (d - d_s) / (d_i - d_s)        for every pair with d < d_i
//! d_dot  = n^T J_p(q) qd                      n from obstacle to link, obstacle fixed
//! =>  (-n^T J_p) qd <= xi (d - d_s) / (d_i - d_s)          one row  a qd <= b
//! ```
//!
//! with `d_s` the security distance the pair never crosses and `J_p` the linear
//! Jacobian of the link's closest point `p` (see [`point_jacobian`]). With
//! the normal taken the other way (link to obstacle) the same row reads
//! `n^T J_p qd <= b`. Where the distance has a kink (a flat face resting on
//! a flat face) the row uses the reported point: a one-sided rate.

use crate::robot::{ChainJoint, GeometryRole, JointKind, KinematicsData, RobotModel, Shape};
use nalgebra::{DMatrix, DVector, Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::query::epa::EPA;
use parry3d_f64::query::gjk::{self, CSOPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::query::{PointQuery, Ray, RayCast};
use parry3d_f64::shape::{Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, SupportMap};
use std::path::{Path, PathBuf};

/// Errors of collision model building and of the collision queries.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CollisionError {
    /// A collision mesh that was not found when the URDF was loaded.
    #[error("link '{link}': collision mesh '{}' was not found", path.display())]
    MissingMesh {
        /// The link the mesh belongs to.
        link: String,
        /// The resolved path that does not exist.
        path: PathBuf,
    },
    /// A collision mesh file that cannot be read or parsed.
    #[error("link '{link}': cannot read collision mesh '{}': {why}", path.display())]
    MeshIo {
        /// The link the mesh belongs to.
        link: String,
        /// The mesh file.
        path: PathBuf,
        /// The loader's message.
        why: String,
    },
    /// A collision mesh whose extension is not `stl`, `obj` or `dae`.
    #[error("link '{link}': collision mesh '{}' has format '{format}'; STL, OBJ and COLLADA (.dae) are supported", path.display())]
    UnsupportedMesh {
        /// The link the mesh belongs to.
        link: String,
        /// The mesh file.
        path: PathBuf,
        /// The file's extension, lower case.
        format: String,
    },
    /// A collision mesh with no volume: a zero or non-finite scale factor, a
    /// non-finite vertex, fewer than 4 vertices, or vertices that are
    /// coincident, collinear or coplanar.
    #[error("link '{link}': collision mesh '{}' is degenerate: {why}", path.display())]
    DegenerateMesh {
        /// The link the mesh belongs to.
        link: String,
        /// The mesh file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// A negative or non-finite dimension of a link shape or an obstacle, or
    /// a bounding box with no points, a non-finite point or a bad padding.
    #[error("invalid {what} '{name}': {why}")]
    InvalidShape {
        /// The kind of shape (`"box"`, `"obstacle"`, `"bounding box"`, ...).
        what: &'static str,
        /// The link or obstacle name.
        name: String,
        /// What is wrong.
        why: String,
    },
    /// A link name given to [`CollisionModel::for_links`] that is not a chain link.
    #[error("unknown link '{name}'; the chain's links are: {}", known.join(", "))]
    UnknownLink {
        /// The name given.
        name: String,
        /// The chain's links, root first.
        known: Vec<String>,
    },
    /// A kinematics workspace or a matrix whose size does not fit the model.
    #[error("size mismatch: {what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// The argument or workspace part.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The size the model needs.
        expected: usize,
    },
    /// More obstacles than a [`CollisionData`] was built for, or more damper
    /// rows than the output matrices hold.
    #[error("{what}: {got} needed, the workspace holds {capacity}")]
    Capacity {
        /// What ran out (`"obstacles"`, `"damper rows"`).
        what: &'static str,
        /// How many were needed.
        got: usize,
        /// How many there is room for.
        capacity: usize,
    },
    /// A [`DamperSettings`] value out of range (see [`DamperSettings::validate`]
    /// and [`DamperSettings::validate_for`]).
    #[error("invalid damper setting {what} = {value}: {why}")]
    InvalidSetting {
        /// The setting's name.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        why: &'static str,
    },
    /// GJK/EPA failed to converge on a link-obstacle pair.
    #[error("distance query between shape {shape} (link '{link}') and obstacle {obstacle} did not converge")]
    NoConvergence {
        /// The link shape's index in [`CollisionModel::shapes`].
        shape: usize,
        /// Its link.
        link: String,
        /// The obstacle's index in the obstacles given.
        obstacle: usize,
    },
}

/// A convex collision shape in its own (parry) frame. Cylinders run along
/// the frame's y axis here (parry's convention); [`LinkShape::link_T_shape`]
/// and the obstacle constructors fold in the turn from URDF's z.
#[derive(Debug, Clone)]
pub enum ConvexShape {
    /// A sphere (URDF `<sphere>`, or an obstacle's).
    Ball(Ball),
    /// A box, by its half side lengths.
    Cuboid(Cuboid),
    /// A cylinder along the shape frame's y axis.
    Cylinder(Cylinder),
    /// A capsule along the shape frame's z axis (as URDF).
    Capsule(Capsule),
    /// The convex hull of a scaled mesh (see the module doc).
    Hull(ConvexPolyhedron),
}

impl ConvexShape {
    fn support_map(&self) -> &dyn SupportMap {
        match self {
            ConvexShape::Ball(s) => s,
            ConvexShape::Cuboid(s) => s,
            ConvexShape::Cylinder(s) => s,
            ConvexShape::Capsule(s) => s,
            ConvexShape::Hull(s) => s,
        }
    }

    fn ray_cast(&self) -> &dyn RayCast {
        match self {
            ConvexShape::Ball(s) => s,
            ConvexShape::Cuboid(s) => s,
            ConvexShape::Cylinder(s) => s,
            ConvexShape::Capsule(s) => s,
            ConvexShape::Hull(s) => s,
        }
    }

    /// The box that holds the shape in its own frame (a cheap first test
    /// for rays: [`LocalBox::entry`]).
    pub fn local_box(&self) -> LocalBox {
        let aabb = match self {
            ConvexShape::Ball(s) => s.local_aabb(),
            ConvexShape::Cuboid(s) => s.local_aabb(),
            ConvexShape::Cylinder(s) => {
                let half = Vector3::new(s.radius, s.half_height, s.radius);
                Aabb::new(Point3::from(-half), Point3::from(half))
            }
            ConvexShape::Capsule(s) => s.local_aabb(),
            ConvexShape::Hull(s) => s.local_aabb(),
        };
        LocalBox { aabb }
    }

    /// The first point where the ray `origin + t dir` (`dir` a unit
    /// vector, `0 <= t <= max`, the shape's own frame) meets the solid
    /// shape: its distance `t` and the surface's outward unit normal there.
    /// An origin inside the shape hits at `t = 0` (the normal then is
    /// zero). Cylinders and boxes by their closed forms ([`cylinder_hit`]:
    /// parry casts cylinders by GJK, which made the occluders of the
    /// Panda's pick and place on images, cylinders mostly, 85 % of the run;
    /// [`box_hit`]: parry's box normal clips a line, a fifth of a cycle
    /// with a wall behind the dots), the rest by parry.
    pub fn first_local_hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
        match self {
            ConvexShape::Cylinder(c) => return cylinder_hit(c.radius, c.half_height, origin, dir, max),
            ConvexShape::Cuboid(c) => return box_hit(&c.half_extents, origin, dir, max),
            _ => {}
        }
        let ray = Ray::new(*origin, *dir);
        self.ray_cast().cast_local_ray_and_get_normal(&ray, max, true).map(|hit| (hit.time_of_impact, hit.normal))
    }

    /// The radius of a ball about the shape's origin that holds it: a cheap
    /// first test for rays and distances.
    fn bounding_radius(&self) -> f64 {
        match self {
            ConvexShape::Ball(b) => b.radius,
            ConvexShape::Cuboid(c) => c.half_extents.norm(),
            ConvexShape::Cylinder(c) => c.half_height.hypot(c.radius),
            ConvexShape::Capsule(c) => c.half_height() + c.radius,
            ConvexShape::Hull(h) => h.points().iter().map(|p| p.coords.norm()).fold(0.0, f64::max),
        }
    }

    /// A box of full side lengths `size` centred on its frame's origin.
    ///
    /// # Errors
    /// [`CollisionError::InvalidShape`] for a side not finite and `> 0`.
    pub fn cuboid(name: &str, size: &Vector3<f64>) -> Result<Self, CollisionError> {
        if !size.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(CollisionError::InvalidShape {
                what: "box",
                name: name.to_string(),
                why: format!("sides [{} {} {}] must be finite and > 0", size.x, size.y, size.z),
            });
        }
        Ok(ConvexShape::Cuboid(Cuboid::new(size / 2.0)))
    }

    /// The convex hull of `points` (in the shape's frame).
    ///
    /// # Errors
    /// [`CollisionError::InvalidShape`] for fewer than 4 points, a
    /// non-finite one, or points with no volume (coincident, collinear,
    /// coplanar).
    pub fn hull(name: &str, points: &[Point3<f64>]) -> Result<Self, CollisionError> {
        let bad = |why: String| CollisionError::InvalidShape { what: "convex hull", name: name.to_string(), why };
        if points.len() < 4 {
            return Err(bad(format!("{} points, a solid needs at least 4", points.len())));
        }
        if let Some(p) = points.iter().find(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(bad(format!("non-finite point {p}")));
        }
        if let Some(why) = flat(points) {
            return Err(bad(why));
        }
        ConvexPolyhedron::from_convex_hull(points)
            .map(ConvexShape::Hull)
            .ok_or_else(|| bad(format!("the convex hull of its {} points has no volume", points.len())))
    }

    fn ball_radius(&self) -> Option<f64> {
        match self {
            ConvexShape::Ball(b) => Some(b.radius),
            _ => None,
        }
    }
}

/// The first hit of the ray `o + t d` (`0 <= t <= max`) on the solid
/// cylinder `x^2 + z^2 <= r^2, |y| <= h` (parry's axis), and the outward
/// normal there:
///
/// ```text
/// side:  (o_x + t d_x)^2 + (o_z + t d_z)^2 = r^2, the smaller root, |o_y + t d_y| <= h
///        n = (x, 0, z) / r
/// caps:  t = (+-h - o_y) / d_y on the cap facing o, inside the disc;  n = (0, +-1, 0)
/// ```
///
/// An origin inside hits at `t = 0` with a zero normal, as parry's solid
/// casts do.
pub fn cylinder_hit(r: f64, h: f64, o: &Point3<f64>, d: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
    let radial = o.x * o.x + o.z * o.z - r * r;
    if radial <= 0.0 && o.y.abs() <= h {
        return Some((0.0, Vector3::zeros()));
    }
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut take = |t: f64, n: Vector3<f64>| {
        if (0.0..=max).contains(&t) && best.is_none_or(|(b, _)| t < b) {
            best = Some((t, n));
        }
    };
    let a = d.x * d.x + d.z * d.z;
    if a > 0.0 && radial > 0.0 {
        let b = o.x * d.x + o.z * d.z;
        let disc = b * b - a * radial;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let p = o + d * t;
            if p.y.abs() <= h {
                take(t, Vector3::new(p.x / r, 0.0, p.z / r));
            }
        }
    }
    if d.y != 0.0 && o.y.abs() > h {
        let cap = h * o.y.signum();
        let t = (cap - o.y) / d.y;
        let p = o + d * t;
        if p.x * p.x + p.z * p.z <= r * r {
            take(t, Vector3::new(0.0, o.y.signum(), 0.0));
        }
    }
    best
}

/// The first hit of the ray `o + t d` (`0 <= t <= max`) on the solid box
/// `|p_i| <= half_i`, and the outward normal of the face it enters by
/// (slabs: the ray is inside all three between the latest entry and the
/// earliest exit):
///
/// ```text
/// per axis i:  t = (-+half_i - o_i) / d_i      entry = max_i near_i,  exit = min_i far_i
/// hit if entry <= exit;  n = -sign(d_i) e_i    for the axis of the latest entry
/// ```
///
/// An origin inside hits at `t = 0` with a zero normal, as parry's solid
/// casts do.
pub fn box_hit(half: &Vector3<f64>, o: &Point3<f64>, d: &Vector3<f64>, max: f64) -> Option<(f64, Vector3<f64>)> {
    let (mut entry, mut exit, mut axis) = (0.0f64, max, None);
    for i in 0..3 {
        if d[i] == 0.0 {
            if o[i].abs() > half[i] {
                return None;
            }
            continue;
        }
        let (a, b) = ((-half[i] - o[i]) / d[i], (half[i] - o[i]) / d[i]);
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        if near > entry {
            entry = near;
            axis = Some(i);
        }
        exit = exit.min(far);
        if entry > exit {
            return None;
        }
    }
    let mut n = Vector3::zeros();
    if let Some(i) = axis {
        n[i] = -d[i].signum();
    }
    Some((entry, n))
}

/// The axis-aligned box holding a [`ConvexShape`] in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalBox {
    aabb: Aabb,
}

impl LocalBox {
    /// Its eight corners, shape frame.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let (lo, hi) = (self.aabb.mins, self.aabb.maxs);
        std::array::from_fn(|i| {
            let pick = |bit: usize, axis: usize| if i & bit == 0 { lo[axis] } else { hi[axis] };
            Point3::new(pick(1, 0), pick(2, 1), pick(4, 2))
        })
    }

    /// Where the ray `origin + t dir` (shape frame) enters the box, if it
    /// does for some `0 <= t <= max` (0 from inside): no hit on the shape
    /// is nearer.
    pub fn entry(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max: f64) -> Option<f64> {
        self.aabb.cast_local_ray(&Ray::new(*origin, *dir), max, true)
    }
}

/// One collision geometry of a chain link.
#[derive(Debug, Clone)]
pub struct LinkShape {
    /// The URDF link name.
    pub link: String,
    /// Index into [`RobotModel::links`] (and `KinematicsData::base_T_link`).
    pub chain_link: usize,
    /// The URDF `<collision><origin>`: the geometry frame in the link frame.
    pub link_T_geom: Isometry3<f64>,
    /// The parry shape's frame in the link frame (`link_T_geom`, turned by
    /// `Rx(pi/2)` for cylinders).
    pub link_T_shape: Isometry3<f64>,
    /// The convex shape, in the `link_T_shape` frame.
    pub shape: ConvexShape,
    /// A ball about the shape frame's origin of this radius holds the shape.
    pub bounding_radius: f64,
    /// `Some(name)` for a shape attached to the link, not from the URDF: a
    /// gripper's finger, a held object ([`CollisionModel::attach`]).
    pub attached: Option<String>,
    /// Penetration (m) this shape may have into an obstacle before the pair
    /// counts as a collision: 0 for the URDF's links (`d <= 0` collides), a
    /// little for a held part that rests on, or slides along, a surface.
    pub tolerance: f64,
}

impl LinkShape {
    /// A name for reports: "link 'wrist_3_link'", or the attached shape's own
    /// ("left finger", "held 'part'").
    pub fn describe(&self) -> String {
        match &self.attached {
            Some(name) => name.clone(),
            None => format!("link '{}'", self.link),
        }
    }
}

/// A convex shape to attach rigidly to a chain link ([`CollisionModel::attach`]).
#[derive(Debug, Clone)]
pub struct Attachment {
    /// Its name in reports ("left finger", "held 'part'").
    pub name: String,
    /// The shape's frame in the link's frame.
    pub link_T_shape: Isometry3<f64>,
    /// The shape, in its frame (a box from [`ConvexShape::cuboid`], a hull
    /// from [`ConvexShape::hull`]).
    pub shape: ConvexShape,
    /// See [`LinkShape::tolerance`].
    pub tolerance: f64,
}

/// The convex collision shapes of a robot's chain links (see the module doc).
/// Built once; the queries only read it.
#[derive(Debug, Clone)]
pub struct CollisionModel {
    shapes: Vec<LinkShape>,
    n_links: usize,
    dof: usize,
}

/// `Rx(pi/2)`: maps parry's cylinder axis (y) onto URDF's (z).
fn z_from_y() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
}

impl CollisionModel {
    /// Shapes for every `<collision>` geometry of every chain link, in URDF
    /// order. Links off the chain (a Panda's fingers when the tip is
    /// `panda_hand_tcp`) have no pose in [`KinematicsData`] and are skipped.
    ///
    /// # Errors
    /// [`CollisionError::MissingMesh`] (naming the file) for a collision mesh
    /// that was not found when the URDF was loaded, the other mesh errors for
    /// a file that cannot be read, is not STL, OBJ or COLLADA or has no volume, and
    /// [`CollisionError::InvalidShape`] for a negative or non-finite dimension.
    ///
    /// # Example
    /// ```
    /// use vgrasp_core::collision::CollisionModel;
    /// use vgrasp_core::robot::RobotModel;
    /// let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robots/ur5e.urdf");
    /// let arm = RobotModel::from_urdf_file(dir, "tool0").unwrap();
    /// let model = CollisionModel::new(&arm).unwrap();
    /// assert_eq!(model.shapes().len(), 9);
    /// ```
    pub fn new(robot: &RobotModel) -> Result<Self, CollisionError> {
        Self::build(robot, |_| true)
    }

    /// Shapes for the collision geometries of the named chain links only: a
    /// gripper (`&["panda_hand"]`) to check against the object to grasp, or
    /// an arm without its base link that stands on the table. A missing mesh
    /// on a link not named is no error.
    ///
    /// # Errors
    /// [`CollisionError::UnknownLink`] if a name is not a chain link, and the
    /// errors of [`Self::new`] for the named links.
    pub fn for_links(robot: &RobotModel, links: &[&str]) -> Result<Self, CollisionError> {
        if let Some(bad) = links.iter().find(|l| !robot.links().iter().any(|c| c == *l)) {
            return Err(CollisionError::UnknownLink { name: bad.to_string(), known: robot.links().to_vec() });
        }
        Self::build(robot, |name| links.contains(&name))
    }

    fn build(robot: &RobotModel, keep: impl Fn(&str) -> bool) -> Result<Self, CollisionError> {
        let mut shapes = Vec::new();
        for g in robot.geometry() {
            let Some(chain_link) = g.chain_link else { continue };
            if g.role != GeometryRole::Collision || !keep(&g.link) {
                continue;
            }
            let (shape, link_T_shape) = match &g.shape {
                Shape::Box { size } => {
                    check_dims("box", &g.link, size.as_slice())?;
                    (ConvexShape::Cuboid(Cuboid::new(size / 2.0)), g.link_T_geom)
                }
                Shape::Sphere { radius } => {
                    check_dims("sphere", &g.link, &[*radius])?;
                    (ConvexShape::Ball(Ball::new(*radius)), g.link_T_geom)
                }
                Shape::Cylinder { radius, length } => {
                    check_dims("cylinder", &g.link, &[*radius, *length])?;
                    (ConvexShape::Cylinder(Cylinder::new(length / 2.0, *radius)), g.link_T_geom * z_from_y())
                }
                Shape::Capsule { radius, length } => {
                    check_dims("capsule", &g.link, &[*radius, *length])?;
                    (ConvexShape::Capsule(Capsule::new_z(length / 2.0, *radius)), g.link_T_geom)
                }
                Shape::Mesh { path, scale, found, .. } => {
                    if !found {
                        return Err(CollisionError::MissingMesh { link: g.link.clone(), path: path.clone() });
                    }
                    (ConvexShape::Hull(load_mesh_hull(&g.link, path, scale)?), g.link_T_geom)
                }
            };
            shapes.push(LinkShape {
                link: g.link.clone(),
                chain_link,
                link_T_geom: g.link_T_geom,
                link_T_shape,
                bounding_radius: shape.bounding_radius(),
                shape,
                attached: None,
                tolerance: 0.0,
            });
        }
        Ok(CollisionModel { shapes, n_links: robot.links().len(), dof: robot.dof() })
    }

    /// [`Self::new`] with `hand` attached to the tip link (the chain's
    /// last): a gripper's solids and what it holds.
    ///
    /// # Errors
    /// Those of [`Self::new`] and [`Self::attach`].
    pub fn with_hand(robot: &RobotModel, hand: &[Attachment]) -> Result<Self, CollisionError> {
        let mut model = Self::new(robot)?;
        let tip = robot.links().len().saturating_sub(1);
        for a in hand {
            model.attach(robot, tip, a.clone())?;
        }
        Ok(model)
    }

    /// Attaches `shape` rigidly to chain link `chain_link` (index into
    /// [`RobotModel::links`]; the tip is the last): from then on the queries
    /// check it like the link's own geometry, and name it by its own name.
    ///
    /// # Errors
    /// [`CollisionError::UnknownLink`] for an index off the chain,
    /// [`CollisionError::InvalidShape`] for a negative or non-finite
    /// tolerance.
    pub fn attach(&mut self, robot: &RobotModel, chain_link: usize, a: Attachment) -> Result<(), CollisionError> {
        let Some(link) = robot.links().get(chain_link) else {
            return Err(CollisionError::UnknownLink { name: format!("#{chain_link}"), known: robot.links().to_vec() });
        };
        if !(a.tolerance.is_finite() && a.tolerance >= 0.0) {
            return Err(CollisionError::InvalidShape {
                what: "attached shape",
                name: a.name,
                why: format!("tolerance {} must be finite and >= 0", a.tolerance),
            });
        }
        self.shapes.push(LinkShape {
            link: link.clone(),
            chain_link,
            link_T_geom: a.link_T_shape,
            link_T_shape: a.link_T_shape,
            bounding_radius: a.shape.bounding_radius(),
            shape: a.shape,
            attached: Some(a.name),
            tolerance: a.tolerance,
        });
        Ok(())
    }

    /// The link shapes, in URDF order (root side first).
    pub fn shapes(&self) -> &[LinkShape] {
        &self.shapes
    }
}

fn check_dims(what: &'static str, name: &str, dims: &[f64]) -> Result<(), CollisionError> {
    match dims.iter().find(|d| !d.is_finite() || **d < 0.0) {
        Some(d) => Err(CollisionError::InvalidShape {
            what,
            name: name.to_string(),
            why: format!("dimension {d} must be finite and >= 0"),
        }),
        None => Ok(()),
    }
}

/// Reads an STL (binary or ASCII) or OBJ file, scales every vertex by
/// `scale` (per axis) and returns the convex hull.
fn load_mesh_hull(link: &str, path: &Path, scale: &Vector3<f64>) -> Result<ConvexPolyhedron, CollisionError> {
    let io = |why: String| CollisionError::MeshIo { link: link.to_string(), path: path.to_path_buf(), why };
    let degenerate =
        |why: String| CollisionError::DegenerateMesh { link: link.to_string(), path: path.to_path_buf(), why };
    if !scale.iter().all(|s| s.is_finite() && *s != 0.0) {
        return Err(degenerate(format!("scale [{} {} {}] has a zero or non-finite factor", scale.x, scale.y, scale.z)));
    }
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let mut points: Vec<Point3<f64>> = Vec::new();
    if !matches!(ext.as_str(), "stl" | "obj" | "dae") {
        return Err(CollisionError::UnsupportedMesh { link: link.to_string(), path: path.to_path_buf(), format: ext });
    }
    // STL (binary or ASCII), Wavefront OBJ and COLLADA (its <unit> applied)
    // through mesh-loader.
    let scene = mesh_loader::Loader::default().load(path).map_err(|e| io(e.to_string()))?;
    for mesh in &scene.meshes {
        points.extend(mesh.vertices.iter().map(|v| Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)));
    }
    if let Some(p) = points.iter().find(|p| !p.coords.iter().all(|c| c.is_finite())) {
        return Err(degenerate(format!("non-finite vertex {p}")));
    }
    if points.len() < 4 {
        return Err(degenerate(format!("{} vertices, a solid needs at least 4", points.len())));
    }
    for p in &mut points {
        p.coords.component_mul_assign(scale);
    }
    if let Some(why) = flat(&points) {
        return Err(degenerate(why));
    }
    ConvexPolyhedron::from_convex_hull(&points)
        .ok_or_else(|| degenerate(format!("the convex hull of its {} vertices has no volume", points.len())))
}

/// Why `points` span no volume (coincident, collinear or coplanar, to 1e-9
/// of their size), if they do not: parry's hull is not asked to find out.
fn flat(points: &[Point3<f64>]) -> Option<String> {
    let p0 = points[0];
    let far = |f: &dyn Fn(&Point3<f64>) -> f64| points.iter().copied().max_by(|a, b| f(a).total_cmp(&f(b)));
    let p1 = far(&|p| (p - p0).norm())?;
    let size = (p1 - p0).norm();
    if !(size > 0.0) {
        return Some("all vertices coincide".into());
    }
    let axis = (p1 - p0) / size;
    let off_line = |p: &Point3<f64>| (p - p0).cross(&axis).norm();
    let p2 = far(&off_line)?;
    if !(off_line(&p2) > 1e-9 * size) {
        return Some("the vertices are collinear: no volume".into());
    }
    let normal = (p1 - p0).cross(&(p2 - p0)).normalize();
    let off_plane = points.iter().map(|p| (p - p0).dot(&normal).abs()).fold(0.0, f64::max);
    if !(off_plane > 1e-9 * size) {
        return Some("the vertices are coplanar: no volume".into());
    }
    None
}

/// A scene obstacle's geometry, centred on its frame's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObstacleShape {
    /// **Full** side lengths along x, y, z (as URDF's `<box size>`).
    Box {
        /// Side lengths `[x, y, z]`, m.
        size: Vector3<f64>,
    },
    /// A ball.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// Axis along the obstacle frame's z (as URDF), `length` the full length.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Full length along z, m.
        length: f64,
    },
}

/// A fixed obstacle in the world (a table, a wall, the object to grasp).
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// A name for messages and reports.
    pub name: String,
    /// The obstacle frame in the world; the shape is centred on its origin.
    pub world_T_obstacle: Isometry3<f64>,
    /// The geometry, in the obstacle frame.
    pub shape: ObstacleShape,
}

impl Obstacle {
    /// An obstacle of `shape` at `world_T_obstacle` (dimensions are checked by the queries).
    pub fn new(name: impl Into<String>, world_T_obstacle: Isometry3<f64>, shape: ObstacleShape) -> Self {
        Obstacle { name: name.into(), world_T_obstacle, shape }
    }

    /// The axis-aligned bounding box, in the object frame, of `points_obj`
    /// (an object's model points), grown by `padding` on every side:
    ///
    /// ```text
    /// size = max - min + 2 padding,   world_T_obstacle = world_T_obj * Trans((min + max) / 2)
    /// ```
    ///
    /// # Errors
    /// [`CollisionError::InvalidShape`] with no points, a non-finite point or
    /// a negative or non-finite padding.
    pub fn bounding_box(
        name: impl Into<String>,
        world_T_obj: &Isometry3<f64>,
        points_obj: &[Point3<f64>],
        padding: f64,
    ) -> Result<Self, CollisionError> {
        let name = name.into();
        let invalid = |why: String| CollisionError::InvalidShape { what: "bounding box", name: name.clone(), why };
        if points_obj.is_empty() {
            return Err(invalid("no points".to_string()));
        }
        if !padding.is_finite() || padding < 0.0 {
            return Err(invalid(format!("padding {padding} must be finite and >= 0")));
        }
        if let Some(p) = points_obj.iter().find(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(invalid(format!("non-finite point {p}")));
        }
        let (mut lo, mut hi) = (points_obj[0].coords, points_obj[0].coords);
        for p in points_obj {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let centre = nalgebra::Translation3::from((lo + hi) / 2.0);
        let size = hi - lo + Vector3::repeat(2.0 * padding);
        Ok(Obstacle { world_T_obstacle: world_T_obj * centre, shape: ObstacleShape::Box { size }, name })
    }

    /// The convex shape and its frame in the world (a cylinder's frame turned
    /// so that its axis is parry's y); validates dimensions.
    ///
    /// # Errors
    /// [`CollisionError::InvalidShape`] for a negative or non-finite
    /// dimension.
    pub fn convex(&self) -> Result<(ConvexShape, Isometry3<f64>), CollisionError> {
        self.parry()
    }

    fn parry(&self) -> Result<(ConvexShape, Isometry3<f64>), CollisionError> {
        let name = || self.name.clone();
        let check = |dims: &[f64]| {
            if dims.iter().all(|d| d.is_finite() && *d >= 0.0) {
                Ok(())
            } else {
                Err(CollisionError::InvalidShape {
                    what: "obstacle",
                    name: name(),
                    why: "dimensions must be finite and >= 0".to_string(),
                })
            }
        };
        Ok(match self.shape {
            ObstacleShape::Box { size } => {
                check(size.as_slice())?;
                (ConvexShape::Cuboid(Cuboid::new(size / 2.0)), self.world_T_obstacle)
            }
            ObstacleShape::Sphere { radius } => {
                check(&[radius])?;
                (ConvexShape::Ball(Ball::new(radius)), self.world_T_obstacle)
            }
            ObstacleShape::Cylinder { radius, length } => {
                check(&[radius, length])?;
                (ConvexShape::Cylinder(Cylinder::new(length / 2.0, radius)), self.world_T_obstacle * z_from_y())
            }
        })
    }
}

/// Every link shape's pose in the world, `world_T_base base_T_link
/// link_T_shape`, into `out` (one per [`CollisionModel::shapes`]), from
/// kinematics after [`forward_kinematics`](crate::robot::forward_kinematics):
/// once per cycle, for every line of sight of that cycle. No allocation once
/// `out` has the room.
pub fn place_shapes(
    model: &CollisionModel,
    kin: &KinematicsData,
    world_T_base: &Isometry3<f64>,
    out: &mut Vec<Isometry3<f64>>,
) -> Result<(), CollisionError> {
    if kin.base_T_link.len() != model.n_links {
        return Err(CollisionError::SizeMismatch {
            what: "kinematics link poses",
            got: kin.base_T_link.len(),
            expected: model.n_links,
        });
    }
    out.clear();
    out.extend(model.shapes.iter().map(|ls| world_T_base * kin.base_T_link[ls.chain_link] * ls.link_T_shape));
    Ok(())
}

/// What blocks a line of sight ([`line_of_sight_blocker`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Occluder {
    /// The obstacle of that index.
    Obstacle(usize),
    /// The arm's chain link of that index.
    Link(usize),
}

/// What blocks the line of sight from `from` (a camera centre) to `to` (a
/// marker), both in the world frame: the first obstacle, then the first link
/// shape of `arm` (its collision model and the shapes' world poses from
/// [`place_shapes`]), whose segment `from -> to`, stopped `clearance` metres
/// short of `to`, enters the shape (parry ray casts, solid shapes). Links
/// with `skip(chain_link)` are ignored (the hand that carries the markers).
///
/// No allocation.
pub fn line_of_sight_blocker(
    arm: Option<(&CollisionModel, &[Isometry3<f64>])>,
    obstacles: &[Obstacle],
    from: &Point3<f64>,
    to: &Point3<f64>,
    clearance: f64,
    skip: impl Fn(usize) -> bool,
) -> Result<Option<Occluder>, CollisionError> {
    let d = to - from;
    let length = d.norm();
    if !(length > clearance) {
        return Ok(None);
    }
    let ray = Ray::new(*from, d / length);
    let reach = length - clearance;
    for (i, o) in obstacles.iter().enumerate() {
        let (shape, world_T_obs) = o.parry()?;
        if shape.ray_cast().cast_ray(&world_T_obs, &ray, reach, true).is_some() {
            return Ok(Some(Occluder::Obstacle(i)));
        }
    }
    if let Some((model, world_T_shapes)) = arm {
        if world_T_shapes.len() != model.shapes.len() {
            return Err(CollisionError::SizeMismatch {
                what: "link shape poses",
                got: world_T_shapes.len(),
                expected: model.shapes.len(),
            });
        }
        for (ls, world_T_shape) in model.shapes.iter().zip(world_T_shapes).filter(|(ls, _)| !skip(ls.chain_link)) {
            // The segment misses the shape's bounding ball: no cast needed.
            let c = world_T_shape.translation.vector - from.coords;
            let along = c.dot(&ray.dir).clamp(0.0, reach);
            if (c - ray.dir * along).norm() > ls.bounding_radius {
                continue;
            }
            if ls.shape.ray_cast().cast_ray(world_T_shape, &ray, reach, true).is_some() {
                return Ok(Some(Occluder::Link(ls.chain_link)));
            }
        }
    }
    Ok(None)
}

/// The signed distance of one link shape to one obstacle (module doc), world
/// coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairDistance {
    /// Index into [`CollisionModel::shapes`].
    pub shape: usize,
    /// Index into [`RobotModel::links`] of that shape's link.
    pub chain_link: usize,
    /// Index into the obstacle slice of the query.
    pub obstacle: usize,
    /// Signed distance `d` (m): clearance if `> 0`, minus the penetration
    /// depth if `<= 0`.
    pub distance: f64,
    /// The link shape's closest (deepest) point, world frame.
    pub point_on_link: Point3<f64>,
    /// The obstacle's closest (deepest) point, world frame.
    pub point_on_obstacle: Point3<f64>,
    /// Unit normal from the obstacle to the link, world frame.
    pub normal: Unit<Vector3<f64>>,
}

/// The outcome of one [`check_collisions`] call.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CollisionReport {
    /// The first pair with `d <= -tolerance` (the shape's
    /// [`LinkShape::tolerance`], 0 for links), shapes in model order then
    /// obstacles in slice order; `None` if nothing touches.
    pub first_collision: Option<PairDistance>,
    /// The pair of smallest signed distance; `None` with no shape or no
    /// obstacle.
    pub closest: Option<PairDistance>,
}

/// Per-cycle scratch of the collision queries for one [`CollisionModel`]:
/// the GJK simplex, EPA's buffers and the result of every pair of the last
/// [`check_collisions`] call.
pub struct CollisionData {
    pairs: Vec<PairDistance>,
    max_obstacles: usize,
    simplex: VoronoiSimplex,
    epa: EPA,
}

impl CollisionData {
    /// A workspace for `model` against up to `max_obstacles` obstacles.
    pub fn new(model: &CollisionModel, max_obstacles: usize) -> Self {
        CollisionData {
            pairs: Vec::with_capacity(model.shapes.len() * max_obstacles),
            max_obstacles,
            simplex: VoronoiSimplex::new(),
            epa: warmed_up_epa(),
        }
    }

    /// Every (shape, obstacle) pair of the last [`check_collisions`] call,
    /// shape-major (`pairs[s * n_obstacles + o]`).
    pub fn pairs(&self) -> &[PairDistance] {
        &self.pairs
    }
}

/// An EPA whose buffers have grown on deep overlaps of curved shapes, which
/// run it to its iteration cap: later penetration queries then (nearly
/// always) fit in the buffers it has.
fn warmed_up_epa() -> EPA {
    let mut epa = EPA::new();
    let mut simplex = VoronoiSimplex::new();
    let ball = Ball::new(1.0);
    let cyl = Cylinder::new(1.0, 0.5);
    let caps = Capsule::new_z(0.7, 0.4);
    let turned = Isometry3::new(Vector3::new(0.3, 0.2, -0.1), Vector3::new(0.4, -0.9, 0.3));
    let pairs: [(&dyn SupportMap, &dyn SupportMap); 4] = [(&ball, &ball), (&cyl, &cyl), (&caps, &cyl), (&ball, &cyl)];
    for (g1, g2) in pairs {
        for pos12 in [turned, turned.inverse(), Isometry3::translation(0.01, -0.02, 0.03)] {
            let dir = Unit::try_new(pos12.translation.vector, 1e-12).unwrap_or(Vector3::x_axis());
            simplex.reset(CSOPoint::from_shapes(&pos12, g1, g2, &dir));
            if gjk::closest_points(&pos12, g1, g2, f64::INFINITY, true, &mut simplex) == GJKResult::Intersection {
                let _ = epa.closest_points(&pos12, g1, g2, &simplex);
            }
        }
    }
    epa
}

/// Checks every link shape against every obstacle: the signed distance of
/// each pair (module doc) into `data.pairs()`, and a report with the first
/// colliding pair and the closest pair.
///
/// Prerequisite: [`forward_kinematics`](crate::robot::forward_kinematics) on
/// `kin` for the robot `model` was built from. `world_T_base` places the
/// robot's base (root link) in the world.
///
/// No allocation in practice: EPA (the penetration depth of overlapping
/// non-sphere pairs) works in buffers that [`CollisionData::new`] grows up
/// front on deep curved overlaps; a query needing a larger polytope than
/// those would grow them once more (parry exposes no reserve).
///
/// # Errors
/// [`CollisionError::SizeMismatch`] if `kin` does not fit the model,
/// [`CollisionError::Capacity`] for more obstacles than `data` was built for,
/// [`CollisionError::InvalidShape`] for an obstacle with a negative or
/// non-finite dimension, [`CollisionError::NoConvergence`] if GJK fails.
pub fn check_collisions(
    model: &CollisionModel,
    kin: &KinematicsData,
    world_T_base: &Isometry3<f64>,
    obstacles: &[Obstacle],
    data: &mut CollisionData,
) -> Result<CollisionReport, CollisionError> {
    if kin.base_T_link.len() != model.n_links {
        return Err(CollisionError::SizeMismatch {
            what: "kinematics link poses",
            got: kin.base_T_link.len(),
            expected: model.n_links,
        });
    }
    if obstacles.len() > data.max_obstacles || data.pairs.capacity() < model.shapes.len() * obstacles.len() {
        return Err(CollisionError::Capacity { what: "obstacles", got: obstacles.len(), capacity: data.max_obstacles });
    }
    if kin.q.len() != model.dof {
        return Err(CollisionError::SizeMismatch { what: "kinematics q", got: kin.q.len(), expected: model.dof });
    }
    for o in obstacles {
        o.parry()?;
    }
    data.pairs.clear();
    let mut report = CollisionReport::default();
    for (si, ls) in model.shapes.iter().enumerate() {
        let world_T_shape = world_T_base * kin.base_T_link[ls.chain_link] * ls.link_T_shape;
        for (oi, o) in obstacles.iter().enumerate() {
            let (oshape, world_T_obs) = o.parry()?;
            let (distance, point_on_link, point_on_obstacle, normal) =
                signed_distance(&world_T_shape, &ls.shape, &world_T_obs, &oshape, &mut data.simplex, &mut data.epa)
                    .ok_or_else(|| CollisionError::NoConvergence { shape: si, link: ls.link.clone(), obstacle: oi })?;
            let pair = PairDistance {
                shape: si,
                chain_link: ls.chain_link,
                obstacle: oi,
                distance,
                point_on_link,
                point_on_obstacle,
                normal,
            };
            if distance <= -ls.tolerance && report.first_collision.is_none() {
                report.first_collision = Some(pair);
            }
            if report.closest.is_none_or(|c| distance < c.distance) {
                report.closest = Some(pair);
            }
            data.pairs.push(pair);
        }
    }
    Ok(report)
}

/// `(d, p1, p2, n)`: a signed distance, the two shapes' closest points and
/// the unit normal, world frame.
type Separation = (f64, Point3<f64>, Point3<f64>, Unit<Vector3<f64>>);

/// Signed distance between shape 1 (the link) and shape 2 (the obstacle):
/// `(d, p1, p2, n)` in world coordinates, `n` from 2 to 1. `None` if GJK did
/// not converge.
///
/// Two spheres: closed form. A sphere and a box, cylinder or capsule: the
/// exact projection of the centre on the other shape (inside or out), minus
/// the radius. Otherwise GJK, then EPA when the shapes overlap; EPA's
/// degenerate starts (concentric shapes) are retried from other directions.
fn signed_distance(
    world_T_1: &Isometry3<f64>,
    s1: &ConvexShape,
    world_T_2: &Isometry3<f64>,
    s2: &ConvexShape,
    simplex: &mut VoronoiSimplex,
    epa: &mut EPA,
) -> Option<Separation> {
    let c1 = Point3::from(world_T_1.translation.vector);
    let c2 = Point3::from(world_T_2.translation.vector);
    match (s1.ball_radius(), s2.ball_radius()) {
        (Some(r1), Some(r2)) => {
            let normal = Unit::try_new(c1 - c2, 1e-15).unwrap_or(Vector3::z_axis());
            let d = (c1 - c2).norm() - r1 - r2;
            return Some((d, c1 - normal.into_inner() * r1, c2 + normal.into_inner() * r2, normal));
        }
        (Some(r1), None) => {
            if let Some((d, p_ball, p_other, n)) = ball_vs_shape(world_T_2, s2, &c1, r1) {
                return Some((d, p_ball, p_other, n));
            }
        }
        (None, Some(r2)) => {
            if let Some((d, p_ball, p_other, n)) = ball_vs_shape(world_T_1, s1, &c2, r2) {
                return Some((d, p_other, p_ball, -n));
            }
        }
        (None, None) => {}
    }
    // GJK then EPA, in shape 1's frame; `dir` points from 1 towards 2.
    let pos12 = world_T_1.inverse() * world_T_2;
    let (g1, g2) = (s1.support_map(), s2.support_map());
    let centres = Unit::try_new(pos12.translation.vector, 1e-12).unwrap_or(Vector3::x_axis());
    let starts = [
        centres,
        Vector3::x_axis(),
        Vector3::y_axis(),
        Vector3::z_axis(),
        Unit::new_normalize(Vector3::new(0.48, -0.64, 0.6)),
    ];
    let mut found = None;
    for init in starts {
        simplex.reset(CSOPoint::from_shapes(&pos12, g1, g2, &init));
        match gjk::closest_points(&pos12, g1, g2, f64::INFINITY, true, simplex) {
            GJKResult::ClosestPoints(p1, p2, dir) => {
                found = Some((p1, p2, dir));
                break;
            }
            GJKResult::Intersection => {
                if let Some(f) = epa.closest_points(&pos12, g1, g2, simplex) {
                    found = Some(f);
                    break;
                }
            }
            GJKResult::NoIntersection(_) | GJKResult::Proximity(_) => return None,
        }
    }
    // EPA failed from every start: report touching (a collision), with the
    // line of centres as the normal.
    let (p1, p2_in_1, dir) = found.unwrap_or_else(|| {
        let p = Point3::from(pos12.translation.vector / 2.0);
        (p, p, centres)
    });
    let d = (p2_in_1 - p1).dot(&dir);
    let normal = Unit::new_unchecked(world_T_1.rotation * -dir.into_inner());
    Some((d, world_T_1 * p1, world_T_1 * p2_in_1, normal))
}

/// A ball (centre `c`, radius `r`, world) against a box, cylinder or capsule
/// by exact point projection: `(d, p_ball, p_shape, n)` with `n` from the
/// shape to the ball. `None` for a hull (its inside projection would
/// allocate) or a centre exactly on the surface (no normal).
fn ball_vs_shape(world_T_s: &Isometry3<f64>, s: &ConvexShape, c: &Point3<f64>, r: f64) -> Option<Separation> {
    let c_s = world_T_s.inverse_transform_point(c);
    let proj = match s {
        ConvexShape::Cuboid(g) => g.project_local_point(&c_s, false),
        ConvexShape::Cylinder(g) => g.project_local_point(&c_s, false),
        ConvexShape::Capsule(g) => g.project_local_point(&c_s, false),
        ConvexShape::Ball(_) | ConvexShape::Hull(_) => return None,
    };
    // Outside: n along centre - projection; inside: the ball leaves towards
    // the projection.
    let v = if proj.is_inside { proj.point - c_s } else { c_s - proj.point };
    let (n_s, dist) = Unit::try_new_and_get(v, 1e-12)?;
    let d = if proj.is_inside { -dist - r } else { dist - r };
    let n = world_T_s.rotation * n_s;
    Some((d, c - n.into_inner() * r, world_T_s * proj.point, n))
}

/// The linear Jacobian `J_p` (3 x n, base frame) of a point `p_base` fixed to
/// chain link `k`: its velocity is `v_p = J_p qd`, with column
///
/// ```text
/// J_p[:, j] = z_i x (p - o_i)    revolute / continuous joint i before link k
///           = z_i                prismatic
///           = 0                  joints past link k
/// ```
///
/// (`z_i`, `o_i` the joint's axis and origin in the base frame), which is
/// `J_v,k - [p - o_k]x J_w,k` of link k's geometric Jacobian.
///
/// Prerequisite: forward kinematics on `kin`. No allocation.
pub fn point_jacobian(
    robot: &RobotModel,
    kin: &KinematicsData,
    chain_link: usize,
    p_base: &Point3<f64>,
    jac: &mut nalgebra::Matrix3xX<f64>,
) -> Result<(), CollisionError> {
    if kin.base_T_link.len() != robot.links().len() {
        return Err(CollisionError::SizeMismatch {
            what: "kinematics link poses",
            got: kin.base_T_link.len(),
            expected: robot.links().len(),
        });
    }
    if jac.ncols() != robot.dof() {
        return Err(CollisionError::SizeMismatch {
            what: "point Jacobian columns",
            got: jac.ncols(),
            expected: robot.dof(),
        });
    }
    if chain_link >= robot.links().len() {
        return Err(CollisionError::SizeMismatch {
            what: "chain link index",
            got: chain_link,
            expected: robot.links().len(),
        });
    }
    jac.fill(0.0);
    for (i, joint) in robot.joints().iter().enumerate().take(chain_link) {
        let ChainJoint { kind, axis, q_index: Some(k), scale, .. } = joint else { continue };
        let base_T_child = &kin.base_T_link[i + 1];
        let z = base_T_child.rotation * axis.into_inner();
        let col = match kind {
            JointKind::Revolute | JointKind::Continuous => z.cross(&(p_base.coords - base_T_child.translation.vector)),
            JointKind::Prismatic => z,
            JointKind::Fixed => continue,
        };
        let mut column = jac.column_mut(*k);
        column += col * *scale;
    }
    Ok(())
}

/// Settings of [`velocity_dampers`] (module doc).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DamperSettings {
    /// Influence distance `d_i` (m): pairs farther away give no row.
    /// Default 0.10.
    pub influence: f64,
    /// Security distance `d_s` (m), `0 <= d_s < d_i`: the distance no pair
    /// is allowed to go below. Default 0.02.
    pub security: f64,
    /// Gain `xi` (m/s, > 0): the approach speed allowed at distance `d` is
    /// `xi (d - d_s) / (d_i - d_s)`, `xi` at `d_i` down to 0 at `d_s`.
    /// Default 0.05.
    pub gain: f64,
}

impl Default for DamperSettings {
    fn default() -> Self {
        DamperSettings { influence: 0.10, security: 0.02, gain: 0.05 }
    }
}

impl DamperSettings {
    /// Checks `0 <= d_s < d_i` (finite) and `xi > 0` (finite).
    pub fn validate(&self) -> Result<(), CollisionError> {
        let bad = |what, value, why| Err(CollisionError::InvalidSetting { what, value, why });
        if !self.security.is_finite() || self.security < 0.0 {
            return bad("security", self.security, "must be finite and >= 0");
        }
        if !self.influence.is_finite() || self.influence <= self.security {
            return bad("influence", self.influence, "must be finite and > security");
        }
        if !self.gain.is_finite() || self.gain <= 0.0 {
            return bad("gain", self.gain, "must be finite and > 0");
        }
        Ok(())
    }

    /// [`DamperSettings::validate`], and the discrete step: over a cycle of
    /// `dt` the distance to the security zone shrinks at most by the factor
    /// `1 - xi dt / (d_i - d_s)`, which must stay positive, or one cycle
    /// could carry a link from outside the band into the security distance.
    pub fn validate_for(&self, dt: f64) -> Result<(), CollisionError> {
        self.validate()?;
        let band = self.influence - self.security;
        if !(dt.is_finite() && dt > 0.0) || self.gain * dt >= band {
            return Err(CollisionError::InvalidSetting {
                what: "gain",
                value: self.gain,
                why: "times the control period must stay below influence - security (the band a link may cross in one cycle); lower the gain or raise the rate",
            });
        }
        Ok(())
    }
}

/// Velocity-damper rows `a qd <= b` (module doc) for every pair of the last
/// [`check_collisions`] call with `d < d_i`, written into the first rows of
/// `a` (`rows x n`) and `b`; returns the number of rows written. Other rows
/// are left as they are.
///
/// ```text
/// a_r = -n^T J_p(q)            n: obstacle -> link, base frame; J_p at the link's closest point
/// b_r = xi (d - d_s) / (d_i - d_s)
/// ```
///
/// `jac` is a 3 x n scratch for `J_p`. Prerequisite: [`check_collisions`]
/// with the same `kin` and `world_T_base`. No allocation.
///
/// # Errors
/// Invalid settings, sizes that do not fit the robot, and
/// [`CollisionError::Capacity`] if `a` or `b` has fewer rows than pairs
/// within `d_i` (nothing is then written).
#[allow(clippy::too_many_arguments)]
pub fn velocity_dampers(
    robot: &RobotModel,
    kin: &KinematicsData,
    world_T_base: &Isometry3<f64>,
    data: &CollisionData,
    settings: &DamperSettings,
    jac: &mut nalgebra::Matrix3xX<f64>,
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
) -> Result<usize, CollisionError> {
    settings.validate()?;
    if a.ncols() != robot.dof() {
        return Err(CollisionError::SizeMismatch {
            what: "damper matrix columns",
            got: a.ncols(),
            expected: robot.dof(),
        });
    }
    let needed = data.pairs.iter().filter(|p| p.distance < settings.influence).count();
    let rows = a.nrows().min(b.len());
    if needed > rows {
        return Err(CollisionError::Capacity { what: "damper rows", got: needed, capacity: rows });
    }
    let base_T_world = world_T_base.inverse();
    let mut r = 0;
    for p in data.pairs.iter().filter(|p| p.distance < settings.influence) {
        let p_base = base_T_world * p.point_on_link;
        let n_base = base_T_world.rotation * p.normal.into_inner();
        point_jacobian(robot, kin, p.chain_link, &p_base, jac)?;
        for j in 0..robot.dof() {
            a[(r, j)] = -n_base.dot(&jac.column(j));
        }
        b[r] = settings.gain * (p.distance - settings.security) / (settings.influence - settings.security);
        r += 1;
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::forward_kinematics;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    /// A ray from anywhere in a 60 cm cube (a shape's inside too) aimed at
    /// a point within `aim` of the origin, and a length to cast it.
    fn random_ray(rng: &mut impl Rng, aim: &Vector3<f64>) -> Option<(Point3<f64>, Vector3<f64>, f64)> {
        let o = Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3)));
        let at = Point3::from(Vector3::from_fn(|i, _| rng.random_range(-aim[i]..aim[i])));
        let d = (at - o).try_normalize(1e-9)?;
        Some((o, d, rng.random_range(0.05..1.0)))
    }

    #[test]
    fn the_cylinder_closed_form_hits_where_parry_does() {
        // Random rays from around a cylinder (inside it too), aimed near it:
        // hit or miss as parry's GJK cast says, at its distance and normal
        // (away from the rims, where the normal is either face's). Also the
        // LocalBox entry is never past the hit.
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let (r, h) = (0.06, 0.1);
        let cylinder = Cylinder::new(h, r);
        let local = ConvexShape::Cylinder(cylinder).local_box();
        let (mut hits, mut misses) = (0, 0);
        for _ in 0..20_000 {
            let Some((o, d, max)) = random_ray(&mut rng, &Vector3::new(0.1, 0.15, 0.1)) else { continue };
            let ours = cylinder_hit(r, h, &o, &d, max);
            let parry = cylinder.cast_local_ray_and_get_normal(&Ray::new(o, d), max, true);
            match (ours, parry) {
                (None, None) => misses += 1,
                (Some((t, n)), Some(p)) => {
                    assert!((t - p.time_of_impact).abs() < 1e-6, "{o} {d}: t {t} vs {}", p.time_of_impact);
                    let at = o + d * t;
                    let near_rim = (at.y.abs() - h).abs() < 1e-6 && ((at.x.hypot(at.z)) - r).abs() < 1e-6;
                    if t > 0.0 && !near_rim {
                        // GJK's normal is good to about 1e-4 (ours is the surface's own).
                        assert!((n - p.normal).norm() < 1e-3, "{o:?} {d:?} t {t}: n {n:?} vs {:?}", p.normal);
                    }
                    assert!(local.entry(&o, &d, max).is_some_and(|e| e <= t + 1e-12));
                    hits += 1;
                }
                (a, b) => {
                    // Only a graze within GJK's tolerance may disagree.
                    let t = a.map(|x| x.0).or(b.map(|x| x.time_of_impact)).unwrap();
                    let at = o + d * t;
                    let off = (at.x.hypot(at.z) - r).abs().min((at.y.abs() - h).abs());
                    assert!(off < 1e-6 || (t - max).abs() < 1e-6, "{o} {d}: ours {a:?}, parry {b:?}");
                }
            }
        }
        assert!(hits > 3000 && misses > 3000, "{hits} hits, {misses} misses");
    }

    #[test]
    fn the_box_closed_form_hits_where_parry_does() {
        // As for the cylinder: random rays round and inside a box, against
        // parry's cuboid cast (distance and normal; at an edge either
        // face's normal).
        let mut rng = rand::rngs::StdRng::seed_from_u64(6);
        let half = Vector3::new(0.05, 0.12, 0.03);
        let cuboid = Cuboid::new(half);
        let (mut hits, mut misses, mut inside) = (0, 0, 0);
        for _ in 0..20_000 {
            let Some((o, d, max)) = random_ray(&mut rng, &Vector3::new(0.1, 0.15, 0.05)) else { continue };
            let ours = box_hit(&half, &o, &d, max);
            let parry = cuboid.cast_local_ray_and_get_normal(&Ray::new(o, d), max, true);
            match (ours, parry) {
                (None, None) => misses += 1,
                (Some((t, n)), Some(p)) => {
                    assert!((t - p.time_of_impact).abs() < 1e-12, "{o:?} {d:?}: t {t} vs {}", p.time_of_impact);
                    if t == 0.0 {
                        inside += 1;
                    } else {
                        let at = o + d * t;
                        let faces = (0..3).filter(|&i| (at[i].abs() - half[i]).abs() < 1e-9).count();
                        assert!(faces > 1 || (n - p.normal).norm() < 1e-12, "{o:?} {d:?}: n {n:?} vs {:?}", p.normal);
                        hits += 1;
                    }
                }
                (a, b) => panic!("{o:?} {d:?} max {max}: ours {a:?}, parry {b:?}"),
            }
        }
        assert!(hits > 3000 && misses > 3000 && inside > 10, "{hits} hits, {misses} misses, {inside} inside");
    }

    fn robots_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots")
    }

    fn arm(file: &str, tip: &str) -> RobotModel {
        RobotModel::from_urdf_file(robots_dir().join(file), tip).unwrap()
    }

    /// A one-joint robot: `base` -> revolute about z at the origin -> `l1`,
    /// with `l1` holding the given collision/visual elements.
    fn toy_xml(l1: &str) -> String {
        format!(
            r#"<robot name="toy">
              <link name="base"/>
              <link name="l1">{l1}</link>
              <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
                <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
            </robot>"#
        )
    }

    fn toy(l1: &str) -> RobotModel {
        RobotModel::from_urdf_str(&toy_xml(l1), "l1").unwrap()
    }

    fn collision(geom: &str, origin: &str) -> String {
        format!(r#"<collision><origin {origin}/><geometry>{geom}</geometry></collision>"#)
    }

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    fn sphere(name: &str, pose: Isometry3<f64>, radius: f64) -> Obstacle {
        Obstacle::new(name, pose, ObstacleShape::Sphere { radius })
    }

    /// FK at `q`, then one collision check; returns the report and all pairs.
    fn query(
        robot: &RobotModel,
        model: &CollisionModel,
        q: &[f64],
        world_T_base: &Isometry3<f64>,
        obstacles: &[Obstacle],
    ) -> (CollisionReport, Vec<PairDistance>) {
        let mut kin = KinematicsData::new(robot);
        forward_kinematics(robot, &mut kin, q).unwrap();
        let mut data = CollisionData::new(model, obstacles.len());
        let report = check_collisions(model, &kin, world_T_base, obstacles, &mut data).unwrap();
        (report, data.pairs().to_vec())
    }

    fn one_distance(robot: &RobotModel, q: f64, obstacle: Obstacle) -> PairDistance {
        let model = CollisionModel::new(robot).unwrap();
        assert_eq!(model.shapes().len(), 1);
        let (report, pairs) = query(robot, &model, &[q], &Isometry3::identity(), &[obstacle]);
        assert_eq!(pairs.len(), 1);
        assert_eq!(report.closest, Some(pairs[0]));
        assert_eq!(report.first_collision.is_some(), pairs[0].distance <= 0.0);
        pairs[0]
    }

    /// A 0.2 m cube on the link against a 0.1 m cube: face to face, edge to
    /// face, overlapping, with the closed-form distances.
    #[test]
    fn box_vs_box_matches_closed_form() {
        let robot = toy(&collision(r#"<box size="0.2 0.2 0.2"/>"#, r#"xyz="0 0 0""#));
        let cube = |pose| Obstacle::new("cube", pose, ObstacleShape::Box { size: Vector3::repeat(0.1) });
        // Clear by 3 cm along x.
        let p = one_distance(&robot, 0.0, cube(at(0.18, 0.01, -0.02)));
        assert!((p.distance - 0.03).abs() < 1e-12, "{}", p.distance);
        assert!((p.normal.into_inner() + Vector3::x()).norm() < 1e-9, "{}", p.normal.into_inner());
        assert!((p.point_on_link.x - 0.1).abs() < 1e-12 && (p.point_on_obstacle.x - 0.13).abs() < 1e-12);
        // Overlapping by 2 cm: d = -depth.
        let p = one_distance(&robot, 0.0, cube(at(0.13, 0.0, 0.0)));
        assert!((p.distance + 0.02).abs() < 1e-9, "{}", p.distance);
        assert!((p.normal.into_inner() + Vector3::x()).norm() < 1e-6);
        // The obstacle turned 45 deg about z: its edge faces the link.
        let turned = Isometry3::new(Vector3::new(0.25, 0.0, 0.0), Vector3::z() * FRAC_PI_4);
        let p = one_distance(&robot, 0.0, cube(turned));
        assert!((p.distance - (0.25 - 0.1 - 0.05 * 2f64.sqrt())).abs() < 1e-12, "{}", p.distance);
        // The link turned 45 deg by its joint: its edge faces the obstacle.
        let p = one_distance(&robot, FRAC_PI_4, cube(at(0.3, 0.0, 0.0)));
        assert!((p.distance - (0.3 - 0.05 - 0.1 * 2f64.sqrt())).abs() < 1e-12, "{}", p.distance);
        // Touching faces count as a collision.
        let p = one_distance(&robot, 0.0, cube(at(0.15, 0.0, 0.0)));
        assert!(p.distance.abs() < 1e-12 && p.distance <= 0.0, "{}", p.distance);
    }

    /// URDF cylinders run along z (parry's along y): the end cap is at
    /// z = +-length/2, the side at radius; an `<origin rpy>` turns it.
    #[test]
    fn cylinder_axis_is_urdf_z() {
        let cyl = r#"<cylinder radius="0.05" length="0.4"/>"#;
        let robot = toy(&collision(cyl, r#"xyz="0 0 0""#));
        let ball = |x, y, z| sphere("b", at(x, y, z), 0.01);
        let cases =
            [((0.0, 0.0, 0.25), 0.04), ((0.0, 0.0, -0.25), 0.04), ((0.0, 0.25, 0.0), 0.19), ((0.25, 0.0, 0.0), 0.19)];
        for ((x, y, z), d) in cases {
            let p = one_distance(&robot, 0.0, ball(x, y, z));
            assert!((p.distance - d).abs() < 1e-6, "at ({x}, {y}, {z}): {} != {d}", p.distance);
        }
        // Ry(pi/2) maps z onto x: the axis now runs along x.
        let robot = toy(&collision(cyl, r#"xyz="0 0 0" rpy="0 1.5707963267948966 0""#));
        assert!((one_distance(&robot, 0.0, ball(0.25, 0.0, 0.0)).distance - 0.04).abs() < 1e-6);
        assert!((one_distance(&robot, 0.0, ball(0.0, 0.0, 0.25)).distance - 0.19).abs() < 1e-6);
        // Obstacle cylinders follow the same convention (axis = frame z).
        let robot = toy(&collision(r#"<sphere radius="0.01"/>"#, r#"xyz="0 0 0""#));
        let post = |pose| Obstacle::new("post", pose, ObstacleShape::Cylinder { radius: 0.05, length: 0.4 });
        assert!((one_distance(&robot, 0.0, post(at(0.0, 0.0, 0.3))).distance - 0.09).abs() < 1e-6);
        assert!((one_distance(&robot, 0.0, post(at(0.3, 0.0, 0.0))).distance - 0.24).abs() < 1e-6);
        // Overlapping non-spheres go through EPA: a box biting 2 cm into the
        // side, and a small box at the centre (a degenerate EPA start), which
        // leaves sideways by radius + half side.
        let robot = toy(&collision(cyl, r#"xyz="0 0 0""#));
        let cube = |pose, side| Obstacle::new("cube", pose, ObstacleShape::Box { size: Vector3::repeat(side) });
        let p = one_distance(&robot, 0.0, cube(at(0.08, 0.0, 0.0), 0.1));
        assert!((p.distance + 0.02).abs() < 1e-6, "{}", p.distance);
        let p = one_distance(&robot, 0.0, cube(at(0.0, 0.0, 0.0), 0.02));
        assert!((p.distance + 0.06).abs() < 1e-4, "{}", p.distance);
        // A capsule along z: the cap is a half sphere past length/2.
        let robot = toy(&collision(r#"<capsule radius="0.05" length="0.4"/>"#, r#"xyz="0 0 0""#));
        assert!((one_distance(&robot, 0.0, ball(0.0, 0.0, 0.3)).distance - 0.04).abs() < 1e-6);
    }

    /// Several sphere obstacles around a sphere on a turned link: the closest
    /// pair, its distance, points and normal by hand.
    #[test]
    fn min_distance_matches_hand_computation_for_spheres() {
        let robot = toy(&collision(r#"<sphere radius="0.1"/>"#, r#"xyz="0.2 0 0""#));
        let model = CollisionModel::new(&robot).unwrap();
        let world_T_base = Isometry3::new(Vector3::new(1.0, -0.5, 0.3), Vector3::new(0.0, 0.2, 0.4));
        let q: f64 = 0.5;
        let centre = world_T_base * Point3::new(0.2 * q.cos(), 0.2 * q.sin(), 0.0);
        let obstacles = [
            sphere("far", at(3.0, 0.0, 0.0), 0.2),
            sphere("near", Isometry3::translation(centre.x + 0.3, centre.y - 0.2, centre.z + 0.1), 0.05),
            sphere("mid", Isometry3::translation(centre.x, centre.y + 0.6, centre.z), 0.1),
        ];
        let (report, pairs) = query(&robot, &model, &[q], &world_T_base, &obstacles);
        assert!(report.first_collision.is_none());
        let closest = report.closest.unwrap();
        assert_eq!((closest.obstacle, closest.shape, closest.chain_link), (1, 0, 1));
        let c_obs = obstacles[1].world_T_obstacle.translation.vector;
        let gap = centre.coords - c_obs;
        let expected = gap.norm() - 0.1 - 0.05;
        assert!((closest.distance - expected).abs() < 1e-14, "{} vs {expected}", closest.distance);
        let n = gap.normalize();
        assert!((closest.normal.into_inner() - n).norm() < 1e-14);
        assert!((closest.point_on_link.coords - (centre.coords - n * 0.1)).norm() < 1e-14);
        assert!((closest.point_on_obstacle.coords - (c_obs + n * 0.05)).norm() < 1e-14);
        // Every pair is reported, and the distance is the points' separation.
        assert_eq!(pairs.len(), 3);
        assert!((pairs[2].distance - 0.4).abs() < 1e-14);
        for p in &pairs {
            assert!(((p.point_on_link - p.point_on_obstacle).norm() - p.distance).abs() < 1e-14);
        }
    }

    /// Every collision shape of every arm, at home and placed in the world,
    /// detects a small sphere put at its centre; the UR5e's flange disc gives
    /// its exact depth; lifted 2 m away, nothing collides.
    #[test]
    fn arms_collide_with_an_obstacle_on_each_link_and_not_when_away() {
        let world_T_base = Isometry3::new(Vector3::new(1.0, 2.0, 0.5), Vector3::z() * 0.3);
        let arms: [(&str, &str, &[f64]); 3] = [
            ("ur5e.urdf", "tool0", &[0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0]),
            ("panda.urdf", "panda_hand_tcp", &[0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4]),
            ("iiwa14.urdf", "tool0", &[0.0, 0.5, 0.0, -FRAC_PI_2, 0.0, 1.0, 0.0]),
        ];
        for (file, tip, home) in arms {
            let robot = arm(file, tip);
            let model = CollisionModel::new(&robot).unwrap();
            assert!(model.shapes().len() >= 7, "{file}");
            let mut kin = KinematicsData::new(&robot);
            forward_kinematics(&robot, &mut kin, home).unwrap();
            for (s, ls) in model.shapes().iter().enumerate() {
                let world_T_shape = world_T_base * kin.base_T_link[ls.chain_link] * ls.link_T_shape;
                let obstacles = [sphere("probe", Isometry3::from(world_T_shape.translation), 0.01)];
                let (report, pairs) = query(&robot, &model, home, &world_T_base, &obstacles);
                assert!(pairs[s].distance < -0.01, "{file}: shape {s} on '{}': {}", ls.link, pairs[s].distance);
                let first = report.first_collision.expect("a collision");
                assert!(first.shape <= s);
                if file == "ur5e.urdf" && ls.link == "wrist_3_link" {
                    // Disc radius 0.045, half length 0.015; a probe 2 mm off
                    // the centre along the axis leaves through the near face
                    // (at the exact centre parry's cylinder projection breaks
                    // the face tie sideways).
                    let axis = world_T_shape.rotation * Vector3::y();
                    let probe = Isometry3::from(world_T_shape.translation.vector + axis * 0.002);
                    let (_, pairs) = query(&robot, &model, home, &world_T_base, &[sphere("probe", probe, 0.01)]);
                    assert!((pairs[s].distance + 0.023).abs() < 1e-12, "{}", pairs[s].distance);
                    assert!((pairs[s].normal.into_inner() + axis).norm() < 1e-12, "the link backs off along -axis");
                }
            }
            let above = world_T_base * kin.base_T_tip * Point3::origin() + Vector3::z() * 2.0;
            let (report, _) =
                query(&robot, &model, home, &world_T_base, &[sphere("high", Isometry3::from(above.coords), 0.05)]);
            assert!(report.first_collision.is_none(), "{file}");
            let closest = report.closest.unwrap();
            assert!(closest.distance > 1.0 && closest.distance < 2.0, "{file}: {}", closest.distance);
        }
    }

    /// The gripper against the object to grasp, the object as the bounding
    /// box of its model points: Panda hand box (z in [0, 0.07] of the hand
    /// frame) and a 4 cm cube sitting on the TCP (0.1034 below the hand).
    /// The damper band must hold a whole cycle's approach.
    #[test]
    fn damper_settings_check_the_discrete_step() {
        let d = DamperSettings::default(); // band 8 cm, 5 cm/s
        assert!(d.validate_for(0.1).is_ok());
        assert!(d.validate_for(1.0).is_ok());
        let e = d.validate_for(2.0).unwrap_err().to_string();
        assert!(e.contains("control period") && e.contains("raise the rate"), "{e}");
        let fast = DamperSettings { gain: 1.0, ..d };
        assert!(fast.validate_for(0.1).is_err() && fast.validate_for(0.01).is_ok());
        assert!(d.validate_for(0.0).is_err());
    }

    #[test]
    fn gripper_vs_object_bounding_box() {
        let robot = arm("panda.urdf", "panda_hand_tcp");
        let gripper = CollisionModel::for_links(&robot, &["panda_hand"]).unwrap();
        assert_eq!(gripper.shapes().len(), 1);
        let home = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];
        let world_T_base = Isometry3::translation(0.2, 0.0, 0.8);
        let world_T_tcp = world_T_base * robot.fk(&home).unwrap();
        // Points spanning x, y in [-0.02, 0.02], z in [0, 0.04] of the TCP frame.
        let points: Vec<Point3<f64>> = (0..27)
            .map(|i| {
                Point3::new(0.02 * ((i % 3) as f64 - 1.0), 0.02 * ((i / 3 % 3) as f64 - 1.0), 0.02 * (i / 9) as f64)
            })
            .collect();
        let part = Obstacle::bounding_box("part", &world_T_tcp, &points, 0.0).unwrap();
        assert_eq!(part.shape, ObstacleShape::Box { size: Vector3::new(0.04, 0.04, 0.04) });
        let expected_centre = world_T_tcp * Point3::new(0.0, 0.0, 0.02);
        assert!((part.world_T_obstacle.translation.vector - expected_centre.coords).norm() < 1e-15);
        let (report, _) = query(&robot, &gripper, &home, &world_T_base, std::slice::from_ref(&part));
        assert!(report.first_collision.is_none());
        assert!((report.closest.unwrap().distance - (0.1034 - 0.07)).abs() < 1e-9);
        // The object 5 cm closer to the hand: 1.66 cm deep.
        let closer = Obstacle::bounding_box("part", &(world_T_tcp * at(0.0, 0.0, -0.05)), &points, 0.0).unwrap();
        let (report, _) = query(&robot, &gripper, &home, &world_T_base, &[closer]);
        let hit = report.first_collision.expect("the hand touches the part");
        assert!((hit.distance + (0.07 - 0.0534)).abs() < 1e-9, "{}", hit.distance);
        // Padding grows every side.
        let padded = Obstacle::bounding_box("part", &world_T_tcp, &points, 0.01).unwrap();
        assert_eq!(padded.shape, ObstacleShape::Box { size: Vector3::repeat(0.06) });
        assert!(matches!(
            Obstacle::bounding_box("none", &world_T_tcp, &[], 0.0),
            Err(CollisionError::InvalidShape { .. })
        ));
        assert!(matches!(
            CollisionModel::for_links(&robot, &["panda_gripper"]),
            Err(CollisionError::UnknownLink { name, .. }) if name == "panda_gripper"
        ));
    }

    #[test]
    fn missing_mesh_errors_only_when_its_link_is_checked() {
        let mesh = r#"<mesh filename="package://toy/meshes/no_such_shell.stl" scale="1 1 1"/>"#;
        let robot = toy(&collision(mesh, r#"xyz="0 0 0""#));
        let err = CollisionModel::new(&robot).unwrap_err();
        assert!(
            matches!(&err, CollisionError::MissingMesh { link, path } if link == "l1" && path.ends_with("no_such_shell.stl")),
            "{err}"
        );
        assert!(err.to_string().contains("no_such_shell.stl") && err.to_string().contains("l1"), "{err}");
        // Not asked for that link: fine.
        assert!(CollisionModel::for_links(&robot, &["base"]).unwrap().shapes().is_empty());
        // A missing visual mesh never matters.
        let robot = toy(&format!(r#"<visual><geometry>{mesh}</geometry></visual>"#));
        assert!(CollisionModel::new(&robot).unwrap().shapes().is_empty());
        // Negative sizes are rejected, naming the link.
        let robot = toy(&collision(r#"<sphere radius="-0.1"/>"#, r#"xyz="0 0 0""#));
        assert!(matches!(CollisionModel::new(&robot), Err(CollisionError::InvalidShape { name, .. }) if name == "l1"));
    }

    /// A binary STL with the four triangles of `verts`, written by hand
    /// (80-byte header, u32 count, 50 bytes a facet).
    fn binary_stl(verts: &[[f32; 3]; 4], faces: &[[usize; 3]; 4]) -> Vec<u8> {
        let mut out = vec![0u8; 80];
        out.extend_from_slice(&(faces.len() as u32).to_le_bytes());
        for f in faces {
            for x in [0.0f32; 3] {
                out.extend_from_slice(&x.to_le_bytes());
            }
            for &i in f {
                for x in verts[i] {
                    out.extend_from_slice(&x.to_le_bytes());
                }
            }
            out.extend_from_slice(&0u16.to_le_bytes());
        }
        out
    }

    #[test]
    fn meshes_load_as_scaled_convex_hulls() {
        let dir = std::env::temp_dir().join(format!("vgrasp-collision-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let verts = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]];
        let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        std::fs::write(dir.join("tet.stl"), binary_stl(&verts, &faces)).unwrap();
        let mut ascii = String::from("solid tet\n");
        for f in &faces {
            ascii += "facet normal 0 0 0\nouter loop\n";
            for &i in f {
                ascii += &format!("vertex {} {} {}\n", verts[i][0], verts[i][1], verts[i][2]);
            }
            ascii += "endloop\nendfacet\n";
        }
        ascii += "endsolid tet\n";
        std::fs::write(dir.join("tet_ascii.STL"), ascii).unwrap();
        let obj = "v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nv 0 0 0.01\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
        std::fs::write(dir.join("tet.obj"), obj).unwrap();
        std::fs::write(dir.join("flat.stl"), binary_stl(&[verts[0], verts[1], verts[2], verts[2]], &faces)).unwrap();
        // COLLADA in centimetres: its <unit> scales the vertices to metres.
        let dae = r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit meter="0.01" name="centimeter"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries><geometry id="tet" name="tet"><mesh>
    <source id="tet-pos"><float_array id="tet-pos-array" count="12">0 0 0 1 0 0 0 1 0 0 0 1</float_array>
      <technique_common><accessor source="#tet-pos-array" count="4" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
    <vertices id="tet-vtx"><input semantic="POSITION" source="#tet-pos"/></vertices>
    <triangles count="4"><input semantic="VERTEX" source="#tet-vtx" offset="0"/><p>0 2 1 0 1 3 0 3 2 1 2 3</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#tet"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>"##;
        std::fs::write(dir.join("tet.dae"), dae).unwrap();
        std::fs::write(dir.join("empty.dae"), "<COLLADA/>").unwrap();
        std::fs::write(dir.join("tet.ply"), "ply\n").unwrap();
        let load = |file: &str| {
            let l1 = collision(&format!(r#"<mesh filename="{file}" scale="2 3 4"/>"#), r#"xyz="0 0 0""#);
            let path = dir.join("toy.urdf");
            std::fs::write(&path, toy_xml(&l1)).unwrap();
            let robot = RobotModel::from_urdf_file(&path, "l1").unwrap();
            CollisionModel::new(&robot).map(|m| (robot, m))
        };
        let results: Vec<_> =
            ["tet.stl", "tet_ascii.STL", "tet.obj", "tet.dae", "flat.stl", "tet.ply", "gone.stl", "empty.dae"]
                .map(load)
                .into();
        std::fs::remove_dir_all(&dir).ok();
        let expected = [[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.04]];
        for r in &results[..4] {
            let (robot, model) = r.as_ref().unwrap();
            let ConvexShape::Hull(hull) = &model.shapes()[0].shape else { panic!("not a hull") };
            let mut got: Vec<[f64; 3]> = hull.points().iter().map(|p| [p.x, p.y, p.z]).collect();
            got.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let mut want = expected.to_vec();
            want.sort_by(|a, b| a.partial_cmp(b).unwrap());
            assert_eq!(got.len(), 4);
            for (g, w) in got.iter().zip(&want) {
                assert!((0..3).all(|k| (g[k] - w[k]).abs() < 1e-9), "{got:?} vs {want:?}");
            }
            // The scaled tip at z = 0.04 faces a sphere on the z axis.
            let (_, pairs) =
                query(robot, model, &[0.0], &Isometry3::identity(), &[sphere("b", at(0.0, 0.0, 0.1), 0.01)]);
            assert!((pairs[0].distance - 0.05).abs() < 1e-6, "{}", pairs[0].distance);
        }
        assert!(matches!(&results[4], Err(CollisionError::DegenerateMesh { path, .. }) if path.ends_with("flat.stl")));
        assert!(matches!(&results[5], Err(CollisionError::UnsupportedMesh { format, .. }) if format == "ply"));
        assert!(matches!(&results[6], Err(CollisionError::MissingMesh { path, .. }) if path.ends_with("gone.stl")));
        let empty = results[7].as_ref().map(|_| ()).unwrap_err().to_string();
        assert!(empty.contains("empty.dae"), "{empty}");
    }

    #[test]
    fn queries_check_their_inputs() {
        let robot = arm("ur5e.urdf", "tool0");
        let model = CollisionModel::new(&robot).unwrap();
        let mut kin = KinematicsData::new(&robot);
        forward_kinematics(&robot, &mut kin, &[0.1; 6]).unwrap();
        let mut data = CollisionData::new(&model, 1);
        let two = [sphere("a", at(1.0, 0.0, 0.0), 0.1), sphere("b", at(2.0, 0.0, 0.0), 0.1)];
        let id = Isometry3::identity();
        assert!(matches!(
            check_collisions(&model, &kin, &id, &two, &mut data),
            Err(CollisionError::Capacity { got: 2, capacity: 1, .. })
        ));
        let bad = [sphere("bad", at(1.0, 0.0, 0.0), f64::NAN)];
        assert!(
            matches!(check_collisions(&model, &kin, &id, &bad, &mut data), Err(CollisionError::InvalidShape { name, .. }) if name == "bad")
        );
        let panda = arm("panda.urdf", "panda_link8");
        let other = KinematicsData::new(&panda);
        assert!(matches!(
            check_collisions(&model, &other, &id, &two[..1], &mut data),
            Err(CollisionError::SizeMismatch { .. })
        ));
        assert!(check_collisions(&model, &kin, &id, &[], &mut data).unwrap() == CollisionReport::default());
        for (s, what) in [
            (DamperSettings { security: -0.1, ..Default::default() }, "security"),
            (DamperSettings { influence: 0.01, ..Default::default() }, "influence"),
            (DamperSettings { gain: 0.0, ..Default::default() }, "gain"),
        ] {
            assert!(matches!(s.validate(), Err(CollisionError::InvalidSetting { what: w, .. }) if w == what));
        }
        DamperSettings::default().validate().unwrap();
    }
}

#[cfg(test)]
mod damper_tests {
    use super::*;
    use crate::robot::forward_kinematics;
    use nalgebra::Matrix3xX;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::FRAC_PI_2;

    const UR5E_HOME: [f64; 6] = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];

    fn arm(file: &str, tip: &str) -> RobotModel {
        RobotModel::from_urdf_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots").join(file), tip).unwrap()
    }

    /// `J_p` against central differences of `base_T_link[k](q) * p_k`, every
    /// link of the Panda (fingers on the chain, so a prismatic joint too).
    #[test]
    fn point_jacobian_matches_finite_differences() {
        let robot = arm("panda.urdf", "panda_leftfinger");
        let n = robot.dof();
        let mut rng = StdRng::seed_from_u64(5);
        let mut kin = KinematicsData::new(&robot);
        let mut jac = Matrix3xX::zeros(n);
        let p_k = Point3::new(0.05, -0.03, 0.02);
        for _ in 0..5 {
            let q: Vec<f64> =
                (0..n).map(|i| rng.random_range(robot.lower_limits()[i]..robot.upper_limits()[i])).collect();
            forward_kinematics(&robot, &mut kin, &q).unwrap();
            for k in 0..robot.links().len() {
                let p_base = kin.base_T_link[k] * p_k;
                point_jacobian(&robot, &kin, k, &p_base, &mut jac).unwrap();
                let h = 1e-6;
                let mut other = KinematicsData::new(&robot);
                for j in 0..n {
                    let (mut qp, mut qm) = (q.clone(), q.clone());
                    qp[j] += h;
                    qm[j] -= h;
                    forward_kinematics(&robot, &mut other, &qp).unwrap();
                    let pp = other.base_T_link[k] * p_k;
                    forward_kinematics(&robot, &mut other, &qm).unwrap();
                    let pm = other.base_T_link[k] * p_k;
                    let fd = (pp - pm) / (2.0 * h);
                    assert!((jac.column(j) - fd).norm() < 1e-8, "link {k} joint {j}: {} vs {fd}", jac.column(j));
                }
            }
        }
        // At the tip origin, J_p is the tip Jacobian's linear rows.
        let j_tip = robot.jacobian(kin.q.as_slice()).unwrap();
        let last = robot.links().len() - 1;
        point_jacobian(&robot, &kin, last, &Point3::from(kin.base_T_tip.translation.vector), &mut jac).unwrap();
        assert!((j_tip.rows(0, 3) - &jac).norm() < 1e-14);
        assert!(matches!(
            point_jacobian(&robot, &kin, last + 1, &Point3::origin(), &mut jac),
            Err(CollisionError::SizeMismatch { .. })
        ));
    }

    /// Each damper row is `-d_dot / qd`: against central differences of the
    /// pair's signed distance along a random joint rate, and `b` by hand.
    #[test]
    fn damper_rows_are_the_distance_rate() {
        let robot = arm("ur5e.urdf", "tool0");
        let model = CollisionModel::new(&robot).unwrap();
        let world_T_base = Isometry3::new(Vector3::new(0.3, -0.2, 0.1), Vector3::z() * 0.7);
        // A generic configuration and a tilted box: no flat face lies on a
        // flat face (the distance would have a kink there, see below).
        let q: Vec<f64> = UR5E_HOME.iter().zip([0.3, -0.2, 0.25, 0.4, -0.3, 0.5]).map(|(a, b)| a + b).collect();
        let mut kin = KinematicsData::new(&robot);
        forward_kinematics(&robot, &mut kin, &q).unwrap();
        let tool = world_T_base * kin.base_T_tip * Point3::origin();
        let obstacles = [
            Obstacle::new(
                "ball",
                Isometry3::translation(tool.x + 0.03, tool.y, tool.z - 0.12),
                ObstacleShape::Sphere { radius: 0.03 },
            ),
            Obstacle::new(
                "tilted box",
                Isometry3::new(tool.coords - Vector3::new(0.0, 0.05, 0.2), Vector3::new(0.3, 0.2, 0.5)),
                ObstacleShape::Box { size: Vector3::new(0.3, 0.2, 0.1) },
            ),
        ];
        let settings = DamperSettings { influence: 0.25, security: 0.02, gain: 0.1 };
        let mut data = CollisionData::new(&model, 2);
        check_collisions(&model, &kin, &world_T_base, &obstacles, &mut data).unwrap();
        let near: Vec<PairDistance> =
            data.pairs().iter().filter(|p| p.distance < settings.influence).copied().collect();
        assert!(
            near.len() >= 3 && near.iter().any(|p| p.obstacle == 0) && near.iter().any(|p| p.obstacle == 1),
            "{near:?}"
        );
        let n = robot.dof();
        let (mut jac, mut a, mut b) = (Matrix3xX::zeros(n), DMatrix::zeros(20, n), DVector::zeros(20));
        let rows = velocity_dampers(&robot, &kin, &world_T_base, &data, &settings, &mut jac, &mut a, &mut b).unwrap();
        assert_eq!(rows, near.len());
        let mut rng = StdRng::seed_from_u64(3);
        let qd: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let distance_at = |t: f64, pair: &PairDistance| {
            let qt: Vec<f64> = q.iter().zip(&qd).map(|(q, v)| q + t * v).collect();
            let mut kin_t = KinematicsData::new(&robot);
            forward_kinematics(&robot, &mut kin_t, &qt).unwrap();
            let mut d = CollisionData::new(&model, 2);
            check_collisions(&model, &kin_t, &world_T_base, &obstacles, &mut d).unwrap();
            d.pairs()[pair.shape * obstacles.len() + pair.obstacle].distance
        };
        for (r, pair) in near.iter().enumerate() {
            // Sphere pairs are exact (closed-form projection); the box goes
            // through GJK, whose stopping test (relative gap ~1.5e-7) makes
            // both the distance and the closest point slightly noisy, hence
            // the larger step and tolerance.
            let (h, tol) = if pair.obstacle == 0 { (1e-6, 1e-6) } else { (1e-4, 2e-3) };
            let fd = (distance_at(h, pair) - distance_at(-h, pair)) / (2.0 * h);
            let rate = -(a.row(r) * DVector::from_column_slice(&qd))[0];
            assert!(
                (rate - fd).abs() < tol,
                "row {r} (shape {}, obstacle {}): {rate} vs {fd}",
                pair.shape,
                pair.obstacle
            );
            let expected_b = 0.1 * (pair.distance - 0.02) / (0.25 - 0.02);
            assert!((b[r] - expected_b).abs() < 1e-15);
        }
        // Too few rows: an error, nothing written.
        let (mut a2, mut b2) = (DMatrix::zeros(1, n), DVector::zeros(1));
        assert!(matches!(
            velocity_dampers(&robot, &kin, &world_T_base, &data, &settings, &mut jac, &mut a2, &mut b2),
            Err(CollisionError::Capacity { .. })
        ));
        assert!(a2.iter().all(|x| *x == 0.0));
        let bad = DamperSettings { influence: 0.01, ..settings };
        assert!(velocity_dampers(&robot, &kin, &world_T_base, &data, &bad, &mut jac, &mut a, &mut b).is_err());
    }
}

#[cfg(test)]
mod alloc_tests {
    use super::*;
    use crate::robot::forward_kinematics;
    use crate::testing::allocations;
    use nalgebra::Matrix3xX;
    use std::f64::consts::FRAC_PI_2;

    /// FK, the collision check and the dampers, 100 cycles, with pairs that
    /// overlap every cycle (EPA: cylinder links in a table and a post) and a
    /// sphere near the wrist.
    #[test]
    fn collision_per_cycle_queries_do_not_allocate() {
        let robot =
            RobotModel::from_urdf_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/ur5e.urdf"), "tool0")
                .unwrap();
        let model = CollisionModel::new(&robot).unwrap();
        let world_T_base = Isometry3::translation(0.0, 0.0, 0.0);
        let home = [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0];
        let tool = robot.fk(&home).unwrap().translation.vector;
        let obstacles = [
            Obstacle::new(
                "table",
                Isometry3::translation(0.0, 0.0, -0.03),
                ObstacleShape::Box { size: Vector3::new(2.0, 2.0, 0.1) },
            ),
            Obstacle::new(
                "post",
                Isometry3::translation(0.05, 0.0, 0.1),
                ObstacleShape::Cylinder { radius: 0.03, length: 0.3 },
            ),
            Obstacle::new(
                "ball",
                Isometry3::translation(tool.x, tool.y, tool.z - 0.05),
                ObstacleShape::Sphere { radius: 0.02 },
            ),
        ];
        let mut kin = KinematicsData::new(&robot);
        let mut data = CollisionData::new(&model, obstacles.len());
        let settings = DamperSettings { influence: 0.2, ..Default::default() };
        let rows = model.shapes().len() * obstacles.len();
        let (mut jac, mut a, mut b) = (Matrix3xX::zeros(6), DMatrix::zeros(rows, 6), DVector::zeros(rows));
        let mut cycle = |k: usize| {
            let mut q = home;
            q[k % 6] += 1e-3 * k as f64;
            forward_kinematics(&robot, &mut kin, &q).unwrap();
            let report = check_collisions(&model, &kin, &world_T_base, &obstacles, &mut data).unwrap();
            assert_eq!(
                report.first_collision.map(|c| (c.shape, c.obstacle)),
                Some((0, 0)),
                "the base in the table: EPA"
            );
            velocity_dampers(&robot, &kin, &world_T_base, &data, &settings, &mut jac, &mut a, &mut b).unwrap()
        };
        // No warm-up cycle: CollisionData::new has grown EPA's buffers.
        let before = allocations();
        let mut total_rows = 0;
        for k in 0..100 {
            total_rows += cycle(k);
        }
        assert_eq!(allocations() - before, 0);
        assert!(total_rows > 100);
    }
}
