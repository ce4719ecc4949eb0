//! Building a [`Robot`] from a parsed URDF: the root → `tcp` chain of six revolute joints,
//! the placement of the links off it (fixed joints and one prismatic gripper joint), and
//! the links' collision primitives. Errors name the file and the offending element.

use std::collections::HashMap;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::{finite, ArmJoint, LinkInfo, LinkShape, Placement, Prismatic, Robot, TCP_LINK};
use crate::SimError;

impl TryFrom<&urdf_rs::Robot> for Robot {
    type Error = SimError;

    /// Builds the robot from a parsed URDF (see [`Robot`] for what it must contain). Having
    /// no file name, errors name the robot as ``<robot `name`>``.
    fn try_from(urdf: &urdf_rs::Robot) -> Result<Self, SimError> {
        build(urdf, &format!("<robot `{}`>", urdf.name))
    }
}

/// [`Robot::try_from`] with `file` named in the errors.
pub(super) fn build(urdf: &urdf_rs::Robot, file: &str) -> Result<Robot, SimError> {
    let b = Builder { urdf, file };
    let parents = b.parent_joints()?;
    let root = b.root(&parents)?;
    let path = b.path_to_tcp(&parents)?;
    let (joints, tcp, mut placed) = b.arm_chain(root, &path)?;
    b.place_off_chain(&parents, &mut placed)?;
    let links = b.links(&placed)?;
    Ok(Robot {
        name: urdf.name.clone(),
        joints,
        tcp,
        links,
    })
}

fn pose_of(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn joint_element(j: &urdf_rs::Joint) -> String {
    format!("joint `{}`", j.name)
}

/// Child link name → the joint that holds it.
type Parents<'u> = HashMap<&'u str, &'u urdf_rs::Joint>;
/// Link name → where it sits.
type Placed<'u> = HashMap<&'u str, Placement>;

struct Builder<'u> {
    urdf: &'u urdf_rs::Robot,
    file: &'u str,
}

impl<'u> Builder<'u> {
    fn err(&self, element: String, message: impl Into<String>) -> SimError {
        SimError::UrdfElement {
            file: self.file.to_string(),
            element,
            message: message.into(),
        }
    }

    /// Checks link names and joint references, origins and axes; maps child → joint.
    fn parent_joints(&self) -> Result<Parents<'u>, SimError> {
        let mut links: HashMap<&str, usize> = HashMap::new();
        for (i, l) in self.urdf.links.iter().enumerate() {
            if links.insert(l.name.as_str(), i).is_some() {
                return Err(self.err(format!("link `{}`", l.name), "duplicate link name"));
            }
        }
        if self.urdf.links.is_empty() {
            return Err(self.err("<robot>".into(), "no <link> elements"));
        }
        let mut parents = Parents::new();
        for j in &self.urdf.joints {
            for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !links.contains_key(name.as_str()) {
                    return Err(self.err(
                        joint_element(j),
                        format!("{role} link `{name}` does not exist"),
                    ));
                }
            }
            if parents.insert(j.child.link.as_str(), j).is_some() {
                return Err(self.err(
                    joint_element(j),
                    format!("link `{}` has more than one parent joint", j.child.link),
                ));
            }
            self.check_joint_frame(j)?;
        }
        Ok(parents)
    }

    fn check_joint_frame(&self, j: &urdf_rs::Joint) -> Result<(), SimError> {
        if !finite(&j.origin.xyz.0) || !finite(&j.origin.rpy.0) {
            return Err(self.err(format!("joint `{}` <origin>", j.name), "non-finite value"));
        }
        if !finite(&j.axis.xyz.0) || Vector3::from(j.axis.xyz.0).norm() < 1e-9 {
            return Err(self.err(
                format!("joint `{}` <axis>", j.name),
                "axis must be finite and non-zero",
            ));
        }
        Ok(())
    }

    /// The one link without a parent joint.
    fn root(&self, parents: &Parents<'u>) -> Result<&'u str, SimError> {
        let roots: Vec<&str> = self
            .urdf
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !parents.contains_key(n))
            .collect();
        match roots[..] {
            [root] => Ok(root),
            _ => Err(self.err(
                "<robot>".into(),
                format!("expected exactly one root link, found {roots:?}"),
            )),
        }
    }

    /// The joints from `from` up to the first link `stop` accepts, nearest first.
    fn climb(
        &self,
        parents: &Parents<'u>,
        from: &'u str,
        stop: impl Fn(&str) -> bool,
    ) -> Result<(Vec<&'u urdf_rs::Joint>, &'u str), SimError> {
        let mut chain = Vec::new();
        let mut cur = from;
        while !stop(cur) {
            let Some(j) = parents.get(cur) else { break };
            chain.push(*j);
            cur = j.parent.link.as_str();
            if chain.len() > self.urdf.joints.len() {
                return Err(self.err("<robot>".into(), "kinematic loop"));
            }
        }
        Ok((chain, cur))
    }

    /// The joints from the root to [`TCP_LINK`], root first.
    fn path_to_tcp(&self, parents: &Parents<'u>) -> Result<Vec<&'u urdf_rs::Joint>, SimError> {
        if !self.urdf.links.iter().any(|l| l.name == TCP_LINK) {
            return Err(self.err(
                format!("link `{TCP_LINK}`"),
                "missing: the tool centre point link is required",
            ));
        }
        let (mut path, _) = self.climb(parents, TCP_LINK, |_| false)?;
        path.reverse();
        Ok(path)
    }

    /// The six arm joints, the TCP offset and the placement of the links on the path.
    fn arm_chain(
        &self,
        root: &'u str,
        path: &[&'u urdf_rs::Joint],
    ) -> Result<(Vec<ArmJoint>, Isometry3<f64>, Placed<'u>), SimError> {
        let mut placed = Placed::new();
        placed.insert(root, Placement::root());
        let mut joints = Vec::new();
        let mut acc = Isometry3::identity();
        for j in path {
            let origin = pose_of(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => acc *= origin,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    if joints.len() == 6 {
                        return Err(self.err(
                            joint_element(j),
                            "more than six revolute joints on the arm chain",
                        ));
                    }
                    joints.push(self.arm_joint(j, acc * origin)?);
                    acc = Isometry3::identity();
                }
                ref other => {
                    return Err(self.err(
                        joint_element(j),
                        format!("joint type {other:?} is not supported on the base→tcp chain"),
                    ))
                }
            }
            let place = Placement {
                frame: joints.len(),
                pre: acc,
                ..Placement::root()
            };
            placed.insert(j.child.link.as_str(), place);
        }
        if joints.len() != 6 {
            return Err(self.err(
                format!("link `{TCP_LINK}`"),
                format!(
                    "the chain {root} → {TCP_LINK} has {} revolute joints, expected 6",
                    joints.len()
                ),
            ));
        }
        Ok((joints, acc, placed))
    }

    fn arm_joint(&self, j: &urdf_rs::Joint, origin: Isometry3<f64>) -> Result<ArmJoint, SimError> {
        let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            (j.limit.lower, j.limit.upper)
        };
        if lower.is_nan() || upper.is_nan() || lower > upper {
            return Err(self.err(
                format!("joint `{}` <limit>", j.name),
                format!("invalid limits [{lower}, {upper}]"),
            ));
        }
        Ok(ArmJoint {
            name: j.name.clone(),
            origin,
            axis: Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
            lower,
            upper,
            max_velocity: j.limit.velocity,
        })
    }

    /// Places every link off the arm chain relative to its nearest placed ancestor.
    fn place_off_chain(
        &self,
        parents: &Parents<'u>,
        placed: &mut Placed<'u>,
    ) -> Result<(), SimError> {
        for l in &self.urdf.links {
            if placed.contains_key(l.name.as_str()) {
                continue;
            }
            let (mut chain, anc) =
                self.climb(parents, l.name.as_str(), |n| placed.contains_key(n))?;
            chain.reverse();
            let mut place = placed[anc].clone();
            for j in chain {
                self.hang(&mut place, j)?;
            }
            placed.insert(l.name.as_str(), place);
        }
        Ok(())
    }

    /// Extends `place` by one joint off the chain (fixed, or the one prismatic joint).
    fn hang(&self, place: &mut Placement, j: &urdf_rs::Joint) -> Result<(), SimError> {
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
                    return Err(self.err(
                        format!("joint `{}` <limit>", j.name),
                        "prismatic gripper joints need finite limits",
                    ));
                }
                place.prismatic = Some(Prismatic {
                    axis: Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
                    lower,
                    upper,
                });
            }
            ref other => {
                return Err(self.err(
                    joint_element(j),
                    format!(
                        "joint type {other:?} off the arm chain is not supported \
                         (only fixed joints and one prismatic gripper joint)"
                    ),
                ))
            }
        }
        Ok(())
    }

    /// Every link in URDF order with its placement and collision primitives.
    fn links(&self, placed: &Placed<'u>) -> Result<Vec<LinkInfo>, SimError> {
        let mut links = Vec::new();
        for l in &self.urdf.links {
            let mut colliders = Vec::new();
            for c in &l.collision {
                if let Some(shape) = self.collision_shape(l, c)? {
                    colliders.push((pose_of(&c.origin), shape));
                }
            }
            links.push(LinkInfo {
                name: l.name.clone(),
                place: placed[l.name.as_str()].clone(),
                colliders,
            });
        }
        Ok(links)
    }

    /// The primitive of a `<collision>` element; `None` for meshes (not loaded: such links
    /// get no collider).
    fn collision_shape(
        &self,
        l: &urdf_rs::Link,
        c: &urdf_rs::Collision,
    ) -> Result<Option<LinkShape>, SimError> {
        let el = || format!("link `{}` <collision>", l.name);
        if !finite(&c.origin.xyz.0) || !finite(&c.origin.rpy.0) {
            return Err(self.err(el(), "non-finite origin"));
        }
        let (shape, dims) = match &c.geometry {
            urdf_rs::Geometry::Box { size } => {
                let h = [size.0[0] / 2.0, size.0[1] / 2.0, size.0[2] / 2.0];
                (LinkShape::Box { half_extents: h }, h.to_vec())
            }
            urdf_rs::Geometry::Cylinder { radius, length } => (
                LinkShape::Cylinder {
                    radius: *radius,
                    half_length: length / 2.0,
                },
                vec![*radius, length / 2.0],
            ),
            urdf_rs::Geometry::Capsule { radius, length } => (
                LinkShape::Capsule {
                    radius: *radius,
                    half_length: length / 2.0,
                },
                vec![*radius, length / 2.0],
            ),
            urdf_rs::Geometry::Sphere { radius } => {
                (LinkShape::Sphere { radius: *radius }, vec![*radius])
            }
            urdf_rs::Geometry::Mesh { .. } => return Ok(None),
        };
        if !dims.iter().all(|d| d.is_finite() && *d > 0.0) {
            return Err(self.err(el(), "geometry dimensions must be finite and positive"));
        }
        Ok(Some(shape))
    }
}

/// Finds the first top-level `<link>` or `<joint>` element that does not parse on its own
/// (urdf-rs' messages carry no location), e.g. ``joint `elbow_joint` ``; `<robot>` when every
/// element parses alone (the document structure itself is broken).
pub(super) fn locate_bad_element(text: &str) -> String {
    let mut blocks = element_blocks(text);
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

/// The `<link>` and `<joint>` elements of `text` as `(offset, tag, text)`, unsorted.
fn element_blocks(text: &str) -> Vec<(usize, &'static str, &str)> {
    let mut blocks = Vec::new();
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
    blocks
}
