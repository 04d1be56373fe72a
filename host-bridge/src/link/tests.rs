//! The link against the kernel's own `Service`, in-process, with faults injected on the way.

use std::collections::VecDeque;
use std::io;
use std::time::Duration;

use mouthpose_kernel::pipeline::{Config, Estimator};
use mouthpose_kernel::service::{Identity, Service};
use mouthpose_kernel::voxel::Voxel;
use mouthpose_kernel::wire::{
    encode_device, point_from_wire, point_to_wire, unframe, DeviceMsg, FirmwareVersion, HostMsg,
    SequenceFault, MAX_DEVICE_FRAME_BYTES,
};

use super::*;

const CELLS: usize = 4096;
const ID: Identity = Identity {
    board: "unit-test",
    firmware: FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    },
};

/// What the line does to one write: deliver it, drop it, or deliver other bytes.
type Fault = Box<dyn FnMut(usize, &[u8]) -> Option<Vec<u8>>>;

/// The kernel's service behind a line that can lose or damage what the host writes.
struct SimTransport {
    service: Service<Vec<Voxel>>,
    to_host: VecDeque<u8>,
    writes: usize,
    fault: Fault,
    /// Replaces the device's answer to `Hello` (to play another protocol version).
    hello_reply: Option<DeviceMsg<'static>>,
    /// Before the first write of a message with this tag reaches the device, this reply is
    /// put on the line (a late answer to something earlier).
    late_reply: Option<(u32, DeviceMsg<'static>)>,
    /// At this write, before it reaches the device, the device is reset (a new service).
    reset_at: Option<usize>,
}

impl SimTransport {
    fn new(fault: Fault) -> Self {
        SimTransport {
            service: Service::from_storage(vec![Voxel::EMPTY; CELLS], ID),
            to_host: VecDeque::new(),
            writes: 0,
            fault,
            hello_reply: None,
            late_reply: None,
            reset_at: None,
        }
    }
    fn clean() -> Self {
        Self::new(Box::new(|_, b| Some(b.to_vec())))
    }
}

/// The host message in one written wire frame (the link writes one frame per call).
fn host_tag(frame: &[u8]) -> Option<u32> {
    let mut f = frame.strip_suffix(&[0])?.to_vec();
    let m = unframe(&mut f).ok()?;
    mouthpose_kernel::wire::message_tag(m)
}

impl Transport for SimTransport {
    fn write_all(&mut self, bytes: &[u8], _timeout: Duration) -> io::Result<()> {
        let i = self.writes;
        self.writes += 1;
        if let (Some(reply), Some(0)) = (self.hello_reply, host_tag(bytes)) {
            let mut f = [0u8; MAX_DEVICE_FRAME_BYTES];
            let n = encode_device(&reply, &mut f).unwrap();
            self.to_host.extend(&f[..n]);
            return Ok(());
        }
        if let Some((tag, reply)) = self.late_reply {
            if host_tag(bytes) == Some(tag) {
                let mut f = [0u8; MAX_DEVICE_FRAME_BYTES];
                let n = encode_device(&reply, &mut f).unwrap();
                self.to_host.extend(&f[..n]);
                self.late_reply = None;
            }
        }
        let Some(delivered) = (self.fault)(i, bytes) else {
            return Ok(());
        };
        if self.reset_at == Some(i) {
            self.service = Service::from_storage(vec![Voxel::EMPTY; CELLS], ID);
        }
        let to_host = &mut self.to_host;
        self.service
            .on_bytes(&delivered, &mut |r: &[u8]| to_host.extend(r));
        Ok(())
    }

    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if self.to_host.is_empty() {
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
            return Err(io::ErrorKind::TimedOut.into());
        }
        let n = buf.len().min(self.to_host.len());
        for (b, v) in buf.iter_mut().zip(self.to_host.drain(..n)) {
            *b = v;
        }
        Ok(n)
    }

    fn discard_input(&mut self) -> io::Result<()> {
        self.to_host.clear();
        Ok(())
    }

    fn name(&self) -> &str {
        "sim"
    }
}

fn options() -> LinkOptions {
    LinkOptions {
        timeout: Duration::from_millis(30),
        retries: 2,
        baud: DEFAULT_BAUD,
    }
}

/// A dome of points (a lower lip, roughly) at 300 mm, 0.5 mm apart.
fn cloud() -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    for i in 0..48 {
        for j in 0..24 {
            let (x, y) = (i as f32 * 0.5 - 12.0, j as f32 * 0.5 - 6.0);
            v.push([x, y, 300.0 + 0.01 * (x * x + 2.0 * y * y)]);
        }
    }
    v
}

fn direct(points: &[[f32; 3]], config: &Config) -> Result<mouthpose_kernel::Estimate, Error> {
    let mut est = Estimator::from_storage(vec![Voxel::EMPTY; CELLS]);
    est.begin(config)?;
    for p in points {
        est.push_point(point_from_wire(point_to_wire(*p).unwrap()));
    }
    est.finish()
}

fn connected(t: SimTransport) -> Link<SimTransport> {
    let mut link = Link::connect(t, options()).unwrap();
    link.configure(POINTS_INTRINSICS, Config::default())
        .unwrap();
    link
}

#[test]
fn clean_exchange_gives_the_kernels_result() {
    let mut link = connected(SimTransport::clean());
    assert_eq!(link.info().board, "unit-test");
    assert_eq!(link.info().capacities.voxel_cells, CELLS as u32);
    let pts = cloud();
    let before = link.traffic();
    let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
    assert_eq!(r.outcome, direct(&pts, &Config::default()));
    assert_eq!(r.retries, 0);
    assert_eq!(r.wire.points, pts.len() as u32);
    let t = link.traffic().since(before);
    assert_eq!(t.bytes_sent, u64::from(r.wire.wire_bytes));
    assert!(t.bytes_received > 10);
    // The same configuration is not sent again.
    let sent = link.traffic().bytes_sent;
    link.configure(POINTS_INTRINSICS, Config::default())
        .unwrap();
    assert_eq!(link.traffic().bytes_sent, sent);
}

#[test]
fn a_damaged_or_lost_chunk_is_sent_again() {
    let pts = cloud();
    let want = direct(&pts, &Config::default());
    // Writes: 0x00, Hello, Ping (the fence), Configure, then BeginFrame = 4, first chunk = 5.
    for (name, fault) in [
        (
            "damaged",
            Box::new(|i: usize, b: &[u8]| {
                let mut b = b.to_vec();
                if i == 5 {
                    b[5] ^= 0x10;
                }
                Some(b)
            }) as Fault,
        ),
        ("lost", Box::new(|i, b: &[u8]| (i != 6).then(|| b.to_vec()))),
    ] {
        let mut link = connected(SimTransport::new(fault));
        let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
        assert_eq!(r.retries, 1, "{name}");
        assert_eq!(r.outcome, want, "{name}");
        // A fresh seq for the attempt.
        assert_eq!(r.seq, 2, "{name}");
    }
}

#[test]
fn a_frame_that_never_ends_times_out_naming_it() {
    // Every EndFrame (tag 6) is lost.
    let fault: Fault = Box::new(|_, b: &[u8]| (host_tag(b) != Some(6)).then(|| b.to_vec()));
    let mut link = connected(SimTransport::new(fault));
    let pts = cloud();
    let t0 = std::time::Instant::now();
    let e = link.frame("scene-7", FrameData::Points(&pts)).unwrap_err();
    assert!(t0.elapsed() < Duration::from_secs(2));
    match &e {
        LinkError::Timeout { what, attempts, .. } => {
            assert_eq!(*attempts, 3);
            assert_eq!(what, "frame scene-7 (seq 3)");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(e.kind(), "timeout");
    assert!(!e.is_fatal());
    assert!(e.to_string().contains("3 attempt(s) of 30 ms"), "{e}");
    // The link still works for Ping.
    link.ping().unwrap();
}

#[test]
fn a_frame_the_device_keeps_dropping_fails_with_the_fault() {
    // The first chunk of every attempt is lost: the device answers ChunkSkipped each time.
    let mut n = 0;
    let fault: Fault = Box::new(move |_, b: &[u8]| {
        if host_tag(b) == Some(4) {
            n += 1;
            if n % 2 == 1 {
                return None;
            }
        }
        Some(b.to_vec())
    });
    let mut link = connected(SimTransport::new(fault));
    let pts = cloud();
    let e = link.frame("dome", FrameData::Points(&pts)).unwrap_err();
    match e {
        LinkError::Failed {
            attempts: 3,
            fault:
                super::Fault::OutOfSequence(SequenceFault::ChunkSkipped {
                    expected: 0,
                    got: 1,
                }),
            ..
        } => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn another_protocol_version_is_a_typed_error() {
    let mut t = SimTransport::clean();
    t.hello_reply = Some(DeviceMsg::VersionMismatch { device: 9, host: 1 });
    let e = Link::connect(t, options()).unwrap_err();
    assert!(
        matches!(e, LinkError::VersionMismatch { device: 9, host: 1 }),
        "{e:?}"
    );
    assert_eq!(e.kind(), "version_mismatch");
}

#[test]
fn a_silent_device_times_out_on_hello() {
    let t = SimTransport::new(Box::new(|_, _| None));
    let e = Link::connect(t, options()).unwrap_err();
    assert_eq!(e.kind(), "timeout");
    assert!(e.to_string().contains("to Hello after 3 attempt(s)"), "{e}");
}

#[test]
fn a_frame_left_open_does_not_block_configure() {
    let mut t = SimTransport::clean();
    t.service.handle(&HostMsg::Configure {
        intrinsics: POINTS_INTRINSICS,
        config: Config::default(),
    });
    t.service.handle(&HostMsg::BeginFrame {
        seq: 77,
        kind: mouthpose_kernel::wire::FrameKind::Points,
        points: 5,
    });
    let mut link = Link::connect(t, options()).unwrap();
    let config = Config {
        voxel_mm: 2.0,
        ..Config::default()
    };
    link.configure(POINTS_INTRINSICS, config).unwrap();
    let pts = cloud();
    let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
    assert_eq!(r.outcome, direct(&pts, &config));
}

#[test]
fn a_device_that_was_reset_is_configured_again() {
    let mut link = connected(SimTransport::clean());
    link.transport.service = Service::from_storage(vec![Voxel::EMPTY; CELLS], ID);
    let pts = cloud();
    let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
    assert_eq!(r.retries, 1);
    assert_eq!(r.outcome, direct(&pts, &Config::default()));
}

#[test]
fn a_reset_in_the_middle_of_a_frame_costs_one_attempt() {
    // Writes: 0x00, Hello, Ping, Configure, BeginFrame = 4, chunks from 5: the device is reset
    // before the third chunk. With one retry the frame still gets through: the broken attempt
    // is one, finding the reset (NotConfigured) costs none, and the link shakes hands again.
    let mut t = SimTransport::clean();
    t.reset_at = Some(7);
    let mut link = Link::connect(
        t,
        LinkOptions {
            retries: 1,
            ..options()
        },
    )
    .unwrap();
    link.configure(POINTS_INTRINSICS, Config::default())
        .unwrap();
    let pts = cloud();
    let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
    assert_eq!(r.outcome, direct(&pts, &Config::default()));
    assert_eq!(r.retries, 2);
    let s = link.stats();
    assert_eq!(
        (s.frames, s.answered, s.lost, s.retried, s.retries),
        (1, 1, 0, 1, 2)
    );
    assert_eq!(s.reconnects, 1);
    assert_eq!(s.detected_by.get("not_configured"), Some(&1));
    assert_eq!(s.detected, 2, "{s:?}");
}

#[test]
fn a_late_configured_before_the_fence_is_not_taken() {
    // The device has the default configuration; the host asks for 2 mm voxels. That Configure
    // is lost on the way, and a late `Configured` (of some earlier, abandoned Configure) is on
    // the line before the fence's Pong: taking it would give results of the wrong voxel size.
    let mut link = connected(SimTransport::clean());
    let mut lost_one = false;
    link.transport.fault = Box::new(move |_, b: &[u8]| {
        if host_tag(b) == Some(2) && !lost_one {
            lost_one = true;
            return None;
        }
        Some(b.to_vec())
    });
    link.transport.late_reply = Some((1, DeviceMsg::Configured));
    let config = Config {
        voxel_mm: 2.0,
        ..Config::default()
    };
    link.configure(POINTS_INTRINSICS, config).unwrap();
    let pts = cloud();
    let r = link.frame("dome", FrameData::Points(&pts)).unwrap();
    assert_eq!(r.outcome, direct(&pts, &config));
    assert_ne!(r.outcome, direct(&pts, &Config::default()));
    let s = link.stats();
    assert_eq!(s.stale, 1);
    assert_eq!(s.detected_by.get("timeout"), Some(&1), "{s:?}");
}

#[test]
fn rejected_configuration_is_typed_and_not_fatal() {
    let mut link = connected(SimTransport::clean());
    let mut k = POINTS_INTRINSICS;
    k.fx_px = -1.0;
    let e = link.configure(k, Config::default()).unwrap_err();
    assert!(matches!(
        e,
        LinkError::ConfigRejected(mouthpose_kernel::error::ConfigError::FocalLength)
    ));
    assert!(!e.is_fatal());
    assert_eq!(link.setup(), None);
}
