pub struct Preset {
    pub name: &'static str,
    pub scenario: coopsim_api::Scenario,
}
pub fn preset(_n: &str) -> Option<Preset> {
    None
}
