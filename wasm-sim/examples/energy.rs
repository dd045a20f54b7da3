fn main() {
    for (dt, rate, proj) in [
        (0.001, 20.0, false),
        (0.0005, 20.0, false),
        (0.001, 0.0, false),
        (0.001, 20.0, true),
    ] {
        let mut s = coopsim_sim::presets::preset("consistent").unwrap().scenario;
        s.sim.dt = dt;
        s.sim.stabilization = Some(coopsim_api::StabilizationSpec {
            baumgarte_rate: rate,
            projection: proj,
        });
        let r = coopsim_sim::Simulation::new(&s)
            .unwrap()
            .run(&mut coopsim_sim::NoObserver)
            .unwrap();
        let e = &r.summary.energy;
        println!(
            "dt {dt} rate {rate} proj {proj}: V decrease - dissipated = {:e}; balance {:e}; drift {:?}",
            e.lyapunov_initial - r.summary.final_state.lyapunov - e.damping_dissipated,
            e.initial_total + e.actuator_work - e.friction_dissipated - e.final_total,
            r.summary.max_constraint_drift
        );
    }
}
