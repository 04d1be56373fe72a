//! `service_session`: arbitrary byte streams into `kernel::service`, then a clean session.
//!
//! The first byte picks how the rest is read: even, a raw byte stream (line noise, cut and
//! repeated frames, real sessions); odd, records `[len_lo, len_hi, body...]` whose bodies are
//! put into intact frames (CRC and COBS by the harness) unless bit 15 of `len` is set, so that
//! any message bytes reach the state machine. The stream goes to `on_bytes` in pieces of 1 to
//! 300 bytes.
//!
//! Asserts:
//! - no panic, no overflow, and no heap allocation inside `on_bytes` (bounded memory: the
//!   service works in its fixed buffers; the grid never holds more than its capacity);
//! - every reply is one complete frame of at most `MAX_DEVICE_FRAME_BYTES` that decodes;
//! - exactly one `BadCrc`/`TooLong` per run of link faults between intact frames (counted by a
//!   second accumulator on the same stream), and at most one other reply per intact frame;
//! - afterwards `Hello` and `Ping` are answered byte for byte as by a fresh service, an open
//!   frame can be closed, `Configure` is accepted, and a small point frame gets exactly the
//!   replies a fresh service gives it.
#![no_main]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::framing;
use mouthpose_fuzz::input::D405;
use mouthpose_kernel::pipeline::Config;
use mouthpose_kernel::service::{Identity, Service};
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::wire::{
    self, decode_device, encode_host, DeviceMsg, Feed, FirmwareVersion, FrameAccumulator,
    FrameEncoder, HostMsg, MAX_DEVICE_FRAME_BYTES, MAX_FRAME_BYTES, MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
};

/// Counts heap allocations while `COUNTING` is set.
struct CountingAlloc;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

const ID: Identity = Identity {
    board: "fuzz-board",
    firmware: FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    },
};
/// Grid cells of the service under test.
const CELLS: usize = 512;
type Svc = Service<[Voxel; CELLS]>;

/// Feeds `bytes` and returns the replies, asserting that `on_bytes` allocated nothing.
fn feed(svc: &mut Svc, bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    svc.on_bytes(bytes, &mut |r: &[u8]| {
        COUNTING.store(false, Ordering::Relaxed);
        out.push(r.to_vec());
        COUNTING.store(true, Ordering::Relaxed);
    });
    COUNTING.store(false, Ordering::Relaxed);
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        before,
        "the service allocated on the heap"
    );
    out
}

fn send(svc: &mut Svc, msg: &HostMsg<'_>) -> Vec<Vec<u8>> {
    let mut f = [0u8; MAX_FRAME_BYTES];
    let n = encode_host(msg, &mut f).expect("host messages encode");
    feed(svc, &f[..n])
}

/// A reply frame's message (asserting it is one well-formed frame), owned.
fn reply_msg(frame: &[u8]) -> DeviceMsg<'static> {
    assert!(
        frame.len() <= MAX_DEVICE_FRAME_BYTES,
        "reply of {} bytes",
        frame.len()
    );
    let (&last, body) = frame.split_last().expect("empty reply");
    assert_eq!(last, 0, "reply without delimiter");
    assert!(!body.contains(&0), "0x00 inside a reply");
    let mut copy = body.to_vec();
    let m = wire::unframe(&mut copy).expect("reply unframes");
    match decode_device(m).expect("reply decodes") {
        DeviceMsg::Info(i) => {
            assert_eq!(i.board, ID.board);
            DeviceMsg::Info(wire::Info {
                board: ID.board,
                ..i
            })
        }
        DeviceMsg::Pong { nonce } => DeviceMsg::Pong { nonce },
        DeviceMsg::Configured => DeviceMsg::Configured,
        DeviceMsg::ConfigRejected { error } => DeviceMsg::ConfigRejected { error },
        DeviceMsg::Result { seq, outcome } => DeviceMsg::Result { seq, outcome },
        DeviceMsg::Aborted { seq, by } => DeviceMsg::Aborted { seq, by },
        DeviceMsg::OutOfSequence { seq, fault } => DeviceMsg::OutOfSequence { seq, fault },
        DeviceMsg::Busy { seq } => DeviceMsg::Busy { seq },
        DeviceMsg::NotConfigured { seq } => DeviceMsg::NotConfigured { seq },
        DeviceMsg::VersionMismatch { device, host } => DeviceMsg::VersionMismatch { device, host },
        DeviceMsg::BadCrc => DeviceMsg::BadCrc,
        DeviceMsg::TooLong { max_frame_bytes } => DeviceMsg::TooLong { max_frame_bytes },
        DeviceMsg::UnknownMessage { tag } => DeviceMsg::UnknownMessage { tag },
        DeviceMsg::Malformed { tag, dropped } => DeviceMsg::Malformed { tag, dropped },
        other => panic!("a device message this harness does not know: {other:?}"),
    }
}

fn is_link_fault(msg: &DeviceMsg<'_>) -> bool {
    matches!(msg, DeviceMsg::BadCrc | DeviceMsg::TooLong { .. })
}

/// The stream the service gets.
fn stream_of(data: &[u8]) -> Vec<u8> {
    let Some((&mode, rest)) = data.split_first() else {
        return Vec::new();
    };
    if mode % 2 == 0 {
        return rest.to_vec();
    }
    let mut out = Vec::new();
    let mut rest = rest;
    while rest.len() >= 2 {
        let len = u16::from_le_bytes([rest[0], rest[1]]);
        let n = usize::from(len & 0x7FFF).min(rest.len() - 2);
        let body = &rest[2..2 + n];
        rest = &rest[2 + n..];
        if len & 0x8000 != 0 || body.is_empty() || body.len() > MAX_MESSAGE_BYTES {
            out.extend_from_slice(body);
        } else {
            out.extend_from_slice(&framing::frame(body));
        }
    }
    out
}

/// Intact frames and runs of link faults in `stream`, by a second accumulator.
fn frame_census(stream: &[u8]) -> (usize, usize) {
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let (mut frames, mut fault_runs, mut in_fault) = (0, 0, false);
    let mut rest = stream;
    loop {
        match acc.feed(rest) {
            Feed::Consumed => return (frames, fault_runs),
            Feed::Frame { remaining, .. } => {
                frames += 1;
                in_fault = false;
                rest = remaining;
            }
            Feed::Error { remaining, .. } => {
                if !in_fault {
                    fault_runs += 1;
                    in_fault = true;
                }
                rest = remaining;
            }
        }
    }
}

fn config() -> Config {
    Config::default()
}

/// The small frame of the closing check: a 5 mm ring of 24 points at 300 mm.
fn check_cloud() -> Vec<[f32; 3]> {
    (0..24)
        .map(|i| {
            let t = i as f32 * core::f32::consts::TAU / 24.0;
            [5.0 * t.cos(), 5.0 * t.sin(), 300.0 + 0.2 * (2.0 * t).cos()]
        })
        .collect()
}

const CHECK_SEQ: u32 = 0xC0FF_EE00;

fn check_frames() -> Vec<Vec<u8>> {
    let cloud = check_cloud();
    let mut enc = FrameEncoder::points(CHECK_SEQ, &cloud).expect("check cloud encodes");
    let mut out = [0u8; MAX_FRAME_BYTES];
    let mut frames = Vec::new();
    while let Some(r) = enc.next_frame(&mut out) {
        frames.push(out[..r.expect("check frame encodes")].to_vec());
    }
    frames
}

/// What a fresh service answers to Hello, Ping(nonce 7), Configure and the check frame.
struct Fresh {
    hello: Vec<Vec<u8>>,
    ping7: Vec<Vec<u8>>,
    configure: Vec<Vec<u8>>,
    frame: Vec<Vec<u8>>,
}

fn fresh() -> &'static Fresh {
    static FRESH: OnceLock<Fresh> = OnceLock::new();
    FRESH.get_or_init(|| {
        let mut svc = Box::new(Svc::new(ID));
        let hello = send(
            &mut svc,
            &HostMsg::Hello {
                protocol: PROTOCOL_VERSION,
            },
        );
        let ping7 = send(&mut svc, &HostMsg::Ping { nonce: 7 });
        let configure = send(
            &mut svc,
            &HostMsg::Configure {
                intrinsics: D405,
                config: config(),
            },
        );
        let frame: Vec<Vec<u8>> = check_frames()
            .iter()
            .flat_map(|f| feed(&mut svc, f))
            .collect();
        assert_eq!(frame.len(), 1, "the check frame gets one reply");
        assert!(matches!(
            reply_msg(&frame[0]),
            DeviceMsg::Result { seq: CHECK_SEQ, .. }
        ));
        Fresh {
            hello,
            ping7,
            configure,
            frame,
        }
    })
}

fuzz_target!(|data: &[u8]| {
    let fresh = fresh();
    let stream = stream_of(data);
    let mut svc = Box::new(Svc::new(ID));
    let mut replies = Vec::new();
    let mut rng = stream.len() as u32 ^ 0xA5A5;
    let mut rest = &stream[..];
    while !rest.is_empty() {
        rng = rng.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let k = (1 + (rng >> 16) as usize % 300).min(rest.len());
        replies.extend(feed(&mut svc, &rest[..k]));
        rest = &rest[k..];
        let grid = svc.estimator().grid();
        assert!(grid.len() <= grid.capacity(), "grid past its capacity");
    }
    let (frames, fault_runs) = frame_census(&stream);
    let msgs: Vec<DeviceMsg<'static>> = replies.iter().map(|r| reply_msg(r)).collect();
    let faults = msgs.iter().filter(|m| is_link_fault(m)).count();
    assert_eq!(faults, fault_runs, "one link-fault reply per run of faults");
    assert!(
        msgs.len() - faults <= frames,
        "more replies than intact frames"
    );

    // A clean session afterwards. The flush may complete a frame that was still open.
    let _ = feed(&mut svc, &[0]);
    assert_eq!(
        send(
            &mut svc,
            &HostMsg::Hello {
                protocol: PROTOCOL_VERSION
            }
        ),
        fresh.hello,
        "Hello after the garbage"
    );
    assert_eq!(
        send(&mut svc, &HostMsg::Ping { nonce: 7 }),
        fresh.ping7,
        "Ping after the garbage"
    );
    if let Some(seq) = svc.open_frame() {
        let r = send(
            &mut svc,
            &HostMsg::EndFrame {
                seq,
                chunks: u16::MAX,
            },
        );
        assert_eq!(r.len(), 1, "EndFrame of the open frame gets one reply");
        match reply_msg(&r[0]) {
            DeviceMsg::OutOfSequence { seq: s, .. } | DeviceMsg::Result { seq: s, .. } => {
                assert_eq!(s, seq)
            }
            other => panic!("EndFrame of the open frame: {other:?}"),
        }
        assert_eq!(svc.open_frame(), None, "the frame is still open");
    }
    assert_eq!(
        send(
            &mut svc,
            &HostMsg::Configure {
                intrinsics: D405,
                config: config()
            }
        ),
        fresh.configure,
        "Configure after the garbage"
    );
    let got: Vec<Vec<u8>> = check_frames()
        .iter()
        .flat_map(|f| feed(&mut svc, f))
        .collect();
    assert_eq!(
        got, fresh.frame,
        "the check frame's reply differs from a fresh service's"
    );
    assert_eq!(svc.open_frame(), None);
});
