//! What a simulated object is: a force response to compression, stepped in time.

/// A deformable object pressed by the finger, as a force response to compression.
///
/// The object knows nothing about the finger, the fingertip, the actuator or the sensor: it is
/// told, once per control period, how far it is squeezed past its contact point and for how
/// long, and answers with the force it pushes back with. [`SimulatedPlant`] composes it with
/// the rest and derives the ground-truth generalized stiffness by perturbing the object's own
/// step ([`probe`](ObjectModel::probe)).
///
/// Contract for implementations: the returned force is finite and >= 0 for every input (0
/// out of contact), and, for a given state, time and step, nondecreasing in the compression
/// (the plant relies on that to solve the series-fingertip equation by bracketing).
///
/// ```
/// use adaptigrip_plants::{LinearObject, ObjectModel};
/// let mut spring = LinearObject::new(2.0).unwrap();
/// assert_eq!(spring.advance(0.01, 0.01, 1.5), 3.0);
/// assert_eq!(spring.advance(0.02, 0.01, -1.0), 0.0); // out of contact
/// assert_eq!(spring.probe(0.03, 0.01, 2.0), 4.0);     // what-if, state unchanged
/// ```
///
/// [`SimulatedPlant`]: crate::SimulatedPlant
pub trait ObjectModel: Send {
    /// Advances the object by `dt_s` to time `time_s` with compression `compression_mm`
    /// (how far the object is squeezed past its contact point; <= 0 means no contact) and
    /// returns the force the object pushes back with, in N (>= 0, 0 out of contact).
    fn advance(&mut self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64;

    /// A copy of the current state (used to probe the incremental stiffness by perturbation).
    fn boxed_clone(&self) -> Box<dyn ObjectModel>;

    /// Back to the untouched state at t = 0.
    fn reset(&mut self);

    /// Optional analytic generalized stiffness at the current state, N/mm (None: the plant
    /// probes by perturbation).
    fn stiffness_n_per_mm(&self) -> Option<f64> {
        None
    }

    /// The force, in N, that [`advance`](ObjectModel::advance) would return from the current
    /// state with these arguments, without changing the state.
    ///
    /// The plant calls it many times per period (to solve the series-fingertip equation and to
    /// probe the stiffness). The provided version advances a [`boxed_clone`]; stateless objects
    /// override it to skip the allocation.
    ///
    /// [`boxed_clone`]: ObjectModel::boxed_clone
    fn probe(&self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.boxed_clone().advance(time_s, dt_s, compression_mm)
    }

    /// Whether the grasp has damaged the object (broken, crushed) since the last
    /// [`reset`](ObjectModel::reset). Provided: never (an object that can break, such as
    /// [`BreakableObject`](crate::BreakableObject), overrides it).
    fn damaged(&self) -> bool {
        false
    }
}

/// A boxed object is an object, so code generic over `impl ObjectModel` takes one built at
/// run time (a scenario file's, the library's) as well as a concrete type.
impl ObjectModel for Box<dyn ObjectModel> {
    fn advance(&mut self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        (**self).advance(time_s, dt_s, compression_mm)
    }
    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        (**self).boxed_clone()
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn stiffness_n_per_mm(&self) -> Option<f64> {
        (**self).stiffness_n_per_mm()
    }
    fn probe(&self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        (**self).probe(time_s, dt_s, compression_mm)
    }
    fn damaged(&self) -> bool {
        (**self).damaged()
    }
}

impl Clone for Box<dyn ObjectModel> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}
