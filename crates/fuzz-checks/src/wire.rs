//! The targets `wire_decode` and `reassembler`.

use std::time::{Duration, Instant};

use pcs_wire::{
    CompletedFrame, HEADER_LEN, MAX_POINTS_PER_DATAGRAM, POINT_LEN, Reassembler, ReassemblerConfig,
    ReassemblyStats, decode, seq_is_newer,
};

/// One buffer as a received datagram: never a panic, accepted exactly when
/// it obeys the rules of docs/PROTOCOL.md section 7 (read here independently
/// of the decoder), and what is accepted is consistent.
pub fn wire_decode(data: &[u8]) {
    let result = decode(data);
    assert_eq!(
        result.is_ok(),
        follows_the_rules(data),
        "{data:02x?}: {result:?}"
    );
    if let Ok(d) = result {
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
        partial.push(datagram, now);
        rest = next;
    }
    partial.expire(now + REASSEMBLER_INCOMPLETE_TIMEOUT);
    let s = *r.stats();
    assert_counted_once(&s);
    let p = *partial.r.stats();
    assert_counted_once(&p);
    assert!(p.points_delivered <= p.points_announced, "{p:?}");
    assert!(p.partial_frames <= p.incomplete_frames, "{p:?}");
    s
}

fn assert_counted_once(s: &ReassemblyStats) {
    let counted = s.decode_errors.total()
        + s.foreign_camera
        + s.too_large
        + s.stale
        + s.inconsistent
        + s.duplicates
        + s.accepted;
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
