//! Board glue for the STM32F405: USART1 at 115200 8N1 (PA9 TX, PA10 RX) carries the protocol,
//! SysTick paces the 1 kHz loop and counts the control step's cycles, and everything else is
//! `adaptigrip_hw_stm32::firmware`. [`run`] runs any `no_std` estimator and controller on it:
//! each image in `src/bin/` (one per combination: `lsm+pi`, `kalman+pi`, `lstm+pi`) is a
//! few lines that build its parts and call it, and so is a user's own image (the template in
//! `examples/firmware-custom/` of the adaptigrip repository).
//!
//! Registers are written directly (no HAL): the glue needs five of them, and a HAL's clock
//! set-up waits on RCC ready flags that QEMU's `netduinoplus2` does not model. The core runs
//! on the 16 MHz HSI oscillator that the chip starts on; QEMU models the machine's CPU clock
//! as 168 MHz, so the emulation build programs SysTick for that. (Under QEMU's TCG the SysTick
//! period stretches with the host's load, seen here at 1.5 to 2 ms; device time, which every
//! sample and the watchdog use, stays consistent, only wall time runs slower.)
//!
//! With the `emulation` feature (the default) the board is `EmulatedBoard`: a motor, encoder
//! and object simulated inside the firmware, so the host driver can be tested end to end over
//! a real serial link. Without it, `board::Stm32Board` reads the force ADC and the encoder
//! timer and drives the motor PWM.
#![no_std]

use core::cell::RefCell;
use core::ptr::{read_volatile, write_volatile};
use core::sync::atomic::{AtomicU32, Ordering};

use adaptigrip_core::{Controller, StiffnessEstimator};
use adaptigrip_hw_stm32::firmware::{
    Board, DeviceParts, Firmware, FirmwareSettings, SensorReading,
};
use cortex_m::interrupt::Mutex;
use cortex_m_rt::exception;
use heapless::Deque;
use panic_halt as _;

pub use adaptigrip_controllers as controllers;
pub use adaptigrip_core as core_api;
pub use adaptigrip_estimators as estimators;
pub use adaptigrip_hw_stm32 as hw;
pub use cortex_m_rt::entry;

#[cfg(not(feature = "emulation"))]
mod board;

/// CPU clock SysTick counts, in Hz.
pub const CPU_HZ: u32 = if cfg!(feature = "emulation") {
    168_000_000
} else {
    16_000_000
};
/// The loop rate, in Hz.
const TICK_HZ: u32 = 1000;
/// Peripheral clock of USART1 (APB2 = HSI at reset), in Hz.
const APB2_HZ: u32 = 16_000_000;
const BAUD: u32 = 115_200;

const RCC_AHB1ENR: *mut u32 = 0x4002_3830 as *mut u32;
const RCC_APB2ENR: *mut u32 = 0x4002_3844 as *mut u32;
const GPIOA_MODER: *mut u32 = 0x4002_0000 as *mut u32;
const GPIOA_AFRH: *mut u32 = 0x4002_0024 as *mut u32;
const USART1_SR: *mut u32 = 0x4001_1000 as *mut u32;
const USART1_DR: *mut u32 = 0x4001_1004 as *mut u32;
const USART1_BRR: *mut u32 = 0x4001_1008 as *mut u32;
const USART1_CR1: *mut u32 = 0x4001_100C as *mut u32;

const NVIC_ISER1: *mut u32 = 0xE000_E104 as *mut u32;

const SR_RXNE: u32 = 1 << 5;
const SR_TXE: u32 = 1 << 7;
const SR_ORE: u32 = 1 << 3;
/// USART1's interrupt number on the STM32F405.
const USART1_IRQ: i16 = 37;

/// 1 kHz ticks since boot, counted by the SysTick exception.
static TICKS: AtomicU32 = AtomicU32::new(0);
/// Bytes received by the USART1 interrupt, waiting for the main loop.
static RX: Mutex<RefCell<Deque<u8, 512>>> = Mutex::new(RefCell::new(Deque::new()));
/// Bytes lost because the main loop fell behind (the queue was full).
static RX_LOST: AtomicU32 = AtomicU32::new(0);

fn modify(reg: *mut u32, clear: u32, set: u32) {
    // SAFETY: `reg` is one of the memory-mapped registers above, valid on this chip.
    unsafe { write_volatile(reg, (read_volatile(reg) & !clear) | set) }
}

fn read(reg: *mut u32) -> u32 {
    // SAFETY: as in `modify`.
    unsafe { read_volatile(reg) }
}

/// USART1 on PA9/PA10 (alternate function 7), 115200 8N1, receive interrupt on, so that the
/// main loop can sleep (`wfi`) between ticks and still lose no byte.
fn uart_init() {
    modify(RCC_AHB1ENR, 0, 1 << 0); // GPIOA clock
    modify(RCC_APB2ENR, 0, 1 << 4); // USART1 clock
    modify(GPIOA_MODER, 0b1111 << 18, 0b1010 << 18); // PA9, PA10: alternate function
    modify(GPIOA_AFRH, 0xff << 4, 0x77 << 4); // AF7 = USART1
                                              // SAFETY: USART1 registers, valid on this chip.
    unsafe {
        write_volatile(USART1_BRR, (APB2_HZ + BAUD / 2) / BAUD);
        write_volatile(USART1_CR1, (1 << 13) | (1 << 5) | (1 << 3) | (1 << 2)); // UE, RXNEIE, TE, RE
        write_volatile(NVIC_ISER1, 1 << (USART1_IRQ as u32 - 32));
    }
}

fn uart_try_read() -> Option<u8> {
    let sr = read(USART1_SR);
    if sr & (SR_RXNE | SR_ORE) != 0 {
        // Reading DR clears RXNE and, after the SR read, an overrun flag.
        Some(read(USART1_DR) as u8)
    } else {
        None
    }
}

fn uart_try_write(byte: u8) -> bool {
    if read(USART1_SR) & SR_TXE == 0 {
        return false;
    }
    // SAFETY: USART1 data register.
    unsafe { write_volatile(USART1_DR, byte as u32) };
    true
}

#[cfg(feature = "emulation")]
fn make_board() -> adaptigrip_hw_stm32::emulation::EmulatedBoard {
    use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
    EmulatedBoard::new(EmulatedObject::default(), 0x2545_F491)
}

#[cfg(not(feature = "emulation"))]
fn make_board() -> board::Stm32Board {
    board::Stm32Board::new()
}

/// The board with SysTick as its cycle counter: the 1 ms interrupts counted so far times the
/// reload, plus the current count down, so a control step longer than one tick is still
/// measured in CPU cycles (`Board::cycles`).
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
        let reload = CPU_HZ / TICK_HZ;
        // Read the tick count around the counter so that a wrap between the two reads is
        // seen (and the pair re-read).
        loop {
            let before = TICKS.load(Ordering::Relaxed);
            let current = cortex_m::peripheral::SYST::get_current();
            if TICKS.load(Ordering::Relaxed) == before {
                return Some(
                    before
                        .wrapping_mul(reload)
                        .wrapping_add(reload - 1 - current.min(reload - 1)),
                );
            }
        }
    }
    fn cycle_hz(&self) -> u32 {
        CPU_HZ
    }
}

/// Runs the firmware with `parts` (the combination for split and onboard mode) forever:
/// USART1 and SysTick set up, then every tick and every received byte handed to the
/// firmware core, sleeping in between. Call it from the image's `#[entry]`.
pub fn run<E: StiffnessEstimator, C: Controller>(parts: DeviceParts<E, C>) -> ! {
    let mut core = cortex_m::Peripherals::take().expect("taken once, at boot");
    uart_init();
    let board = Timed {
        board: make_board(),
    };
    let mut firmware = Firmware::new(board, FirmwareSettings::default(), parts);

    let syst = &mut core.SYST;
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(CPU_HZ / TICK_HZ - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();

    let mut done: u32 = 0;
    let mut pending_tx: Option<u8> = None;
    loop {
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
            if !uart_try_write(byte) {
                pending_tx = Some(byte);
                break;
            }
        }
        // Sleep until the next tick or byte, unless work is already waiting (checked with
        // interrupts masked, so an interrupt between the check and `wfi` still wakes it).
        cortex_m::interrupt::free(|cs| {
            let idle = pending_tx.is_none()
                && RX.borrow(cs).borrow().is_empty()
                && TICKS.load(Ordering::Relaxed) == done;
            if idle {
                cortex_m::asm::wfi();
            }
        });
    }
}

/// Every device interrupt lands here (no PAC: cortex-m-rt's table points them all at the
/// default handler); only USART1's receive is enabled.
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    if irqn == USART1_IRQ {
        while let Some(byte) = uart_try_read() {
            let full =
                cortex_m::interrupt::free(|cs| RX.borrow(cs).borrow_mut().push_back(byte).is_err());
            if full {
                RX_LOST.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[exception]
fn SysTick() {
    TICKS.fetch_add(1, Ordering::Relaxed);
}

/// The control period the images' parts are built for, in s (10 ticks of 1 ms).
pub const CONTROL_PERIOD_S: f64 = 0.01;

/// The paper's stiffness-scaled PI (K_P = 1/T, K_I = 1/(2T)) for the 10 ms control period.
pub fn paper_pi() -> controllers::StiffnessScaledPi {
    controllers::StiffnessScaledPi::new(controllers::PiSettings::for_period(CONTROL_PERIOD_S))
        .expect("the paper's gains for 10 ms are valid")
}
