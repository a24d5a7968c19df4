//! Serial kinematic chains read from URDF: forward kinematics, the geometric
//! Jacobian at the tip, joint limits, and the collision/visual geometry kept
//! for a later collision module.
//!
//! ## Model
//!
//! A [`RobotModel`] is the chain of URDF joints from the root link (the one
//! link that is no joint's child) to a named tip link. Joints off that chain
//! (a Panda's fingers, a sensor frame) are ignored. Each joint `i` on the
//! chain, between links `i` and `i + 1`, contributes
//!
//! ```text
//! parent_T_child(q_i) = parent_T_joint * M_i(q_i)
//!
//! parent_T_joint = (Rz(yaw) Ry(pitch) Rx(roll), xyz)     URDF <origin> (fixed axes)
//! M_i(q) = (exp(q [a]x), 0)      revolute, continuous    a = unit <axis>
//!        = (I, q a)              prismatic
//!        = identity              fixed (no joint variable)
//! ```
//!
//! so that `base_T_link[i + 1] = base_T_link[i] * parent_T_child(q_i)` with
//! `base_T_link[0] = I` (the base frame *is* the root link's frame) and
//! `base_T_tip = base_T_link[last]`.
//!
//! ## Jacobian
//!
//! The geometric Jacobian `J` (6 x n) maps joint rates to the tip's velocity
//! screw `[v; w] = J qd`, with `v` the velocity of the tip origin and `w` the
//! angular velocity, both in base coordinates. With `z_k` the k-th actuated
//! joint's axis and `p_k` its origin, in the base frame, and `p_tip` the tip
//! origin:
//!
//! ```text
//! J_k = [ z_k x (p_tip - p_k) ; z_k ]     revolute / continuous
//! J_k = [ z_k                 ; 0   ]     prismatic
//! ```
//!
//! ## Model / Data
//!
//! The model is built once and not changed by the algorithms; the per-cycle
//! state lives in a [`KinematicsData`] workspace preallocated by
//! [`KinematicsData::new`]. [`forward_kinematics`] and [`tip_jacobian`] check
//! sizes on entry and do not allocate.

use crate::se3;
use nalgebra::{DMatrix, DVector, Isometry3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Axes shorter than this are rejected as zero.
const MIN_AXIS_NORM: f64 = 1e-9;

/// Errors of URDF loading and of the kinematic algorithms.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// The URDF file cannot be read.
    #[error("cannot read URDF file '{}': {why}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error's message.
        why: String,
    },
    /// The file is xacro (by its name, or a xacro element outside comments),
    /// not an expanded URDF.
    #[error("'{}' is a xacro file, not a URDF: expand it first, e.g. `xacro {} > robot.urdf` (ROS 2: `ros2 run xacro xacro {} > robot.urdf`)", path.display(), path.display(), path.display())]
    Xacro {
        /// The file.
        path: PathBuf,
    },
    /// The URDF text does not parse.
    #[error("malformed URDF ({origin}): {why}")]
    Malformed {
        /// Where the text came from: the file's path, or `"string"`.
        origin: String,
        /// The parser's message.
        why: String,
    },
    /// The tip link is not a link of the URDF.
    #[error("unknown link '{name}'; the URDF's links are: {}", known.join(", "))]
    UnknownLink {
        /// The link asked for.
        name: String,
        /// Every link name of the URDF.
        known: Vec<String>,
    },
    /// A floating, planar or spherical joint on the chain to the tip.
    #[error("joint '{joint}' on the chain to '{tip}' is {kind}, which is not supported (only revolute, continuous, prismatic and fixed)")]
    UnsupportedJoint {
        /// The joint's name.
        joint: String,
        /// Its URDF type: `"floating"`, `"planar"` or `"spherical"`.
        kind: &'static str,
        /// The tip link.
        tip: String,
    },
    /// A mimic joint on the chain whose leader is not an actuated, non-mimic
    /// joint of the same chain.
    #[error("joint '{joint}' on the chain to '{tip}' mimics joint '{mimics}', which is not an actuated, non-mimic joint of that chain")]
    MimicOnChain {
        /// The follower joint.
        joint: String,
        /// The joint it names as its leader.
        mimics: String,
        /// The tip link.
        tip: String,
    },
    /// A chain joint with a non-finite origin, a zero or non-finite axis,
    /// invalid position limits or a non-finite mimic multiplier or offset;
    /// also an invalid [`KinematicError`] setting.
    #[error("joint '{joint}': {why}")]
    InvalidJoint {
        /// The joint's name (the setting's name for a [`KinematicError`]).
        joint: String,
        /// What is wrong.
        why: String,
    },
    /// The links and joints do not form one tree: a link defined twice, a
    /// joint naming a missing link, a link with two parents, not exactly one
    /// root, or a cycle.
    #[error("URDF tree: {why}")]
    InvalidTree {
        /// What is wrong.
        why: String,
    },
    /// An argument or a workspace whose length does not fit the model.
    #[error("size mismatch: {what} has {got} entries, expected {expected}")]
    SizeMismatch {
        /// The argument or workspace part.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length the model needs.
        expected: usize,
    },
    /// A NaN or infinity in an input (the joint positions `q`).
    #[error("non-finite value in {what} at index {index}")]
    NotFinite {
        /// The input.
        what: &'static str,
        /// The first non-finite entry.
        index: usize,
    },
    /// A limit refused: position limits with `lower > upper` or a NaN, a
    /// velocity limit not `> 0` (also the world arm's joint-rate lag).
    #[error("invalid {what} limit for joint {index} ('{joint}'): {why}")]
    InvalidLimit {
        /// Which limit: `"position"`, `"velocity"` (or `"lag"`).
        what: &'static str,
        /// The joint's index in `q`.
        index: usize,
        /// The joint's name.
        joint: String,
        /// What is wrong.
        why: String,
    },
    /// An algorithm called before the one it depends on ([`tip_jacobian`]
    /// before [`forward_kinematics`] on the same workspace).
    #[error("{what} needs {prerequisite} first")]
    NotComputed {
        /// The algorithm called.
        what: &'static str,
        /// The algorithm that must run first.
        prerequisite: &'static str,
    },
}

/// The motion a chain joint allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis, unbounded.
    Continuous,
    /// Translation along the axis.
    Prismatic,
    /// No motion, no joint variable.
    Fixed,
}

impl JointKind {
    /// Whether the joint has a variable in `q`.
    pub fn is_actuated(&self) -> bool {
        !matches!(self, JointKind::Fixed)
    }
}

/// One joint of the chain, between `links[i]` (parent) and `links[i + 1]`
/// (child) of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// The URDF joint name.
    pub name: String,
    /// The motion the joint allows.
    pub kind: JointKind,
    /// The URDF `<origin>`: the joint frame (= child link frame at q = 0) in
    /// the parent link frame.
    pub parent_T_joint: Isometry3<f64>,
    /// The unit `<axis>`, in the joint frame (meaningless for fixed joints).
    pub axis: Unit<Vector3<f64>>,
    /// Index of this joint's variable in `q`, `None` for fixed joints. A
    /// mimic joint reads its leader's.
    pub q_index: Option<usize>,
    /// The joint's value is `scale q[q_index] + offset`: 1 and 0 but for a
    /// URDF `<mimic multiplier offset>` follower.
    pub scale: f64,
    /// See `scale`; in the joint's unit (rad or m).
    pub offset: f64,
}

impl ChainJoint {
    /// `parent_T_child(q) = parent_T_joint * M(q)` (see the module doc).
    #[inline]
    pub fn parent_T_child(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute | JointKind::Continuous => {
                self.parent_T_joint * UnitQuaternion::from_axis_angle(&self.axis, q)
            }
            JointKind::Prismatic => self.parent_T_joint * Translation3::from(self.axis.into_inner() * q),
            JointKind::Fixed => self.parent_T_joint,
        }
    }
}

/// Whether a geometry came from a `<collision>` or a `<visual>` element.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeometryRole {
    /// A `<collision>` element.
    Collision,
    /// A `<visual>` element.
    Visual,
}

/// A URDF geometry, dimensions in metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Full side lengths along x, y, z.
    Box {
        /// Side lengths `[x, y, z]`, m.
        size: Vector3<f64>,
    },
    /// Axis along z, centred on the origin.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Length along z, m.
        length: f64,
    },
    /// Axis along z, centred on the origin (`length` between the sphere centres).
    Capsule {
        /// Radius of the cylinder and the end spheres, m.
        radius: f64,
        /// Distance between the sphere centres, m.
        length: f64,
    },
    /// Centred on the origin.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// A mesh file. `path` is resolved (see [`RobotModel::from_urdf_file`]);
    /// `found` says whether it existed when the model was loaded.
    Mesh {
        /// The filename as the URDF gives it (`package://...`, `file://...` or relative).
        filename: String,
        /// The resolved path (the first candidate when none exists).
        path: PathBuf,
        /// The URDF `scale` per axis `[x, y, z]`; 1 when absent.
        scale: Vector3<f64>,
        /// Whether `path` existed when the model was loaded.
        found: bool,
    },
}

/// A geometry attached to a link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkGeometry {
    /// The URDF link the geometry belongs to.
    pub link: String,
    /// Index into [`RobotModel::links`] when the link is on the chain.
    pub chain_link: Option<usize>,
    /// Whether it is collision or visual geometry.
    pub role: GeometryRole,
    /// The geometry's frame in the link frame (URDF `<origin>`).
    pub link_T_geom: Isometry3<f64>,
    /// The shape, in the geometry frame.
    pub shape: Shape,
}

/// A serial chain from a URDF's root link to a tip link (see the module doc).
///
/// Built once; the kinematic algorithms only read it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The URDF `<robot name>`.
    pub name: String,
    /// Chain links, root first, tip last: `links.len() == joints.len() + 1`.
    links: Vec<String>,
    /// Chain joints, root side first (fixed joints included).
    joints: Vec<ChainJoint>,
    /// Names of the actuated joints, in `q` order.
    joint_names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity: Vec<f64>,
    geometry: Vec<LinkGeometry>,
    warnings: Vec<String>,
    /// The URDF text the model was built from (recordings publish it).
    urdf: Arc<str>,
}

impl RobotModel {
    /// Loads a URDF file and builds the chain from its root link to `tip`.
    ///
    /// Mesh filenames are resolved against the URDF's folder `dir`:
    /// `package://PKG/rest` becomes the first existing of `dir/rest`,
    /// `dir/../rest` (the ROS layout `PKG/urdf/x.urdf`, `PKG/meshes/...`) and
    /// `dir/PKG/rest`, then `ROOT/PKG/rest` for every folder `ROOT` of the
    /// `ROS_PACKAGE_PATH` search path; `file:///abs` becomes `/abs`; relative names are
    /// relative to `dir`. A mesh that cannot be found does not stop loading: it
    /// is recorded with `found: false` and a line in [`Self::warnings`].
    ///
    /// # Errors
    /// [`RobotError::Io`] if the file cannot be read, [`RobotError::Malformed`]
    /// (naming the path) if it does not parse, and the chain errors of
    /// [`Self::from_urdf_str`].
    pub fn from_urdf_file(path: impl AsRef<Path>, tip: &str) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path)
            .map_err(|e| RobotError::Io { path: path.to_path_buf(), why: e.to_string() })?;
        let xacro_name =
            path.extension().is_some_and(|e| e == "xacro") || path.to_string_lossy().ends_with(".urdf.xacro");
        // A file xacro already expanded keeps the `xmlns:xacro` declaration,
        // and sometimes xacro elements commented out: only xacro elements
        // outside comments (or the name) make it one to expand.
        if xacro_name || has_xacro_element(&xml) {
            return Err(RobotError::Xacro { path: path.to_path_buf() });
        }
        let dir = path.parent().unwrap_or(Path::new(""));
        Self::build(&xml, tip, dir, &path.display().to_string())
    }

    /// Parses URDF text and builds the chain from its root link to `tip`.
    /// Relative mesh names are resolved against the current directory.
    ///
    /// # Errors
    /// - [`RobotError::Malformed`]: not a parsable URDF.
    /// - [`RobotError::UnknownLink`]: `tip` is not a link (lists the links).
    /// - [`RobotError::InvalidTree`]: no single root, a link with two parents,
    ///   a joint naming a missing link.
    /// - [`RobotError::UnsupportedJoint`]: floating, planar or spherical joint
    ///   on the chain.
    /// - [`RobotError::MimicOnChain`]: a mimic joint on the chain.
    /// - [`RobotError::InvalidJoint`]: zero axis, lower > upper, NaN.
    ///
    /// # Example
    /// ```
    /// use vgrasp_core::robot::RobotModel;
    /// let xml = r#"<robot name="r">
    ///   <link name="base"/><link name="tip"/>
    ///   <joint name="j" type="revolute">
    ///     <parent link="base"/><child link="tip"/>
    ///     <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    ///     <limit lower="-1" upper="1" velocity="2" effort="1"/>
    ///   </joint></robot>"#;
    /// let arm = RobotModel::from_urdf_str(xml, "tip").unwrap();
    /// assert_eq!(arm.dof(), 1);
    /// assert!((arm.fk(&[0.3]).unwrap().translation.z - 0.5).abs() < 1e-15);
    /// ```
    pub fn from_urdf_str(xml: &str, tip: &str) -> Result<Self, RobotError> {
        Self::build(xml, tip, Path::new(""), "string")
    }

    /// Parses the URDF, then: the tree's index (links, child -> joint, the
    /// one root), the chain from the root to `tip`, each chain joint
    /// converted (kind, origin, axis, limits), and every link's geometry.
    fn build(xml: &str, tip: &str, dir: &Path, origin: &str) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_from_string(xml)
            .map_err(|e| RobotError::Malformed { origin: origin.to_string(), why: e.to_string() })?;
        let parent_joint = tree_index(&robot, tip)?;
        let (root, chain) = chain_to(&robot, &parent_joint, tip)?;
        let mut model = RobotModel {
            name: robot.name.clone(),
            links: vec![root],
            joints: Vec::with_capacity(chain.len()),
            joint_names: Vec::new(),
            lower: Vec::new(),
            upper: Vec::new(),
            velocity: Vec::new(),
            geometry: Vec::new(),
            warnings: Vec::new(),
            urdf: Arc::from(xml),
        };
        for &ji in &chain {
            model.push_joint(&robot.joints[ji], tip)?;
        }
        model.resolve_mimics(&robot, &chain, tip)?;
        model.geometry = link_geometry(&robot, &model.links, dir, &mut model.warnings);
        Ok(model)
    }

    /// Points every mimic follower on the chain at its leader's variable: the
    /// leader must be an actuated, non-mimic joint of the same chain.
    fn resolve_mimics(&mut self, robot: &urdf_rs::Robot, chain: &[usize], tip: &str) -> Result<(), RobotError> {
        for (i, &ji) in chain.iter().enumerate() {
            let j = &robot.joints[ji];
            let Some(m) = j.mimic.as_ref().filter(|_| self.joints[i].kind.is_actuated()) else { continue };
            let leader = self
                .joints
                .iter()
                .zip(chain)
                .find(|(c, &lj)| c.name == m.joint && c.q_index.is_some() && robot.joints[lj].mimic.is_none());
            match leader {
                Some((c, _)) => self.joints[i].q_index = c.q_index,
                None => {
                    return Err(RobotError::MimicOnChain {
                        joint: j.name.clone(),
                        mimics: m.joint.clone(),
                        tip: tip.to_string(),
                    })
                }
            }
        }
        Ok(())
    }

    /// Appends URDF joint `j` (and its child link) to the chain: its kind
    /// (floating, planar, spherical and mimic joints refused), origin, unit
    /// axis, and for an actuated joint its variable and limits.
    fn push_joint(&mut self, j: &urdf_rs::Joint, tip: &str) -> Result<(), RobotError> {
        let unsupported = |kind| RobotError::UnsupportedJoint { joint: j.name.clone(), kind, tip: tip.to_string() };
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            urdf_rs::JointType::Floating => return Err(unsupported("floating")),
            urdf_rs::JointType::Planar => return Err(unsupported("planar")),
            urdf_rs::JointType::Spherical => return Err(unsupported("spherical")),
        };
        let invalid = |why: String| RobotError::InvalidJoint { joint: j.name.clone(), why };
        let parent_T_joint =
            pose_from_urdf(&j.origin).ok_or_else(|| invalid("non-finite <origin> xyz or rpy".to_string()))?;
        let a = Vector3::from(j.axis.xyz.0);
        let axis = if kind.is_actuated() {
            if !a.iter().all(|c| c.is_finite()) || a.norm() < MIN_AXIS_NORM {
                return Err(invalid(format!("axis [{} {} {}] is zero or not finite", a.x, a.y, a.z)));
            }
            Unit::new_normalize(a)
        } else {
            Vector3::x_axis()
        };
        let mimic = j.mimic.as_ref().filter(|_| kind.is_actuated());
        let (q_index, scale, offset) = match mimic {
            // A follower: its leader's variable, resolved once the chain is whole.
            Some(m) => {
                let (scale, offset) = (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0));
                if !(scale.is_finite() && offset.is_finite()) {
                    return Err(invalid(format!("mimic multiplier {scale} or offset {offset} is not finite")));
                }
                (None, scale, offset)
            }
            None if kind.is_actuated() => (Some(self.push_limits(j, kind)?), 1.0, 0.0),
            None => (None, 1.0, 0.0),
        };
        self.joints.push(ChainJoint { name: j.name.clone(), kind, parent_T_joint, axis, q_index, scale, offset });
        self.links.push(j.child.link.clone());
        Ok(())
    }

    /// The variable of actuated joint `j`: its position limits (unbounded
    /// for continuous joints) and velocity limit (unbounded, with a warning,
    /// when missing). Returns its index in `q`.
    fn push_limits(&mut self, j: &urdf_rs::Joint, kind: JointKind) -> Result<usize, RobotError> {
        let (lo, hi) = match kind {
            JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
            _ => (j.limit.lower, j.limit.upper),
        };
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(RobotError::InvalidJoint {
                joint: j.name.clone(),
                why: format!("position limits [{lo}, {hi}] are invalid"),
            });
        }
        if lo == hi {
            self.warnings.push(format!("joint '{}': position range [{lo}, {hi}] is empty (missing <limit>?)", j.name));
        }
        let v = j.limit.velocity;
        let v = if v.is_nan() || v <= 0.0 {
            self.warnings.push(format!("joint '{}': no positive velocity limit ({v}); taken as unbounded", j.name));
            f64::INFINITY
        } else {
            v
        };
        self.lower.push(lo);
        self.upper.push(hi);
        self.velocity.push(v);
        self.joint_names.push(j.name.clone());
        Ok(self.joint_names.len() - 1)
    }

    /// The URDF text the model was built from, as read (mesh names
    /// unresolved): what a recording's `/robot_description` carries.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    /// Number of joint variables `n` (actuated joints on the chain).
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }

    /// The root link (the base frame).
    pub fn root_link(&self) -> &str {
        &self.links[0]
    }

    /// The tip link.
    pub fn tip_link(&self) -> &str {
        self.links.last().expect("a chain has at least its root link")
    }

    /// Chain links, root first, tip last (`joints().len() + 1` of them).
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// Chain joints, root side first, fixed joints included.
    pub fn joints(&self) -> &[ChainJoint] {
        &self.joints
    }

    /// Actuated joint names, in `q` order.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Lower position limits (rad or m; `-inf` for continuous joints).
    pub fn lower_limits(&self) -> &[f64] {
        &self.lower
    }

    /// Upper position limits (rad or m; `+inf` for continuous joints).
    pub fn upper_limits(&self) -> &[f64] {
        &self.upper
    }

    /// Velocity limits `|qd_i| <= v_i` (rad/s or m/s; `+inf` if unbounded).
    pub fn velocity_limits(&self) -> &[f64] {
        &self.velocity
    }

    /// Collision and visual geometry of every URDF link (on the chain or not).
    pub fn geometry(&self) -> &[LinkGeometry] {
        &self.geometry
    }

    /// Non-fatal findings while loading (missing meshes, absent limits).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Whether `lower_i <= q_i <= upper_i` for every joint (false on a size
    /// mismatch or NaN).
    pub fn within_limits(&self, q: &[f64]) -> bool {
        q.len() == self.dof()
            && q.iter().zip(self.lower.iter().zip(&self.upper)).all(|(x, (lo, hi))| *lo <= *x && *x <= *hi)
    }

    /// Replaces the position limits. Each pair must satisfy
    /// `lower <= upper`, no NaN; infinities mean unbounded.
    pub fn set_position_limits(&mut self, lower: &[f64], upper: &[f64]) -> Result<(), RobotError> {
        check_len("lower limits", lower.len(), self.dof())?;
        check_len("upper limits", upper.len(), self.dof())?;
        for (index, (lo, hi)) in lower.iter().zip(upper).enumerate() {
            if lo.is_nan() || hi.is_nan() || lo > hi {
                return Err(RobotError::InvalidLimit {
                    what: "position",
                    index,
                    joint: self.joint_names[index].clone(),
                    why: format!("[{lo}, {hi}] needs lower <= upper and no NaN"),
                });
            }
        }
        self.lower.copy_from_slice(lower);
        self.upper.copy_from_slice(upper);
        Ok(())
    }

    /// Replaces the velocity limits. Each must be `> 0` (`+inf` = unbounded).
    pub fn set_velocity_limits(&mut self, velocity: &[f64]) -> Result<(), RobotError> {
        check_len("velocity limits", velocity.len(), self.dof())?;
        for (index, v) in velocity.iter().enumerate() {
            if v.is_nan() || *v <= 0.0 {
                return Err(RobotError::InvalidLimit {
                    what: "velocity",
                    index,
                    joint: self.joint_names[index].clone(),
                    why: format!("{v} must be > 0"),
                });
            }
        }
        self.velocity.copy_from_slice(velocity);
        Ok(())
    }

    /// The same robot with a kinematic error: the *true* arm of a world whose
    /// controller keeps the URDF. For each chain joint `i`, drawn from `rng`:
    ///
    /// ```text
    /// parent_T_joint' = parent_T_joint * (exp([a_i] t_i), d_i) * M_i(z_i)
    /// |d_i| = link_mm,   angle a_i = link_deg     (uniform random directions)
    /// z_i   = +- joint_offset_deg (random sign)    revolute and continuous joints
    /// ```
    ///
    /// so a joint reading `q` puts the true link at `q + z_i` (an encoder
    /// zero offset) and every link origin is `link_mm` and `link_deg` off.
    /// Fixed joints get the origin error too (the tool flange).
    pub fn with_kinematic_error<R: rand::Rng + ?Sized>(
        &self,
        error: &KinematicError,
        rng: &mut R,
    ) -> Result<Self, RobotError> {
        error.validate()?;
        use rand_distr::{Distribution, UnitSphere};
        let mut out = self.clone();
        for joint in &mut out.joints {
            let d: [f64; 3] = UnitSphere.sample(rng);
            let a: [f64; 3] = UnitSphere.sample(rng);
            let origin_error = Isometry3::from_parts(
                Translation3::from(Vector3::from(d) * (error.link_mm * 1e-3)),
                UnitQuaternion::from_scaled_axis(Vector3::from(a) * error.link_deg.to_radians()),
            );
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let zero = match joint.kind {
                JointKind::Revolute | JointKind::Continuous => {
                    UnitQuaternion::from_axis_angle(&joint.axis, sign * error.joint_offset_deg.to_radians())
                }
                JointKind::Prismatic | JointKind::Fixed => UnitQuaternion::identity(),
            };
            joint.parent_T_joint = joint.parent_T_joint * origin_error * zero;
        }
        Ok(out)
    }

    /// The tip Jacobian's smallest singular value at `q` (from the
    /// eigenvalues of `J J^T`, 6x6): 0 at a singularity.
    pub fn manipulability(&self, q: &[f64]) -> Result<f64, RobotError> {
        let j = self.jacobian(q)?;
        let jjt = nalgebra::Matrix6::from_iterator((&j * j.transpose()).iter().copied());
        let n = self.dof().min(6);
        let mut ev: Vec<f64> = jjt.symmetric_eigenvalues().iter().copied().collect();
        ev.sort_by(|a, b| b.total_cmp(a));
        Ok(ev.get(n.saturating_sub(1)).copied().unwrap_or(0.0).max(0.0).sqrt())
    }

    /// A home for an arm whose description gives none, a *ready pose*: the
    /// tool's z axis straight down, the tip in front of the shoulder (along
    /// the root's x axis) 0.5 L out at height `max(shoulder, 0.3 L)`, where
    /// the shoulder is the frame the second joint moves and L the summed
    /// joint-origin offsets from there to the tip (the arm's length); every
    /// frame past the shoulder at least half the shoulder's height above
    /// the root's xy plane (the mounting surface, z up).
    /// Damped Gauss-Newton on those residuals, pulled gently towards the
    /// middle of the limits (0 where a joint is unbounded), every joint kept
    /// 10 % of its range inside its limits, from five starts (the middle,
    /// and the second or third joint turned 0.7 rad either way); of the
    /// poses with the tool down, within 0.3 L of the target and clear of the
    /// floor, the one nearest the target with its lowest frame past the
    /// shoulder highest (elbow up). If the arm cannot point its tool
    /// down there (fewer than 3 joints, a wrist without the freedom), the
    /// middle of the limits is the start instead. From the start the joints
    /// climb the gradient of the Jacobian's smallest singular value
    /// ([`Self::manipulability`]) by steps of 0.05 rad while it is below
    /// [`HOME_MIN_SINGULAR_VALUE`] (at most 200 steps).
    ///
    /// Not a task planner: a home chosen for the scene (sidecar, `--home`)
    /// is better. The middle of the limits alone left a UR arm stretched
    /// out at the edge of its workspace.
    pub fn default_home(&self) -> Result<Vec<f64>, RobotError> {
        let n = self.dof();
        let mut q: Vec<f64> = (0..n).map(|i| self.mid_limit(i)).collect();
        // Leave exact symmetry: at a perfectly aligned pose the gradient of
        // the smallest singular value can vanish.
        for (i, x) in q.iter_mut().enumerate() {
            *x = self.home_inside(i, *x + 1e-3 * (i as f64 + 1.0));
        }
        if let Some(ready) = self.ready_pose(&q)? {
            q = ready;
        }
        let mut sigma = self.manipulability(&q)?;
        for _ in 0..200 {
            if sigma >= HOME_MIN_SINGULAR_VALUE {
                break;
            }
            let h = 1e-4;
            let mut grad = vec![0.0; n];
            for i in 0..n {
                let mut p = q.clone();
                p[i] += h;
                let mut m = q.clone();
                m[i] -= h;
                grad[i] = (self.manipulability(&p)? - self.manipulability(&m)?) / (2.0 * h);
            }
            let norm = grad.iter().map(|g| g * g).sum::<f64>().sqrt();
            if !(norm > 0.0) {
                break;
            }
            for i in 0..n {
                q[i] = self.home_inside(i, q[i] + 0.05 * grad[i] / norm);
            }
            sigma = self.manipulability(&q)?;
        }
        Ok(q)
    }

    /// The middle of joint `i`'s limits, 0 if a side is unbounded.
    fn mid_limit(&self, i: usize) -> f64 {
        let (lo, hi) = (self.lower[i], self.upper[i]);
        if lo.is_finite() && hi.is_finite() {
            0.5 * (lo + hi)
        } else {
            0.0
        }
    }

    /// `x` clamped 10 % of joint `i`'s range inside its limits (as the
    /// homes of robots/ are); an unbounded side stays unbounded.
    fn home_inside(&self, i: usize, x: f64) -> f64 {
        let (lo, hi) = (self.lower[i], self.upper[i]);
        let margin = if (hi - lo).is_finite() { 0.1 * (hi - lo) } else { 0.0 };
        x.clamp(lo + margin, hi - margin)
    }

    /// The ready pose of [`Self::default_home`] near `start`, or `None` if
    /// the arm cannot reach it (tool more than 25 deg off vertical, the tip
    /// more than 0.3 L from its target, or a frame below the floor).
    fn ready_pose(&self, start: &[f64]) -> Result<Option<Vec<f64>>, RobotError> {
        let n = self.dof();
        let Some(k) = self.joints.iter().position(|j| j.q_index == Some(1)) else { return Ok(None) };
        if n < 3 {
            return Ok(None);
        }
        let mut data = KinematicsData::new(self);
        forward_kinematics(self, &mut data, start)?;
        // The second joint's child frame; its height does not depend on q
        // when the first joint turns about the vertical.
        let shoulder = k + 1;
        let shoulder_z = data.base_T_link[shoulder].translation.z;
        let length: f64 = self.joints[k + 1..].iter().map(|j| j.parent_T_joint.translation.vector.norm()).sum();
        if !(length > 0.0) || !(shoulder_z > 0.0) {
            return Ok(None);
        }
        let shoulder_p = data.base_T_link[shoulder].translation.vector;
        let height = shoulder_z.max(0.3 * length);
        let target = Vector3::new(shoulder_p.x + 0.5 * length, shoulder_p.y, height);
        let floor = 0.5 * shoulder_z;
        let scale: Vec<f64> = (0..n).map(|i| (self.upper[i] - self.lower[i]).min(2.0 * std::f64::consts::PI)).collect();
        let residual = |data: &mut KinematicsData, q: &[f64], r: &mut Vec<f64>| -> Result<(), RobotError> {
            forward_kinematics(self, data, q)?;
            r.clear();
            let tool_z = data.base_T_tip.rotation * Vector3::z();
            r.extend((tool_z + Vector3::z()).iter());
            r.extend(((data.base_T_tip.translation.vector - target) / length).iter());
            for t in &data.base_T_link[shoulder + 1..] {
                r.push(10.0 * (floor - t.translation.z).max(0.0) / length);
            }
            r.extend((0..n).map(|i| 0.05 * (q[i] - start[i]) / scale[i]));
            Ok(())
        };
        // Damped Gauss-Newton (the shared Levenberg-Marquardt driver, with a
        // forward-difference Jacobian of the residuals) from `q0`: the pose
        // reached.
        let schedule = crate::lm::Schedule {
            initial_lambda: 1e-3,
            up: 10.0,
            down: 1.0 / 3.0,
            min_lambda: 1e-9,
            max_lambda: 1e6,
            max_iterations: 100,
            tolerance: 1e-12,
            cost_floor: 0.0,
        };
        let solve = |data: &mut KinematicsData, q0: Vec<f64>| -> Result<Vec<f64>, RobotError> {
            let mut problem = ReadyPose {
                model: self,
                data,
                residual: &residual,
                r: Vec::new(),
                r_step: Vec::new(),
                normal: DMatrix::zeros(n, n),
                g: DVector::zeros(n),
                error: None,
            };
            let out = crate::lm::minimise(&mut problem, q0.clone(), &schedule);
            if let Some(e) = problem.error {
                return Err(e);
            }
            Ok(out.map_or(q0, |o| o.state))
        };
        // Several starts (the shoulder and the elbow each turned 0.7 rad
        // either way) find both elbow branches; the cheapest acceptable
        // pose wins.
        let mut starts = vec![start.to_vec()];
        for (i, d) in [(1, 0.7), (1, -0.7), (2, 0.7), (2, -0.7)] {
            let mut q = start.to_vec();
            q[i] = self.home_inside(i, q[i] + d);
            starts.push(q);
        }
        // Of the acceptable poses, the one nearest the target holding its
        // lowest frame past the shoulder highest (elbow up): the least
        // `(off - lowest) / L`.
        let mut best: Option<(Vec<f64>, f64)> = None;
        for q0 in starts {
            let q = solve(&mut data, q0)?;
            forward_kinematics(self, &mut data, &q)?;
            let down = -(data.base_T_tip.rotation * Vector3::z()).z;
            let off = (data.base_T_tip.translation.vector - target).norm();
            let lowest = data.base_T_link[shoulder + 1..].iter().map(|t| t.translation.z).fold(f64::INFINITY, f64::min);
            let acceptable = down > 25f64.to_radians().cos() && off < 0.3 * length && lowest > floor - 0.01;
            let score = (off - lowest) / length;
            if acceptable && best.as_ref().is_none_or(|(_, b)| score < *b - 1e-3) {
                best = Some((q, score));
            }
        }
        Ok(best.map(|(q, _)| q))
    }

    /// `base_T_tip(q)`. Allocates a workspace: for scripts and tests; the
    /// control loop uses [`forward_kinematics`].
    pub fn fk(&self, q: &[f64]) -> Result<Isometry3<f64>, RobotError> {
        let mut data = KinematicsData::new(self);
        forward_kinematics(self, &mut data, q)?;
        Ok(data.base_T_tip)
    }

    /// The tip Jacobian `J(q)` (6 x n, see [`tip_jacobian`]). Allocates.
    pub fn jacobian(&self, q: &[f64]) -> Result<DMatrix<f64>, RobotError> {
        let mut data = KinematicsData::new(self);
        forward_kinematics(self, &mut data, q)?;
        tip_jacobian(self, &mut data)?;
        Ok(data.jacobian)
    }
}

/// [`RobotModel::ready_pose`]'s least squares for the [`crate::lm`]
/// driver: residuals `r(q)` (tool down, tip on the target, frames above the
/// floor, a pull towards the start), their Jacobian by forward differences
/// (step 1e-7), the normal equations `(J^T J + lambda I) dq = -J^T r`, and
/// steps clamped inside the limits.
struct ReadyPose<'a, F> {
    model: &'a RobotModel,
    data: &'a mut KinematicsData,
    residual: &'a F,
    r: Vec<f64>,
    r_step: Vec<f64>,
    normal: DMatrix<f64>,
    g: DVector<f64>,
    /// The first kinematics error met (the driver sees an undefined cost).
    error: Option<RobotError>,
}

impl<F> crate::lm::Problem for ReadyPose<'_, F>
where
    F: Fn(&mut KinematicsData, &[f64], &mut Vec<f64>) -> Result<(), RobotError>,
{
    type State = Vec<f64>;
    type Step = DVector<f64>;

    fn cost(&mut self, q: &Vec<f64>) -> Option<f64> {
        match (self.residual)(self.data, q, &mut self.r) {
            Ok(()) => Some(self.r.iter().map(|x| x * x).sum()),
            Err(e) => {
                self.error.get_or_insert(e);
                None
            }
        }
    }

    /// The driver calls this after [`Self::cost`] at the same `q`, so
    /// `self.r` already holds `r(q)`.
    fn linearise(&mut self, q: &Vec<f64>) -> bool {
        let n = q.len();
        let h = 1e-7;
        let mut jac = DMatrix::zeros(self.r.len(), n);
        let mut trial = q.clone();
        for i in 0..n {
            trial.copy_from_slice(q);
            trial[i] += h;
            if let Err(e) = (self.residual)(self.data, &trial, &mut self.r_step) {
                self.error.get_or_insert(e);
                return false;
            }
            for (row, (a, b)) in self.r_step.iter().zip(&self.r).enumerate() {
                jac[(row, i)] = (a - b) / h;
            }
        }
        self.g = jac.transpose() * DVector::from_column_slice(&self.r);
        self.normal = jac.transpose() * &jac;
        true
    }

    fn solve(&mut self, lambda: f64) -> Option<DVector<f64>> {
        let mut normal = self.normal.clone();
        for i in 0..normal.nrows() {
            normal[(i, i)] += lambda;
        }
        normal.cholesky().map(|ch| ch.solve(&(-&self.g)))
    }

    fn apply(&self, q: &Vec<f64>, step: &DVector<f64>) -> Vec<f64> {
        q.iter().enumerate().map(|(i, x)| self.model.home_inside(i, x + step[i])).collect()
    }
}

/// The smallest singular value of the tip Jacobian a default home must
/// reach (m/rad for the linear rows).
pub const HOME_MIN_SINGULAR_VALUE: f64 = 0.15;

/// A robot's kinematic error in a simulated world (see
/// [`RobotModel::with_kinematic_error`]); all zero by default.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KinematicError {
    /// Encoder zero offset of every revolute joint, degrees (sign random).
    pub joint_offset_deg: f64,
    /// Position error of every joint origin, millimetres (direction random).
    pub link_mm: f64,
    /// Orientation error of every joint origin, degrees (axis random).
    pub link_deg: f64,
}

impl KinematicError {
    /// Checks that every field is finite and `>= 0`; errors with
    /// [`RobotError::InvalidJoint`] naming the field.
    pub fn validate(&self) -> Result<(), RobotError> {
        for (what, v) in
            [("joint_offset_deg", self.joint_offset_deg), ("link_mm", self.link_mm), ("link_deg", self.link_deg)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RobotError::InvalidJoint {
                    joint: what.to_string(),
                    why: format!("kinematic error {v} must be finite and >= 0"),
                });
            }
        }
        Ok(())
    }

    /// Whether every field is 0 (the true arm is the URDF's).
    pub fn is_zero(&self) -> bool {
        self.joint_offset_deg == 0.0 && self.link_mm == 0.0 && self.link_deg == 0.0
    }
}

/// The per-cycle workspace of one [`RobotModel`]: joint positions, every chain
/// link's pose and the tip Jacobian. Sized once by [`KinematicsData::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicsData {
    /// The configuration of the last [`forward_kinematics`] call.
    pub q: DVector<f64>,
    /// `base_T_link[i]` for every chain link `i` (root first, so
    /// `base_T_link[0] = I`).
    pub base_T_link: Vec<Isometry3<f64>>,
    /// `base_T_tip = base_T_link[last]`.
    pub base_T_tip: Isometry3<f64>,
    /// The geometric Jacobian at the tip, 6 x n, rows `[v; w]`, base frame.
    pub jacobian: DMatrix<f64>,
    fk_done: bool,
}

impl KinematicsData {
    /// A workspace sized for `model`, at no configuration yet.
    pub fn new(model: &RobotModel) -> Self {
        KinematicsData {
            q: DVector::zeros(model.dof()),
            base_T_link: vec![Isometry3::identity(); model.links.len()],
            base_T_tip: Isometry3::identity(),
            jacobian: DMatrix::zeros(6, model.dof()),
            fk_done: false,
        }
    }

    fn check(&self, model: &RobotModel) -> Result<(), RobotError> {
        check_len("workspace q", self.q.len(), model.dof())?;
        check_len("workspace link poses", self.base_T_link.len(), model.links.len())?;
        check_len("workspace Jacobian columns", self.jacobian.ncols(), model.dof())?;
        check_len("workspace Jacobian rows", self.jacobian.nrows(), 6)
    }
}

/// Forward kinematics: sets `data.q`, `data.base_T_link` for every chain link
/// and `data.base_T_tip`, from
/// `base_T_link[i + 1] = base_T_link[i] * parent_T_joint_i * M_i(q)`.
///
/// No allocation. Errors if `q` or `data` does not fit `model`, or `q` holds
/// a NaN or infinity (the workspace is then left unchanged).
///
/// # Example
///
/// A planar arm of two revolute joints about z, links of 0.5 m and 0.3 m:
/// the tip is at `(0.5 cos q1 + 0.3 cos(q1 + q2), 0.5 sin q1 + 0.3 sin(q1 + q2))`,
/// and the tip Jacobian's first column is `[-y, x, 0, 0, 0, 1]`.
///
/// ```
/// use vgrasp_core::robot::{forward_kinematics, tip_jacobian, KinematicsData, RobotModel};
/// let urdf = r#"<robot name="planar">
///   <link name="base"/><link name="upper"/><link name="tip"/>
///   <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
///     <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
///   <joint name="elbow" type="revolute"><parent link="upper"/><child link="tip"/>
///     <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
///   <link name="tcp"/>
///   <joint name="flange" type="fixed"><parent link="tip"/><child link="tcp"/><origin xyz="0.3 0 0"/></joint>
/// </robot>"#;
/// let model = RobotModel::from_urdf_str(urdf, "tcp").unwrap();
/// let mut data = KinematicsData::new(&model);
/// let q = [0.3, 0.4];
/// forward_kinematics(&model, &mut data, &q).unwrap();
/// let (x, y) = (0.5 * 0.3f64.cos() + 0.3 * 0.7f64.cos(), 0.5 * 0.3f64.sin() + 0.3 * 0.7f64.sin());
/// let p = data.base_T_tip.translation.vector;
/// assert!((p.x - x).abs() < 1e-12 && (p.y - y).abs() < 1e-12 && p.z.abs() < 1e-12);
/// tip_jacobian(&model, &mut data).unwrap();
/// let j0 = data.jacobian.column(0);
/// assert!((j0[0] + y).abs() < 1e-12 && (j0[1] - x).abs() < 1e-12 && (j0[5] - 1.0).abs() < 1e-12);
/// // The elbow's column: the tip about the elbow at (0.5 cos q1, 0.5 sin q1).
/// let j1 = data.jacobian.column(1);
/// assert!((j1[0] + 0.3 * 0.7f64.sin()).abs() < 1e-12 && (j1[1] - 0.3 * 0.7f64.cos()).abs() < 1e-12);
/// ```
pub fn forward_kinematics(model: &RobotModel, data: &mut KinematicsData, q: &[f64]) -> Result<(), RobotError> {
    data.check(model)?;
    check_len("q", q.len(), model.dof())?;
    if let Some(index) = q.iter().position(|x| !x.is_finite()) {
        return Err(RobotError::NotFinite { what: "q", index });
    }
    data.q.copy_from_slice(q);
    data.base_T_link[0] = Isometry3::identity();
    for (i, joint) in model.joints.iter().enumerate() {
        let qi = joint.q_index.map_or(0.0, |k| joint.scale * q[k] + joint.offset);
        data.base_T_link[i + 1] = data.base_T_link[i] * joint.parent_T_child(qi);
    }
    data.base_T_tip = data.base_T_link[model.joints.len()];
    data.fk_done = true;
    Ok(())
}

/// The geometric Jacobian at the tip, into `data.jacobian` (6 x n): the tip
/// screw `[v; w] = J qd`, reference point the tip origin, base coordinates,
/// linear rows first (column formulas in the module doc).
///
/// Prerequisite: [`forward_kinematics`] on the same `data`. No allocation.
pub fn tip_jacobian(model: &RobotModel, data: &mut KinematicsData) -> Result<(), RobotError> {
    data.check(model)?;
    if !data.fk_done {
        return Err(RobotError::NotComputed { what: "tip_jacobian", prerequisite: "forward_kinematics" });
    }
    let p_tip = data.base_T_tip.translation.vector;
    // Columns accumulate: a mimic follower adds its scaled column to its
    // leader's (d q_follower / d q_leader = scale).
    data.jacobian.fill(0.0);
    for (i, joint) in model.joints.iter().enumerate() {
        let Some(k) = joint.q_index else { continue };
        // The child frame's origin and the axis are invariant under the
        // joint's own motion, so they are read off base_T_link[i + 1].
        let base_T_child = &data.base_T_link[i + 1];
        let z = base_T_child.rotation * joint.axis.into_inner();
        let col = match joint.kind {
            JointKind::Revolute | JointKind::Continuous => {
                let v = z.cross(&(p_tip - base_T_child.translation.vector));
                Vector6::new(v.x, v.y, v.z, z.x, z.y, z.z)
            }
            JointKind::Prismatic => Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0),
            JointKind::Fixed => continue,
        };
        let mut column = data.jacobian.column_mut(k);
        column += col * joint.scale;
    }
    Ok(())
}

/// The URDF tree's index, child link -> joint, after checking that link
/// names are unique, `tip` is a link, every joint names existing links, no
/// link has two parents and exactly one link is a root.
fn tree_index<'a>(robot: &'a urdf_rs::Robot, tip: &str) -> Result<HashMap<&'a str, usize>, RobotError> {
    let mut link_set: HashMap<&str, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_set.insert(l.name.as_str(), i).is_some() {
            return Err(RobotError::InvalidTree { why: format!("link '{}' is defined twice", l.name) });
        }
    }
    if !link_set.contains_key(tip) {
        let known = robot.links.iter().map(|l| l.name.clone()).collect();
        return Err(RobotError::UnknownLink { name: tip.to_string(), known });
    }
    let mut parent_joint: HashMap<&str, usize> = HashMap::new();
    for (i, j) in robot.joints.iter().enumerate() {
        for end in [&j.parent.link, &j.child.link] {
            if !link_set.contains_key(end.as_str()) {
                return Err(RobotError::InvalidTree {
                    why: format!("joint '{}' refers to missing link '{end}'", j.name),
                });
            }
        }
        if parent_joint.insert(j.child.link.as_str(), i).is_some() {
            return Err(RobotError::InvalidTree { why: format!("link '{}' is the child of two joints", j.child.link) });
        }
    }
    let roots: Vec<&str> =
        robot.links.iter().map(|l| l.name.as_str()).filter(|n| !parent_joint.contains_key(n)).collect();
    if roots.len() != 1 {
        return Err(RobotError::InvalidTree {
            why: format!(
                "expected exactly one root link (a link no joint has as child), found {}: [{}]",
                roots.len(),
                roots.join(", ")
            ),
        });
    }
    Ok(parent_joint)
}

/// The root link and the joints from it to `tip` (root side first), walking
/// up from the tip; a cycle is an error.
fn chain_to(
    robot: &urdf_rs::Robot,
    parent_joint: &HashMap<&str, usize>,
    tip: &str,
) -> Result<(String, Vec<usize>), RobotError> {
    let mut chain: Vec<usize> = Vec::new();
    let mut link = tip;
    while let Some(&ji) = parent_joint.get(link) {
        if chain.len() > robot.joints.len() {
            return Err(RobotError::InvalidTree { why: format!("cycle through link '{link}'") });
        }
        chain.push(ji);
        link = robot.joints[ji].parent.link.as_str();
    }
    chain.reverse();
    Ok((link.to_string(), chain))
}

/// Every link's collision and visual geometry (meshes resolved against
/// `dir`, see [`RobotModel::from_urdf_file`]), with its chain index when the
/// link is on the chain; unusable items are skipped with a warning.
fn link_geometry(
    robot: &urdf_rs::Robot,
    chain: &[String],
    dir: &Path,
    warnings: &mut Vec<String>,
) -> Vec<LinkGeometry> {
    let mut geometry = Vec::new();
    // Missing meshes, one warning per package (or folder): which files, and
    // where the first was looked for.
    let mut missing: std::collections::BTreeMap<String, (Vec<String>, Vec<PathBuf>)> = Default::default();
    for l in &robot.links {
        let chain_link = chain.iter().position(|c| c == &l.name);
        let items = l
            .collision
            .iter()
            .map(|c| (GeometryRole::Collision, &c.origin, &c.geometry))
            .chain(l.visual.iter().map(|v| (GeometryRole::Visual, &v.origin, &v.geometry)));
        for (role, origin, geom) in items {
            let Some(link_T_geom) = pose_from_urdf(origin) else {
                warnings.push(format!("link '{}': geometry with a non-finite <origin> skipped", l.name));
                continue;
            };
            let shape = match geom {
                urdf_rs::Geometry::Box { size } => Shape::Box { size: Vector3::from(size.0) },
                urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder { radius: *radius, length: *length },
                urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule { radius: *radius, length: *length },
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let (path, found, tried) = resolve_mesh(filename, dir);
                    if !found {
                        let source = filename.strip_prefix("package://").map_or_else(
                            || "the URDF's folder".to_string(),
                            |r| format!("package '{}'", r.split('/').next().unwrap_or(r)),
                        );
                        let entry = missing.entry(source).or_insert_with(|| (Vec::new(), tried.clone()));
                        entry.0.push(filename.clone());
                    }
                    Shape::Mesh {
                        filename: filename.clone(),
                        path,
                        scale: scale.map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0)),
                        found,
                    }
                }
            };
            geometry.push(LinkGeometry { link: l.name.clone(), chain_link, role, link_T_geom, shape });
        }
    }
    for (source, (mut files, tried)) in missing {
        files.sort();
        files.dedup();
        let tried: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
        warnings.push(format!(
            "{} mesh file(s) of {source} not found ({}{}); looked in: {}; kinematics unaffected",
            files.len(),
            files.iter().take(3).cloned().collect::<Vec<_>>().join(", "),
            if files.len() > 3 { ", ..." } else { "" },
            if tried.is_empty() { "nowhere (no search path)".to_string() } else { tried.join(", ") }
        ));
    }
    geometry
}

/// The twist `[v; w]` taking `a` to `b` to first order, as used to check the
/// Jacobian: `v = p_b - p_a`, `w = log(R_b R_a^T)` (base-frame angular part).
pub fn pose_difference(base_T_a: &Isometry3<f64>, base_T_b: &Isometry3<f64>) -> Vector6<f64> {
    let dv = base_T_b.translation.vector - base_T_a.translation.vector;
    let dr = Isometry3::from_parts(Translation3::identity(), base_T_b.rotation * base_T_a.rotation.inverse());
    let w = se3::log(&dr).fixed_rows::<3>(3).into_owned();
    Vector6::new(dv.x, dv.y, dv.z, w.x, w.y, w.z)
}

/// URDF `<origin xyz rpy>`: fixed-axis roll-pitch-yaw, `R = Rz(y) Ry(p) Rx(r)`.
/// `None` if a value is not finite.
pub fn urdf_pose(xyz: [f64; 3], rpy: [f64; 3]) -> Option<Isometry3<f64>> {
    if !xyz.iter().chain(&rpy).all(|v| v.is_finite()) {
        return None;
    }
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy[2])
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy[1])
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy[0]);
    Some(Isometry3::from_parts(Translation3::from(Vector3::from(xyz)), r))
}

fn pose_from_urdf(p: &urdf_rs::Pose) -> Option<Isometry3<f64>> {
    urdf_pose(p.xyz.0, p.rpy.0)
}

fn check_len(what: &'static str, got: usize, expected: usize) -> Result<(), RobotError> {
    if got == expected {
        Ok(())
    } else {
        Err(RobotError::SizeMismatch { what, got, expected })
    }
}

/// Resolves a mesh filename against the URDF's folder (rules in
/// [`RobotModel::from_urdf_file`]). Returns the path and whether it exists.
/// The folders a ROS package `pkg` may live in, as ROS resolves
/// `package://pkg/...`, in order: each `ROS_PACKAGE_PATH` root holding
/// `pkg/` (or being it), each `AMENT_PREFIX_PATH` prefix's `share/pkg`,
/// then walking up from the URDF's folder `dir`: an ancestor named `pkg`,
/// an ancestor whose `package.xml` is named `pkg`, or an ancestor's `pkg/`.
pub fn package_roots(pkg: &str, dir: &Path) -> Vec<PathBuf> {
    let mut roots = Vec::new();
    if let Some(paths) = std::env::var_os("ROS_PACKAGE_PATH") {
        for root in std::env::split_paths(&paths) {
            roots.push(root.join(pkg));
            if package_name(&root).as_deref() == Some(pkg) {
                roots.push(root);
            }
        }
    }
    if let Some(paths) = std::env::var_os("AMENT_PREFIX_PATH") {
        roots.extend(std::env::split_paths(&paths).map(|prefix| prefix.join("share").join(pkg)));
    }
    let start = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
    let start = start.canonicalize().unwrap_or_else(|_| start.to_path_buf());
    for a in start.ancestors() {
        if a.file_name().is_some_and(|n| n == pkg) || package_name(a).as_deref() == Some(pkg) {
            roots.push(a.to_path_buf());
        }
        roots.push(a.join(pkg));
    }
    roots
}

/// The `<name>` of the `package.xml` in `dir`, if there is one.
fn package_name(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("package.xml")).ok()?;
    let start = text.find("<name>")? + "<name>".len();
    let end = text[start..].find("</name>")? + start;
    Some(text[start..end].trim().to_string())
}

/// Where a URDF mesh `filename` is: `package://PKG/rest` through
/// [`package_roots`], `file:///abs` as `/abs`, a relative name against the
/// URDF's folder `dir`. Returns the path (the first tried if none exists),
/// whether it exists, and every path tried.
fn resolve_mesh(filename: &str, dir: &Path) -> (PathBuf, bool, Vec<PathBuf>) {
    let candidates: Vec<PathBuf> = if let Some(rest) = filename.strip_prefix("package://") {
        match rest.split_once('/') {
            Some((pkg, rel)) => package_roots(pkg, dir).into_iter().map(|root| root.join(rel)).collect(),
            None => vec![dir.join(rest)],
        }
    } else if let Some(abs) = filename.strip_prefix("file://") {
        vec![PathBuf::from(abs)]
    } else if filename.starts_with("http://") || filename.starts_with("https://") {
        return (PathBuf::from(filename), false, vec![PathBuf::from(filename)]);
    } else {
        vec![dir.join(filename)]
    };
    match candidates.iter().find(|c| c.is_file()) {
        Some(c) => (c.clone(), true, candidates.clone()),
        None => (candidates.first().cloned().unwrap_or_else(|| dir.join(filename)), false, candidates),
    }
}

/// Whether `xml` holds a `<xacro:...>` element outside `<!-- -->` comments.
fn has_xacro_element(xml: &str) -> bool {
    let mut rest = xml;
    loop {
        let (text, after) = match rest.find("<!--") {
            Some(i) => (&rest[..i], Some(&rest[i + 4..])),
            None => (rest, None),
        };
        if text.contains("<xacro:") {
            return true;
        }
        // An unterminated comment runs to the end of the file.
        match after.and_then(|a| a.find("-->").map(|j| &a[j + 3..])) {
            Some(next) => rest = next,
            None => return false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The UR5e's limits are +-2 pi: mid-limits is all zeros, the arm
    /// stretched out with its wrist axes aligned, a singularity. Every arm's
    /// default home is a ready pose instead: inside its limits with margins,
    /// non-singular, tool down in front of the base, nothing near the floor.
    #[test]
    fn xacro_elements_count_outside_comments_only() {
        assert!(has_xacro_element("<robot><xacro:include filename=\"a.xacro\"/></robot>"));
        assert!(!has_xacro_element("<robot xmlns:xacro=\"http://ros.org/wiki/xacro\"><link name=\"a\"/></robot>"));
        // example-robot-data's Talos arm keeps xacro lines commented out.
        assert!(!has_xacro_element("<robot><!-- <xacro:gripper name=\"g\"/> --><link name=\"a\"/></robot>"));
        assert!(has_xacro_element("<robot><!-- a --><xacro:macro name=\"m\"/><!-- b --></robot>"));
        assert!(!has_xacro_element("<robot><!-- <xacro:never closed"));
    }

    #[test]
    fn the_default_home_is_a_ready_pose() {
        let ur = load("ur5e.urdf", "tool0");
        assert!(ur.manipulability(&[0.0; 6]).unwrap() < 1e-6);
        for (file, tip, _, _) in ARMS {
            let arm = load(file, tip);
            let home = arm.default_home().unwrap();
            assert!(arm.within_limits(&home), "{file}: {home:?}");
            let sigma = arm.manipulability(&home).unwrap();
            assert!(sigma >= HOME_MIN_SINGULAR_VALUE, "{file}: {sigma} at {home:?}");
            let (lo, hi) = (arm.lower_limits(), arm.upper_limits());
            for i in 0..arm.dof() {
                let margin = if (hi[i] - lo[i]).is_finite() { 0.1 * (hi[i] - lo[i]) } else { 0.0 };
                assert!(home[i] >= lo[i] + margin - 1e-12 && home[i] <= hi[i] - margin + 1e-12, "{file} joint {i}");
            }
            let mut data = KinematicsData::new(&arm);
            forward_kinematics(&arm, &mut data, &home).unwrap();
            let tip = data.base_T_tip;
            let down = -(tip.rotation * Vector3::z()).z;
            assert!(down > 0.99, "{file}: tool z {:?}", tip.rotation * Vector3::z());
            let p = tip.translation.vector;
            assert!(p.x > 0.25 && p.y.abs() < 0.02 && p.z > 0.25, "{file}: tip at {p:?}");
            // Nothing past the shoulder dips towards the mounting surface.
            assert!(data.base_T_link[3..].iter().all(|t| t.translation.z > 0.1), "{file}");
        }
        // The UR arms fold the elbow (the middle of the limits stretches
        // them out; a UR10 stopped at the first non-singular point had the
        // grasp of scripts/grasp_arm.rhai out of reach).
        for file in ["ur5e.urdf", "ur10e.urdf"] {
            let home = load(file, "tool0").default_home().unwrap();
            assert!(home[2].abs() > 1.2, "{file}: elbow {}", home[2]);
        }
        // Too few joints for a ready pose: the middle of the limits, moved
        // off singularities as far as two joints can.
        let toy = RobotModel::from_urdf_str(&two_link(""), "tip").unwrap();
        assert!(toy.within_limits(&toy.default_home().unwrap()));
    }

    use nalgebra::{Matrix4, Vector3};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn robots_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots")
    }

    /// The arms of `robots/`: file, tip, DOF and the home configuration
    /// documented in `robots/README.md`.
    const ARMS: [(&str, &str, usize, &[f64]); 6] = [
        ("ur5e.urdf", "tool0", 6, &[0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0]),
        ("panda.urdf", "panda_hand_tcp", 7, &[0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4]),
        ("iiwa14.urdf", "tool0", 7, &[0.0, PI / 6.0, 0.0, -FRAC_PI_2, 0.0, PI / 3.0, 0.0]),
        ("ur10e.urdf", "tool0", 6, &[0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0]),
        ("gen3.urdf", "end_effector_link", 7, &[0.0, 25.0 * DEG, PI, -95.0 * DEG, 0.0, -60.0 * DEG, -FRAC_PI_2]),
        ("xarm7.urdf", "link_eef", 7, &[0.0, -10.0 * DEG, 0.0, 40.0 * DEG, 0.0, 50.0 * DEG, 0.0]),
    ];
    const DEG: f64 = PI / 180.0;

    fn load(file: &str, tip: &str) -> RobotModel {
        RobotModel::from_urdf_file(robots_dir().join(file), tip).unwrap_or_else(|e| panic!("{file}: {e}"))
    }

    /// A random configuration inside the limits (continuous joints in
    /// [-pi, pi]).
    fn random_q(model: &RobotModel, rng: &mut StdRng) -> Vec<f64> {
        model
            .lower_limits()
            .iter()
            .zip(model.upper_limits())
            .map(|(lo, hi)| {
                let (lo, hi) = (lo.max(-PI), hi.min(PI));
                if lo < hi {
                    rng.random_range(lo..hi)
                } else {
                    lo
                }
            })
            .collect()
    }

    fn dh_standard(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
        let (ct, st) = (theta.cos(), theta.sin());
        let (ca, sa) = (alpha.cos(), alpha.sin());
        Matrix4::new(ct, -st * ca, st * sa, a * ct, st, ct * ca, -ct * sa, a * st, 0.0, sa, ca, d, 0.0, 0.0, 0.0, 1.0)
    }

    fn two_link(extra: &str) -> String {
        format!(
            r#"<robot name="toy">
              <link name="base"/><link name="l1"/><link name="tip"/>
              <joint name="j1" type="revolute">
                <parent link="base"/><child link="l1"/>
                <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
                <limit lower="-2" upper="2" effort="1" velocity="1.5"/>
              </joint>
              <joint name="j2" type="prismatic">
                <parent link="l1"/><child link="tip"/>
                <origin xyz="0.2 0 0" rpy="0 0.3 0"/><axis xyz="2 0 0"/>
                <limit lower="0" upper="0.5" effort="1" velocity="0.25"/>
              </joint>
              {extra}
            </robot>"#
        )
    }

    #[test]
    fn urdf_rpy_is_fixed_axis_roll_pitch_yaw() {
        let (r, p, y) = (0.3, -0.7, 1.1);
        let pose = urdf_pose([0.0; 3], [r, p, y]).unwrap();
        let rx = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), r);
        let ry = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), p);
        let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), y);
        let expected = rz * ry * rx;
        let got = pose.rotation.to_rotation_matrix();
        assert!((got.matrix() - expected.matrix()).norm() < 1e-15);
        assert!(urdf_pose([f64::NAN, 0.0, 0.0], [0.0; 3]).is_none());
    }

    /// The UR5e's base_link -> tool0 equals the published standard DH chain
    /// after the URDF's fixed 180 deg yaw between base_link and the DH base
    /// (base_link_inertia).
    #[test]
    fn ur5e_fk_matches_universal_robots_dh() {
        ur_fk_matches_dh(
            "ur5e.urdf",
            [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996],
            [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
        );
    }

    /// The UR10e from its own published table, the same way.
    #[test]
    fn ur10e_fk_matches_universal_robots_dh() {
        ur_fk_matches_dh(
            "ur10e.urdf",
            [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655],
            [0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0],
        );
    }

    fn ur_fk_matches_dh(file: &str, d: [f64; 6], a: [f64; 6]) {
        let arm = load(file, "tool0");
        assert_eq!(arm.root_link(), "base_link");
        let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let base_link_T_dh_base =
            Matrix4::new(-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let mut rng = StdRng::seed_from_u64(7);
        let mut data = KinematicsData::new(&arm);
        for _ in 0..50 {
            let q: Vec<f64> = (0..6).map(|_| rng.random_range(-PI..PI)).collect();
            let mut t = base_link_T_dh_base;
            for i in 0..6 {
                t *= dh_standard(q[i], d[i], a[i], alpha[i]);
            }
            forward_kinematics(&arm, &mut data, &q).unwrap();
            let diff = (data.base_T_tip.to_homogeneous() - t).norm();
            assert!(diff < 1e-12, "q = {q:?}: |FK - DH| = {diff}");
        }
        // The published zero pose: arm stretched along the DH base's -x
        // (base_link is turned a half turn about z from it).
        let t0 = arm.fk(&[0.0; 6]).unwrap();
        let expected = Vector3::new(-a[1] - a[2], d[3] + d[5], d[0] - d[4]);
        assert!((t0.translation.vector - expected).norm() < 1e-12, "{file}: {}", t0.translation.vector);
    }

    /// Kinova's classic DH table for the Gen3 7-DOF (user guide): the base
    /// row `Rx(pi)`, then `Rz(q_i + offset_i) Tz(d_i) Rx(alpha_i)` with
    /// a = 0, written here independently of the URDF's joint origins.
    #[test]
    fn gen3_fk_matches_kinova_dh() {
        let arm = load("gen3.urdf", "end_effector_link");
        let d = [
            -(0.1564 + 0.1284),
            -(0.0054 + 0.0064),
            -(0.2104 + 0.2104),
            -(0.0064 + 0.0064),
            -(0.2084 + 0.1059),
            0.0,
            -(0.1059 + 0.0615),
        ];
        let alpha = [FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, PI];
        let offset = [0.0, PI, PI, PI, PI, PI, PI];
        let base_T_dh_base = dh_standard(0.0, 0.0, 0.0, PI);
        let mut rng = StdRng::seed_from_u64(11);
        for _ in 0..50 {
            // Continuous joints too: beyond a full turn either way.
            let q: Vec<f64> = (0..7)
                .map(|i| if i % 2 == 0 { rng.random_range(-7.0..7.0) } else { random_q(&arm, &mut rng)[i] })
                .collect();
            let mut t = base_T_dh_base;
            for i in 0..7 {
                t *= dh_standard(q[i] + offset[i], d[i], 0.0, alpha[i]);
            }
            let diff = (arm.fk(&q).unwrap().to_homogeneous() - t).norm();
            assert!(diff < 1e-12, "q = {q:?}: |FK - DH| = {diff}");
        }
        // At q = 0 the arm stands straight up: the interface frame is the
        // base frame lifted by the link lengths and shifted sideways by the
        // two 12 mm actuator offsets of joints 2 and 4.
        let t0 = arm.fk(&[0.0; 7]).unwrap();
        let up = -(d[0] + d[2] + d[4] + d[6]);
        let side = d[1] + d[3];
        assert!((t0.translation.vector - Vector3::new(0.0, side, up)).norm() < 1e-12, "{}", t0.translation.vector);
        assert!(t0.rotation.angle() < 1e-12);
        assert!((up - 1.1873).abs() < 1e-12 && (side + 0.0246).abs() < 1e-12);
    }

    /// UFACTORY's modified (Craig) DH table for the xArm 7:
    /// `Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i) Tz(d_i)`.
    #[test]
    fn xarm7_fk_matches_ufactory_modified_dh() {
        let arm = load("xarm7.urdf", "link_eef");
        let a = [0.0, 0.0, 0.0, 0.0525, 0.0775, 0.0, 0.076];
        let d = [0.267, 0.0, 0.293, 0.0, 0.3425, 0.0, 0.097];
        let alpha = [0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2];
        let modified = |i: usize, q: f64| {
            let rx = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), alpha[i]).to_homogeneous();
            let tx = Matrix4::new_translation(&Vector3::new(a[i], 0.0, 0.0));
            let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), q).to_homogeneous();
            let tz = Matrix4::new_translation(&Vector3::new(0.0, 0.0, d[i]));
            rx * tx * rz * tz
        };
        let mut rng = StdRng::seed_from_u64(13);
        for _ in 0..50 {
            let q = random_q(&arm, &mut rng);
            let t = (0..7).fold(Matrix4::identity(), |t, i| t * modified(i, q[i]));
            let diff = (arm.fk(&q).unwrap().to_homogeneous() - t).norm();
            assert!(diff < 1e-12, "q = {q:?}: |FK - DH| = {diff}");
        }
        // The manual's initial position: flange at (206, 0, 120.5) mm,
        // pointing straight down.
        let t0 = arm.fk(&[0.0; 7]).unwrap();
        assert!((t0.translation.vector - Vector3::new(0.206, 0.0, 0.1205)).norm() < 1e-12, "{}", t0.translation.vector);
        assert!((t0.rotation * Vector3::z() + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn panda_and_iiwa_zero_poses_match_published_dimensions() {
        let panda = load("panda.urdf", "panda_link8");
        let t = panda.fk(&[0.0; 7]).unwrap();
        assert!((t.translation.vector - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12);
        // Flange z points down at q = 0 (x up the flange, Franka's figure).
        assert!((t.rotation * Vector3::z() + Vector3::z()).norm() < 1e-12);
        let iiwa = load("iiwa14.urdf", "tool0");
        let t = iiwa.fk(&[0.0; 7]).unwrap();
        assert!((t.translation.vector - Vector3::new(0.0, 0.0, 1.306)).norm() < 1e-12);
        assert!(t.rotation.angle() < 1e-12);
    }

    /// Central finite differences of FK, column by column: linear part from
    /// the tip origin, angular part from log(R(q+h) R(q-h)^T).
    fn check_jacobian_fd(arm: &RobotModel, q: &[f64]) {
        let j = arm.jacobian(q).unwrap();
        assert_eq!(j.shape(), (6, arm.dof()));
        let h = 1e-6;
        for k in 0..arm.dof() {
            let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
            qp[k] += h;
            qm[k] -= h;
            let fd = pose_difference(&arm.fk(&qm).unwrap(), &arm.fk(&qp).unwrap()) / (2.0 * h);
            let err = (j.column(k) - fd).norm();
            assert!(err < 1e-6, "{}: column {k} at q = {q:?}: |J - FD| = {err}", arm.name);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences_on_every_arm() {
        let mut rng = StdRng::seed_from_u64(11);
        for (file, tip, _, home) in ARMS {
            let arm = load(file, tip);
            check_jacobian_fd(&arm, home);
            for _ in 0..10 {
                let q = random_q(&arm, &mut rng);
                check_jacobian_fd(&arm, &q);
            }
        }
        // A chain with a prismatic joint, and the Panda to one finger.
        let toy = RobotModel::from_urdf_str(&two_link(""), "tip").unwrap();
        check_jacobian_fd(&toy, &[0.4, 0.1]);
        let finger = load("panda.urdf", "panda_leftfinger");
        for _ in 0..5 {
            let q = random_q(&finger, &mut rng);
            check_jacobian_fd(&finger, &q);
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn every_arm_loads_with_limits_and_a_good_home() {
        for (file, tip, dof, home) in ARMS {
            let arm = load(file, tip);
            assert_eq!(arm.dof(), dof, "{file}");
            assert_eq!(arm.tip_link(), tip);
            assert_eq!(arm.joint_names().len(), dof);
            assert_eq!(arm.lower_limits().len(), dof);
            assert_eq!(arm.upper_limits().len(), dof);
            assert_eq!(arm.velocity_limits().len(), dof);
            assert!(arm.warnings().is_empty(), "{file}: {:?}", arm.warnings());
            for i in 0..dof {
                let (lo, hi, v) = (arm.lower_limits()[i], arm.upper_limits()[i], arm.velocity_limits()[i]);
                assert!(v.is_finite() && v > 0.0, "{file} joint {i}");
                let joint = arm.joints().iter().find(|j| j.name == arm.joint_names()[i]).unwrap();
                if joint.kind == JointKind::Continuous {
                    assert!(lo == f64::NEG_INFINITY && hi == f64::INFINITY, "{file} joint {i}");
                    continue;
                }
                assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{file} joint {i}");
                // Home stays at least 10 % of the range away from each limit.
                let margin = 0.1 * (hi - lo);
                assert!(
                    home[i] > lo + margin && home[i] < hi - margin,
                    "{file}: home joint {i} = {} near limits [{lo}, {hi}]",
                    home[i]
                );
            }
            assert!(arm.within_limits(home));
            let t = arm.fk(home).unwrap();
            assert!(t.to_homogeneous().iter().all(|x| x.is_finite()));
            // Non-singular home: det(J J^T) of the (scale-balanced) Jacobian
            // well away from zero. LU, not SVD (see servo's tests).
            let j = arm.jacobian(home).unwrap();
            let jjt = &j * j.transpose();
            let det = jjt.lu().determinant();
            assert!(det > 1e-4, "{file}: det(J J^T) = {det} at home");
            // Every chain link has collision primitives or is a bare frame.
            assert!(arm.geometry().iter().all(|g| !matches!(g.shape, Shape::Mesh { .. })));
        }
    }

    #[test]
    fn panda_fingers_are_off_the_chain() {
        let arm = load("panda.urdf", "panda_hand_tcp");
        assert_eq!(arm.dof(), 7);
        assert!(arm.joint_names().iter().all(|n| !n.contains("finger")));
        assert_eq!(arm.links().len(), arm.joints().len() + 1);
        assert_eq!(arm.root_link(), "panda_link0");
        let finger_geom: Vec<_> = arm.geometry().iter().filter(|g| g.link.contains("finger")).collect();
        assert_eq!(finger_geom.len(), 2);
        assert!(finger_geom.iter().all(|g| g.chain_link.is_none()));
        let hand = arm.geometry().iter().find(|g| g.link == "panda_hand").unwrap();
        assert_eq!(arm.links()[hand.chain_link.unwrap()], "panda_hand");
        // To the left finger, its prismatic joint joins the chain...
        let left = load("panda.urdf", "panda_leftfinger");
        assert_eq!(left.dof(), 8);
        assert_eq!(left.joints().last().unwrap().kind, JointKind::Prismatic);
        assert_eq!(left.upper_limits()[7], 0.04);
        // ...and the right finger mimics it: an error on the chain.
        let err = RobotModel::from_urdf_file(robots_dir().join("panda.urdf"), "panda_rightfinger").unwrap_err();
        assert!(
            matches!(&err, RobotError::MimicOnChain { joint, mimics, .. }
                if joint == "panda_finger_joint2" && mimics == "panda_finger_joint1"),
            "{err}"
        );
    }

    #[test]
    fn prismatic_joint_fk() {
        let toy = RobotModel::from_urdf_str(&two_link(""), "tip").unwrap();
        assert_eq!(toy.dof(), 2);
        assert_eq!(toy.joints()[1].kind, JointKind::Prismatic);
        // Axis "2 0 0" is normalised.
        assert!((toy.joints()[1].axis.into_inner() - Vector3::x()).norm() < 1e-15);
        assert_eq!(toy.velocity_limits(), &[1.5, 0.25]);
        let (q1, s) = (0.5, 0.2);
        let t = toy.fk(&[q1, s]).unwrap();
        // base_T_tip = Tz(0.3) Rz(q1) Tx(0.2) Ry(0.3) Tx(s).
        let along = Vector3::new(0.3f64.cos(), 0.0, -0.3f64.sin()) * s;
        let local = Vector3::new(0.2, 0.0, 0.0) + along;
        let expected =
            Vector3::new(0.0, 0.0, 0.3) + nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), q1) * local;
        assert!((t.translation.vector - expected).norm() < 1e-15);
        let j = toy.jacobian(&[q1, s]).unwrap();
        let z = t.rotation * Vector3::x();
        assert!((j.fixed_view::<3, 1>(0, 1) - z).norm() < 1e-15);
        assert!(j.fixed_view::<3, 1>(3, 1).norm() == 0.0);
    }

    #[test]
    fn unknown_link_lists_the_links() {
        let err = RobotModel::from_urdf_str(&two_link(""), "flange").unwrap_err();
        match &err {
            RobotError::UnknownLink { name, known } => {
                assert_eq!(name, "flange");
                assert_eq!(known, &["base", "l1", "tip"]);
            }
            other => panic!("{other}"),
        }
        let msg = err.to_string();
        assert!(msg.contains("flange") && msg.contains("base, l1, tip"), "{msg}");
    }

    /// A mimic follower (`q_m = -0.5 q_1 + 0.1`, revolute about a tilted
    /// axis) moves with its leader: FK matches the chain written out, and
    /// the Jacobian (the follower's column folded into its leader's, times
    /// the multiplier) matches central differences of FK.
    #[test]
    fn mimic_joints_follow_their_leader_and_their_jacobian_is_exact() {
        let xml = two_link(
            r#"<link name="t2"/>
            <joint name="jm" type="revolute"><parent link="tip"/><child link="t2"/>
              <origin xyz="0.1 0.05 0" rpy="0.2 0 0"/><axis xyz="0 1 1"/>
              <limit lower="-1" upper="1" velocity="1" effort="1"/>
              <mimic joint="j1" multiplier="-0.5" offset="0.1"/></joint>"#,
        );
        let arm = RobotModel::from_urdf_str(&xml, "t2").unwrap();
        assert_eq!(arm.dof(), 2);
        let q = [0.7, 0.2];
        // Written out: j1 (q1), j2 (q2), jm (-0.5 q1 + 0.1).
        let plain = two_link(
            r#"<link name="t2"/>
            <joint name="jm" type="revolute"><parent link="tip"/><child link="t2"/>
              <origin xyz="0.1 0.05 0" rpy="0.2 0 0"/><axis xyz="0 1 1"/>
              <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>"#,
        );
        let free = RobotModel::from_urdf_str(&plain, "t2").unwrap();
        let expected = free.fk(&[q[0], q[1], -0.5 * q[0] + 0.1]).unwrap();
        let got = arm.fk(&q).unwrap();
        assert!((got.to_homogeneous() - expected.to_homogeneous()).amax() < 1e-12);
        let j = arm.jacobian(&q).unwrap();
        let h = 1e-6;
        for k in 0..2 {
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let (tp, tm) = (arm.fk(&qp).unwrap(), arm.fk(&qm).unwrap());
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                assert!((j[(r, k)] - v[r]).abs() < 1e-7, "linear row {r}, column {k}: {} vs {}", j[(r, k)], v[r]);
                assert!(
                    (j[(r + 3, k)] - w[r]).abs() < 1e-7,
                    "angular row {r}, column {k}: {} vs {}",
                    j[(r + 3, k)],
                    w[r]
                );
            }
        }
    }

    #[test]
    fn unsupported_chain_joints_error_and_off_chain_ones_are_ignored() {
        let mimic = r#"<link name="t2"/>
            <joint name="jm" type="revolute"><parent link="tip"/><child link="t2"/>
              <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/>
              <mimic joint="j1" multiplier="2"/></joint>"#;
        let xml = two_link(mimic);
        // A follower of a chain joint is no new variable.
        assert_eq!(RobotModel::from_urdf_str(&xml, "t2").unwrap().dof(), 2);
        // A follower of a joint off the chain (or of nothing) is refused.
        let orphan = two_link(&mimic.replace("joint=\"j1\"", "joint=\"elsewhere\""));
        assert!(matches!(RobotModel::from_urdf_str(&orphan, "t2"), Err(RobotError::MimicOnChain { .. })));
        // The mimic joint is past the tip: ignored.
        assert_eq!(RobotModel::from_urdf_str(&xml, "tip").unwrap().dof(), 2);
        for (kind, name) in [("floating", "floating"), ("planar", "planar")] {
            let extra = format!(
                r#"<link name="t2"/><joint name="jf" type="{kind}">
                   <parent link="tip"/><child link="t2"/></joint>"#
            );
            let xml = two_link(&extra);
            let err = RobotModel::from_urdf_str(&xml, "t2").unwrap_err();
            assert!(
                matches!(&err, RobotError::UnsupportedJoint { joint, kind, .. }
                    if joint == "jf" && *kind == name),
                "{err}"
            );
            assert_eq!(RobotModel::from_urdf_str(&xml, "l1").unwrap().dof(), 1);
        }
        let zero_axis = two_link("").replace(r#"<axis xyz="2 0 0"/>"#, r#"<axis xyz="0 0 0"/>"#);
        let err = RobotModel::from_urdf_str(&zero_axis, "tip").unwrap_err();
        assert!(matches!(&err, RobotError::InvalidJoint { joint, .. } if joint == "j2"), "{err}");
        // A continuous joint is unbounded.
        let cont = two_link("").replace(r#"type="revolute""#, r#"type="continuous""#);
        let m = RobotModel::from_urdf_str(&cont, "tip").unwrap();
        assert_eq!(m.lower_limits()[0], f64::NEG_INFINITY);
        assert_eq!(m.upper_limits()[0], f64::INFINITY);
        assert!(m.within_limits(&[100.0, 0.1]));
    }

    #[test]
    fn malformed_or_missing_files_error_clearly() {
        let err = RobotModel::from_urdf_str("<robot name='x'><link name=", "tip").unwrap_err();
        assert!(matches!(err, RobotError::Malformed { .. }), "{err}");
        let err = RobotModel::from_urdf_str("not xml at all", "tip").unwrap_err();
        assert!(matches!(err, RobotError::Malformed { .. }), "{err}");
        let missing = robots_dir().join("no_such_arm.urdf");
        let err = RobotModel::from_urdf_file(&missing, "tool0").unwrap_err();
        assert!(matches!(&err, RobotError::Io { path, .. } if *path == missing));
        assert!(err.to_string().contains("no_such_arm.urdf"), "{err}");
        // A file that does not parse names its path.
        let dir = std::env::temp_dir().join(format!("vgrasp-robot-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.urdf");
        std::fs::write(&bad, "<robot><joint name='j' type='revolute'></robot>").unwrap();
        let err = RobotModel::from_urdf_file(&bad, "tip").unwrap_err();
        assert!(err.to_string().contains("bad.urdf"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
        // Two roots.
        let xml = two_link(r#"<link name="orphan"/>"#);
        assert!(matches!(RobotModel::from_urdf_str(&xml, "tip"), Err(RobotError::InvalidTree { .. })));
    }

    /// A URDF whose meshes are missing still loads for kinematics, with one
    /// warning per package; `package://` resolves as ROS does, here by
    /// walking up from the URDF to the folder whose package.xml names the
    /// package (the ROS layout `PKG/urdf/x.urdf`, `PKG/meshes/...`, with the
    /// folder itself named otherwise).
    #[test]
    fn missing_mesh_warns_but_loads() {
        let root = std::env::temp_dir().join(format!("vgrasp-robot-mesh-{}", std::process::id()));
        let dir = root.join("src_checkout");
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        std::fs::create_dir_all(dir.join("urdf")).unwrap();
        std::fs::write(dir.join("package.xml"), "<package><name>toy_description</name></package>").unwrap();
        std::fs::write(dir.join("meshes/present.stl"), "solid x\nendsolid x\n").unwrap();
        let extra = r#"<link name="deco">
              <visual><geometry><mesh filename="package://toy_description/meshes/present.stl"/></geometry></visual>
              <collision><origin xyz="0 0 0.1"/>
                <geometry><mesh filename="package://toy_description/meshes/absent.stl" scale="2 2 2"/></geometry></collision>
            </link>
            <joint name="jd" type="fixed"><parent link="tip"/><child link="deco"/></joint>"#;
        let path = dir.join("urdf/toy.urdf");
        std::fs::write(&path, two_link(extra)).unwrap();
        let m = RobotModel::from_urdf_file(&path, "deco").unwrap();
        std::fs::remove_dir_all(&root).ok();
        assert_eq!(m.dof(), 2);
        assert_eq!(m.warnings().len(), 1, "{:?}", m.warnings());
        let w = &m.warnings()[0];
        assert!(w.contains("absent.stl") && w.contains("package 'toy_description'") && w.contains("looked in"), "{w}");
        let meshes: Vec<_> = m
            .geometry()
            .iter()
            .filter_map(|g| match &g.shape {
                Shape::Mesh { path, found, scale, .. } => Some((g.role, path.clone(), *found, *scale)),
                _ => None,
            })
            .collect();
        assert_eq!(meshes.len(), 2);
        let present = meshes.iter().find(|m| m.0 == GeometryRole::Visual).unwrap();
        assert!(present.2 && present.1.ends_with("meshes/present.stl"));
        let absent = meshes.iter().find(|m| m.0 == GeometryRole::Collision).unwrap();
        assert!(!absent.2 && absent.3 == Vector3::repeat(2.0));
        let deco = m.geometry().iter().find(|g| g.role == GeometryRole::Collision).unwrap();
        assert_eq!(deco.chain_link, Some(3));
        assert!((deco.link_T_geom.translation.z - 0.1).abs() < 1e-15);
    }

    /// Walking up from `PKG/urdf/` finds the ancestor named PKG; the search
    /// lists every folder it would try.
    #[test]
    fn package_roots_walk_up_to_the_package_folder() {
        let root = std::env::temp_dir().join(format!("vgrasp-pkg-{}", std::process::id()));
        let urdf_dir = root.join("toy_arm").join("urdf");
        std::fs::create_dir_all(&urdf_dir).unwrap();
        let roots = package_roots("toy_arm", &urdf_dir);
        let pkg = root.join("toy_arm").canonicalize().unwrap();
        assert!(roots.contains(&pkg), "{roots:?}");
        let (path, found, tried) = resolve_mesh("package://toy_arm/meshes/none.stl", &urdf_dir);
        assert!(!found && !tried.is_empty() && path.ends_with("meshes/none.stl"));
        assert!(
            resolve_mesh("file:///definitely/not/here.stl", &urdf_dir).2
                == vec![PathBuf::from("/definitely/not/here.stl")]
        );
        std::fs::remove_dir_all(&root).ok();
    }

    #[test]
    fn limits_can_be_overridden_with_validation() {
        let mut m = RobotModel::from_urdf_str(&two_link(""), "tip").unwrap();
        m.set_position_limits(&[-1.0, 0.0], &[1.0, 0.3]).unwrap();
        assert_eq!(m.upper_limits(), &[1.0, 0.3]);
        assert!(matches!(m.set_position_limits(&[-1.0], &[1.0]), Err(RobotError::SizeMismatch { .. })));
        assert!(matches!(
            m.set_position_limits(&[1.0, 0.0], &[-1.0, 0.3]),
            Err(RobotError::InvalidLimit { index: 0, .. })
        ));
        assert!(matches!(
            m.set_position_limits(&[-1.0, f64::NAN], &[1.0, 0.3]),
            Err(RobotError::InvalidLimit { index: 1, .. })
        ));
        assert_eq!(m.upper_limits(), &[1.0, 0.3], "a rejected call changes nothing");
        m.set_velocity_limits(&[2.0, f64::INFINITY]).unwrap();
        assert_eq!(m.velocity_limits(), &[2.0, f64::INFINITY]);
        for bad in [0.0, -1.0, f64::NAN] {
            assert!(matches!(m.set_velocity_limits(&[1.0, bad]), Err(RobotError::InvalidLimit { index: 1, .. })));
        }
    }

    #[test]
    fn algorithms_check_their_inputs() {
        let arm = load("ur5e.urdf", "tool0");
        let mut data = KinematicsData::new(&arm);
        assert!(matches!(tip_jacobian(&arm, &mut data), Err(RobotError::NotComputed { .. })));
        assert!(matches!(
            forward_kinematics(&arm, &mut data, &[0.0; 5]),
            Err(RobotError::SizeMismatch { got: 5, expected: 6, .. })
        ));
        let mut q = [0.1; 6];
        q[3] = f64::NAN;
        assert!(matches!(forward_kinematics(&arm, &mut data, &q), Err(RobotError::NotFinite { what: "q", index: 3 })));
        // A workspace built for another model is rejected.
        let panda = load("panda.urdf", "panda_link8");
        let mut other = KinematicsData::new(&panda);
        assert!(matches!(forward_kinematics(&arm, &mut other, &[0.0; 6]), Err(RobotError::SizeMismatch { .. })));
        // The workspace path and the allocating convenience agree, and every
        // chain link pose is filled.
        let home = ARMS[0].3;
        forward_kinematics(&arm, &mut data, home).unwrap();
        tip_jacobian(&arm, &mut data).unwrap();
        assert_eq!(data.base_T_link.len(), arm.links().len());
        assert_eq!(data.base_T_tip, *data.base_T_link.last().unwrap());
        assert_eq!(data.base_T_tip, arm.fk(home).unwrap());
        assert_eq!(data.jacobian, arm.jacobian(home).unwrap());
        assert_eq!(data.q.as_slice(), home);
    }
}
#[cfg(test)]
mod alloc_tests {
    use crate::testing::allocations;

    #[test]
    fn robot_per_cycle_kinematics_do_not_allocate() {
        use super::*;
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots");
        let arm = RobotModel::from_urdf_file(dir.join("panda.urdf"), "panda_hand_tcp").unwrap();
        let mut data = KinematicsData::new(&arm);
        let q = [0.1, -0.7, 0.2, -2.3, 0.1, 1.6, 0.8];
        let before = allocations();
        for k in 0..100 {
            let mut qk = q;
            qk[k % 7] += 1e-3 * k as f64;
            forward_kinematics(&arm, &mut data, &qk).unwrap();
            tip_jacobian(&arm, &mut data).unwrap();
        }
        assert_eq!(allocations() - before, 0);
        // The counter works: the convenience path does allocate.
        let before = allocations();
        let _ = arm.jacobian(&q).unwrap();
        assert!(allocations() > before);
    }
}
