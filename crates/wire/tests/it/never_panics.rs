//! Property tests: arbitrary input never panics the decoder or the
//! reassembler, and damaged streams never yield a frame whose points differ
//! from the frame that was encoded (no mixing of frames).

use std::convert::Infallible;
use std::time::{Duration, Instant};

use pcs_wire::*;
use proptest::prelude::*;

const CAM: u16 = 9;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 128,
        ..ProptestConfig::default()
    }
}

/// Frame `k` of a test stream: every point carries its frame tag in x and its
/// index in y, so a frame made of the wrong datagrams is detectable.
fn make_frame(k: usize, seq: u32, n: usize, salt: u16) -> (FrameHeader, Vec<WirePoint>) {
    let capture_time_ns = 1_000_000_000_000 + k as u64 * 33_000_000;
    let header = FrameHeader {
        camera_id: CAM,
        frame_seq: seq,
        capture_time_ns,
        sent_time_ns: capture_time_ns + 1_000_000,
        points_in_frame: n as u32,
    };
    let points = (0..n)
        .map(|i| {
            WirePoint::new(
                k as i16,
                i as i16,
                (i as i16).wrapping_mul(salt as i16),
                (salt ^ i as u16) & 0x7fff,
            )
        })
        .collect();
    (header, points)
}

/// Small deterministic RNG so one proptest seed drives all the damage.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*; never zero state.
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: u64) -> u64 {
        if n == 0 { 0 } else { self.next() % n }
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1600)) {
        let _ = decode(&bytes);
        let mut r = Reassembler::new(CAM);
        let now = Instant::now();
        prop_assert!(r.push(&bytes, now).is_none() || bytes.len() >= HEADER_LEN);
        r.expire(now + Duration::from_secs(1));
    }

    #[test]
    fn random_headers_never_panic(
        fields in proptest::collection::vec(any::<u8>(), 39..=39),
        points in 0usize..200,
        camera_is_ours in any::<bool>(),
    ) {
        // Valid magic and version, random everything else, so decoding gets
        // past the first checks.
        let mut d = b"PCSD\x01".to_vec();
        d.extend_from_slice(&fields);
        if camera_is_ours {
            d[6..8].copy_from_slice(&CAM.to_le_bytes());
        }
        d.resize(HEADER_LEN + points * POINT_LEN, 0xa5);
        let mut r = Reassembler::new(CAM);
        let now = Instant::now();
        if let Some(f) = r.push(&d, now) {
            prop_assert_eq!(f.points.len() as u32, f.header.points_in_frame);
        }
        if let Ok(dg) = decode(&d) {
            prop_assert_eq!(dg.len(), usize::from(dg.header().points_in_datagram));
            prop_assert_eq!(dg.points().count(), dg.len());
        }
    }

    #[test]
    fn damaged_streams_never_mix_frames(
        sizes in proptest::collection::vec(0usize..700, 1..7),
        first_seq in prop_oneof![Just(u32::MAX - 2), Just(0u32), any::<u32>()],
        seed in 1u64..,
        drop_pct in 0u64..20,
        dup_pct in 0u64..20,
        mutate_pct in 0u64..30,
        junk_pct in 0u64..10,
        window in 1usize..12,
    ) {
        let mut rng = Rng(seed);
        let frames: Vec<_> = sizes
            .iter()
            .enumerate()
            .map(|(k, &n)| make_frame(k, first_seq.wrapping_add(k as u32), n, rng.next() as u16))
            .collect();

        let mut stream: Vec<(Vec<u8>, bool)> = Vec::new();
        for (h, pts) in &frames {
            encode_frame(h, pts, |d| {
                stream.push((d.to_vec(), false));
                Ok::<(), Infallible>(())
            })
            .unwrap();
        }
        // Local reordering: swap each datagram with one up to `window` ahead.
        for i in 0..stream.len() {
            let j = (i + rng.below(window as u64) as usize).min(stream.len() - 1);
            stream.swap(i, j);
        }
        let mut damaged: Vec<(Vec<u8>, bool)> = Vec::new();
        for (d, _) in stream {
            if rng.chance(drop_pct) {
                continue;
            }
            if rng.chance(dup_pct) {
                damaged.push((d.clone(), false));
            }
            if rng.chance(mutate_pct) {
                // At most one header byte per datagram. Payload bytes are
                // not mutated: the protocol relies on the UDP checksum for
                // them and cannot detect such damage.
                let mut m = d.clone();
                let at = rng.below(HEADER_LEN as u64) as usize;
                m[at] = rng.next() as u8;
                damaged.push((m, true));
            } else {
                damaged.push((d, false));
            }
            if rng.chance(junk_pct) {
                let len = rng.below(MAX_DATAGRAM_LEN as u64 + 100) as usize;
                let mut junk: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
                if rng.chance(50) && junk.len() >= 5 {
                    junk[..5].copy_from_slice(b"PCSD\x01");
                }
                damaged.push((junk, true));
            }
        }

        let mut config = ReassemblerConfig::new(CAM);
        config.incomplete_timeout = Duration::from_millis(50);
        let mut r = Reassembler::with_config(config);
        let t0 = Instant::now();
        let mut now = t0;
        let any_damage = damaged.iter().any(|(_, m)| *m);
        let mut emitted_seqs = Vec::new();
        for (d, _) in &damaged {
            now += Duration::from_millis(rng.below(8));
            if let Some(done) = r.push(d, now) {
                prop_assert_eq!(done.points.len() as u32, done.header.points_in_frame);
                if let Some(first) = done.points.first() {
                    let k = first.x_mm as usize;
                    prop_assert!(k < frames.len());
                    let (orig_header, orig_points) = &frames[k];
                    prop_assert_eq!(&done.points, orig_points, "points of exactly one frame");
                    if !any_damage {
                        prop_assert_eq!(&done.header, orig_header);
                    }
                } else if !any_damage {
                    prop_assert!(frames.iter().any(|(h, _)| *h == done.header));
                }
                emitted_seqs.push(done.header.frame_seq);
                r.recycle(done.points);
            }
            if rng.chance(10) {
                r.expire(now);
            }
        }
        // Without header damage, frames come out in sequence order, each once.
        if !any_damage {
            for w in emitted_seqs.windows(2) {
                prop_assert!(seq_is_newer(w[1], w[0]));
            }
        }
        let s = *r.stats();
        prop_assert_eq!(s.datagrams, damaged.len() as u64);
        let accounted = s.decode_errors.total() + s.foreign_camera + s.too_large + s.stale
            + s.inconsistent + s.duplicates + s.accepted;
        prop_assert_eq!(accounted, s.datagrams, "every datagram counted exactly once");
        prop_assert!(r.frames_in_progress() <= DEFAULT_MAX_FRAMES_IN_PROGRESS);
    }
}
