//! The empirical observability gramian, eq. (21), and the observability metrics of
//! eqs. (19)-(20).
//!
//! The "state" being observed is a parameter vector `Ω ∈ ℝᴹ` (for the flow: constant
//! dynamics `Ω̇ = 0`). Each parameter is displaced by `±ε_i` in turn, the system is simulated
//! from the same initial condition under every displaced parameter vector, and the products
//! of the output differences are integrated over the horizon:
//!
//! ```text
//! Eq. (21):  W(i, j) = 1 / (4 ε_i ε_j) ∫₀ᵀ [α⁺ⁱ(τ) − α⁻ⁱ(τ)]ᵀ [α⁺ʲ(τ) − α⁻ʲ(τ)] dτ,
//!            α^{±i} = h(z, u; Ω ± ε_i e_i).
//! ```
//!
//! # What is simulated
//! Any [`PerturbedSystem`]: a factory of runs ([`SystemRun`]) built from a parameter vector,
//! stepped on a fixed grid `dt`, each giving an output vector per grid point. The crate
//! implements it for the closed loop (1) of `N` vehicles ([`ClosedLoopSystem`]): the
//! vehicles start from given states; in the run for `Ω^{±i}` the truth dynamics and the
//! outputs (the flow at every vehicle, eq. 22, `2N` numbers) use `Ω^{±i}`, while the
//! controller keeps the unperturbed estimate `Ω̂` ([`ControlFlow::Estimate`], the default:
//! that is what eq. (1) says, PAPER_NOTES.md) or uses the perturbed field too
//! ([`ControlFlow::Perturbed`]).
//!
//! # Discretisation
//! All `2M` perturbed runs (plus the unperturbed one when needed) are stepped in lockstep
//! and the products are accumulated on the fly: no trajectory is stored and no step
//! allocates. The integral is the trapezoidal rule on the `dt` grid over
//! `n = max(1, round(T / dt))` steps, i.e. over `[0, n dt]`: the outputs at `t = 0` and
//! `t = n dt` count with weight `dt / 2`, the others with `dt`. When `T` is not a multiple of
//! `dt` (e.g. one orbit `T = 2πR`), the horizon actually integrated, `n dt`, differs from
//! `T` by at most `dt / 2`; it is reported as [`Gramian::horizon`].
//!
//! # Perturbation sizes
//! `ε_i = max(eps_fraction · |Ω_i|, eps_floor)` ([`GramianConfig`]): a fixed fraction of the
//! nominal value (20 % in the paper: `ε_1 = 6` for `r_max = 30`), with an absolute floor so
//! that a parameter at zero is still perturbed. When one side `Ω_i ∓ ε_i` leaves the
//! system's domain (e.g. `μ = 0` minus the floor, or `r_max` minus a fraction ≥ 1), that
//! parameter uses the one-sided difference with the unperturbed run instead (see
//! [`Sides`]); when both sides leave it, the gramian is an error naming the parameter.
//!
//! # Centring
//! Write the scaled sensitivities `d_i = (α⁺ⁱ − α⁻ⁱ) / (2 ε_i)`; eq. (21) is
//! `W(i, j) = ∫ d_iᵀ d_j dτ` ([`Centring::Central`], the default). The nominal-centred variant
//! of the Empirical Gramian Framework (emgr) ([`Centring::Nominal`]) subtracts the
//! unperturbed output `α⁰` instead and averages the `+` and `−` perturbation scales:
//!
//! ```text
//! W(i, j) = 1 / (2 ε_i ε_j) ∫ [(α⁺ⁱ − α⁰)ᵀ (α⁺ʲ − α⁰) + (α⁻ⁱ − α⁰)ᵀ (α⁻ʲ − α⁰)] dτ.
//! ```
//!
//! Both equal `∫ Sᵀ S` (`S = ∂α/∂Ω`, the sensitivity) when the outputs respond linearly to the
//! perturbations, and so equal the linear observability gramian `∫ e^{Aᵀt} CᵀC e^{At} dt`
//! for `ẋ = A x, y = C x` (the parameters being the initial state). They differ where the
//! response is nonlinear in `ε`. With `α^{±i} − α⁰ = ±ε S_i + ε²/2 S₂ᵢ ± ε³/6 S₃ᵢ + …`,
//! eq. (21) cancels the even orders, `d_i = S_i + ε²/6 S₃ᵢ + …`, while the nominal-centred
//! form keeps them as a positive term `ε²/4 S₂ᵢᵀ S₂ⱼ`. Along a direction `v` with `S v = 0`
//! (sensitivities collinear, as for formations outside `r_max`, DESIGN.md) eq. (21) thus
//! gives `vᵀ W v = O(ε⁴)` and the nominal-centred form `O(ε²)`: orders of magnitude apart.
//!
//! # Metrics
//! [`GramianMetrics`]: singular values of the symmetric positive semi-definite `W` (its
//! eigenvalues, negative round-off clamped to 0), `σ_min`, `σ_max`, the unobservability
//! index `ξ = 1/σ_min` (19), the condition number `λ = σ_max/σ_min` (20), the trace and the
//! determinant. A gramian with `σ_min ≤ 1e-12 σ_max` ([`SINGULAR_RTOL`]) is singular: `ξ`
//! and `λ` are `+∞`. That is a real answer (a parameter the formation cannot see, such as
//! `μ` for a formation inside `r_max`), not an error; optimisers skip it.

use crate::closed_loop::{ClosedLoop, DynamicsConfig};
use crate::config::Validate;
use crate::error::{Error, Result};
use crate::flow::{FlowModel, Vec2};
use crate::formation::{FormationConfig, FormationControl, check_range, state_on_circle};
use crate::vehicle::VehicleState;
use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Relative threshold below which the smallest singular value counts as zero:
/// `σ_min ≤ SINGULAR_RTOL · σ_max` makes the gramian singular (`ξ = λ = +∞`).
///
/// `1e-12` is far above the round-off of a symmetric eigen-solve (~`1e-16 σ_max`); in
/// singular-value terms of the sensitivities (`W = SᵀS`) it is a condition number of `10⁶`.
/// Measured in the Fig. 3 setting (one vehicle, `Ω = (30, 0.7, 0.6)`, `R = 10`): inside
/// `r_max` the ratio is exactly 0; a circle entirely outside `r_max` is rank-deficient to
/// first order (`r_max` and `v_max` enter the outer flow only through `v_max r_max^μ`) and
/// its `σ_min` is the `O(ε⁴)` nonlinear residual of eq. (21): for `ρ = 50 … 80`,
/// `σ_min / σ_max ≈ 4e-9 … 4e-10` at `ε = 20 %` (finite `ξ`), `3e-14 … 2e-15` at `ε = 1 %`
/// (reported singular).
pub const SINGULAR_RTOL: f64 = 1e-12;

/// How the output differences of eq. (21) are formed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Centring {
    /// Eq. (21): central differences `α⁺ⁱ − α⁻ⁱ`, normalised by `1 / (4 ε_i ε_j)`
    /// (default: the paper's definition; needs `2M` runs, no unperturbed one).
    #[default]
    Central,
    /// The Empirical Gramian Framework's nominal-centred form: `α^{±i} − α⁰`, products
    /// averaged over the two signs, normalised by `1 / (2 ε_i ε_j)` in total (module docs;
    /// needs `2M + 1` runs).
    Nominal,
}

/// Which flow the controller uses in a perturbed closed-loop run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ControlFlow {
    /// The unperturbed estimate `Ω̂` in every run (default: eq. (1), the controller sees
    /// only the estimate; PAPER_NOTES.md).
    #[default]
    Estimate,
    /// The perturbed field `Ω^{±i}` of each run (the controller "knows" the perturbed flow).
    Perturbed,
}

/// Settings of the empirical gramian (21).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GramianConfig {
    /// Integration horizon `T` (time; default 50 s, the paper's `T_opt` of Section IV).
    /// Integrated over `round(T / dt)` steps of the system's `dt` (at least one; module
    /// docs). Must be finite and > 0.
    pub horizon: f64,
    /// Perturbation size as a fraction of the nominal value, `ε_i = eps_fraction · |Ω_i|`
    /// (dimensionless; default 0.2, the paper's 20 %, Section II-B). Must be finite and > 0.
    pub eps_fraction: f64,
    /// Smallest perturbation, `ε_i ≥ eps_floor` (in each parameter's own unit; default
    /// 1e-3): keeps a parameter at (or near) zero perturbed, e.g. `μ = 0` at the edge of the
    /// prior box. Binds only where `|Ω_i| < eps_floor / eps_fraction` (5e-3 by default).
    /// Must be finite and > 0.
    pub eps_floor: f64,
    /// Differences of eq. (21) (default `central`) or the emgr nominal-centred form
    /// (`nominal`).
    pub centring: Centring,
    /// Flow used by the controller in the perturbed closed-loop runs (default `estimate`).
    /// A property of the simulated system: [`ClosedLoopSystem::from_loop`] and
    /// [`ClosedLoopSystem::on_circle`] take it; [`empirical_gramian`] itself ignores it.
    pub control: ControlFlow,
}

impl Default for GramianConfig {
    fn default() -> Self {
        Self {
            horizon: 50.0,
            eps_fraction: 0.2,
            eps_floor: 1e-3,
            centring: Centring::Central,
            control: ControlFlow::Estimate,
        }
    }
}

impl Validate for GramianConfig {
    fn validate(&self) -> Result<()> {
        check_range("horizon", self.horizon, 0.0, true, "(0, +inf)")?;
        if !(self.eps_fraction > 0.0 && self.eps_fraction <= 10.0) {
            // A perturbation of more than 10 |Ω_i| is no longer a sensitivity (and a huge one
            // overflows ε); 10 is far above the paper's 0.2.
            return Err(Error::config("eps_fraction", self.eps_fraction, "(0, 10]"));
        }
        check_range("eps_floor", self.eps_floor, 0.0, true, "(0, +inf)")?;
        Ok(())
    }
}

/// One simulation of a [`PerturbedSystem`] under one parameter vector.
pub trait SystemRun {
    /// Writes the current output `α(t)` into `out` (length
    /// [`PerturbedSystem::output_dim`]). Must not allocate. `&mut`: a run may keep what it
    /// computed for its next step (the closed loop reuses the flow at its vehicles).
    fn output_into(&mut self, out: &mut [f64]);
    /// Advances the run by one step `dt`. Must not allocate.
    fn step(&mut self);

    /// The outputs of every run of `runs` at `t = 0, 1, …, steps` (`(steps + 1) × p`,
    /// time-major, one vector per run, in order): by default each run on its own,
    /// `output_into` then `step` as [`empirical_gramian`]'s lockstep pass calls them. An
    /// implementation may simulate several runs together (the closed loop steps up to eight
    /// in SIMD lanes) when the bits are those of the default.
    fn trajectories(runs: Vec<Self>, steps: usize, p: usize) -> Vec<Vec<f64>>
    where
        Self: Sized,
    {
        runs.into_iter().map(|run| trajectory(run, steps, p)).collect()
    }
}

/// A system whose output trajectory depends on a parameter vector `p ∈ ℝᴹ`, simulated on a
/// fixed time grid: what eq. (21) perturbs.
///
/// Every run starts from the same initial condition (fixed by the system); only `p` varies.
pub trait PerturbedSystem {
    /// One simulation.
    type Run: SystemRun;

    /// The nominal parameters `Ω` about which the gramian is taken (`M` values).
    fn nominal(&self) -> &[f64];

    /// Length of the output vector `α`.
    fn output_dim(&self) -> usize;

    /// Time step of the grid (time units, > 0).
    fn dt(&self) -> f64;

    /// Whether the system can be simulated under `params` (default: every entry finite).
    /// A perturbation outside the domain switches that parameter to a one-sided difference.
    fn admissible(&self, params: &[f64]) -> bool {
        params.iter().all(|p| p.is_finite())
    }

    /// Name of parameter `i`, for error messages (default `param[i]`).
    fn param_name(&self, i: usize) -> String {
        format!("param[{i}]")
    }

    /// Starts a run under `params` (an admissible vector of `M` values) at `t = 0`.
    fn start(&self, params: &[f64]) -> Result<Self::Run>;
}

/// Which perturbation runs a parameter uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sides {
    /// `Ω ± ε_i e_i`: both sides admissible (the normal case).
    Both,
    /// Only `Ω + ε_i e_i` is admissible: the minus difference is mirrored,
    /// `α⁻ⁱ − α⁰ := −(α⁺ⁱ − α⁰)`, i.e. a forward difference `(α⁺ⁱ − α⁰) / ε_i`.
    PlusOnly,
    /// Only `Ω − ε_i e_i` is admissible: a backward difference `(α⁰ − α⁻ⁱ) / ε_i`.
    MinusOnly,
}

/// Observability metrics of a gramian, eqs. (19)-(20) and Section II-B.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GramianMetrics {
    /// Smallest singular value `σ_min` (≥ 0; output² · time / parameter² units).
    pub sigma_min: f64,
    /// Largest singular value `σ_max` (≥ 0).
    pub sigma_max: f64,
    /// Eq. (19): unobservability index `ξ = 1 / σ_min`; `+∞` when singular.
    pub xi: f64,
    /// Eq. (20): estimation condition number `λ = σ_max / σ_min`; `+∞` when singular.
    pub condition: f64,
    /// Trace of `W` (sum of the singular values).
    pub trace: f64,
    /// Determinant of `W`: the product of the (clamped) singular values.
    pub det: f64,
    /// Whether `σ_min ≤ SINGULAR_RTOL · σ_max` (some parameter direction is unobservable).
    pub singular: bool,
}

impl GramianMetrics {
    /// Metrics of a symmetric positive semi-definite matrix `w`. Its singular values are its
    /// eigenvalues (nalgebra's `SymmetricEigen` of the symmetrised `w`), with negative
    /// round-off clamped to 0. Errors for a non-square, empty or non-finite matrix.
    pub fn from_matrix(w: &DMatrix<f64>) -> Result<Self> {
        if w.nrows() != w.ncols() || w.nrows() == 0 {
            return Err(Error::config(
                "gramian",
                format!("{} x {} matrix", w.nrows(), w.ncols()),
                "a non-empty square matrix",
            ));
        }
        if !w.iter().all(|x| x.is_finite()) {
            return Err(Error::config(
                "gramian",
                "non-finite entries",
                "finite outputs over the whole horizon (did a run diverge?)",
            ));
        }
        let sym = (w + w.transpose()) * 0.5;
        let values = SymmetricEigen::new(sym).eigenvalues;
        let (mut lo, mut hi, mut det) = (f64::INFINITY, 0.0_f64, 1.0);
        for &v in values.iter() {
            let s = v.max(0.0);
            lo = lo.min(s);
            hi = hi.max(s);
            det *= s;
        }
        let singular = lo <= SINGULAR_RTOL * hi;
        let (xi, condition) = if singular { (f64::INFINITY, f64::INFINITY) } else { (1.0 / lo, hi / lo) };
        Ok(Self { sigma_min: lo, sigma_max: hi, xi, condition, trace: w.trace(), det, singular })
    }
}

/// An empirical observability gramian and how it was obtained.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gramian {
    /// The `M × M` gramian `W` (symmetric, positive semi-definite).
    pub w: DMatrix<f64>,
    /// Perturbation sizes `ε_i` used (parameter units).
    pub eps: Vec<f64>,
    /// Which sides each parameter used.
    pub sides: Vec<Sides>,
    /// Number of integration steps `n = max(1, round(T / dt))`.
    pub steps: usize,
    /// Horizon actually integrated, `n dt` (time units).
    pub horizon: f64,
    /// Number of simulations run (`2M`, or `2M + 1` with the unperturbed one).
    pub runs: usize,
    /// Metrics of `w`.
    pub metrics: GramianMetrics,
}

/// Index of each parameter's runs in the lockstep bundle.
#[derive(Clone, Copy)]
struct Slots {
    plus: Option<usize>,
    minus: Option<usize>,
}

/// Eq. (21) (or the nominal-centred variant, per `cfg.centring`) of `system` about its
/// nominal parameters, over `cfg.horizon` (module docs).
///
/// All runs share one pass: they are stepped in lockstep and the products accumulated on the
/// fly (memory `O(runs · output_dim + M²)`, nothing allocated per step).
/// `cfg.control` is a property of closed-loop systems and is not read here.
pub fn empirical_gramian<S: PerturbedSystem>(system: &S, cfg: &GramianConfig) -> Result<Gramian> {
    let (plan, runs) = prepare(system, cfg)?;
    if plan.n_runs * (plan.steps + 1) * plan.p > SPLIT_MAX_VALUES {
        return lockstep(plan, runs);
    }
    // Stored trajectories let the runs be simulated together (SIMD lanes); the same bits.
    let trajectories = SystemRun::trajectories(runs, plan.steps, plan.p);
    from_trajectories(plan, &trajectories)
}

/// Eq. (21) with every run stepped in lockstep, the products accumulated on the fly.
fn lockstep<R: SystemRun>(plan: Plan, mut runs: Vec<R>) -> Result<Gramian> {
    let mut acc = Accumulator::new(&plan);
    let mut y = vec![0.0; plan.n_runs * plan.p];
    for t in 0..=plan.steps {
        if t > 0 {
            runs.iter_mut().for_each(SystemRun::step);
        }
        for (run, out) in runs.iter_mut().zip(y.chunks_exact_mut(plan.p)) {
            run.output_into(out);
        }
        acc.add(&plan, t, &y);
    }
    acc.finish(plan)
}

/// What eq. (21) needs besides the runs: sizes, perturbations and which run is which.
struct Plan {
    m: usize,
    p: usize,
    dt: f64,
    steps: usize,
    centring: Centring,
    eps: Vec<f64>,
    sides: Vec<Sides>,
    slots: Vec<Slots>,
    nominal_slot: Option<usize>,
    n_runs: usize,
}

/// Checks `cfg` and `system`, chooses the perturbations and starts every run (in the order
/// `+ε₀, −ε₀, +ε₁, …`, then the unperturbed one when needed), as [`empirical_gramian`].
fn prepare<S: PerturbedSystem>(system: &S, cfg: &GramianConfig) -> Result<(Plan, Vec<S::Run>)> {
    cfg.validate().map_err(|e| e.in_field("gramian"))?;
    let dt = system.dt();
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::config("dt", dt, "(0, +inf)"));
    }
    let ratio = (cfg.horizon / dt).round();
    if ratio > 1e9 {
        return Err(Error::config("gramian.horizon", cfg.horizon, format!("at most 1e9 steps of dt = {dt}")));
    }
    let steps = (ratio as usize).max(1);
    let nominal = system.nominal().to_vec();
    let m = nominal.len();
    if m == 0 {
        return Err(Error::config("omega", "0 parameters", "at least one parameter"));
    }
    if !system.admissible(&nominal) {
        return Err(Error::config("omega", format!("{nominal:?}"), "inside the system's domain"));
    }
    let p = system.output_dim();
    if p == 0 {
        return Err(Error::config("outputs", "0 outputs", "at least one output"));
    }

    // Perturbation sizes, sides and runs.
    let mut eps = Vec::with_capacity(m);
    let mut sides = Vec::with_capacity(m);
    let mut slots = Vec::with_capacity(m);
    let mut runs: Vec<S::Run> = Vec::with_capacity(2 * m + 1);
    let mut params = nominal.clone();
    for i in 0..m {
        let e = (cfg.eps_fraction * nominal[i].abs()).max(cfg.eps_floor);
        let mut side_run = |value: f64| -> Result<Option<usize>> {
            params[i] = value;
            let ok = value.is_finite() && system.admissible(&params);
            let slot = if ok {
                runs.push(system.start(&params)?);
                Some(runs.len() - 1)
            } else {
                None
            };
            params[i] = nominal[i];
            Ok(slot)
        };
        let plus = side_run(nominal[i] + e)?;
        let minus = side_run(nominal[i] - e)?;
        let side = match (plus, minus) {
            (Some(_), Some(_)) => Sides::Both,
            (Some(_), None) => Sides::PlusOnly,
            (None, Some(_)) => Sides::MinusOnly,
            (None, None) => {
                return Err(Error::config(
                    system.param_name(i),
                    nominal[i],
                    format!(
                        "a value whose perturbation by ±{e} stays inside the domain on at least one side"
                    ),
                ));
            }
        };
        eps.push(e);
        sides.push(side);
        slots.push(Slots { plus, minus });
    }
    let need_nominal = cfg.centring == Centring::Nominal || sides.iter().any(|s| *s != Sides::Both);
    let nominal_slot = if need_nominal {
        runs.push(system.start(&nominal)?);
        Some(runs.len() - 1)
    } else {
        None
    };
    let plan =
        Plan { m, p, dt, steps, centring: cfg.centring, eps, sides, slots, nominal_slot, n_runs: runs.len() };
    Ok((plan, runs))
}

/// The running sums of eq. (21) over the time grid: the scaled differences of the outputs
/// at one grid point and the upper triangle of `W`. Fed the outputs of every run at
/// `t = 0, 1, …, steps` in that order ([`Accumulator::add`]), whether the runs were stepped
/// in lockstep or one by one: the same operations in the same order, so the same bits.
struct Accumulator {
    d: Vec<f64>,
    acc: Vec<f64>,
    layers: usize,
}

impl Accumulator {
    fn new(plan: &Plan) -> Self {
        let layers = match plan.centring {
            Centring::Central => 1,
            Centring::Nominal => 2,
        };
        Self { d: vec![0.0; layers * plan.m * plan.p], acc: vec![0.0; plan.m * plan.m], layers }
    }

    /// Adds grid point `t` with `y` the outputs of every run (`n_runs × p`, run-major).
    fn add(&mut self, plan: &Plan, t: usize, y: &[f64]) {
        let (m, p, steps, dt) = (plan.m, plan.p, plan.steps, plan.dt);
        let (eps, slots, nominal_slot) = (&plan.eps, &plan.slots, plan.nominal_slot);
        let Self { d, acc, layers } = self;
        let layers = *layers;
        // The nominal-centred form averages its two layers.
        let layer_weight = 1.0 / layers as f64;
        let row = |slot: usize| &y[slot * p..(slot + 1) * p];
        for i in 0..m {
            let (e, s) = (eps[i], slots[i]);
            match plan.centring {
                Centring::Central => {
                    let di = &mut d[i * p..(i + 1) * p];
                    match (s.plus, s.minus, nominal_slot) {
                        (Some(a), Some(b), _) => diff_into(di, row(a), row(b), 0.5 / e),
                        (Some(a), None, Some(z)) => diff_into(di, row(a), row(z), 1.0 / e),
                        (None, Some(b), Some(z)) => diff_into(di, row(z), row(b), 1.0 / e),
                        _ => unreachable!("one-sided parameters always have the nominal run"),
                    }
                }
                Centring::Nominal => {
                    let z = row(nominal_slot.expect("nominal centring runs the nominal"));
                    let (lp, lm) = d.split_at_mut(m * p);
                    let (dp, dm) = (&mut lp[i * p..(i + 1) * p], &mut lm[i * p..(i + 1) * p]);
                    // e⁺ = (α⁺ − α⁰)/ε, e⁻ = (α⁰ − α⁻)/ε; a missing side mirrors the other.
                    match (s.plus, s.minus) {
                        (Some(a), Some(b)) => {
                            diff_into(dp, row(a), z, 1.0 / e);
                            diff_into(dm, z, row(b), 1.0 / e);
                        }
                        (Some(a), None) => {
                            diff_into(dp, row(a), z, 1.0 / e);
                            dm.copy_from_slice(dp);
                        }
                        (None, Some(b)) => {
                            diff_into(dm, z, row(b), 1.0 / e);
                            dp.copy_from_slice(dm);
                        }
                        (None, None) => unreachable!("rejected above"),
                    }
                }
            }
        }
        let w = if t == 0 || t == steps { 0.5 * dt } else { dt } * layer_weight;
        if layers == 1 && m == 3 {
            products3(d, acc, p, w);
        } else {
            products(d, acc, m, p, layers, w);
        }
    }

    /// `W` from the sums, and its metrics.
    fn finish(self, plan: Plan) -> Result<Gramian> {
        let (m, acc) = (plan.m, &self.acc);
        let w = DMatrix::from_fn(m, m, |i, j| if i <= j { acc[i * m + j] } else { acc[j * m + i] });
        let metrics = GramianMetrics::from_matrix(&w)?;
        let (steps, dt) = (plan.steps, plan.dt);
        Ok(Gramian {
            w,
            eps: plan.eps,
            sides: plan.sides,
            steps,
            horizon: steps as f64 * dt,
            runs: plan.n_runs,
            metrics,
        })
    }
}

/// `out = scale · (a − b)`.
#[inline]
fn diff_into(out: &mut [f64], a: &[f64], b: &[f64], scale: f64) {
    for ((o, x), z) in out.iter_mut().zip(a).zip(b) {
        *o = scale * (x - z);
    }
}

/// `acc[i m + j] += w dᵢ·dⱼ` for `i ≤ j` over each of the `layers` of `d` (`m` rows of `p`).
fn products(d: &[f64], acc: &mut [f64], m: usize, p: usize, layers: usize, w: f64) {
    for layer in d.chunks_exact(m * p).take(layers) {
        for i in 0..m {
            let di = &layer[i * p..(i + 1) * p];
            for j in i..m {
                let dj = &layer[j * p..(j + 1) * p];
                acc[i * m + j] += w * dot(di, dj);
            }
        }
    }
}

/// [`products`] for one layer of three parameters (the flow's), bit for bit: the six
/// products at once, each the sum [`dot`] forms (from −0.0, `k` ascending), as six
/// independent chains instead of one sum after another (callgrind: ~1 000 instructions per
/// grid point with [`products`], a fifth of them loop bookkeeping; the planner's sweep
/// −1.4 %).
fn products3(d: &[f64], acc: &mut [f64], p: usize, w: f64) {
    let (d0, d1, d2) = (&d[..p], &d[p..2 * p], &d[2 * p..3 * p]);
    let mut s = [-0.0f64; 6];
    for ((x, y), z) in d0.iter().zip(d1).zip(d2) {
        s[0] += x * x;
        s[1] += x * y;
        s[2] += x * z;
        s[3] += y * y;
        s[4] += y * z;
        s[5] += z * z;
    }
    for (k, (i, j)) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)].into_iter().enumerate() {
        acc[i * 3 + j] += w * s[k];
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl<F: FlowModel + Clone> SystemRun for ClosedLoop<F> {
    /// Eq. (22): the true flow at every vehicle, `2N` numbers.
    fn output_into(&mut self, out: &mut [f64]) {
        self.measure_true_flow(out);
    }
    fn step(&mut self) {
        ClosedLoop::step(self);
    }
    /// Up to eight runs at a time in SIMD lanes where they can share them (a lane flow such
    /// as the Rankine vortex, the same fleet and controller settings: the gramian's runs),
    /// bit for bit the runs stepped alone; the others one by one.
    ///
    /// The runs whose truth shares the estimate's `r_max` and `μ` (the `v_max ± ε` runs of
    /// eq. (21)) are grouped apart from the others: their lanes evaluate one flow profile
    /// where the others evaluate two (`RankineVortex::pair_lanes`). Each run's bits do not
    /// depend on its group.
    fn trajectories(runs: Vec<Self>, steps: usize, p: usize) -> Vec<Vec<f64>> {
        use crate::closed_loop::lanes::{LANES, shares_profile};
        let n = runs.len();
        let (shared, other): (Vec<_>, Vec<_>) =
            runs.into_iter().enumerate().partition(|(_, r)| shares_profile(r));
        let mut out: Vec<Vec<f64>> = vec![Vec::new(); n];
        for part in [shared, other] {
            let (index, part): (Vec<usize>, Vec<Self>) = part.into_iter().unzip();
            for (group, index) in part.chunks(LANES).zip(index.chunks(LANES)) {
                let t = match crate::closed_loop::lanes::trajectories(group, steps) {
                    Some(t) if p == 2 * group[0].n_vehicles() => t,
                    _ => group.iter().map(|run| trajectory(run.clone(), steps, p)).collect(),
                };
                for (&i, t) in index.iter().zip(t) {
                    out[i] = t;
                }
            }
        }
        out
    }
}

/// The closed loop (1) of `N` vehicles as a [`PerturbedSystem`] of the flow parameters.
///
/// Every run is a copy of one template loop (the vehicles' initial states, the estimate
/// `Ω̂`, the formation controller and the integration settings) whose true parameters are
/// replaced by the perturbed `Ω^{±i}`, and, with [`ControlFlow::Perturbed`], its estimate
/// too. Outputs are eq. (22), the true flow at every vehicle (`2N` numbers).
#[derive(Clone, Debug)]
pub struct ClosedLoopSystem<F: FlowModel + Clone> {
    template: ClosedLoop<F>,
    control: ControlFlow,
}

impl<F: FlowModel + Clone> ClosedLoopSystem<F> {
    /// The closed loop `sim` from its current states, with the gramian taken about `nominal`
    /// (the truth dynamics of every run are centred there).
    ///
    /// The planner of Table 1 passes the estimate (`sim.estimate()`: it must not use the
    /// truth); a reward that scores the segment against the truth passes `sim.truth()`. The
    /// controller uses `sim.estimate()` (or, with [`ControlFlow::Perturbed`], each run's
    /// perturbed parameters).
    pub fn from_loop(sim: &ClosedLoop<F>, nominal: &[f64], control: ControlFlow) -> Result<Self> {
        let mut template = sim.clone();
        template.set_truth(nominal).map_err(|e| e.in_field("gramian"))?;
        template.reset_states(sim.states(), 0.0)?;
        Ok(Self { template, control })
    }

    /// The paper's Fig. 3 / Fig. 5 setting: vehicles started *on* the target circle (no
    /// transient), in the flow `omega`, with the estimate equal to the truth.
    ///
    /// The circle has radius `formation.radius`, turning direction
    /// `formation.control.direction`, and centre `(0, formation.rho)` (the paper constrains
    /// centres to the y-axis: the Rankine vortex is azimuthally symmetric). Vehicle `k` starts at polar angle
    /// `angles[k]` about the centre (rad; `−π/2` is the point nearest the vortex centre),
    /// its heading making its inertial velocity tangent to the circle
    /// ([`state_on_circle`]).
    pub fn on_circle(
        model: F,
        omega: &[f64],
        formation: &FormationConfig,
        dynamics: DynamicsConfig,
        angles: &[f64],
        control: ControlFlow,
    ) -> Result<Self> {
        let n = angles.len();
        let ctl = FormationControl::new(formation, n)?;
        model.validate(omega).map_err(|e| e.in_field("flow"))?;
        let centre = Vec2::new(0.0, formation.rho);
        let states: Vec<VehicleState> =
            angles.iter().map(|&a| state_on_circle(&model, omega, centre, ctl.omega0, a)).collect();
        let sim = ClosedLoop::new(model, omega.to_vec(), omega.to_vec(), ctl, dynamics, states)?;
        Ok(Self { template: sim, control })
    }

    /// The template loop (initial states, estimate, controller, settings).
    pub fn template(&self) -> &ClosedLoop<F> {
        &self.template
    }

    /// Flow used by the controller in the perturbed runs.
    pub fn control_flow(&self) -> ControlFlow {
        self.control
    }

    /// Changes the candidate formation `χ = (ρ, R)` (keeping the turning direction).
    /// `ρ` must be finite and ≥ 0, `R` finite and > 0 (length).
    pub fn set_formation(&mut self, rho: f64, radius: f64) -> Result<()> {
        check_range("rho", rho, 0.0, false, "[0, +inf)")?;
        check_range("radius", radius, 0.0, true, "(0, +inf)")?;
        self.template.control_mut().set_formation(rho, radius);
        Ok(())
    }

    /// Changes the candidate's turning direction (the sign of `ω₀`), keeping `χ`.
    pub fn set_direction(&mut self, direction: crate::formation::TurnDirection) {
        self.template.control_mut().set_direction(direction);
    }

    /// Replaces the estimate `Ω̂` the controller uses in every run (e.g. the truth, for a
    /// gramian of a known flow).
    pub fn set_estimate(&mut self, estimate: &[f64]) -> Result<()> {
        self.template.set_estimate(estimate)
    }

    /// Replaces the initial states (one per vehicle).
    pub fn set_states(&mut self, states: &[VehicleState]) -> Result<()> {
        self.template.reset_states(states, 0.0)
    }
}

impl<F: FlowModel + Clone> PerturbedSystem for ClosedLoopSystem<F> {
    type Run = ClosedLoop<F>;

    fn nominal(&self) -> &[f64] {
        self.template.truth()
    }

    fn output_dim(&self) -> usize {
        2 * self.template.n_vehicles()
    }

    fn dt(&self) -> f64 {
        self.template.dynamics().dt
    }

    /// Inside the flow model's domain ([`FlowModel::validate`]); the moderate-flow bound is
    /// not required of the perturbed truth.
    fn admissible(&self, params: &[f64]) -> bool {
        self.template.model().validate(params).is_ok()
    }

    fn param_name(&self, i: usize) -> String {
        self.template.model().params().get(i).map_or_else(|| format!("omega[{i}]"), |s| s.name.to_string())
    }

    fn start(&self, params: &[f64]) -> Result<Self::Run> {
        let mut run = self.template.clone();
        run.set_truth(params)?;
        if self.control == ControlFlow::Perturbed {
            run.set_estimate(params)?;
        }
        Ok(run)
    }
}

/// The gramian of every candidate formation `(ρ, R)` (length) for the closed loop `system`
/// from its current states: Table 1's sweep, in tasks of a few whole candidates on rayon's
/// pool, their runs stepped in SIMD lane groups (`sweep_systems`); the result `k` belongs to `candidates[k]`,
/// bit-identical to [`empirical_gramian`] of that candidate whatever the number of threads.
/// A bad candidate gives an error naming it.
pub fn sweep_formations<F: FlowModel + Clone + Send + Sync>(
    system: &ClosedLoopSystem<F>,
    candidates: &[(f64, f64)],
    cfg: &GramianConfig,
) -> Vec<Result<Gramian>> {
    let systems = candidates
        .iter()
        .enumerate()
        .map(|(k, &(rho, radius))| {
            let mut sys = system.clone();
            sys.set_formation(rho, radius).map_err(|e| e.in_field(&format!("candidates[{k}]")))?;
            Ok(sys)
        })
        .collect();
    sweep_systems(systems, cfg, SPLIT_MAX_VALUES)
}

/// The gramian of the system `build(item)` for every item, in parallel (rayon, one task per
/// (item, run) pair as [`sweep_formations`]); the result `k` belongs to `items[k]`. For
/// sweeps whose candidates differ in more than the formation (e.g. Fig. 3, where each
/// candidate starts its vehicle on its own circle).
pub fn sweep_with<T, S, B>(items: &[T], build: B, cfg: &GramianConfig) -> Vec<Result<Gramian>>
where
    T: Sync,
    S: PerturbedSystem + Send,
    S::Run: Send,
    B: Fn(&T) -> Result<S> + Sync,
{
    sweep_systems(items.par_iter().map(&build).collect(), cfg, SPLIT_MAX_VALUES)
}

/// Most output values a sweep stores to split its runs into tasks (`2²²` `f64`, 32 MiB;
/// Table 1's sweep stores 41 × 6 × 501 × 10 ≈ 1.2 M). Beyond it every system runs its
/// runs in lockstep in one task, storing nothing.
const SPLIT_MAX_VALUES: usize = 1 << 22;

/// A system's plan and runs, or why it has none.
type Prepared<R> = Result<(Plan, Vec<R>)>;

/// Runs per task of a split sweep (whole systems; a larger system is a task of its own):
/// three groups of the closed loop's SIMD lanes, e.g. four systems of six runs. A task's trajectories (about 1 MB for
/// Table 1's) are freed when its gramians are done, so the sweep never holds all of them:
/// allocating and first touching ~10 MB per sweep cost ~10 % of it in page faults.
const TASK_RUNS: usize = 3 * crate::closed_loop::lanes::LANES;

/// [`empirical_gramian`] of every system, in parallel over tasks of consecutive systems of
/// at most [`TASK_RUNS`] runs in all (at most `max_values` stored outputs in all; else one
/// lockstep task per system).
///
/// In a task, consecutive runs of the same length are simulated together (SIMD lanes,
/// [`SystemRun::trajectories`]) into their output trajectories;
/// then each system's products are accumulated from the trajectories, grid point by grid
/// point, by the same [`Accumulator`] as the lockstep pass: the same floating-point
/// operations in the same order, so each result is bit-identical to [`empirical_gramian`]
/// and independent of the number of threads (results are collected in order).
fn sweep_systems<S>(systems: Vec<Result<S>>, cfg: &GramianConfig, max_values: usize) -> Vec<Result<Gramian>>
where
    S: PerturbedSystem + Send,
    S::Run: Send,
{
    let prepared: Vec<Prepared<S::Run>> =
        systems.into_par_iter().map(|s| s.and_then(|s| prepare(&s, cfg))).collect();
    let values: usize =
        prepared.iter().flatten().map(|(plan, _)| plan.n_runs * (plan.steps + 1) * plan.p).sum();
    if values > max_values {
        return prepared.into_par_iter().map(|r| r.and_then(|(plan, runs)| lockstep(plan, runs))).collect();
    }
    let mut tasks: Vec<Vec<Prepared<S::Run>>> = Vec::new();
    let mut task_runs = 0;
    for r in prepared {
        let n = r.as_ref().map_or(0, |(plan, _)| plan.n_runs);
        match tasks.last_mut() {
            Some(task) if task_runs + n <= TASK_RUNS => task.push(r),
            _ => {
                task_runs = 0;
                tasks.push(vec![r]);
            }
        }
        task_runs += n;
    }
    tasks.into_par_iter().map(sweep_task).collect::<Vec<_>>().into_iter().flatten().collect()
}

/// One task of [`sweep_systems`]: the gramians of consecutive systems (their runs
/// prepared), in order.
fn sweep_task<R: SystemRun>(systems: Vec<Prepared<R>>) -> Vec<Result<Gramian>> {
    // Consecutive runs of the same length in one call, in system order then run order
    // (the closed loop steps them eight at a time in SIMD lanes).
    let mut plans = Vec::with_capacity(systems.len());
    let mut groups: Vec<(Vec<R>, usize, usize)> = Vec::new();
    for r in systems {
        plans.push(r.map(|(plan, runs)| {
            match groups.last_mut() {
                Some((group, steps, p)) if (*steps, *p) == (plan.steps, plan.p) => group.extend(runs),
                _ => groups.push((runs, plan.steps, plan.p)),
            }
            plan
        }));
    }
    let trajectories: Vec<Vec<f64>> =
        groups.into_iter().flat_map(|(runs, steps, p)| SystemRun::trajectories(runs, steps, p)).collect();
    // Each system's trajectories, in order.
    let mut rest = trajectories.into_iter();
    plans
        .into_iter()
        .map(|r| {
            r.and_then(|plan| {
                let runs: Vec<Vec<f64>> = rest.by_ref().take(plan.n_runs).collect();
                from_trajectories(plan, &runs)
            })
        })
        .collect()
}

/// The outputs of `run` at `t = 0, 1, …, steps` (`(steps + 1) × p`, time-major): what the
/// lockstep pass reads from the run, in the same order of calls.
fn trajectory<R: SystemRun>(mut run: R, steps: usize, p: usize) -> Vec<f64> {
    let mut out = vec![0.0; (steps + 1) * p];
    for (t, y) in out.chunks_exact_mut(p).enumerate() {
        if t > 0 {
            run.step();
        }
        run.output_into(y);
    }
    out
}

/// Eq. (21) from the stored trajectories of every run (in run order), grid point by grid
/// point as [`lockstep`].
fn from_trajectories(plan: Plan, runs: &[Vec<f64>]) -> Result<Gramian> {
    let p = plan.p;
    let mut acc = Accumulator::new(&plan);
    let mut y = vec![0.0; plan.n_runs * p];
    for t in 0..=plan.steps {
        for (row, traj) in y.chunks_exact_mut(p).zip(runs) {
            row.copy_from_slice(&traj[t * p..(t + 1) * p]);
        }
        acc.add(&plan, t, &y);
    }
    acc.finish(plan)
}

/// Index of the smallest finite `ξ` (ties: the first), `None` when every `ξ` is infinite
/// (or NaN): the optimal candidate of eq. (37), skipping singular gramians.
pub fn argmin_xi(xis: impl IntoIterator<Item = f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (k, xi) in xis.into_iter().enumerate() {
        if xi.is_finite() && best.is_none_or(|(_, b)| xi < b) {
            best = Some((k, xi));
        }
    }
    best.map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::{AnyFlow, RankineVortex};

    /// The three-parameter products are [`products`]' bits, signed zeros included.
    #[test]
    fn three_parameter_products_match_the_general_loop_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = crate::Rng::seed_from_u64(21);
        for case in 0..200 {
            let p = 1 + case % 12;
            let d: Vec<f64> = (0..3 * p)
                .map(|k| match (case + k) % 7 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => rng.random_range(-1e3..1e3) * 10f64.powi(rng.random_range(-8..8)),
                })
                .collect();
            let (mut a, mut b) = (vec![0.0; 9], vec![0.0; 9]);
            for w in [0.05, 0.1, 0.1] {
                products(&d, &mut a, 3, p, 1, w);
                products3(&d, &mut b, p, w);
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&b), "case {case}");
        }
    }

    /// One vehicle on the circle `(0, ρ)`, `R = 10`, in the flow `omega` (Fig. 3 setting).
    fn circle(rho: f64, omega: &[f64]) -> Result<ClosedLoopSystem<AnyFlow>> {
        let formation = FormationConfig { rho, radius: 10.0, ..Default::default() };
        let angles = [-std::f64::consts::FRAC_PI_2, 0.3];
        let dynamics = DynamicsConfig::default();
        ClosedLoopSystem::on_circle(
            AnyFlow::Rankine(RankineVortex),
            omega,
            &formation,
            dynamics,
            &angles,
            ControlFlow::Estimate,
        )
    }

    /// The split sweep (tasks of whole systems, runs in lane groups, trajectories stored),
    /// the lockstep sweep and `empirical_gramian` one by one give the same bits, on 1 and 3
    /// threads, with an error kept in its place, for both centrings and a one-sided
    /// parameter (`μ = 0`); nine systems make several tasks and groups across systems.
    #[test]
    fn split_sweep_is_bit_identical_to_lockstep_on_any_thread_count() {
        let omegas = [[30.0, 0.7, 0.6], [30.0, 0.7, 0.0]];
        let items: Vec<(f64, usize)> = vec![
            (0.0, 0),
            (25.0, 0),
            (-1.0, 0),
            (45.0, 1),
            (60.0, 0),
            (10.0, 1),
            (35.0, 0),
            (50.0, 1),
            (15.0, 0),
        ];
        let build = |&(rho, o): &(f64, usize)| {
            if rho < 0.0 { Err(Error::config("rho", rho, "[0, +inf)")) } else { circle(rho, &omegas[o]) }
        };
        for centring in [Centring::Central, Centring::Nominal] {
            let cfg = GramianConfig { horizon: 12.0, centring, ..Default::default() };
            let want: Vec<Option<Vec<u64>>> = items
                .iter()
                .map(|it| {
                    build(it)
                        .ok()
                        .map(|s| empirical_gramian(&s, &cfg).unwrap().w.iter().map(|x| x.to_bits()).collect())
                })
                .collect();
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                for cap in [0, SPLIT_MAX_VALUES] {
                    let got = pool.install(|| sweep_systems(items.iter().map(build).collect(), &cfg, cap));
                    let got: Vec<Option<Vec<u64>>> = got
                        .into_iter()
                        .map(|r| r.ok().map(|g| g.w.iter().map(|x| x.to_bits()).collect()))
                        .collect();
                    assert_eq!(got, want, "{centring:?}, {threads} threads, cap {cap}");
                }
            }
            assert!(want[2].is_none() && want.iter().filter(|w| w.is_some()).count() == 8);
        }
    }
}
