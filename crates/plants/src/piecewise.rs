//! A piecewise-linear (typically stiffening) spring.

use crate::error::invalid;
use crate::physical::{check_parameter, sanitize_compression, sanitize_output, MAX_COMPRESSION_MM};
use crate::{ObjectModel, PlantsError};

/// A piecewise-linear spring: stiffness k_0 on 0 < x < b_1, k_i on b_i <= x < b_{i+1}, and
/// k_n beyond the last breakpoint b_n; the force is continuous,
/// F(x) = F(b_i) + k_i (x - b_i) on segment i (b_0 = 0, F(0) = 0), 0 for x <= 0. Stateless
/// and time-invariant. Stiffening (ascending k_i) is the usual case (a soft cover over a
/// hard core, a foam closing its cells) but not required: every k_i > 0 keeps F strictly
/// increasing.
///
/// At a breakpoint the tangent stiffness jumps; the plant probes the incremental one-period
/// stiffness in the direction of motion, so it reports the segment the finger moves into.
///
/// ```
/// use adaptigrip_plants::{ObjectModel, PiecewiseObject};
/// let o = PiecewiseObject::new(vec![1.0, 2.0], vec![0.5, 2.0, 6.0]).unwrap();
/// assert_eq!(o.probe(0.0, 0.01, 0.5), 0.25); // 0.5 * 0.5
/// assert_eq!(o.probe(0.0, 0.01, 1.5), 1.5);  // 0.5 + 2 * 0.5
/// assert_eq!(o.probe(0.0, 0.01, 3.0), 8.5);  // 0.5 + 2 + 6 * 1
/// assert_eq!(o.stiffness_at(1.5), 2.0);
/// let err = PiecewiseObject::new(vec![2.0, 1.0], vec![1.0; 3]).unwrap_err();
/// assert!(err.to_string().contains("breakpoints_mm") && err.to_string().contains("ascending"));
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct PiecewiseObject {
    breakpoints_mm: Vec<f64>,
    stiffness_n_per_mm: Vec<f64>,
    /// F(b_i) at the start of each segment (0 for the first), in N.
    segment_force_n: Vec<f64>,
}

impl PiecewiseObject {
    /// A spring with breakpoints `breakpoints_mm` (mm; each finite, > 0, <= 1e6, strictly
    /// ascending; may be empty: a linear spring) and segment stiffnesses `stiffness_n_per_mm`
    /// (N/mm; exactly one more entry than breakpoints, each finite and in [1e-9, 1e9]). The
    /// error names the vector and the rule it breaks, with the offending value (or the
    /// length).
    pub fn new(
        breakpoints_mm: Vec<f64>,
        stiffness_n_per_mm: Vec<f64>,
    ) -> Result<Self, PlantsError> {
        if stiffness_n_per_mm.len() != breakpoints_mm.len() + 1 {
            return Err(invalid(
                "stiffness_n_per_mm",
                stiffness_n_per_mm.len() as f64,
                "must have exactly one more entry than breakpoints_mm (length given)",
            ));
        }
        for &b in &breakpoints_mm {
            if !(b.is_finite() && b > 0.0 && b <= MAX_COMPRESSION_MM) {
                return Err(invalid(
                    "breakpoints_mm",
                    b,
                    "every entry must be finite, > 0 and <= 1e6",
                ));
            }
        }
        for pair in breakpoints_mm.windows(2) {
            if pair[1] <= pair[0] {
                return Err(invalid(
                    "breakpoints_mm",
                    pair[1],
                    "must be strictly ascending (entry not above the one before it)",
                ));
            }
        }
        for &k in &stiffness_n_per_mm {
            check_parameter("stiffness_n_per_mm", k)?;
        }
        let mut segment_force_n = Vec::with_capacity(stiffness_n_per_mm.len());
        segment_force_n.push(0.0);
        let mut start_mm = 0.0;
        for (i, &b) in breakpoints_mm.iter().enumerate() {
            let previous = segment_force_n[i];
            segment_force_n.push(previous + stiffness_n_per_mm[i] * (b - start_mm));
            start_mm = b;
        }
        Ok(Self {
            breakpoints_mm,
            stiffness_n_per_mm,
            segment_force_n,
        })
    }

    /// The breakpoints b_1..b_n, in mm.
    pub fn breakpoints_mm(&self) -> &[f64] {
        &self.breakpoints_mm
    }

    /// The segment stiffnesses k_0..k_n, in N/mm.
    pub fn stiffnesses_n_per_mm(&self) -> &[f64] {
        &self.stiffness_n_per_mm
    }

    /// The segment holding compression `x` (finite) and its start, in mm.
    fn segment(&self, x: f64) -> (usize, f64) {
        let i = self.breakpoints_mm.partition_point(|&b| b <= x);
        let start_mm = if i == 0 {
            0.0
        } else {
            self.breakpoints_mm[i - 1]
        };
        (i, start_mm)
    }

    /// The force at compression `compression_mm`, in N (0 for x <= 0 and NaN; +inf gives the
    /// force at [`MAX_COMPRESSION_MM`]).
    pub fn force_at(&self, compression_mm: f64) -> f64 {
        let x = sanitize_compression(compression_mm);
        if x <= 0.0 {
            return 0.0;
        }
        let (i, start_mm) = self.segment(x);
        sanitize_output(self.segment_force_n[i] + self.stiffness_n_per_mm[i] * (x - start_mm))
    }

    /// The tangent stiffness at compression `compression_mm`, in N/mm: the stiffness of the
    /// segment holding it (the one starting there at a breakpoint; k_0 at and below 0).
    pub fn stiffness_at(&self, compression_mm: f64) -> f64 {
        let x = sanitize_compression(compression_mm);
        self.stiffness_n_per_mm[self.segment(x).0]
    }
}

impl ObjectModel for PiecewiseObject {
    fn advance(&mut self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(self.clone())
    }

    fn reset(&mut self) {}

    fn probe(&self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }
}
