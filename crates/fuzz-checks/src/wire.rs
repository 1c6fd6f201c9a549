//! The targets `wire_decode` and `reassembler`.

use std::time::{Duration, Instant};

use std::convert::Infallible;

use pcs_wire::{
    AuthKey, CompletedFrame, DecodeError, FrameEncoder, FrameHeader, HEADER_LEN,
    MAX_POINTS_PER_DATAGRAM, POINT_LEN, Reassembler, ReassemblerConfig, ReassemblyStats, V2Options,
    WirePoint, decode, decode_into, decode_parity, decode_with, is_parity, seq_is_newer,
};

/// The key the checks hold: inputs tagged with it (by the seeds) take the
/// authenticated path too.
pub const FUZZ_KEY: &[u8] = b"pcs fuzz key 0123456789";

/// One buffer as a received datagram: never a panic, accepted exactly when
/// it obeys the rules of docs/PROTOCOL.md sections 7 (version 1) and 18
/// (version 2), read here independently of the decoder, with the points
/// the document's decoding gives; the same with the fuzz key, and in the
/// receivers' one-pass decoder.
pub fn wire_decode(data: &[u8]) {
    if data.get(4) == Some(&2) {
        return wire_decode_v2(data);
    }
    if data.get(4) == Some(&0x82) {
        wire_decode_parity(data);
    }
    let result = decode(data);
    assert_eq!(
        result.is_ok(),
        follows_the_rules(data),
        "{data:02x?}: {result:?}"
    );
    let key = AuthKey::new(FUZZ_KEY).expect("a valid key");
    let with_key = decode_with(data, Some(&key));
    // A receiver with a key refuses version 1 as soon as it reads the
    // version: it cannot carry a tag.
    let is_v1 = data.len() >= 5 && data[..4] == *b"PCSD" && data[4] == 1;
    if is_v1 {
        assert_eq!(with_key.err(), Some(DecodeError::MissingTag));
    } else {
        assert_eq!(with_key.err(), result.as_ref().err().copied());
    }
    let mut out = vec![WirePoint::default(); 3];
    let one_pass = decode_into(data, None, &mut out);
    assert_eq!(
        one_pass.as_ref().ok(),
        result.as_ref().ok().map(|d| d.header())
    );
    if let Ok(d) = result {
        assert_eq!(out, d.points().collect::<Vec<_>>());
        let h = d.header();
        let n = usize::from(h.points_in_datagram);
        assert!(n <= MAX_POINTS_PER_DATAGRAM);
        assert_eq!(data.len(), HEADER_LEN + n * POINT_LEN);
        assert!(h.datagram_index < h.datagram_count);
        assert_eq!(d.len(), n);
        assert_eq!(d.points().count(), n);
        assert!(u64::from(h.first_point) + n as u64 <= u64::from(h.frame.points_in_frame));
    }
}

/// [`wire_decode`] on a buffer made a version-2 datagram (first byte even)
/// or a parity datagram (odd): its first 5 bytes are replaced by the magic
/// and that version, so every input exercises their rules.
pub fn wire_decode_v2_or_parity(data: &[u8]) {
    let mut d = data.to_vec();
    let version = if d.first().is_some_and(|b| b & 1 == 1) {
        0x82
    } else {
        2
    };
    if d.len() >= 5 {
        d[..4].copy_from_slice(b"PCSD");
        d[4] = version;
    }
    wire_decode(&d);
}

/// A parity datagram: the data decoders drop it as an unknown version, and
/// the parity decoder agrees with [`parity_by_the_rules`], with and without
/// the fuzz key.
fn wire_decode_parity(data: &[u8]) {
    for key in [None, Some(&AuthKey::new(FUZZ_KEY).expect("a valid key"))] {
        let expected = if data.starts_with(b"PCSD") {
            DecodeError::UnsupportedVersion(0x82)
        } else {
            DecodeError::BadMagic
        };
        assert_eq!(decode_with(data, key).err(), Some(expected));
        let result = decode_parity(data, key);
        assert_eq!(
            result.as_ref().err().map(|e| e.kind().name()),
            parity_by_the_rules(data, key).err(),
            "{data:02x?} (key: {})",
            key.is_some()
        );
        if let Ok(p) = result {
            assert!(p.group_len >= 1 && p.group_first < p.datagram_count);
            assert_eq!(p.authenticated, key.is_some());
            assert!(p.block.len() + 48 <= data.len());
        }
    }
}

/// Section 25 of docs/PROTOCOL.md, from the document's numbers.
fn parity_by_the_rules(b: &[u8], key: Option<&AuthKey>) -> Result<(), &'static str> {
    if b.get(..4) != Some(b"PCSD") {
        return Err("bad_magic");
    }
    let tagged = b.get(5).is_some_and(|f| f & 1 == 1);
    if b.len() < 48 || (tagged && b.len() < 64) {
        return Err("too_short");
    }
    if b.len() > 1472 {
        return Err("too_long");
    }
    if let Some(key) = key {
        if !tagged {
            return Err("missing_tag");
        }
        if key.tag(&b[..b.len() - 16])[..] != b[b.len() - 16..] {
            return Err("bad_tag");
        }
    }
    let first = le(b, 10, 2);
    let count = le(b, 12, 2);
    let len = le(b, 14, 2);
    let points_in_frame = le(b, 36, 4);
    if count == 0 {
        return Err("zero_datagram_count");
    }
    if count > points_in_frame.max(1) {
        return Err("too_many_datagrams");
    }
    if len == 0 || len > 32 || first + len > count {
        return Err("bad_group");
    }
    Ok(())
}

/// A version-2 frame sent with parity through a damaging link. Input:
/// `[k][points: u16 LE][seed: u32 LE]`, then one byte per datagram sent:
/// `0` loses it, `1..=3` flips bit `next byte` of it, anything else lets it
/// through (the input ending lets the rest through). Every datagram is
/// tagged and the receiver holds the key, so: a frame delivered is exactly
/// the frame sent; if nothing was damaged and no group lost more than one
/// of its datagrams (data or parity), the frame is delivered, every loss
/// repaired; and no repair fails unless something was damaged.
pub fn parity_repair(data: &[u8]) {
    let [k, lo, hi, s0, s1, s2, s3, link @ ..] = data else {
        return;
    };
    let k = u16::from(*k % 32) + 1;
    let n = usize::from(u16::from_le_bytes([*lo, *hi]) % 4000);
    let mut x = u32::from_le_bytes([*s0, *s1, *s2, *s3]) | 1;
    let points: Vec<WirePoint> = (0..n)
        .map(|i| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            // Mostly neighbours, sometimes a jump, as a real cloud.
            let jump = if x % 16 == 0 { (x >> 8) as i16 } else { 0 };
            WirePoint::new(
                ((i % 200) as i16).wrapping_add(jump),
                (i / 200) as i16 * 7,
                (x % 9) as i16,
                (x >> 20) as u16 & 0x7fff,
            )
        })
        .collect();
    let header = FrameHeader {
        camera_id: 1,
        frame_seq: 5,
        capture_time_ns: 1_000_000,
        sent_time_ns: 1_000_001,
        points_in_frame: n as u32,
    };
    let key = AuthKey::new(FUZZ_KEY).expect("a valid key");
    let mut encoder = FrameEncoder::v2(V2Options {
        field_id: 0,
        key: Some(key.clone()),
        parity: k,
    });
    let mut sent = Vec::new();
    encoder
        .encode(&header, &points, |d| {
            sent.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .expect("a frame within the limits");
    let mut r = Reassembler::with_config(ReassemblerConfig {
        key: Some(key),
        max_points_in_frame: 4000,
        ..ReassemblerConfig::new(1)
    });
    let now = Instant::now();
    let mut link = link.iter();
    let (mut damaged, mut group_losses, mut worst_group) = (false, 0u32, 0u32);
    let mut delivered = None;
    for mut d in sent {
        // A group is its data datagrams and the parity after them.
        let parity = is_parity(&d);
        match link.next().copied().unwrap_or(255) {
            0 => group_losses += 1,
            1..=3 => {
                let bit = usize::from(link.next().copied().unwrap_or(0)) % (d.len() * 8);
                d[bit / 8] ^= 1 << (bit % 8);
                damaged = true;
                delivered = delivered.or(r.push(&d, now));
            }
            _ => delivered = delivered.or(r.push(&d, now)),
        }
        if parity {
            worst_group = worst_group.max(group_losses);
            group_losses = 0;
        }
        assert!(r.kept_datagram_bytes() <= r.max_kept_datagram_bytes());
    }
    let s = *r.stats();
    assert_counted_once(&s);
    if let Some(f) = &delivered {
        assert_eq!(f.points, points);
    }
    if !damaged {
        assert_eq!(s.repair_failed, 0, "{s:?}");
        if worst_group <= 1 {
            assert!(delivered.is_some(), "k {k}, {n} points: {s:?}");
        }
    }
}

/// Version 2: without a key, with the fuzz key and in one pass, each
/// decoder agrees with [`v2_by_the_rules`].
fn wire_decode_v2(data: &[u8]) {
    let key = AuthKey::new(FUZZ_KEY).expect("a valid key");
    for key in [None, Some(&key)] {
        let result = decode_with(data, key);
        let expected = v2_by_the_rules(data, key);
        assert_eq!(
            result.as_ref().err().map(|e| e.kind().name()),
            expected.as_ref().err().copied(),
            "{data:02x?} (key: {})",
            key.is_some()
        );
        let mut out = vec![WirePoint::default(); 3];
        let one_pass = decode_into(data, key, &mut out);
        assert_eq!(one_pass.as_ref().err(), result.as_ref().err());
        if let (Ok(d), Ok(points)) = (&result, &expected) {
            let h = d.header();
            assert_eq!(d.points().collect::<Vec<_>>(), *points);
            assert_eq!(out, *points);
            assert_eq!(one_pass.ok().as_ref(), Some(h));
            assert_eq!(d.points().len(), points.len());
            assert_eq!(usize::from(h.points_in_datagram), points.len());
            assert!(data.len() <= 1472);
            assert!(h.datagram_index < h.datagram_count);
            assert_eq!(d.is_authenticated(), key.is_some());
        } else {
            assert!(out.is_empty(), "no point of a rejected datagram is kept");
        }
    }
}

/// Section 18 of docs/PROTOCOL.md, from the document's numbers and steps
/// rather than the crate's code: the points, or the name of the first rule
/// broken.
fn v2_by_the_rules(b: &[u8], key: Option<&AuthKey>) -> Result<Vec<WirePoint>, &'static str> {
    if b.get(..4) != Some(b"PCSD") {
        return Err("bad_magic");
    }
    let tagged = b.get(5).is_some_and(|f| f & 1 == 1);
    if b.len() < 44 || (tagged && b.len() < 60) {
        return Err("too_short");
    }
    if b.len() > 1472 {
        return Err("too_long");
    }
    let body = if tagged { &b[..b.len() - 16] } else { b };
    if let Some(key) = key {
        if !tagged {
            return Err("missing_tag");
        }
        if key.tag(body)[..] != b[b.len() - 16..] {
            return Err("bad_tag");
        }
    }
    let index = le(b, 10, 2);
    let count = le(b, 12, 2);
    let n = le(b, 14, 2);
    let points_in_frame = le(b, 36, 4);
    let first = le(b, 40, 4);
    let checks = [
        (count == 0, "zero_datagram_count"),
        (index >= count, "bad_index"),
        (n > 2048, "too_many_points"),
        (first + n > points_in_frame, "points_beyond_frame"),
        (
            (index == 0 && first != 0) || first < index,
            "bad_first_point",
        ),
        // (index < count here: bad_index is checked first.)
        (
            first + n + count.saturating_sub(1 + index) > points_in_frame,
            "too_many_datagrams",
        ),
        (n == 0 && points_in_frame > 0, "empty_datagram"),
        (
            index + 1 == count && first + n != points_in_frame,
            "bad_point_count",
        ),
    ];
    if let Some((_, name)) = checks.iter().find(|(broken, _)| *broken) {
        return Err(name);
    }
    let block = &body[44..];
    if n == 0 {
        return if block.is_empty() {
            Ok(Vec::new())
        } else {
            Err("trailing_bytes")
        };
    }
    if block.len() < 11 {
        return Err("truncated_points");
    }
    let mut p = [
        le(block, 0, 2) as u16,
        le(block, 2, 2) as u16,
        le(block, 4, 2) as u16,
        le(block, 6, 2) as u16 & 0x7fff,
    ];
    let ks: Vec<u32> = block[8..11]
        .iter()
        .flat_map(|&b| [u32::from(b & 15), u32::from(b >> 4)])
        .collect();
    let mut bits = block[11..]
        .iter()
        .flat_map(|&byte| (0..8).map(move |i| (byte >> i) & 1));
    let mut take = |n: u32| -> Result<u64, &'static str> {
        (0..n).try_fold(0u64, |acc, i| {
            let bit = bits.next().ok_or("truncated_points")?;
            Ok(acc | (u64::from(bit) << i))
        })
    };
    fn code(
        take: &mut dyn FnMut(u32) -> Result<u64, &'static str>,
        k: u32,
        max: u64,
    ) -> Result<u64, &'static str> {
        let mut zeros = 0;
        while take(1)? == 0 {
            zeros += 1;
            if zeros > 16 {
                return Err("bad_code");
            }
        }
        let w = (1u64 << (zeros + k)) | take(zeros + k)?;
        let v = w - (1u64 << k);
        if v > max { Err("bad_code") } else { Ok(v) }
    }
    let unzigzag = |v: u64| ((v >> 1) as i64) ^ -((v & 1) as i64);
    let point = |p: &[u16; 4]| WirePoint::new(p[0] as i16, p[1] as i16, p[2] as i16, p[3]);
    let mut out = vec![point(&p)];
    for _ in 1..n {
        for (c, &k) in p.iter_mut().zip(&ks).take(3) {
            *c = (i64::from(*c) + unzigzag(code(&mut take, k, 0xffff)?)) as u16;
        }
        if take(1)? == 1 {
            let mut rgb = [(p[3] >> 10) & 31, (p[3] >> 5) & 31, p[3] & 31];
            for (c, &k) in rgb.iter_mut().zip(&ks[3..]) {
                *c = (i64::from(*c) + unzigzag(code(&mut take, k, 31)?)).rem_euclid(32) as u16;
            }
            p[3] = (rgb[0] << 10) | (rgb[1] << 5) | rgb[2];
        }
        out.push(point(&p));
    }
    let rest: Vec<u64> = std::iter::from_fn(|| take(1).ok()).collect();
    if rest.len() >= 8 {
        return Err("trailing_bytes");
    }
    if rest.contains(&1) {
        return Err("bad_padding");
    }
    Ok(out)
}

fn le(b: &[u8], at: usize, n: usize) -> u64 {
    b[at..at + n]
        .iter()
        .rev()
        .fold(0u64, |acc, &x| (acc << 8) | u64::from(x))
}

/// Section 7 of docs/PROTOCOL.md, from the document's numbers rather than
/// the crate's constants.
fn follows_the_rules(b: &[u8]) -> bool {
    if b.len() < 44 || &b[..4] != b"PCSD" || b[4] != 1 {
        return false;
    }
    let points_in_frame = le(b, 28, 4);
    let first = le(b, 32, 4);
    let index = le(b, 36, 2);
    let count = le(b, 38, 2);
    let n = le(b, 40, 2);
    let expected_count = points_in_frame.div_ceil(178).max(1);
    count >= 1
        && index < count
        && n <= 178
        && b.len() as u64 == 44 + 8 * n
        && first == index * 178
        && first + n <= points_in_frame
        && count == expected_count
        && n == if index + 1 < count {
            178
        } else {
            points_in_frame - first
        }
}

/// How long [`reassembler`] keeps a frame in progress: the inputs' delays
/// (up to 255 ms a record) go past it, so frames are evicted.
pub const REASSEMBLER_INCOMPLETE_TIMEOUT: Duration = Duration::from_millis(100);

/// A sequence of datagrams for camera 1, as records of
/// `[delay_ms: u8][len: u16 LE][len bytes]` (a short last record takes what
/// is left); time moves on by each record's delay, so frames time out.
/// Never a panic; every emitted frame has exactly its announced points;
/// memory stays within its bound; every datagram is counted exactly once.
/// The same input goes to a second reassembler delivering partial frames:
/// there every partial frame has some but not all of its points, frames are
/// delivered in sequence order and never twice (within one stream), and
/// points delivered never exceed points announced.
/// Returns the counters of the complete-only reassembler, so a test can see
/// what an input exercised.
pub fn reassembler(data: &[u8]) -> ReassemblyStats {
    let mut config = ReassemblerConfig::new(1);
    // Small, so a fuzzer can fill and evict slots.
    config.max_points_in_frame = 2000;
    config.incomplete_timeout = REASSEMBLER_INCOMPLETE_TIMEOUT;
    let mut r = Reassembler::with_config(config.clone());
    let mut keyed = Reassembler::with_config(ReassemblerConfig {
        key: Some(AuthKey::new(FUZZ_KEY).expect("a valid key")),
        ..config.clone()
    });
    let mut partial = PartialCheck::new(ReassemblerConfig {
        deliver_partial: true,
        ..config
    });
    let mut now = Instant::now();
    let mut rest = data;
    while let [delay, lo, hi, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*lo, *hi])).min(tail.len());
        let (datagram, next) = tail.split_at(len);
        now += Duration::from_millis(u64::from(*delay));
        if let Some(f) = r.push(datagram, now) {
            assert_eq!(f.points.len() as u64, u64::from(f.header.points_in_frame));
            r.recycle(f.points);
        }
        assert!(r.buffered_points() <= r.max_buffered_points());
        assert!(r.kept_datagram_bytes() <= r.max_kept_datagram_bytes());
        if let Some(f) = keyed.push(datagram, now) {
            assert_eq!(f.points.len() as u64, u64::from(f.header.points_in_frame));
            keyed.recycle(f.points);
        }
        partial.push(datagram, now);
        rest = next;
    }
    partial.expire(now + REASSEMBLER_INCOMPLETE_TIMEOUT);
    let s = *r.stats();
    assert_counted_once(&s);
    let k = *keyed.stats();
    assert_counted_once(&k);
    // With the key, no version-1 datagram gets past decoding.
    assert!(k.decode_errors.unsupported_version <= s.decode_errors.unsupported_version);
    let p = *partial.r.stats();
    assert_counted_once(&p);
    assert!(p.points_delivered <= p.points_announced, "{p:?}");
    assert!(p.partial_frames <= p.incomplete_frames, "{p:?}");
    s
}

fn assert_counted_once(s: &ReassemblyStats) {
    let counted = s.decode_errors.total()
        + s.foreign_field
        + s.foreign_camera
        + s.too_large
        + s.stale
        + s.inconsistent
        + s.duplicates
        + s.accepted
        + s.parity_datagrams;
    assert_eq!(counted, s.datagrams);
}

/// A reassembler delivering partial frames, and what it delivered last.
struct PartialCheck {
    r: Reassembler,
    last_delivered: Option<u32>,
    restarts: u64,
}

impl PartialCheck {
    fn new(config: ReassemblerConfig) -> Self {
        Self {
            r: Reassembler::with_config(config),
            last_delivered: None,
            restarts: 0,
        }
    }

    fn push(&mut self, datagram: &[u8], now: Instant) {
        let complete = self.r.push(datagram, now);
        self.delivered_all(complete);
    }

    fn expire(&mut self, now: Instant) {
        self.r.expire(now);
        self.delivered_all(None);
    }

    /// Checks the waiting partial frames, then the complete one, in the
    /// order a caller delivers them.
    fn delivered_all(&mut self, complete: Option<CompletedFrame>) {
        while let Some(f) = self.r.pop_partial() {
            assert!(f.is_partial());
            assert!(!f.points.is_empty());
            let fraction = f.received_fraction();
            assert!(fraction > 0.0 && fraction < 1.0, "{fraction}");
            self.delivered(f);
        }
        // Partial frames waiting through a restart are the old stream's; the
        // new one may start from any sequence number.
        if self.r.stats().stream_restarts != self.restarts {
            self.restarts = self.r.stats().stream_restarts;
            self.last_delivered = None;
        }
        if let Some(f) = complete {
            assert_eq!(f.points.len() as u64, u64::from(f.header.points_in_frame));
            self.delivered(f);
        }
        assert!(self.r.buffered_points() <= self.r.max_buffered_points());
    }

    fn delivered(&mut self, f: CompletedFrame) {
        let seq = f.header.frame_seq;
        if let Some(last) = self.last_delivered {
            assert!(
                seq_is_newer(seq, last),
                "frame {seq} delivered after frame {last}"
            );
        }
        self.last_delivered = Some(seq);
        self.r.recycle(f.points);
    }
}

#[cfg(test)]
mod tests {
    use std::convert::Infallible;

    use pcs_wire::{FrameHeader, WirePoint, encode_frame};

    use super::*;

    /// The two datagrams of a 179-point frame, the second `delay_ms` after
    /// the first.
    fn two_datagrams_apart(delay_ms: u8) -> Vec<u8> {
        let header = FrameHeader {
            camera_id: 1,
            frame_seq: 5,
            capture_time_ns: 1_000,
            sent_time_ns: 2_000,
            points_in_frame: 179,
        };
        let points = vec![WirePoint::new(1, 2, 3, 4); 179];
        let mut datagrams = Vec::new();
        encode_frame(&header, &points, |d| {
            datagrams.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
        assert_eq!(datagrams.len(), 2);
        let mut data = Vec::new();
        for (delay, d) in [(0, &datagrams[0]), (delay_ms, &datagrams[1])] {
            data.push(delay);
            data.extend_from_slice(&(d.len() as u16).to_le_bytes());
            data.extend_from_slice(d);
        }
        data
    }

    #[test]
    fn a_frame_in_progress_for_the_timeout_is_evicted() {
        let just_in_time = reassembler(&two_datagrams_apart(99));
        assert_eq!(just_in_time.frames_completed, 1);
        assert_eq!(just_in_time.incomplete_frames, 0);

        let late = reassembler(&two_datagrams_apart(100));
        assert_eq!(late.frames_completed, 0);
        assert_eq!(late.incomplete_frames, 1, "{late:?}");
        assert_eq!(late.lost_datagrams, 1);
    }

    #[test]
    fn the_partial_path_is_checked_on_the_same_input() {
        let data = two_datagrams_apart(100);
        assert_eq!(reassembler(&data).incomplete_frames, 1);
        let mut config = ReassemblerConfig::new(1);
        config.deliver_partial = true;
        let mut check = PartialCheck::new(config);
        let (mut now, mut rest) = (Instant::now(), &data[..]);
        while let [delay, lo, hi, tail @ ..] = rest {
            let len = usize::from(u16::from_le_bytes([*lo, *hi]));
            now += Duration::from_millis(u64::from(*delay));
            check.push(&tail[..len], now);
            rest = &tail[len..];
        }
        // The first datagram timed out into a partial frame; the second,
        // late, was stale instead of a second delivery.
        let s = check.r.stats();
        assert_eq!((s.partial_frames, s.frames_completed, s.stale), (1, 0, 1));
        assert_eq!(check.last_delivered, Some(5));
    }

    #[test]
    fn decoding_follows_the_documented_rules() {
        let header = FrameHeader {
            camera_id: 3,
            frame_seq: 1,
            capture_time_ns: 1,
            sent_time_ns: 2,
            points_in_frame: 1,
        };
        let mut datagram = Vec::new();
        encode_frame(&header, &[WirePoint::new(0, 0, 0, 0)], |d| {
            datagram = d.to_vec();
            Ok::<(), Infallible>(())
        })
        .unwrap();
        assert!(follows_the_rules(&datagram));
        wire_decode(&datagram);
        // One point too many for the frame it claims: both say no.
        let mut bad = datagram.clone();
        bad[28] = 0;
        assert!(!follows_the_rules(&bad));
        wire_decode(&bad);
    }
}
