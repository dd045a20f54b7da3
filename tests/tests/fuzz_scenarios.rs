//! Fuzzing of the scenario parser, the validator and the compile step (issue 9, "New checks
//! in CI"), with proptest: scenarios are made by mutating valid ones (every preset and the
//! reference fixtures `tests/fixtures/dev*.json`) at the JSON level, and every input must
//!
//! * never make `parse_scenario` or `Simulation::new` (or a short run) panic;
//! * when rejected, name the problem and a field: a JSON pointer (`""` or starting with
//!   `/`) that resolves in the submitted document, or whose parent does (a missing field);
//! * when accepted, run a few steps and give a result of finite numbers only (or a
//!   `SimError` with a message, never a NaN presented as a valid result).
//!
//! The mutations: numbers replaced by extreme values (1e308, -0, 5e-324, huge integers,
//! numbers as strings, literals JSON has no number for such as `1e400` or `NaN`), array
//! lengths changed, keys dropped, duplicated or added, types changed, subtrees of other
//! seeds spliced in, arm models swapped (built-in names, `{"builtin"}` objects with
//! overrides, random inline DH robots, the Panda's and the UR5's URDF and random URDF
//! chains, with the URDF text mutated: truncated, tags or elements removed or duplicated,
//! attributes changed, bytes inserted, a DOCTYPE with entities, huge origins, zero axes,
//! mimics, cycles, a deep tree of fixed links), the set-up by inverse kinematics from
//! random object poses (`object.pose0`, reachable or not, random `q_seed`), random and
//! non-unit quaternions, and a few edits of the JSON text itself. To reach the run with
//! random robots, a swapped model can come with a "twin" set-up: both arms the same robot at
//! the same base with the same grasp and the same `q0` (or the same IK target), a closed
//! chain by construction.
//!
//! Budget: each fuzz test runs `DEFAULT_CASES` cases (about 60 s for the file in the dev
//! profile on a 2-core machine). `COOPSIM_FUZZ_CASES=N` sets the cases per test,
//! `COOPSIM_FUZZ_SECONDS=S` runs each test for S seconds instead (with a new seed from the
//! clock), `COOPSIM_FUZZ_SEED=U64` sets the random seed (printed at the start and in every
//! failure; `clock` for a new one; by default a fixed seed per test, so that CI checks the
//! same inputs every run), e.g.
//!
//! ```text
//! COOPSIM_FUZZ_SECONDS=600 cargo test -p coopsim-tests --test fuzz_scenarios -- --nocapture
//! ```
//!
//! A failure prints the minimal (shrunk) list of mutations and the input text. Each test
//! ends with a summary on stderr (`--nocapture`): inputs per second, how many were
//! rejected where, the fields named most, and messages that show a NaN or an infinity
//! computed from finite input (a wrong diagnosis: the test fails on any).
//! `COOPSIM_FUZZ_SAVE=DIR` saves those inputs; the ignored test `replay` runs saved inputs
//! (`COOPSIM_FUZZ_REPLAY=FILE_OR_DIR`) through the same checks.
//!
//! The tests at the end are the minimal cases of what the fuzzing found, each a
//! regression test of its fix.

use coopsim_api::{SimResult, ValidationErrors};
use coopsim_sim::Simulation;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::strategy::Union;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestError, TestRunner};
use serde_json::{Map, Value, json};
use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, Once, OnceLock};
use std::time::Instant;

/// Cases of each fuzz test by default: about 60 s for the three together in the dev
/// profile on a 2-core machine (see the module docs).
const DEFAULT_CASES: [u32; 3] = [12000, 9000, 12000];
/// Steps of the short run of every accepted scenario.
const RUN_STEPS: u64 = 10;

// ---------------------------------------------------------------------------------------
// Seeds: the valid scenarios that are mutated.

struct Seed {
    name: String,
    doc: Value,
}

fn seeds() -> &'static [Seed] {
    static SEEDS: OnceLock<Vec<Seed>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut out: Vec<Seed> = coopsim_sim::presets::presets()
            .into_iter()
            .map(|p| Seed {
                name: format!("preset {}", p.name),
                doc: serde_json::to_value(&p.scenario).expect("a scenario serialises"),
            })
            .collect();
        let dir = coopsim_tests::fixture_path("");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.starts_with("dev") && n.ends_with(".json"))
            .collect();
        names.sort();
        assert!(names.len() >= 6, "reference fixtures dev*.json: {names:?}");
        for n in names {
            out.push(Seed {
                doc: coopsim_tests::fixture_json(&n),
                name: format!("fixture {n}"),
            });
        }
        out
    })
}

const PANDA_URDF: &str = coopsim_sim::model::builtin::PANDA_URDF;
const UR5_URDF: &str = coopsim_sim::model::builtin::UR5_URDF;

/// `name="..."` of every `<tag` element of a URDF text (a plain scan: no XML parser, so
/// that it works on mutated text).
fn urdf_names(text: &str, tag: &str) -> Vec<String> {
    let open = format!("<{tag} ");
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(&open) {
        rest = &rest[i + open.len()..];
        let end = rest.find('>').unwrap_or(rest.len());
        if let Some(k) = rest[..end].find("name=\"") {
            let v = &rest[k + 6..end];
            if let Some(q) = v.find('"') {
                out.push(v[..q].to_string());
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// The generated mutations.

/// A replacement for a number.
#[derive(Debug, Clone)]
enum NumVal {
    /// An extreme or special value.
    Lit(f64),
    /// The old value times a factor.
    Scale(f64),
    /// The old value plus a small amount.
    Add(f64),
    /// Any finite value.
    Any(f64),
    /// An integer outside f64's exact range, or outside u32 / i64 / u64.
    Int(i128),
    /// A number given as a string.
    Str(&'static str),
    /// Text placed in the JSON as is: numbers JSON or f64 cannot hold, or no number at all.
    Raw(&'static str),
}

const EXTREMES: &[f64] = &[
    1e308,
    -1e308,
    0.0,
    -0.0,
    5e-324,
    -5e-324,
    1e-300,
    1e300,
    f64::MAX,
    f64::MIN,
    f64::MIN_POSITIVE,
    f64::EPSILON,
    1.0,
    -1.0,
    0.5,
    2.0,
    1e6,
    -1e6,
    1e-9,
    1e9,
    1e15,
    -1e15,
    std::f64::consts::PI,
    -std::f64::consts::PI,
    6.3,
    100.0,
    1e-6,
    0.01,
    3600.0,
];

const NUM_STRINGS: &[&str] = &[
    "NaN", "nan", "inf", "-inf", "Infinity", "1e308", "0", "", "1", " 1", "0x10", "1e400",
];

const RAW_NUMBERS: &[&str] = &[
    "1e400",
    "-1e400",
    "1e-400",
    "NaN",
    "Infinity",
    "-Infinity",
    "-0",
    "-0.0",
    "18446744073709551616",
    "-9223372036854775809",
    "340282366920938463463374607431768211456",
    "1E308",
    "2.2250738585072011e-308",
    "123456789012345678901234567890.5",
    "0.1e1",
    "1.",
    ".5",
    "+1",
    "01",
];

const INTS: &[i128] = &[
    u64::MAX as i128,
    i64::MIN as i128,
    i64::MAX as i128,
    (1i128 << 53) + 1,
    -1,
    4_294_967_296,
    0,
    1,
    7,
];

fn num_val() -> BoxedStrategy<NumVal> {
    Union::new_weighted(vec![
        (
            6,
            prop::sample::select(EXTREMES).prop_map(NumVal::Lit).boxed(),
        ),
        (
            3,
            prop::sample::select(vec![-1.0, 2.0, 10.0, 1e3, 1e-3, 1e100, 1e-100, 1.0 + 1e-9])
                .prop_map(NumVal::Scale)
                .boxed(),
        ),
        (2, (-1e-3..1e-3f64).prop_map(NumVal::Add).boxed()),
        (
            2,
            (prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO)
                .prop_map(NumVal::Any)
                .boxed(),
        ),
        (1, prop::sample::select(INTS).prop_map(NumVal::Int).boxed()),
        (
            1,
            prop::sample::select(NUM_STRINGS)
                .prop_map(NumVal::Str)
                .boxed(),
        ),
        (
            1,
            prop::sample::select(RAW_NUMBERS)
                .prop_map(NumVal::Raw)
                .boxed(),
        ),
    ])
    .boxed()
}

/// A value of any type, for type changes and added keys.
#[derive(Debug, Clone)]
enum Leaf {
    Null,
    Bool(bool),
    Num(NumVal),
    Str(&'static str),
    LongStr(usize),
    EmptyArray,
    EmptyObject,
    Numbers(Vec<f64>),
    Object(&'static str, NumVal),
    Nested(usize),
}

const STRINGS: &[&str] = &[
    "",
    "puma560",
    "panda",
    "ur5",
    "PUMA560",
    "kuka",
    "revolute",
    "prismatic",
    "continuous",
    "fixed",
    "rk4",
    "heun",
    "semi_implicit_euler",
    "task_space",
    "zero_torque",
    "algebraic",
    "sampled",
    "shortest",
    "antipodal",
    "NaN",
    "\u{0}",
    "é☃𝄞\u{202e}",
    "<robot name=\"x\"/>",
    "~1/0~",
    "/arms/0",
    "panda_link0",
    "panda_hand",
    "tool0",
    "base_link",
];

fn leaf() -> BoxedStrategy<Leaf> {
    Union::new_weighted(vec![
        (2, Just(Leaf::Null).boxed()),
        (1, any::<bool>().prop_map(Leaf::Bool).boxed()),
        (3, num_val().prop_map(Leaf::Num).boxed()),
        (3, prop::sample::select(STRINGS).prop_map(Leaf::Str).boxed()),
        (
            1,
            prop::sample::select(vec![1000usize, 100_000, 3_000_000])
                .prop_map(Leaf::LongStr)
                .boxed(),
        ),
        (1, Just(Leaf::EmptyArray).boxed()),
        (1, Just(Leaf::EmptyObject).boxed()),
        (
            2,
            prop::collection::vec(-2.0..2.0f64, 0..14)
                .prop_map(Leaf::Numbers)
                .boxed(),
        ),
        (
            1,
            (
                prop::sample::select(vec!["w", "x", "position", "urdf", "joints", "a"]),
                num_val(),
            )
                .prop_map(|(k, v)| Leaf::Object(k, v))
                .boxed(),
        ),
        (
            1,
            prop::sample::select(vec![2usize, 64, 130, 300])
                .prop_map(Leaf::Nested)
                .boxed(),
        ),
    ])
    .boxed()
}

/// A change of an array's length.
#[derive(Debug, Clone)]
enum LenOp {
    Truncate(Index),
    Empty,
    PushLast(usize),
    Push(Leaf),
    Double,
    DropFirst,
    Reverse,
}

fn len_op() -> BoxedStrategy<LenOp> {
    prop_oneof![
        any::<Index>().prop_map(LenOp::Truncate),
        Just(LenOp::Empty),
        (1usize..4).prop_map(LenOp::PushLast),
        leaf().prop_map(LenOp::Push),
        Just(LenOp::Double),
        Just(LenOp::DropFirst),
        Just(LenOp::Reverse),
    ]
    .boxed()
}

/// A quaternion object (or something in its place).
#[derive(Debug, Clone)]
enum QuatGen {
    /// Normalised.
    Unit([f64; 4]),
    /// As generated: any norm.
    Raw([f64; 4]),
    Zero,
    /// A unit quaternion times a factor (near-unit, tiny, huge).
    Scaled([f64; 4], f64),
    /// The identity with its sign flipped.
    MinusIdentity,
    /// A 4-array instead of an object.
    Array([f64; 4]),
    /// One component missing.
    Missing(usize),
}

fn quat_gen() -> BoxedStrategy<QuatGen> {
    let c = || prop::array::uniform4(-1.0..1.0f64);
    prop_oneof![
        4 => c().prop_map(QuatGen::Unit),
        1 => c().prop_map(QuatGen::Raw),
        1 => Just(QuatGen::Zero),
        2 => (
            c(),
            prop::sample::select(vec![1.0 + 1e-7, 1.0 - 1e-7, 1.0 + 1e-5, 2.0, 1e-13, 1e308, 1e-300]),
        )
            .prop_map(|(q, s)| QuatGen::Scaled(q, s)),
        1 => Just(QuatGen::MinusIdentity),
        1 => c().prop_map(QuatGen::Array),
        1 => (0usize..4).prop_map(QuatGen::Missing),
    ]
    .boxed()
}

fn quat_value(q: &QuatGen) -> Value {
    let unit = |q: &[f64; 4]| {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if n < 1e-9 {
            [1.0, 0.0, 0.0, 0.0]
        } else {
            q.map(|v| v / n)
        }
    };
    let obj = |q: [f64; 4]| json!({"w": q[0], "x": q[1], "y": q[2], "z": q[3]});
    match q {
        QuatGen::Unit(q) => obj(unit(q)),
        QuatGen::Raw(q) => obj(*q),
        QuatGen::Zero => obj([0.0; 4]),
        QuatGen::Scaled(q, s) => obj(unit(q).map(|v| v * s)),
        QuatGen::MinusIdentity => obj([-1.0, 0.0, 0.0, 0.0]),
        QuatGen::Array(q) => json!(q),
        QuatGen::Missing(k) => {
            let mut v = obj(unit(&[0.3, 0.1, -0.2, 0.9]));
            v.as_object_mut()
                .expect("object")
                .remove(["w", "x", "y", "z"][*k]);
            v
        }
    }
}

/// A pose: a position (mostly within reach of the arms, sometimes far or extreme) and an
/// orientation.
#[derive(Debug, Clone)]
struct PoseGen {
    position: [f64; 3],
    far: Option<f64>,
    orientation: QuatGen,
}

fn pose_gen() -> BoxedStrategy<PoseGen> {
    (
        prop::array::uniform3(-1.0..1.0f64),
        prop::option::weighted(
            0.2,
            prop::sample::select(vec![3.0, 100.0, 1e308, -1e308, 1e-300]),
        ),
        quat_gen(),
    )
        .prop_map(|(position, far, orientation)| PoseGen {
            position,
            far,
            orientation,
        })
        .boxed()
}

fn pose_value(p: &PoseGen) -> Value {
    let mut pos = p.position;
    if let Some(f) = p.far {
        pos[0] = f;
    }
    json!({"position": pos, "orientation": quat_value(&p.orientation)})
}

/// A link or joint of a URDF, by index into its names, or a name it does not have.
#[derive(Debug, Clone)]
enum NameSel {
    Link(Index),
    Joint(Index),
    Bogus(&'static str),
}

const BOGUS_NAMES: &[&str] = &[
    "",
    "nope",
    "panda_link",
    "tool0 ",
    "a/b~c",
    "panda_finger_joint1",
    "base_link",
    "l0",
    "j1",
];

fn name_sel() -> BoxedStrategy<NameSel> {
    prop_oneof![
        3 => any::<Index>().prop_map(NameSel::Link),
        2 => any::<Index>().prop_map(NameSel::Joint),
        1 => prop::sample::select(BOGUS_NAMES).prop_map(NameSel::Bogus),
    ]
    .boxed()
}

fn resolve_name(sel: &NameSel, urdf: &str) -> String {
    let pick = |names: Vec<String>, i: &Index| {
        if names.is_empty() {
            "none".to_string()
        } else {
            names[i.index(names.len())].clone()
        }
    };
    match sel {
        NameSel::Link(i) => pick(urdf_names(urdf, "link"), i),
        NameSel::Joint(i) => pick(urdf_names(urdf, "joint"), i),
        NameSel::Bogus(s) => s.to_string(),
    }
}

/// An edit of a URDF document's text.
#[derive(Debug, Clone)]
enum UrdfMut {
    Truncate(Index),
    /// Removes one `<...>` tag.
    RemoveTag(Index),
    /// Removes one `<link>` or `<joint>` element.
    RemoveElement(Index),
    /// Duplicates one `<link>` or `<joint>` element.
    DuplicateElement(Index),
    /// Sets one attribute value.
    Attribute(Index, &'static str),
    /// Inserts text at a position.
    Insert(Index, &'static str),
    /// Inserts arbitrary bytes (as text: invalid UTF-8 becomes U+FFFD).
    Bytes(Index, Vec<u8>),
    /// A document type declaration with entities, and a reference to one.
    Doctype(bool),
    /// Every origin `xyz` set to huge values.
    HugeOrigins(&'static str),
    /// One joint axis set to zero (or almost).
    ZeroAxis(Index, &'static str),
    /// A `<mimic>` added to a joint.
    Mimic(Index, NameSel),
    /// A joint's parent set to another link (cycles, two parents, self-loops).
    Reparent(Index, NameSel),
    /// `rpy` replaced by (or joined by) `quat_xyzw`.
    QuatXyzw(Index, &'static str, bool),
    /// A chain of fixed links added under a link.
    DeepTree(NameSel, usize),
    /// The root element renamed.
    RenameRoot,
    /// Padded beyond the accepted size.
    Oversize,
}

const ATTRIBUTE_VALUES: &[&str] = &[
    "",
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e400",
    "nan",
    "inf",
    "-0",
    "0 0 0",
    "1 0 0",
    "0 0 1",
    "1e308 1e308 1e308",
    "1e-320 0 0",
    "1 2",
    "1 2 3 4",
    "a b c",
    "fixed",
    "revolute",
    "continuous",
    "prismatic",
    "floating",
    "planar",
    "ball",
    "panda_link0",
    "panda_link8",
    "panda_hand",
    "tool0",
    "base_link",
    "&amp;",
    "&lt;",
    "&#0;",
    "&#x10FFFF;",
    "&bogus;",
    "&#x41;",
];

const URDF_SNIPPETS: &[&str] = &[
    "<",
    ">",
    "&",
    "&b;",
    "]]>",
    "<!-- x -->",
    "<?pi x?>",
    "<![CDATA[x]]>",
    "\u{0}",
    "\u{FFFF}",
    "<joint/>",
    "<link/>",
    "<link name=\"panda_link0\"/>",
    "<joint name=\"j\" type=\"revolute\"><parent link=\"panda_link0\"/><child link=\"panda_link0\"/></joint>",
    "<link name=\"extra\"><inertial><mass value=\"-1\"/><inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/></inertial></link>",
    "<robot name=\"inner\"></robot>",
    "</robot>",
    "\u{feff}",
    "<inertial><mass value=\"1\"/></inertial>",
];

fn urdf_mut() -> BoxedStrategy<UrdfMut> {
    let idx = any::<Index>;
    Union::new_weighted(vec![
        (2, idx().prop_map(UrdfMut::Truncate).boxed()),
        (3, idx().prop_map(UrdfMut::RemoveTag).boxed()),
        (2, idx().prop_map(UrdfMut::RemoveElement).boxed()),
        (2, idx().prop_map(UrdfMut::DuplicateElement).boxed()),
        (
            6,
            (idx(), prop::sample::select(ATTRIBUTE_VALUES))
                .prop_map(|(i, v)| UrdfMut::Attribute(i, v))
                .boxed(),
        ),
        (
            2,
            (idx(), prop::sample::select(URDF_SNIPPETS))
                .prop_map(|(i, v)| UrdfMut::Insert(i, v))
                .boxed(),
        ),
        (
            1,
            (idx(), prop::collection::vec(any::<u8>(), 1..8))
                .prop_map(|(i, b)| UrdfMut::Bytes(i, b))
                .boxed(),
        ),
        (1, any::<bool>().prop_map(UrdfMut::Doctype).boxed()),
        (
            1,
            prop::sample::select(vec!["1e308 -1e308 1e308", "1e300 0 0", "0 0 1e154"])
                .prop_map(UrdfMut::HugeOrigins)
                .boxed(),
        ),
        (
            2,
            (
                idx(),
                prop::sample::select(vec!["0 0 0", "1e-13 0 0", "0 0 1e-11", "1e308 1e308 0"]),
            )
                .prop_map(|(i, v)| UrdfMut::ZeroAxis(i, v))
                .boxed(),
        ),
        (
            2,
            (idx(), name_sel())
                .prop_map(|(i, n)| UrdfMut::Mimic(i, n))
                .boxed(),
        ),
        (
            2,
            (idx(), name_sel())
                .prop_map(|(i, n)| UrdfMut::Reparent(i, n))
                .boxed(),
        ),
        (
            1,
            (
                idx(),
                prop::sample::select(vec![
                    "0 0 0 0",
                    "0 0 0 1",
                    "1 1 1 1",
                    "1e308 0 0 1",
                    "0 0 1",
                ]),
                any::<bool>(),
            )
                .prop_map(|(i, v, both)| UrdfMut::QuatXyzw(i, v, both))
                .boxed(),
        ),
        (
            1,
            (name_sel(), 1usize..300)
                .prop_map(|(n, d)| UrdfMut::DeepTree(n, d))
                .boxed(),
        ),
        (1, Just(UrdfMut::RenameRoot).boxed()),
        (1, Just(UrdfMut::Oversize).boxed()),
    ])
    .boxed()
}

/// Byte offsets of every occurrence of `pat`.
fn occurrences(text: &str, pat: &str) -> Vec<usize> {
    text.match_indices(pat).map(|(i, _)| i).collect()
}

fn floor_boundary(text: &str, mut i: usize) -> usize {
    i = i.min(text.len());
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// The byte range of the element starting at `start` (`<link ...>` or `<joint ...>`).
fn element_range(text: &str, start: usize) -> std::ops::Range<usize> {
    let rest = &text[start..];
    let tag: String = rest[1..]
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    let open_end = rest.find('>').map_or(rest.len(), |i| i + 1);
    if rest[..open_end].ends_with("/>") {
        return start..start + open_end;
    }
    let close = format!("</{tag}>");
    match rest.find(&close) {
        Some(i) => start..start + i + close.len(),
        None => start..start + open_end,
    }
}

fn apply_urdf_mut(text: &mut String, m: &UrdfMut) {
    match m {
        UrdfMut::Truncate(i) => {
            let at = floor_boundary(text, i.index(text.len() + 1));
            text.truncate(at);
        }
        UrdfMut::RemoveTag(i) => {
            let opens = occurrences(text, "<");
            if !opens.is_empty() {
                let s = opens[i.index(opens.len())];
                let e = text[s..].find('>').map_or(text.len(), |k| s + k + 1);
                text.replace_range(s..e, "");
            }
        }
        UrdfMut::RemoveElement(i) | UrdfMut::DuplicateElement(i) => {
            let mut starts = occurrences(text, "<link ");
            starts.extend(occurrences(text, "<joint "));
            if !starts.is_empty() {
                let r = element_range(text, starts[i.index(starts.len())]);
                if matches!(m, UrdfMut::RemoveElement(_)) {
                    text.replace_range(r, "");
                } else {
                    let copy = text[r.clone()].to_string();
                    text.insert_str(r.end, &copy);
                }
            }
        }
        UrdfMut::Attribute(i, v) => {
            let at = occurrences(text, "=\"");
            if !at.is_empty() {
                let s = at[i.index(at.len())] + 2;
                let e = text[s..].find('"').map_or(text.len(), |k| s + k);
                text.replace_range(s..e, v);
            }
        }
        UrdfMut::Insert(i, v) => {
            let at = floor_boundary(text, i.index(text.len() + 1));
            text.insert_str(at, v);
        }
        UrdfMut::Bytes(i, b) => {
            let at = floor_boundary(text, i.index(text.len() + 1));
            text.insert_str(at, &String::from_utf8_lossy(b));
        }
        UrdfMut::Doctype(reference) => {
            let dtd = "<!DOCTYPE robot [<!ENTITY a \"aaaaaaaaaa\"><!ENTITY b \"&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;\"><!ENTITY c \"&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;\">]>\n";
            let at = text.find("<robot").unwrap_or(0);
            text.insert_str(at, dtd);
            if *reference && let Some(k) = text.find("<robot name=\"") {
                text.insert_str(k + 13, "&c;");
            }
        }
        UrdfMut::HugeOrigins(v) => {
            let mut out = String::with_capacity(text.len());
            let mut rest = text.as_str();
            while let Some(k) = rest.find("<origin") {
                out.push_str(&rest[..k]);
                let end = rest[k..].find('>').map_or(rest.len(), |e| k + e);
                let tag = &rest[k..end];
                match tag.find("xyz=\"") {
                    Some(x) => {
                        let vs = x + 5;
                        let ve = tag[vs..].find('"').map_or(tag.len(), |q| vs + q);
                        out.push_str(&tag[..vs]);
                        out.push_str(v);
                        out.push_str(&tag[ve..]);
                    }
                    None => out.push_str(tag),
                }
                rest = &rest[end..];
            }
            out.push_str(rest);
            *text = out;
        }
        UrdfMut::ZeroAxis(i, v) => {
            let at = occurrences(text, "<axis xyz=\"");
            if !at.is_empty() {
                let s = at[i.index(at.len())] + 11;
                let e = text[s..].find('"').map_or(text.len(), |k| s + k);
                text.replace_range(s..e, v);
            }
        }
        UrdfMut::Mimic(i, target) => {
            let name = resolve_name(target, text);
            let at = occurrences(text, "<joint ");
            if !at.is_empty() {
                let s = at[i.index(at.len())];
                if let Some(e) = text[s..].find('>') {
                    let e = s + e + 1;
                    if !text[..e].ends_with("/>") {
                        text.insert_str(
                            e,
                            &format!("<mimic joint=\"{name}\" multiplier=\"2\" offset=\"0.1\"/>"),
                        );
                    }
                }
            }
        }
        UrdfMut::Reparent(i, target) => {
            let name = resolve_name(target, text);
            let at = occurrences(text, "<parent link=\"");
            if !at.is_empty() {
                let s = at[i.index(at.len())] + 14;
                let e = text[s..].find('"').map_or(text.len(), |k| s + k);
                text.replace_range(s..e, &name);
            }
        }
        UrdfMut::QuatXyzw(i, v, both) => {
            let at = occurrences(text, "rpy=\"");
            if !at.is_empty() {
                let s = at[i.index(at.len())];
                if *both {
                    text.insert_str(s, &format!("quat_xyzw=\"{v}\" "));
                } else {
                    let e = text[s + 5..]
                        .find('"')
                        .map_or(text.len(), |k| s + 5 + k + 1);
                    text.replace_range(s..e, &format!("quat_xyzw=\"{v}\""));
                }
            }
        }
        UrdfMut::DeepTree(under, depth) => {
            let root = resolve_name(under, text);
            text.insert_str(
                text.rfind("</robot>").unwrap_or(text.len()),
                &fixed_tree(&root, *depth),
            );
        }
        UrdfMut::RenameRoot => *text = text.replacen("<robot", "<robots", 1),
        UrdfMut::Oversize => {
            let pad = coopsim_api::MAX_URDF_BYTES + 1 - text.len().min(coopsim_api::MAX_URDF_BYTES);
            text.push_str("<!--");
            text.push_str(&"x".repeat(pad));
            text.push_str("-->");
        }
    }
}

/// A chain of `depth` fixed links with masses below link `root`.
fn fixed_tree(root: &str, depth: usize) -> String {
    let mut out = String::new();
    let mut parent = root.to_string();
    for k in 0..depth {
        let name = format!("deep{k}");
        out.push_str(&format!(
            "<link name=\"{name}\"><inertial><mass value=\"0.001\"/><inertia ixx=\"1e-6\" ixy=\"0\" ixz=\"0\" iyy=\"1e-6\" iyz=\"0\" izz=\"1e-6\"/></inertial></link><joint name=\"deepj{k}\" type=\"fixed\"><parent link=\"{parent}\"/><child link=\"{name}\"/><origin xyz=\"0 0 0.001\"/></joint>\n"
        ));
        parent = name;
    }
    out
}

/// One joint of a random DH robot, with its link.
#[derive(Debug, Clone)]
struct DhJoint {
    kind: &'static str,
    a: f64,
    d: f64,
    alpha: f64,
    offset: f64,
    qlim: Option<(f64, f64)>,
    mass: f64,
    com: [f64; 3],
    inertia: [f64; 3],
    off_diagonal: f64,
}

#[derive(Debug, Clone)]
struct DhGen {
    joints: Vec<DhJoint>,
    extra_links: i8,
    torque_limits: Option<Vec<f64>>,
    corrupt: Option<(Index, NumVal)>,
}

const ALPHAS: &[f64] = &[
    0.0,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    std::f64::consts::PI,
    0.3,
];

fn dh_joint() -> BoxedStrategy<DhJoint> {
    (
        prop_oneof![
            30 => Just("revolute"),
            4 => Just("prismatic"),
            4 => Just(""),
            1 => prop::sample::select(vec!["continuous", "fixed", "Revolute"]),
        ],
        (
            -0.6..0.6f64,
            -0.6..0.6f64,
            prop::sample::select(ALPHAS),
            -3.2..3.2f64,
        ),
        prop::option::weighted(0.3, (-4.0..0.0f64, 0.0..4.0f64)),
        prop_oneof![8 => 0.05..8.0f64, 1 => Just(0.0), 1 => prop::sample::select(EXTREMES)],
        prop::array::uniform3(-0.2..0.2f64),
        prop::array::uniform3(1e-3..0.5f64),
        prop_oneof![6 => Just(0.0), 1 => -0.6..0.6f64],
    )
        .prop_map(
            |(kind, (a, d, alpha, offset), qlim, mass, com, inertia, off_diagonal)| DhJoint {
                kind,
                a,
                d,
                alpha,
                offset,
                qlim,
                mass,
                com,
                inertia,
                off_diagonal,
            },
        )
        .boxed()
}

fn dh_gen() -> BoxedStrategy<DhGen> {
    (
        prop_oneof![
            6 => prop::collection::vec(dh_joint(), 6..=10),
            1 => prop::collection::vec(dh_joint(), 0..=13),
        ],
        prop_oneof![8 => Just(0i8), 1 => -2i8..3],
        prop::option::weighted(0.3, prop::collection::vec(-10.0..200.0f64, 0..12)),
        prop::option::weighted(0.2, (any::<Index>(), num_val())),
    )
        .prop_map(|(joints, extra_links, torque_limits, corrupt)| DhGen {
            joints,
            extra_links,
            torque_limits,
            corrupt,
        })
        .boxed()
}

fn dh_value(g: &DhGen, raw: &mut Vec<String>) -> Value {
    let joints: Vec<Value> = g
        .joints
        .iter()
        .map(|j| {
            let mut v =
                json!({"type": j.kind, "a": j.a, "d": j.d, "alpha": j.alpha, "offset": j.offset});
            if j.kind.is_empty() {
                v.as_object_mut().expect("object").remove("type");
            }
            if let Some((lo, hi)) = j.qlim {
                v["qlim"] = json!([lo, hi]);
            }
            v
        })
        .collect();
    let nl = (g.joints.len() as i64 + g.extra_links as i64).max(0) as usize;
    let links: Vec<Value> = (0..nl)
        .map(|k| {
            if g.joints.is_empty() {
                return json!({"mass": 1.0, "com": [0, 0, 0], "inertia_about_com": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]});
            }
            let j = &g.joints[k.min(g.joints.len() - 1)];
            let [a, b, c] = j.inertia;
            let o = j.off_diagonal;
            json!({"mass": j.mass, "com": j.com,
                   "inertia_about_com": [[a, o, 0.0], [o, b, 0.0], [0.0, 0.0, c]]})
        })
        .collect();
    let mut v = json!({"name": "fuzz DH", "joints": joints, "links": links});
    if let Some(t) = &g.torque_limits {
        v["torque_limits_reference"] = json!({"values": t});
    }
    if let Some((i, n)) = &g.corrupt {
        let nums = pointers_where(&v, Value::is_number);
        if let Some(p) = pick(&nums, i)
            && let Some(slot) = v.pointer_mut(&p)
        {
            *slot = num_value(n, slot.as_f64(), raw);
        }
    }
    v
}

/// One joint of a random URDF chain (its child link follows it).
#[derive(Debug, Clone)]
struct UrdfJointGen {
    kind: &'static str,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: &'static str,
    mass: Option<f64>,
    inertia: [f64; 3],
    limit: Option<(f64, f64, f64)>,
    damping: Option<f64>,
}

const AXES: &[&str] = &[
    "0 0 1",
    "0 0 1",
    "1 0 0",
    "0 1 0",
    "0 0 -1",
    "1 1 1",
    "0 0 0",
    "1e-13 0 0",
    "0 0 2",
];

fn urdf_joint_gen() -> BoxedStrategy<UrdfJointGen> {
    (
        prop_oneof![
            24 => Just("revolute"),
            4 => Just("continuous"),
            3 => Just("prismatic"),
            4 => Just("fixed"),
            1 => prop::sample::select(vec!["floating", "planar", "ball"]),
        ],
        prop::array::uniform3(-0.4..0.4f64),
        prop::array::uniform3(-3.2..3.2f64),
        prop_oneof![30 => prop::sample::select(&AXES[..6]), 1 => prop::sample::select(&AXES[6..])],
        prop_oneof![
            30 => (0.05..5.0f64).prop_map(Some),
            3 => Just(None),
            1 => prop::sample::select(vec![Some(0.0), Some(-1.0), Some(1e308)]),
        ],
        prop::array::uniform3(1e-3..0.3f64),
        prop::option::weighted(0.5, (-3.0..0.0f64, 0.0..3.0f64, 0.0..100.0f64)),
        prop::option::weighted(0.3, 0.0..2.0f64),
    )
        .prop_map(
            |(kind, xyz, rpy, axis, mass, inertia, limit, damping)| UrdfJointGen {
                kind,
                xyz,
                rpy,
                axis,
                mass,
                inertia,
                limit,
                damping,
            },
        )
        .boxed()
}

fn chain_urdf(joints: &[UrdfJointGen]) -> String {
    let mut s =
        String::from("<?xml version=\"1.0\"?>\n<robot name=\"fuzz_chain\">\n<link name=\"l0\"/>\n");
    for (k, j) in joints.iter().enumerate() {
        let k = k + 1;
        match j.mass {
            Some(m) => {
                let [a, b, c] = j.inertia;
                s.push_str(&format!(
                    "<link name=\"l{k}\"><inertial><origin xyz=\"0 0 0.05\" rpy=\"0 0 0\"/><mass value=\"{m:?}\"/><inertia ixx=\"{a:?}\" ixy=\"0\" ixz=\"0\" iyy=\"{b:?}\" iyz=\"0\" izz=\"{c:?}\"/></inertial></link>\n"
                ));
            }
            None => s.push_str(&format!("<link name=\"l{k}\"/>\n")),
        }
        let [x, y, z] = j.xyz;
        let [r, p, w] = j.rpy;
        s.push_str(&format!(
            "<joint name=\"j{k}\" type=\"{}\"><parent link=\"l{}\"/><child link=\"l{k}\"/><origin xyz=\"{x:?} {y:?} {z:?}\" rpy=\"{r:?} {p:?} {w:?}\"/><axis xyz=\"{}\"/>",
            j.kind,
            k - 1,
            j.axis
        ));
        if let Some((lo, hi, e)) = j.limit {
            s.push_str(&format!(
                "<limit lower=\"{lo:?}\" upper=\"{hi:?}\" effort=\"{e:?}\" velocity=\"2\"/>"
            ));
        }
        if let Some(d) = j.damping {
            s.push_str(&format!("<dynamics damping=\"{d:?}\"/>"));
        }
        s.push_str("</joint>\n");
    }
    s.push_str("</robot>\n");
    s
}

#[derive(Debug, Clone)]
enum UrdfSource {
    Panda,
    Ur5,
    Chain(Vec<UrdfJointGen>),
}

fn urdf_source() -> BoxedStrategy<UrdfSource> {
    prop_oneof![
        2 => Just(UrdfSource::Panda),
        2 => Just(UrdfSource::Ur5),
        3 => prop_oneof![
            4 => prop::collection::vec(urdf_joint_gen(), 6..=10),
            1 => prop::collection::vec(urdf_joint_gen(), 0..=13),
        ]
            .prop_map(UrdfSource::Chain),
    ]
    .boxed()
}

/// An arm model to put in place of the seed's.
#[derive(Debug, Clone)]
enum ModelGen {
    Name(&'static str),
    /// `{"builtin": name, ...}` with overrides.
    Builtin {
        name: &'static str,
        base_link: Option<NameSel>,
        tip_link: Option<NameSel>,
        locked: Vec<(NameSel, NumVal)>,
        extra: Option<(&'static str, Leaf)>,
    },
    Dh(DhGen),
    Urdf {
        source: UrdfSource,
        edits: Vec<UrdfMut>,
        base_link: Option<NameSel>,
        tip_link: Option<NameSel>,
        locked: Vec<(NameSel, NumVal)>,
    },
    /// An odd model object.
    Literal(usize),
    /// The model of an arm of another seed.
    FromSeed(Index, usize),
}

const MODEL_NAMES: &[&str] = &[
    "puma560", "panda", "ur5", "PUMA560", "Panda", "", "kuka", "puma560 ", "ur10",
];

fn odd_models() -> Vec<Value> {
    vec![
        json!({"urdf_file": "robots/arm.urdf", "tip_link": "tool0"}),
        json!({"urdf": "<robot name=\"r\"/>", "builtin": "panda"}),
        json!({}),
        json!({"joints": [], "links": []}),
        json!({"builtin": "puma560"}),
        json!({"builtin": "panda", "urdf_file": "x.urdf"}),
        json!({"urdf": ""}),
        json!({"urdf": "<robot name=\"r\"><link name=\"a\"/></robot>", "tip_link": "a"}),
        json!({"urdf": "<robot name=\"r\"><link name=\"a\"/></robot>", "tip_link": "a", "base_link": "a"}),
        json!({"urdf": "not xml at all", "tip_link": "a"}),
        json!({"tip_link": "panda_hand"}),
        json!({"locked_joints": {}}),
        json!({"builtin": "ur5", "locked_joints": {"shoulder_pan_joint": 0.0}}),
        json!({"builtin": "panda", "tip_link": "panda_link0"}),
        json!({"builtin": "panda", "base_link": "panda_hand", "tip_link": "panda_link0"}),
        json!({"builtin": "panda", "tip_link": "panda_leftfinger"}),
        json!({"builtin": "panda", "tip_link": "panda_link8"}),
        json!({"builtin": "ur5", "tip_link": "ee_link"}),
        json!({"builtin": "ur5", "base_link": "shoulder_link", "tip_link": "tool0"}),
        json!({"joints": [{"a": 0, "d": 0, "alpha": 0}], "links": [{"mass": 1, "com": [0, 0, 0], "inertia_about_com": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}]}),
        json!([]),
        json!(6),
        json!(null),
    ]
}

fn model_gen() -> BoxedStrategy<ModelGen> {
    let locked = || prop::collection::vec((name_sel(), num_val()), 0..3);
    Union::new_weighted(vec![
        (
            2,
            prop::sample::select(MODEL_NAMES)
                .prop_map(ModelGen::Name)
                .boxed(),
        ),
        (
            2,
            (
                prop::sample::select(vec!["panda", "ur5", "panda", "puma560", "nope"]),
                prop::option::weighted(0.3, name_sel()),
                prop::option::weighted(0.3, name_sel()),
                locked(),
                prop::option::weighted(
                    0.15,
                    (
                        prop::sample::select(vec!["urdf", "urdf_file", "joints", "mass", "tip"]),
                        leaf(),
                    ),
                ),
            )
                .prop_map(
                    |(name, base_link, tip_link, locked, extra)| ModelGen::Builtin {
                        name,
                        base_link,
                        tip_link,
                        locked,
                        extra,
                    },
                )
                .boxed(),
        ),
        (3, dh_gen().prop_map(ModelGen::Dh).boxed()),
        (
            4,
            (
                urdf_source(),
                prop::collection::vec(urdf_mut(), 0..3),
                prop::option::weighted(0.2, name_sel()),
                prop::option::weighted(0.3, name_sel()),
                locked(),
            )
                .prop_map(
                    |(source, edits, base_link, tip_link, locked)| ModelGen::Urdf {
                        source,
                        edits,
                        base_link,
                        tip_link,
                        locked,
                    },
                )
                .boxed(),
        ),
        (
            1,
            (0..odd_models().len()).prop_map(ModelGen::Literal).boxed(),
        ),
        (
            1,
            (any::<Index>(), 0usize..2)
                .prop_map(|(s, a)| ModelGen::FromSeed(s, a))
                .boxed(),
        ),
    ])
    .boxed()
}

/// The model's JSON value and, where the generator knows it, its number of joints.
fn model_value(g: &ModelGen, raw: &mut Vec<String>) -> (Value, Option<usize>) {
    let locked_map = |locked: &[(NameSel, NumVal)], urdf: &str, raw: &mut Vec<String>| {
        let mut m = Map::new();
        for (sel, v) in locked {
            m.insert(resolve_name(sel, urdf), num_value(v, Some(0.01), raw));
        }
        Value::Object(m)
    };
    match g {
        ModelGen::Name(n) => (
            json!(n),
            match *n {
                "puma560" | "ur5" => Some(6),
                "panda" => Some(7),
                _ => None,
            },
        ),
        ModelGen::Builtin {
            name,
            base_link,
            tip_link,
            locked,
            extra,
        } => {
            let urdf = if *name == "ur5" { UR5_URDF } else { PANDA_URDF };
            let mut v = json!({"builtin": name});
            if let Some(b) = base_link {
                v["base_link"] = json!(resolve_name(b, urdf));
            }
            if let Some(t) = tip_link {
                v["tip_link"] = json!(resolve_name(t, urdf));
            }
            if !locked.is_empty() {
                v["locked_joints"] = locked_map(locked, urdf, raw);
            }
            if let Some((k, l)) = extra {
                v[*k] = leaf_value(l, None, raw);
            }
            let n = urdf_dofs(&v);
            (v, n)
        }
        ModelGen::Dh(d) => (dh_value(d, raw), Some(d.joints.len())),
        ModelGen::Urdf {
            source,
            edits,
            base_link,
            tip_link,
            locked,
        } => {
            let (mut text, default_tip) = match source {
                UrdfSource::Panda => (PANDA_URDF.to_string(), "panda_hand".to_string()),
                UrdfSource::Ur5 => (UR5_URDF.to_string(), "tool0".to_string()),
                UrdfSource::Chain(j) => (chain_urdf(j), format!("l{}", j.len())),
            };
            for e in edits {
                apply_urdf_mut(&mut text, e);
            }
            let mut v = json!({"tip_link": default_tip});
            if let Some(b) = base_link {
                v["base_link"] = json!(resolve_name(b, &text));
            }
            if let Some(t) = tip_link {
                v["tip_link"] = json!(resolve_name(t, &text));
            }
            if !locked.is_empty() {
                v["locked_joints"] = locked_map(locked, &text, raw);
            }
            v["urdf"] = Value::String(text);
            let n = urdf_dofs(&v);
            (v, n)
        }
        ModelGen::Literal(k) => {
            let v = odd_models()[*k].clone();
            let n = urdf_dofs(&v);
            (v, n)
        }
        ModelGen::FromSeed(s, arm) => {
            let all = seeds();
            let seed = &all[s.index(all.len())];
            let root = scenario_root(&seed.doc).unwrap_or(&seed.doc);
            let v = root
                .pointer(&format!("/arms/{arm}/model"))
                .cloned()
                .unwrap_or(Value::Null);
            let n = match &v {
                Value::String(name) => match name.as_str() {
                    "puma560" | "ur5" => Some(6),
                    "panda" => Some(7),
                    _ => None,
                },
                _ => urdf_dofs(&v),
            };
            (v, n)
        }
    }
}

/// The number of joints of a URDF model object, from the library's own URDF reader (the
/// generator needs it to size q0 and K_d); `None` when it does not build.
fn urdf_dofs(v: &Value) -> Option<usize> {
    use coopsim_sim::dynamics::spatial::Frame;
    use coopsim_sim::model::urdf::{ChainSpec, UrdfRobot};
    if let Some(j) = v.get("joints").and_then(Value::as_array) {
        return Some(j.len());
    }
    let builtin = v.get("builtin").and_then(Value::as_str);
    let text = match (v.get("urdf").and_then(Value::as_str), builtin) {
        (Some(t), _) => t,
        (None, Some("panda")) => PANDA_URDF,
        (None, Some("ur5")) => UR5_URDF,
        _ => return None,
    };
    let default_tip = match builtin {
        Some("ur5") => "tool0",
        _ => "panda_hand",
    };
    let tip = v
        .get("tip_link")
        .and_then(Value::as_str)
        .unwrap_or(default_tip)
        .to_string();
    let base = v
        .get("base_link")
        .and_then(Value::as_str)
        .map(str::to_string);
    let locked: BTreeMap<String, f64> = v
        .get("locked_joints")
        .and_then(Value::as_object)
        .map(|m| {
            m.iter()
                .filter_map(|(k, x)| Some((k.clone(), x.as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    let text = text.to_string();
    // Outside the checked calls: a panic here is found again by the oracle.
    let n = panic::catch_unwind(move || {
        let robot = UrdfRobot::parse(&text).ok()?;
        let spec = ChainSpec {
            base_link: base.as_deref(),
            tip_link: &tip,
            locked_joints: &locked,
        };
        robot
            .chain(&spec, Frame::IDENTITY, Frame::IDENTITY)
            .ok()
            .map(|a| a.model.n)
    });
    n.ok().flatten()
}

/// How the scenario is fitted around a swapped model.
#[derive(Debug, Clone)]
enum Fit {
    /// Nothing changed: per-arm vectors and the grasp are as in the seed.
    Keep,
    /// Both arms the same model at the same base, tool and grasp, with the same q0 and
    /// qd0 (or the same IK target): a closed chain by construction.
    Twin {
        q: Vec<f64>,
        qd: Option<Vec<f64>>,
        kd: f64,
        ik: Option<(PoseGen, Option<Vec<f64>>)>,
    },
}

fn fit() -> BoxedStrategy<Fit> {
    prop_oneof![
        1 => Just(Fit::Keep),
        3 => (
            prop::collection::vec(-2.5..2.5f64, 10),
            prop::option::weighted(0.3, prop::collection::vec(-1.0..1.0f64, 10)),
            prop::sample::select(vec![20.0, 0.0, 1e-9, 1e6]),
            prop::option::weighted(
                0.35,
                (
                    pose_gen(),
                    prop::option::weighted(0.5, prop::collection::vec(-2.5..2.5f64, 6..=10)),
                ),
            ),
        )
            .prop_map(|(q, qd, kd, ik)| Fit::Twin { q, qd, kd, ik }),
    ]
    .boxed()
}

/// A mutation of the whole document.
#[derive(Debug, Clone)]
enum Mutation {
    /// A number replaced.
    Number(Index, NumVal),
    /// Every number in a subtree replaced.
    Numbers(Index, NumVal),
    /// An array's length changed.
    Length(Index, LenOp),
    /// A key of an object dropped.
    DropKey(Index, Index),
    /// A key of an object given twice in the text (the second time with this value).
    DuplicateKey(Index, Index, Leaf),
    /// A value replaced by one of another type.
    Retype(Index, Leaf),
    /// A key the format does not have added to an object.
    UnknownKey(Index, &'static str, Leaf),
    /// A quaternion object replaced.
    Quaternion(Index, QuatGen),
    /// A pose object (position + orientation) replaced.
    Pose(Index, PoseGen),
    /// A named field of the scenario set (created when absent).
    Field(Index, FieldVal),
    /// An arm's model (arm 2: both) swapped, and the scenario fitted around it.
    Model {
        arm: usize,
        model: ModelGen,
        fit: Fit,
    },
    /// The initial configuration by inverse kinematics from `object.pose0`.
    Pose0 {
        pose: Option<PoseGen>,
        drop_q0: bool,
        seeds: [Option<Vec<f64>>; 2],
    },
    /// `object.pose0` (when given) moved a little: mostly still reachable.
    Nudge { dp: [f64; 3], dr: [f64; 3] },
    /// An inline URDF document of the scenario edited.
    UrdfText(Index, Vec<UrdfMut>),
    /// A subtree replaced by a subtree of another seed.
    Splice(Index, Index, Index),
    /// An edit of the JSON text itself (applied last).
    Text(TextMut),
}

#[derive(Debug, Clone)]
enum TextMut {
    Truncate(Index),
    Insert(Index, &'static str),
    Delete(Index, usize),
}

/// A value for a named field.
#[derive(Debug, Clone)]
enum FieldVal {
    Leaf(Leaf),
    /// The field's numbers all replaced (the structure kept).
    Numbers(NumVal),
    /// A prepared value of the right shape.
    Value(usize),
    ForceFeedback {
        kf: [f64; 6],
        h_int_d: [f64; 6],
        sampled: bool,
        sensor: Option<([f64; 6], f64, u64)>,
    },
}

/// Fields of the scenario, relative to its root.
const FIELDS: &[&str] = &[
    "/sim/dt",
    "/sim/duration",
    "/sim/record_dt",
    "/sim/integrator",
    "/sim/quaternion_branch",
    "/sim/gravity",
    "/sim/stabilization",
    "/sim/stabilization/baumgarte_rate",
    "/sim/stabilization/projection",
    "/controller/law",
    "/controller/kp_pos",
    "/controller/kp_ori",
    "/controller/kd",
    "/controller/sigma",
    "/controller/force_feedback",
    "/controller/torque_saturation",
    "/controller/gravity_compensation/enabled",
    "/controller/gravity_compensation/object_mass",
    "/controller/gravity_compensation/link_mass_scale",
    "/object/mass",
    "/object/inertia",
    "/object/grasps/0",
    "/object/grasps/1",
    "/object/pose0",
    "/setpoint/p_ad",
    "/setpoint/p_rd",
    "/setpoint/q_ad",
    "/setpoint/q_rd",
    "/arms/0/qd0",
    "/arms/1/qd0",
    "/arms/0/friction",
    "/arms/1/friction",
    "/arms/0/q0",
    "/arms/0/q_seed",
    "/arms/1/base",
    "/arms/0/tool",
    "/name",
    "/description",
];

fn prepared_values() -> Vec<Value> {
    vec![
        json!({"baumgarte_rate": 0.0, "projection": true}),
        json!({"baumgarte_rate": 500.0, "projection": true}),
        json!({"projection": true}),
        json!({}),
        json!([0.0, 0.0, 0.0]),
        json!([0.0, 0.0, 1e308]),
        json!([0.0, 0.0, -1e6]),
        json!("heun"),
        json!("semi_implicit_euler"),
        json!("zero_torque"),
        json!("antipodal"),
        json!(true),
        json!(0.001),
        json!(0.0001),
        json!(0.01),
        json!(1e-6),
        json!(3600.0),
        json!(vec![1e-9; 12]),
        json!(vec![1e9; 14]),
        json!(vec![0.0; 12]),
        json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        json!([1.0, 0.0, 0.5, 1.0, 1.0, 1.0]),
        json!([[1e-300, 0, 0], [0, 1e-300, 0], [0, 0, 1e-300]]),
        json!([[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]]),
        json!([[1, 1, 0], [1, 1, 0], [0, 0, 1]]),
        json!({"w": 0.0, "x": 1.0, "y": 0.0, "z": 0.0}),
        json!({"w": 0.0, "x": 0.0, "y": 0.0, "z": -1.0}),
        json!({"position": [0.0, 0.0, 0.0], "orientation": {"w": 0.0, "x": 0.0, "y": 1.0, "z": 0.0}}),
    ]
}

fn field_val() -> BoxedStrategy<FieldVal> {
    let six = || prop::array::uniform6(-2.0..2.0f64);
    Union::new_weighted(vec![
        (2, leaf().prop_map(FieldVal::Leaf).boxed()),
        (3, num_val().prop_map(FieldVal::Numbers).boxed()),
        (
            3,
            (0..prepared_values().len())
                .prop_map(FieldVal::Value)
                .boxed(),
        ),
        (
            2,
            (
                six(),
                prop::array::uniform6(-50.0..50.0f64),
                any::<bool>(),
                prop::option::weighted(
                    0.5,
                    (
                        prop::array::uniform6(0.0..2.0f64),
                        prop::sample::select(vec![0.0, 1e-9, 0.005, 10.0, 1e308]),
                        any::<u64>(),
                    ),
                ),
            )
                .prop_map(|(kf, h_int_d, sampled, sensor)| FieldVal::ForceFeedback {
                    kf,
                    h_int_d,
                    sampled,
                    sensor,
                })
                .boxed(),
        ),
    ])
    .boxed()
}

fn mutation() -> BoxedStrategy<Mutation> {
    let idx = any::<Index>;
    Union::new_weighted(vec![
        (
            8,
            (idx(), num_val())
                .prop_map(|(i, v)| Mutation::Number(i, v))
                .boxed(),
        ),
        (
            2,
            (idx(), num_val())
                .prop_map(|(i, v)| Mutation::Numbers(i, v))
                .boxed(),
        ),
        (
            3,
            (idx(), len_op())
                .prop_map(|(i, o)| Mutation::Length(i, o))
                .boxed(),
        ),
        (
            3,
            (idx(), idx())
                .prop_map(|(i, k)| Mutation::DropKey(i, k))
                .boxed(),
        ),
        (
            1,
            (idx(), idx(), leaf())
                .prop_map(|(i, k, l)| Mutation::DuplicateKey(i, k, l))
                .boxed(),
        ),
        (
            3,
            (idx(), leaf())
                .prop_map(|(i, l)| Mutation::Retype(i, l))
                .boxed(),
        ),
        (
            1,
            (
                idx(),
                prop::sample::select(vec![
                    "extra", "mas", "masss", "q_0", "urdf", "builtin", "scenario", "expected",
                    "arms", "~0/",
                ]),
                leaf(),
            )
                .prop_map(|(i, k, l)| Mutation::UnknownKey(i, k, l))
                .boxed(),
        ),
        (
            2,
            (idx(), quat_gen())
                .prop_map(|(i, q)| Mutation::Quaternion(i, q))
                .boxed(),
        ),
        (
            1,
            (idx(), pose_gen())
                .prop_map(|(i, p)| Mutation::Pose(i, p))
                .boxed(),
        ),
        (
            6,
            (idx(), field_val())
                .prop_map(|(i, v)| Mutation::Field(i, v))
                .boxed(),
        ),
        (
            6,
            (0usize..3, model_gen(), fit())
                .prop_map(|(arm, model, fit)| Mutation::Model { arm, model, fit })
                .boxed(),
        ),
        (
            3,
            (
                prop::option::weighted(0.85, pose_gen()),
                prop::bool::weighted(0.85),
                [
                    prop::option::weighted(0.4, prop::collection::vec(-3.0..3.0f64, 5..=11)),
                    prop::option::weighted(0.4, prop::collection::vec(-3.0..3.0f64, 5..=11)),
                ],
            )
                .prop_map(|(pose, drop_q0, seeds)| Mutation::Pose0 {
                    pose,
                    drop_q0,
                    seeds,
                })
                .boxed(),
        ),
        (
            3,
            (idx(), prop::collection::vec(urdf_mut(), 1..4))
                .prop_map(|(i, m)| Mutation::UrdfText(i, m))
                .boxed(),
        ),
        (
            2,
            (idx(), idx(), idx())
                .prop_map(|(a, b, c)| Mutation::Splice(a, b, c))
                .boxed(),
        ),
        (
            1,
            prop_oneof![
                idx().prop_map(TextMut::Truncate),
                (
                    idx(),
                    prop::sample::select(
                        &[
                            "{", "}", ",", "\"", "\\", "[", "]", ":", "\u{0}", "\\u0000",
                            "\\ud800", " ", "null", "1e400"
                        ][..]
                    )
                )
                    .prop_map(|(i, s)| TextMut::Insert(i, s)),
                (idx(), 1usize..8).prop_map(|(i, n)| TextMut::Delete(i, n)),
            ]
            .prop_map(Mutation::Text)
            .boxed(),
        ),
    ])
    .boxed()
}

/// One fuzz case: a seed, whether it is wrapped as a reference fixture, the mutations.
#[derive(Debug, Clone)]
struct Plan {
    seed: Index,
    wrap: bool,
    mutations: Vec<Mutation>,
}

fn plan(mutations: BoxedStrategy<Mutation>, most: usize) -> BoxedStrategy<Plan> {
    (
        any::<Index>(),
        prop::bool::weighted(0.15),
        prop::collection::vec(mutations, 1..=most),
    )
        .prop_map(|(seed, wrap, mutations)| Plan {
            seed,
            wrap,
            mutations,
        })
        .boxed()
}

// ---------------------------------------------------------------------------------------
// Applying the mutations.

/// Marker strings replaced in the JSON text: raw texts, and keys given twice.
fn raw_marker(k: usize) -> String {
    format!("@@fuzz-raw-{k}@@")
}

fn num_value(v: &NumVal, old: Option<f64>, raw: &mut Vec<String>) -> Value {
    let finite = |x: f64| {
        if x.is_finite() {
            json!(x)
        } else {
            json!(f64::MAX.copysign(x))
        }
    };
    match v {
        NumVal::Lit(x) | NumVal::Any(x) => finite(*x),
        NumVal::Scale(f) => finite(old.unwrap_or(1.0) * f),
        NumVal::Add(d) => finite(old.unwrap_or(0.0) + d),
        NumVal::Int(i) => {
            if let Ok(u) = u64::try_from(*i) {
                json!(u)
            } else if let Ok(s) = i64::try_from(*i) {
                json!(s)
            } else {
                raw.push(i.to_string());
                Value::String(raw_marker(raw.len() - 1))
            }
        }
        NumVal::Str(s) => json!(s),
        NumVal::Raw(s) => {
            raw.push(s.to_string());
            Value::String(raw_marker(raw.len() - 1))
        }
    }
}

fn leaf_value(l: &Leaf, old: Option<&Value>, raw: &mut Vec<String>) -> Value {
    match l {
        Leaf::Null => Value::Null,
        Leaf::Bool(b) => json!(b),
        Leaf::Num(n) => num_value(n, old.and_then(Value::as_f64), raw),
        Leaf::Str(s) => json!(s),
        Leaf::LongStr(n) => Value::String("x".repeat(*n)),
        Leaf::EmptyArray => json!([]),
        Leaf::EmptyObject => json!({}),
        Leaf::Numbers(v) => json!(v),
        Leaf::Object(k, n) => {
            let mut m = Map::new();
            m.insert(k.to_string(), num_value(n, None, raw));
            Value::Object(m)
        }
        Leaf::Nested(depth) => {
            let mut v = json!(1.0);
            for _ in 0..*depth {
                v = Value::Array(vec![v]);
            }
            v
        }
    }
}

fn escape(token: &str) -> String {
    token.replace('~', "~0").replace('/', "~1")
}

fn collect_pointers(v: &Value, at: String, out: &mut Vec<String>, pred: &dyn Fn(&Value) -> bool) {
    if pred(v) {
        out.push(at.clone());
    }
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                collect_pointers(x, format!("{at}/{}", escape(k)), out, pred);
            }
        }
        Value::Array(a) => {
            for (k, x) in a.iter().enumerate() {
                collect_pointers(x, format!("{at}/{k}"), out, pred);
            }
        }
        _ => {}
    }
}

/// Pointers (in the whole document) of the values that satisfy `pred`, outside a
/// fixture's `expected` part.
fn pointers_where(doc: &Value, pred: impl Fn(&Value) -> bool) -> Vec<String> {
    let mut out = Vec::new();
    collect_pointers(doc, String::new(), &mut out, &pred);
    out.retain(|p| !p.starts_with("/expected"));
    out
}

/// The scenario inside a document, as `parse_scenario` sees it.
fn scenario_root(doc: &Value) -> Option<&Value> {
    match doc {
        Value::Object(m) if m.contains_key("scenario") && !m.contains_key("arms") => {
            m.get("scenario")
        }
        other => Some(other),
    }
}

fn scenario_prefix(doc: &Value) -> &'static str {
    match doc {
        Value::Object(m) if m.contains_key("scenario") && !m.contains_key("arms") => "/scenario",
        _ => "",
    }
}

/// Sets the value at `pointer`, creating the last key in its parent object if absent.
fn set(doc: &mut Value, pointer: &str, value: Value) -> bool {
    if let Some(slot) = doc.pointer_mut(pointer) {
        *slot = value;
        return true;
    }
    let Some((parent, last)) = pointer.rsplit_once('/') else {
        return false;
    };
    match doc.pointer_mut(parent) {
        Some(Value::Object(m)) => {
            m.insert(last.replace("~1", "/").replace("~0", "~"), value);
            true
        }
        _ => false,
    }
}

fn remove(doc: &mut Value, pointer: &str) {
    if let Some((parent, last)) = pointer.rsplit_once('/')
        && let Some(Value::Object(m)) = doc.pointer_mut(parent)
    {
        m.remove(&last.replace("~1", "/").replace("~0", "~"));
    }
}

fn replace_numbers(v: &mut Value, n: &NumVal, raw: &mut Vec<String>) {
    match v {
        Value::Number(x) => *v = num_value(n, x.as_f64(), raw),
        Value::Array(a) => a.iter_mut().for_each(|x| replace_numbers(x, n, raw)),
        Value::Object(m) => m.values_mut().for_each(|x| replace_numbers(x, n, raw)),
        _ => {}
    }
}

fn is_quat(v: &Value) -> bool {
    v.as_object()
        .is_some_and(|m| m.contains_key("w") && m.contains_key("z"))
}

fn is_pose(v: &Value) -> bool {
    v.as_object()
        .is_some_and(|m| m.contains_key("position") && m.contains_key("orientation"))
}

fn is_urdf_string(v: &Value) -> bool {
    v.as_str().is_some_and(|s| s.contains("<robot"))
}

/// A document built from a plan: the text to submit and what was done, step by step.
struct Built {
    text: String,
    log: Vec<String>,
}

fn pick(list: &[String], i: &Index) -> Option<String> {
    (!list.is_empty()).then(|| list[i.index(list.len())].clone())
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 160 {
        let cut = floor_boundary(&s, 150);
        format!("{}... ({} bytes)", &s[..cut], s.len())
    } else {
        s
    }
}

fn build(plan: &Plan) -> Built {
    let all = seeds();
    let seed = &all[plan.seed.index(all.len())];
    let mut doc = seed.doc.clone();
    let mut log = vec![seed.name.clone()];
    if plan.wrap {
        doc = match doc {
            Value::Object(m) if m.contains_key("scenario") => {
                log.push("unwrapped".into());
                m.get("scenario").cloned().unwrap_or(Value::Null)
            }
            other => {
                log.push("wrapped as {\"scenario\", \"expected\"}".into());
                json!({"scenario": other, "expected": {"final": {}}})
            }
        };
    }
    let mut raw: Vec<String> = Vec::new();
    let mut dups: Vec<(String, String)> = Vec::new();
    let mut text_muts = Vec::new();
    for m in &plan.mutations {
        let entry = apply(&mut doc, m, &mut raw, &mut dups, &mut text_muts);
        log.push(entry);
    }
    let mut text = serde_json::to_string(&doc).expect("a Value serialises");
    for (k, (key, value)) in dups.iter().enumerate() {
        let marker = format!("\"@@fuzz-dup-{k}@@\":null");
        let key_json = serde_json::to_string(key).expect("a string serialises");
        // The marker key sits before or after the original (maps are sorted): either way
        // the text has the key twice.
        text = text.replace(&marker, &format!("{key_json}:{value}"));
    }
    for (k, r) in raw.iter().enumerate() {
        text = text.replace(&format!("\"{}\"", raw_marker(k)), r);
    }
    for t in &text_muts {
        match t {
            TextMut::Truncate(i) => {
                let at = floor_boundary(&text, i.index(text.len() + 1));
                text.truncate(at);
                log.push(format!("text truncated to {at} bytes"));
            }
            TextMut::Insert(i, s) => {
                let at = floor_boundary(&text, i.index(text.len() + 1));
                text.insert_str(at, s);
                log.push(format!("text: {s:?} inserted at byte {at}"));
            }
            TextMut::Delete(i, n) => {
                let at = floor_boundary(&text, i.index(text.len() + 1));
                let end = floor_boundary(&text, at + n);
                text.replace_range(at..end, "");
                log.push(format!("text: bytes {at}..{end} deleted"));
            }
        }
    }
    Built { text, log }
}

fn arm_ptr(doc: &Value, i: usize, rest: &str) -> String {
    format!("{}/arms/{i}{rest}", scenario_prefix(doc))
}

fn apply(
    doc: &mut Value,
    m: &Mutation,
    raw: &mut Vec<String>,
    dups: &mut Vec<(String, String)>,
    text_muts: &mut Vec<TextMut>,
) -> String {
    match m {
        Mutation::Number(i, n) => {
            let Some(p) = pick(&pointers_where(doc, Value::is_number), i) else {
                return "no number to replace".into();
            };
            let slot = doc.pointer_mut(&p).expect("collected pointer");
            *slot = num_value(n, slot.as_f64(), raw);
            format!("{p} := {}", raw_text(slot, raw))
        }
        Mutation::Numbers(i, n) => {
            let Some(p) = pick(&pointers_where(doc, |v| v.is_array() || v.is_object()), i) else {
                return "no subtree".into();
            };
            replace_numbers(doc.pointer_mut(&p).expect("collected pointer"), n, raw);
            format!("every number under {p} := {n:?}")
        }
        Mutation::Length(i, op) => {
            let Some(p) = pick(&pointers_where(doc, Value::is_array), i) else {
                return "no array".into();
            };
            let Some(Value::Array(a)) = doc.pointer_mut(&p) else {
                unreachable!("collected array")
            };
            match op {
                LenOp::Truncate(k) => a.truncate(k.index(a.len() + 1)),
                LenOp::Empty => a.clear(),
                LenOp::PushLast(k) => {
                    if let Some(last) = a.last().cloned() {
                        a.extend(std::iter::repeat_n(last, *k));
                    }
                }
                LenOp::Push(l) => {
                    let v = leaf_value(l, a.last(), raw);
                    a.push(v);
                }
                LenOp::Double => {
                    let copy = a.clone();
                    a.extend(copy);
                }
                LenOp::DropFirst => {
                    if !a.is_empty() {
                        a.remove(0);
                    }
                }
                LenOp::Reverse => a.reverse(),
            }
            format!("{p}: {op:?}, now {} items", a.len())
        }
        Mutation::DropKey(i, k) => {
            let Some(p) = pick(
                &pointers_where(doc, |v| v.as_object().is_some_and(|m| !m.is_empty())),
                i,
            ) else {
                return "no object".into();
            };
            let Some(Value::Object(m)) = doc.pointer_mut(&p) else {
                unreachable!("collected object")
            };
            let key = m.keys().nth(k.index(m.len())).cloned().expect("non-empty");
            m.remove(&key);
            format!("{p}/{}: dropped", escape(&key))
        }
        Mutation::DuplicateKey(i, k, l) => {
            let Some(p) = pick(
                &pointers_where(doc, |v| v.as_object().is_some_and(|m| !m.is_empty())),
                i,
            ) else {
                return "no object".into();
            };
            let Some(Value::Object(m)) = doc.pointer_mut(&p) else {
                unreachable!("collected object")
            };
            let key = m.keys().nth(k.index(m.len())).cloned().expect("non-empty");
            let value = leaf_value(l, m.get(&key), raw);
            let shown = serde_json::to_string(&value).expect("a Value serialises");
            m.insert(format!("@@fuzz-dup-{}@@", dups.len()), Value::Null);
            dups.push((key.clone(), shown.clone()));
            format!(
                "{p}/{}: given twice, the second time as {shown}",
                escape(&key)
            )
        }
        Mutation::Retype(i, l) => {
            let Some(p) = pick(&pointers_where(doc, |_| true), i) else {
                return "empty document".into();
            };
            let slot = doc.pointer_mut(&p).expect("collected pointer");
            *slot = leaf_value(l, Some(slot), raw);
            format!("{p:?} := {}", raw_text(slot, raw))
        }
        Mutation::UnknownKey(i, k, l) => {
            let Some(p) = pick(&pointers_where(doc, Value::is_object), i) else {
                return "no object".into();
            };
            let v = leaf_value(l, None, raw);
            let shown = raw_text(&v, raw);
            if let Some(Value::Object(m)) = doc.pointer_mut(&p) {
                m.insert(k.to_string(), v);
            }
            format!("{p}/{}: added as {shown}", escape(k))
        }
        Mutation::Quaternion(i, q) => {
            let Some(p) = pick(&pointers_where(doc, is_quat), i) else {
                return "no quaternion".into();
            };
            let v = quat_value(q);
            let shown = short(&v);
            *doc.pointer_mut(&p).expect("collected pointer") = v;
            format!("{p} := {shown}")
        }
        Mutation::Pose(i, pg) => {
            let Some(p) = pick(&pointers_where(doc, is_pose), i) else {
                return "no pose".into();
            };
            let v = pose_value(pg);
            let shown = short(&v);
            *doc.pointer_mut(&p).expect("collected pointer") = v;
            format!("{p} := {shown}")
        }
        Mutation::Field(i, fv) => {
            let p = format!("{}{}", scenario_prefix(doc), FIELDS[i.index(FIELDS.len())]);
            let old = doc.pointer(&p).cloned();
            let v = match fv {
                FieldVal::Leaf(l) => leaf_value(l, old.as_ref(), raw),
                FieldVal::Numbers(n) => {
                    let mut v = old.clone().unwrap_or(json!(1.0));
                    replace_numbers(&mut v, n, raw);
                    v
                }
                FieldVal::Value(k) => prepared_values()[*k].clone(),
                FieldVal::ForceFeedback {
                    kf,
                    h_int_d,
                    sampled,
                    sensor,
                } => {
                    let mut v = json!({"kf": kf, "h_int_d": h_int_d,
                                       "mode": if *sampled { "sampled" } else { "algebraic" }});
                    if let Some((noise, tau, seed)) = sensor {
                        v["sensor"] =
                            json!({"noise_std": noise, "lowpass_time_constant": tau, "seed": seed});
                    }
                    v
                }
            };
            let shown = raw_text(&v, raw);
            if set(doc, &p, v) {
                format!("{p} := {shown}")
            } else {
                format!("{p}: no parent to set it in")
            }
        }
        Mutation::Model { arm, model, fit } => apply_model(doc, *arm, model, fit, raw),
        Mutation::Pose0 {
            pose,
            drop_q0,
            seeds,
        } => {
            let pre = scenario_prefix(doc);
            let mut out = Vec::new();
            if let Some(pg) = pose {
                let v = pose_value(pg);
                out.push(format!("{pre}/object/pose0 := {}", short(&v)));
                set(doc, &format!("{pre}/object/pose0"), v);
            }
            for i in 0..2 {
                if *drop_q0 {
                    let (q0, qd0) = (arm_ptr(doc, i, "/q0"), arm_ptr(doc, i, "/qd0"));
                    remove(doc, &q0);
                    remove(doc, &qd0);
                    out.push(format!("arm {i}: q0, qd0 dropped"));
                }
                if let Some(s) = &seeds[i] {
                    let p = arm_ptr(doc, i, "/q_seed");
                    set(doc, &p, json!(s));
                    out.push(format!("arm {i}: q_seed := {s:?}"));
                }
            }
            out.join("; ")
        }
        Mutation::Nudge { dp, dr } => {
            let p = format!("{}/object/pose0", scenario_prefix(doc));
            let Some(pose) = doc.pointer_mut(&p) else {
                return "no object.pose0 to nudge".into();
            };
            if let Some(Value::Array(pos)) = pose.get_mut("position") {
                for (x, d) in pos.iter_mut().zip(dp) {
                    if let Some(v) = x.as_f64() {
                        *x = json!(v + d);
                    }
                }
            }
            if let Some(q) = pose.get_mut("orientation")
                && let [Some(w), Some(x), Some(y), Some(z)] =
                    ["w", "x", "y", "z"].map(|k| q.get(k).and_then(Value::as_f64))
            {
                // q * exp(dr / 2)
                let a = (dr[0] * dr[0] + dr[1] * dr[1] + dr[2] * dr[2]).sqrt();
                let (c, k) = if a < 1e-12 {
                    (1.0, 0.5)
                } else {
                    ((a / 2.0).cos(), (a / 2.0).sin() / a)
                };
                let [u, v, t] = dr.map(|d| d * k);
                *q = json!({
                    "w": w * c - x * u - y * v - z * t,
                    "x": w * u + x * c + y * t - z * v,
                    "y": w * v - x * t + y * c + z * u,
                    "z": w * t + x * v - y * u + z * c,
                });
            }
            format!("{p} moved by {dp:?} m and turned by {dr:?} rad")
        }
        Mutation::UrdfText(i, edits) => {
            let Some(p) = pick(&pointers_where(doc, is_urdf_string), i) else {
                return "no inline URDF".into();
            };
            let slot = doc.pointer_mut(&p).expect("collected pointer");
            let mut text = slot.as_str().unwrap_or_default().to_string();
            for e in edits {
                apply_urdf_mut(&mut text, e);
            }
            *slot = Value::String(text);
            format!("{p}: URDF edited: {edits:?}")
        }
        Mutation::Splice(i, s, j) => {
            let Some(p) = pick(&pointers_where(doc, |_| true), i) else {
                return "empty document".into();
            };
            let all = seeds();
            let other = &all[s.index(all.len())];
            let Some(q) = pick(&pointers_where(&other.doc, |_| true), j) else {
                return "empty seed".into();
            };
            let v = other.doc.pointer(&q).cloned().unwrap_or(Value::Null);
            let shown = short(&v);
            *doc.pointer_mut(&p).expect("collected pointer") = v;
            format!("{p:?} := {q:?} of {}: {shown}", other.name)
        }
        Mutation::Text(t) => {
            text_muts.push(t.clone());
            "text edit (below)".into()
        }
    }
}

/// A value as it appears in the submitted text (raw markers replaced), shortened.
fn raw_text(v: &Value, raw: &[String]) -> String {
    let mut s = short(v);
    for (k, r) in raw.iter().enumerate() {
        s = s.replace(&format!("\"{}\"", raw_marker(k)), r);
    }
    s
}

fn apply_model(
    doc: &mut Value,
    arm: usize,
    g: &ModelGen,
    fit: &Fit,
    raw: &mut Vec<String>,
) -> String {
    let (model, n) = model_value(g, raw);
    let pre = scenario_prefix(doc);
    let arms: Vec<usize> = match (arm, fit) {
        (_, Fit::Twin { .. }) | (2, _) => vec![0, 1],
        (a, _) => vec![a],
    };
    let mut out = vec![format!(
        "arms {arms:?} model := {} (n = {n:?})",
        raw_text(&model, raw)
    )];
    for &i in &arms {
        if !set(doc, &format!("{pre}/arms/{i}/model"), model.clone()) {
            out.push(format!("arm {i}: no place for the model"));
        }
    }
    if let Fit::Twin { q, qd, kd, ik } = fit {
        let n = n.unwrap_or(6).min(q.len());
        for (what, from) in [("/base", "/arms/0/base"), ("/tool", "/arms/0/tool")] {
            if let Some(v) = doc.pointer(&format!("{pre}{from}")).cloned() {
                set(doc, &format!("{pre}/arms/1{what}"), v);
            }
        }
        if let Some(g) = doc.pointer(&format!("{pre}/object/grasps/0")).cloned() {
            set(doc, &format!("{pre}/object/grasps/1"), g);
        }
        for i in 0..2 {
            for k in ["/friction", "/q_seed", "/q0", "/qd0"] {
                remove(doc, &format!("{pre}/arms/{i}{k}"));
            }
        }
        remove(
            doc,
            &format!("{pre}/controller/gravity_compensation/link_mass_scale"),
        );
        set(doc, &format!("{pre}/controller/kd"), json!(vec![*kd; n]));
        match ik {
            None => {
                remove(doc, &format!("{pre}/object/pose0"));
                for i in 0..2 {
                    set(doc, &format!("{pre}/arms/{i}/q0"), json!(q[..n]));
                    if let Some(qd) = qd {
                        set(doc, &format!("{pre}/arms/{i}/qd0"), json!(qd[..n]));
                    }
                }
                out.push(format!(
                    "twin arms at q0 = {:?}, qd0 = {:?}, kd = {kd}",
                    &q[..n],
                    qd.as_ref().map(|v| &v[..n])
                ));
            }
            Some((pose, seed)) => {
                let v = pose_value(pose);
                out.push(format!(
                    "twin arms by IK from pose0 = {}, q_seed = {seed:?}, kd = {kd}",
                    short(&v)
                ));
                set(doc, &format!("{pre}/object/pose0"), v);
                if let Some(s) = seed {
                    for i in 0..2 {
                        set(doc, &format!("{pre}/arms/{i}/q_seed"), json!(s));
                    }
                }
            }
        }
    }
    out.join("; ")
}

// ---------------------------------------------------------------------------------------
// The oracle.

thread_local! {
    static CAPTURING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// A panic hook that records panics of the checked calls (message, location and the
/// frames of coopsim's code) instead of printing them; other panics print as usual.
fn install_panic_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let default = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if !CAPTURING.with(Cell::get) {
                return default(info);
            }
            let msg = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(non-string payload)".into());
            let at = info
                .location()
                .map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column()))
                .unwrap_or_default();
            let bt = std::backtrace::Backtrace::force_capture().to_string();
            let frames: Vec<&str> = bt
                .lines()
                .filter(|l| l.contains("coopsim") || l.contains("at ./") || l.contains("/src/"))
                .filter(|l| !l.contains("fuzz_scenarios") && !l.contains("/rustc/"))
                .take(16)
                .collect();
            LAST_PANIC.with(|p| {
                *p.borrow_mut() = Some(format!("panicked at {at}: {msg}\n{}", frames.join("\n")))
            });
        }));
    });
}

/// Runs `f`, turning a panic into `Err` with its message, location and stack.
fn no_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    install_panic_hook();
    CAPTURING.with(|c| c.set(true));
    let r = panic::catch_unwind(AssertUnwindSafe(f));
    CAPTURING.with(|c| c.set(false));
    r.map_err(|_| {
        LAST_PANIC
            .with(|p| p.borrow_mut().take())
            .unwrap_or_else(|| "panicked".into())
    })
}

#[derive(Debug)]
enum Outcome {
    InvalidJson,
    RejectedByParse(ValidationErrors),
    RejectedByCompile(ValidationErrors),
    Ran(Result<Box<SimResult>, String>),
}

/// Parses, compiles and runs a short version of the scenario, without the panic check.
fn outcome(text: &str) -> Outcome {
    let scenario = match coopsim_api::parse_scenario(text) {
        Ok(s) => s,
        Err(e) => {
            if serde_json::from_str::<Value>(text).is_err() {
                return Outcome::InvalidJson;
            }
            return Outcome::RejectedByParse(e);
        }
    };
    match Simulation::new(&scenario) {
        Err(e) => Outcome::RejectedByCompile(e),
        Ok(sim) => {
            let mut short = sim.clone();
            short.steps = short.steps.min(RUN_STEPS);
            short.record_every = 1;
            Outcome::Ran(
                short
                    .run(&mut coopsim_sim::NoObserver)
                    .map(Box::new)
                    .map_err(|e| {
                        let m = e.to_string();
                        if m.trim().is_empty() {
                            format!("a SimError without message: {e:?}")
                        } else {
                            m
                        }
                    }),
            )
        }
    }
}

/// Checks that every error names its problem and a field of the document.
fn check_errors(text: &str, errors: &ValidationErrors) -> Result<(), String> {
    if errors.0.is_empty() {
        return Err("rejected with an empty list of errors".into());
    }
    let doc: Option<Value> = serde_json::from_str(text).ok();
    let root = doc.as_ref().and_then(scenario_root);
    for e in &errors.0 {
        if e.problem.trim().is_empty() {
            return Err(format!("an error without problem at {:?}", e.field));
        }
        let f = &e.field;
        if !(f.is_empty() || f.starts_with('/')) {
            return Err(format!("field {f:?} is not a JSON pointer ({})", e.problem));
        }
        if f.split('/').any(|t| t == "?") {
            return Err(format!(
                "field {f:?} has an unknown segment ({})",
                e.problem
            ));
        }
        let mut chars = f.chars();
        while let Some(c) = chars.next() {
            if c == '~' && !matches!(chars.next(), Some('0' | '1')) {
                return Err(format!("field {f:?} has a bad escape ({})", e.problem));
            }
        }
        let Some(root) = root else {
            if !f.is_empty() {
                return Err(format!(
                    "invalid JSON reported at {f:?}, not the document ({})",
                    e.problem
                ));
            }
            continue;
        };
        if root.pointer(f).is_none() {
            let parent = f.rsplit_once('/').map_or("", |(p, _)| p);
            let container = root
                .pointer(parent)
                .is_some_and(|v| v.is_object() || v.is_array());
            if !container {
                return Err(format!(
                    "field {f:?} names nothing in the document: neither it nor its parent exists ({})",
                    e.problem
                ));
            }
        }
    }
    Ok(())
}

/// The first non-finite number of a result (serialised, a NaN or infinity is `null`; the
/// fields that may be `null` are skipped).
fn non_finite(r: &SimResult) -> Option<String> {
    let mut v = serde_json::to_value(r).expect("a result serialises");
    let mut may_be_null = vec!["/name", "/description"];
    if r.summary.prediction.is_none() {
        may_be_null.push("/summary/prediction");
    }
    if r.summary.prediction.as_ref().is_some_and(|p| p.q.is_none()) {
        may_be_null.push("/summary/prediction/q");
    }
    for p in may_be_null {
        if let Some(slot) = v.pointer_mut(p)
            && slot.is_null()
        {
            *slot = json!(0);
        }
    }
    let nulls = pointers_where(&v, Value::is_null);
    nulls.first().map(|p| {
        let t = p
            .strip_prefix("/series/")
            .and_then(|s| s.split('/').next())
            .and_then(|k| k.parse::<usize>().ok())
            .map(|k| format!(" (sample at t = {})", r.series[k].t))
            .unwrap_or_default();
        format!(
            "{} non-finite numbers in an accepted result, the first at {p}{t}",
            nulls.len()
        )
    })
}

/// True when a message shows a computed NaN or infinity (`pivot NaN`, `inf m`), not an
/// echo of the user's text (`"NaN"`).
fn shows_non_finite(m: &str) -> bool {
    ["NaN", "inf"].iter().any(|w| {
        m.match_indices(w).any(|(i, _)| {
            let before = m[..i].chars().next_back();
            let after = m[i + w.len()..].chars().next();
            let quote = |c: Option<char>| matches!(c, Some('"' | '\'' | '`'));
            let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
            !quote(before) && !quote(after) && !word(before) && !word(after) && before != Some('-')
        })
    })
}

/// What the fuzz tests saw, for the summary.
#[derive(Default)]
struct Stats {
    cases: AtomicU64,
    invalid_json: AtomicU64,
    parse: AtomicU64,
    compile: AtomicU64,
    ran: AtomicU64,
    run_error: AtomicU64,
    fields: Mutex<BTreeMap<String, u64>>,
    /// Messages and warnings that show a NaN or an infinity computed from finite input
    /// (JSON has neither): a hint of a wrong diagnosis, reported but not failed.
    suspicious: Mutex<Vec<String>>,
    name: String,
}

impl Stats {
    fn record(&self, o: &Outcome) {
        self.cases.fetch_add(1, Ordering::Relaxed);
        let (counter, errors) = match o {
            Outcome::InvalidJson => (&self.invalid_json, None),
            Outcome::RejectedByParse(e) => (&self.parse, Some(e)),
            Outcome::RejectedByCompile(e) => (&self.compile, Some(e)),
            Outcome::Ran(Ok(_)) => (&self.ran, None),
            Outcome::Ran(Err(_)) => (&self.run_error, None),
        };
        counter.fetch_add(1, Ordering::Relaxed);
        if let Some(e) = errors {
            let f: String = e
                .first()
                .field
                .split('/')
                .map(|t| if t.parse::<usize>().is_ok() { "N" } else { t })
                .collect::<Vec<_>>()
                .join("/");
            *self.fields.lock().expect("stats").entry(f).or_default() += 1;
        }
    }

    fn summary(&self, name: &str, secs: f64) -> String {
        let n = self.cases.load(Ordering::Relaxed);
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let fields = self.fields.lock().expect("stats");
        let mut top: Vec<(&String, &u64)> = fields.iter().collect();
        top.sort_by(|a, b| b.1.cmp(a.1));
        let top: Vec<String> = top
            .iter()
            .take(12)
            .map(|(f, c)| format!("{f:?} {c}"))
            .collect();
        format!(
            "{name}: {n} inputs in {secs:.1} s ({:.0}/s): invalid JSON {}, rejected by parse/validate {}, by compile {}, ran {} (with a SimError {}); most named fields: {}",
            n as f64 / secs.max(1e-9),
            g(&self.invalid_json),
            g(&self.parse),
            g(&self.compile),
            g(&self.ran),
            g(&self.run_error),
            top.join(", ")
        ) + &{
            let list = self.suspicious.lock().expect("stats");
            let mut out = format!(
                "\n{name}: {} messages show a computed NaN or infinity",
                list.len()
            );
            for m in list.iter().take(8) {
                out.push_str(&format!("\n  {m}"));
            }
            out
        }
    }
}

/// The whole check of one input.
fn check_text(text: &str, stats: Option<&Stats>, log: &[String]) -> Result<(), String> {
    let o = no_panic(|| outcome(text))?;
    if let Some(s) = stats {
        s.record(&o);
        let messages: Vec<String> = match &o {
            Outcome::RejectedByParse(e) | Outcome::RejectedByCompile(e) => {
                e.0.iter().map(ToString::to_string).collect()
            }
            Outcome::Ran(Ok(r)) => r.warnings.clone(),
            Outcome::Ran(Err(m)) => vec![m.clone()],
            Outcome::InvalidJson => Vec::new(),
        };
        // A quaternion of huge components has an infinite norm: named right, not counted.
        if let Some(m) = messages
            .iter()
            .find(|m| shows_non_finite(m) && !m.contains("norm is inf"))
        {
            let mut list = s.suspicious.lock().expect("stats");
            if list.len() < 1000 {
                list.push(format!("{m}\n      from: {}", log.join(" | ")));
                if let Some(dir) = std::env::var_os("COOPSIM_FUZZ_SAVE") {
                    let path = std::path::Path::new(&dir).join(format!(
                        "suspicious-{}-{}.json",
                        s.name,
                        list.len()
                    ));
                    std::fs::write(&path, text)
                        .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
                }
            }
        }
    }
    match &o {
        Outcome::InvalidJson => Ok(()),
        Outcome::RejectedByParse(e) | Outcome::RejectedByCompile(e) => check_errors(text, e),
        Outcome::Ran(Ok(r)) => non_finite(r).map_or(Ok(()), Err),
        Outcome::Ran(Err(_)) => Ok(()),
    }
}

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    let v = std::env::var(name).ok()?;
    Some(
        v.parse()
            .unwrap_or_else(|_| panic!("{name}={v:?} is not a valid value")),
    )
}

/// Runs the fuzz loop: `DEFAULT_CASES` (or `COOPSIM_FUZZ_CASES`) cases, or batches until
/// `COOPSIM_FUZZ_SECONDS` have passed; fails with the shrunk input.
fn fuzz(name: &str, default_cases: u32, strategy: BoxedStrategy<Plan>) {
    install_panic_hook();
    let _ = seeds();
    let cases: u32 = env("COOPSIM_FUZZ_CASES").unwrap_or(default_cases);
    let seconds: Option<f64> = env("COOPSIM_FUZZ_SECONDS");
    // A fixed seed per test unless asked otherwise, so that CI (and `cargo test`) checks
    // the same inputs every time and a failure there is reproducible; a time-limited
    // exploration (COOPSIM_FUZZ_SECONDS) or COOPSIM_FUZZ_SEED=clock draws a new one.
    let seed_text: Option<String> = env("COOPSIM_FUZZ_SEED");
    let fixed = DEFAULT_FUZZ_SEED ^ (name.len() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let seed: u64 = match seed_text.as_deref() {
        Some("clock") => clock_seed(name),
        Some(t) => t
            .parse()
            .unwrap_or_else(|_| panic!("COOPSIM_FUZZ_SEED={t:?} is not a u64 or \"clock\"")),
        None if seconds.is_some() => clock_seed(name),
        None => fixed,
    };
    eprintln!("{name}: COOPSIM_FUZZ_SEED={seed}");
    let stats = Stats {
        name: name.to_string(),
        ..Stats::default()
    };
    let start = Instant::now();
    let mut batch = 0u64;
    loop {
        let mut config = Config::with_cases(if seconds.is_some() { 200 } else { cases });
        config.failure_persistence = None;
        config.rng_seed = RngSeed::Fixed(seed.wrapping_add(batch));
        config.max_shrink_iters = 4096;
        config.max_shrink_time = 120_000;
        let mut runner = TestRunner::new(config);
        let result = runner.run(&strategy, |plan| {
            let built = build(&plan);
            check_text(&built.text, Some(&stats), &built.log).map_err(TestCaseError::fail)
        });
        match result {
            Ok(()) => {}
            Err(TestError::Fail(why, plan)) => {
                let built = build(&plan);
                let text = if built.text.len() > 20_000 {
                    let cut = floor_boundary(&built.text, 20_000);
                    format!("{}... ({} bytes)", &built.text[..cut], built.text.len())
                } else {
                    built.text.clone()
                };
                panic!(
                    "{name} (COOPSIM_FUZZ_SEED={seed}, batch {batch}): {why}\nminimal input, made by:\n  {}\ninput text:\n{text}",
                    built.log.join("\n  ")
                );
            }
            Err(TestError::Abort(why)) => panic!("{name}: aborted: {why}"),
        }
        batch += 1;
        if seconds.is_none_or(|s| start.elapsed().as_secs_f64() >= s) {
            break;
        }
    }
    eprintln!("{}", stats.summary(name, start.elapsed().as_secs_f64()));
    // A message that shows a NaN or an infinity computed from the input is a wrong
    // diagnosis: a finding, and a failure.
    let found = stats.suspicious.lock().expect("stats");
    assert!(
        found.is_empty(),
        "{name} (COOPSIM_FUZZ_SEED={seed}): {} messages show a computed NaN or infinity:\n  {}",
        found.len(),
        found
            .iter()
            .take(8)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n  ")
    );
}

/// The seed of the fuzz tests when none is given (see [`fuzz`]).
const DEFAULT_FUZZ_SEED: u64 = 0x00C0_0951_F022_5EED;

fn clock_seed(name: &str) -> u64 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    t ^ (name.len() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

// ---------------------------------------------------------------------------------------
// The fuzz tests.

/// Every seed, unmutated, passes the oracle (so that a failure below is the mutation's).
#[test]
fn every_seed_is_accepted_and_runs() {
    for s in seeds() {
        let text = s.doc.to_string();
        match no_panic(|| outcome(&text)) {
            Ok(Outcome::Ran(Ok(r))) => {
                assert_eq!(non_finite(&r), None, "{}", s.name);
            }
            other => panic!("{}: {other:?}", s.name),
        }
    }
}

/// Generic mutations of any part of any seed: numbers, lengths, keys, types, quaternions,
/// poses, named fields, splices, text edits.
#[test]
fn fuzz_generic_mutations() {
    let m = Union::new_weighted(vec![
        (
            8,
            (any::<Index>(), num_val())
                .prop_map(|(i, v)| Mutation::Number(i, v))
                .boxed(),
        ),
        (10, mutation()),
        (
            6,
            (any::<Index>(), field_val())
                .prop_map(|(i, v)| Mutation::Field(i, v))
                .boxed(),
        ),
    ])
    .boxed();
    fuzz("fuzz_generic_mutations", DEFAULT_CASES[0], plan(m, 4));
}

/// Arm models swapped: built-in names and objects, random DH robots, URDF documents (the
/// Panda's, the UR5's, random chains) with edits of their text; mostly fitted as twin arms
/// so that random robots reach the run.
#[test]
fn fuzz_arm_models() {
    let m = Union::new_weighted(vec![
        (
            6,
            (0usize..3, model_gen(), fit())
                .prop_map(|(arm, model, fit)| Mutation::Model { arm, model, fit })
                .boxed(),
        ),
        (
            2,
            (any::<Index>(), prop::collection::vec(urdf_mut(), 1..4))
                .prop_map(|(i, m)| Mutation::UrdfText(i, m))
                .boxed(),
        ),
        (2, mutation()),
    ])
    .boxed();
    fuzz("fuzz_arm_models", DEFAULT_CASES[1], plan(m, 3));
}

/// The set-up by inverse kinematics: random object poses (reachable or not), seeds,
/// quaternions, with other mutations mixed in.
#[test]
fn fuzz_inverse_kinematics_setup() {
    let m = Union::new_weighted(vec![
        (
            6,
            (
                prop::option::weighted(0.9, pose_gen()),
                prop::bool::weighted(0.9),
                [
                    prop::option::weighted(0.4, prop::collection::vec(-3.0..3.0f64, 5..=11)),
                    prop::option::weighted(0.4, prop::collection::vec(-3.0..3.0f64, 5..=11)),
                ],
            )
                .prop_map(|(pose, drop_q0, seeds)| Mutation::Pose0 {
                    pose,
                    drop_q0,
                    seeds,
                })
                .boxed(),
        ),
        (
            4,
            (
                prop::array::uniform3(-0.1..0.1f64),
                prop::array::uniform3(-0.3..0.3f64),
            )
                .prop_map(|(dp, dr)| Mutation::Nudge { dp, dr })
                .boxed(),
        ),
        (
            2,
            (0usize..3, model_gen(), fit())
                .prop_map(|(arm, model, fit)| Mutation::Model { arm, model, fit })
                .boxed(),
        ),
        (
            2,
            (any::<Index>(), quat_gen())
                .prop_map(|(i, q)| Mutation::Quaternion(i, q))
                .boxed(),
        ),
        (2, mutation()),
    ])
    .boxed();
    fuzz(
        "fuzz_inverse_kinematics_setup",
        DEFAULT_CASES[2],
        plan(m, 3),
    );
}

/// Replays saved inputs through the oracle: `COOPSIM_FUZZ_REPLAY=FILE_OR_DIR cargo test -p
/// coopsim-tests --test fuzz_scenarios replay -- --ignored --nocapture` (inputs saved by
/// `COOPSIM_FUZZ_SAVE=DIR`, or any scenario file), printing each outcome.
#[test]
#[ignore = "a tool: set COOPSIM_FUZZ_REPLAY"]
fn replay() {
    let Some(path) = std::env::var_os("COOPSIM_FUZZ_REPLAY") else {
        return;
    };
    let path = std::path::PathBuf::from(path);
    let mut files = if path.is_dir() {
        std::fs::read_dir(&path)
            .expect("a readable directory")
            .map(|e| e.expect("an entry").path())
            .collect()
    } else {
        vec![path]
    };
    files.sort();
    let mut failed = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).expect("a text file");
        let what = match no_panic(|| outcome(&text)) {
            Ok(Outcome::InvalidJson) => "invalid JSON".to_string(),
            Ok(Outcome::RejectedByParse(e) | Outcome::RejectedByCompile(e)) => e.to_string(),
            Ok(Outcome::Ran(Ok(r))) => {
                format!("ran {} steps; warnings {:?}", r.summary.steps, r.warnings)
            }
            Ok(Outcome::Ran(Err(e))) => format!("run failed: {e}"),
            Err(p) => p,
        };
        eprintln!("{}: {what}", f.display());
        if let Err(e) = check_text(&text, None, &[]) {
            failed.push(format!("{}: {e}", f.display()));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

// ---------------------------------------------------------------------------------------
// The harness itself.

/// The oracle catches what it must: a panic (with its message and location), a field that
/// is no JSON pointer or names nothing, an empty problem, a non-finite number in a result.
#[test]
fn the_oracle_catches_panics_bad_fields_and_non_finite_results() {
    let e = no_panic(|| -> () { panic!("boom {}", 42) }).unwrap_err();
    assert!(
        e.contains("boom 42") && e.contains("fuzz_scenarios.rs"),
        "{e}"
    );
    let doc = serde_json::to_value(coopsim_tests::preset("consistent")).unwrap();
    let text = doc.to_string();
    let one = |field: &str, problem: &str| {
        check_errors(
            &text,
            &ValidationErrors(vec![coopsim_api::FieldError::new(field, problem)]),
        )
    };
    assert!(one("/arms/0/q0", "bad").is_ok());
    assert!(one("/arms/0/qd0/3", "bad").is_ok());
    assert!(one("/arms/1/q_seed", "bad (absent, its parent exists)").is_ok());
    assert!(one("", "bad").is_ok());
    assert!(one("arms/0", "bad").is_err());
    assert!(one("/arms/7/q0", "bad").is_err());
    assert!(one("/arms/0/q0/1/x", "bad").is_err());
    assert!(one("/arms/?/q0", "bad").is_err());
    assert!(one("/arms/0/q~2", "bad").is_err());
    assert!(one("/arms/0/q0", " ").is_err());
    assert!(check_errors(&text, &ValidationErrors(Vec::new())).is_err());
    // Relative to the scenario inside a fixture wrapper.
    let wrapped = json!({"scenario": doc, "expected": {}}).to_string();
    let e = ValidationErrors(vec![coopsim_api::FieldError::new("/arms/0/q0", "bad")]);
    assert!(check_errors(&wrapped, &e).is_ok());
    let Outcome::Ran(Ok(mut r)) = outcome(&text) else {
        panic!("the preset runs")
    };
    assert_eq!(non_finite(&r), None);
    assert_eq!(r.series.len() as u64, RUN_STEPS + 1);
    r.series[3].h_int[2] = f64::NAN;
    let m = non_finite(&r).expect("a NaN is found");
    assert!(m.contains("/series/3/h_int/2"), "{m}");
    r.series[3].h_int[2] = 0.0;
    r.summary.energy.final_total = f64::INFINITY;
    assert!(non_finite(&r).is_some());
    assert!(shows_non_finite("pivot NaN); give"));
    assert!(shows_non_finite("is inf m away"));
    assert!(!shows_non_finite(
        "invalid type: string \"NaN\", expected f64"
    ));
    assert!(!shows_non_finite("unknown variant `inf`"));
    assert!(!shows_non_finite("an infinite loop, info"));
}

/// Raw texts and duplicate keys reach the submitted text.
#[test]
fn raw_numbers_and_duplicate_keys_reach_the_text() {
    use proptest::strategy::ValueTree;
    let mut runner = TestRunner::deterministic();
    let index = any::<Index>().new_tree(&mut runner).unwrap().current();
    let plan = Plan {
        seed: index,
        wrap: false,
        mutations: vec![
            Mutation::Field(index, FieldVal::Leaf(Leaf::Num(NumVal::Raw("1e400")))),
            Mutation::DuplicateKey(index, index, Leaf::Num(NumVal::Raw("-0"))),
        ],
    };
    let built = build(&plan);
    assert!(built.text.contains(":1e400"), "{}", built.log.join("\n"));
    assert!(built.text.contains(":-0"), "{}", built.log.join("\n"));
    assert!(!built.text.contains("@@fuzz"), "{}", built.text);
}

// ---------------------------------------------------------------------------------------
// Regression tests of what the fuzzing found (each failed before its fix).

/// The first error of a scenario given as JSON, after parsing and compiling.
fn first_error(doc: &Value) -> coopsim_api::FieldError {
    match outcome(&doc.to_string()) {
        Outcome::RejectedByParse(e) | Outcome::RejectedByCompile(e) => e.first().clone(),
        other => panic!("expected a rejection, got {other:?}"),
    }
}

fn preset_doc(name: &str) -> Value {
    serde_json::to_value(coopsim_tests::preset(name)).expect("a scenario serialises")
}

/// A URDF of the Panda with `extra` more fixed links: a chain below `under` (`chained`),
/// or siblings all hanging from it.
fn panda_with_extra_links(under: &str, extra: usize, chained: bool) -> String {
    let mut tree = String::new();
    let mut parent = under.to_string();
    for k in 0..extra {
        tree.push_str(&format!(
            "<link name=\"x{k}\"/><joint name=\"y{k}\" type=\"fixed\"><parent link=\"{parent}\"/><child link=\"x{k}\"/></joint>\n"
        ));
        if chained {
            parent = format!("x{k}");
        }
    }
    let mut urdf = PANDA_URDF.to_string();
    urdf.insert_str(urdf.rfind("</robot>").expect("</robot>"), &tree);
    urdf
}

/// Arm 1 of the `panda_pair` preset as the given URDF, chain panda_link0 to panda_hand.
fn panda_pair_with_urdf(urdf: String) -> Value {
    let mut doc = preset_doc("panda_pair");
    doc["arms"][0]["model"] = json!({
        "urdf": urdf,
        "tip_link": "panda_hand",
        "locked_joints": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
    });
    doc
}

/// Found by `fuzz_arm_models` (URDF edit `DeepTree`, then by hand): 3000 fixed links
/// chained below the tip link, 0.8 MB (the limit is 2 MB), overflow a 2 MiB thread stack
/// (the default of spawned threads: the server's simulation pool and tokio's blocking
/// pool) in the recursive `UrdfRobot::merge_subtree` (wasm-sim/src/model/urdf.rs), and the
/// process aborts ("has overflowed its stack"): one request kills the server. Fixed: the
/// tree is walked with an explicit stack (and the cycle check walks each link once). The test runs the case in a child process.
#[test]
fn a_deep_urdf_tree_is_read_on_a_small_stack() {
    const CHILD: &str = "COOPSIM_FUZZ_CHILD";
    if std::env::var_os(CHILD).is_some() {
        let text =
            panda_pair_with_urdf(panda_with_extra_links("panda_hand", 3000, true)).to_string();
        let worker = std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(move || match outcome(&text) {
                Outcome::Ran(_) => "compiled and ran".to_string(),
                Outcome::RejectedByParse(e) | Outcome::RejectedByCompile(e) => e.to_string(),
                Outcome::InvalidJson => "invalid JSON".to_string(),
            })
            .expect("spawn");
        eprintln!("child: {}", worker.join().expect("no panic"));
        return;
    }
    let exe = std::env::current_exe().expect("the test binary");
    let out = std::process::Command::new(exe)
        .args([
            "a_deep_urdf_tree_is_read_on_a_small_stack",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD, "1")
        .output()
        .expect("run the child");
    assert!(
        out.status.success(),
        "the child process died ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Found while sizing the case above: reading a URDF costs time quadratic in its size,
/// because `Reader::line` (wasm-sim/src/model/urdf.rs) calls roxmltree's `text_pos_at`,
/// which scans the document from its start, for every link and joint (perf: 99 % of the
/// time in `roxmltree::tokenizer::Stream::gen_text_pos`). 8000 unused fixed links (a
/// 1 MB scenario) take about 4 s to compile; two arms of a URDF just under the 2 MB limit
/// (17 500 links) took 115 s: a CPU denial of service of the server. Fixed: line
/// starts are found once (binary search per element), the links of the arm's bodies are
/// looked up in a set: well under a second.
///
/// The case: 16 000 unused links (1.8 MB, under the 2 MB URDF limit), about 16 s before
/// the fix (4 s measured at 8000 links, quadratic), 0.06-0.3 s after. Timed in CPU time of the test's own
/// thread, not wall-clock time: on a loaded machine (CI beside other builds, or the
/// fuzzers of this file at nice 19) the wall-clock time was 11 s; CPU time is what the
/// algorithm costs. Two sizes are compared (their ratio tells linear from quadratic on
/// any machine), not one size against an absolute bound.
#[test]
fn reading_a_large_urdf_takes_linear_time() {
    // Linear time gives a CPU-time ratio of about 8 between 16 000 and 2000 extra links
    // (less with the run's fixed cost; 5.5 measured between 16 000 and 4000, where 4 is
    // linear: caches), quadratic time 64 (it was): the bound is near their geometric
    // middle, a ratio, so the machine's speed and load cancel.
    const SIZES: [usize; 2] = [2000, 16_000];
    const MAX_RATIO: f64 = 22.0;
    let mut cpu = [0.0; 2];
    for (k, n) in SIZES.into_iter().enumerate() {
        let doc = panda_pair_with_urdf(panda_with_extra_links("panda_link0", n, false));
        let text = doc.to_string();
        let (cpu0, wall0) = (thread_cpu_seconds(), Instant::now());
        let o = outcome(&text);
        let c = thread_cpu_seconds()
            .zip(cpu0)
            .map(|(b, a)| b - a)
            .expect("Linux's /proc/thread-self/schedstat gives the thread's CPU time");
        eprintln!(
            "a {} byte scenario ({n} extra links) compiled and ran in {c:.3} s of CPU, {:.2} s wall-clock",
            text.len(),
            wall0.elapsed().as_secs_f64()
        );
        assert!(matches!(o, Outcome::Ran(Ok(_))), "{o:?}");
        cpu[k] = c;
    }
    let ratio = cpu[1] / cpu[0].max(1e-6);
    assert!(
        ratio < MAX_RATIO,
        "{} extra links took {ratio:.1} times the CPU time of {} ({:.3} s against {:.3} s)",
        SIZES[1],
        SIZES[0],
        cpu[1],
        cpu[0]
    );
}

/// CPU time of the calling thread [s]: the first field of `/proc/thread-self/schedstat`
/// (time on a CPU, in nanoseconds), else user + system time from `/proc/thread-self/stat`
/// (fields 14 and 15, in clock ticks of 1/100 s, Linux's fixed USER_HZ for /proc).
fn thread_cpu_seconds() -> Option<f64> {
    if let Some(ns) = std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<f64>().ok())
    {
        return Some(ns * 1e-9);
    }
    thread_cpu_ticks()
}

/// CPU time (user + system) of the calling thread, from `/proc/thread-self/stat`.
fn thread_cpu_ticks() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Field 2 (the name) is in parentheses and may hold spaces: count after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // `rest` starts at field 3, so fields 14 and 15 are at 11 and 12.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// Found by `fuzz_generic_mutations` / `fuzz_arm_models`: an error inside an arm's model
/// object (a wrong type, an unknown key) is reported at `/arms/i/model`, not at the field:
/// `ArmModelSpec`'s deserializer buffers the object and re-raises the inner error with
/// `de::Error::custom`, so serde_path_to_error loses the inner path. The message does not
/// say which field either ("invalid type: string \"NaN\", expected f64"). Fixed: the inner
/// deserializer's path travels in the message (`error::INNER_PATH_MARK`) and
/// `error::field_error_from` puts it back into the pointer.
#[test]
fn errors_inside_an_arm_model_name_the_field() {
    let puma: Value =
        serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).expect("puma560.json");
    let mut wrong_type = puma.clone();
    wrong_type["links"][2]["mass"] = json!("x");
    let mut unknown_key = puma;
    unknown_key["joints"][4]["alpah"] = json!(0.0);
    let failures: Vec<String> = [
        (
            "panda_pair",
            json!({"builtin": "panda", "locked_joints": {"panda_finger_joint1": "NaN"}}),
            "/arms/0/model/locked_joints/panda_finger_joint1",
        ),
        ("consistent", wrong_type, "/arms/0/model/links/2/mass"),
        ("consistent", unknown_key, "/arms/0/model/joints/4"),
    ]
    .into_iter()
    .filter_map(|(preset, model, field)| blamed_elsewhere(preset, "/arms/0/model", model, field))
    .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `None` when `(pointer, value)` set in a preset is rejected naming a field under
/// `expected`, without a computed NaN or infinity in the message; else what happened.
fn blamed_elsewhere(preset: &str, pointer: &str, value: Value, expected: &str) -> Option<String> {
    let mut doc = preset_doc(preset);
    assert!(set(&mut doc, pointer, value.clone()), "{pointer}");
    let e = first_error(&doc);
    let right = e.field.starts_with(expected) && !shows_non_finite(&e.problem);
    (!right).then(|| {
        format!(
            "{preset} with {pointer} = {}: expected an error at {expected}, got {e}",
            short(&value)
        )
    })
}

/// Found by all three fuzz tests: finite but huge numbers pass validation, overflow in
/// the compile step (wasm-sim/src/model/compile.rs, `Simulation::new`: the start checks
/// see NaN), and the rejection blames another field with a wrong cause, e.g. a link of
/// 1e308 kg is reported as "moves no mass or no inertia ... pivot NaN; give those links
/// mass" at `/arms/0/model`. Fixed: every number of a scenario and of a URDF is bounded by
/// `coopsim_api::error::MAX_MAGNITUDE` (1e9 in SI units), refused at its own field.
#[test]
fn huge_finite_values_are_refused_at_their_field() {
    let mut heavy: Value =
        serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).expect("puma560.json");
    heavy["links"][3]["mass"] = json!(1e308);
    let huge_axis = json!({
        "urdf": PANDA_URDF.replacen("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"1e308 1e308 0\"/>", 1),
        "tip_link": "panda_hand",
        "locked_joints": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
    });
    let huge_origin = json!({
        "urdf": PANDA_URDF.replacen("xyz=\"0 0 0.333\"", "xyz=\"0 0 1e308\"", 1),
        "tip_link": "panda_hand",
        "locked_joints": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
    });
    let mut long_link: Value =
        serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).expect("puma560.json");
    long_link["joints"][2]["a"] = json!(1e308);
    let failures: Vec<String> = [
        // "the mass matrix of arm 1 is singular ... joint4 moves no mass or no inertia".
        (
            "consistent",
            "/arms/0/model",
            heavy,
            "/arms/0/model/links/3",
        ),
        // "the mass matrix of arm 1 is singular ... pivot NaN" at /arms/0/model.
        (
            "consistent",
            "/arms/0/base/position/2",
            json!(1e300),
            "/arms/0/base",
        ),
        // "... panda_joint1 moves no mass ... pivot NaN" at /arms/0/model.
        (
            "panda_pair",
            "/arms/0/model",
            json!({"builtin": "panda", "locked_joints": {"panda_finger_joint1": 1e308}}),
            "/arms/0/model/locked_joints/panda_finger_joint1",
        ),
        // "/arms/1/q0: ... tool 2 is inf m ... away from where the grasps put it".
        (
            "consistent",
            "/object/grasps/0/position/0",
            json!(1e308),
            "/object/grasps/0",
        ),
        // "/arms/0/q0: the Jacobian of arm 1 is singular at the start".
        (
            "consistent",
            "/arms/0/tool/position/0",
            json!(1e308),
            "/arms/0/tool",
        ),
        // A URDF axis whose norm overflows becomes (0, 0, 0) (`v / v.norm()` in
        // `Reader::joint`): "the mass matrix of arm 1 is singular ... pivot NaN", or by
        // inverse kinematics "/object/pose0: ... ends NaN m and NaN rad away from it".
        (
            "panda_pair",
            "/arms/0/model",
            huge_axis,
            "/arms/0/model/urdf",
        ),
        // A joint origin 1e308 m away (panda_joint1): "... moves no mass ... pivot NaN".
        (
            "panda_pair",
            "/arms/0/model",
            huge_origin,
            "/arms/0/model/urdf",
        ),
        // A DH link length of 1e308 m: "... joint1 moves no mass ... pivot NaN".
        (
            "consistent",
            "/arms/0/model",
            long_link,
            "/arms/0/model/joints/2/a",
        ),
    ]
    .into_iter()
    .filter_map(|(preset, pointer, value, field)| blamed_elsewhere(preset, pointer, value, field))
    .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
