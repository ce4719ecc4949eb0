//! The arm: URDF parsing into a 6-joint serial chain, forward kinematics and damped
//! least-squares inverse kinematics, on nalgebra.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix6, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// The built-in robot description (`assets/robots/ur5.urdf`), embedded at compile time.
pub const UR5_URDF: &str = include_str!("../../../assets/robots/ur5.urdf");

/// Name used in errors for the embedded URDF.
const EMBEDDED_NAME: &str = "<embedded assets/robots/ur5.urdf>";

/// The link whose frame is the tool centre point (TCP).
pub const TCP_LINK: &str = "tcp";

/// Home configuration of the UR5 (radians): tool pointing straight down with the fingers
/// along −y, TCP at (0.45, 0.00, 0.33) m in the base frame, elbow up, above the middle of
/// the placement region. Start states are sampled around it (see
/// [`crate::START_JOINT_NOISE`]).
pub const HOME_JOINTS: [f64; 6] = [
    -0.244999,
    -1.686012,
    1.772905,
    -1.657690,
    -std::f64::consts::FRAC_PI_2,
    -0.244999,
];

/// IK succeeds when the TCP position error is below this, metres.
pub const IK_POSITION_TOLERANCE: f64 = 1e-4;
/// IK succeeds when the TCP orientation error is below this, radians.
pub const IK_ORIENTATION_TOLERANCE: f64 = 1e-3;

/// A collision primitive of a link, in the link frame (URDF conventions: cylinders and
/// capsules along their local z axis).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LinkShape {
    /// Box with the given half extents, metres.
    Box {
        /// Half extents along x, y, z.
        half_extents: [f64; 3],
    },
    /// Cylinder along local z.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Half of the length, metres.
        half_length: f64,
    },
    /// Capsule along local z (length excludes the caps).
    Capsule {
        /// Radius, metres.
        radius: f64,
        /// Half of the cylindrical part's length, metres.
        half_length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius, metres.
        radius: f64,
    },
}

/// One revolute joint of the arm chain.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmJoint {
    /// URDF joint name.
    pub name: String,
    /// Fixed transform from the previous joint's (rotated) frame to this joint's frame,
    /// including any fixed joints in between.
    pub origin: Isometry3<f64>,
    /// Rotation axis in this joint's frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit, radians (`-inf` for a continuous joint).
    pub lower: f64,
    /// Upper position limit, radians (`+inf` for a continuous joint).
    pub upper: f64,
    /// Velocity limit from the URDF, rad/s (informational).
    pub max_velocity: f64,
}

/// A prismatic gripper joint between a link and the chain.
#[derive(Clone, Debug, PartialEq)]
struct Prismatic {
    axis: Unit<Vector3<f64>>,
    /// Position when closed (gripper channel 1.0).
    lower: f64,
    /// Position when open (gripper channel 0.0).
    upper: f64,
}

/// Where a link sits: `frames[frame] * pre * slide(prismatic) * post`.
#[derive(Clone, Debug, PartialEq)]
struct LinkInfo {
    name: String,
    frame: usize,
    pre: Isometry3<f64>,
    prismatic: Option<Prismatic>,
    post: Isometry3<f64>,
    colliders: Vec<(Isometry3<f64>, LinkShape)>,
}

/// A link collider placed in the base frame by [`Robot::colliders`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedCollider {
    /// Index of the link (stable across calls; one rigid body per link).
    pub link: usize,
    /// Pose of the link frame in the base frame.
    pub link_pose: Isometry3<f64>,
    /// Pose of the primitive in the link frame.
    pub local: Isometry3<f64>,
    /// The primitive.
    pub shape: LinkShape,
}

/// A 6-DoF serial arm with a parallel gripper, read from URDF.
///
/// The chain is the path of joints from the URDF root link to the link named
/// [`TCP_LINK`]; it must contain exactly six revolute (or continuous) joints plus any number
/// of fixed joints. Links off that path may hang from it through fixed joints and at most one
/// prismatic joint (the gripper fingers, driven by the gripper channel).
#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    name: String,
    joints: Vec<ArmJoint>,
    tcp: Isometry3<f64>,
    links: Vec<LinkInfo>,
}

fn pose_of(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Rotation-vector error `log(target * current⁻¹)` (world frame).
fn rot_error(target: &UnitQuaternion<f64>, current: &UnitQuaternion<f64>) -> Vector3<f64> {
    (target * current.inverse()).scaled_axis()
}

impl Robot {
    /// The built-in UR5 with its parallel gripper (`assets/robots/ur5.urdf`, embedded).
    pub fn ur5() -> Result<Self, SimError> {
        Self::from_urdf_str(UR5_URDF, EMBEDDED_NAME)
    }

    /// Reads a robot from a URDF file. Errors name the file and the offending element.
    pub fn from_urdf_file(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::UrdfIo {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_urdf_str(&text, &path.display().to_string())
    }

    /// Parses URDF text; `file` is used in error messages only.
    pub fn from_urdf_str(text: &str, file: &str) -> Result<Self, SimError> {
        let urdf = urdf_rs::read_from_string(text).map_err(|e| SimError::UrdfParse {
            file: file.to_string(),
            element: locate_bad_element(text),
            message: e.to_string(),
        })?;
        build(&urdf, file)
    }

    /// Robot name from the URDF `<robot name=…>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The six arm joints, base to tip.
    pub fn joints(&self) -> &[ArmJoint] {
        &self.joints
    }

    /// Position limits `(lower, upper)` of the six joints, radians.
    pub fn joint_limits(&self) -> [(f64, f64); 6] {
        std::array::from_fn(|i| (self.joints[i].lower, self.joints[i].upper))
    }

    /// Whether every joint is finite and within its limits (with `tol` radians of slack).
    pub fn within_limits(&self, q: &[f64; 6], tol: f64) -> bool {
        q.iter()
            .zip(&self.joints)
            .all(|(v, j)| v.is_finite() && *v >= j.lower - tol && *v <= j.upper + tol)
    }

    /// Clamps a configuration into the joint limits (non-finite entries become 0 clamped).
    pub fn clamp(&self, q: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|i| {
            let v = if q[i].is_finite() { q[i] } else { 0.0 };
            v.clamp(self.joints[i].lower, self.joints[i].upper)
        })
    }

    /// The fixed transform from the last joint frame to the TCP.
    pub fn tcp_offset(&self) -> Isometry3<f64> {
        self.tcp
    }

    /// Joint frames after each rotation: `frames[0]` is the base (identity),
    /// `frames[k]` the frame of the link after joint `k` (k = 1..=6).
    pub fn frames(&self, q: &[f64; 6]) -> [Isometry3<f64>; 7] {
        let mut f = [Isometry3::identity(); 7];
        for k in 0..6 {
            let j = &self.joints[k];
            f[k + 1] = f[k] * j.origin * UnitQuaternion::from_axis_angle(&j.axis, q[k]);
        }
        f
    }

    /// Forward kinematics: the TCP pose in the base frame.
    pub fn fk(&self, q: &[f64; 6]) -> Isometry3<f64> {
        self.frames(q)[6] * self.tcp
    }

    /// Geometric Jacobian of the TCP (rows: linear velocity xyz, angular velocity xyz;
    /// base frame).
    pub fn jacobian(&self, q: &[f64; 6]) -> Matrix6<f64> {
        let f = self.frames(q);
        let tcp = (f[6] * self.tcp).translation.vector;
        let mut jac = Matrix6::zeros();
        for (k, (fk, joint)) in f.iter().zip(&self.joints).enumerate() {
            let jf = fk * joint.origin;
            let w = jf.rotation * joint.axis.into_inner();
            let v = w.cross(&(tcp - jf.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, k).copy_from(&v);
            jac.fixed_view_mut::<3, 1>(3, k).copy_from(&w);
        }
        jac
    }

    /// Position and orientation error of configuration `q` w.r.t. `target` (metres, radians).
    pub fn pose_error(&self, q: &[f64; 6], target: &Isometry3<f64>) -> (f64, f64) {
        let p = self.fk(q);
        (
            (target.translation.vector - p.translation.vector).norm(),
            rot_error(&target.rotation, &p.rotation).norm(),
        )
    }

    /// Inverse kinematics (damped least squares) for the full TCP pose, respecting joint
    /// limits. Starts from `seed`; if that does not converge, retries from deterministic
    /// perturbations of the seed and then from random configurations (so the answer may be
    /// on another branch than the seed only when the seed's branch fails).
    /// Succeeds when the error is below [`IK_POSITION_TOLERANCE`] and
    /// [`IK_ORIENTATION_TOLERANCE`].
    pub fn ik(&self, target: &Isometry3<f64>, seed: &[f64; 6]) -> Result<[f64; 6], SimError> {
        self.solve(target, seed, 24)
    }

    /// Like [`Robot::ik`] but only from `seed` (no restarts): the solution stays on the seed's
    /// branch, which is what continuous trajectories need.
    pub fn ik_local(&self, target: &Isometry3<f64>, seed: &[f64; 6]) -> Result<[f64; 6], SimError> {
        self.solve(target, seed, 0)
    }

    fn solve(
        &self,
        target: &Isometry3<f64>,
        seed: &[f64; 6],
        restarts: usize,
    ) -> Result<[f64; 6], SimError> {
        let t = target.translation.vector;
        let r = target.rotation.coords;
        if !(finite(t.as_slice()) && finite(r.as_slice())) {
            return Err(SimError::InvalidArgument {
                what: "target",
                message: "IK target pose is not finite".into(),
            });
        }
        if !finite(seed) {
            return Err(SimError::InvalidArgument {
                what: "seed",
                message: "IK seed configuration is not finite".into(),
            });
        }
        let mut best = (f64::INFINITY, f64::INFINITY);
        let mut rng = ChaCha8Rng::seed_from_u64(0x005e_ed1c);
        for attempt in 0..=restarts {
            let start = if attempt == 0 {
                *seed
            } else if attempt <= 6 {
                let s = 0.25 * attempt as f64;
                std::array::from_fn(|i| seed[i] + rng.random_range(-s..=s))
            } else {
                std::array::from_fn(|_| {
                    rng.random_range(-std::f64::consts::PI..=std::f64::consts::PI)
                })
            };
            let (q, pe, oe) = self.dls(target, &self.clamp(&start));
            if pe < IK_POSITION_TOLERANCE && oe < IK_ORIENTATION_TOLERANCE {
                return Ok(q);
            }
            if pe + 0.1 * oe < best.0 + 0.1 * best.1 {
                best = (pe, oe);
            }
        }
        Err(SimError::IkFailed {
            context: String::new(),
            position_error_m: best.0,
            orientation_error_rad: best.1,
        })
    }

    /// One Levenberg–Marquardt-damped least-squares descent from `q0`.
    fn dls(&self, target: &Isometry3<f64>, q0: &[f64; 6]) -> ([f64; 6], f64, f64) {
        // Orientation errors are weighted so 1 rad counts like 0.3 m.
        const W_ROT: f64 = 0.3;
        let weighted = |q: &[f64; 6]| -> (Vector6<f64>, f64, f64) {
            let p = self.fk(q);
            let ep = target.translation.vector - p.translation.vector;
            let er = rot_error(&target.rotation, &p.rotation);
            let e = Vector6::new(ep.x, ep.y, ep.z, W_ROT * er.x, W_ROT * er.y, W_ROT * er.z);
            (e, ep.norm(), er.norm())
        };
        let mut q = *q0;
        let (mut e, mut pe, mut oe) = weighted(&q);
        let mut cost = e.norm_squared();
        let mut lambda = 1e-2_f64;
        for _ in 0..300 {
            if pe < 1e-7 && oe < 1e-6 {
                break;
            }
            let mut jac = self.jacobian(&q);
            for row in 3..6 {
                for c in 0..6 {
                    jac[(row, c)] *= W_ROT;
                }
            }
            let a = jac * jac.transpose() + Matrix6::identity() * (lambda * lambda);
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let dq = jac.transpose() * chol.solve(&e);
            let step = dq.amax();
            let scale = if step > 0.4 { 0.4 / step } else { 1.0 };
            let cand = self.clamp(&std::array::from_fn(|i| q[i] + scale * dq[i]));
            let (e2, pe2, oe2) = weighted(&cand);
            let c2 = e2.norm_squared();
            if c2 < cost {
                q = cand;
                e = e2;
                pe = pe2;
                oe = oe2;
                cost = c2;
                lambda = (lambda * 0.3).max(1e-6);
            } else {
                lambda *= 5.0;
                if lambda > 1e3 {
                    break;
                }
            }
        }
        (q, pe, oe)
    }

    /// Number of links that carry colliders or frames (stable index space of
    /// [`PlacedCollider::link`]).
    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    /// Names of the links, in [`PlacedCollider::link`] index order.
    pub fn link_names(&self) -> Vec<&str> {
        self.links.iter().map(|l| l.name.as_str()).collect()
    }

    /// Pose of every link in the base frame for joints `q` and gripper channel `gripper`
    /// (1.0 closed … 0.0 open; clamped to `[0, 1]`, NaN counts as closed).
    pub fn link_poses(&self, q: &[f64; 6], gripper: f64) -> Vec<Isometry3<f64>> {
        let f = self.frames(q);
        let g = if gripper.is_nan() {
            1.0
        } else {
            gripper.clamp(0.0, 1.0)
        };
        self.links
            .iter()
            .map(|l| {
                let slide = match &l.prismatic {
                    Some(p) => {
                        let pos = p.lower + (1.0 - g) * (p.upper - p.lower);
                        Isometry3::from_parts(
                            Translation3::from(p.axis.into_inner() * pos),
                            UnitQuaternion::identity(),
                        )
                    }
                    None => Isometry3::identity(),
                };
                f[l.frame] * l.pre * slide * l.post
            })
            .collect()
    }

    /// All link collision primitives placed for `q` and `gripper`.
    pub fn colliders(&self, q: &[f64; 6], gripper: f64) -> Vec<PlacedCollider> {
        let poses = self.link_poses(q, gripper);
        let mut out = Vec::new();
        for (i, (l, pose)) in self.links.iter().zip(poses).enumerate() {
            for (local, shape) in &l.colliders {
                out.push(PlacedCollider {
                    link: i,
                    link_pose: pose,
                    local: *local,
                    shape: shape.clone(),
                });
            }
        }
        out
    }

    /// Whether link `i` carries at least one collider.
    pub fn link_has_colliders(&self, i: usize) -> bool {
        self.links.get(i).is_some_and(|l| !l.colliders.is_empty())
    }

    /// Collider primitives of link `i` in its own frame.
    pub fn link_colliders(&self, i: usize) -> &[(Isometry3<f64>, LinkShape)] {
        self.links.get(i).map_or(&[], |l| l.colliders.as_slice())
    }
}

/// Finds the first top-level `<link>` or `<joint>` element that does not parse on its own
/// (urdf-rs' messages carry no location), e.g. ``joint `elbow_joint` ``; `<robot>` when every
/// element parses alone (the document structure itself is broken).
fn locate_bad_element(text: &str) -> String {
    let mut blocks: Vec<(usize, &str, &str)> = Vec::new();
    for tag in ["link", "joint"] {
        let open = format!("<{tag}");
        let close = format!("</{tag}>");
        let mut from = 0;
        while let Some(i) = text[from..].find(&open).map(|i| i + from) {
            let after = text[i + open.len()..].chars().next();
            from = i + open.len();
            if !matches!(after, Some(c) if c.is_whitespace() || c == '>' || c == '/') {
                continue;
            }
            let Some(gt) = text[i..].find('>').map(|g| g + i) else {
                break;
            };
            let end = if text[..gt].ends_with('/') {
                gt + 1
            } else {
                match text[gt..].find(&close) {
                    Some(c) => gt + c + close.len(),
                    None => text.len(),
                }
            };
            blocks.push((i, tag, &text[i..end]));
            from = end.max(from);
        }
    }
    blocks.sort_by_key(|b| b.0);
    for (_, tag, block) in blocks {
        let probe = format!("<robot name=\"probe\">{block}</robot>");
        if urdf_rs::read_from_string(&probe).is_err() {
            let name = block
                .split("name=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap_or("?");
            return format!("{tag} `{name}`");
        }
    }
    "<robot>".to_string()
}

fn build(urdf: &urdf_rs::Robot, file: &str) -> Result<Robot, SimError> {
    let err = |element: String, message: String| SimError::UrdfElement {
        file: file.to_string(),
        element,
        message,
    };
    let mut link_idx: HashMap<&str, usize> = HashMap::new();
    for (i, l) in urdf.links.iter().enumerate() {
        if link_idx.insert(l.name.as_str(), i).is_some() {
            return Err(err(
                format!("link `{}`", l.name),
                "duplicate link name".into(),
            ));
        }
    }
    if urdf.links.is_empty() {
        return Err(err("<robot>".into(), "no <link> elements".into()));
    }
    // child link -> joint
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for j in &urdf.joints {
        let el = || format!("joint `{}`", j.name);
        for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !link_idx.contains_key(name.as_str()) {
                return Err(err(el(), format!("{role} link `{name}` does not exist")));
            }
        }
        if parent_joint.insert(j.child.link.as_str(), j).is_some() {
            return Err(err(
                el(),
                format!("link `{}` has more than one parent joint", j.child.link),
            ));
        }
        if !finite(&j.origin.xyz.0) || !finite(&j.origin.rpy.0) {
            return Err(err(
                format!("joint `{}` <origin>", j.name),
                "non-finite value".into(),
            ));
        }
        if !finite(&j.axis.xyz.0) || Vector3::from(j.axis.xyz.0).norm() < 1e-9 {
            return Err(err(
                format!("joint `{}` <axis>", j.name),
                "axis must be finite and non-zero".into(),
            ));
        }
    }
    let roots: Vec<&str> = urdf
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|n| !parent_joint.contains_key(n))
        .collect();
    if roots.len() != 1 {
        return Err(err(
            "<robot>".into(),
            format!("expected exactly one root link, found {roots:?}"),
        ));
    }
    let root = roots[0];
    if !link_idx.contains_key(TCP_LINK) {
        return Err(err(
            format!("link `{TCP_LINK}`"),
            "missing: the tool centre point link is required".into(),
        ));
    }
    // Path root -> tcp.
    let mut path = Vec::new();
    let mut cur = TCP_LINK;
    while let Some(j) = parent_joint.get(cur) {
        path.push(*j);
        cur = j.parent.link.as_str();
        if path.len() > urdf.joints.len() {
            return Err(err("<robot>".into(), "kinematic loop".into()));
        }
    }
    path.reverse();

    // Placement of links that are on the path.
    struct Place {
        frame: usize,
        pre: Isometry3<f64>,
        prismatic: Option<Prismatic>,
        post: Isometry3<f64>,
    }
    let mut placed: HashMap<&str, Place> = HashMap::new();
    placed.insert(
        root,
        Place {
            frame: 0,
            pre: Isometry3::identity(),
            prismatic: None,
            post: Isometry3::identity(),
        },
    );
    let mut joints = Vec::new();
    let mut acc = Isometry3::identity();
    for j in &path {
        let origin = pose_of(&j.origin);
        let el = || format!("joint `{}`", j.name);
        match j.joint_type {
            urdf_rs::JointType::Fixed => acc *= origin,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                if joints.len() == 6 {
                    return Err(err(
                        el(),
                        "more than six revolute joints on the arm chain".into(),
                    ));
                }
                let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    (j.limit.lower, j.limit.upper)
                };
                if lower.is_nan() || upper.is_nan() || lower > upper {
                    return Err(err(
                        format!("joint `{}` <limit>", j.name),
                        format!("invalid limits [{lower}, {upper}]"),
                    ));
                }
                joints.push(ArmJoint {
                    name: j.name.clone(),
                    origin: acc * origin,
                    axis: Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
                    lower,
                    upper,
                    max_velocity: j.limit.velocity,
                });
                acc = Isometry3::identity();
            }
            ref other => {
                return Err(err(
                    el(),
                    format!("joint type {other:?} is not supported on the base→tcp chain"),
                ))
            }
        }
        placed.insert(
            j.child.link.as_str(),
            Place {
                frame: joints.len(),
                pre: acc,
                prismatic: None,
                post: Isometry3::identity(),
            },
        );
    }
    if joints.len() != 6 {
        return Err(err(
            format!("link `{TCP_LINK}`"),
            format!(
                "the chain {root} → {TCP_LINK} has {} revolute joints, expected 6",
                joints.len()
            ),
        ));
    }
    let tcp = acc;

    // Off-path links: climb to a placed ancestor.
    for l in &urdf.links {
        if placed.contains_key(l.name.as_str()) {
            continue;
        }
        let mut chain = Vec::new();
        let mut cur = l.name.as_str();
        while !placed.contains_key(cur) {
            let j = parent_joint[cur];
            chain.push(j);
            cur = j.parent.link.as_str();
            if chain.len() > urdf.joints.len() {
                return Err(err("<robot>".into(), "kinematic loop".into()));
            }
        }
        chain.reverse();
        let anc = &placed[cur];
        let mut place = Place {
            frame: anc.frame,
            pre: anc.pre,
            prismatic: anc.prismatic.clone(),
            post: anc.post,
        };
        for j in chain {
            let origin = pose_of(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => {
                    if place.prismatic.is_some() {
                        place.post *= origin;
                    } else {
                        place.pre *= origin;
                    }
                }
                urdf_rs::JointType::Prismatic if place.prismatic.is_none() => {
                    place.pre *= origin;
                    let (lower, upper) = (j.limit.lower, j.limit.upper);
                    if !finite(&[lower, upper]) {
                        return Err(err(
                            format!("joint `{}` <limit>", j.name),
                            "prismatic gripper joints need finite limits".into(),
                        ));
                    }
                    place.prismatic = Some(Prismatic {
                        axis: Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
                        lower,
                        upper,
                    });
                }
                ref other => {
                    return Err(err(
                        format!("joint `{}`", j.name),
                        format!(
                            "joint type {other:?} off the arm chain is not supported \
                             (only fixed joints and one prismatic gripper joint)"
                        ),
                    ))
                }
            }
        }
        placed.insert(l.name.as_str(), place);
    }

    let mut links = Vec::new();
    for l in &urdf.links {
        let p = &placed[l.name.as_str()];
        let mut colliders = Vec::new();
        for c in &l.collision {
            let el = || format!("link `{}` <collision>", l.name);
            if !finite(&c.origin.xyz.0) || !finite(&c.origin.rpy.0) {
                return Err(err(el(), "non-finite origin".into()));
            }
            let shape = match &c.geometry {
                urdf_rs::Geometry::Box { size } => LinkShape::Box {
                    half_extents: [size.0[0] / 2.0, size.0[1] / 2.0, size.0[2] / 2.0],
                },
                urdf_rs::Geometry::Cylinder { radius, length } => LinkShape::Cylinder {
                    radius: *radius,
                    half_length: length / 2.0,
                },
                urdf_rs::Geometry::Capsule { radius, length } => LinkShape::Capsule {
                    radius: *radius,
                    half_length: length / 2.0,
                },
                urdf_rs::Geometry::Sphere { radius } => LinkShape::Sphere { radius: *radius },
                // Meshes are not loaded: such links get no collider.
                urdf_rs::Geometry::Mesh { .. } => continue,
            };
            let dims: Vec<f64> = match &shape {
                LinkShape::Box { half_extents } => half_extents.to_vec(),
                LinkShape::Cylinder {
                    radius,
                    half_length,
                }
                | LinkShape::Capsule {
                    radius,
                    half_length,
                } => vec![*radius, *half_length],
                LinkShape::Sphere { radius } => vec![*radius],
            };
            if !dims.iter().all(|d| d.is_finite() && *d > 0.0) {
                return Err(err(
                    el(),
                    "geometry dimensions must be finite and positive".into(),
                ));
            }
            colliders.push((pose_of(&c.origin), shape));
        }
        links.push(LinkInfo {
            name: l.name.clone(),
            frame: p.frame,
            pre: p.pre,
            prismatic: p.prismatic.clone(),
            post: p.post,
            colliders,
        });
    }
    Ok(Robot {
        name: urdf.name.clone(),
        joints,
        tcp,
        links,
    })
}

/// Tool-down orientation with the TCP x axis at `yaw` (radians, about base z):
/// `Rz(yaw) · Rx(π)`, so the TCP z axis points to −z (down).
pub fn tool_down(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
        * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ur5() {
        let r = Robot::ur5().unwrap();
        assert_eq!(r.joints().len(), 6);
        assert_eq!(r.joints()[2].name, "elbow_joint");
        assert!((r.tcp_offset().translation.z - (0.0823 + 0.065)).abs() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let r = Robot::ur5().unwrap();
        let q = [0.3, -1.2, 1.4, -0.9, -1.5, 0.4];
        let jac = r.jacobian(&q);
        let h = 1e-6;
        let p0 = r.fk(&q);
        for k in 0..6 {
            let mut q2 = q;
            q2[k] += h;
            let p1 = r.fk(&q2);
            let dv = (p1.translation.vector - p0.translation.vector) / h;
            let dw = rot_error(&p1.rotation, &p0.rotation) / h;
            for i in 0..3 {
                assert!((dv[i] - jac[(i, k)]).abs() < 1e-5, "v {i} {k}");
                assert!((dw[i] - jac[(3 + i, k)]).abs() < 1e-5, "w {i} {k}");
            }
        }
    }

    #[test]
    fn ik_recovers_pose_near_home() {
        let r = Robot::ur5().unwrap();
        let target = Isometry3::from_parts(Translation3::new(0.45, 0.1, 0.2), tool_down(0.3));
        let q = r.ik(&target, &HOME_JOINTS).unwrap();
        let (pe, oe) = r.pose_error(&q, &target);
        assert!(pe < 1e-5 && oe < 1e-4, "{pe} {oe}");
    }

    #[test]
    fn errors_name_file_and_element() {
        let bad = UR5_URDF.replace("<parent link=\"forearm_link\"/>", "<parent link=\"nope\"/>");
        let e = Robot::from_urdf_str(&bad, "x.urdf")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.urdf") && e.contains("wrist_1_joint") && e.contains("nope"),
            "{e}"
        );
        let e = Robot::from_urdf_str("<robot><link", "y.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y.urdf"), "{e}");
        let e = Robot::from_urdf_file(Path::new("/definitely/missing.urdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/definitely/missing.urdf"), "{e}");
        let no_tcp = UR5_URDF
            .replace("name=\"tcp\"", "name=\"tool\"")
            .replace("link=\"tcp\"", "link=\"tool\"");
        let e = Robot::from_urdf_str(&no_tcp, "z.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("z.urdf") && e.contains("tcp"), "{e}");
    }
}
