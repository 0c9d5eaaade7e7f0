//! Loading and validating the robot description (URDF) into a planar floating-base [`Model`].
//!
//! Parsing is done by `urdf-rs`; what it hides (whether `<limit>` or `<axis>` were written at all —
//! it silently substitutes `[0, 0]` and the x axis — and the `<transmission>` elements that carry the
//! rotor inertia) is read from the same text with `roxmltree`. Every failure is a [`ModelError`]
//! that names the offending element; no input makes the loader panic.
//!
//! Rotor inertia: URDF has no field for it. It lives in each actuated joint's `<transmission>`:
//! `<actuator><mechanicalReduction>N</mechanicalReduction><rotorInertia>I</rotorInertia></actuator>`
//! (motor-side inertia, kg m^2); the joint-side reflected inertia is N^2 I. A joint without a
//! transmission has none (N = 1, I = 0).

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::path::Path;

use crate::files;
use crate::model::{Foot, Joint, Link, Model, GRAVITY, MAX_JOINTS_PER_LEG};

/// What can go wrong when loading a robot description.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    /// The file could not be read.
    Io {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
    /// The text is not well-formed URDF.
    Malformed {
        /// The parser's message.
        message: String,
    },
    /// A parameter outside its physical range ([`Model::check_physical`]).
    OutOfRange {
        /// Which parameter, with its unit.
        parameter: String,
        /// Its value.
        value: f64,
        /// The range's lower end.
        lo: f64,
        /// The range's upper end.
        hi: f64,
    },
    /// A revolute joint turns about another axis than the pitch axis (+-y), or has no `<axis>`.
    NotPitchAxis {
        /// The joint.
        joint: String,
        /// The axis as written (`None` if missing).
        axis: Option<[f64; 3]>,
    },
    /// A revolute joint has no `<limit>` or an inconsistent one.
    BadLimit {
        /// The joint.
        joint: String,
        /// What is wrong.
        reason: String,
    },
    /// A link's `<inertial>` is missing or not physical.
    BadInertial {
        /// The link.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// A shin has no foot frame (a massless link fixed to it).
    MissingFoot {
        /// The shin link.
        shin: String,
    },
    /// Two links or two joints share a name.
    DuplicateName {
        /// "link" or "joint".
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// An element leaves the sagittal plane (y offset, roll or yaw).
    NotPlanar {
        /// The element, e.g. `joint 'left_hip' origin`.
        element: String,
        /// What is wrong.
        reason: String,
    },
    /// The tree is not a torso with two legs of equal chains of revolute joints, each ending in a
    /// point foot.
    Topology {
        /// What is wrong.
        reason: String,
    },
    /// A valid model that the code it is given to is not built for (e.g. its joints per leg).
    Unsupported {
        /// What is supported and what the model has.
        reason: String,
    },
    /// A `<transmission>` is malformed or names an unknown joint.
    BadTransmission {
        /// The transmission.
        transmission: String,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::Io { path, message } => write!(f, "cannot read robot description '{path}': {message}"),
            ModelError::Malformed { message } => write!(f, "malformed URDF: {message}"),
            ModelError::NotPitchAxis { joint, axis: None } => {
                write!(f, "joint '{joint}': no <axis>; planar joints must turn about the pitch axis (0 1 0)")
            }
            ModelError::NotPitchAxis { joint, axis: Some(a) } => {
                write!(f, "joint '{joint}': axis ({} {} {}) is not the pitch axis (0 +-1 0)", a[0], a[1], a[2])
            }
            ModelError::OutOfRange { parameter, value, lo, hi } => {
                write!(f, "{parameter} = {value:?} is outside the physical range [{lo:?}, {hi:?}]")
            }
            ModelError::BadLimit { joint, reason } => write!(f, "joint '{joint}' <limit>: {reason}"),
            ModelError::BadInertial { link, reason } => write!(f, "link '{link}' <inertial>: {reason}"),
            ModelError::MissingFoot { shin } => {
                write!(f, "link '{shin}': no foot frame (a massless link attached by a fixed joint) at the shin end")
            }
            ModelError::DuplicateName { kind, name } => write!(f, "duplicate {kind} name '{name}'"),
            ModelError::NotPlanar { element, reason } => write!(f, "{element}: not planar: {reason}"),
            ModelError::Topology { reason } => write!(f, "not a planar biped with point feet: {reason}"),
            ModelError::Unsupported { reason } => write!(f, "{reason}"),
            ModelError::BadTransmission { transmission, reason } => {
                write!(f, "transmission '{transmission}': {reason}")
            }
        }
    }
}

impl std::error::Error for ModelError {}

/// The AMBER-3M description shipped with the crate.
pub const AMBER3M_URDF: &str = include_str!("../amber3m.urdf");
/// The RABBIT description shipped with the crate (Chevallereau et al. 2003).
pub const RABBIT_URDF: &str = include_str!("../rabbit.urdf");
/// The robots shipped with the crate: name (the URDF's robot name and the stem of
/// `models/NAME.urdf` / `NAME.xml`, `gaits/NAME.json`) and description.
pub const SHIPPED_ROBOTS: [(&str, &str); 2] = [("amber3m", AMBER3M_URDF), ("rabbit", RABBIT_URDF)];

impl Model {
    /// The AMBER-3M model from the description shipped in `models/amber3m.urdf`, rotor inertia on.
    pub fn amber3m() -> Model {
        Model::from_urdf_str(AMBER3M_URDF).expect("the shipped amber3m.urdf is valid (tested)")
    }

    /// A shipped robot by name ([`SHIPPED_ROBOTS`]), rotor inertia on.
    pub fn shipped(name: &str) -> Result<Model, ModelError> {
        let (_, text) = SHIPPED_ROBOTS.iter().find(|(n, _)| *n == name).ok_or_else(|| ModelError::Io {
            path: name.to_string(),
            message: format!(
                "no shipped robot of that name (there are: {})",
                SHIPPED_ROBOTS.map(|(n, _)| n).join(", ")
            ),
        })?;
        Model::from_urdf_str(text)
    }

    /// Load and validate a URDF file (at most [`files::MAX_DESCRIPTION_BYTES`]).
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Model, ModelError> {
        let p = path.as_ref();
        let text = files::read_text(p, files::MAX_DESCRIPTION_BYTES, "URDF")
            .map_err(|message| ModelError::Io { path: p.display().to_string(), message })?;
        Model::from_urdf_str(&text)
    }

    /// Load and validate URDF text: nested at most [`files::MAX_XML_DEPTH`] levels (checked on
    /// the raw text: both parsers recurse per level), every parameter in its physical range
    /// ([`Model::check_physical`]).
    pub fn from_urdf_str(text: &str) -> Result<Model, ModelError> {
        files::check_xml_depth(text, "URDF").map_err(|message| ModelError::Malformed { message })?;
        // urdf-rs is not documented to be panic-free on arbitrary input: contain it.
        let parsed = std::panic::catch_unwind(|| urdf_rs::read_from_string(text))
            .map_err(|_| ModelError::Malformed { message: "the URDF parser panicked".into() })?
            .map_err(|e| ModelError::Malformed { message: e.to_string() })?;
        let doc = roxmltree::Document::parse(text).map_err(|e| ModelError::Malformed { message: e.to_string() })?;
        build(&parsed, &doc)
    }
}

/// What roxmltree tells about a joint element that urdf-rs does not.
struct JointXml {
    has_limit: bool,
    has_axis: bool,
}

fn build(robot: &urdf_rs::Robot, doc: &roxmltree::Document) -> Result<Model, ModelError> {
    let mut link_names = HashSet::new();
    for l in &robot.links {
        if !link_names.insert(l.name.as_str()) {
            return Err(ModelError::DuplicateName { kind: "link", name: l.name.clone() });
        }
    }
    let mut joint_names = HashSet::new();
    for j in &robot.joints {
        if !joint_names.insert(j.name.as_str()) {
            return Err(ModelError::DuplicateName { kind: "joint", name: j.name.clone() });
        }
        for end in [&j.parent.link, &j.child.link] {
            if !link_names.contains(end.as_str()) {
                return Err(ModelError::Topology { reason: format!("joint '{}' names unknown link '{end}'", j.name) });
            }
        }
    }
    let root = doc.root_element();
    let mut xml: HashMap<String, JointXml> = HashMap::new();
    let mut inertial_present: HashSet<String> = HashSet::new();
    for n in root.children().filter(|n| n.is_element()) {
        match n.tag_name().name() {
            "joint" => {
                let name = n.attribute("name").unwrap_or_default().to_string();
                let has = |t: &str| n.children().any(|c| c.is_element() && c.tag_name().name() == t);
                xml.insert(name, JointXml { has_limit: has("limit"), has_axis: has("axis") });
            }
            "link" if child_element(n, "inertial").is_some() => {
                inertial_present.insert(n.attribute("name").unwrap_or_default().to_string());
            }
            _ => {}
        }
    }
    let transmissions = read_transmissions(&root, &joint_names)?;

    let links: HashMap<&str, &urdf_rs::Link> = robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    let children =
        |parent: &str| -> Vec<&urdf_rs::Joint> { robot.joints.iter().filter(|j| j.parent.link == parent).collect() };
    let child_links: HashSet<&str> = robot.joints.iter().map(|j| j.child.link.as_str()).collect();
    let roots: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).filter(|n| !child_links.contains(n)).collect();
    if roots.len() != 1 {
        return Err(ModelError::Topology { reason: format!("expected one root link (the torso), found {roots:?}") });
    }
    let torso = roots[0];
    let hips: Vec<&urdf_rs::Joint> = children(torso);
    if hips.len() != 2 {
        return Err(ModelError::Topology {
            reason: format!("the torso '{torso}' must carry exactly two hip joints, found {}", hips.len()),
        });
    }

    let mut out_links: Vec<Link> = vec![make_link(links[torso], None, None, inertial_present.contains(torso))?];
    let mut out_joints: Vec<Joint> = Vec::new();
    let mut feet: Vec<Foot> = Vec::with_capacity(2);
    let mut per_leg: Vec<(String, usize)> = Vec::with_capacity(2);
    for hip in hips {
        // Down the leg: each link carries one revolute joint to the next, until the last, which
        // carries the foot frame.
        let mut parent_idx = 0;
        let mut joint = hip;
        let mut count = 0;
        let last = loop {
            let idx = out_links.len();
            let child = joint.child.link.as_str();
            out_joints.push(make_joint(joint, &xml, &transmissions)?);
            out_links.push(make_link(links[child], Some(parent_idx), Some(joint), inertial_present.contains(child))?);
            count += 1;
            let next: Vec<&urdf_rs::Joint> =
                children(child).into_iter().filter(|j| j.joint_type != urdf_rs::JointType::Fixed).collect();
            match next.as_slice() {
                [] => break (idx, child),
                [j] if count < MAX_JOINTS_PER_LEG => {
                    if children(child).iter().any(|j| j.joint_type == urdf_rs::JointType::Fixed) {
                        return Err(ModelError::Topology {
                            reason: format!(
                                "link '{child}' carries both a joint down the leg and a fixed frame; \
                                 only the last link of a leg carries the foot"
                            ),
                        });
                    }
                    (parent_idx, joint) = (idx, j);
                }
                [_] => {
                    return Err(ModelError::Topology {
                        reason: format!("the leg from hip '{}' has more than {MAX_JOINTS_PER_LEG} joints", hip.name),
                    })
                }
                _ => {
                    return Err(ModelError::Topology {
                        reason: format!(
                            "link '{child}' must carry at most one joint down the leg, found {}",
                            next.len()
                        ),
                    })
                }
            }
        };
        let (foot_parent, shin) = last;
        per_leg.push((hip.name.clone(), count));
        let foot_joint = children(shin).into_iter().find(|j| j.joint_type == urdf_rs::JointType::Fixed);
        let Some(fj) = foot_joint else {
            return Err(ModelError::MissingFoot { shin: shin.to_string() });
        };
        let foot_link = links[fj.child.link.as_str()];
        if inertial_present.contains(foot_link.name.as_str()) && foot_link.inertial.mass.value != 0.0 {
            return Err(ModelError::BadInertial {
                link: foot_link.name.clone(),
                reason: "a point-foot frame must be massless".into(),
            });
        }
        let offset = planar_origin(&fj.origin, &format!("joint '{}' origin", fj.name))?;
        feet.push(Foot { name: foot_link.name.clone(), link: foot_parent, offset: [offset.0, offset.1] });
    }
    if per_leg[0].1 != per_leg[1].1 {
        return Err(ModelError::Topology {
            reason: format!(
                "the legs differ: hip '{}' starts {} joints, hip '{}' {}",
                per_leg[0].0, per_leg[0].1, per_leg[1].0, per_leg[1].1
            ),
        });
    }
    let links = out_links;
    let joints = out_joints;
    let feet: [Foot; 2] = feet.try_into().map_err(|_| ModelError::Topology { reason: "foot count".into() })?;
    let model = Model { name: robot.name.clone(), links, joints, feet, gravity: GRAVITY, rotor_inertia_enabled: true };
    model.check_physical()?;
    Ok(model)
}

/// (x, z, pitch) of a pose that must stay in the sagittal plane.
fn planar_origin(p: &urdf_rs::Pose, element: &str) -> Result<(f64, f64, f64), ModelError> {
    let (xyz, rpy) = (p.xyz.0, p.rpy.0);
    if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
        return Err(ModelError::NotPlanar { element: element.into(), reason: "non-finite number".into() });
    }
    if xyz[1].abs() > 1e-12 {
        return Err(ModelError::NotPlanar { element: element.into(), reason: format!("y offset {}", xyz[1]) });
    }
    if rpy[0].abs() > 1e-12 || rpy[2].abs() > 1e-12 {
        return Err(ModelError::NotPlanar {
            element: element.into(),
            reason: format!("roll {} / yaw {} (only pitch is allowed)", rpy[0], rpy[2]),
        });
    }
    Ok((xyz[0], xyz[2], rpy[1]))
}

fn make_link(
    l: &urdf_rs::Link,
    parent: Option<usize>,
    joint: Option<&urdf_rs::Joint>,
    has_inertial: bool,
) -> Result<Link, ModelError> {
    let bad = |reason: String| ModelError::BadInertial { link: l.name.clone(), reason };
    if !has_inertial {
        return Err(bad("missing".into()));
    }
    let m = l.inertial.mass.value;
    let i = &l.inertial.inertia;
    if !(m.is_finite() && m > 0.0) {
        return Err(bad(format!("mass {m} must be positive")));
    }
    for (name, v) in [("ixx", i.ixx), ("iyy", i.iyy), ("izz", i.izz)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!("{name} = {v} must be positive")));
        }
    }
    let (cx, cz, _) = planar_origin(&l.inertial.origin, &format!("link '{}' inertial origin", l.name))?;
    let (origin, pitch, sign) = match joint {
        None => ([0.0, 0.0], 0.0, 1.0),
        Some(j) => {
            let (x, z, p) = planar_origin(&j.origin, &format!("joint '{}' origin", j.name))?;
            let a = j.axis.xyz.0;
            let sign = if a[1] > 0.0 { 1.0 } else { -1.0 };
            ([x, z], p, sign)
        }
    };
    Ok(Link {
        name: l.name.clone(),
        parent,
        joint_origin: origin,
        joint_pitch: pitch,
        axis_sign: sign,
        mass: m,
        com: [cx, cz],
        inertia: i.iyy,
    })
}

fn make_joint(
    j: &urdf_rs::Joint,
    xml: &HashMap<String, JointXml>,
    trans: &HashMap<String, (f64, f64)>,
) -> Result<Joint, ModelError> {
    if j.joint_type != urdf_rs::JointType::Revolute {
        return Err(ModelError::Topology {
            reason: format!("joint '{}' must be revolute (is {:?})", j.name, j.joint_type),
        });
    }
    let info = xml.get(&j.name);
    if !info.is_some_and(|i| i.has_axis) {
        return Err(ModelError::NotPitchAxis { joint: j.name.clone(), axis: None });
    }
    let a = j.axis.xyz.0;
    let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if !(norm > 0.0) || (a[1].abs() / norm - 1.0).abs() > 1e-9 {
        return Err(ModelError::NotPitchAxis { joint: j.name.clone(), axis: Some(a) });
    }
    if !info.is_some_and(|i| i.has_limit) {
        return Err(ModelError::BadLimit {
            joint: j.name.clone(),
            reason: "missing (a revolute joint needs limits)".into(),
        });
    }
    let l = &j.limit;
    let bad = |reason: String| ModelError::BadLimit { joint: j.name.clone(), reason };
    if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper) {
        return Err(bad(format!("lower {} must be below upper {}", l.lower, l.upper)));
    }
    if !(l.velocity.is_finite() && l.velocity > 0.0) {
        return Err(bad(format!("velocity {} must be positive", l.velocity)));
    }
    if !(l.effort.is_finite() && l.effort > 0.0) {
        return Err(bad(format!("effort {} must be positive", l.effort)));
    }
    let (gear, rotor) = trans.get(&j.name).copied().unwrap_or((1.0, 0.0));
    Ok(Joint {
        name: j.name.clone(),
        lower: l.lower,
        upper: l.upper,
        velocity_limit: l.velocity,
        torque_limit: l.effort,
        gear_ratio: gear,
        rotor_inertia: rotor,
    })
}

/// joint name -> (gear ratio, rotor inertia) from `<transmission>` elements.
fn child_element<'a, 'i>(n: roxmltree::Node<'a, 'i>, tag: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.is_element() && c.tag_name().name() == tag)
}

fn read_transmissions(
    root: &roxmltree::Node,
    joints: &HashSet<&str>,
) -> Result<HashMap<String, (f64, f64)>, ModelError> {
    let mut out = HashMap::new();
    for t in root.children().filter(|n| n.is_element() && n.tag_name().name() == "transmission") {
        let tname = t.attribute("name").unwrap_or("(unnamed)").to_string();
        let bad = |reason: String| ModelError::BadTransmission { transmission: tname.clone(), reason };
        let joint = child_element(t, "joint")
            .and_then(|j| j.attribute("name"))
            .ok_or_else(|| bad("no <joint name=...>".into()))?;
        if !joints.contains(joint) {
            return Err(bad(format!("names unknown joint '{joint}'")));
        }
        let Some(act) = child_element(t, "actuator") else {
            return Err(bad("no <actuator>".into()));
        };
        let number = |tag: &str, default: f64| -> Result<f64, ModelError> {
            match child_element(act, tag) {
                None => Ok(default),
                Some(n) => {
                    let s = n.text().unwrap_or("").trim();
                    let v: f64 = s.parse().map_err(|_| bad(format!("<{tag}> '{s}' is not a number")))?;
                    if !v.is_finite() || v < 0.0 || (tag == "mechanicalReduction" && v == 0.0) {
                        return Err(bad(format!("<{tag}> {v} is not physical")));
                    }
                    Ok(v)
                }
            }
        };
        let gear = number("mechanicalReduction", 1.0)?;
        let rotor = number("rotorInertia", 0.0)?;
        if out.insert(joint.to_string(), (gear, rotor)).is_some() {
            return Err(bad(format!("joint '{joint}' has two transmissions")));
        }
    }
    Ok(out)
}
