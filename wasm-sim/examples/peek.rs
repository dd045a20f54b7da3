fn main() {
    let name = std::env::args().nth(1).unwrap();
    let p = coopsim_sim::presets::preset(&name).expect("preset");
    let sim = coopsim_sim::Simulation::new(&p.scenario).unwrap();
    let r = sim.run(&mut coopsim_sim::NoObserver).unwrap();
    let f = &r.summary.final_state;
    println!(
        "h_int {:?}\nee {:?}\nabs {:?} {} rel {:?} {}\nlyap {}\ndrift {:?}\npred {:?}\nwall {}\nwarn {:?}\nmaxdV {}",
        f.h_int,
        f.ee_errors,
        f.abs_pos_err,
        f.abs_ori_err_angle,
        f.rel_pos_err,
        f.rel_ori_err_angle,
        f.lyapunov,
        r.summary.max_constraint_drift,
        r.summary.prediction,
        r.summary.wall_time_s,
        r.warnings,
        r.summary.max_lyapunov_increase
    );
    println!("energy {:?}", r.summary.energy);
}
