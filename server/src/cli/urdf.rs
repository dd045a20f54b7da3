//! `coopsim urdf`: a URDF's link tree, and the arm one chain of it makes.

use super::{Failure, invalid};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct UrdfArgs {
    /// The URDF file.
    file: PathBuf,
    /// First link of the chain (default: the root link).
    #[arg(long)]
    base: Option<String>,
    /// Last link of the chain.
    #[arg(long)]
    tip: Option<String>,
    /// A joint held fixed, as NAME=VALUE (repeat for several).
    #[arg(long = "lock", value_name = "NAME=VALUE")]
    locked: Vec<String>,
}

/// `coopsim urdf`: the link tree, and the arm of one chain.
pub fn show_urdf(args: UrdfArgs) -> Result<(), Failure> {
    let UrdfArgs {
        file,
        base,
        tip,
        locked,
    } = args;
    use coopsim_sim::model::urdf::{ChainSpec, UrdfRobot};
    let text = std::fs::read_to_string(&file)
        .map_err(|e| invalid(format!("cannot read {}: {e}", file.display())))?;
    let robot = UrdfRobot::parse(&text).map_err(|e| invalid(format!("{}: {e}", file.display())))?;
    println!(
        "robot {:?}: {} links, {} joints",
        robot.name,
        robot.links.len(),
        robot.joints.len()
    );
    let tree = robot.tree();
    fn print_tree(tree: &[(String, Option<String>)], robot: &UrdfRobot, link: &str, depth: usize) {
        let joint = robot.joints.iter().find(|j| j.child == link);
        let how = joint.map_or(String::new(), |j| {
            format!("  <- {} ({})", j.name, j.kind.name())
        });
        println!("{}{link}{how}", "  ".repeat(depth));
        for (child, _) in tree.iter().filter(|(_, p)| p.as_deref() == Some(link)) {
            print_tree(tree, robot, child, depth + 1);
        }
    }
    for root in robot.roots() {
        print_tree(&tree, &robot, root, 0);
    }
    let Some(tip) = tip else {
        println!(
            "(give --tip LINK, and --base LINK if not the root, to see the arm of that chain)"
        );
        return Ok(());
    };
    let mut locked_joints = std::collections::BTreeMap::new();
    for l in &locked {
        let (name, value) = l
            .split_once('=')
            .ok_or_else(|| invalid(format!("--lock {l:?}: expected NAME=VALUE")))?;
        let value: f64 = value
            .trim()
            .parse()
            .map_err(|_| invalid(format!("--lock {l:?}: {value:?} is not a number")))?;
        locked_joints.insert(name.trim().to_string(), value);
    }
    let spec = ChainSpec {
        base_link: base.as_deref(),
        tip_link: &tip,
        locked_joints: &locked_joints,
    };
    let frame = coopsim_sim::dynamics::spatial::Frame::IDENTITY;
    let arm = robot.chain(&spec, frame, frame).map_err(|e| {
        let e = e.at("", "urdf");
        invalid(format!(
            "{}: {}",
            e.field.trim_start_matches('/'),
            e.problem
        ))
    })?;
    let m = &arm.model;
    println!("\narm: {} joints", m.n);
    for j in 0..m.n {
        let limits = m.joints[j]
            .limits
            .map_or("no limits".to_string(), |[lo, hi]| format!("[{lo}, {hi}]"));
        let effort = m.torque_limits.map_or(f64::INFINITY, |t| t[j]);
        println!(
            "  {:>2} {:<24} {:<9} {limits:<24} effort {effort}  damping {}  body mass {:.4} kg ({})",
            j + 1,
            m.joint_names[j],
            m.joints[j].kind.as_str(),
            arm.damping[j],
            m.bodies[j].mass,
            m.body_name(j)
        );
    }
    for w in &arm.warnings {
        println!("warning: {w}");
    }
    Ok(())
}
