//! Seeded, reproducible faults on a byte stream cut into wire frames: what `mouthpose relay`
//! does to the bytes between the host and the device. Pure: no clock, no I/O.
//!
//! A [`Framer`] cuts each direction's stream at the `0x00` delimiters into wire frames; an
//! [`Injector`] decides, for each frame, which faults to apply, from its own random generator
//! seeded with `(seed, direction, frame index)`. The same seed and the same frames therefore
//! give the same faults, whatever the timing of the reads; a decision for one frame does not
//! shift those for the frames after it.
//!
//! # Faults ([`FaultKind`]), each with a probability per wire frame
//! | kind | what happens to the frame |
//! | --- | --- |
//! | `flip` | one bit of one byte (the delimiter included) is inverted |
//! | `drop` | one byte (the delimiter included) is left out |
//! | `insert` | one random byte is put in before a random byte of the frame |
//! | `truncate` | the frame is cut short: a random tail of its body is lost, and its delimiter with probability 1/2 |
//! | `garbage` | 1-16 random non-zero bytes go before the frame, followed by a `0x00` with probability 1/2 (else they run into the frame) |
//! | `delay` | the direction stops for a random 1..=`MS` ms before the frame (order is kept) |
//! | `reset` | to the device only: the device is reset (power cycle) after a random part of the frame; the rest follows |
//!
//! Content faults (`flip`, `drop`, `insert`, `truncate`) and `reset` are not applied to a lone
//! `0x00` (an empty frame, which the receivers skip).
//!
//! # Spec ([`FaultSpec`], `relay --faults`)
//! ```text
//! SPEC := "none" | ITEM ("," ITEM)*
//! ITEM := [DIR "."] KIND "=" P [":" MS]
//! DIR  := "to-device" | "to-host"          (no DIR: both directions; reset: to the device)
//! P    := probability per wire frame, 0 to 1
//! MS   := delay only: the longest delay, ms (default 20)
//! ```
//! For example `flip=0.01,drop=0.005,to-host.delay=0.02:50,reset=0.001`.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which way the bytes go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Host to device.
    ToDevice,
    /// Device to host.
    ToHost,
}

impl Direction {
    /// Both, host to device first.
    pub const ALL: [Direction; 2] = [Direction::ToDevice, Direction::ToHost];

    /// `to-device` / `to-host`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::ToDevice => "to-device",
            Direction::ToHost => "to-host",
        }
    }

    fn salt(self) -> u64 {
        match self {
            Direction::ToDevice => 0x746F_2D64_6576_6963,
            Direction::ToHost => 0x746F_2D68_6F73_7421,
        }
    }
}

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// One bit inverted.
    Flip,
    /// One byte left out.
    Drop,
    /// One random byte put in.
    Insert,
    /// The frame cut short.
    Truncate,
    /// Random bytes before the frame.
    Garbage,
    /// The direction held up before the frame.
    Delay,
    /// The device reset in the middle of the frame.
    Reset,
}

impl FaultKind {
    /// Every kind, in the order they are applied.
    pub const ALL: [FaultKind; 7] = [
        FaultKind::Delay,
        FaultKind::Garbage,
        FaultKind::Truncate,
        FaultKind::Drop,
        FaultKind::Insert,
        FaultKind::Flip,
        FaultKind::Reset,
    ];

    /// The spec's name.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Flip => "flip",
            FaultKind::Drop => "drop",
            FaultKind::Insert => "insert",
            FaultKind::Truncate => "truncate",
            FaultKind::Garbage => "garbage",
            FaultKind::Delay => "delay",
            FaultKind::Reset => "reset",
        }
    }

    fn index(self) -> usize {
        match self {
            FaultKind::Flip => 0,
            FaultKind::Drop => 1,
            FaultKind::Insert => 2,
            FaultKind::Truncate => 3,
            FaultKind::Garbage => 4,
            FaultKind::Delay => 5,
            FaultKind::Reset => 6,
        }
    }
}

impl FromStr for FaultKind {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                SpecError(format!(
                    "unknown fault `{s}` (flip, drop, insert, truncate, garbage, delay, reset)"
                ))
            })
    }
}

/// Default longest delay, ms.
pub const DEFAULT_DELAY_MAX_MS: u64 = 20;
/// Most garbage bytes put in at once.
pub const MAX_GARBAGE_BYTES: usize = 16;
/// Before a reset: time for the first part of the frame to reach the device.
pub const RESET_LEAD: Duration = Duration::from_millis(5);
/// After a reset: time for the device to take it before the rest of the frame.
pub const RESET_SETTLE: Duration = Duration::from_millis(20);

/// A bad `--faults` spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpecError(pub String);

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SpecError {}

/// Fault probabilities of one direction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rates {
    /// Probability per wire frame of each [`FaultKind`] (by `FaultKind::index`).
    pub p: [f64; 7],
    /// Longest delay, ms.
    pub delay_max_ms: u64,
}

impl Rates {
    /// The probability of `kind`.
    pub fn get(&self, kind: FaultKind) -> f64 {
        self.p[kind.index()]
    }

    /// Whether no fault can happen.
    pub fn is_none(&self) -> bool {
        self.p.iter().all(|&p| p == 0.0)
    }
}

/// Fault probabilities of both directions: a parsed `--faults` spec.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// Host to device.
    pub to_device: Rates,
    /// Device to host.
    pub to_host: Rates,
}

impl FaultSpec {
    /// No faults.
    pub fn none() -> FaultSpec {
        let r = Rates {
            p: [0.0; 7],
            delay_max_ms: DEFAULT_DELAY_MAX_MS,
        };
        FaultSpec {
            to_device: r,
            to_host: r,
        }
    }

    /// The rates of one direction.
    pub fn rates(&self, dir: Direction) -> &Rates {
        match dir {
            Direction::ToDevice => &self.to_device,
            Direction::ToHost => &self.to_host,
        }
    }

    fn rates_mut(&mut self, dir: Direction) -> &mut Rates {
        match dir {
            Direction::ToDevice => &mut self.to_device,
            Direction::ToHost => &mut self.to_host,
        }
    }

    /// Whether resets can happen (the relay then needs a way to reset the device).
    pub fn resets(&self) -> bool {
        self.to_device.get(FaultKind::Reset) > 0.0
    }
}

impl FromStr for FaultSpec {
    type Err = SpecError;

    fn from_str(s: &str) -> Result<Self, SpecError> {
        let mut spec = FaultSpec::none();
        let s = s.trim();
        if s == "none" || s.is_empty() {
            return Ok(spec);
        }
        for item in s.split(',').map(str::trim) {
            let (lhs, rhs) = item
                .split_once('=')
                .ok_or_else(|| SpecError(format!("`{item}`: expected KIND=P")))?;
            let (dirs, kind): (&[Direction], &str) = match lhs.split_once('.') {
                Some(("to-device", k)) => (&[Direction::ToDevice], k),
                Some(("to-host", k)) => (&[Direction::ToHost], k),
                Some((d, _)) => {
                    return Err(SpecError(format!(
                        "`{item}`: unknown direction `{d}` (to-device, to-host)"
                    )))
                }
                None => (&Direction::ALL, lhs),
            };
            let kind: FaultKind = kind.parse()?;
            let (p, ms) = match rhs.split_once(':') {
                Some((p, ms)) => (p, Some(ms)),
                None => (rhs, None),
            };
            let p: f64 = p
                .parse()
                .ok()
                .filter(|p: &f64| (0.0..=1.0).contains(p))
                .ok_or_else(|| SpecError(format!("`{item}`: P must be a number from 0 to 1")))?;
            let ms = match (ms, kind) {
                (None, _) => None,
                (Some(ms), FaultKind::Delay) => Some(
                    ms.trim_end_matches("ms")
                        .parse::<u64>()
                        .ok()
                        .filter(|&m| m >= 1)
                        .ok_or_else(|| {
                            SpecError(format!("`{item}`: MS must be a whole number of ms >= 1"))
                        })?,
                ),
                (Some(_), _) => return Err(SpecError(format!("`{item}`: only delay takes :MS"))),
            };
            if kind == FaultKind::Reset {
                if dirs == [Direction::ToHost] {
                    return Err(SpecError(format!(
                        "`{item}`: a reset happens in the middle of a frame to the device: use reset= or to-device.reset="
                    )));
                }
                spec.to_device.p[kind.index()] = p;
                continue;
            }
            for &d in dirs {
                let r = spec.rates_mut(d);
                r.p[kind.index()] = p;
                if let Some(ms) = ms {
                    r.delay_max_ms = ms;
                }
            }
        }
        Ok(spec)
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut items = Vec::new();
        for dir in Direction::ALL {
            let r = self.rates(dir);
            for k in FaultKind::ALL {
                let p = r.get(k);
                if p > 0.0 {
                    let ms = if k == FaultKind::Delay {
                        format!(":{}", r.delay_max_ms)
                    } else {
                        String::new()
                    };
                    items.push(format!("{}.{}={p}{ms}", dir.name(), k.name()));
                }
            }
        }
        if items.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&items.join(","))
        }
    }
}

/// What the relay does next, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Piece {
    /// Forward these bytes.
    Bytes(Vec<u8>),
    /// Hold the direction up this long.
    Pause(Duration),
    /// Reset the device.
    Reset,
}

/// What an [`Injector`] has seen and done, for one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct FaultCounts {
    /// Wire frames forwarded (lone `0x00`s included).
    pub frames: u64,
    /// Bytes that came in from the source.
    pub bytes: u64,
    /// Frames that reached the other end damaged: changed by a content fault, or garbage
    /// (run into a frame or standing alone).
    pub corrupted: u64,
    /// Bits inverted.
    pub flip: u64,
    /// Bytes left out.
    pub drop: u64,
    /// Bytes put in.
    pub insert: u64,
    /// Frames cut short.
    pub truncate: u64,
    /// Garbage runs put in.
    pub garbage: u64,
    /// Delays.
    pub delay: u64,
    /// Total delay, ms.
    pub delay_ms: u64,
    /// Device resets.
    pub reset: u64,
    /// Bytes forwarded as they came, without a delimiter after them (a stream's unfinished
    /// tail, flushed after a while).
    pub unframed_bytes: u64,
}

impl FaultCounts {
    fn bump(&mut self, kind: FaultKind) {
        match kind {
            FaultKind::Flip => self.flip += 1,
            FaultKind::Drop => self.drop += 1,
            FaultKind::Insert => self.insert += 1,
            FaultKind::Truncate => self.truncate += 1,
            FaultKind::Garbage => self.garbage += 1,
            FaultKind::Delay => self.delay += 1,
            FaultKind::Reset => self.reset += 1,
        }
    }
}

/// Cuts a byte stream into wire frames: each ends with its `0x00`.
#[derive(Debug, Clone, Default)]
pub struct Framer {
    pending: Vec<u8>,
}

impl Framer {
    /// An empty framer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes `bytes` and calls `frame` with each complete frame (delimiter included).
    pub fn push(&mut self, bytes: &[u8], frame: &mut impl FnMut(&[u8])) {
        let mut rest = bytes;
        while let Some(at) = rest.iter().position(|&b| b == 0) {
            let (head, tail) = rest.split_at(at + 1);
            if self.pending.is_empty() {
                frame(head);
            } else {
                self.pending.extend_from_slice(head);
                let f = std::mem::take(&mut self.pending);
                frame(&f);
            }
            rest = tail;
        }
        self.pending.extend_from_slice(rest);
    }

    /// Bytes held that no delimiter has ended yet.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Gives up the bytes held (to forward them as they are).
    pub fn take_pending(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.pending)
    }
}

/// Decides and applies the faults of one direction, frame by frame.
#[derive(Debug, Clone)]
pub struct Injector {
    seed: u64,
    dir: Direction,
    rates: Rates,
    index: u64,
    counts: FaultCounts,
}

impl Injector {
    /// The injector for `dir` with `spec`'s rates.
    pub fn new(seed: u64, dir: Direction, spec: &FaultSpec) -> Self {
        Injector {
            seed,
            dir,
            rates: *spec.rates(dir),
            index: 0,
            counts: FaultCounts::default(),
        }
    }

    /// What has been done so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// Counts bytes forwarded without faults (an unfinished tail).
    pub fn pass_unframed(&mut self, bytes: &[u8]) -> Piece {
        self.counts.bytes += bytes.len() as u64;
        self.counts.unframed_bytes += bytes.len() as u64;
        Piece::Bytes(bytes.to_vec())
    }

    /// The pieces to forward for one wire frame (`frame` ends with its `0x00`).
    pub fn frame(&mut self, frame: &[u8]) -> Vec<Piece> {
        let seed = self.seed ^ self.dir.salt() ^ self.index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.index += 1;
        self.counts.frames += 1;
        self.counts.bytes += frame.len() as u64;
        let mut out = Vec::new();
        let mut f = frame.to_vec();
        let body = frame.len() > 1;
        let mut damaged = false;
        for kind in FaultKind::ALL {
            let p = self.rates.get(kind);
            // Drawn for every kind, so that each decision uses the same random numbers
            // whatever the other rates are.
            let hit = rng.random::<f64>() < p;
            let applies = match kind {
                FaultKind::Delay | FaultKind::Garbage => true,
                FaultKind::Reset => body && self.dir == Direction::ToDevice && f.len() >= 2,
                _ => body && !f.is_empty(),
            };
            if !hit || !applies {
                continue;
            }
            self.counts.bump(kind);
            match kind {
                FaultKind::Delay => {
                    let ms = rng.random_range(1..=self.rates.delay_max_ms.max(1));
                    self.counts.delay_ms += ms;
                    out.push(Piece::Pause(Duration::from_millis(ms)));
                }
                FaultKind::Garbage => {
                    let n = rng.random_range(1..=MAX_GARBAGE_BYTES);
                    let mut g: Vec<u8> = (0..n).map(|_| rng.random_range(1..=255u8)).collect();
                    if rng.random::<bool>() {
                        g.push(0);
                    }
                    out.push(Piece::Bytes(g));
                    damaged = true;
                }
                FaultKind::Truncate => {
                    let body_len = f.len() - 1;
                    let keep = rng.random_range(1..=body_len.max(1)).min(body_len);
                    let keep_delimiter = rng.random::<bool>();
                    let delimiter = f.last().copied() == Some(0);
                    f.truncate(keep);
                    if keep_delimiter && delimiter {
                        f.push(0);
                    }
                    // Keeping the whole body and the delimiter would change nothing: lose the
                    // delimiter then.
                    if f == frame {
                        f.pop();
                    }
                    damaged = true;
                }
                FaultKind::Drop => {
                    let at = rng.random_range(0..f.len());
                    f.remove(at);
                    damaged = true;
                }
                FaultKind::Insert => {
                    let at = rng.random_range(0..f.len());
                    let b = rng.random::<u8>();
                    f.insert(at, b);
                    damaged = true;
                }
                FaultKind::Flip => {
                    let at = rng.random_range(0..f.len());
                    f[at] ^= 1 << rng.random_range(0..8u32);
                    damaged = true;
                }
                FaultKind::Reset => {
                    let at = rng.random_range(1..f.len());
                    let tail = f.split_off(at);
                    out.push(Piece::Bytes(std::mem::take(&mut f)));
                    out.push(Piece::Pause(RESET_LEAD));
                    out.push(Piece::Reset);
                    out.push(Piece::Pause(RESET_SETTLE));
                    f = tail;
                }
            }
        }
        if damaged {
            self.counts.corrupted += 1;
        }
        if !f.is_empty() {
            out.push(Piece::Bytes(f));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mouthpose_kernel::wire::{encode_host, unframe, HostMsg, MAX_FRAME_BYTES};

    fn frame_bytes(pieces: &[Piece]) -> Vec<u8> {
        pieces
            .iter()
            .filter_map(|p| match p {
                Piece::Bytes(b) => Some(b.clone()),
                _ => None,
            })
            .flatten()
            .collect()
    }

    fn ping(nonce: u32) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let n = encode_host(&HostMsg::Ping { nonce }, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    #[test]
    fn spec_parses_directions_and_delays() {
        let s: FaultSpec = "flip=0.01,to-host.drop=0.5,to-device.delay=0.2:50ms,reset=0.001"
            .parse()
            .unwrap();
        assert_eq!(s.to_device.get(FaultKind::Flip), 0.01);
        assert_eq!(s.to_host.get(FaultKind::Flip), 0.01);
        assert_eq!(s.to_host.get(FaultKind::Drop), 0.5);
        assert_eq!(s.to_device.get(FaultKind::Drop), 0.0);
        assert_eq!(s.to_device.delay_max_ms, 50);
        assert_eq!(s.to_host.delay_max_ms, DEFAULT_DELAY_MAX_MS);
        assert_eq!(s.to_device.get(FaultKind::Reset), 0.001);
        assert_eq!(s.to_host.get(FaultKind::Reset), 0.0);
        assert!(s.resets());
        // Display parses back to the same spec.
        assert_eq!(s.to_string().parse::<FaultSpec>().unwrap(), s);
        assert_eq!("none".parse::<FaultSpec>().unwrap(), FaultSpec::none());
    }

    #[test]
    fn bad_specs_are_typed_errors() {
        for bad in [
            "flip",
            "flip=2",
            "flip=-0.1",
            "bend=0.1",
            "sideways.flip=0.1",
            "flip=0.1:5",
            "delay=0.1:0",
            "to-host.reset=0.1",
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.0.contains('`'), "{bad}: {e}");
        }
    }

    #[test]
    fn framer_cuts_at_delimiters_whatever_the_pieces() {
        let mut stream = ping(1);
        stream.extend(ping(2));
        stream.push(0);
        stream.extend([5, 6]);
        for split in 0..stream.len() {
            let mut fr = Framer::new();
            let mut got = Vec::new();
            fr.push(&stream[..split], &mut |f| got.push(f.to_vec()));
            fr.push(&stream[split..], &mut |f| got.push(f.to_vec()));
            assert_eq!(got, vec![ping(1), ping(2), vec![0]], "split {split}");
            assert_eq!(fr.take_pending(), vec![5, 6]);
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_faults() {
        let spec: FaultSpec =
            "flip=0.3,drop=0.3,insert=0.3,truncate=0.3,garbage=0.3,delay=0.3,reset=0.3"
                .parse()
                .unwrap();
        let run = |seed| {
            let mut inj = Injector::new(seed, Direction::ToDevice, &spec);
            let out: Vec<Vec<Piece>> = (0..200).map(|i| inj.frame(&ping(i))).collect();
            (out, inj.counts())
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7).0, run(8).0);
    }

    #[test]
    fn every_content_fault_breaks_the_crc_or_the_framing() {
        for kind in [
            FaultKind::Flip,
            FaultKind::Drop,
            FaultKind::Insert,
            FaultKind::Truncate,
        ] {
            let spec: FaultSpec = format!("{}=1", kind.name()).parse().unwrap();
            let mut inj = Injector::new(3, Direction::ToHost, &spec);
            for i in 0..500 {
                let original = ping(i);
                let got = frame_bytes(&inj.frame(&original));
                assert_ne!(got, original, "{kind:?} changed nothing");
                // Whatever frames the receiver cuts out of it, none is intact (the bytes after
                // the last 0x00 run into the next frame).
                let mut parts: Vec<Vec<u8>> = got.split(|&b| b == 0).map(<[u8]>::to_vec).collect();
                parts.pop();
                for mut part in parts {
                    if !part.is_empty() {
                        assert!(unframe(&mut part).is_err(), "{kind:?}: an intact frame");
                    }
                }
            }
            let c = inj.counts();
            assert_eq!(c.frames, 500);
            assert_eq!(c.corrupted, 500, "{kind:?}: {c:?}");
        }
    }

    #[test]
    fn a_reset_splits_the_frame_and_keeps_its_bytes() {
        let spec: FaultSpec = "reset=1".parse().unwrap();
        let mut inj = Injector::new(1, Direction::ToDevice, &spec);
        let f = ping(9);
        let pieces = inj.frame(&f);
        assert!(matches!(
            pieces.as_slice(),
            [Piece::Bytes(a), Piece::Pause(_), Piece::Reset, Piece::Pause(_), Piece::Bytes(b)]
                if !a.is_empty() && !b.is_empty()
        ));
        assert_eq!(frame_bytes(&pieces), f);
        assert_eq!(inj.counts().reset, 1);
        assert_eq!(inj.counts().corrupted, 0);
        // A lone delimiter is never split, nor changed.
        assert_eq!(inj.frame(&[0]), vec![Piece::Bytes(vec![0])]);
        // No resets towards the host.
        let mut up = Injector::new(1, Direction::ToHost, &spec);
        assert_eq!(up.frame(&f), vec![Piece::Bytes(f.clone())]);
    }

    #[test]
    fn rates_are_roughly_honoured() {
        let spec: FaultSpec = "flip=0.1,delay=0.05:30".parse().unwrap();
        let mut inj = Injector::new(11, Direction::ToDevice, &spec);
        for i in 0..10_000 {
            for p in inj.frame(&ping(i)) {
                if let Piece::Pause(d) = p {
                    assert!((1..=30).contains(&(d.as_millis() as u64)));
                }
            }
        }
        let c = inj.counts();
        assert!((850..1150).contains(&c.flip), "{c:?}");
        assert!((400..600).contains(&c.delay), "{c:?}");
        assert_eq!(c.corrupted, c.flip);
        assert_eq!(c.drop + c.insert + c.truncate + c.garbage + c.reset, 0);
    }
}
