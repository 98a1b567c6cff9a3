//! Board glue for the STM32F405: USART1 at 115200 8N1 (PA9 TX, PA10 RX) carries the protocol,
//! a 1 kHz tick paces the loop, a cycle counter measures the control step, and everything
//! else is `adaptigrip_hw_stm32::firmware`. [`run`] runs any `no_std` estimator and
//! controller on it: each image in `src/bin/` (one per combination: `lsm+pi`, `kalman+pi`,
//! `lstm+pi`) is a few lines that build its parts and call it, and so is a user's own image
//! (the template in `examples/firmware-custom/` of the adaptigrip repository).
//!
//! Three builds, one feature each:
//!
//! - **`emulation`** (the default), for QEMU's `netduinoplus2`: the board is `EmulatedBoard`
//!   (a motor, encoder and object simulated inside the firmware), and the glue keeps to what
//!   QEMU models: USART1 and SysTick, written directly (`emulated.rs`). QEMU does not model
//!   the RCC, so nothing may wait on a clock-ready flag; it runs the CPU at 168 MHz, SysTick
//!   paces the tick and counts the cycles. (Under QEMU's TCG the SysTick period stretches with
//!   the host's load, seen here at 1.5 to 2 ms; device time, which every sample and the
//!   watchdog use, stays consistent, only wall time runs slower.)
//! - **`board`**, for a real STM32F405 (`board.rs`, on `stm32f4xx-hal`): the PLL at 168 MHz
//!   from the board's 8 MHz crystal, TIM2's update interrupt as the 1 kHz tick, USART1 with its
//!   receive interrupt, TIM4's PWM for the motor, TIM3 in encoder mode, ADC1 for the force
//!   sensor, and the DWT cycle counter (CYCCNT) for the step cost. It compiles here; it cannot
//!   run under QEMU, which models neither the PLL nor these peripherals.
//! - **`hil`**, hardware in the loop under QEMU: the glue of `emulation`, with the sensors and
//!   the motor on USART2 (QEMU's second serial port) to a plant on the host. Each tick runs
//!   on the host's sample for it and answers the duty it set; without a sample no tick runs,
//!   so the firmware goes in lockstep with the plant (`adaptigrip_deploy::hil`).
#![no_std]

#[cfg(any(
    all(feature = "emulation", feature = "board"),
    all(feature = "emulation", feature = "hil"),
    all(feature = "board", feature = "hil")
))]
compile_error!("features `emulation`, `hil` and `board` are three builds: pick one (`--no-default-features --features board` for a real board, `--features hil` for hardware in the loop)");
#[cfg(not(any(feature = "emulation", feature = "board", feature = "hil")))]
compile_error!(
    "pick a build: feature `emulation` (QEMU, the default), `hil` (QEMU, the plant on the host) or `board` (a real STM32F405)"
);

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};

use adaptigrip_core::{Controller, StiffnessEstimator};
use adaptigrip_hw_stm32::firmware::{
    Board, DeviceParts, Firmware, FirmwareSettings, SensorReading,
};
use cortex_m::interrupt::Mutex;
use heapless::Deque;
use panic_halt as _;

pub use adaptigrip_controllers as controllers;
pub use adaptigrip_core as core_api;
pub use adaptigrip_estimators as estimators;
pub use adaptigrip_hw_stm32 as hw;
pub use cortex_m_rt::entry;

#[cfg(feature = "board")]
mod board;
#[cfg(any(feature = "emulation", feature = "hil"))]
mod emulated;

#[cfg(feature = "board")]
use board as platform;
#[cfg(any(feature = "emulation", feature = "hil"))]
use emulated as platform;

/// CPU clock, in Hz: what the cycle counter counts.
pub const CPU_HZ: u32 = 168_000_000;
/// The loop rate, in Hz.
const TICK_HZ: u32 = 1000;
/// The protocol's baud rate.
const BAUD: u32 = 115_200;

/// 1 kHz ticks since boot, counted by the tick interrupt.
static TICKS: AtomicU32 = AtomicU32::new(0);
/// Bytes received by the USART1 interrupt, waiting for the main loop.
static RX: Mutex<RefCell<Deque<u8, 512>>> = Mutex::new(RefCell::new(Deque::new()));
/// Bytes lost because the main loop fell behind (the queue was full).
static RX_LOST: AtomicU32 = AtomicU32::new(0);

/// Queues a byte the USART1 interrupt received (counted as lost when the queue is full).
fn received(byte: u8) {
    let full = cortex_m::interrupt::free(|cs| RX.borrow(cs).borrow_mut().push_back(byte).is_err());
    if full {
        RX_LOST.fetch_add(1, Ordering::Relaxed);
    }
}

/// Counts one tick (from the tick interrupt).
fn ticked() {
    TICKS.fetch_add(1, Ordering::Relaxed);
}

/// The board with the platform's cycle counter (`Board::cycles`).
struct Timed<B> {
    board: B,
}

impl<B: Board> Board for Timed<B> {
    fn read_sensors(&mut self) -> SensorReading {
        self.board.read_sensors()
    }
    fn set_motor_duty(&mut self, duty: f32) {
        self.board.set_motor_duty(duty)
    }
    fn cycles(&mut self) -> Option<u32> {
        Some(platform::cycles())
    }
    fn cycle_hz(&self) -> u32 {
        CPU_HZ
    }
}

/// Runs the firmware with `parts` (the combination for split and onboard mode) forever:
/// the platform set up (clocks, USART1, the tick), then every tick and every received byte
/// handed to the firmware core, sleeping in between. Call it from the image's `#[entry]`.
pub fn run<E: StiffnessEstimator, C: Controller>(parts: DeviceParts<E, C>) -> ! {
    let (board, mut port) = platform::init();
    let board = Timed { board };
    let mut firmware = Firmware::new(board, FirmwareSettings::default(), parts);

    let mut done: u32 = 0;
    let mut pending_tx: Option<u8> = None;
    loop {
        platform::poll();
        while let Some(byte) =
            cortex_m::interrupt::free(|cs| RX.borrow(cs).borrow_mut().pop_front())
        {
            firmware.receive(byte);
        }
        let ticks = TICKS.load(Ordering::Relaxed);
        while done != ticks {
            done = done.wrapping_add(1);
            firmware.tick(done as u64 * (1_000_000 / TICK_HZ) as u64);
        }
        // Drain as much as the transmitter takes without waiting.
        while let Some(byte) = pending_tx.take().or_else(|| firmware.pop_tx()) {
            if !port.try_write(byte) {
                pending_tx = Some(byte);
                break;
            }
        }
        // Sleep until the next tick or byte, unless work is already waiting (checked with
        // interrupts masked, so an interrupt between the check and `wfi` still wakes it).
        cortex_m::interrupt::free(|cs| {
            let idle = pending_tx.is_none()
                && RX.borrow(cs).borrow().is_empty()
                && !platform::input_waiting(cs)
                && TICKS.load(Ordering::Relaxed) == done;
            if idle {
                cortex_m::asm::wfi();
            }
        });
    }
}

/// The control period the images' parts are built for, in s (10 ticks of 1 ms).
pub const CONTROL_PERIOD_S: f64 = 0.01;

/// The paper's stiffness-scaled PI (K_P = 1/T, K_I = 1/(2T)) for the 10 ms control period.
pub fn paper_pi() -> controllers::StiffnessScaledPi {
    controllers::StiffnessScaledPi::new(controllers::PiSettings::for_period(CONTROL_PERIOD_S))
        .expect("the paper's gains for 10 ms are valid")
}
