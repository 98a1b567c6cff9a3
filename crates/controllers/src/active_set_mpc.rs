//! The MPC's QP solved without `std`, a heap or clarabel: a dual active-set method in `f32`,
//! small enough for the gripper's Cortex-M4 to solve every period.
//!
//! Why written here: the QP is small and dense once the dynamics are substituted (N + 1
//! variables, 5N + 1 bounds), the device has no heap and a single-precision FPU, and the
//! crates that solve QPs need `std` and `f64` (clarabel, OSQP's bindings) or are
//! GPL-licensed and unmaintained (`quadprog`, 0.0.x). The method is Goldfarb and Idnani's
//! (1983, "A numerically stable dual method for solving strictly convex quadratic
//! programs"): it starts at the unconstrained minimiser, which is the closed-form plan the
//! host's MPC tries first, and adds the most violated bound one at a time, so the periods
//! whose bounds are all slack cost one Cholesky solve and the others a step per active
//! bound.

use crate::mpc_settings::FORCE_CLIP_FACTOR;
use crate::{ControllerError, MpcSettings, SettingError};
use adaptigrip_core::{Controller, Sample, Target};

/// The longest horizon [`ActiveSetMpc`] holds, in periods: its matrices are fixed-size
/// arrays (no heap on the device), two of (N + 1)² `f32`.
pub const ACTIVE_SET_MAX_HORIZON_STEPS: usize = 20;

/// Variables of the largest QP: the slack, then the N velocities.
const CAPACITY: usize = ACTIVE_SET_MAX_HORIZON_STEPS + 1;

type Square = [[f32; CAPACITY]; CAPACITY];

/// Σ aᵢ bᵢ.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// (a, b) ← (cos a + sin b, −sin a + cos b), entry by entry: a Givens rotation of two
/// columns.
fn rotate(a: &mut [f32], b: &mut [f32], cos: f32, sin: f32) {
    for (p, r) in a.iter_mut().zip(b.iter_mut()) {
        let (x, y) = (*p, *r);
        *p = cos * x + sin * y;
        *r = -sin * x + cos * y;
    }
}

/// The bounds of the QP, in the order [`ActiveSetMpc`] indexes them (each `value ≥ 0`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Bound {
    /// v_i ≤ v_max.
    VelocityUpper(usize),
    /// v_i ≥ -v_max.
    VelocityLower(usize),
    /// v_i - v_{i-1} ≤ dv_max.
    ChangeUpper(usize),
    /// v_i - v_{i-1} ≥ -dv_max.
    ChangeLower(usize),
    /// F_{i+1} ≤ F_max + s.
    Force(usize),
    /// s ≥ 0.
    Slack,
}

/// One period's QP data in the solver's variables x = [s, v_0 … v_{N-1}].
struct Period {
    n: usize,
    /// k̂ T, in N per (mm/s): the force change of one period at 1 mm/s.
    gain: f32,
    force_n: f32,
    previous_command_mm_s: f32,
    max_velocity_mm_s: f32,
    max_change_mm_s: f32,
    max_force_n: f32,
    /// F_max − F_0, formed in `f64`: the force bounds' values are small differences from
    /// it, not differences of two forces near F_max that `f32` rounds to micronewtons.
    headroom_n: f32,
}

impl Period {
    fn bound(&self, index: usize) -> Bound {
        let n = self.n;
        match index / n {
            0 => Bound::VelocityUpper(index),
            1 => Bound::VelocityLower(index - n),
            2 => Bound::ChangeUpper(index - 2 * n),
            3 => Bound::ChangeLower(index - 3 * n),
            4 => Bound::Force(index - 4 * n),
            _ => Bound::Slack,
        }
    }

    fn bounds(&self) -> usize {
        5 * self.n + 1
    }

    /// A bound's violation tolerance, in its own unit: a thousandth of a mm/s and 20 µN at
    /// the defaults, above `f32`'s rounding of the values, and small enough that the force
    /// bound's penalty (λ per N of excess) moves the cost by less than clarabel's own
    /// tolerance does.
    fn tolerance(&self, bound: Bound) -> f32 {
        match bound {
            Bound::VelocityUpper(_)
            | Bound::VelocityLower(_)
            | Bound::ChangeUpper(_)
            | Bound::ChangeLower(_) => 1e-5 * self.max_velocity_mm_s,
            Bound::Force(_) | Bound::Slack => 1e-6 * self.max_force_n,
        }
    }

    /// Every bound's value at `x` (feasible where ≥ 0) into `values`.
    fn values(&self, x: &[f32], values: &mut [f32]) {
        let n = self.n;
        let slack = x[0];
        let mut previous = self.previous_command_mm_s;
        let mut rise = 0.0;
        for i in 0..n {
            let v = x[1 + i];
            rise += self.gain * v;
            values[i] = self.max_velocity_mm_s - v;
            values[n + i] = v + self.max_velocity_mm_s;
            values[2 * n + i] = self.max_change_mm_s - (v - previous);
            values[3 * n + i] = self.max_change_mm_s + (v - previous);
            values[4 * n + i] = self.headroom_n + slack - rise;
            previous = v;
        }
        values[5 * n] = slack;
    }

    /// One bound's value at `x`, as [`values`](Self::values) computes it (the same
    /// operations in the same order): the inner steps need only the added bound's.
    fn value(&self, bound: Bound, x: &[f32]) -> f32 {
        let previous = |i: usize| {
            if i == 0 {
                self.previous_command_mm_s
            } else {
                x[i]
            }
        };
        match bound {
            Bound::VelocityUpper(i) => self.max_velocity_mm_s - x[1 + i],
            Bound::VelocityLower(i) => x[1 + i] + self.max_velocity_mm_s,
            Bound::ChangeUpper(i) => self.max_change_mm_s - (x[1 + i] - previous(i)),
            Bound::ChangeLower(i) => self.max_change_mm_s + (x[1 + i] - previous(i)),
            Bound::Force(i) => {
                let mut rise = 0.0;
                for v in &x[1..=1 + i] {
                    rise += self.gain * v;
                }
                self.headroom_n + x[0] - rise
            }
            Bound::Slack => x[0],
        }
    }

    /// The bound's gradient (its normal) into `normal`, and the range of its nonzero
    /// entries.
    fn normal(&self, bound: Bound, normal: &mut [f32]) -> (usize, usize) {
        normal[..=self.n].fill(0.0);
        match bound {
            Bound::VelocityUpper(i) => {
                normal[1 + i] = -1.0;
                (1 + i, 2 + i)
            }
            Bound::VelocityLower(i) => {
                normal[1 + i] = 1.0;
                (1 + i, 2 + i)
            }
            Bound::ChangeUpper(i) => {
                normal[1 + i] = -1.0;
                if i > 0 {
                    normal[i] = 1.0;
                }
                (i.max(1), 2 + i)
            }
            Bound::ChangeLower(i) => {
                normal[1 + i] = 1.0;
                if i > 0 {
                    normal[i] = -1.0;
                }
                (i.max(1), 2 + i)
            }
            Bound::Force(i) => {
                normal[0] = 1.0;
                normal[1..=1 + i].fill(-self.gain);
                (0, 2 + i)
            }
            Bound::Slack => {
                normal[0] = 1.0;
                (0, 1)
            }
        }
    }
}

/// The solver's state: H's Cholesky factor turned into the dual method's J, R, the point and
/// the active set. Fixed-size: it lives inside the controller, on the device's stack. Every
/// inner loop runs over contiguous slices (rows of L, columns of J and R), so that the M4
/// streams them without index checks.
#[derive(Clone)]
struct Workspace {
    /// First the Cholesky factor L of H (lower, by rows: H = L Lᵀ), then, once a bound is
    /// violated, J = L⁻ᵀ Qᵀ by columns (`j[c]` is column c; L⁻¹ by rows is L⁻ᵀ by columns):
    /// its first `active` columns span the active normals.
    j: Square,
    /// R by columns, upper triangular: Jᵀ N = [R; 0] for the active normals N.
    r: Square,
    x: [f32; CAPACITY],
    /// Multipliers of the active bounds.
    multipliers: [f32; CAPACITY],
    active: [u16; CAPACITY],
    active_count: usize,
    d: [f32; CAPACITY],
    z: [f32; CAPACITY],
    r_step: [f32; CAPACITY],
    normal: [f32; CAPACITY],
    values: [f32; 5 * ACTIVE_SET_MAX_HORIZON_STEPS + 1],
}

impl Workspace {
    fn new() -> Self {
        Self {
            j: [[0.0; CAPACITY]; CAPACITY],
            r: [[0.0; CAPACITY]; CAPACITY],
            x: [0.0; CAPACITY],
            multipliers: [0.0; CAPACITY],
            active: [0; CAPACITY],
            active_count: 0,
            d: [0.0; CAPACITY],
            z: [0.0; CAPACITY],
            r_step: [0.0; CAPACITY],
            normal: [0.0; CAPACITY],
            values: [0.0; 5 * ACTIVE_SET_MAX_HORIZON_STEPS + 1],
        }
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Solve {
    /// Every bound held at the unconstrained plan.
    Unconstrained,
    /// The active-set steps found the optimum, after this many.
    Constrained(u32),
    /// No usable plan (a singular factor, the step limit, no feasible step).
    Failed,
}

/// The MPC of [`crate::Mpc`], the same QP with the same settings, solved by a dual
/// active-set method in `f32` without `std` or a heap: the one the device runs (`mpc` and
/// `mpc:lag` onboard), and the host can run too.
///
/// With the dynamics F_{i+1} = F_i + k̂ T v_i substituted, the QP is in x = [s, v_0 …
/// v_{N-1}] with a constant-structure Hessian (tridiagonal in v plus k̂² T² w_F LᵀL, L the
/// lower triangle of ones; the slack decoupled) and 5N + 1 bounds. Each period it factors
/// H, takes the unconstrained plan (the slack's bound s ≥ 0 held active from the start,
/// its multiplier λ), and returns it when every bound holds: the closed-form path. Else
/// it adds the most violated bound (scaled by its tolerance) and steps, dropping a bound
/// whose multiplier would turn negative, until every bound holds to its tolerance
/// (velocities to 1e-5 v_max, forces to 1e-6 F_max) or 4 (N + 1) steps have been taken.
///
/// Inputs, output and fallback are those of [`crate::Mpc`]: the same clamps of k̂, the
/// target and the measured force, the command within ±v_max and dv_max of the previous
/// one, and [`MpcSettings::safe_command_mm_s`] when the inputs or the solve are unusable
/// (counted by [`fallbacks`](Self::fallbacks)). `update` never panics. The horizon is at
/// most [`ACTIVE_SET_MAX_HORIZON_STEPS`]; the wall-clock limit (`solver_time_limit_s`)
/// and `max_solver_iterations` are clarabel's and unused here.
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{ActiveSetMpc, MpcSettings};
/// let mut mpc = ActiveSetMpc::new(MpcSettings::default()).unwrap();
/// let preview = [5.0; 20];
/// let target = Target { force_n: 5.0, preview_n: &preview };
/// // 3 N short from rest on a soft object: the velocity-change bound holds the first move
/// // to dv_max = 50 mm/s.
/// let v = mpc.update(&Sample::new(0.0, 2.0, 0.0), &target, 0.5);
/// assert!((v - 50.0).abs() < 1e-3);
/// assert_eq!((mpc.fallbacks(), mpc.qp_solves()), (0, 1));
/// assert!(ActiveSetMpc::new(MpcSettings { horizon_steps: 30, ..Default::default() }).is_err());
/// ```
#[derive(Clone)]
pub struct ActiveSetMpc {
    settings: MpcSettings,
    previous_command_mm_s: f64,
    planned_velocities_mm_s: [f32; ACTIVE_SET_MAX_HORIZON_STEPS],
    planned_steps: usize,
    fallbacks: u64,
    qp_solves: u64,
    last_active_set_steps: u32,
    workspace: Workspace,
}

impl core::fmt::Debug for ActiveSetMpc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ActiveSetMpc")
            .field("settings", &self.settings)
            .field("previous_command_mm_s", &self.previous_command_mm_s)
            .field("fallbacks", &self.fallbacks)
            .field("qp_solves", &self.qp_solves)
            .finish_non_exhaustive()
    }
}

impl ActiveSetMpc {
    /// A controller with validated settings, at rest; a horizon over
    /// [`ACTIVE_SET_MAX_HORIZON_STEPS`] is refused naming `horizon_steps`.
    pub fn new(settings: MpcSettings) -> Result<Self, ControllerError> {
        settings.validate()?;
        SettingError::require(
            settings.horizon_steps <= ACTIVE_SET_MAX_HORIZON_STEPS,
            "horizon_steps",
            settings.horizon_steps as f64,
            "must be at most 20 for the active-set MPC (its matrices are fixed-size: the device's RAM)",
        )?;
        Ok(Self {
            settings,
            previous_command_mm_s: 0.0,
            planned_velocities_mm_s: [0.0; ACTIVE_SET_MAX_HORIZON_STEPS],
            planned_steps: 0,
            fallbacks: 0,
            qp_solves: 0,
            last_active_set_steps: 0,
            workspace: Workspace::new(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// How many updates fell back to the safe command since construction.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    /// How many updates since construction needed active-set steps (a bound was active);
    /// the others took the unconstrained plan.
    pub fn qp_solves(&self) -> u64 {
        self.qp_solves
    }

    /// The last command returned, in mm/s (v_{-1} of the next plan).
    pub fn previous_command_mm_s(&self) -> f64 {
        self.previous_command_mm_s
    }

    /// Makes `command_mm_s` the previous command v_{-1} of the next plan: a replay of a
    /// recorded trace (each period planned from the command the recording sent), or a
    /// bumpless take-over from another controller.
    ///
    /// ```
    /// use adaptigrip_core::{Controller, Sample, Target};
    /// let mut mpc = adaptigrip_controllers::ActiveSetMpc::new(Default::default()).unwrap();
    /// mpc.set_previous_command_mm_s(80.0);
    /// // On target at rest, the plan still moves at most dv_max = 50 mm/s from 80 mm/s.
    /// assert!(mpc.update(&Sample::new(0.0, 2.0, 0.0), &Target::now(2.0), 1.0) >= 30.0);
    /// ```
    pub fn set_previous_command_mm_s(&mut self, command_mm_s: f64) {
        self.previous_command_mm_s = command_mm_s;
    }

    /// The active-set steps (bounds added or dropped) of the last update: its cost beyond
    /// the closed-form plan.
    pub fn last_active_set_steps(&self) -> u32 {
        self.last_active_set_steps
    }

    /// The velocities v_0..v_{N-1} of the last plan, in mm/s (empty after a fallback).
    pub fn planned_velocities_mm_s(&self) -> &[f32] {
        &self.planned_velocities_mm_s[..self.planned_steps]
    }

    /// Builds H and g of this period, factors H and sets the unconstrained plan with the
    /// slack's bound active; false if H is not positive definite in `f32`.
    fn start(&mut self, period: &Period, target: &Target<'_>) -> bool {
        let s = &self.settings;
        let n = period.n;
        let (w_f, w_v, w_dv) = (
            s.force_weight_per_n2 as f32,
            s.velocity_weight_s2_per_mm2 as f32,
            s.velocity_change_weight_s2_per_mm2 as f32,
        );
        let a = period.gain;
        let f_max = period.max_force_n;
        let ws = &mut self.workspace;
        // H of the velocities (rows and columns 1..=N): 2 w_F a² LᵀL + 2 w_v I + 2 w_dv DᵀD,
        // (LᵀL)_jk = N − max(j, k); its lower triangle, factored in place.
        let c = &mut ws.j;
        for j in 0..n {
            let row = &mut c[1 + j];
            row[0] = 0.0;
            row[1..=1 + j].fill(2.0 * w_f * a * a * (n - j) as f32);
            let changes = if j + 1 < n { 2.0 } else { 1.0 };
            row[1 + j] += 2.0 * w_v + 2.0 * changes * w_dv;
            if j > 0 {
                row[j] -= 2.0 * w_dv;
            }
            row[2 + j..].fill(0.0);
        }
        c[0].fill(0.0);
        c[0][0] = 2.0 * w_f;
        for j in 0..=n {
            let row_j = &mut c[j];
            let d = row_j[j] - dot(&row_j[..j], &row_j[..j]);
            if !(d.is_finite() && d > 0.0) {
                return false;
            }
            let d = libm::sqrtf(d);
            row_j[j] = d;
            let (upper, lower) = c.split_at_mut(j + 1);
            let row_j = &upper[j];
            for row_i in lower[..n - j].iter_mut() {
                row_i[j] = (row_i[j] - dot(&row_i[..j], &row_j[..j])) / d;
            }
        }
        // -g of the velocities: -2 w_F a Σ_{i ≥ j} (F_0 − F_d,i+1) + 2 w_dv v_prev δ_j0; the
        // plan is H⁻¹(−g) by the two triangular solves (the second by columns of Lᵀ, which
        // are L's rows).
        let x = &mut ws.x;
        let mut tail = 0.0;
        for j in (0..n).rev() {
            tail += period.force_n - (target.force_at_step_n(j + 1) as f32).clamp(0.0, f_max);
            x[1 + j] = -2.0 * w_f * a * tail;
        }
        x[1] += 2.0 * w_dv * period.previous_command_mm_s;
        for i in 1..=n {
            x[i] = (x[i] - dot(&c[i][1..i], &x[1..i])) / c[i][i];
        }
        for i in (1..=n).rev() {
            x[i] /= c[i][i];
            let xi = x[i];
            for (xm, lm) in x[1..i].iter_mut().zip(&c[i][1..i]) {
                *xm -= lm * xi;
            }
        }
        // The slack at its bound, s = 0, with multiplier λ (the cost's slope there).
        x[0] = 0.0;
        ws.active[0] = period.bounds() as u16 - 1;
        ws.multipliers[0] = s.force_limit_penalty_per_n as f32;
        ws.active_count = 1;
        x[..=n].iter().all(|v| v.is_finite())
    }

    /// J = L⁻ᵀ (by columns: L⁻¹ by rows) in place of L, and R for the slack's bound: the
    /// dual method's start, computed only once a bound is violated.
    fn start_dual(&mut self, n: usize) {
        let ws = &mut self.workspace;
        let (j, row) = (&mut ws.j, &mut ws.z);
        // Row i of L⁻¹ from L X = I: (e_i − Σ_{m<i} L_im X_m) / L_ii, the rows X_m above it
        // already in place.
        for i in 0..=n {
            let (done, rest) = j.split_at_mut(i);
            let li = &mut rest[0];
            row[..=n].fill(0.0);
            row[i] = 1.0;
            for (m, xm) in done.iter().enumerate() {
                let l = li[m];
                for (r, x) in row[..=m].iter_mut().zip(&xm[..=m]) {
                    *r -= l * x;
                }
            }
            let diagonal = li[i];
            for (out, r) in li[..=n].iter_mut().zip(&row[..=n]) {
                *out = r / diagonal;
            }
        }
        // The slack's normal is e_0 and J's row 0 is (1/L_00, 0, …): R = [1/L_00] with
        // nothing to rotate.
        ws.r[0][0] = j[0][0];
    }

    /// The dual active-set iterations from the unconstrained start.
    fn solve_constrained(&mut self, period: &Period) -> Solve {
        let n = period.n;
        let variables = n + 1;
        let step_limit = 4 * variables as u32;
        let mut steps = 0;
        let mut dual_ready = false;
        loop {
            // The most violated bound, each scaled by its tolerance.
            let ws = &mut self.workspace;
            period.values(&ws.x, &mut ws.values);
            let mut worst: Option<(usize, f32)> = None;
            for index in 0..period.bounds() {
                let scaled = ws.values[index] / period.tolerance(period.bound(index));
                if scaled < -1.0
                    && worst.is_none_or(|(_, w)| scaled < w)
                    && !ws.active[..ws.active_count].contains(&(index as u16))
                {
                    worst = Some((index, scaled));
                }
            }
            let Some((added, _)) = worst else {
                return if steps == 0 {
                    Solve::Unconstrained
                } else {
                    Solve::Constrained(steps)
                };
            };
            if !dual_ready {
                self.start_dual(n);
                dual_ready = true;
            }
            let bound = period.bound(added);
            let ws = &mut self.workspace;
            let (first, end) = period.normal(bound, &mut ws.normal);
            let mut multiplier = 0.0_f32;
            // Step toward the added bound, dropping active ones whose multipliers reach 0,
            // until it holds (a full step) and joins the active set.
            loop {
                steps += 1;
                if steps > step_limit {
                    return Solve::Failed;
                }
                let ws = &mut self.workspace;
                let q = ws.active_count;
                // d = Jᵀ n⁺ over the normal's nonzero entries.
                for col in 0..variables {
                    ws.d[col] = dot(&ws.j[col][first..end], &ws.normal[first..end]);
                }
                let norm_d = dot(&ws.d[..variables], &ws.d[..variables]);
                let norm_d2 = dot(&ws.d[q..variables], &ws.d[q..variables]);
                // z = J₂ d₂ (the primal step), r = R⁻¹ d₁ (the active multipliers' change,
                // back-substituted by R's columns).
                ws.z[..variables].fill(0.0);
                for col in q..variables {
                    let dc = ws.d[col];
                    for (z, jv) in ws.z[..variables].iter_mut().zip(&ws.j[col][..variables]) {
                        *z += dc * jv;
                    }
                }
                ws.r_step[..q].copy_from_slice(&ws.d[..q]);
                for k in (0..q).rev() {
                    let rk = ws.r_step[k] / ws.r[k][k];
                    ws.r_step[k] = rk;
                    for (r, rv) in ws.r_step[..k].iter_mut().zip(&ws.r[k][..k]) {
                        *r -= rv * rk;
                    }
                }
                // The partial step: the first active multiplier to reach 0.
                let mut partial: Option<(usize, f32)> = None;
                for i in 0..q {
                    if ws.r_step[i] > 0.0 {
                        let t = ws.multipliers[i] / ws.r_step[i];
                        if partial.is_none_or(|(_, best)| t < best) {
                            partial = Some((i, t));
                        }
                    }
                }
                // The full step: the added bound's value to 0 (nᵀz = |d₂|²).
                let value = period.value(bound, &ws.x);
                // NaN counts as dependent: no full step is taken on it.
                let dependent =
                    norm_d2.partial_cmp(&(1e-10 * norm_d)) != Some(core::cmp::Ordering::Greater);
                let full = (!dependent).then(|| -value / norm_d2);
                let (t, drop) = match (full, partial) {
                    (None, None) => return Solve::Failed,
                    (Some(full), Some((k, t1))) if t1 < full => (t1, Some(k)),
                    (Some(full), _) => (full.max(0.0), None),
                    (None, Some((k, t1))) => (t1, Some(k)),
                };
                if !t.is_finite() {
                    return Solve::Failed;
                }
                if !dependent {
                    for row in 0..variables {
                        ws.x[row] += t * ws.z[row];
                    }
                }
                for i in 0..q {
                    ws.multipliers[i] -= t * ws.r_step[i];
                }
                multiplier += t;
                match drop {
                    None => {
                        Self::add(ws, variables, added, multiplier);
                        break;
                    }
                    Some(k) => Self::drop(ws, variables, k),
                }
            }
        }
    }

    /// Adds the bound whose d = Jᵀ n⁺ is in the workspace: Givens rotations of J's trailing
    /// columns fold d₂ into one entry, which with d₁ is R's new column.
    fn add(ws: &mut Workspace, variables: usize, bound: usize, multiplier: f32) {
        let q = ws.active_count;
        for col in (q + 1..variables).rev() {
            let (a, b) = (ws.d[col - 1], ws.d[col]);
            if b == 0.0 {
                continue;
            }
            let h = libm::hypotf(a, b);
            let (cos, sin) = (a / h, b / h);
            ws.d[col - 1] = h;
            ws.d[col] = 0.0;
            let (left, right) = ws.j.split_at_mut(col);
            rotate(
                &mut left[col - 1][..variables],
                &mut right[0][..variables],
                cos,
                sin,
            );
        }
        ws.r[q][..=q].copy_from_slice(&ws.d[..=q]);
        ws.active[q] = bound as u16;
        ws.multipliers[q] = multiplier;
        ws.active_count = q + 1;
    }

    /// Drops active bound `k`: its column leaves R, and rotations of R's rows (and J's
    /// columns with them) restore the triangle.
    fn drop(ws: &mut Workspace, variables: usize, k: usize) {
        let q = ws.active_count;
        for col in k..q - 1 {
            ws.r[col] = ws.r[col + 1];
            ws.active[col] = ws.active[col + 1];
            ws.multipliers[col] = ws.multipliers[col + 1];
        }
        for c in k..q - 1 {
            let (a, b) = (ws.r[c][c], ws.r[c][c + 1]);
            if b == 0.0 {
                continue;
            }
            let h = libm::hypotf(a, b);
            let (cos, sin) = (a / h, b / h);
            for column in ws.r[c..q - 1].iter_mut() {
                let (p, r) = (column[c], column[c + 1]);
                column[c] = cos * p + sin * r;
                column[c + 1] = -sin * p + cos * r;
            }
            ws.r[c][c + 1] = 0.0;
            let (left, right) = ws.j.split_at_mut(c + 1);
            rotate(
                &mut left[c][..variables],
                &mut right[0][..variables],
                cos,
                sin,
            );
        }
        ws.active_count = q - 1;
    }

    /// This period's plan's v_0, or `None` when no usable plan came out.
    fn plan(&mut self, force_n: f64, target: &Target<'_>, stiffness_n_per_mm: f64) -> Option<f64> {
        let s = self.settings;
        let k = stiffness_n_per_mm.clamp(s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm);
        let f_max = s.max_force_n;
        let force_n = force_n.clamp(-FORCE_CLIP_FACTOR * f_max, FORCE_CLIP_FACTOR * f_max);
        let period = Period {
            n: s.horizon_steps,
            gain: (k * s.period_s) as f32,
            force_n: force_n as f32,
            headroom_n: (f_max - force_n) as f32,
            previous_command_mm_s: self.previous_command_mm_s as f32,
            max_velocity_mm_s: s.max_velocity_mm_s as f32,
            max_change_mm_s: s.max_velocity_change_mm_s as f32,
            max_force_n: f_max as f32,
        };
        self.planned_steps = 0;
        self.last_active_set_steps = 0;
        if !self.start(&period, target) {
            return None;
        }
        match self.solve_constrained(&period) {
            Solve::Unconstrained => {}
            Solve::Constrained(steps) => {
                self.qp_solves += 1;
                self.last_active_set_steps = steps;
            }
            Solve::Failed => {
                self.qp_solves += 1;
                return None;
            }
        }
        let n = period.n;
        let plan = &self.workspace.x[1..=n];
        if !plan.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.planned_velocities_mm_s[..n].copy_from_slice(plan);
        self.planned_steps = n;
        Some(f64::from(plan[0]))
    }
}

impl Controller for ActiveSetMpc {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let force_n = sample.force_n;
        let planned = if self.settings.usable(force_n, target, stiffness_n_per_mm) {
            self.plan(force_n, target, stiffness_n_per_mm)
        } else {
            None
        };
        let command = match planned {
            Some(v0) => self
                .settings
                .bounded_command_mm_s(self.previous_command_mm_s, v0),
            None => {
                self.fallbacks += 1;
                self.planned_steps = 0;
                self.settings
                    .safe_command_mm_s(self.previous_command_mm_s, force_n)
            }
        };
        self.previous_command_mm_s = command;
        command
    }

    fn period_s(&self) -> Option<f64> {
        Some(self.settings.period_s)
    }

    fn reset(&mut self) {
        self.previous_command_mm_s = 0.0;
        self.planned_steps = 0;
    }

    fn preview_steps(&self) -> usize {
        self.settings.horizon_steps
    }
}
