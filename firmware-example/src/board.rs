//! The STM32F405 board: clocks, USART1 (TX PA9, RX PA10) and the counters used to measure.
//!
//! # Clocks
//! The firmware leaves the clock tree at its reset state, which is what QEMU's `netduinoplus2`
//! provides (it emulates no RCC: its SysTick runs at a fixed 168 MHz of virtual time and the
//! USART ignores BRR). A real board runs from the 16 MHz HSI after reset and must be switched to
//! 168 MHz before BRR below is right (README "Real board"): HSE 8 MHz -> PLLM 8, PLLN 336,
//! PLLP 2 (168 MHz SYSCLK), PLLQ 7 (48 MHz USB); FLASH ACR latency 5 wait states with the
//! prefetch, I- and D-caches on; AHB /1, APB1 /4 (42 MHz), APB2 /2 (84 MHz). Until then, a real
//! board's USART1 runs at 16/84 of the intended baud rate.
//!
//! # USART1
//! 921,600 baud 8N1 from APB2 = 84 MHz: BRR = 0x5B (5 + 11/16), 923,077 baud, +0.16 %.
//! Reception is interrupt driven: the `USART1` handler moves each byte into a
//! [`RX_QUEUE_BYTES`]-byte SPSC queue, so a frame that arrives while the kernel is busy with
//! the previous one waits there (1 KiB, the largest wire frame: 11 ms at 921,600 baud)
//! instead of overrunning the one-byte data register. The host sends nothing while the device
//! computes a result (it waits for it), so the queue only has to absorb the bytes that arrive
//! while one chunk is decoded and pushed into the grid (under 1 ms). Transmission is blocking
//! (polled TXE).

use core::cell::RefCell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::{syst::SystClkSource, SYST};
use critical_section::Mutex;
use heapless::spsc::{Consumer, Producer, Queue};
use static_cell::ConstStaticCell;
use stm32f4::stm32f405 as pac;
use stm32f4::stm32f405::interrupt;

/// Real-board SYSCLK after the PLL setup described in the module docs, Hz.
pub const SYSCLK_HZ: u32 = 168_000_000;
/// Real-board APB2 clock (USART1's) after the PLL setup, Hz.
pub const PCLK2_HZ: u32 = 84_000_000;
/// The host link's baud rate.
pub const BAUD: u32 = 921_600;
/// Size of the RX queue's storage; it holds one byte less (`heapless::spsc`).
pub const RX_QUEUE_BYTES: usize = 1024;

/// BRR for oversampling by 16: `(mantissa, fraction)` of `pclk / (16 * baud)`, rounded to the
/// nearest 1/16.
pub const fn brr(pclk_hz: u32, baud: u32) -> (u16, u8) {
    let div_x16 = (pclk_hz + baud / 2) / baud;
    ((div_x16 >> 4) as u16, (div_x16 & 0xF) as u8)
}

const _: () = {
    let (m, f) = brr(PCLK2_HZ, BAUD);
    assert!(m == 5 && f == 11, "921,600 baud from 84 MHz is BRR 0x5B");
};

/// Bytes the RX interrupt could not queue (queue full).
static RX_DROPPED: AtomicU32 = AtomicU32::new(0);
/// Overrun errors seen by the RX interrupt (a byte arrived before the previous one was read).
static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);
/// The queue's producer end, owned by the `USART1` handler once [`Usart1::new`] has run.
static RX_PRODUCER: Mutex<RefCell<Option<Producer<'static, u8>>>> = Mutex::new(RefCell::new(None));
/// RX queue storage (zero-initialised: `.bss`).
static RX_QUEUE: ConstStaticCell<Queue<u8, RX_QUEUE_BYTES>> = ConstStaticCell::new(Queue::new());

/// RX error counters, for logging.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub struct RxErrors {
    /// Bytes dropped because the queue was full.
    pub dropped: u32,
    /// Hardware overruns.
    pub overruns: u32,
}

/// USART1 at [`BAUD`], with interrupt-driven reception into a queue.
pub struct Usart1 {
    regs: pac::USART1,
    rx: Consumer<'static, u8>,
}

impl Usart1 {
    /// Clocks and pins (PA9 TX, PA10 RX, AF7), 921,600 baud 8N1, RXNE interrupt on.
    /// Can be called once: the RX queue is a `ConstStaticCell`.
    pub fn new(regs: pac::USART1, rcc: &pac::RCC, gpioa: &pac::GPIOA) -> Self {
        rcc.ahb1enr().modify(|_, w| w.gpioaen().set_bit());
        rcc.apb2enr().modify(|_, w| w.usart1en().set_bit());
        // Read back so the clock is running before the peripheral is touched (STM32F4 errata
        // "delay after an RCC peripheral clock enabling").
        let _ = rcc.apb2enr().read();
        gpioa.afrh().modify(|_, w| w.afrh9().af7().afrh10().af7());
        gpioa
            .moder()
            .modify(|_, w| w.moder9().alternate().moder10().alternate());

        let (mantissa, fraction) = brr(PCLK2_HZ, BAUD);
        regs.brr().write(|w| {
            w.div_mantissa().set(mantissa);
            w.div_fraction().set(fraction)
        });
        let (producer, consumer) = RX_QUEUE.take().split();
        critical_section::with(|cs| RX_PRODUCER.borrow_ref_mut(cs).replace(producer));
        regs.cr1().write(|w| {
            w.ue().set_bit();
            w.te().set_bit();
            w.re().set_bit();
            w.rxneie().set_bit()
        });
        // SAFETY: unmasking can break a critical section that relies on the interrupt being
        // masked; none does (the handler only touches `RX_PRODUCER`, under its own critical
        // section, and the RX counters, which are atomics).
        unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USART1) };
        Usart1 { regs, rx: consumer }
    }

    /// Writes `bytes`, waiting for TXE before each one.
    pub fn write_all(&mut self, bytes: &[u8]) {
        for &b in bytes {
            while self.regs.sr().read().txe().bit_is_clear() {}
            self.regs.dr().write(|w| w.dr().set(u16::from(b)));
        }
    }

    /// Moves queued received bytes into `buf`; returns how many.
    pub fn read_available(&mut self, buf: &mut [u8]) -> usize {
        let mut n = 0;
        while n < buf.len() {
            match self.rx.dequeue() {
                Some(b) => {
                    buf[n] = b;
                    n += 1;
                }
                None => break,
            }
        }
        n
    }

    /// True when a received byte is waiting in the queue.
    pub fn rx_ready(&self) -> bool {
        self.rx.ready()
    }

    /// Counters of lost input.
    pub fn rx_errors(&self) -> RxErrors {
        RxErrors {
            dropped: RX_DROPPED.load(Ordering::Relaxed),
            overruns: RX_OVERRUNS.load(Ordering::Relaxed),
        }
    }
}

#[interrupt]
fn USART1() {
    // SAFETY: `Usart1` owns the peripheral; this handler shares it only for reading SR and DR
    // (the receive side). Main code writes DR (a separate transmit data register behind the
    // same address) and reads SR; none of these accesses changes what the other side reads,
    // except that reading SR then DR here clears RXNE/ORE, which main code never looks at.
    let regs = unsafe { &*pac::USART1::ptr() };
    let sr = regs.sr().read();
    if sr.rxne().bit_is_set() || sr.ore().bit_is_set() {
        // Reading DR after SR clears RXNE and ORE.
        let byte = regs.dr().read().dr().bits() as u8;
        if sr.ore().bit_is_set() {
            RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
        }
        let queued = critical_section::with(|cs| {
            RX_PRODUCER
                .borrow_ref_mut(cs)
                .as_mut()
                .is_some_and(|p| p.enqueue(byte).is_ok())
        });
        if !queued {
            RX_DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// SysTick as a free-running 64-bit counter of the processor clock: the 24-bit down-counter
/// reloads at 2^24 - 1 and its exception counts the wraps. Costs one exception (a few tens of
/// instructions) per 2^24 ticks.
pub struct SysTickCounter {
    _syst: SYST,
}

const SYST_RELOAD: u32 = 0x00FF_FFFF;
static SYST_WRAPS: AtomicU32 = AtomicU32::new(0);

impl SysTickCounter {
    /// Starts SysTick on the processor clock with its interrupt enabled.
    pub fn start(mut syst: SYST) -> Self {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(SYST_RELOAD);
        syst.clear_current();
        SYST_WRAPS.store(0, Ordering::Relaxed);
        syst.enable_interrupt();
        syst.enable_counter();
        SysTickCounter { _syst: syst }
    }

    /// Wraps of the 24-bit counter so far (each ran the SysTick exception once).
    pub fn wraps(&self) -> u32 {
        SYST_WRAPS.load(Ordering::Acquire)
    }

    /// Ticks since [`SysTickCounter::start`].
    pub fn now(&self) -> u64 {
        loop {
            let wraps = SYST_WRAPS.load(Ordering::Acquire);
            let current = SYST::get_current();
            // A wrap between the two loads has run the exception (it is taken at once):
            // retry so that `wraps` and `current` belong together.
            if SYST_WRAPS.load(Ordering::Acquire) == wraps {
                let elapsed = SYST_RELOAD - (current & SYST_RELOAD);
                return u64::from(wraps) * u64::from(SYST_RELOAD + 1) + u64::from(elapsed);
            }
        }
    }
}

#[cortex_m_rt::exception]
fn SysTick() {
    SYST_WRAPS.fetch_add(1, Ordering::Release);
}

/// TIM2 as a free-running 32-bit up-counter at its input clock (prescaler 1). Under QEMU the
/// STM32F2xx timer model counts at 1 GHz of virtual time, so with `-icount shift=0` it counts
/// instructions one for one: the cross-check for [`SysTickCounter`]. (QEMU builds only: on a
/// real board TIM2 counts its 84 MHz timer clock, which is no use here.)
#[cfg(feature = "semihosting")]
pub struct Tim2Counter {
    regs: pac::TIM2,
}

#[cfg(feature = "semihosting")]
impl Tim2Counter {
    /// Enables TIM2's clock and starts it counting from 0 up to `u32::MAX`.
    pub fn start(regs: pac::TIM2, rcc: &pac::RCC) -> Self {
        rcc.apb1enr().modify(|_, w| w.tim2en().set_bit());
        let _ = rcc.apb1enr().read();
        regs.psc().write(|w| w.psc().set(0));
        regs.arr().write(|w| w.arr().set(u32::MAX));
        regs.egr().write(|w| w.ug().set_bit());
        regs.cnt().write(|w| w.cnt().set(0));
        regs.cr1().modify(|_, w| w.cen().set_bit());
        Tim2Counter { regs }
    }

    /// The counter (wraps every 2^32 counts).
    pub fn now(&self) -> u32 {
        self.regs.cnt().read().cnt().bits()
    }
}
