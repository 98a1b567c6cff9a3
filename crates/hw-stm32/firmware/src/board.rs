//! The real board, on `stm32f4xx-hal`: clocks from the 8 MHz crystal through the PLL to
//! 168 MHz, TIM2's update interrupt as the 1 kHz tick, USART1 (PA9 TX, PA10 RX, AF7) with its
//! receive interrupt, a load-cell amplifier on ADC1 (PA0 normal force, PA1 tangential force),
//! a quadrature encoder on TIM3 (PA6/PA7) in encoder mode, an H-bridge on TIM4's PWM (PB6
//! closes, PB7 opens) at 20 kHz, and the DWT cycle counter for the control step's cost. Every
//! conversion is one function with its constants in units; a port to another sensor or motor
//! changes those (see README.md).
//!
//! Why this HAL: `stm32f4xx-hal` is the maintained HAL of this family (stm32-rs), blocking and
//! interrupt-driven without an async runtime, which fits a loop that must finish a step in
//! one tick; `embassy-stm32` would bring an executor the firmware core does not need.

use crate::{received, ticked, BAUD, CPU_HZ, TICK_HZ};
use adaptigrip_hw_stm32::firmware::{Board, SensorReading};
use core::cell::RefCell;
use cortex_m::interrupt::Mutex;
use stm32f4xx_hal::adc::config::{AdcConfig, SampleTime};
use stm32f4xx_hal::adc::Adc;
use stm32f4xx_hal::gpio::{Analog, PA0, PA1};
use stm32f4xx_hal::pac::{self, interrupt, Interrupt, ADC1, TIM2, TIM3, TIM4, USART1};
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::qei::Qei;
use stm32f4xx_hal::rcc::Config;
use stm32f4xx_hal::serial::{Rx, Serial, Tx};
use stm32f4xx_hal::timer::{CounterHz, Event, PwmChannel};

/// The board's crystal (HSE), in Hz.
const HSE_HZ: u32 = 8_000_000;
/// Force sensor: newtons per ADC count (12 bit, 3.3 V full scale; a 20 N amplifier range).
const FORCE_N_PER_COUNT: f32 = 20.0 / 4095.0;
/// Force sensor zero offset, in counts (the amplifier's output at 0 N).
const FORCE_ZERO_COUNTS: f32 = 0.0;
/// Encoder: finger travel per quadrature count, in mm (a 0.5 mm lead screw, 500 lines x 4).
const MM_PER_COUNT: f32 = 0.5 / 2000.0;
/// Motor PWM frequency, in Hz (above hearing, within the H-bridge's switching rating).
const PWM_HZ: u32 = 20_000;

/// The tick timer, owned by its interrupt once set up.
static TICK_TIMER: Mutex<RefCell<Option<CounterHz<TIM2>>>> = Mutex::new(RefCell::new(None));
/// USART1's receiver, owned by its interrupt once set up.
static UART_RX: Mutex<RefCell<Option<Rx<USART1>>>> = Mutex::new(RefCell::new(None));

/// USART1's transmitter.
pub struct Port {
    tx: Tx<USART1>,
}

impl Port {
    /// Writes `byte` if the transmitter takes it now.
    pub fn try_write(&mut self, byte: u8) -> bool {
        use embedded_hal_nb::serial::Write;
        self.tx.write(byte).is_ok()
    }
}

/// The board's sensors and motor.
pub struct Stm32Board {
    adc: Adc<ADC1>,
    force_pin: PA0<Analog>,
    tangential_pin: PA1<Analog>,
    encoder: Qei<TIM3>,
    encoder_last: u16,
    encoder_counts: i32,
    close: PwmChannel<TIM4, 0>,
    open: PwmChannel<TIM4, 1>,
}

/// Sets up the clock tree (168 MHz from the PLL), the peripherals and the tick, motor off.
pub fn init() -> (Stm32Board, Port) {
    let dp = pac::Peripherals::take().expect("taken once, at boot");
    let mut cp = cortex_m::Peripherals::take().expect("taken once, at boot");
    // SYSCLK 168 MHz (the F405's maximum), APB1 42 MHz (its maximum; timers 84 MHz), APB2
    // 84 MHz (USART1, ADC1), from the crystal through the PLL.
    let mut rcc = dp.RCC.freeze(
        Config::hse(HSE_HZ.Hz())
            .sysclk(CPU_HZ.Hz())
            .hclk(CPU_HZ.Hz())
            .pclk1(42.MHz())
            .pclk2(84.MHz()),
    );
    // The control step's cost, in CPU cycles.
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();

    let gpioa = dp.GPIOA.split(&mut rcc);
    let gpiob = dp.GPIOB.split(&mut rcc);

    let serial: Serial<USART1> = dp
        .USART1
        .serial((gpioa.pa9, gpioa.pa10), BAUD.bps(), &mut rcc)
        .expect("115200 8N1 is a valid configuration at 84 MHz");
    let (tx, mut rx) = serial.split();
    rx.listen();
    cortex_m::interrupt::free(|cs| UART_RX.borrow(cs).replace(Some(rx)));

    let mut tick = dp.TIM2.counter_hz(&mut rcc);
    tick.start(TICK_HZ.Hz())
        .expect("1 kHz is within TIM2's range");
    tick.listen(Event::Update);
    cortex_m::interrupt::free(|cs| TICK_TIMER.borrow(cs).replace(Some(tick)));

    let (_pwm, (ch1, ch2, ..)) = dp.TIM4.pwm_hz(PWM_HZ.Hz(), &mut rcc);
    let mut close = ch1.with(gpiob.pb6);
    let mut open = ch2.with(gpiob.pb7);
    close.set_duty(0);
    open.set_duty(0);
    close.enable();
    open.enable();

    let encoder = Qei::new(dp.TIM3, (gpioa.pa6, gpioa.pa7), &mut rcc);
    let adc = Adc::new(dp.ADC1, true, AdcConfig::default(), &mut rcc);

    // SAFETY: the handlers below own what they touch (moved into their statics above).
    unsafe {
        cortex_m::peripheral::NVIC::unmask(Interrupt::USART1);
        cortex_m::peripheral::NVIC::unmask(Interrupt::TIM2);
    }
    let encoder_last = encoder.count();
    let board = Stm32Board {
        adc,
        force_pin: gpioa.pa0.into_analog(),
        tangential_pin: gpioa.pa1.into_analog(),
        encoder,
        encoder_last,
        encoder_counts: 0,
        close,
        open,
    };
    (board, Port { tx })
}

/// CPU cycles from the DWT cycle counter (CYCCNT, wrapping at 2^32: 25.6 s at 168 MHz; a
/// step's cost is a difference of two readings).
pub fn cycles() -> u32 {
    cortex_m::peripheral::DWT::cycle_count()
}

fn counts_to_n(counts: u16) -> f32 {
    (counts as f32 - FORCE_ZERO_COUNTS) * FORCE_N_PER_COUNT
}

impl Board for Stm32Board {
    fn read_sensors(&mut self) -> SensorReading {
        let now = self.encoder.count();
        self.encoder_counts += now.wrapping_sub(self.encoder_last) as i16 as i32;
        self.encoder_last = now;
        let force = self.adc.convert(&self.force_pin, SampleTime::Cycles_84);
        let tangential = self
            .adc
            .convert(&self.tangential_pin, SampleTime::Cycles_84);
        SensorReading {
            force_n: counts_to_n(force),
            tangential_force_n: counts_to_n(tangential),
            position_mm: self.encoder_counts as f32 * MM_PER_COUNT,
        }
    }

    fn set_motor_duty(&mut self, duty: f32) {
        let duty = if duty.is_finite() {
            duty.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let max = self.close.get_max_duty();
        let compare = (duty.abs() * max as f32) as u16;
        let (close, open) = if duty >= 0.0 {
            (compare, 0)
        } else {
            (0, compare)
        };
        self.close.set_duty(close);
        self.open.set_duty(open);
    }
}

#[interrupt]
fn TIM2() {
    cortex_m::interrupt::free(|cs| {
        if let Some(timer) = TICK_TIMER.borrow(cs).borrow_mut().as_mut() {
            timer.clear_all_flags();
        }
    });
    ticked();
}

#[interrupt]
fn USART1() {
    use embedded_hal_nb::serial::Read;
    cortex_m::interrupt::free(|cs| {
        if let Some(rx) = UART_RX.borrow(cs).borrow_mut().as_mut() {
            // Every byte waiting; an overrun or framing error drops the byte, which the
            // framing's CRC then catches.
            while let Ok(byte) = rx.read() {
                received(byte);
            }
        }
    });
}

/// Nothing waits for the main loop beyond the tick and USART1's bytes.
pub fn poll() {}

/// No input of its own waits for [`poll`].
pub fn input_waiting(_cs: &cortex_m::interrupt::CriticalSection) -> bool {
    false
}
