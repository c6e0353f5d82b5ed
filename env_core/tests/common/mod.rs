//! Test flow models shared by the filter tests.

use env_core::flow::{FlowModel, FlowSample, ParamSpec, RankineVortex, Vec2};

/// The Rankine vortex behind a type that offers no amplitude kernel
/// ([`FlowModel::amplitude_kernel`] is `None`): the amplitude path then uses the generic
/// shape kernel `g = f(r; Ω with v_max = 1)`.
#[derive(Debug, Clone, Copy)]
pub struct OpaqueRankine;

impl FlowModel for OpaqueRankine {
    fn name(&self) -> &'static str {
        "opaque_rankine"
    }
    fn params(&self) -> &'static [ParamSpec] {
        RankineVortex.params()
    }
    fn velocity(&self, omega: &[f64], r: Vec2) -> Vec2 {
        RankineVortex.velocity(omega, r)
    }
    fn sample(&self, omega: &[f64], r: Vec2) -> FlowSample {
        RankineVortex.sample(omega, r)
    }
    fn max_speed(&self, omega: &[f64]) -> f64 {
        RankineVortex.max_speed(omega)
    }
    fn amplitude_index(&self) -> Option<usize> {
        Some(RankineVortex::V_MAX)
    }
}
