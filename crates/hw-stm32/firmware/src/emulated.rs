//! The emulation build's platform: only what QEMU's `netduinoplus2` models. USART1 and
//! SysTick are written directly (a HAL's clock set-up waits on RCC ready flags that QEMU does
//! not model); the board is `EmulatedBoard`, simulated inside the firmware.

use crate::{received, ticked, BAUD, CPU_HZ, TICKS, TICK_HZ};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use core::ptr::{read_volatile, write_volatile};
use core::sync::atomic::Ordering;
use cortex_m_rt::exception;

/// Peripheral clock of USART1 (APB2 = HSI at reset: QEMU models no clock tree), in Hz.
const APB2_HZ: u32 = 16_000_000;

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

fn modify(reg: *mut u32, clear: u32, set: u32) {
    // SAFETY: `reg` is one of the memory-mapped registers above, valid on this chip.
    unsafe { write_volatile(reg, (read_volatile(reg) & !clear) | set) }
}

fn read(reg: *mut u32) -> u32 {
    // SAFETY: as in `modify`.
    unsafe { read_volatile(reg) }
}

/// USART1's transmitter.
pub struct Port;

impl Port {
    /// Writes `byte` if the transmitter takes it now.
    pub fn try_write(&mut self, byte: u8) -> bool {
        if read(USART1_SR) & SR_TXE == 0 {
            return false;
        }
        // SAFETY: USART1 data register.
        unsafe { write_volatile(USART1_DR, byte as u32) };
        true
    }
}

/// USART1 on PA9/PA10 (alternate function 7), 115200 8N1, receive interrupt on, so that the
/// main loop can sleep (`wfi`) between ticks and still lose no byte; SysTick at 1 kHz.
pub fn init() -> (EmulatedBoard, Port) {
    let mut core = cortex_m::Peripherals::take().expect("taken once, at boot");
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
    let syst = &mut core.SYST;
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(CPU_HZ / TICK_HZ - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    (
        EmulatedBoard::new(EmulatedObject::default(), 0x2545_F491),
        Port,
    )
}

/// CPU cycles from SysTick (QEMU models no DWT cycle counter): the 1 ms interrupts counted so
/// far times the reload, plus the current count down, so a control step longer than one
/// tick is still measured in cycles.
pub fn cycles() -> u32 {
    let reload = CPU_HZ / TICK_HZ;
    // Read the tick count around the counter so that a wrap between the two reads is seen
    // (and the pair re-read).
    loop {
        let before = TICKS.load(Ordering::Relaxed);
        let current = cortex_m::peripheral::SYST::get_current();
        if TICKS.load(Ordering::Relaxed) == before {
            return before
                .wrapping_mul(reload)
                .wrapping_add(reload - 1 - current.min(reload - 1));
        }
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

/// Every device interrupt lands here (no PAC: cortex-m-rt's table points them all at the
/// default handler); only USART1's receive is enabled.
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    if irqn == USART1_IRQ {
        while let Some(byte) = uart_try_read() {
            received(byte);
        }
    }
}

#[exception]
fn SysTick() {
    ticked();
}
