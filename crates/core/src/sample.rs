//! Measurements and force targets.

/// One measurement of the gripper, taken once per control period.
///
/// `true_stiffness_n_per_mm` is ground truth that only a simulated plant knows. It exists for
/// metrics and for the oracle estimator used in tests; a real estimator must not read it, and
/// a hardware plant always leaves it `None`.
///
/// ```
/// use adaptigrip_core::Sample;
/// let s = Sample::new(0.01, 1.5, 0.2).with_tangential_force(0.3);
/// assert_eq!(s.force_n, 1.5);
/// assert!(s.is_finite());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Sample {
    /// Time since the plant started, in seconds.
    pub time_s: f64,
    /// Normal (grasp) force on the object, in newtons.
    pub force_n: f64,
    /// Finger position (closing is positive), in millimetres.
    pub position_mm: f64,
    /// Tangential force in the contact plane (what the Coulomb planner needs), in newtons.
    pub tangential_force_n: f64,
    /// Ground-truth generalized stiffness, in N/mm; simulation only.
    pub true_stiffness_n_per_mm: Option<f64>,
}

impl Sample {
    /// A sample with no tangential force and no ground truth.
    ///
    /// ```
    /// let s = adaptigrip_core::Sample::new(0.0, 2.0, 1.0);
    /// assert_eq!(s.tangential_force_n, 0.0);
    /// assert_eq!(s.true_stiffness_n_per_mm, None);
    /// ```
    pub fn new(time_s: f64, force_n: f64, position_mm: f64) -> Self {
        Self {
            time_s,
            force_n,
            position_mm,
            tangential_force_n: 0.0,
            true_stiffness_n_per_mm: None,
        }
    }

    /// The same sample with a tangential force, in newtons.
    ///
    /// ```
    /// let s = adaptigrip_core::Sample::new(0.0, 2.0, 1.0).with_tangential_force(0.5);
    /// assert_eq!(s.tangential_force_n, 0.5);
    /// ```
    pub fn with_tangential_force(mut self, tangential_force_n: f64) -> Self {
        self.tangential_force_n = tangential_force_n;
        self
    }

    /// The same sample carrying the ground-truth stiffness, in N/mm (simulated plants only).
    ///
    /// ```
    /// let s = adaptigrip_core::Sample::new(0.0, 2.0, 1.0).with_true_stiffness(0.8);
    /// assert_eq!(s.true_stiffness_n_per_mm, Some(0.8));
    /// ```
    pub fn with_true_stiffness(mut self, stiffness_n_per_mm: f64) -> Self {
        self.true_stiffness_n_per_mm = Some(stiffness_n_per_mm);
        self
    }

    /// The first measured quantity that is NaN or infinite, by name, with its value.
    ///
    /// ```
    /// let s = adaptigrip_core::Sample::new(0.0, f64::NAN, 1.0);
    /// assert_eq!(s.first_non_finite().map(|(name, _)| name), Some("force_n"));
    /// ```
    pub fn first_non_finite(&self) -> Option<(&'static str, f64)> {
        [
            ("time_s", self.time_s),
            ("force_n", self.force_n),
            ("position_mm", self.position_mm),
            ("tangential_force_n", self.tangential_force_n),
        ]
        .into_iter()
        .find(|(_, v)| !v.is_finite())
    }

    /// Whether every measured quantity is finite.
    ///
    /// ```
    /// assert!(!adaptigrip_core::Sample::new(0.0, 1.0, f64::INFINITY).is_finite());
    /// ```
    pub fn is_finite(&self) -> bool {
        self.first_non_finite().is_none()
    }
}

/// What the controller is asked to reach this period.
///
/// `preview_n[i]` is the target force at `t + (i + 1) T`, as far as the reference can tell;
/// it is empty for controllers that need no preview (the PI) and filled for the MPC.
///
/// ```
/// use adaptigrip_core::Target;
/// let preview = [2.0, 2.1];
/// let target = Target { force_n: 1.9, preview_n: &preview };
/// assert_eq!(target.force_at_step_n(0), 1.9);
/// assert_eq!(target.force_at_step_n(2), 2.1);
/// assert_eq!(target.force_at_step_n(9), 2.1); // past the preview: hold the last value
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target<'a> {
    /// Target force now, in newtons.
    pub force_n: f64,
    /// Target force over the next periods, in newtons.
    pub preview_n: &'a [f64],
}

impl<'a> Target<'a> {
    /// A target without preview.
    ///
    /// ```
    /// let t = adaptigrip_core::Target::now(3.0);
    /// assert!(t.preview_n.is_empty());
    /// ```
    pub fn now(force_n: f64) -> Self {
        Self {
            force_n,
            preview_n: &[],
        }
    }

    /// Target force `steps` periods ahead (0 = now), holding the last known value beyond the
    /// preview.
    ///
    /// ```
    /// assert_eq!(adaptigrip_core::Target::now(3.0).force_at_step_n(5), 3.0);
    /// ```
    pub fn force_at_step_n(&self, steps: usize) -> f64 {
        if steps == 0 {
            return self.force_n;
        }
        match self.preview_n.get(steps - 1) {
            Some(f) => *f,
            None => self.preview_n.last().copied().unwrap_or(self.force_n),
        }
    }

    /// Target force `steps` periods ahead for a fractional `steps` >= 0, linearly interpolated
    /// between [`force_at_step_n`](Self::force_at_step_n) values (what a controller that
    /// reads the plan a lag ahead needs).
    ///
    /// ```
    /// let preview = [2.0, 4.0];
    /// let t = adaptigrip_core::Target { force_n: 1.0, preview_n: &preview };
    /// assert_eq!(t.force_at_step(0.5), 1.5);
    /// assert_eq!(t.force_at_step(1.25), 2.5);
    /// assert_eq!(t.force_at_step(9.0), 4.0);
    /// ```
    pub fn force_at_step(&self, steps: f64) -> f64 {
        let steps = if steps.is_finite() {
            steps.max(0.0)
        } else {
            0.0
        };
        let whole = libm::floor(steps);
        let w = steps - whole;
        let n = whole as usize;
        let a = self.force_at_step_n(n);
        let b = self.force_at_step_n(n.saturating_add(1));
        a + w * (b - a)
    }
}
