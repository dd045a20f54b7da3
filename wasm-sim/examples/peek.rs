fn main() {
    let path = std::env::args().nth(1).unwrap();
    let text = std::fs::read_to_string(path).unwrap();
    let r = coopsim_sim::run_json(&text, &mut coopsim_sim::NoObserver).unwrap();
    let f = &r.summary.final_state;
    println!(
        "h_int {:?}\nee {:?}\nq {:?}\nlyap {}\ndrift {:?}\npred {:?}\nwall {}\nwarn {:?}\nmaxdV {}",
        f.h_int,
        f.ee_errors,
        f.q,
        f.lyapunov,
        r.summary.max_constraint_drift,
        r.summary.prediction,
        r.summary.wall_time_s,
        r.warnings,
        r.summary.max_lyapunov_increase
    );
    println!("energy {:?}", r.summary.energy);
}
