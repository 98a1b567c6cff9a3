//! The real board: a load-cell amplifier on ADC1 (PA0 normal force, PA1 tangential force),
//! a quadrature encoder on TIM3 (PA6/PA7, AF2), and an H-bridge driven by TIM4's PWM
//! (PB6 closes, PB7 opens, AF2) at 20 kHz. Every conversion is one function with its
//! constants in units; a port to another sensor or motor changes those (see README.md).
//!
//! Clocks: the core runs on the 16 MHz HSI it boots on, so APB1 timers and the ADC run at
//! 16 MHz; nothing here waits on a PLL.

use adaptigrip_hw_stm32::firmware::{Board, SensorReading};
use core::ptr::{read_volatile, write_volatile};

const RCC_AHB1ENR: *mut u32 = 0x4002_3830 as *mut u32;
const RCC_APB1ENR: *mut u32 = 0x4002_3840 as *mut u32;
const RCC_APB2ENR: *mut u32 = 0x4002_3844 as *mut u32;
const GPIOA: usize = 0x4002_0000;
const GPIOB: usize = 0x4002_0400;
const ADC1: usize = 0x4001_2000;
const TIM3: usize = 0x4000_0400;
const TIM4: usize = 0x4000_0800;

/// Force sensor: newtons per ADC count (12 bit, 3.3 V full scale; a 20 N amplifier range).
const FORCE_N_PER_COUNT: f32 = 20.0 / 4095.0;
/// Force sensor zero offset, in counts (the amplifier's mid-rail output at 0 N).
const FORCE_ZERO_COUNTS: f32 = 0.0;
/// Encoder: finger travel per quadrature count, in mm (a 0.5 mm lead screw, 500 lines x 4).
const MM_PER_COUNT: f32 = 0.5 / 2000.0;
/// PWM period in timer counts (16 MHz / 800 = 20 kHz).
const PWM_PERIOD: u32 = 800;

fn reg(base: usize, offset: usize) -> *mut u32 {
    (base + offset) as *mut u32
}

fn write(r: *mut u32, value: u32) {
    // SAFETY: `r` is a memory-mapped register of this chip (addresses from RM0090).
    unsafe { write_volatile(r, value) }
}

fn read(r: *mut u32) -> u32 {
    // SAFETY: as in `write`.
    unsafe { read_volatile(r) }
}

fn modify(r: *mut u32, clear: u32, set: u32) {
    write(r, (read(r) & !clear) | set);
}

/// Sets pin `pin` of `port` to alternate function `af` (or analog when `af` is None).
fn pin_mode(port: usize, pin: u32, af: Option<u32>) {
    let (mode, shift) = (if af.is_some() { 0b10 } else { 0b11 }, pin * 2);
    modify(reg(port, 0x00), 0b11 << shift, mode << shift);
    if let Some(af) = af {
        let (afr, shift) = if pin < 8 {
            (0x20, pin * 4)
        } else {
            (0x24, (pin - 8) * 4)
        };
        modify(reg(port, afr), 0xf << shift, af << shift);
    }
}

/// The board's sensors and motor.
pub struct Stm32Board {
    encoder_last: u16,
    encoder_counts: i32,
}

impl Stm32Board {
    /// Configures ADC1, TIM3 (encoder) and TIM4 (PWM), motor off.
    pub fn new() -> Self {
        modify(RCC_AHB1ENR, 0, 0b11); // GPIOA, GPIOB
        modify(RCC_APB1ENR, 0, (1 << 1) | (1 << 2)); // TIM3, TIM4
        modify(RCC_APB2ENR, 0, 1 << 8); // ADC1
        pin_mode(GPIOA, 0, None);
        pin_mode(GPIOA, 1, None);
        pin_mode(GPIOA, 6, Some(2));
        pin_mode(GPIOA, 7, Some(2));
        pin_mode(GPIOB, 6, Some(2));
        pin_mode(GPIOB, 7, Some(2));
        // ADC1: 12 bit, single conversions, 84-cycle sampling on channels 0 and 1.
        write(reg(ADC1, 0x0C), (0b100 << 3) | 0b100); // SMPR2
        write(reg(ADC1, 0x08), 1); // CR2: ADON
                                   // TIM3: encoder mode 3 (both edges of both inputs), full 16-bit range.
        write(reg(TIM3, 0x08), 0b011); // SMCR: SMS
        write(reg(TIM3, 0x18), 0b01 | (0b01 << 8)); // CCMR1: CC1S, CC2S = TI1, TI2
        write(reg(TIM3, 0x2C), 0xffff); // ARR
        write(reg(TIM3, 0x00), 1); // CR1: CEN
                                   // TIM4: PWM mode 1 on channels 1 and 2.
        write(reg(TIM4, 0x2C), PWM_PERIOD - 1); // ARR
        write(
            reg(TIM4, 0x18),
            (0b110 << 4) | (1 << 3) | (0b110 << 12) | (1 << 11),
        ); // CCMR1
        write(reg(TIM4, 0x20), 0b1 | (0b1 << 4)); // CCER: CC1E, CC2E
        write(reg(TIM4, 0x34), 0);
        write(reg(TIM4, 0x38), 0);
        write(reg(TIM4, 0x00), (1 << 7) | 1); // CR1: ARPE, CEN
        Self {
            encoder_last: read(reg(TIM3, 0x24)) as u16,
            encoder_counts: 0,
        }
    }

    /// One conversion of ADC1 channel `channel`, in counts.
    fn adc(&mut self, channel: u32) -> u32 {
        write(reg(ADC1, 0x34), channel); // SQR3: first conversion
        modify(reg(ADC1, 0x08), 0, 1 << 30); // SWSTART
        let mut spins = 0;
        while read(reg(ADC1, 0x00)) & (1 << 1) == 0 {
            spins += 1;
            if spins > 10_000 {
                return u32::MAX; // no end of conversion: reported as a NaN force
            }
        }
        read(reg(ADC1, 0x4C)) & 0xfff
    }
}

fn counts_to_n(counts: u32) -> f32 {
    if counts == u32::MAX {
        f32::NAN
    } else {
        (counts as f32 - FORCE_ZERO_COUNTS) * FORCE_N_PER_COUNT
    }
}

impl Board for Stm32Board {
    fn read_sensors(&mut self) -> SensorReading {
        let now = read(reg(TIM3, 0x24)) as u16;
        self.encoder_counts += now.wrapping_sub(self.encoder_last) as i16 as i32;
        self.encoder_last = now;
        SensorReading {
            force_n: counts_to_n(self.adc(0)),
            tangential_force_n: counts_to_n(self.adc(1)),
            position_mm: self.encoder_counts as f32 * MM_PER_COUNT,
        }
    }

    fn set_motor_duty(&mut self, duty: f32) {
        let duty = if duty.is_finite() {
            duty.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let compare = (duty.abs() * PWM_PERIOD as f32) as u32;
        let (close, open) = if duty >= 0.0 {
            (compare, 0)
        } else {
            (0, compare)
        };
        write(reg(TIM4, 0x34), close); // CCR1
        write(reg(TIM4, 0x38), open); // CCR2
    }
}
