//! Arms cut out of a URDF robot description (SPEC §9). Everything about URDF lives here:
//! reading the document, the link tree, the chain from `base_link` to `tip_link`, locking
//! and merging, and the resulting [`ArmModel`].
//!
//! # Semantics
//! * The chain is the path of joints from `base_link` down to `tip_link`. Its `revolute`,
//!   `continuous` and `prismatic` joints, in order from the base, are the arm's n joints
//!   (unless named in `locked_joints`); `fixed` joints on it merge links.
//! * Every other joint in the subtree below the first chain joint is locked at its
//!   `locked_joints` value (0 when absent; held literally, a `<mimic>` is not applied) and
//!   the links it carries are merged, rigidly, into the chain body they hang from. Links
//!   not below the first chain joint are fixed to the world and do not affect the arm.
//!   This is Pinocchio's `buildModelFromUrdf` + `buildReducedModel` locking every joint not
//!   in the arm.
//! * `origin` rpy is `R = Rz(yaw) Ry(pitch) Rx(roll)`; `axis` defaults to (1, 0, 0) and is
//!   normalised; `inertial/origin` places the centre of mass and the axes of the inertia
//!   tensor; a link without `inertial` is massless; q = 0 is the URDF's zero configuration;
//!   `limit effort` is the torque (force) limit, `limit lower/upper` are reported, not
//!   enforced; `dynamics damping` is the default viscous friction; `dynamics friction`,
//!   visual and collision geometry, `<gazebo>`, `<transmission>` and meshes are ignored.
//!
//! # Frames
//! The body of chain joint k is its child link with everything merged into it, expressed
//! in the child link's frame rotated so that the joint axis is its z axis. Each joint is
//! then a fixed transform followed by `Rz(q)` or `Tz(q)` ([`JointGeometry::AxisZ`]).
//!
//! # Parser
//! `roxmltree` reads the XML: it reports malformed documents with their line and column and
//! refuses DTDs, so no entity is ever expanded (no "billion laughs"). urdf-rs was
//! considered; its errors carry neither line nor element ("Elements not properly nested",
//! "custom: invalid float literal"), and it brings three XML stacks and regex into the
//! browser module.

use super::{ArmModel, ArmSource, Body, Joint, JointGeometry, JointType};
use crate::dynamics::spatial::*;
use coopsim_api::FieldError;
use coopsim_api::error::{MAX_MAGNITUDE, escape_token};
use std::collections::{BTreeMap, HashMap};

/// Most XML nodes accepted in one document (a Panda description has 600).
const MAX_XML_NODES: u32 = 1_000_000;

/// A URDF joint's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UrdfJointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
}

impl UrdfJointType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "revolute" => Self::Revolute,
            "continuous" => Self::Continuous,
            "prismatic" => Self::Prismatic,
            "fixed" => Self::Fixed,
            "floating" => Self::Floating,
            "planar" => Self::Planar,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Revolute => "revolute",
            Self::Continuous => "continuous",
            Self::Prismatic => "prismatic",
            Self::Fixed => "fixed",
            Self::Floating => "floating",
            Self::Planar => "planar",
        }
    }

    /// One degree of freedom that the arm can use (revolute, continuous, prismatic).
    fn is_dof(self) -> bool {
        matches!(self, Self::Revolute | Self::Continuous | Self::Prismatic)
    }
}

/// `<inertial>` of a link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrdfInertial {
    /// Pose of the inertial frame (centre of mass, inertia axes) in the link frame.
    pub origin: Frame,
    pub mass: f64,
    /// Inertia about the centre of mass, inertial-frame axes.
    pub inertia: Mat3,
}

/// `<link>`.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfLink {
    pub name: String,
    pub inertial: Option<UrdfInertial>,
    /// Line of the element in the document (1-based).
    pub line: u32,
}

/// `<mimic>` of a joint.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfMimic {
    pub joint: String,
    pub multiplier: f64,
    pub offset: f64,
}

/// `<joint>`.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfJoint {
    pub name: String,
    pub kind: UrdfJointType,
    pub parent: String,
    pub child: String,
    /// Pose of the joint (= child link) frame in the parent link frame at q = 0.
    pub origin: Frame,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// `limit lower/upper`, when both are given (never for continuous joints).
    pub limits: Option<[f64; 2]>,
    /// `limit effort`.
    pub effort: Option<f64>,
    /// `dynamics damping`.
    pub damping: f64,
    pub mimic: Option<UrdfMimic>,
    pub line: u32,
}

/// A URDF document: its links and joints, and the tree they form.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfRobot {
    pub name: String,
    pub links: Vec<UrdfLink>,
    pub joints: Vec<UrdfJoint>,
    link_index: HashMap<String, usize>,
    joint_index: HashMap<String, usize>,
    /// For each link, the joint whose child it is.
    parent_joint: Vec<Option<usize>>,
    /// For each link, the joints whose parent it is, in document order.
    child_joints: Vec<Vec<usize>>,
}

/// Reads the document into elements; `Err` is the message (with line and column).
fn parse_error(text: &str, e: roxmltree::Error) -> String {
    match e {
        roxmltree::Error::DtdDetected => {
            let at = text.find("<!DOCTYPE").or_else(|| text.find("<!ENTITY"));
            let pos = at.map(|i| position(text, i)).unwrap_or_default();
            format!(
                "the URDF has a document type declaration{pos}: DTDs and entity declarations are not accepted (no entity is expanded)"
            )
        }
        e => {
            let pos = e.pos();
            let text = e.to_string();
            let what = text
                .strip_suffix(&format!(" at {}:{}", pos.row, pos.col))
                .unwrap_or(&text);
            format!(
                "the URDF is not well-formed XML at line {}, column {}: {what}",
                pos.row, pos.col
            )
        }
    }
}

/// " at line L, column C" of byte offset `i`.
fn position(text: &str, i: usize) -> String {
    let before = &text[..i.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!(" at line {line}, column {col}")
}

struct Reader<'a, 'input> {
    text: &'input str,
    /// The byte offset of the start of each line of `text`, found once: roxmltree's
    /// `text_pos_at` scans the document from its start at every call, which made reading
    /// a URDF quadratic in its size (a line number is kept for every link and joint).
    line_starts: Vec<usize>,
    _doc: std::marker::PhantomData<&'a roxmltree::Document<'input>>,
}

/// A 1-based line and column (in characters), as roxmltree's `TextPos`.
struct Pos {
    row: u32,
    col: u32,
}

impl<'a, 'input> Reader<'a, 'input> {
    fn new(doc: &'a roxmltree::Document<'input>) -> Self {
        let text = doc.input_text();
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        Reader {
            text,
            line_starts,
            _doc: std::marker::PhantomData,
        }
    }

    /// The line and column of byte offset `at`.
    fn pos(&self, at: usize) -> Pos {
        let line = self.line_starts.partition_point(|&s| s <= at).max(1) - 1;
        let start = self.line_starts.get(line).copied().unwrap_or(0);
        let col = self
            .text
            .get(start..at)
            .map_or(0, |before| before.chars().count());
        Pos {
            row: u32::try_from(line + 1).unwrap_or(u32::MAX),
            col: u32::try_from(col + 1).unwrap_or(u32::MAX),
        }
    }

    fn line(&self, node: roxmltree::Node) -> u32 {
        self.pos(node.range().start).row
    }

    /// `<tag name="..."> (line L)` for messages.
    fn at(&self, node: roxmltree::Node) -> String {
        let pos = self.pos(node.range().start);
        match node.attribute("name") {
            Some(name) => format!(
                "<{} name=\"{name}\"> (line {}, column {})",
                node.tag_name().name(),
                pos.row,
                pos.col
            ),
            None => {
                // Name the link or joint the element belongs to.
                let owner = node
                    .ancestors()
                    .skip(1)
                    .find_map(|a| a.attribute("name").map(|n| (a.tag_name().name(), n)));
                match owner {
                    Some((tag, name)) => format!(
                        "<{}> of {tag} \"{name}\" (line {}, column {})",
                        node.tag_name().name(),
                        pos.row,
                        pos.col
                    ),
                    None => format!(
                        "<{}> (line {}, column {})",
                        node.tag_name().name(),
                        pos.row,
                        pos.col
                    ),
                }
            }
        }
    }

    fn required<'b>(
        &self,
        node: roxmltree::Node<'b, 'input>,
        attr: &str,
    ) -> Result<&'b str, String> {
        node.attribute(attr)
            .ok_or_else(|| format!("{}: the attribute \"{attr}\" is missing", self.at(node)))
    }

    fn number(&self, node: roxmltree::Node, attr: &str, text: &str) -> Result<f64, String> {
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v.abs() <= MAX_MAGNITUDE => Ok(v),
            Ok(v) if v.is_finite() => Err(format!(
                "{}: {attr}=\"{text}\" is beyond the largest magnitude accepted, {MAX_MAGNITUDE:e} (SI units)",
                self.at(node)
            )),
            _ => Err(format!(
                "{}: {attr}=\"{text}\" is not a finite number",
                self.at(node)
            )),
        }
    }

    fn optional_number(&self, node: roxmltree::Node, attr: &str) -> Result<Option<f64>, String> {
        node.attribute(attr)
            .map(|t| self.number(node, attr, t))
            .transpose()
    }

    fn numbers<const N: usize>(
        &self,
        node: roxmltree::Node,
        attr: &str,
        default: [f64; N],
    ) -> Result<[f64; N], String> {
        let Some(text) = node.attribute(attr) else {
            return Ok(default);
        };
        let parts: Vec<&str> = text.split_whitespace().collect();
        if parts.len() != N {
            return Err(format!(
                "{}: {attr}=\"{text}\" must have {N} numbers, it has {}",
                self.at(node),
                parts.len()
            ));
        }
        let mut out = [0.0; N];
        for (k, p) in parts.iter().enumerate() {
            out[k] = self.number(node, attr, p)?;
        }
        Ok(out)
    }

    fn child<'b>(
        &self,
        node: roxmltree::Node<'b, 'input>,
        tag: &str,
    ) -> Option<roxmltree::Node<'b, 'input>> {
        node.children()
            .find(|c| c.is_element() && c.tag_name().name() == tag)
    }

    /// `<origin xyz rpy>` (or URDF 1.1 `quat_xyzw`) as a frame; identity when absent.
    fn origin(&self, parent: roxmltree::Node) -> Result<Frame, String> {
        let Some(node) = self.child(parent, "origin") else {
            return Ok(Frame::IDENTITY);
        };
        let xyz = self.numbers(node, "xyz", [0.0; 3])?;
        let rot = if let Some(text) = node.attribute("quat_xyzw") {
            if node.attribute("rpy").is_some() {
                return Err(format!(
                    "{}: give rpy or quat_xyzw, not both",
                    self.at(node)
                ));
            }
            let [x, y, z, w] = self.numbers(node, "quat_xyzw", [0.0, 0.0, 0.0, 1.0])?;
            let q = Quat::new(w, x, y, z);
            if q.norm() < 1e-12 {
                return Err(format!("{}: quat_xyzw=\"{text}\" is zero", self.at(node)));
            }
            quat_to_matrix(&q.normalize())
        } else {
            let [r, p, y] = self.numbers(node, "rpy", [0.0; 3])?;
            rpy_matrix(r, p, y)
        };
        Ok(Frame::new(rot, vec3(&xyz)))
    }

    fn link(&self, node: roxmltree::Node) -> Result<UrdfLink, String> {
        let name = self.required(node, "name")?.to_string();
        let inertial = match self.child(node, "inertial") {
            None => None,
            Some(inode) => {
                let origin = self.origin(inode)?;
                let mass_node = self
                    .child(inode, "mass")
                    .ok_or_else(|| format!("{}: <inertial> has no <mass>", self.at(node)))?;
                let mass_text = self.required(mass_node, "value")?;
                let mass = self.number(mass_node, "value", mass_text)?;
                if mass < 0.0 {
                    return Err(format!(
                        "{}: the mass {mass} kg is negative",
                        self.at(mass_node)
                    ));
                }
                let inertia_node = self
                    .child(inode, "inertia")
                    .ok_or_else(|| format!("{}: <inertial> has no <inertia>", self.at(node)))?;
                let mut v = [0.0; 6];
                for (k, a) in ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]
                    .iter()
                    .enumerate()
                {
                    let text = self.required(inertia_node, a)?;
                    v[k] = self.number(inertia_node, a, text)?;
                }
                let [ixx, ixy, ixz, iyy, iyz, izz] = v;
                Some(UrdfInertial {
                    origin,
                    mass,
                    inertia: Mat3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz),
                })
            }
        };
        Ok(UrdfLink {
            name,
            inertial,
            line: self.line(node),
        })
    }

    fn joint(&self, node: roxmltree::Node) -> Result<UrdfJoint, String> {
        let name = self.required(node, "name")?.to_string();
        let type_text = self.required(node, "type")?;
        let kind = UrdfJointType::parse(type_text).ok_or_else(|| {
            format!(
                "{}: unknown joint type \"{type_text}\" (revolute, continuous, prismatic, fixed, floating or planar)",
                self.at(node)
            )
        })?;
        let link_of = |tag: &str| -> Result<String, String> {
            let c = self
                .child(node, tag)
                .ok_or_else(|| format!("{}: <{tag} link=\"...\"/> is missing", self.at(node)))?;
            Ok(self.required(c, "link")?.to_string())
        };
        let parent = link_of("parent")?;
        let child = link_of("child")?;
        let origin = self.origin(node)?;
        let axis = match self.child(node, "axis") {
            None => Vec3::x(),
            Some(a) => {
                let v = vec3(&self.numbers(a, "xyz", [1.0, 0.0, 0.0])?);
                let n = v.norm();
                if n < 1e-12 && kind.is_dof() {
                    return Err(format!("{}: the joint axis is zero", self.at(a)));
                }
                if n < 1e-12 { Vec3::x() } else { v / n }
            }
        };
        let (mut limits, mut effort) = (None, None);
        if let Some(l) = self.child(node, "limit") {
            let lower = self.optional_number(l, "lower")?;
            let upper = self.optional_number(l, "upper")?;
            if let (Some(lo), Some(hi)) = (lower, upper)
                && kind != UrdfJointType::Continuous
            {
                if hi < lo {
                    return Err(format!(
                        "{}: upper limit {hi} is below lower limit {lo}",
                        self.at(l)
                    ));
                }
                limits = Some([lo, hi]);
            }
            effort = self.optional_number(l, "effort")?;
            if let Some(e) = effort
                && e < 0.0
            {
                return Err(format!("{}: effort {e} is negative", self.at(l)));
            }
        }
        let damping = match self.child(node, "dynamics") {
            Some(d) => self.optional_number(d, "damping")?.unwrap_or(0.0),
            None => 0.0,
        };
        if damping < 0.0 {
            return Err(format!(
                "{}: dynamics damping {damping} is negative",
                self.at(node)
            ));
        }
        let mimic = match self.child(node, "mimic") {
            None => None,
            Some(m) => Some(UrdfMimic {
                joint: self.required(m, "joint")?.to_string(),
                multiplier: self.optional_number(m, "multiplier")?.unwrap_or(1.0),
                offset: self.optional_number(m, "offset")?.unwrap_or(0.0),
            }),
        };
        Ok(UrdfJoint {
            name,
            kind,
            parent,
            child,
            origin,
            axis,
            limits,
            effort,
            damping,
            mimic,
            line: self.line(node),
        })
    }
}

/// Up to three known names closest to `name` (edit distance), for "did you mean".
pub fn nearest<'a>(name: &str, known: impl Iterator<Item = &'a str>) -> String {
    let mut scored: Vec<(usize, &str)> = known.map(|k| (edit_distance(name, k), k)).collect();
    scored.sort();
    let names: Vec<String> = scored
        .iter()
        .take(3)
        .map(|(_, k)| format!("{k:?}"))
        .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// Levenshtein distance between two names.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}

impl UrdfRobot {
    /// Reads a URDF document. Errors name the element with its line and column.
    pub fn parse(text: &str) -> Result<UrdfRobot, String> {
        let opts = roxmltree::ParsingOptions {
            allow_dtd: false,
            nodes_limit: MAX_XML_NODES,
            ..roxmltree::ParsingOptions::default()
        };
        let doc = roxmltree::Document::parse_with_options(text, opts)
            .map_err(|e| parse_error(text, e))?;
        let r = Reader::new(&doc);
        let root = doc.root_element();
        if root.tag_name().name() != "robot" {
            return Err(format!("the root element is {}, not <robot>", r.at(root)));
        }
        let name = root.attribute("name").unwrap_or("robot").to_string();
        let mut links = Vec::new();
        let mut joints = Vec::new();
        for node in root.children().filter(|n| n.is_element()) {
            match node.tag_name().name() {
                "link" => links.push(r.link(node)?),
                "joint" => joints.push(r.joint(node)?),
                // <material>, <gazebo>, <transmission>, ...: nothing the dynamics use.
                _ => {}
            }
        }
        let mut link_index = HashMap::new();
        for (k, l) in links.iter().enumerate() {
            if let Some(prev) = link_index.insert(l.name.clone(), k) {
                return Err(format!(
                    "link {:?} is defined twice (lines {} and {})",
                    l.name, links[prev].line, l.line
                ));
            }
        }
        let mut joint_index = HashMap::new();
        for (k, j) in joints.iter().enumerate() {
            if let Some(prev) = joint_index.insert(j.name.clone(), k) {
                return Err(format!(
                    "joint {:?} is defined twice (lines {} and {})",
                    j.name, joints[prev].line, j.line
                ));
            }
        }
        let mut parent_joint: Vec<Option<usize>> = vec![None; links.len()];
        let mut child_joints: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        for (k, j) in joints.iter().enumerate() {
            let find = |which: &str, link: &str| {
                link_index.get(link).copied().ok_or_else(|| {
                    format!(
                        "joint {:?} (line {}): its {which} link {link:?} does not exist; nearest link names: {}",
                        j.name,
                        j.line,
                        nearest(link, links.iter().map(|l| l.name.as_str()))
                    )
                })
            };
            let p = find("parent", &j.parent)?;
            let c = find("child", &j.child)?;
            if let Some(other) = parent_joint[c] {
                return Err(format!(
                    "link {:?} has two parents: joints {:?} (line {}) and {:?} (line {}); a URDF is a tree",
                    j.child, joints[other].name, joints[other].line, j.name, j.line
                ));
            }
            parent_joint[c] = Some(k);
            child_joints[p].push(k);
        }
        // Every link has at most one parent; a cycle is then a path upward that never
        // ends. Each link is walked once: a walk stops at a root (the path is acyclic)
        // or at a link an earlier walk proved acyclic; meeting its own walk is a cycle.
        let parent_link: Vec<Option<usize>> = parent_joint
            .iter()
            .map(|pj| pj.and_then(|j| link_index.get(&joints[j].parent).copied()))
            .collect();
        // 0: not seen, 1 + s: on the walk started at s, usize::MAX: acyclic.
        let mut mark = vec![0usize; links.len()];
        for start in 0..links.len() {
            let mut link = start;
            loop {
                if mark[link] == usize::MAX {
                    break;
                }
                if mark[link] == start + 1 {
                    return Err(format!(
                        "the joints form a cycle through link {:?}; a URDF is a tree",
                        links[link].name
                    ));
                }
                mark[link] = start + 1;
                match parent_link[link] {
                    None => break,
                    Some(p) => link = p,
                }
            }
            let mut link = start;
            while mark[link] != usize::MAX {
                mark[link] = usize::MAX;
                match parent_link[link] {
                    None => break,
                    Some(p) => link = p,
                }
            }
        }
        for j in &joints {
            if let Some(m) = &j.mimic
                && !joint_index.contains_key(&m.joint)
            {
                return Err(format!(
                    "joint {:?} (line {}) mimics joint {:?}, which does not exist; nearest joint names: {}",
                    j.name,
                    j.line,
                    m.joint,
                    nearest(&m.joint, joints.iter().map(|j| j.name.as_str()))
                ));
            }
        }
        Ok(UrdfRobot {
            name,
            links,
            joints,
            link_index,
            joint_index,
            parent_joint,
            child_joints,
        })
    }

    /// Links without a parent joint.
    pub fn roots(&self) -> Vec<&str> {
        (0..self.links.len())
            .filter(|&k| self.parent_joint[k].is_none())
            .map(|k| self.links[k].name.as_str())
            .collect()
    }

    /// The link tree as (link, parent link) pairs in document order, for pickers.
    pub fn tree(&self) -> Vec<(String, Option<String>)> {
        self.links
            .iter()
            .enumerate()
            .map(|(k, l)| {
                (
                    l.name.clone(),
                    self.parent_joint[k].map(|j| self.joints[j].parent.clone()),
                )
            })
            .collect()
    }

    fn link_id(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    pub fn joint(&self, name: &str) -> Option<&UrdfJoint> {
        self.joint_index.get(name).map(|&k| &self.joints[k])
    }
}

/// What to cut out of a URDF robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSpec<'a> {
    /// None: the root link.
    pub base_link: Option<&'a str>,
    pub tip_link: &'a str,
    pub locked_joints: &'a BTreeMap<String, f64>,
}

/// Where an error belongs in the arm's model object.
#[derive(Debug, Clone, PartialEq)]
pub enum ChainError {
    /// The document (`urdf`).
    Document(String),
    BaseLink(String),
    TipLink(String),
    /// `locked_joints/<name>`.
    LockedJoint(String, String),
}

impl ChainError {
    /// As a field error under `field` (the model's JSON pointer).
    pub fn at(self, field: &str, document_key: &str) -> FieldError {
        match self {
            ChainError::Document(m) => FieldError::new(format!("{field}/{document_key}"), m),
            ChainError::BaseLink(m) => FieldError::new(format!("{field}/base_link"), m),
            ChainError::TipLink(m) => FieldError::new(format!("{field}/tip_link"), m),
            ChainError::LockedJoint(j, m) => {
                FieldError::new(format!("{field}/locked_joints/{}", escape_token(&j)), m)
            }
        }
    }
}

/// An arm built from a URDF chain, with what the user should know about it.
#[derive(Debug, Clone)]
pub struct UrdfArm {
    pub model: ArmModel,
    /// The URDF `dynamics damping` of each chain joint (the default friction).
    pub damping: JVec,
    pub warnings: Vec<String>,
}

/// How a joint on the path or below it enters the arm.
enum Role {
    /// A degree of freedom of the arm.
    Dof,
    /// A rigid transform (fixed, or held at a value).
    Rigid(Frame),
}

impl UrdfRobot {
    /// The rigid transform of a joint held at `value` (parent link to child link).
    fn held(&self, j: &UrdfJoint, value: f64) -> Frame {
        let motion = match j.kind {
            UrdfJointType::Revolute | UrdfJointType::Continuous => {
                Frame::new(axis_angle_matrix(&j.axis, value), Vec3::zeros())
            }
            UrdfJointType::Prismatic => Frame::new(Mat3::identity(), j.axis * value),
            // Held at their zero pose (a single value cannot place them).
            UrdfJointType::Fixed | UrdfJointType::Floating | UrdfJointType::Planar => {
                Frame::IDENTITY
            }
        };
        j.origin.compose(&motion)
    }

    /// Adds link `link` (pose `x` in the body frame) and everything below it that is not
    /// the chain's next joint into `body`, in depth-first pre-order (the order of the
    /// document). Walked with an explicit stack, not recursion: a URDF may hang thousands
    /// of links below one link, deeper than a thread's stack would take.
    #[allow(clippy::too_many_arguments)]
    fn merge_subtree(
        &self,
        link: usize,
        x: Frame,
        stop_joint: Option<usize>,
        locked: &BTreeMap<String, f64>,
        body: &mut Body,
        names: &mut Vec<String>,
        warnings: &mut Vec<String>,
    ) {
        // A link to add, or a joint (with its parent link's pose) to follow.
        enum Item {
            Link(usize, Frame),
            Joint(usize, Frame),
        }
        let mut stack = vec![Item::Link(link, x)];
        while let Some(item) = stack.pop() {
            match item {
                Item::Link(link, x) => {
                    let l = &self.links[link];
                    names.push(l.name.clone());
                    if let Some(inertial) = &l.inertial {
                        let frame = x.compose(&inertial.origin);
                        let part = Body {
                            mass: inertial.mass,
                            com: Vec3::zeros(),
                            inertia: inertial.inertia,
                        }
                        .transformed(&frame);
                        *body = body.merged(&part);
                    }
                    // Reversed: the first child joint is popped (followed) first.
                    for &jk in self.child_joints[link].iter().rev() {
                        if Some(jk) != stop_joint {
                            stack.push(Item::Joint(jk, x));
                        }
                    }
                }
                Item::Joint(jk, x) => {
                    let j = &self.joints[jk];
                    let value = locked.get(&j.name).copied().unwrap_or(0.0);
                    if matches!(j.kind, UrdfJointType::Floating | UrdfJointType::Planar) {
                        warnings.push(format!(
                            "{} joint {:?} below the chain is held at its zero pose; its links are merged into the arm",
                            j.kind.name(),
                            j.name
                        ));
                    }
                    if let Some(m) = &j.mimic
                        && !locked.contains_key(&j.name)
                        && let Some(&master) = locked.get(&m.joint)
                        && master != 0.0
                    {
                        warnings.push(format!(
                            "joint {:?} mimics {:?} (locked at {master}) but is itself locked at 0: a mimic is not applied to locked joints; name {:?} in locked_joints to hold it elsewhere",
                            j.name, m.joint, j.name
                        ));
                    }
                    // The chain's next moving joint may lie below a fixed or locked joint
                    // of the chain: it is looked for at every depth (`stop_joint`).
                    let child = self.link_index[&j.child];
                    stack.push(Item::Link(child, x.compose(&self.held(j, value))));
                }
            }
        }
    }

    /// Cuts the arm out of the robot (SPEC §9). `base` is the pose of `base_link` in the
    /// world, `tool` the tool frame in `tip_link`.
    pub fn chain(&self, spec: &ChainSpec, base: Frame, tool: Frame) -> Result<UrdfArm, ChainError> {
        let link_names = || self.links.iter().map(|l| l.name.as_str());
        let base_id = match spec.base_link {
            Some(name) => self.link_id(name).ok_or_else(|| {
                ChainError::BaseLink(format!(
                    "the URDF has no link {name:?}; nearest link names: {}",
                    nearest(name, link_names())
                ))
            })?,
            None => match self.roots().as_slice() {
                [one] => self.link_index[*one],
                many => {
                    return Err(ChainError::BaseLink(format!(
                        "the URDF has {} root links ({}): name the base_link",
                        many.len(),
                        many.join(", ")
                    )));
                }
            },
        };
        let tip_id = self.link_id(spec.tip_link).ok_or_else(|| {
            ChainError::TipLink(format!(
                "the URDF has no link {:?}; nearest link names: {}",
                spec.tip_link,
                nearest(spec.tip_link, link_names())
            ))
        })?;
        for name in spec.locked_joints.keys() {
            if self.joint(name).is_none() {
                return Err(ChainError::LockedJoint(
                    name.clone(),
                    format!(
                        "the URDF has no joint {name:?}; nearest joint names: {}",
                        nearest(name, self.joints.iter().map(|j| j.name.as_str()))
                    ),
                ));
            }
        }
        // The path of joints from the tip up to the base.
        let mut path = Vec::new();
        let mut link = tip_id;
        while link != base_id {
            match self.parent_joint[link] {
                Some(j) => {
                    path.push(j);
                    link = self.link_index[&self.joints[j].parent];
                }
                None => {
                    return Err(ChainError::TipLink(format!(
                        "tip_link {:?} does not descend from base_link {:?}: going up from the tip the tree ends at root link {:?}",
                        spec.tip_link, self.links[base_id].name, self.links[link].name
                    )));
                }
            }
        }
        path.reverse();
        let mut roles = Vec::with_capacity(path.len());
        for &jk in &path {
            let j = &self.joints[jk];
            let role = if let Some(&v) = spec.locked_joints.get(&j.name) {
                Role::Rigid(self.held(j, v))
            } else {
                match j.kind {
                    UrdfJointType::Fixed => Role::Rigid(j.origin),
                    UrdfJointType::Floating | UrdfJointType::Planar => {
                        return Err(ChainError::Document(format!(
                            "joint {:?} (line {}) on the chain from {:?} to {:?} is {}: an arm joint must be revolute, continuous or prismatic (lock it in locked_joints, or choose another base_link)",
                            j.name,
                            j.line,
                            self.links[base_id].name,
                            spec.tip_link,
                            j.kind.name()
                        )));
                    }
                    _ => {
                        if let Some(m) = &j.mimic {
                            return Err(ChainError::Document(format!(
                                "joint {:?} (line {}) on the chain mimics {:?}: coupled joints are not supported; name {:?} in locked_joints to hold it",
                                j.name, j.line, m.joint, j.name
                            )));
                        }
                        Role::Dof
                    }
                }
            };
            roles.push(role);
        }
        let dof: Vec<usize> = (0..path.len())
            .filter(|&k| matches!(roles[k], Role::Dof))
            .collect();
        let n = dof.len();
        if !(coopsim_api::MIN_JOINTS..=MAX_JOINTS).contains(&n) {
            let names: Vec<&str> = dof
                .iter()
                .map(|&k| self.joints[path[k]].name.as_str())
                .collect();
            return Err(ChainError::TipLink(format!(
                "the chain from {:?} to {:?} has {n} moving joints ({}): an arm needs at least {} (the scheme controls 6 task-space degrees of freedom) and at most {MAX_JOINTS} (the simulator's capacity)",
                self.links[base_id].name,
                spec.tip_link,
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                },
                coopsim_api::MIN_JOINTS
            )));
        }
        let mut warnings = Vec::new();
        for (name, &v) in spec.locked_joints {
            if let Some(j) = self.joint(name)
                && let Some([lo, hi]) = j.limits
                && !(lo..=hi).contains(&v)
            {
                warnings.push(format!(
                    "locked joint {name:?} is held at {v}, outside its URDF range [{lo}, {hi}]"
                ));
            }
        }
        let mut joints = [Joint::default(); MAX_JOINTS];
        let mut bodies = [Body::default(); MAX_JOINTS];
        let mut body_links = vec![Vec::new(); n];
        let mut joint_names = Vec::with_capacity(n);
        let mut damping = JVec::zeros();
        let mut efforts = JVec::repeat(f64::INFINITY);
        let mut any_effort = false;
        // Pose of the current link in the current body frame (the base frame before the
        // first joint).
        let mut x = Frame::IDENTITY;
        let mut k = 0;
        for (p, &jk) in path.iter().enumerate() {
            let j = &self.joints[jk];
            match &roles[p] {
                // A link between two chain joints belongs to the previous body (merged
                // when that body's subtree is walked); before the first joint it is fixed
                // to the world.
                Role::Rigid(t) => x = x.compose(t),
                Role::Dof => {
                    let align = rotation_z_to(&j.axis);
                    let origin = x
                        .compose(&j.origin)
                        .compose(&Frame::new(align, Vec3::zeros()));
                    joints[k] = Joint {
                        kind: if j.kind == UrdfJointType::Prismatic {
                            JointType::Prismatic
                        } else {
                            JointType::Revolute
                        },
                        geometry: JointGeometry::AxisZ { origin },
                        limits: j.limits,
                    };
                    joint_names.push(j.name.clone());
                    damping[k] = j.damping;
                    if let Some(e) = j.effort
                        && e > 0.0
                    {
                        efforts[k] = e;
                        any_effort = true;
                    }
                    // The body: the child link and everything hanging from it, up to the
                    // next chain joint, in the rotated frame.
                    let child = self.link_index[&j.child];
                    let next = dof.get(k + 1).map(|&pn| path[pn]);
                    let mut body = Body::default();
                    let to_body = Frame::new(align.transpose(), Vec3::zeros());
                    self.merge_subtree(
                        child,
                        to_body,
                        next,
                        spec.locked_joints,
                        &mut body,
                        &mut body_links[k],
                        &mut warnings,
                    );
                    bodies[k] = body;
                    x = to_body;
                    k += 1;
                }
            }
        }
        // `x` is now the tip link in the last body frame.
        let tool = x.compose(&tool);
        let in_arm: std::collections::HashSet<&str> =
            body_links.iter().flatten().map(String::as_str).collect();
        for (link_k, l) in self.links.iter().enumerate() {
            if let Some(inertial) = &l.inertial
                && in_arm.contains(l.name.as_str())
            {
                let e = inertial.inertia.symmetric_eigen().eigenvalues;
                let (a, b, c) = (e[0], e[1], e[2]);
                let slack = 1e-12 * (a.abs() + b.abs() + c.abs()).max(1e-300);
                if a < -slack
                    || b < -slack
                    || c < -slack
                    || a + b < c - slack
                    || a + c < b - slack
                    || b + c < a - slack
                {
                    warnings.push(format!(
                        "link {:?} (line {}): principal inertias ({a:.6e}, {b:.6e}, {c:.6e}) kg m^2 are not those of a rigid body (a negative value or the triangle inequality violated); kept as given",
                        l.name, self.links[link_k].line
                    ));
                }
            }
        }
        let model = ArmModel {
            name: self.name.clone(),
            n,
            joints,
            bodies,
            joint_names,
            base,
            tool,
            friction: damping,
            torque_limits: any_effort.then_some(efforts),
            source: ArmSource::Urdf { body_links },
        };
        Ok(UrdfArm {
            model,
            damping,
            warnings,
        })
    }
}
