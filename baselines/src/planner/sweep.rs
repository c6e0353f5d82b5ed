//! Candidate evaluation: for every formation `χ = (ρ, R)` of the grid, the planner's closed
//! loop (1) on the estimate `Ω̂` (controller and truth dynamics both on `Ω̂`), perturbed
//! `Ω̂ ± ε_i e_i`, and its empirical observability gramian (21) over the horizon; the
//! candidates are swept in parallel on rayon's pool ([`sweep_formations`], [`sweep_with`]),
//! results collected in candidate order.

use super::config::{Horizon, PlannerConfig, PlannerStart};
use super::plan::CandidateResult;
use env_core::closed_loop::ClosedLoop;
use env_core::env::AgentView;
use env_core::flow::{AnyFlow, FlowModel, Vec2};
use env_core::formation::{FormationControl, state_on_circle};
use env_core::gramian::{ClosedLoopSystem, Gramian, sweep_formations, sweep_with};
use env_core::vehicle::VehicleState;
use env_core::{Error, Result};

/// Checks that the view fits the settings: an estimate in the model's domain, every
/// candidate inside the action bounds, a positive `T_opt` when it is the horizon.
pub(super) fn check_view(cfg: &PlannerConfig, view: &AgentView<'_>) -> Result<()> {
    let model = view.model;
    model.validate(view.estimate).map_err(|e| e.in_field("estimate"))?;
    let [rho_lo, rho_hi] = view.action.rho;
    let [r_lo, r_hi] = view.action.radius;
    for (k, &rho) in cfg.rho.iter().enumerate() {
        if !(rho_lo <= rho && rho <= rho_hi) {
            return Err(Error::config(
                format!("planner.rho[{k}]"),
                rho,
                format!("[{rho_lo}, {rho_hi}] (the action bounds)"),
            ));
        }
    }
    for (k, &r) in cfg.radius.iter().enumerate() {
        if !(r_lo <= r && r <= r_hi) {
            return Err(Error::config(
                format!("planner.radius[{k}]"),
                r,
                format!("[{r_lo}, {r_hi}] (the action bounds)"),
            ));
        }
    }
    if cfg.horizon == Horizon::TOpt && !(view.t_opt.is_finite() && view.t_opt > 0.0) {
        return Err(Error::config("t_opt", view.t_opt, "(0, +inf) (the planner's horizon)"));
    }
    Ok(())
}

/// Every candidate's gramian (21) and score, in [`PlannerConfig::candidates`] order.
/// Candidates sharing a horizon are swept together (all of them, or one group per radius
/// with [`Horizon::Orbits`]); with [`PlannerStart::Current`] every candidate starts from a
/// copy of one template closed loop on the view's states.
pub(super) fn evaluate(cfg: &PlannerConfig, view: &AgentView<'_>) -> Result<Vec<CandidateResult>> {
    let mut gcfg = view.gramian;
    if let Some(e) = cfg.eps_fraction {
        gcfg.eps_fraction = e;
    }

    // Groups of candidates sharing a horizon: all of them, or one group per radius.
    let groups: Vec<Vec<(f64, f64)>> = if cfg.horizon.uniform() {
        vec![cfg.candidates()]
    } else {
        cfg.radius.iter().map(|&r| cfg.rho.iter().map(|&p| (p, r)).collect()).collect()
    };
    let template = match &cfg.start {
        PlannerStart::Current => {
            let (rho, radius) = (cfg.rho[0], cfg.radius[0]);
            Some(nominal_system(view, view.states.to_vec(), rho, radius)?)
        }
        PlannerStart::OnCircle { .. } => None,
    };
    let mut candidates = Vec::with_capacity(cfg.rho.len() * cfg.radius.len());
    for group in &groups {
        let mut g = gcfg;
        g.horizon = cfg.horizon.for_radius(view.t_opt, group[0].1);
        let results: Vec<Result<Gramian>> = match (&cfg.start, &template) {
            (PlannerStart::Current, Some(system)) => sweep_formations(system, group, &g),
            (PlannerStart::OnCircle { angles }, _) => {
                sweep_with(group, |&(rho, radius)| on_circle_system(view, angles, rho, radius), &g)
            }
            (PlannerStart::Current, None) => unreachable!("the template is built for `current`"),
        };
        for (&(rho, radius), r) in group.iter().zip(results) {
            let gram =
                r.map_err(|e| e.in_field(&format!("planner.candidate(rho={rho}, radius={radius})")))?;
            let score = cfg.metric.score(&gram.metrics);
            candidates.push(CandidateResult {
                rho,
                radius,
                horizon: gram.horizon,
                metrics: gram.metrics,
                score,
            });
        }
    }
    Ok(candidates)
}

/// The planner's nominal closed loop: vehicles from `states`, controller and truth dynamics
/// on the estimate, formation `(rho, radius)`; as a gramian system about the estimate.
fn nominal_system(
    view: &AgentView<'_>,
    states: Vec<VehicleState>,
    rho: f64,
    radius: f64,
) -> Result<ClosedLoopSystem<AnyFlow>> {
    let n = states.len();
    // The controller settings first, so their errors name the view's field (`control.informed`);
    // `ρ` and `R` are checked by the settings and the action bounds.
    view.control.validate(n).map_err(|e| e.in_field("control"))?;
    let control = FormationControl::new(&view.control.formation(rho, radius), n)?;
    // `ClosedLoop::new` requires a moderate truth; the gramian system replaces it by the
    // estimate at once (`from_loop` checks only the model's domain), so an estimate at the
    // edge of the prior (v̂_max = 1) can be planned on. The stand-in is never simulated.
    let stand_in = moderate_stand_in(&view.model, view.estimate)?;
    let sim = ClosedLoop::new(view.model, stand_in, view.estimate.to_vec(), control, view.dynamics, states)?;
    ClosedLoopSystem::from_loop(&sim, view.estimate, view.gramian.control)
}

/// The estimate when it is a moderate flow; otherwise the estimate with its amplitude
/// parameter set to zero (a still flow), when the model has one.
fn moderate_stand_in(model: &AnyFlow, estimate: &[f64]) -> Result<Vec<f64>> {
    let err = match model.check_moderate(estimate) {
        Ok(()) => return Ok(estimate.to_vec()),
        Err(e) => e,
    };
    if let Some(a) = model.amplitude_index() {
        let mut still = estimate.to_vec();
        still[a] = 0.0;
        if model.validate(&still).is_ok() && model.check_moderate(&still).is_ok() {
            return Ok(still);
        }
    }
    Err(err.in_field("estimate"))
}

/// The Fig. 3 / Fig. 5 system of one candidate: vehicles on the circle of centre `(0, ρ)`
/// at `angles`, heading tangent in the estimated flow ([`state_on_circle`]).
fn on_circle_system(
    view: &AgentView<'_>,
    angles: &[f64],
    rho: f64,
    radius: f64,
) -> Result<ClosedLoopSystem<AnyFlow>> {
    let omega0 = view.control.direction.sign() / radius;
    let centre = Vec2::new(0.0, rho);
    let states: Vec<VehicleState> =
        angles.iter().map(|&a| state_on_circle(&view.model, view.estimate, centre, omega0, a)).collect();
    nominal_system(view, states, rho, radius)
}
