//! Golden bytes for every message (the same bytes are in `docs/PROTOCOL.md`, and a test checks
//! that they are), round trips, the accumulator's behaviour on damaged streams, and the size
//! of a realistic depth frame on the wire.

use std::string::String;
use std::vec::Vec;

use super::*;
use crate::estimate::{Model, PointCounts, Quality, QualityFlags, SpatialConic};
use crate::fit::quadric::FitMetrics;
use crate::fit::quadric::QuadricSurface;
use crate::geom::Frame;
use crate::pose::Pose;
use crate::state::{MouthState, StateEvidence, StatePolicy, StateSource};
use crate::voxel::Anchor;
use crate::{Degeneracy, Mode};

const PROTOCOL_MD: &str = include_str!("../../../docs/PROTOCOL.md");

pub(crate) fn hex(bytes: &[u8]) -> String {
    let mut s = String::new();
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        s.push_str(&std::format!("{b:02X}"));
    }
    s
}

pub(crate) use crate::camera::test_d405 as d405;

/// The example estimate of the golden `Result` (round numbers so its f32 bytes read easily).
fn example_estimate() -> Estimate {
    let frame = Frame {
        origin_mm: [0.0, 10.0, 300.0],
        x: [1.0, 0.0, 0.0],
        y: [0.0, -1.0, 0.0],
        z: [0.0, 0.0, -1.0],
    };
    Estimate {
        state: MouthState::Open,
        state_source: StateSource::Auto,
        evidence: StateEvidence {
            opening_width_mm: 40.0,
            opening_height_mm: 30.0,
            aspect: 0.75,
            cavity_fraction: 0.25,
        },
        mode: Mode::Robust,
        pose: Pose {
            centre_mm: [0.0, 10.0, 300.0],
            normal: [0.0, 0.0, -1.0],
            x_axis: [1.0, 0.0, 0.0],
        },
        model: Model::Circle(SpatialConic {
            frame,
            semi_major_mm: 15.0,
            semi_minor_mm: 15.0,
        }),
        fit: FitMetrics {
            rmse_mm: 0.5,
            mae_mm: 0.25,
            r2: 1.0,
            count: 100,
        },
        points: PointCounts {
            input: 3000,
            valid: 2950,
            voxels: 1200,
            surface: 900,
            inliers: 100,
        },
        quality: Quality {
            score: 1.0,
            arc_coverage: 1.0,
            flags: QualityFlags(0),
        },
    }
}

const POINTS_EXAMPLE: [[i32; 3]; 2] = [[100, 200, 30000], [150, 200, 30020]];
/// Two rows of three pixels: row 0 columns 1-2 (3000, 3001), row 1 column 1 (2999).
const ROWS_EXAMPLE: [u8; 13] = [0, 1, 1, 2, 0xF1, 0x2E, 3, 1, 1, 1, 1, 0xEF, 0x2E];

fn host_examples(points: PointData<'static>) -> [(&'static str, HostMsg<'static>); 8] {
    [
        (
            "Hello",
            HostMsg::Hello {
                protocol: PROTOCOL_VERSION,
            },
        ),
        ("Ping", HostMsg::Ping { nonce: 42 }),
        (
            "Configure",
            HostMsg::Configure {
                intrinsics: d405(),
                config: Config {
                    voxel_mm: 1.0,
                    anchor: Anchor::World,
                    mode: Mode::Robust,
                    state: StatePolicy::Auto,
                },
            },
        ),
        (
            "BeginFrame",
            HostMsg::BeginFrame {
                seq: 7,
                kind: FrameKind::DepthRows,
                points: 3,
            },
        ),
        (
            "PointChunk",
            HostMsg::PointChunk {
                seq: 7,
                chunk: 0,
                points,
            },
        ),
        (
            "DepthRowsChunk",
            HostMsg::DepthRowsChunk {
                seq: 7,
                chunk: 0,
                rows: DepthRowData::from_bytes(&ROWS_EXAMPLE),
            },
        ),
        ("EndFrame", HostMsg::EndFrame { seq: 7, chunks: 1 }),
        (
            "SkinRowsChunk",
            HostMsg::SkinRowsChunk {
                seq: 7,
                chunk: 1,
                rows: DepthRowData::from_bytes(&ROWS_EXAMPLE),
            },
        ),
    ]
}

fn device_examples() -> [(&'static str, DeviceMsg<'static>); 15] {
    [
        (
            "Info",
            DeviceMsg::Info(Info {
                protocol: PROTOCOL_VERSION,
                firmware: FirmwareVersion {
                    major: 0,
                    minor: 1,
                    patch: 0,
                },
                board: "stm32f405",
                capacities: Capacities {
                    voxel_cells: 4096,
                    max_frame_bytes: MAX_FRAME_BYTES as u16,
                    max_points_per_chunk: MAX_POINTS_PER_CHUNK as u16,
                    max_chunk_data_bytes: MAX_CHUNK_DATA_BYTES as u16,
                },
            }),
        ),
        ("Pong", DeviceMsg::Pong { nonce: 42 }),
        ("Configured", DeviceMsg::Configured),
        (
            "ConfigRejected",
            DeviceMsg::ConfigRejected {
                error: ConfigError::FocalLength,
            },
        ),
        (
            "Result (Ok)",
            DeviceMsg::Result {
                seq: 7,
                outcome: Ok(example_estimate()),
            },
        ),
        (
            "Result (Err)",
            DeviceMsg::Result {
                seq: 7,
                outcome: Err(Error::TooFewPoints { needed: 20, got: 3 }),
            },
        ),
        ("Aborted", DeviceMsg::Aborted { seq: 7, by: 8 }),
        (
            "OutOfSequence",
            DeviceMsg::OutOfSequence {
                seq: 7,
                fault: SequenceFault::ChunkSkipped {
                    expected: 1,
                    got: 2,
                },
            },
        ),
        ("Busy", DeviceMsg::Busy { seq: 7 }),
        ("NotConfigured", DeviceMsg::NotConfigured { seq: 7 }),
        (
            "VersionMismatch",
            DeviceMsg::VersionMismatch { device: 1, host: 2 },
        ),
        ("BadCrc", DeviceMsg::BadCrc),
        (
            "TooLong",
            DeviceMsg::TooLong {
                max_frame_bytes: 1024,
            },
        ),
        ("UnknownMessage", DeviceMsg::UnknownMessage { tag: 9 }),
        (
            "Malformed",
            DeviceMsg::Malformed {
                tag: 5,
                dropped: Some(7),
            },
        ),
    ]
}

fn points_example() -> PointData<'static> {
    let buf: &'static mut [u8; 32] = std::boxed::Box::leak(std::boxed::Box::new([0u8; 32]));
    let (data, n) = PointData::pack(&POINTS_EXAMPLE, buf);
    assert_eq!(n, 2);
    data
}

/// Golden frames of [`host_examples`], in order.
const HOST_GOLDEN: [&[u8]; 8] = [
    // Hello
    &[0x01, 0x06, 0x02, 0xD3, 0x73, 0xD7, 0xAF, 0x00],
    // Ping
    &[0x07, 0x01, 0x2A, 0x68, 0xEA, 0x79, 0x83, 0x00],
    // Configure
    &[
        0x06, 0x02, 0xD0, 0x06, 0xE0, 0x03, 0x04, 0x40, 0xD5, 0x43, 0x04, 0x40, 0xD5, 0x43, 0x04,
        0x20, 0xD4, 0x43, 0x08, 0x80, 0x70, 0x43, 0xCD, 0xCC, 0xCC, 0x3D, 0x01, 0x03, 0x80, 0x3F,
        0x01, 0x01, 0x05, 0x19, 0x1B, 0xB0, 0x14, 0x00,
    ],
    // BeginFrame
    &[0x09, 0x03, 0x07, 0x01, 0x03, 0x8C, 0x06, 0xAC, 0xB6, 0x00],
    // PointChunk
    &[
        0x03, 0x04, 0x07, 0x0A, 0x0A, 0xC8, 0x01, 0x90, 0x03, 0xE0, 0xD4, 0x03, 0x64, 0x06, 0x28,
        0x89, 0xFA, 0x5F, 0x37, 0x00,
    ],
    // DepthRowsChunk
    &[
        0x03, 0x05, 0x07, 0x02, 0x0D, 0x11, 0x01, 0x01, 0x02, 0xF1, 0x2E, 0x03, 0x01, 0x01, 0x01,
        0x01, 0xEF, 0x2E, 0x06, 0x7E, 0x77, 0x3F, 0x00,
    ],
    // EndFrame
    &[0x08, 0x06, 0x07, 0x01, 0xF1, 0x03, 0x8A, 0xC3, 0x00],
    // SkinRowsChunk
    &[
        0x05, 0x07, 0x07, 0x01, 0x0D, 0x11, 0x01, 0x01, 0x02, 0xF1, 0x2E, 0x03, 0x01, 0x01, 0x01,
        0x01, 0xEF, 0x2E, 0x29, 0x35, 0xB0, 0x52, 0x00,
    ],
];

/// Golden frames of [`device_examples`], in order.
const DEVICE_GOLDEN: [&[u8]; 15] = [
    // Info
    &[
        0x01, 0x02, 0x02, 0x02, 0x01, 0x16, 0x09, 0x73, 0x74, 0x6D, 0x33, 0x32, 0x66, 0x34, 0x30,
        0x35, 0x80, 0x20, 0x80, 0x08, 0x40, 0xC0, 0x07, 0x52, 0x81, 0x38, 0x1D, 0x00,
    ],
    // Pong
    &[0x07, 0x01, 0x2A, 0x68, 0xEA, 0x79, 0x83, 0x00],
    // Configured
    &[0x06, 0x02, 0xA1, 0x8E, 0x0C, 0x3C, 0x00],
    // ConfigRejected
    &[0x02, 0x03, 0x05, 0x3C, 0x41, 0xF4, 0x6A, 0x00],
    // Result (Ok)
    &[
        0x03, 0x04, 0x07, 0x03, 0x02, 0x01, 0x01, 0x03, 0x20, 0x42, 0x01, 0x03, 0xF0, 0x41, 0x01,
        0x03, 0x40, 0x3F, 0x01, 0x03, 0x80, 0x3E, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x03, 0x20,
        0x41, 0x01, 0x03, 0x96, 0x43, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x03,
        0x80, 0xBF, 0x01, 0x03, 0x80, 0x3F, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x02, 0x02,
        0x01, 0x01, 0x01, 0x01, 0x01, 0x03, 0x20, 0x41, 0x01, 0x03, 0x96, 0x43, 0x01, 0x03, 0x80,
        0x3F, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x03,
        0x80, 0xBF, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01,
        0x03, 0x80, 0xBF, 0x01, 0x03, 0x70, 0x41, 0x01, 0x03, 0x70, 0x41, 0x01, 0x01, 0x02, 0x3F,
        0x01, 0x03, 0x80, 0x3E, 0x01, 0x0D, 0x80, 0x3F, 0x64, 0xB8, 0x17, 0x86, 0x17, 0xB0, 0x09,
        0x84, 0x07, 0x64, 0x01, 0x03, 0x80, 0x3F, 0x01, 0x03, 0x80, 0x3F, 0x05, 0x94, 0x6E, 0x99,
        0x4C, 0x00,
    ],
    // Result (Err)
    &[
        0x04, 0x04, 0x07, 0x01, 0x07, 0x14, 0x03, 0x2F, 0xDE, 0x68, 0x97, 0x00,
    ],
    // Aborted
    &[0x08, 0x05, 0x07, 0x08, 0x0C, 0x05, 0x10, 0xB8, 0x00],
    // OutOfSequence
    &[
        0x0A, 0x06, 0x07, 0x02, 0x01, 0x02, 0x07, 0xBE, 0x24, 0x20, 0x00,
    ],
    // Busy
    &[0x07, 0x07, 0x07, 0x9B, 0x11, 0xFC, 0x90, 0x00],
    // NotConfigured
    &[0x07, 0x08, 0x07, 0x54, 0x0D, 0x64, 0x17, 0x00],
    // VersionMismatch
    &[0x08, 0x09, 0x01, 0x02, 0xF0, 0xB2, 0x85, 0x07, 0x00],
    // BadCrc
    &[0x06, 0x0A, 0x93, 0x06, 0xD7, 0x32, 0x00],
    // TooLong
    &[0x08, 0x0B, 0x80, 0x08, 0x8A, 0x26, 0x4C, 0xC6, 0x00],
    // UnknownMessage
    &[0x07, 0x0C, 0x09, 0x57, 0xE5, 0xB0, 0x94, 0x00],
    // Malformed
    &[0x09, 0x0D, 0x05, 0x01, 0x07, 0xC8, 0x61, 0x9A, 0x52, 0x00],
];

/// Feeds one complete frame (delimiter included) to a fresh accumulator.
fn feed_one(frame: &[u8]) -> Result<Vec<u8>, WireError> {
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    match acc.feed(frame) {
        Feed::Frame { message, remaining } => {
            assert!(remaining.is_empty());
            Ok(message.to_vec())
        }
        Feed::Error { error, .. } => Err(error),
        Feed::Consumed => panic!("no frame in {}", hex(frame)),
    }
}

/// Every outcome of feeding `bytes` to `acc`, in order (`Ok(message)` or `Err(error)`).
fn feed_all<const N: usize>(
    acc: &mut FrameAccumulator<N>,
    bytes: &[u8],
) -> Vec<Result<Vec<u8>, WireError>> {
    let mut got = Vec::new();
    let mut rest = bytes;
    loop {
        match acc.feed(rest) {
            Feed::Consumed => return got,
            Feed::Frame { message, remaining } => {
                got.push(Ok(message.to_vec()));
                rest = remaining;
            }
            Feed::Error { error, remaining } => {
                got.push(Err(error));
                rest = remaining;
            }
        }
    }
}

fn frame_of(msg: &HostMsg<'_>) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME_BYTES];
    let n = encode_host(msg, &mut out).unwrap();
    out[..n].to_vec()
}

#[test]
fn golden_host_frames() {
    for (i, ((name, msg), golden)) in host_examples(points_example())
        .into_iter()
        .zip(HOST_GOLDEN)
        .enumerate()
    {
        let frame = frame_of(&msg);
        assert_eq!(frame, golden, "{name}: got {}", hex(&frame));
        let message = feed_one(golden).unwrap();
        assert_eq!(message_tag(&message), Some(i as u32), "{name}: tag");
        assert_eq!(decode_host(&message), Ok(msg), "{name}: decode");
    }
}

#[test]
fn golden_device_frames() {
    for (i, ((name, msg), golden)) in device_examples().into_iter().zip(DEVICE_GOLDEN).enumerate() {
        let mut out = [0u8; MAX_DEVICE_FRAME_BYTES];
        let n = encode_device(&msg, &mut out).unwrap();
        assert_eq!(&out[..n], golden, "{name}: got {}", hex(&out[..n]));
        let message = feed_one(golden).unwrap();
        // Two golden Results share tag 4.
        let tag = if i <= 4 { i } else { i - 1 } as u32;
        assert_eq!(message_tag(&message), Some(tag), "{name}: tag");
        assert_eq!(decode_device(&message), Ok(msg), "{name}: decode");
    }
    assert_eq!(HOST_GOLDEN.len() as u32, HOST_MSG_TAGS);
    assert_eq!(DEVICE_GOLDEN.len() as u32 - 1, DEVICE_MSG_TAGS);
}

#[test]
fn protocol_md_shows_the_golden_bytes() {
    for (name, golden) in host_examples(points_example())
        .iter()
        .map(|(n, _)| *n)
        .zip(HOST_GOLDEN)
        .chain(device_examples().iter().map(|(n, _)| *n).zip(DEVICE_GOLDEN))
    {
        // The document wraps long frames; compare with whitespace collapsed.
        let doc: String = PROTOCOL_MD.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(
            doc.contains(&hex(golden)),
            "docs/PROTOCOL.md lacks the bytes of {name}: {}",
            hex(golden)
        );
    }
    for (payload, what) in [
        (&ROWS_EXAMPLE[..], "depth rows payload"),
        (points_example().as_bytes(), "points payload"),
    ] {
        assert!(
            PROTOCOL_MD.contains(&hex(payload)),
            "{what}: {}",
            hex(payload)
        );
    }
}

#[test]
fn round_trips_beyond_the_examples() {
    let mut buf = [0u8; 64];
    let (points, _) = PointData::pack(&[[i32::MIN, 0, i32::MAX]], &mut buf);
    let rows = [0x83, 0x03, 1, 0, 1, 0];
    let host = [
        HostMsg::Hello { protocol: u16::MAX },
        HostMsg::Ping { nonce: u32::MAX },
        HostMsg::Configure {
            intrinsics: Intrinsics {
                width: u16::MAX,
                ..d405()
            },
            config: Config {
                voxel_mm: 0.0,
                anchor: Anchor::Open3d {
                    min_bound_mm: [-1.5, 2.25, 250.0],
                },
                mode: Mode::Paper,
                state: StatePolicy::Given(MouthState::HalfOpen),
            },
        },
        HostMsg::BeginFrame {
            seq: u32::MAX,
            kind: FrameKind::Points,
            points: u32::MAX,
        },
        HostMsg::PointChunk {
            seq: 0,
            chunk: u16::MAX,
            points,
        },
        HostMsg::DepthRowsChunk {
            seq: 1 << 31,
            chunk: 1,
            rows: DepthRowData::from_bytes(&rows),
        },
        HostMsg::EndFrame { seq: 0, chunks: 0 },
    ];
    for msg in host {
        let message = feed_one(&frame_of(&msg)).unwrap();
        assert_eq!(decode_host(&message), Ok(msg));
    }
    let device = [
        DeviceMsg::Result {
            seq: 1,
            outcome: Err(Error::Degenerate(Degeneracy::NoContour)),
        },
        DeviceMsg::Result {
            seq: 2,
            outcome: Err(Error::InvalidConfig(ConfigError::RowShape)),
        },
        DeviceMsg::OutOfSequence {
            seq: 3,
            fault: SequenceFault::PointCount {
                expected: 5,
                got: 4,
            },
        },
        DeviceMsg::OutOfSequence {
            seq: 3,
            fault: SequenceFault::WrongFrame { got: 9 },
        },
        DeviceMsg::Malformed {
            tag: u32::MAX,
            dropped: None,
        },
    ];
    for msg in device {
        let mut out = [0u8; MAX_DEVICE_FRAME_BYTES];
        let n = encode_device(&msg, &mut out).unwrap();
        let message = feed_one(&out[..n]).unwrap();
        assert_eq!(decode_device(&message), Ok(msg));
    }
}

/// The longest reply the device can send fits its transmit buffer.
#[test]
fn worst_case_device_frames_fit_the_transmit_buffer() {
    let mut e = example_estimate();
    e.model = Model::Quadric(QuadricSurface {
        frame: Frame {
            origin_mm: [1.1; 3],
            x: [1.1; 3],
            y: [1.1; 3],
            z: [1.1; 3],
        },
        coeffs: [1.1; 6],
    });
    e.fit.count = u32::MAX;
    e.points = PointCounts {
        input: u32::MAX,
        valid: u32::MAX,
        voxels: u32::MAX,
        surface: u32::MAX,
        inliers: u32::MAX,
    };
    e.quality.flags = QualityFlags(u16::MAX);
    let mut out = [0u8; MAX_DEVICE_FRAME_BYTES];
    let n = encode_device(
        &DeviceMsg::Result {
            seq: u32::MAX,
            outcome: Ok(e),
        },
        &mut out,
    )
    .unwrap();
    std::println!("worst-case Result frame: {n} bytes");
    assert!(n <= 194, "worst-case Result is {n} bytes");
    let name = "n".repeat(MAX_BOARD_NAME_BYTES);
    let info = DeviceMsg::Info(Info {
        protocol: u16::MAX,
        firmware: FirmwareVersion {
            major: u16::MAX,
            minor: u16::MAX,
            patch: u16::MAX,
        },
        board: &name,
        capacities: Capacities {
            voxel_cells: u32::MAX,
            max_frame_bytes: u16::MAX,
            max_points_per_chunk: u16::MAX,
            max_chunk_data_bytes: u16::MAX,
        },
    });
    assert!(encode_device(&info, &mut out).is_ok());
}

#[test]
fn encoding_errors_are_typed() {
    let big = [1u8; MAX_CHUNK_DATA_BYTES + 100];
    let msg = HostMsg::DepthRowsChunk {
        seq: 1,
        chunk: 0,
        rows: DepthRowData::from_bytes(&big),
    };
    let mut out = [0u8; 2 * MAX_FRAME_BYTES];
    assert_eq!(encode_host(&msg, &mut out), Err(WireError::MessageTooLong));
    // The longest chunk payload does fit.
    let msg = HostMsg::DepthRowsChunk {
        seq: u32::MAX,
        chunk: u16::MAX,
        rows: DepthRowData::from_bytes(&big[..MAX_CHUNK_DATA_BYTES]),
    };
    let n = encode_host(&msg, &mut out).unwrap();
    assert!(n <= MAX_FRAME_BYTES);
    assert_eq!(decode_host(&feed_one(&out[..n]).unwrap()), Ok(msg));
    for len in [0, 1, 5, 7] {
        assert_eq!(
            encode_host(&HostMsg::Ping { nonce: 42 }, &mut out[..len]),
            Err(WireError::BufferTooSmall),
            "len {len}"
        );
    }
    assert_eq!(
        encode_host(&HostMsg::Ping { nonce: 42 }, &mut out[..8]),
        Ok(8)
    );
}

#[test]
fn corrupted_crc_and_every_single_bit_flip_are_caught() {
    let golden = HOST_GOLDEN[2]; // Configure: 38 bytes
    let mut bad = golden.to_vec();
    let at = bad.len() - 2; // inside the CRC
    bad[at] ^= 0x01;
    assert_eq!(feed_one(&bad), Err(WireError::FrameBadCrc));
    for byte in 0..golden.len() - 1 {
        for bit in 0..8 {
            let mut f = golden.to_vec();
            f[byte] ^= 1 << bit;
            let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
            let outcomes = feed_all(&mut acc, &f);
            assert!(
                outcomes.iter().all(|o| o.is_err()),
                "flip {byte}.{bit} passed: {outcomes:?}"
            );
        }
    }
}

#[test]
fn truncated_frames_are_errors_and_the_next_frame_is_fine() {
    let golden = HOST_GOLDEN[2];
    let next = HOST_GOLDEN[1];
    for cut in 1..golden.len() - 1 {
        let mut stream = golden[..cut].to_vec();
        stream.push(0);
        stream.extend_from_slice(next);
        let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
        let got = feed_all(&mut acc, &stream);
        assert_eq!(got.len(), 2, "cut {cut}: {got:?}");
        assert!(
            matches!(
                got[0],
                Err(WireError::FrameBadCobs | WireError::FrameTooShort | WireError::FrameBadCrc)
            ),
            "cut {cut}: {got:?}"
        );
        assert_eq!(
            decode_host(got[1].as_ref().unwrap()),
            Ok(HostMsg::Ping { nonce: 42 })
        );
    }
}

#[test]
fn garbage_between_frames_costs_at_most_the_next_frame() {
    let ping = HOST_GOLDEN[1];
    let hello = HOST_GOLDEN[0];
    // Garbage ended by a 0x00 (a line flush): one error, nothing lost.
    let mut stream = ping.to_vec();
    stream.extend_from_slice(&[0x13, 0x37, 0xFF, 0x42, 0x00, 0x00, 0x00]);
    stream.extend_from_slice(hello);
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let got = feed_all(&mut acc, &stream);
    assert_eq!(got.len(), 3, "{got:?}");
    assert!(got[0].is_ok() && got[1].is_err() && got[2].is_ok());
    // Garbage glued to the next frame: that frame is lost, the one after is not.
    let mut stream = ping.to_vec();
    stream.extend_from_slice(&[0x13, 0x37]);
    stream.extend_from_slice(hello);
    stream.extend_from_slice(ping);
    let got = feed_all(&mut acc, &stream);
    assert_eq!(got.len(), 3, "{got:?}");
    assert!(got[0].is_ok() && got[1].is_err() && got[2].is_ok());
    assert_eq!(
        decode_host(got[2].as_ref().unwrap()),
        Ok(HostMsg::Ping { nonce: 42 })
    );
}

#[test]
fn oversize_frames_are_reported_once_and_skipped() {
    let mut acc = FrameAccumulator::<64>::new();
    let mut stream = std::vec![0x55u8; 300];
    stream.push(0);
    stream.extend_from_slice(HOST_GOLDEN[1]);
    let got = feed_all(&mut acc, &stream);
    assert_eq!(got.len(), 2, "{got:?}");
    assert_eq!(got[0], Err(WireError::FrameTooLong));
    assert!(got[1].is_ok());
    // Exactly N bytes is still a frame (here: not a valid one, but not too long).
    let mut stream = std::vec![0x55u8; 64];
    stream.push(0);
    assert_eq!(feed_all(&mut acc, &stream), [Err(WireError::FrameBadCobs)]);
    // A frame longer than MAX_FRAME_BYTES on the default-sized accumulator.
    let mut big = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let stream = std::vec![0x01u8; MAX_FRAME_BYTES + 1];
    assert_eq!(feed_all(&mut big, &stream), [Err(WireError::FrameTooLong)]);
    assert_eq!(big.buffered(), 0);
}

#[test]
fn unknown_tags_and_trailing_bytes_are_typed() {
    fn framed(message: &[u8]) -> Vec<u8> {
        let mut raw = message.to_vec();
        raw.extend_from_slice(&crc::crc32(message).to_le_bytes());
        let mut out = [0u8; 64];
        let mut e = cobs::Encoder::new(&mut out);
        for b in raw {
            e.push(b).unwrap();
        }
        let n = e.finish_with_delimiter().unwrap();
        out[..n].to_vec()
    }
    let m = feed_one(&framed(&[0x20])).unwrap();
    assert_eq!(decode_host(&m), Err(WireError::UnknownTag(32)));
    assert_eq!(decode_device(&m), Err(WireError::UnknownTag(32)));
    // Ping with a byte too many, and Ping cut short.
    let m = feed_one(&framed(&[0x01, 0x2A, 0x00])).unwrap();
    assert_eq!(decode_host(&m), Err(WireError::Malformed));
    let m = feed_one(&framed(&[0x01, 0x80])).unwrap();
    assert_eq!(decode_host(&m), Err(WireError::Malformed));
    assert_eq!(decode_host(&[]), Err(WireError::Malformed));
    // Frames that are too short to hold a message and its CRC.
    assert_eq!(
        feed_one(&[0x01, 0x01, 0x01, 0x01, 0x01, 0x00]),
        Err(WireError::FrameTooShort)
    );
    assert_eq!(feed_one(&[0x02, 0x11, 0x00]), Err(WireError::FrameTooShort));
}

#[test]
fn byte_by_byte_equals_bulk() {
    let mut stream = Vec::new();
    for g in HOST_GOLDEN
        .iter()
        .chain(&[&[0x13u8, 0x00][..]])
        .chain(DEVICE_GOLDEN.iter())
    {
        stream.extend_from_slice(g);
    }
    let mut bulk = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let want = feed_all(&mut bulk, &stream);
    assert_eq!(want.len(), HOST_GOLDEN.len() + 1 + DEVICE_GOLDEN.len());
    let mut single = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let mut got = Vec::new();
    for b in &stream {
        got.extend(feed_all(&mut single, core::slice::from_ref(b)));
    }
    assert_eq!(got, want);
}

#[test]
fn empty_frames_are_skipped_silently() {
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let mut stream = std::vec![0u8; 5];
    stream.extend_from_slice(HOST_GOLDEN[1]);
    let got = feed_all(&mut acc, &stream);
    assert_eq!(got.len(), 1);
    assert!(got[0].is_ok());
}

/// Deterministic generator for the synthetic scenes (a 32-bit LCG; the seed is printed).
pub(crate) struct Lcg(pub u32);

impl Lcg {
    pub(crate) fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        self.0 >> 8
    }
    /// Uniform in `lo..=hi`.
    pub(crate) fn range(&mut self, lo: i32, hi: i32) -> i32 {
        lo + (self.next() % (hi - lo + 1) as u32) as i32
    }
}

/// A D405 mouth scene, 848 x 480: an elliptical mask 65 px wide and 61 rows tall (~3,050
/// masked pixels) around (424, 240); depth ~3000 counts (300 mm) on a gently curved face, an
/// opening 31 x 21 px whose cavity lies 250 counts (25 mm) deeper, uniform noise of ±2 counts
/// and 1 % of the masked pixels without a measurement (0).
pub(crate) fn mouth_scene(seed: u32) -> (Vec<u16>, Vec<u8>) {
    let (w, h) = (848usize, 480usize);
    let mut rng = Lcg(seed);
    let mut depth = std::vec![0u16; w * h];
    let mut mask = std::vec![0u8; w * h];
    for v in 0..h {
        for u in 0..w {
            let (du, dv) = (u as f32 - 424.0, v as f32 - 240.0);
            let outer = (du / 32.5) * (du / 32.5) + (dv / 30.5) * (dv / 30.5);
            let inner = (du / 15.5) * (du / 15.5) + (dv / 10.5) * (dv / 10.5);
            let surface = 3000.0 + 0.02 * (du * du + dv * dv);
            let z = if inner <= 1.0 {
                surface + 250.0
            } else {
                surface
            };
            let noisy = z.round() as i32 + rng.range(-2, 2);
            let i = v * w + u;
            if outer <= 1.0 {
                mask[i] = 1;
                depth[i] = if rng.next() % 100 == 0 {
                    0
                } else {
                    noisy as u16
                };
            } else {
                // Unmasked pixels carry depth too (the background); the wire never sends them.
                depth[i] = noisy as u16;
            }
        }
    }
    (depth, mask)
}

/// Everything the encoder wrote for one frame, fed back through an accumulator.
fn encode_frame(enc: &mut FrameEncoder<'_>) -> Vec<Vec<u8>> {
    let mut out = [0u8; MAX_FRAME_BYTES];
    let mut frames = Vec::new();
    while let Some(r) = enc.next_frame(&mut out) {
        let n = r.unwrap();
        assert!(n <= MAX_FRAME_BYTES);
        frames.push(out[..n].to_vec());
    }
    frames
}

#[test]
fn depth_frame_size_on_the_wire() {
    let seed = 0x5EED_0405;
    let (depth, mask) = mouth_scene(seed);
    let mut enc = FrameEncoder::depth_rows(1, 848, &depth, &mask).unwrap();
    let frames = encode_frame(&mut enc);
    let s = enc.stats();
    let rows = (0..480)
        .filter(|v| mask[v * 848..(v + 1) * 848].contains(&1))
        .count();
    let wire_bpp = s.wire_bytes_per_point().unwrap();
    let data_bpp = s.data_bytes_per_point().unwrap();
    std::println!(
        "seed {seed:#x}: {} masked px in {rows} rows, {} chunks, {} data bytes ({data_bpp:.3} B/px), \
         {} wire bytes ({wire_bpp:.3} B/px); {:.1} frames/s at 921600 baud, {:.1} at 3000000",
        s.points,
        s.chunks,
        s.data_bytes,
        s.wire_bytes,
        s.frames_per_second(921_600).unwrap(),
        s.frames_per_second(3_000_000).unwrap(),
    );
    assert!((2900..=3200).contains(&s.points), "{}", s.points);
    assert!((55..=65).contains(&rows));
    assert_eq!(frames.len(), usize::from(s.chunks) + 2);
    assert!(wire_bpp <= 1.5, "{wire_bpp} bytes per masked pixel");
    let figure = std::format!(
        "{} masked pixels in {rows} rows: {} wire bytes, {wire_bpp:.3} bytes per masked pixel",
        s.points,
        s.wire_bytes
    );
    assert!(
        PROTOCOL_MD.contains(&figure),
        "docs/PROTOCOL.md should state: {figure}"
    );
}

#[test]
fn encoder_frames_decode_back_to_the_masked_pixels() {
    let (depth, mask) = mouth_scene(11);
    let mut enc = FrameEncoder::depth_rows(9, 848, &depth, &mask).unwrap();
    let frames = encode_frame(&mut enc);
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let mut seen = std::vec![0u8; depth.len()];
    let mut chunk_ix = 0u16;
    let stream: Vec<u8> = frames.concat();
    let messages = feed_all(&mut acc, &stream);
    assert_eq!(messages.len(), frames.len());
    for (i, m) in messages.iter().enumerate() {
        let msg = decode_host(m.as_ref().unwrap()).unwrap();
        match msg {
            HostMsg::BeginFrame { seq, kind, points } => {
                assert_eq!(
                    (i, seq, kind, points),
                    (0, 9, FrameKind::DepthRows, masked_pixels(&mask))
                );
            }
            HostMsg::DepthRowsChunk { seq, chunk, rows } => {
                assert_eq!((seq, chunk), (9, chunk_ix));
                chunk_ix += 1;
                rows.for_each_run(848, 480, |run| {
                    for (k, &d) in run.depth.iter().enumerate() {
                        let at = usize::from(run.row) * 848 + usize::from(run.u_start) + k;
                        assert_eq!(seen[at], 0);
                        seen[at] = 1;
                        assert_eq!(d, depth[at]);
                    }
                    Ok(())
                })
                .unwrap();
            }
            HostMsg::EndFrame { seq, chunks } => {
                assert_eq!((i, seq, chunks), (messages.len() - 1, 9, chunk_ix));
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(seen, mask);
}

#[test]
fn point_frames_carry_every_point_in_order() {
    let cloud: Vec<[f32; 3]> = (0..150)
        .map(|i| {
            [
                i as f32 * 0.37 - 20.0,
                (i % 7) as f32 * 0.5,
                300.0 + (i % 13) as f32 * 0.1,
            ]
        })
        .collect();
    let mut enc = FrameEncoder::points(3, &cloud).unwrap();
    let frames = encode_frame(&mut enc);
    assert_eq!(enc.stats().chunks, 3); // 64 + 64 + 22
    let mut got = Vec::new();
    for f in &frames[1..frames.len() - 1] {
        let m = feed_one(f).unwrap();
        let HostMsg::PointChunk { points, .. } = decode_host(&m).unwrap() else {
            panic!("not a point chunk")
        };
        for p in points.iter() {
            got.push(p.unwrap());
        }
    }
    let want: Vec<[i32; 3]> = cloud.iter().map(|p| point_to_wire(*p).unwrap()).collect();
    assert_eq!(got, want);
    std::println!(
        "points: {:.2} wire bytes per point",
        enc.stats().wire_bytes_per_point().unwrap()
    );
    let bad = [[0.0, f32::NAN, 1.0]];
    assert_eq!(
        FrameEncoder::points(1, &bad).err(),
        Some(WireError::PointNotRepresentable)
    );
    assert_eq!(bytes_per_masked_pixel(10, 0), None);
    assert_eq!(bytes_per_masked_pixel(3, 2), Some(1.5));
}

/// A message longer than the encoder accepts is refused by the decoder too, even when its
/// postcard bytes are well formed (found by the `wire_decode` fuzz target: a 1,600-byte
/// message decoded, then would not re-encode). The accumulator never delivers one.
#[test]
fn over_long_messages_do_not_decode() {
    let big = [1u8; MAX_CHUNK_DATA_BYTES + 100];
    let msg = HostMsg::DepthRowsChunk {
        seq: 1,
        chunk: 0,
        rows: DepthRowData::from_bytes(&big),
    };
    let mut raw = [0u8; 2 * MAX_FRAME_BYTES];
    let n = postcard::to_slice(&msg, &mut raw).unwrap().len();
    assert!(n > MAX_MESSAGE_BYTES);
    assert_eq!(decode_host(&raw[..n]), Err(WireError::MessageTooLong));
    assert_eq!(decode_device(&raw[..n]), Err(WireError::MessageTooLong));
    // At the limit a well-formed message still decodes.
    let header = n - big.len();
    let at_limit = MAX_MESSAGE_BYTES - header - 1;
    let msg = HostMsg::DepthRowsChunk {
        seq: 1,
        chunk: 0,
        rows: DepthRowData::from_bytes(&big[..at_limit]),
    };
    let n = postcard::to_slice(&msg, &mut raw).unwrap().len();
    assert!(n <= MAX_MESSAGE_BYTES, "{n}");
    assert_eq!(decode_host(&raw[..n]), Ok(msg));
}

#[test]
fn wire_error_display_is_informative() {
    let s = std::format!("{}", WireError::UnknownTag(9));
    assert_eq!(s, "unknown message tag 9");
    let s = std::format!("{}", WireError::MessageTooLong);
    assert!(s.contains("1012"));
}

/// The skin ring of [`mouth_scene`]'s mask for the tests: the pixels of the ellipse grown by
/// 8 px that are not in the mask, on even rows.
fn scene_ring(mask: &[u8]) -> Vec<u8> {
    let mut ring = std::vec![0u8; mask.len()];
    for v in (0..480usize).step_by(2) {
        for u in 0..848usize {
            let (du, dv) = (u as f32 - 424.0, v as f32 - 240.0);
            let grown = (du / 40.5) * (du / 40.5) + (dv / 38.5) * (dv / 38.5);
            let i = v * 848 + u;
            if grown <= 1.0 && mask[i] == 0 {
                ring[i] = 1;
            }
        }
    }
    ring
}

/// A frame with its skin ring: the ring's pixels follow the masked rows as `SkinRowsChunk`s,
/// numbered on with them; `BeginFrame` announces the masked pixels only; the service fed the
/// stream answers with what an estimator fed the rows and then the ring gives, bit for bit.
#[test]
fn skin_ring_chunks_follow_the_rows_and_reach_the_estimate() {
    use crate::service::{Identity, Service};
    let (depth, mask) = mouth_scene(7);
    let ring = scene_ring(&mask);
    let mut enc = FrameEncoder::depth_rows_with_skin(4, 848, &depth, &mask, &ring).unwrap();
    let frames = encode_frame(&mut enc);
    let s = enc.stats();
    assert_eq!(s.points, masked_pixels(&mask));
    assert_eq!(s.skin_pixels, masked_pixels(&ring));
    assert!(s.skin_pixels > 500, "{}", s.skin_pixels);
    let mut kinds = Vec::new();
    let mut ring_seen = std::vec![0u8; ring.len()];
    for (i, f) in frames.iter().enumerate() {
        let msg_bytes = feed_one(f).unwrap();
        match decode_host(&msg_bytes).unwrap() {
            HostMsg::DepthRowsChunk { chunk, .. } => kinds.push((chunk, false)),
            HostMsg::SkinRowsChunk { seq, chunk, rows } => {
                assert_eq!(seq, 4);
                kinds.push((chunk, true));
                rows.for_each_run(848, 480, |run| {
                    for k in 0..run.depth.len() {
                        ring_seen[usize::from(run.row) * 848 + usize::from(run.u_start) + k] = 1;
                    }
                    Ok(())
                })
                .unwrap();
            }
            HostMsg::EndFrame { chunks, .. } => assert_eq!(chunks, s.chunks),
            HostMsg::BeginFrame { .. } => assert_eq!(i, 0),
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(ring_seen, ring);
    // Chunks numbered 0.. in order, every ring chunk after every row chunk.
    assert!(kinds
        .iter()
        .enumerate()
        .all(|(i, (c, _))| usize::from(*c) == i));
    let Some(first_skin) = kinds.iter().position(|(_, skin)| *skin) else {
        panic!("no ring chunks")
    };
    assert!(kinds[first_skin..].iter().all(|(_, skin)| *skin));
    assert!(first_skin > 0);

    let intrinsics = d405();
    let config = Config {
        state: StatePolicy::Given(crate::MouthState::Open),
        ..Config::default()
    };
    let mut direct = crate::Estimator::<[crate::voxel::Voxel; 4096]>::new();
    direct.begin(&config).unwrap();
    for v in 0..480u16 {
        let r = usize::from(v) * 848..(usize::from(v) + 1) * 848;
        direct
            .push_depth_row(&intrinsics, v, &depth[r.clone()], &mask[r.clone()])
            .unwrap();
    }
    for v in 0..480usize {
        let row = &ring[v * 848..(v + 1) * 848];
        let mut u = 0;
        while u < 848 {
            if row[u] == 0 {
                u += 1;
                continue;
            }
            let start = u;
            while u < 848 && row[u] != 0 {
                u += 1;
            }
            let d = &depth[v * 848 + start..v * 848 + u];
            direct
                .push_skin_run(&intrinsics, v as u16, start as u16, d)
                .unwrap();
        }
    }
    assert!(direct.skin().offered() > 500);
    let want = direct.finish();

    let mut svc = Service::<[crate::voxel::Voxel; 4096]>::new(Identity {
        board: "test",
        firmware: FirmwareVersion {
            major: 0,
            minor: 0,
            patch: 0,
        },
    });
    let mut replies = Vec::new();
    let configure = frame_of(&HostMsg::Configure { intrinsics, config });
    svc.on_bytes(&configure, &mut |f: &[u8]| replies.push(f.to_vec()));
    for f in &frames {
        svc.on_bytes(f, &mut |f: &[u8]| replies.push(f.to_vec()));
    }
    let Some(last) = replies.last() else {
        panic!("no reply")
    };
    let msg = feed_one(last).unwrap();
    let DeviceMsg::Result { seq, outcome } = decode_device(&msg).unwrap() else {
        panic!("not a result: {replies:?}")
    };
    assert_eq!(seq, 4);
    assert_eq!(outcome, want);
    assert_eq!(svc.estimator().skin().offered(), direct.skin().offered());

    // Ring pixels belong to depth-row frames only.
    svc.handle(&HostMsg::BeginFrame {
        seq: 5,
        kind: FrameKind::Points,
        points: 0,
    });
    let reply = svc.handle(&HostMsg::SkinRowsChunk {
        seq: 5,
        chunk: 0,
        rows: DepthRowData::from_bytes(&ROWS_EXAMPLE),
    });
    assert_eq!(
        reply,
        Some(DeviceMsg::OutOfSequence {
            seq: 5,
            fault: SequenceFault::WrongKind
        })
    );
}
