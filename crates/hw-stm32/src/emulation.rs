//! A simulated gripper inside the firmware: motor, encoder, force sensor and an object, for the
//! firmware's `emulation` build (run under QEMU) and for host tests of the firmware core.
//!
//! A small model written here rather than a plant from `adaptigrip-plants`, which needs `std`
//! (boxed object models, `rand`'s std RNGs): a DC motor with a first-order speed response, a
//! quantized encoder, and a Hertz-or-linear object in series with the elastic fingertip,
//! sensed with Gaussian noise. f32 throughout, as on the Cortex-M4 FPU.

use crate::firmware::{Board, SensorReading};

/// The emulated object and sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmulatedObject {
    /// Finger travel before contact, in mm.
    pub gap_mm: f32,
    /// Object stiffness, in N/mm (linear) — or, with `hertz`, K in N/mm^1.5.
    pub stiffness: f32,
    /// Whether the object is a Hertz contact (F = K x^1.5) instead of linear.
    pub hertz: bool,
    /// Fingertip pad stiffness in series, in N/mm.
    pub fingertip_n_per_mm: f32,
    /// Standard deviation of the force-sensor noise, in N.
    pub force_noise_n: f32,
    /// Encoder resolution, in mm.
    pub encoder_mm: f32,
    /// Motor no-load speed at full duty, in mm/s.
    pub motor_speed_mm_s: f32,
    /// Motor speed time constant, in s.
    pub motor_time_constant_s: f32,
    /// Simulation step (the firmware's tick), in s.
    pub step_s: f32,
}

impl Default for EmulatedObject {
    /// A 0.5 N/mm linear object 2 mm away, the 8 N/mm fingertip, 0.02 N noise, a 1 µm
    /// encoder, and a 125 mm/s motor with a 5 ms time constant, stepped at 1 kHz.
    fn default() -> Self {
        Self {
            gap_mm: 2.0,
            stiffness: 0.5,
            hertz: false,
            fingertip_n_per_mm: 8.0,
            force_noise_n: 0.02,
            encoder_mm: 0.001,
            motor_speed_mm_s: 125.0,
            motor_time_constant_s: 0.005,
            step_s: 0.001,
        }
    }
}

impl EmulatedObject {
    /// The contact force for a finger `travel_mm` past the gap, in N: the object and the
    /// fingertip share the compression so that both carry the same force (solved by
    /// bisection for Hertz, closed form for linear).
    pub fn force_n(&self, travel_mm: f32) -> f32 {
        let d = travel_mm - self.gap_mm;
        if d <= 0.0 {
            return 0.0;
        }
        let km = self.fingertip_n_per_mm;
        if !self.hertz {
            return d / (1.0 / self.stiffness + 1.0 / km);
        }
        // F = K x_o^1.5 = km (d - x_o): find x_o in [0, d].
        let (mut lo, mut hi) = (0.0f32, d);
        for _ in 0..40 {
            let x = 0.5 * (lo + hi);
            if self.stiffness * x * libm::sqrtf(x) > km * (d - x) {
                hi = x;
            } else {
                lo = x;
            }
        }
        km * (d - 0.5 * (lo + hi))
    }
}

/// Board with an emulated motor, encoder and object.
pub struct EmulatedBoard {
    object: EmulatedObject,
    position_mm: f32,
    velocity_mm_s: f32,
    duty: f32,
    rng: u32,
}

impl EmulatedBoard {
    /// The fingers open at 0 mm; `seed` seeds the sensor noise.
    pub fn new(object: EmulatedObject, seed: u32) -> Self {
        Self {
            object,
            position_mm: 0.0,
            velocity_mm_s: 0.0,
            duty: 0.0,
            rng: seed.max(1),
        }
    }

    /// The true finger position, in mm.
    pub fn position_mm(&self) -> f32 {
        self.position_mm
    }

    /// The true finger velocity, in mm/s.
    pub fn velocity_mm_s(&self) -> f32 {
        self.velocity_mm_s
    }

    /// The true contact force, in N.
    pub fn true_force_n(&self) -> f32 {
        self.object.force_n(self.position_mm)
    }

    /// The last motor duty applied.
    pub fn duty(&self) -> f32 {
        self.duty
    }

    /// xorshift32: a few instructions, no state beyond a word; good enough for sensor noise.
    fn uniform(&mut self) -> f32 {
        let mut x = self.rng;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        self.rng = x;
        ((x >> 8) as f32 + 0.5) / (1u32 << 24) as f32
    }

    fn gaussian(&mut self) -> f32 {
        let (u1, u2) = (self.uniform(), self.uniform());
        libm::sqrtf(-2.0 * libm::logf(u1)) * libm::cosf(2.0 * core::f32::consts::PI * u2)
    }
}

impl Board for EmulatedBoard {
    fn read_sensors(&mut self) -> SensorReading {
        let noise = self.object.force_noise_n * self.gaussian();
        let q = self.object.encoder_mm;
        SensorReading {
            force_n: self.true_force_n() + noise,
            tangential_force_n: 0.0,
            position_mm: libm::roundf(self.position_mm / q) * q,
        }
    }

    /// Applies `duty` for one step: the motor speed relaxes toward `duty` x no-load speed.
    fn set_motor_duty(&mut self, duty: f32) {
        let o = &self.object;
        self.duty = if duty.is_finite() {
            duty.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let target = self.duty * o.motor_speed_mm_s;
        let a = 1.0 - libm::expf(-o.step_s / o.motor_time_constant_s);
        self.velocity_mm_s += (target - self.velocity_mm_s) * a;
        self.position_mm = (self.position_mm + self.velocity_mm_s * o.step_s).max(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_and_hertz_forces_match_their_closed_forms() {
        let linear = EmulatedObject::default();
        // 0.5 in series with 8: 0.4706 N/mm; 3 mm past the 2 mm gap.
        assert!((linear.force_n(5.0) - 3.0 * 0.5 * 8.0 / 8.5).abs() < 1e-5);
        assert_eq!(linear.force_n(1.0), 0.0);
        let hertz = EmulatedObject {
            hertz: true,
            stiffness: 2.0,
            ..linear
        };
        let f = hertz.force_n(4.0);
        // Object compression x_o with 2 x_o^1.5 = f and fingertip f/8: they sum to 2 mm.
        let x_o = libm::powf(f / 2.0, 2.0 / 3.0);
        assert!((x_o + f / 8.0 - 2.0).abs() < 1e-4, "{f} {x_o}");
    }

    #[test]
    fn the_motor_reaches_its_speed_with_the_time_constant() {
        let mut b = EmulatedBoard::new(EmulatedObject::default(), 1);
        for _ in 0..5 {
            b.set_motor_duty(0.4);
        }
        // One time constant: 63 % of 50 mm/s.
        assert!((b.velocity_mm_s() - 50.0 * (1.0 - (-1.0f32).exp())).abs() < 0.1);
        b.set_motor_duty(f32::NAN);
        assert_eq!(b.duty(), 0.0);
    }
}
