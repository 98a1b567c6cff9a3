//! The QEMU builds' platform: only what QEMU's `netduinoplus2` models. USART1 and SysTick
//! are written directly (a HAL's clock set-up waits on RCC ready flags that QEMU does not
//! model). Two boards:
//!
//! - **`emulation`**: `EmulatedBoard`, a motor, encoder and object simulated inside the
//!   firmware; SysTick paces the 1 kHz tick.
//! - **`hil`** (hardware in the loop): the sensors and the motor are USART2, the second
//!   serial port, to a plant on the host. The image sends each tick's motor duty
//!   ([`HilActuation`]) and runs the next tick when the host's sample for it
//!   ([`HilSample`]) arrives: the firmware runs in lockstep with the plant, so a run does not
//!   depend on how fast QEMU or the host go, and the same plant seed gives the same run.
//!   SysTick only counts cycles.

#[cfg(feature = "emulation")]
use crate::ticked;
use crate::{received, BAUD};
use adaptigrip_hw_stm32::firmware::Board;
use core::ptr::{read_volatile, write_volatile};
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m_rt::exception;

#[cfg(feature = "emulation")]
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};

/// SysTick interrupts since boot: the cycle counter's high part.
static SYSTICKS: AtomicU32 = AtomicU32::new(0);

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
/// main loop can sleep (`wfi`) between ticks and still lose no byte; SysTick at 1 kHz (and,
/// in the `hil` build, USART2 to the host's plant).
pub fn init() -> (impl Board, Port) {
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
    syst.set_reload(SYSTICK_PERIOD - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    #[cfg(feature = "emulation")]
    let board = EmulatedBoard::new(EmulatedObject::default(), 0x2545_F491);
    #[cfg(feature = "hil")]
    let board = hil::init();
    (board, Port)
}

/// Work the interrupts left for the main loop (the `hil` build: samples from the host).
pub fn poll() {
    #[cfg(feature = "hil")]
    hil::poll();
}

/// Whether input waits for [`poll`] (checked with interrupts masked before sleeping).
pub fn input_waiting(_cs: &cortex_m::interrupt::CriticalSection) -> bool {
    #[cfg(feature = "hil")]
    return hil::input_waiting(_cs);
    #[cfg(not(feature = "hil"))]
    false
}

/// SysTick's period, in cycles: the 1 kHz tick in the emulation build; in the `hil` build,
/// where the host's samples pace the tick, its longest (2^24 cycles, 0.1 s), so that QEMU,
/// whose clock jumps ahead while the firmware sleeps (`-icount sleep=off`), is not woken
/// every emulated millisecond while it waits for the next sample: that kept a core busy.
#[cfg(not(feature = "hil"))]
const SYSTICK_PERIOD: u32 = crate::CPU_HZ / crate::TICK_HZ;
#[cfg(feature = "hil")]
const SYSTICK_PERIOD: u32 = 1 << 24;

/// CPU cycles from SysTick (QEMU models no DWT cycle counter): the SysTick interrupts counted
/// so far times its period, plus the current count down, so a control step longer than one
/// period is still measured in cycles.
pub fn cycles() -> u32 {
    let reload = SYSTICK_PERIOD;
    // Read the tick count around the counter so that a wrap between the two reads is seen
    // (and the pair re-read).
    loop {
        let before = SYSTICKS.load(Ordering::Relaxed);
        let current = cortex_m::peripheral::SYST::get_current();
        if SYSTICKS.load(Ordering::Relaxed) == before {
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
/// default handler); only USART1's receive is enabled (and USART2's in the `hil` build).
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    if irqn == USART1_IRQ {
        while let Some(byte) = uart_try_read() {
            received(byte);
        }
    }
    #[cfg(feature = "hil")]
    if irqn == hil::USART2_IRQ {
        hil::receive();
    }
}

#[exception]
fn SysTick() {
    SYSTICKS.fetch_add(1, Ordering::Relaxed);
    // In the `hil` build the host's samples pace the tick.
    #[cfg(feature = "emulation")]
    ticked();
}

/// The `hil` build's board: USART2 to the host's plant.
#[cfg(feature = "hil")]
mod hil {
    use super::{modify, read, SR_ORE, SR_RXNE, SR_TXE};
    use crate::{ticked, BAUD};
    use adaptigrip_hw_stm32::firmware::{Board, SensorReading};
    use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
    use adaptigrip_hw_stm32::protocol::{HilActuation, HilSample};
    use core::cell::RefCell;
    use core::ptr::write_volatile;
    use cortex_m::interrupt::{free, CriticalSection, Mutex};
    use heapless::Deque;

    /// USART2's interrupt number on the STM32F405.
    pub const USART2_IRQ: i16 = 38;
    /// Peripheral clock of USART2 (APB1 = HSI at reset), in Hz.
    const APB1_HZ: u32 = 16_000_000;
    const RCC_APB1ENR: *mut u32 = 0x4002_3840 as *mut u32;
    const GPIOA_MODER: *mut u32 = 0x4002_0000 as *mut u32;
    const GPIOA_AFRL: *mut u32 = 0x4002_0020 as *mut u32;
    const USART2_SR: *mut u32 = 0x4000_4400 as *mut u32;
    const USART2_DR: *mut u32 = 0x4000_4404 as *mut u32;
    const USART2_BRR: *mut u32 = 0x4000_4408 as *mut u32;
    const USART2_CR1: *mut u32 = 0x4000_440C as *mut u32;
    const NVIC_ISER1: *mut u32 = 0xE000_E104 as *mut u32;

    /// Bytes from the host's plant, waiting for the main loop.
    static RX2: Mutex<RefCell<Deque<u8, 256>>> = Mutex::new(RefCell::new(Deque::new()));
    /// Samples decoded and not yet read by a tick.
    static SAMPLES: Mutex<RefCell<Deque<HilSample, 4>>> = Mutex::new(RefCell::new(Deque::new()));
    /// The decoder of the plant link (used by the main loop only).
    static DECODER: Mutex<RefCell<FrameDecoder<HilSample>>> =
        Mutex::new(RefCell::new(FrameDecoder::new()));

    /// USART2 on PA2/PA3 (alternate function 7), 115200 8N1, receive interrupt on.
    pub fn init() -> HilBoard {
        modify(RCC_APB1ENR, 0, 1 << 17); // USART2 clock
        modify(GPIOA_MODER, 0b1111 << 4, 0b1010 << 4); // PA2, PA3: alternate function
        modify(GPIOA_AFRL, 0xff << 8, 0x77 << 8); // AF7 = USART2
                                                  // SAFETY: USART2 registers and the NVIC's, valid on this chip.
        unsafe {
            write_volatile(USART2_BRR, (APB1_HZ + BAUD / 2) / BAUD);
            write_volatile(USART2_CR1, (1 << 13) | (1 << 5) | (1 << 3) | (1 << 2));
            write_volatile(NVIC_ISER1, 1 << (USART2_IRQ as u32 - 32));
        }
        HilBoard {
            reading: SensorReading::default(),
            tick: 0,
        }
    }

    /// USART2's receive interrupt: queues the bytes.
    pub fn receive() {
        loop {
            let sr = read(USART2_SR);
            if sr & (SR_RXNE | SR_ORE) == 0 {
                return;
            }
            let byte = read(USART2_DR) as u8;
            // A full queue drops the byte, and the frame it belonged to fails its CRC: the
            // tick's answer never comes, and the host's run ends with `NoAnswer`. The host
            // sends one sample (about 20 bytes) per answer, so 256 bytes never fill.
            free(|cs| {
                let _ = RX2.borrow(cs).borrow_mut().push_back(byte);
            });
        }
    }

    /// Decodes the plant link's bytes; each sample makes a tick due.
    pub fn poll() {
        while let Some(byte) = free(|cs| RX2.borrow(cs).borrow_mut().pop_front()) {
            let sample = free(|cs| DECODER.borrow(cs).borrow_mut().push(byte));
            if let Some(Ok(sample)) = sample {
                let queued = free(|cs| SAMPLES.borrow(cs).borrow_mut().push_back(sample).is_ok());
                if queued {
                    ticked();
                }
            }
        }
    }

    pub fn input_waiting(cs: &CriticalSection) -> bool {
        !RX2.borrow(cs).borrow().is_empty()
    }

    fn write_byte(byte: u8) {
        while read(USART2_SR) & SR_TXE == 0 {}
        // SAFETY: USART2 data register.
        unsafe { write_volatile(USART2_DR, byte as u32) };
    }

    /// The board whose sensors and motor are the host's plant.
    pub struct HilBoard {
        reading: SensorReading,
        tick: u32,
    }

    impl Board for HilBoard {
        /// The sample the host sent for this tick.
        fn read_sensors(&mut self) -> SensorReading {
            if let Some(s) = free(|cs| SAMPLES.borrow(cs).borrow_mut().pop_front()) {
                self.tick = s.tick;
                self.reading = SensorReading {
                    force_n: s.force_n,
                    tangential_force_n: s.tangential_force_n,
                    position_mm: s.position_mm,
                };
            }
            self.reading
        }

        /// Sends the duty to the host's plant, which applies it for the next millisecond.
        fn set_motor_duty(&mut self, duty: f32) {
            let mut frame = [0u8; MAX_FRAME];
            let message = HilActuation {
                tick: self.tick,
                duty,
            };
            if let Ok(n) = encode(&message, &mut frame) {
                for &b in &frame[..n] {
                    write_byte(b);
                }
            }
        }
    }
}
