//! An independent framer: `COBS(message ‖ crc32_le(message)) 0x00`, written from the protocol
//! description (`docs/PROTOCOL.md`), not from the kernel's encoder. A harness uses it to put
//! arbitrary message bytes into an intact frame, and as a second opinion on the kernel's
//! framing.

use mouthpose_kernel::wire::crc::crc32;

/// COBS encoding of `data` (no delimiter): blocks of at most 254 non-zero bytes, each behind a
/// code byte of its length + 1.
pub fn cobs_encode(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + data.len() / 254 + 2);
    let mut code_at = 0;
    out.push(0);
    let mut code = 1u8;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
            continue;
        }
        out.push(b);
        code += 1;
        if code == 0xFF {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        }
    }
    out[code_at] = code;
    out
}

/// The complete frame of `message`: CRC appended, COBS-encoded, `0x00` delimiter.
pub fn frame(message: &[u8]) -> Vec<u8> {
    let mut raw = message.to_vec();
    raw.extend_from_slice(&crc32(message).to_le_bytes());
    let mut f = cobs_encode(&raw);
    f.push(0);
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use mouthpose_kernel::wire::{self, HostMsg};

    #[test]
    fn matches_the_kernels_framing() {
        let mut buf = [0u8; wire::MAX_FRAME_BYTES];
        for msg in [
            HostMsg::Hello { protocol: 1 },
            HostMsg::Ping { nonce: 0 },
            HostMsg::Ping { nonce: u32::MAX },
        ] {
            let n = wire::encode_host(&msg, &mut buf).unwrap();
            let mut copy = buf[..n - 1].to_vec();
            let message = wire::unframe(&mut copy).unwrap().to_vec();
            assert_eq!(frame(&message), &buf[..n]);
        }
        // 254-byte blocks: a run of 600 non-zero bytes.
        let long = [7u8; 600];
        let mut f = frame(&long);
        assert_eq!(f.pop(), Some(0));
        assert!(!f.contains(&0));
        assert_eq!(wire::unframe(&mut f).unwrap(), &long[..]);
    }
}
