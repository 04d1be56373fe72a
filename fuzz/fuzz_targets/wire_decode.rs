//! `wire_decode`: arbitrary bytes into the wire decoders.
//!
//! The bytes are tried three ways: as a message's postcard bytes, as one frame (between
//! delimiters), and as a byte stream cut into pieces for a `FrameAccumulator`.
//!
//! Asserts:
//! - no panic (and, in this debug-assertion build, no arithmetic overflow);
//! - a message that decodes re-encodes (never longer than it came), and
//!   decode -> encode -> decode -> encode gives the same frame bytes both times and the same
//!   message (decode-encode-decode is the identity);
//! - an undecodable message is typed: `MessageTooLong` exactly when it is longer than
//!   `MAX_MESSAGE_BYTES`, else `UnknownTag` exactly when its tag is unknown;
//! - chunk payloads: delta-coded points re-pack to the same points; depth runs stay inside the
//!   image, in pieces of at most `RUN_PIECE_PIXELS`, and add up to the pixel count returned;
//! - the accumulator reports exactly the frames and losses of a plain reference splitter (split
//!   at `0x00`, skip empty, `FrameTooLong` once past the capacity), whatever the piece sizes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mouthpose_fuzz::framing;
use mouthpose_kernel::wire::rows::RUN_PIECE_PIXELS;
use mouthpose_kernel::wire::{
    self, decode_device, decode_host, encode_device, encode_host, message_tag, DepthRowData,
    DeviceMsg, Feed, FrameAccumulator, HostMsg, PointData, WireError, DEVICE_MSG_TAGS,
    HOST_MSG_TAGS, MAX_FRAME_BYTES, MAX_MESSAGE_BYTES,
};

/// The message bytes inside a complete frame (delimiter included), by the kernel's unframe.
fn message_of(frame: &[u8]) -> Vec<u8> {
    assert_eq!(frame.last(), Some(&0), "frame without delimiter");
    let body = &frame[..frame.len() - 1];
    assert!(!body.contains(&0), "0x00 inside a frame");
    let mut copy = body.to_vec();
    let m = wire::unframe(&mut copy)
        .expect("an encoded frame unframes")
        .to_vec();
    // The independent framer agrees byte for byte.
    assert_eq!(
        framing::frame(&m),
        frame,
        "kernel and reference framing differ"
    );
    m
}

fn check_points(data: PointData<'_>) {
    let pts: Result<Vec<[i32; 3]>, WireError> = data.iter().collect();
    let Ok(pts) = pts else { return };
    let mut buf = [0u8; wire::MAX_CHUNK_DATA_BYTES];
    let (packed, n) = PointData::pack(&pts, &mut buf);
    assert_eq!(n, pts.len(), "every decoded chunk re-packs whole");
    assert!(
        packed.as_bytes().len() <= data.as_bytes().len(),
        "re-packed chunk is longer"
    );
    let back: Vec<[i32; 3]> = packed
        .iter()
        .map(|p| p.expect("re-packed points decode"))
        .collect();
    assert_eq!(back, pts, "points differ after re-packing");
}

fn check_rows(data: DepthRowData<'_>) {
    for (width, height) in [(u16::MAX, u16::MAX), (848, 480), (64, 8)] {
        let mut seen = 0u64;
        let r = data.for_each_run(width, height, |run| {
            assert!(
                !run.depth.is_empty() && run.depth.len() <= RUN_PIECE_PIXELS,
                "{run:?}"
            );
            assert!(run.row < height, "{run:?}");
            assert!(
                usize::from(run.u_start) + run.depth.len() <= usize::from(width),
                "run past the image width: {run:?}"
            );
            seen += run.depth.len() as u64;
            Ok(())
        });
        if let Ok(pixels) = r {
            assert_eq!(
                u64::from(pixels),
                seen,
                "pixel count differs from the runs delivered"
            );
        }
    }
}

fn check_host(m: &[u8], msg: &HostMsg<'_>) {
    let mut f1 = [0u8; MAX_FRAME_BYTES];
    let n1 = encode_host(msg, &mut f1).expect("a decoded host message re-encodes");
    let b1 = message_of(&f1[..n1]);
    assert!(
        b1.len() <= m.len(),
        "canonical encoding is longer than the input"
    );
    let msg2 = decode_host(&b1).expect("a re-encoded host message decodes");
    let mut f2 = [0u8; MAX_FRAME_BYTES];
    let n2 = encode_host(&msg2, &mut f2).expect("re-encodes twice");
    assert_eq!(&f1[..n1], &f2[..n2], "decode-encode is not stable");
    // Equal unless a float field is NaN (NaN != NaN; the bytes above still compare it).
    #[allow(clippy::eq_op)]
    let comparable = msg == msg;
    if comparable {
        assert_eq!(&msg2, msg, "decode-encode-decode is not the identity");
    }
    match msg {
        HostMsg::PointChunk { points, .. } => check_points(*points),
        HostMsg::DepthRowsChunk { rows, .. } => check_rows(*rows),
        _ => {}
    }
}

fn check_device(m: &[u8], msg: &DeviceMsg<'_>) {
    let mut f1 = [0u8; MAX_FRAME_BYTES];
    let n1 = encode_device(msg, &mut f1).expect("a decoded device message re-encodes");
    let b1 = message_of(&f1[..n1]);
    assert!(
        b1.len() <= m.len(),
        "canonical encoding is longer than the input"
    );
    let msg2 = decode_device(&b1).expect("a re-encoded device message decodes");
    let mut f2 = [0u8; MAX_FRAME_BYTES];
    let n2 = encode_device(&msg2, &mut f2).expect("re-encodes twice");
    assert_eq!(&f1[..n1], &f2[..n2], "decode-encode is not stable");
    #[allow(clippy::eq_op)]
    let comparable = msg == msg;
    if comparable {
        assert_eq!(&msg2, msg, "decode-encode-decode is not the identity");
    }
}

fn check_message(m: &[u8]) {
    let tag = message_tag(m);
    match decode_host(m) {
        Ok(msg) => check_host(m, &msg),
        Err(WireError::UnknownTag(t)) => {
            assert_eq!(Some(t), tag);
            assert!(t >= HOST_MSG_TAGS);
        }
        Err(WireError::Malformed) => assert!(tag.is_none_or(|t| t < HOST_MSG_TAGS)),
        Err(WireError::MessageTooLong) => assert!(m.len() > MAX_MESSAGE_BYTES),
        Err(e) => panic!("host decode: untyped error {e:?}"),
    }
    match decode_device(m) {
        Ok(msg) => check_device(m, &msg),
        Err(WireError::UnknownTag(t)) => {
            assert_eq!(Some(t), tag);
            assert!(t >= DEVICE_MSG_TAGS);
        }
        Err(WireError::Malformed) => assert!(tag.is_none_or(|t| t < DEVICE_MSG_TAGS)),
        Err(WireError::MessageTooLong) => assert!(m.len() > MAX_MESSAGE_BYTES),
        Err(e) => panic!("device decode: untyped error {e:?}"),
    }
}

/// What the accumulator should report for `stream`: `Ok(message)` or `Err(loss)` per event.
fn reference_events(stream: &[u8]) -> Vec<Result<Vec<u8>, WireError>> {
    let mut events = Vec::new();
    let mut segments = stream.split(|&b| b == 0).peekable();
    while let Some(seg) = segments.next() {
        let terminated = segments.peek().is_some();
        if seg.len() > MAX_FRAME_BYTES {
            events.push(Err(WireError::FrameTooLong));
        } else if terminated && !seg.is_empty() {
            let mut copy = seg.to_vec();
            events.push(wire::unframe(&mut copy).map(<[u8]>::to_vec));
        }
    }
    events
}

fn accumulator_events(stream: &[u8]) -> Vec<Result<Vec<u8>, WireError>> {
    let mut acc = FrameAccumulator::<MAX_FRAME_BYTES>::new();
    let mut events = Vec::new();
    // Piece sizes from a small LCG seeded by the length: 1 byte to a whole frame.
    let mut rng = stream.len() as u32 ^ 0x5EED;
    let mut rest = stream;
    while !rest.is_empty() {
        rng = rng.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let k = (1 + (rng >> 16) as usize % 1100).min(rest.len());
        let (mut piece, tail) = rest.split_at(k);
        rest = tail;
        loop {
            match acc.feed(piece) {
                Feed::Consumed => break,
                Feed::Frame { message, remaining } => {
                    assert!(message.len() + wire::CRC_BYTES < MAX_FRAME_BYTES);
                    events.push(Ok(message.to_vec()));
                    piece = remaining;
                }
                Feed::Error { error, remaining } => {
                    events.push(Err(error));
                    piece = remaining;
                }
            }
            assert!(
                acc.buffered() <= MAX_FRAME_BYTES,
                "accumulator past its capacity"
            );
        }
    }
    events
}

fuzz_target!(|data: &[u8]| {
    check_message(data);
    if !data.contains(&0) {
        let mut copy = data.to_vec();
        if let Ok(m) = wire::unframe(&mut copy) {
            let m = m.to_vec();
            let mut again = framing::frame(&m);
            again.pop();
            assert_eq!(
                wire::unframe(&mut again),
                Ok(&m[..]),
                "framing does not round trip"
            );
            check_message(&m);
        }
    }
    let got = accumulator_events(data);
    assert_eq!(
        got,
        reference_events(data),
        "accumulator differs from the reference splitter"
    );
    for m in got.iter().flatten() {
        check_message(m);
    }
});
