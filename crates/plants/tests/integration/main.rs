//! Integration tests of adaptigrip-plants, one module per area.

mod families;
mod generalized;
mod physical;
mod plant;
mod presets;
mod ranges;
mod settings;
mod velocity_loop;

use adaptigrip_plants::ObjectModel;

/// Hides an object's analytic stiffness so the plant has to probe it.
pub struct ProbeOnly<O>(pub O);

impl<O: ObjectModel + Clone + 'static> ObjectModel for ProbeOnly<O> {
    fn advance(&mut self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.0.advance(time_s, dt_s, compression_mm)
    }
    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(ProbeOnly(self.0.clone()))
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

/// Relative difference |a - b| / |b|.
pub fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
