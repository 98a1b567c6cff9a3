//! Model-predictive force control: a quadratic program over the horizon, solved by clarabel
//! every period.

use crate::mpc_settings::FORCE_CLIP_FACTOR;
use crate::{ControllerError, MpcSettings, SettingError};
use adaptigrip_core::{Controller, Sample, Target};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// The QP's fixed structure: matrices (CSC, sparsity fixed for the controller's lifetime),
/// cones and the positions of the values that change every period.
struct Problem {
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    cones: [SupportedConeT<f64>; 2],
    /// Positions in `a.nzval` of the N entries -k̂ T (one per dynamics row).
    stiffness_entries: Vec<usize>,
    /// Their current values, -k̂ T.
    stiffness_values: Vec<f64>,
}

/// Column-by-column CSC assembly; rows must be pushed in increasing order within a column.
struct CscBuilder {
    rows: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl CscBuilder {
    fn new(rows: usize) -> Self {
        Self {
            rows,
            colptr: vec![0],
            rowval: Vec::new(),
            nzval: Vec::new(),
        }
    }

    /// Adds an entry to the current column and returns its position in `nzval`.
    fn push(&mut self, row: usize, value: f64) -> usize {
        self.rowval.push(row);
        self.nzval.push(value);
        self.nzval.len() - 1
    }

    fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }

    fn build(self) -> CscMatrix<f64> {
        let cols = self.colptr.len() - 1;
        CscMatrix::new(self.rows, cols, self.colptr, self.rowval, self.nzval)
    }
}

impl Problem {
    /// The QP for a nominal stiffness, zero force and zero target; see [`Mpc`] for the
    /// layout.
    fn build(s: &MpcSettings, stiffness_n_per_mm: f64) -> Self {
        let n = s.horizon_steps;
        let (w_f, w_v, w_dv) = (
            s.force_weight_per_n2,
            s.velocity_weight_s2_per_mm2,
            s.velocity_change_weight_s2_per_mm2,
        );
        let slack = 2 * n;
        let gain = -stiffness_n_per_mm * s.period_s;

        // P (upper triangle): the v block is tridiagonal, the F and slack blocks diagonal.
        let mut p = CscBuilder::new(2 * n + 1);
        for j in 0..n {
            if j > 0 {
                p.push(j - 1, -2.0 * w_dv);
            }
            let changes = if j + 1 < n { 2.0 } else { 1.0 };
            p.push(j, 2.0 * w_v + 2.0 * changes * w_dv);
            p.end_column();
        }
        for i in 0..n {
            p.push(n + i, 2.0 * w_f);
            p.end_column();
        }
        p.push(slack, 2.0 * w_f);
        p.end_column();

        // A: rows [dynamics (N, zero cone) | v <= v_max | -v <= v_max | dv <= dv_max |
        // -dv <= dv_max | F - s <= F_max | -s <= 0] (5N + 1 rows, nonnegative cone).
        let rows = 6 * n + 1;
        let mut a = CscBuilder::new(rows);
        let mut stiffness_entries = Vec::with_capacity(n);
        for j in 0..n {
            stiffness_entries.push(a.push(j, gain));
            a.push(n + j, 1.0);
            a.push(2 * n + j, -1.0);
            a.push(3 * n + j, 1.0);
            if j + 1 < n {
                a.push(3 * n + j + 1, -1.0);
            }
            a.push(4 * n + j, -1.0);
            if j + 1 < n {
                a.push(4 * n + j + 1, 1.0);
            }
            a.end_column();
        }
        for i in 0..n {
            a.push(i, 1.0);
            if i + 1 < n {
                a.push(i + 1, -1.0);
            }
            a.push(5 * n + i, 1.0);
            a.end_column();
        }
        for i in 0..n {
            a.push(5 * n + i, -1.0);
        }
        a.push(6 * n, -1.0);
        a.end_column();

        let mut q = vec![0.0; 2 * n + 1];
        q[slack] = s.force_limit_penalty_per_n;
        let mut b = vec![0.0; rows];
        b[n..3 * n].fill(s.max_velocity_mm_s);
        b[3 * n..5 * n].fill(s.max_velocity_change_mm_s);
        b[5 * n..6 * n].fill(s.max_force_n);

        Self {
            p: p.build(),
            a: a.build(),
            q,
            b,
            cones: [
                SupportedConeT::ZeroConeT(n),
                SupportedConeT::NonnegativeConeT(5 * n + 1),
            ],
            stiffness_entries,
            stiffness_values: vec![gain; n],
        }
    }

    /// A fresh solver on the current data (the stiffness entries as last set).
    fn solver(&mut self, s: &MpcSettings) -> Option<DefaultSolver<f64>> {
        self.solver_with(solver_settings(s))
    }

    /// A fresh solver on the current data with `settings`.
    fn solver_with(&mut self, settings: DefaultSettings<f64>) -> Option<DefaultSolver<f64>> {
        for (&idx, &value) in self.stiffness_entries.iter().zip(&self.stiffness_values) {
            self.a.nzval[idx] = value;
        }
        DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &self.cones, settings)
            .ok()
            .filter(|solver| solver.is_data_update_allowed())
    }
}

fn solver_settings(s: &MpcSettings) -> DefaultSettings<f64> {
    solver_settings_to(s, DefaultSettings::<f64>::default().tol_gap_abs)
}

/// The solver's settings with gap and feasibility tolerances `tolerance` (clarabel's
/// default is 1e-8).
fn solver_settings_to(s: &MpcSettings, tolerance: f64) -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        // In-place data updates need the problem exactly as built.
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(s.max_solver_iterations)
        .time_limit(s.solver_time_limit_s)
        .tol_gap_abs(tolerance)
        .tol_gap_rel(tolerance)
        .tol_feas(tolerance)
        .build()
        .unwrap_or_default()
}

/// The tolerance of a second solve when the first stalls: a plan needs micro-newtons and
/// micro-mm/s at most, and at clarabel's 1e-8 some instances with the plan at its velocity
/// bounds stall (a 0.05 N/mm spring opened at 50 mm/s: `InsufficientProgress` after 416
/// iterations, `MaxIterations` at the 50 allowed) where 1e-6 converges in 10 to 13.
const STALLED_SOLVE_TOLERANCE: f64 = 1e-6;

/// Model-predictive force controller (see the crate docs): every period it solves
///
/// ```text
/// minimise    Σ_{i=0}^{N-1} [ w_F (F_{i+1} - F_d,i+1)² + w_v v_i² + w_dv (v_i - v_{i-1})² ]
///             + w_F s² + λ s
/// subject to  F_{i+1} = F_i + k̂ T v_i     F_0 = measured force, v_{-1} = previous command
///             |v_i| <= v_max,  |v_i - v_{i-1}| <= dv_max,  F_{i+1} <= F_max + s,  s >= 0
/// ```
///
/// and commands v_0 (receding horizon).
///
/// Inputs: the measured force F (N), the target F_d now and its preview
/// (`target.preview_n[i]` at t + (i+1) T, the last value held beyond it), the stiffness
/// estimate k̂ (N/mm). Output: the velocity command v_d (mm/s), within ±`max_velocity_mm_s`
/// and within `max_velocity_change_mm_s` of the previous command.
///
/// The prediction is the stiffness model only: the actuator's velocity lag is not modelled
/// (it is 5 ms against a 10 ms period). k̂ is clamped to `min_stiffness_n_per_mm ..=
/// max_stiffness_n_per_mm`, targets to `0 ..= max_force_n`, and a measured force to
/// ±10 `max_force_n`. The force limit is soft (the slack s, with an exact linear penalty
/// λ = `force_limit_penalty_per_n`): it holds whenever the velocity limits allow, and when
/// they do not (the force already above F_max) the plan opens as fast as allowed instead of
/// the QP becoming infeasible. No lower force bound is imposed.
///
/// QP layout (clarabel's form: minimise ½ xᵀPx + qᵀx, Ax + s = b, s in the cones):
/// x = [v_0..v_{N-1}, F_1..F_N, s] (2N + 1 variables); P is constant (tridiagonal v block,
/// diagonal F and slack blocks); A has N equality rows (the dynamics, zero cone) and 5N + 1
/// inequality rows (nonnegative cone). Both are built once in [`new`](Mpc::new) with a fixed
/// sparsity pattern, and clarabel's symbolic factorisation and data scaling are computed
/// there once. Each period changes, in place through clarabel's data-update methods, only q
/// (the target and the previous command), b (F_0 and the previous command) and the N
/// entries -k̂ T of A, those only when k̂ changed. clarabel's interior-point method cannot be
/// warm-started: every solve starts from its own initial point (8 to 13 iterations for k̂
/// from 1e-3 to 1e3 N/mm).
///
/// Before clarabel, each period tries the plan that minimises the cost with the dynamics
/// substituted and no inequality (a dense N × N Cholesky solve, microseconds): when it meets
/// every bound it is the QP's optimum (the QP is convex), which clarabel would return to its
/// tolerance, and it is used; clarabel solves only the periods where a bound is active (the
/// velocity-change limit at contact, the velocity limit on soft objects, the force limit).
///
/// Fallback: when the inputs are unusable (non-finite force or target, k̂ non-finite or
/// <= 0) or the solve does not end `Solved`/`AlmostSolved` with a finite plan (infeasible,
/// iteration or time limit, numerical error), the command is the previous one moved by at
/// most dv_max toward 0, or toward -v_max (opening) if the measured force is at or above
/// F_max, and [`fallbacks`](Mpc::fallbacks) counts one. `update` never panics.
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{Mpc, MpcSettings};
/// // No wall-clock limit: the example's result must not depend on the machine's load.
/// let settings = MpcSettings { solver_time_limit_s: f64::INFINITY, ..Default::default() };
/// let mut mpc = Mpc::new(settings).unwrap();
/// let preview = [2.0; 20];
/// let target = Target { force_n: 2.0, preview_n: &preview };
/// // 1 N below target on a 1 N/mm object: close, at most dv_max = 50 mm/s from rest.
/// let v = mpc.update(&Sample::new(0.0, 1.0, 0.0), &target, 1.0);
/// assert!(v > 0.0 && v <= 50.0);
/// assert_eq!(mpc.fallbacks(), 0);
/// assert_eq!(mpc.preview_steps(), 20);
/// ```
pub struct Mpc {
    settings: MpcSettings,
    problem: Problem,
    /// `None` only if a rebuild after a solver panic failed; every update then falls back.
    solver: Option<DefaultSolver<f64>>,
    stiffness_in_solver_n_per_mm: f64,
    previous_command_mm_s: f64,
    planned_velocities_mm_s: Vec<f64>,
    predicted_forces_n: Vec<f64>,
    fallbacks: u64,
    /// Updates whose unconstrained plan broke a bound, so that clarabel solved the QP.
    qp_solves: u64,
    /// Whether to try the unconstrained plan before clarabel (off only in tests).
    fast_path: bool,
    /// Work space of the unconstrained solve: H (N × N) and g (N).
    scratch_h: Vec<f64>,
    scratch_g: Vec<f64>,
}

/// F_0 of the QP as last written into `b`.
fn problem_f0(b: &[f64]) -> f64 {
    b[0]
}

impl core::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Mpc")
            .field("settings", &self.settings)
            .field("previous_command_mm_s", &self.previous_command_mm_s)
            .field("fallbacks", &self.fallbacks)
            .field("qp_solves", &self.qp_solves)
            .finish_non_exhaustive()
    }
}

impl Mpc {
    /// A controller with validated settings, its QP built and the solver set up (at rest,
    /// k̂ = 1 N/mm clamped to the stiffness range).
    pub fn new(settings: MpcSettings) -> Result<Self, ControllerError> {
        settings.validate()?;
        let stiffness = 1.0_f64.clamp(
            settings.min_stiffness_n_per_mm,
            settings.max_stiffness_n_per_mm,
        );
        let mut problem = Problem::build(&settings, stiffness);
        let solver = problem.solver(&settings);
        SettingError::require(
            solver.is_some(),
            "horizon_steps",
            settings.horizon_steps as f64,
            "clarabel must accept the QP built from these settings",
        )?;
        let n = settings.horizon_steps;
        Ok(Self {
            settings,
            problem,
            solver,
            stiffness_in_solver_n_per_mm: stiffness,
            previous_command_mm_s: 0.0,
            planned_velocities_mm_s: Vec::with_capacity(n),
            predicted_forces_n: Vec::with_capacity(n),
            fallbacks: 0,
            qp_solves: 0,
            fast_path: true,
            scratch_h: Vec::with_capacity(n * n),
            scratch_g: Vec::with_capacity(n),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// How many updates fell back to the safe command since construction (`reset` keeps it).
    ///
    /// ```
    /// use adaptigrip_core::{Controller, Sample, Target};
    /// let mut mpc = adaptigrip_controllers::Mpc::new(Default::default()).unwrap();
    /// let v = mpc.update(&Sample::new(0.0, f64::NAN, 0.0), &Target::now(2.0), 1.0);
    /// assert_eq!((v, mpc.fallbacks()), (0.0, 1)); // at rest, so the safe command is 0
    /// ```
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// How many updates since construction needed clarabel, because the unconstrained plan
    /// broke a bound (`reset` keeps it). The other updates took the closed-form plan; the two
    /// paths cost microseconds and a fraction of a millisecond, so a latency figure means
    /// little without this count.
    ///
    /// ```
    /// use adaptigrip_core::{Controller, Sample, Target};
    /// let settings = adaptigrip_controllers::MpcSettings {
    ///     solver_time_limit_s: f64::INFINITY,
    ///     ..Default::default()
    /// };
    /// let mut mpc = adaptigrip_controllers::Mpc::new(settings).unwrap();
    /// // On target and at rest: the unconstrained plan (stay) meets every bound.
    /// mpc.update(&Sample::new(0.0, 2.0, 0.0), &Target::now(2.0), 1.0);
    /// assert_eq!(mpc.qp_solves(), 0);
    /// // 4 N short from rest: the plan wants more than dv_max at once, so clarabel solves.
    /// mpc.update(&Sample::new(0.01, 2.0, 0.0), &Target::now(6.0), 1.0);
    /// assert_eq!(mpc.qp_solves(), 1);
    /// ```
    pub fn qp_solves(&self) -> u64 {
        self.qp_solves
    }

    /// The last command returned, in mm/s (v_{-1} of the next QP).
    pub fn previous_command_mm_s(&self) -> f64 {
        self.previous_command_mm_s
    }

    /// The velocities v_0..v_{N-1} of the last solved plan, in mm/s (empty after a fallback).
    pub fn planned_velocities_mm_s(&self) -> &[f64] {
        &self.planned_velocities_mm_s
    }

    /// The predicted forces F_1..F_N of the last solved plan, in N (empty after a fallback).
    pub fn predicted_forces_n(&self) -> &[f64] {
        &self.predicted_forces_n
    }

    /// The safe command: the previous one moved by at most dv_max toward 0, or toward
    /// -v_max when the measured force is at or above F_max.
    fn fall_back(&mut self, force_n: f64) -> f64 {
        let command = self
            .settings
            .safe_command_mm_s(self.previous_command_mm_s, force_n);
        self.fallbacks += 1;
        self.planned_velocities_mm_s.clear();
        self.predicted_forces_n.clear();
        self.previous_command_mm_s = command;
        command
    }

    /// The fast path of a solve: the minimiser of the QP's cost without its inequality
    /// constraints (the dynamics substituted, a dense N × N Cholesky solve). When that plan
    /// meets every bound (|v_i| ≤ v_max, |v_i − v_{i−1}| ≤ dv_max, F_{i+1} ≤ F_max, so the
    /// slack is 0) it is the QP's optimum, the one clarabel would find to its tolerance,
    /// and it is stored as the plan (`true`); otherwise nothing changes (`false`) and the
    /// caller solves the QP.
    fn unconstrained_plan(&mut self, f0: f64, k: f64, v_prev: f64, target: &Target<'_>) -> bool {
        let s = self.settings;
        let n = s.horizon_steps;
        let a = k * s.period_s;
        let (w_f, w_v, w_dv) = (
            s.force_weight_per_n2,
            s.velocity_weight_s2_per_mm2,
            s.velocity_change_weight_s2_per_mm2,
        );
        let f_max = s.max_force_n;
        let h = &mut self.scratch_h;
        let g = &mut self.scratch_g;
        h.clear();
        h.resize(n * n, 0.0);
        g.clear();
        g.resize(n, 0.0);
        // H = 2 w_F a² LᵀL + 2 w_v I + 2 w_dv DᵀD, (LᵀL)_jk = N − max(j, k).
        for j in 0..n {
            for k in 0..=j {
                let mut value = 2.0 * w_f * a * a * (n - j) as f64;
                if k == j {
                    let changes = if j + 1 < n { 2.0 } else { 1.0 };
                    value += 2.0 * w_v + 2.0 * changes * w_dv;
                } else if k + 1 == j {
                    value -= 2.0 * w_dv;
                }
                h[j * n + k] = value;
            }
        }
        // -g: g_j = 2 w_F a Σ_{i ≥ j} (F_0 − F_d,i+1) − 2 w_dv v_prev δ_j0.
        let mut tail = 0.0;
        for j in (0..n).rev() {
            tail += f0 - target.force_at_step_n(j + 1).clamp(0.0, f_max);
            g[j] = -2.0 * w_f * a * tail;
        }
        g[0] += 2.0 * w_dv * v_prev;
        // Cholesky H = C Cᵀ in the lower triangle, then the two triangular solves.
        for j in 0..n {
            let mut d = h[j * n + j];
            for m in 0..j {
                d -= h[j * n + m] * h[j * n + m];
            }
            if !(d.is_finite() && d > 0.0) {
                return false;
            }
            let d = d.sqrt();
            h[j * n + j] = d;
            for i in j + 1..n {
                let mut v = h[i * n + j];
                for m in 0..j {
                    v -= h[i * n + m] * h[j * n + m];
                }
                h[i * n + j] = v / d;
            }
        }
        for i in 0..n {
            let mut v = g[i];
            for m in 0..i {
                v -= h[i * n + m] * g[m];
            }
            g[i] = v / h[i * n + i];
        }
        for i in (0..n).rev() {
            let mut v = g[i];
            for m in i + 1..n {
                v -= h[m * n + i] * g[m];
            }
            g[i] = v / h[i * n + i];
        }
        // g is the plan now: check every bound.
        let mut previous = v_prev;
        let mut force = f0;
        for &v in g.iter() {
            force += a * v;
            if !(v.is_finite()
                && v.abs() <= s.max_velocity_mm_s
                && (v - previous).abs() <= s.max_velocity_change_mm_s
                && force <= f_max)
            {
                return false;
            }
            previous = v;
        }
        self.planned_velocities_mm_s.clear();
        self.planned_velocities_mm_s.extend_from_slice(g);
        self.predicted_forces_n.clear();
        let mut force = f0;
        for &v in g.iter() {
            force += a * v;
            self.predicted_forces_n.push(force);
        }
        true
    }

    /// Writes this period's data into the solver and solves; the plan's v_0 if it is usable.
    fn solve(&mut self, force_n: f64, target: &Target<'_>, stiffness_n_per_mm: f64) -> Option<f64> {
        let s = self.settings;
        let n = s.horizon_steps;
        let v_prev = self.previous_command_mm_s;
        let f_max = s.max_force_n;
        let problem = &mut self.problem;

        for i in 0..n {
            problem.q[n + i] =
                -2.0 * s.force_weight_per_n2 * target.force_at_step_n(i + 1).clamp(0.0, f_max);
        }
        problem.q[0] = -2.0 * s.velocity_change_weight_s2_per_mm2 * v_prev;
        problem.b[0] = force_n.clamp(-FORCE_CLIP_FACTOR * f_max, FORCE_CLIP_FACTOR * f_max);
        problem.b[3 * n] = s.max_velocity_change_mm_s + v_prev;
        problem.b[4 * n] = s.max_velocity_change_mm_s - v_prev;

        let k = stiffness_n_per_mm.clamp(s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm);
        let f0 = problem_f0(&problem.b);
        if self.fast_path && self.unconstrained_plan(f0, k, v_prev, target) {
            return Some(self.planned_velocities_mm_s[0]);
        }
        self.qp_solves += 1;
        let problem = &mut self.problem;
        let stiffness_changed = k != self.stiffness_in_solver_n_per_mm;
        if stiffness_changed {
            problem.stiffness_values.fill(-k * s.period_s);
            self.stiffness_in_solver_n_per_mm = k;
        }

        let solver = self.solver.as_mut()?;
        let updated = solver.update_q(&problem.q).is_ok()
            && solver.update_b(&problem.b).is_ok()
            && (!stiffness_changed
                || solver
                    .update_A(
                        &problem
                            .stiffness_entries
                            .iter()
                            .zip(problem.stiffness_values.iter()),
                    )
                    .is_ok());
        if !updated {
            return None;
        }
        if catch_unwind(AssertUnwindSafe(|| solver.solve())).is_err() {
            // The solver's state is unknown after a panic: set it up afresh.
            self.solver = catch_unwind(AssertUnwindSafe(|| problem.solver(&s)))
                .ok()
                .flatten();
            return None;
        }
        let stalled = matches!(
            solver.solution.status,
            SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
        );
        // A stalled solve is done again, once, to a looser tolerance (rare: the solves that
        // converge keep clarabel's own).
        let retried = stalled
            .then(|| {
                let mut retry =
                    problem.solver_with(solver_settings_to(&s, STALLED_SOLVE_TOLERANCE))?;
                catch_unwind(AssertUnwindSafe(|| retry.solve())).ok()?;
                Some(retry)
            })
            .flatten();
        let solution = match &retried {
            Some(retry) => &retry.solution,
            None => &solver.solution,
        };
        if !matches!(
            solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) || solution.x.len() != 2 * n + 1
            || !solution.x.iter().all(|x| x.is_finite())
        {
            return None;
        }
        self.planned_velocities_mm_s.clear();
        self.planned_velocities_mm_s
            .extend_from_slice(&solution.x[..n]);
        self.predicted_forces_n.clear();
        self.predicted_forces_n
            .extend_from_slice(&solution.x[n..2 * n]);
        Some(solution.x[0])
    }
}

impl Controller for Mpc {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let force_n = sample.force_n;
        if !self.settings.usable(force_n, target, stiffness_n_per_mm) {
            return self.fall_back(force_n);
        }
        match self.solve(force_n, target, stiffness_n_per_mm) {
            Some(v0) => {
                let command = self
                    .settings
                    .bounded_command_mm_s(self.previous_command_mm_s, v0);
                self.previous_command_mm_s = command;
                command
            }
            None => self.fall_back(force_n),
        }
    }

    fn period_s(&self) -> Option<f64> {
        Some(self.settings.period_s)
    }

    fn reset(&mut self) {
        self.previous_command_mm_s = 0.0;
        self.planned_velocities_mm_s.clear();
        self.predicted_forces_n.clear();
    }

    fn preview_steps(&self) -> usize {
        self.settings.horizon_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plan and command of one update, with or without the fast path.
    fn plan(fast: bool, force_n: f64, preview: &[f64], k: f64, v_prev: f64) -> (f64, Vec<f64>) {
        let settings = MpcSettings {
            solver_time_limit_s: f64::INFINITY,
            ..MpcSettings::default()
        };
        let mut mpc = Mpc::new(settings).unwrap();
        mpc.fast_path = fast;
        mpc.previous_command_mm_s = v_prev;
        let target = Target {
            force_n: preview[0],
            preview_n: preview,
        };
        let v = mpc.update(&Sample::new(0.0, force_n, 0.0), &target, k);
        assert_eq!(mpc.fallbacks(), 0);
        (v, mpc.planned_velocities_mm_s().to_vec())
    }

    /// The QP's cost of the plan `v` (the slack 0), as [`Mpc`] documents it.
    fn cost(v: &[f64], force_n: f64, preview: &[f64], k: f64, v_prev: f64) -> f64 {
        let s = MpcSettings::default();
        let mut f = force_n;
        let mut previous = v_prev;
        let mut total = 0.0;
        for (i, &vi) in v.iter().enumerate() {
            f += k * s.period_s * vi;
            let target = preview[i.min(preview.len() - 1)];
            total += s.force_weight_per_n2 * (f - target).powi(2)
                + s.velocity_weight_s2_per_mm2 * vi * vi
                + s.velocity_change_weight_s2_per_mm2 * (vi - previous).powi(2);
            previous = vi;
        }
        total
    }

    #[test]
    fn the_unconstrained_plan_is_the_qp_optimum_when_no_bound_is_active() {
        let mut used = 0;
        for (force, k, v_prev, slope) in [
            (2.0, 1.0, 0.0, 0.0),
            (2.0, 0.4, 1.0, 0.01),
            (4.9, 6.0, -0.5, -0.02),
            (1.0, 30.0, 0.2, 0.005),
            (3.0, 0.05, 0.0, 0.001),
        ] {
            let preview: Vec<f64> = (0..20).map(|i| force + 0.01 + slope * i as f64).collect();
            let (v_fast, plan_fast) = plan(true, force, &preview, k, v_prev);
            let (v_qp, plan_qp) = plan(false, force, &preview, k, v_prev);
            assert_eq!(v_fast, plan_fast[0]);
            // The fast plan is the exact optimum: its cost is at most clarabel's, which is
            // optimal to clarabel's tolerance (1e-8); where the cost is flat (a soft
            // object) the plans themselves may differ by more.
            let (c_fast, c_qp) = (
                cost(&plan_fast, force, &preview, k, v_prev),
                cost(&plan_qp, force, &preview, k, v_prev),
            );
            assert!(c_fast <= c_qp + 1e-12, "{k}: {c_fast} vs {c_qp}");
            assert!(
                c_qp - c_fast <= 1e-7 * (1.0 + c_qp.abs()),
                "{k}: {c_fast} vs {c_qp}"
            );
            let scale = plan_qp.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
            assert!(
                (v_fast - v_qp).abs() <= 1e-2 * scale,
                "{k}: {v_fast} vs {v_qp}"
            );
            used += 1;
        }
        assert_eq!(used, 5);
    }

    #[test]
    fn an_active_bound_goes_to_the_qp() {
        // 3 N below target from rest on a soft object: the velocity-change limit binds, the
        // unconstrained plan is refused and clarabel's plan respects the bound.
        let preview = [5.0; 20];
        let mut mpc = Mpc::new(MpcSettings {
            solver_time_limit_s: f64::INFINITY,
            ..MpcSettings::default()
        })
        .unwrap();
        let target = Target {
            force_n: 5.0,
            preview_n: &preview,
        };
        assert!(!mpc.unconstrained_plan(2.0, 0.5, 0.0, &target));
        let v = mpc.update(&Sample::new(0.0, 2.0, 0.0), &target, 0.5);
        assert!((v - 50.0).abs() < 1e-6, "{v}");
        let (v_qp, _) = plan(false, 2.0, &preview, 0.5, 0.0);
        assert!((v - v_qp).abs() < 1e-9);
    }
}
