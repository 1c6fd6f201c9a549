//! Reassembling the datagrams of one camera into frames.
//!
//! The rules here are the receiver rules of docs/PROTOCOL.md; keep the two in
//! step.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crate::auth::AuthKey;
use crate::datagram::{
    DatagramHeader, DecodeErrorKind, FrameHeader, MAX_DATAGRAM_LEN, decode_into,
};
use crate::parity::{decode_parity, is_parity, rebuild};
use crate::point::{POINT_LEN, WirePoint};
use crate::v2::{MAX_POINTS_PER_DATAGRAM_V2, PROTOCOL_VERSION_2};

/// 640 × 480: the largest depth image the project's cameras produce.
pub const DEFAULT_MAX_POINTS_IN_FRAME: u32 = 640 * 480;
pub const DEFAULT_INCOMPLETE_TIMEOUT: Duration = Duration::from_millis(100);
pub const DEFAULT_MAX_FRAMES_IN_PROGRESS: usize = 4;
/// A sequence jump larger than this (either way) means the publisher restarted.
pub const DEFAULT_RESTART_SEQ_GAP: u32 = 1000;
/// Bytes of received version-2 datagrams a frame in progress keeps for
/// parity repair, per point of the frame (plus two datagrams): twice what
/// version 1 sends, room for any data and parity with groups of 2 or more.
pub const RAW_BYTES_PER_POINT: usize = 2 * POINT_LEN;
/// How many abandoned sequence numbers are remembered so their late
/// datagrams do not start the frame again.
pub const ABANDONED_MEMORY: usize = 8;
/// A stream that has emitted nothing for this long accepts a sequence jump
/// whose capture time is not later than the last emitted frame's as a
/// restart (a publisher whose clock stepped back). While frames keep
/// arriving such datagrams are replays of old frames and stay stale.
pub const RESTART_AFTER_SILENCE: Duration = Duration::from_secs(1);

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReassemblerConfig {
    /// Datagrams from any other camera are rejected (counted as foreign).
    pub camera_id: u16,
    /// An in-progress frame older than this (since its first datagram) is abandoned.
    pub incomplete_timeout: Duration,
    /// Frames announcing more points are rejected, so a hostile header cannot
    /// make the receiver allocate without bound.
    pub max_points_in_frame: u32,
    /// Number of frames assembled at once (at least 1).
    pub max_frames_in_progress: usize,
    /// See [`DEFAULT_RESTART_SEQ_GAP`].
    pub restart_seq_gap: u32,
    /// Deliver frames still missing datagrams (through
    /// [`Reassembler::pop_partial`]) instead of dropping them: when a newer
    /// frame completes, when they time out, or when their slot is needed.
    /// Off by default: version-1 receivers deliver complete frames only.
    pub deliver_partial: bool,
    /// The field (installation) received: datagrams of another field are
    /// rejected (counted as foreign field). Version 1 datagrams are field 0.
    pub field_id: u16,
    /// With a key, only version-2 datagrams carrying its valid tag are
    /// accepted; the others count as `missing_tag` or `bad_tag`.
    pub key: Option<AuthKey>,
}

impl ReassemblerConfig {
    pub fn new(camera_id: u16) -> Self {
        Self {
            camera_id,
            incomplete_timeout: DEFAULT_INCOMPLETE_TIMEOUT,
            max_points_in_frame: DEFAULT_MAX_POINTS_IN_FRAME,
            max_frames_in_progress: DEFAULT_MAX_FRAMES_IN_PROGRESS,
            restart_seq_gap: DEFAULT_RESTART_SEQ_GAP,
            deliver_partial: false,
            field_id: 0,
            key: None,
        }
    }
}

/// Decode failures, one counter per [`DecodeErrorKind`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeErrorCounts {
    pub too_short: u64,
    pub bad_magic: u64,
    pub unsupported_version: u64,
    pub zero_datagram_count: u64,
    pub bad_index: u64,
    pub too_many_points: u64,
    pub length_mismatch: u64,
    pub bad_first_point: u64,
    pub points_beyond_frame: u64,
    pub bad_datagram_count: u64,
    pub bad_point_count: u64,
    pub too_long: u64,
    pub missing_tag: u64,
    pub bad_tag: u64,
    pub too_many_datagrams: u64,
    pub empty_datagram: u64,
    pub truncated_points: u64,
    pub bad_code: u64,
    pub trailing_bytes: u64,
    pub bad_padding: u64,
    pub bad_group: u64,
}

impl DecodeErrorCounts {
    fn slot(&mut self, kind: DecodeErrorKind) -> &mut u64 {
        match kind {
            DecodeErrorKind::TooShort => &mut self.too_short,
            DecodeErrorKind::BadMagic => &mut self.bad_magic,
            DecodeErrorKind::UnsupportedVersion => &mut self.unsupported_version,
            DecodeErrorKind::ZeroDatagramCount => &mut self.zero_datagram_count,
            DecodeErrorKind::BadIndex => &mut self.bad_index,
            DecodeErrorKind::TooManyPoints => &mut self.too_many_points,
            DecodeErrorKind::LengthMismatch => &mut self.length_mismatch,
            DecodeErrorKind::BadFirstPoint => &mut self.bad_first_point,
            DecodeErrorKind::PointsBeyondFrame => &mut self.points_beyond_frame,
            DecodeErrorKind::BadDatagramCount => &mut self.bad_datagram_count,
            DecodeErrorKind::BadPointCount => &mut self.bad_point_count,
            DecodeErrorKind::TooLong => &mut self.too_long,
            DecodeErrorKind::MissingTag => &mut self.missing_tag,
            DecodeErrorKind::BadTag => &mut self.bad_tag,
            DecodeErrorKind::TooManyDatagrams => &mut self.too_many_datagrams,
            DecodeErrorKind::EmptyDatagram => &mut self.empty_datagram,
            DecodeErrorKind::TruncatedPoints => &mut self.truncated_points,
            DecodeErrorKind::BadCode => &mut self.bad_code,
            DecodeErrorKind::TrailingBytes => &mut self.trailing_bytes,
            DecodeErrorKind::BadPadding => &mut self.bad_padding,
            DecodeErrorKind::BadGroup => &mut self.bad_group,
        }
    }

    pub fn record(&mut self, kind: DecodeErrorKind) {
        *self.slot(kind) += 1;
    }

    pub fn get(&self, kind: DecodeErrorKind) -> u64 {
        *self.clone().slot(kind)
    }

    pub fn total(&self) -> u64 {
        DecodeErrorKind::ALL.iter().map(|&k| self.get(k)).sum()
    }
}

/// Counters of one [`Reassembler`]. Every pushed buffer ends in exactly one
/// of: `decode_errors`, `foreign_field`, `foreign_camera`, `too_large`, `stale`,
/// `inconsistent`, `duplicates`, `accepted` or (a valid parity datagram of
/// this stream, used or not) `parity_datagrams`. Datagrams rebuilt from
/// parity are counted apart: `repaired` or `repair_failed`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReassemblyStats {
    /// Buffers pushed, valid or not.
    pub datagrams: u64,
    /// Bytes of all buffers pushed (UDP payload).
    pub bytes: u64,
    /// Datagrams whose points were stored into a frame.
    pub accepted: u64,
    pub frames_completed: u64,
    /// Frames abandoned before all their datagrams arrived (timeout, a newer
    /// frame completed, slot needed, or stream restart), whether or not they
    /// were then delivered partially.
    pub incomplete_frames: u64,
    /// Incomplete frames delivered with the points that did arrive (only
    /// with [`ReassemblerConfig::deliver_partial`]).
    pub partial_frames: u64,
    /// Points announced (`points_in_frame`) by every frame completed or
    /// abandoned: the points sent in the frames this receiver saw at all.
    pub points_announced: u64,
    /// Points handed to the caller, in complete and partial frames.
    pub points_delivered: u64,
    /// Datagrams missing from the incomplete frames.
    pub lost_datagrams: u64,
    pub duplicates: u64,
    /// Datagrams of frames already emitted or abandoned, or older than every
    /// frame in progress when no slot is free.
    pub stale: u64,
    /// Per-frame fields disagree with the frame's first-seen datagram.
    pub inconsistent: u64,
    /// Valid datagrams of another field's stream (field id).
    pub foreign_field: u64,
    pub foreign_camera: u64,
    /// `points_in_frame` above the configured maximum.
    pub too_large: u64,
    /// Valid parity datagrams of this camera and field (docs/PROTOCOL.md
    /// section 25), whether a repair needed them or not.
    pub parity_datagrams: u64,
    /// Lost data datagrams rebuilt from a parity datagram and stored as if
    /// received (not counted in `accepted`, nor in `lost_datagrams`).
    pub repaired: u64,
    /// Rebuilt datagrams whose original arrived after all while their frame
    /// was in progress (counted in `duplicates` too): they were late, not
    /// lost, and the parity datagram came first. `repaired −
    /// repaired_late` were lost (or late past their frame).
    pub repaired_late: u64,
    /// Rebuilt datagrams that did not fit their parity or failed the data
    /// decoder (a wrong tag among them): never stored.
    pub repair_failed: u64,
    /// Sequence numbers skipped between consecutive emitted frames.
    pub missed_frames: u64,
    pub stream_restarts: u64,
    pub decode_errors: DecodeErrorCounts,
}

/// A frame as delivered: complete (every datagram arrived), or partial
/// (see [`ReassemblerConfig::deliver_partial`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CompletedFrame {
    pub header: FrameHeader,
    /// The points received, in frame order: exactly `header.points_in_frame`
    /// when complete; a partial frame holds only its received datagrams'
    /// points (nothing stands in for the missing ones).
    pub points: Vec<WirePoint>,
    /// When the frame's first datagram was pushed.
    pub first_datagram_at: Instant,
}

impl CompletedFrame {
    /// Some datagrams of this frame never arrived.
    pub fn is_partial(&self) -> bool {
        self.points.len() < self.header.points_in_frame as usize
    }

    /// Points received / points in the frame; 1 for a complete frame
    /// (and for an empty one).
    pub fn received_fraction(&self) -> f64 {
        match self.header.points_in_frame {
            0 => 1.0,
            n => self.points.len() as f64 / f64::from(n),
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct InProgress {
    frame: FrameHeader,
    version: u8,
    datagram_count: u16,
    received: u16,
    started: Instant,
}

/// One frame buffer. The vectors outlive the frame so their capacity is reused.
#[derive(Debug, Default)]
struct Slot {
    state: Option<InProgress>,
    /// One bit per datagram index.
    received: Vec<u64>,
    /// One bit per datagram index rebuilt from parity.
    rebuilt: Vec<u64>,
    /// Per datagram index, the points it carried (`first..end` of the
    /// frame); meaningful where `received` has its bit.
    ranges: Vec<(u32, u32)>,
    points: Vec<WirePoint>,
    /// Version 2 only: the bytes of the datagrams received (data and
    /// parity), so a parity datagram can rebuild a lost one; at most
    /// `raw_cap` bytes.
    raw: Vec<u8>,
    raw_cap: usize,
    /// Per data datagram index, where its bytes are in `raw` (length 0:
    /// not kept).
    raw_at: Vec<(u32, u16)>,
    /// The parity datagrams kept, one per group.
    parities: Vec<KeptParity>,
}

/// A parity datagram in a slot's `raw`.
#[derive(Clone, Copy, Debug)]
struct KeptParity {
    group_first: u16,
    group_len: u16,
    at: u32,
    len: u16,
}

/// Data datagram `k` of the slot arrived.
fn has(received: &[u64], k: usize) -> bool {
    received
        .get(k / 64)
        .is_some_and(|w| w & (1u64 << (k % 64)) != 0)
}

#[derive(Clone, Copy, Debug)]
struct Emitted {
    seq: u32,
    capture_time_ns: u64,
    at: Instant,
}

/// Why a datagram was not stored; each maps to one counter.
enum Reject {
    Stale,
    Inconsistent,
    Duplicate,
}

/// Why a pushed buffer was not taken; each maps to one counter.
enum Refusal {
    Decode(DecodeErrorKind),
    ForeignField,
    ForeignCamera,
    TooLarge,
    Reject(Reject),
}

/// A data datagram stored into slot `slot`.
struct Stored {
    slot: usize,
    index: u16,
    complete: bool,
}

/// `a` is newer than `b` in serial-number arithmetic (RFC 1982 style).
pub fn seq_is_newer(a: u32, b: u32) -> bool {
    (a.wrapping_sub(b) as i32) > 0
}

/// Reassembles the frames of ONE camera. Memory is bounded by
/// `max_frames_in_progress × max_points_in_frame` points whatever arrives,
/// plus, for version 2's parity repair, as many times
/// [`RAW_BYTES_PER_POINT`] bytes a point of datagrams kept.
///
/// Callers route datagrams by camera id (in practice: one socket per camera)
/// and call [`push`](Self::push) for each, and [`expire`](Self::expire) when
/// idle so timeouts are noticed. With
/// [`deliver_partial`](ReassemblerConfig::deliver_partial), after each call
/// they take the partial frames ([`pop_partial`](Self::pop_partial)) before
/// the frame `push` returned.
#[derive(Debug)]
pub struct Reassembler {
    config: ReassemblerConfig,
    slots: Vec<Slot>,
    last_emitted: Option<Emitted>,
    abandoned: [Option<u32>; ABANDONED_MEMORY],
    abandoned_next: usize,
    /// Point buffers handed back by the caller, reused for new frames.
    spare: Vec<Vec<WirePoint>>,
    /// Partial frames not yet taken by [`Self::pop_partial`], oldest first.
    /// With `spare` at most one buffer per slot, so the memory bound holds.
    partial: VecDeque<CompletedFrame>,
    /// The points of the datagram being pushed, decoded before it is
    /// matched to a frame (at most one datagram's).
    scratch: Vec<WirePoint>,
    /// A datagram being rebuilt from parity.
    rebuilt: Vec<u8>,
    stats: ReassemblyStats,
}

impl Reassembler {
    /// A reassembler with the default limits.
    pub fn new(camera_id: u16) -> Self {
        Self::with_config(ReassemblerConfig::new(camera_id))
    }

    pub fn with_config(mut config: ReassemblerConfig) -> Self {
        config.max_frames_in_progress = config.max_frames_in_progress.max(1);
        let slots = (0..config.max_frames_in_progress)
            .map(|_| Slot::default())
            .collect();
        Self {
            config,
            slots,
            last_emitted: None,
            abandoned: [None; ABANDONED_MEMORY],
            abandoned_next: 0,
            spare: Vec::new(),
            partial: VecDeque::new(),
            scratch: Vec::with_capacity(MAX_POINTS_PER_DATAGRAM_V2),
            rebuilt: Vec::with_capacity(MAX_DATAGRAM_LEN),
            stats: ReassemblyStats::default(),
        }
    }

    pub fn config(&self) -> &ReassemblerConfig {
        &self.config
    }

    pub fn stats(&self) -> &ReassemblyStats {
        &self.stats
    }

    /// Sequence number of the last frame returned by [`push`](Self::push).
    pub fn last_emitted_seq(&self) -> Option<u32> {
        self.last_emitted.map(|e| e.seq)
    }

    pub fn frames_in_progress(&self) -> usize {
        self.slots.iter().filter(|s| s.state.is_some()).count()
    }

    /// Points of capacity held in frame buffers (in progress and spare),
    /// whatever they hold now. Never more than [`Self::max_buffered_points`].
    pub fn buffered_points(&self) -> usize {
        let slots: usize = self.slots.iter().map(|s| s.points.capacity()).sum();
        let spare: usize = self.spare.iter().map(Vec::capacity).sum();
        let partial: usize = self.partial.iter().map(|f| f.points.capacity()).sum();
        slots + spare + partial
    }

    /// The bound on [`Self::buffered_points`]: each slot's buffer plus as
    /// many spares or partial frames waiting, each at most
    /// `max_points_in_frame` points.
    pub fn max_buffered_points(&self) -> usize {
        let per_frame = usize::try_from(self.config.max_points_in_frame).unwrap_or(usize::MAX);
        self.slots.len().saturating_mul(2).saturating_mul(per_frame)
    }

    /// Bytes of capacity held to keep version-2 datagrams for parity
    /// repair. Never more than [`Self::max_kept_datagram_bytes`].
    pub fn kept_datagram_bytes(&self) -> usize {
        self.slots.iter().map(|s| s.raw.capacity()).sum()
    }

    /// The bound on [`Self::kept_datagram_bytes`]: per slot,
    /// [`RAW_BYTES_PER_POINT`] bytes a point of the largest frame, plus two
    /// datagrams.
    pub fn max_kept_datagram_bytes(&self) -> usize {
        let per_frame = usize::try_from(self.config.max_points_in_frame).unwrap_or(usize::MAX);
        self.slots.len().saturating_mul(
            per_frame
                .saturating_mul(RAW_BYTES_PER_POINT)
                .saturating_add(2 * MAX_DATAGRAM_LEN),
        )
    }

    /// Hands a finished frame's point buffer back so a later frame can reuse
    /// its allocation. Optional; only a few buffers are kept.
    pub fn recycle(&mut self, mut points: Vec<WirePoint>) {
        // A buffer larger than any frame we accept would break the memory
        // bound; it is dropped instead.
        let fits = points.capacity() <= self.config.max_points_in_frame as usize;
        let held = self.spare.len() + self.partial.len();
        if held < self.slots.len() && points.capacity() > 0 && fits {
            points.clear();
            self.spare.push(points);
        }
    }

    /// Forgets the stream: abandons frames in progress (counted as
    /// incomplete, never delivered partially: they belong to the old stream)
    /// and accepts any sequence number next. Partial frames not yet taken
    /// are kept.
    pub fn reset(&mut self) {
        for i in 0..self.slots.len() {
            self.abandon(i, None);
        }
        self.last_emitted = None;
        self.abandoned = [None; ABANDONED_MEMORY];
    }

    /// Abandons frames in progress for `incomplete_timeout` or longer. With
    /// `deliver_partial`, they (and any older frame still in progress, so
    /// delivery stays in sequence order) become partial frames.
    pub fn expire(&mut self, now: Instant) {
        let timeout = self.config.incomplete_timeout;
        let newest_expired = self
            .slots
            .iter()
            .filter_map(|s| s.state)
            .filter(|p| now.saturating_duration_since(p.started) >= timeout)
            .map(|p| p.frame.frame_seq)
            .reduce(|a, b| if seq_is_newer(b, a) { b } else { a });
        let Some(newest) = newest_expired else {
            return;
        };
        if self.config.deliver_partial {
            self.deliver_partial_through(newest, now);
        } else {
            for i in 0..self.slots.len() {
                let expired = self
                    .slots
                    .get(i)
                    .and_then(|s| s.state)
                    .is_some_and(|p| now.saturating_duration_since(p.started) >= timeout);
                if expired {
                    self.abandon(i, None);
                }
            }
        }
    }

    /// The oldest partial frame waiting, if any. Partial frames are queued
    /// by [`push`](Self::push) and [`expire`](Self::expire); all those
    /// waiting are older than the frame `push` returns, so take them first
    /// to deliver in sequence order. At most one per slot waits: when more
    /// are abandoned before the caller takes them, the oldest are dropped.
    pub fn pop_partial(&mut self) -> Option<CompletedFrame> {
        self.partial.pop_front()
    }

    /// Feeds one received UDP payload. Returns the frame this datagram
    /// completed, if any. Never panics, whatever `buf` holds.
    pub fn push(&mut self, buf: &[u8], now: Instant) -> Option<CompletedFrame> {
        self.stats.datagrams += 1;
        self.stats.bytes += buf.len() as u64;
        self.expire(now);

        let mut scratch = std::mem::take(&mut self.scratch);
        let completed = self.push_decoded(buf, &mut scratch, now);
        self.scratch = scratch;
        completed
    }

    fn push_decoded(
        &mut self,
        buf: &[u8],
        points: &mut Vec<WirePoint>,
        now: Instant,
    ) -> Option<CompletedFrame> {
        let (slot, parity) = if is_parity(buf) {
            match self.take_parity(buf, now) {
                Ok(Some(kept)) => kept,
                Ok(None) => return None,
                Err(refusal) => {
                    self.count(refusal);
                    return None;
                }
            }
        } else {
            match self.take_data(buf, points, now) {
                Ok(stored) => {
                    self.stats.accepted += 1;
                    if stored.complete {
                        return self.complete(stored.slot, now);
                    }
                    let parity = self.parity_covering(stored.slot, stored.index)?;
                    (stored.slot, parity)
                }
                Err(refusal) => {
                    self.count(refusal);
                    return None;
                }
            }
        };
        self.repair(slot, parity, points, now)
    }

    /// Decodes a data datagram and stores it into its frame.
    fn take_data(
        &mut self,
        buf: &[u8],
        points: &mut Vec<WirePoint>,
        now: Instant,
    ) -> Result<Stored, Refusal> {
        let header = decode_into(buf, self.config.key.as_ref(), points)
            .map_err(|e| Refusal::Decode(e.kind()))?;
        let frame = header.frame;
        if header.field_id != self.config.field_id {
            return Err(Refusal::ForeignField);
        }
        if frame.camera_id != self.config.camera_id {
            return Err(Refusal::ForeignCamera);
        }
        if frame.points_in_frame > self.config.max_points_in_frame {
            return Err(Refusal::TooLarge);
        }
        if self.is_restart(&frame, now) {
            self.stats.stream_restarts += 1;
            self.reset();
        }
        let slot = self.accept(&header, now).map_err(Refusal::Reject)?;
        let complete = self
            .store(slot, &header, points, buf)
            .map_err(Refusal::Reject)?;
        Ok(Stored {
            slot,
            index: header.datagram_index,
            complete,
        })
    }

    /// Keeps a valid parity datagram with its frame (starting the frame, as
    /// a data datagram would, if its group's datagrams were all lost);
    /// returns the slot and the parity's place in it. `Ok(None)` when its
    /// frame is stale (delivered already: the usual case) or disagrees
    /// with it, its group is complete or has a parity already, or the slot
    /// has no room for it.
    fn take_parity(&mut self, buf: &[u8], now: Instant) -> Result<Option<(usize, usize)>, Refusal> {
        let p =
            decode_parity(buf, self.config.key.as_ref()).map_err(|e| Refusal::Decode(e.kind()))?;
        if p.field_id != self.config.field_id {
            return Err(Refusal::ForeignField);
        }
        if p.frame.camera_id != self.config.camera_id {
            return Err(Refusal::ForeignCamera);
        }
        if p.frame.points_in_frame > self.config.max_points_in_frame {
            return Err(Refusal::TooLarge);
        }
        self.stats.parity_datagrams += 1;
        if self.is_restart(&p.frame, now) {
            self.stats.stream_restarts += 1;
            self.reset();
        }
        let as_data = DatagramHeader {
            frame: p.frame,
            first_point: 0,
            datagram_index: p.group_first,
            datagram_count: p.datagram_count,
            points_in_datagram: 0,
            version: PROTOCOL_VERSION_2,
            field_id: p.field_id,
        };
        let Ok(i) = self.accept(&as_data, now) else {
            return Ok(None);
        };
        let Some(slot) = self.slots.get_mut(i) else {
            return Ok(None);
        };
        let of_frame = slot.state.is_some_and(|st| {
            st.frame == p.frame
                && st.datagram_count == p.datagram_count
                && st.version == PROTOCOL_VERSION_2
        });
        if !of_frame {
            return Ok(None);
        }
        let first = usize::from(p.group_first);
        let group_complete =
            (first..first + usize::from(p.group_len)).all(|k| has(&slot.received, k));
        if group_complete
            || slot.parities.iter().any(|q| q.group_first == p.group_first)
            || slot.raw.len() + buf.len() > slot.raw_cap
        {
            return Ok(None);
        }
        slot.parities.push(KeptParity {
            group_first: p.group_first,
            group_len: p.group_len,
            at: slot.raw.len() as u32,
            len: buf.len() as u16,
        });
        slot.raw.reserve_exact(buf.len());
        slot.raw.extend_from_slice(buf);
        Ok(Some((i, slot.parities.len() - 1)))
    }

    /// The kept parity whose group holds data datagram `index`.
    fn parity_covering(&self, slot: usize, index: u16) -> Option<usize> {
        let index = u32::from(index);
        self.slots.get(slot)?.parities.iter().position(|q| {
            let first = u32::from(q.group_first);
            (first..first + u32::from(q.group_len)).contains(&index)
        })
    }

    /// Rebuilds the one missing datagram of the kept parity's group, if
    /// exactly one is missing, and stores it as if received.
    fn repair(
        &mut self,
        slot: usize,
        parity: usize,
        points: &mut Vec<WirePoint>,
        now: Instant,
    ) -> Option<CompletedFrame> {
        let mut rebuilt = std::mem::take(&mut self.rebuilt);
        let completed = match self.rebuild_missing(slot, parity, &mut rebuilt) {
            None => None,
            Some(false) => {
                self.stats.repair_failed += 1;
                None
            }
            Some(true) => match self.take_data(&rebuilt, points, now) {
                Ok(stored) => {
                    self.stats.repaired += 1;
                    let index = usize::from(stored.index);
                    if let Some(word) = self
                        .slots
                        .get_mut(stored.slot)
                        .and_then(|s| s.rebuilt.get_mut(index / 64))
                    {
                        *word |= 1u64 << (index % 64);
                    }
                    if stored.complete {
                        self.complete(stored.slot, now)
                    } else {
                        None
                    }
                }
                Err(_) => {
                    self.stats.repair_failed += 1;
                    None
                }
            },
        };
        self.rebuilt = rebuilt;
        completed
    }

    /// `None` unless exactly one datagram of the group is missing and the
    /// others' bytes are kept; else whether the rebuilt bytes fit the parity.
    fn rebuild_missing(&self, slot: usize, parity: usize, out: &mut Vec<u8>) -> Option<bool> {
        let slot = self.slots.get(slot)?;
        let q = *slot.parities.get(parity)?;
        let raw_of = |k: usize| {
            let &(at, len) = slot.raw_at.get(k)?;
            let at = at as usize;
            (len > 0).then(|| slot.raw.get(at..at + usize::from(len)))?
        };
        let first = usize::from(q.group_first);
        let group = first..first + usize::from(q.group_len);
        let mut missing = None;
        for k in group.clone() {
            if !has(&slot.received, k) {
                if missing.replace(k).is_some() {
                    return None;
                }
            } else {
                raw_of(k)?;
            }
        }
        let missing = missing?;
        let at = q.at as usize;
        let bytes = slot.raw.get(at..at + usize::from(q.len))?;
        // Its tag, if any, was checked when it arrived.
        let Ok(p) = decode_parity(bytes, None) else {
            return Some(false);
        };
        let others = group.filter(|&k| k != missing).filter_map(raw_of);
        Some(rebuild(&p, missing as u16, others, out))
    }

    fn count(&mut self, refusal: Refusal) {
        match refusal {
            Refusal::Decode(kind) => self.stats.decode_errors.record(kind),
            Refusal::ForeignField => self.stats.foreign_field += 1,
            Refusal::ForeignCamera => self.stats.foreign_camera += 1,
            Refusal::TooLarge => self.stats.too_large += 1,
            Refusal::Reject(Reject::Stale) => self.stats.stale += 1,
            Refusal::Reject(Reject::Inconsistent) => self.stats.inconsistent += 1,
            Refusal::Reject(Reject::Duplicate) => self.stats.duplicates += 1,
        }
    }

    /// Restart rule (docs/PROTOCOL.md, "Publisher restart").
    fn is_restart(&self, frame: &FrameHeader, now: Instant) -> bool {
        let Some(last) = self.last_emitted else {
            return false;
        };
        let distance = frame.frame_seq.wrapping_sub(last.seq) as i32;
        let jump = distance.unsigned_abs() > self.config.restart_seq_gap;
        if !(jump || distance <= 0) {
            return false;
        }
        // A replayed old frame was captured before the last emitted one, so
        // it never restarts a live stream; only a silent one.
        frame.capture_time_ns > last.capture_time_ns
            || now.saturating_duration_since(last.at) >= RESTART_AFTER_SILENCE
    }

    /// Finds or starts the slot for this datagram's frame.
    fn accept(&mut self, h: &DatagramHeader, now: Instant) -> Result<usize, Reject> {
        let seq = h.frame.frame_seq;
        if let Some(last) = self.last_emitted
            && !seq_is_newer(seq, last.seq)
        {
            return Err(Reject::Stale);
        }
        if self.abandoned.contains(&Some(seq)) {
            return Err(Reject::Stale);
        }
        let existing = self
            .slots
            .iter()
            .position(|s| s.state.is_some_and(|p| p.frame.frame_seq == seq));
        if let Some(i) = existing {
            return Ok(i);
        }
        // A frame exactly half the sequence space from one in progress is
        // neither newer nor older than it: no delivery order would hold.
        let incomparable = |p: &InProgress| seq.wrapping_sub(p.frame.frame_seq) == 1 << 31;
        if self
            .slots
            .iter()
            .any(|s| s.state.as_ref().is_some_and(incomparable))
        {
            return Err(Reject::Stale);
        }
        let i = match self.slots.iter().position(|s| s.state.is_none()) {
            Some(free) => free,
            None => {
                // Evict the frame furthest behind this one; if this frame is
                // older than all of them it is the one not worth keeping.
                let (victim, behind) = self
                    .slots
                    .iter()
                    .enumerate()
                    .filter_map(|(i, s)| {
                        s.state
                            .map(|p| (i, seq.wrapping_sub(p.frame.frame_seq) as i32))
                    })
                    .max_by_key(|&(_, behind)| behind)
                    .ok_or(Reject::Stale)?;
                if behind <= 0 {
                    return Err(Reject::Stale);
                }
                if self.config.deliver_partial {
                    // The victim is the oldest in progress, so delivering it
                    // keeps sequence order.
                    self.abandon(victim, Some(now));
                } else {
                    self.abandon(victim, None);
                }
                victim
            }
        };
        let spare = self.spare.pop();
        let slot = self.slots.get_mut(i).ok_or(Reject::Stale)?;
        if slot.points.capacity() == 0
            && let Some(buf) = spare
        {
            slot.points = buf;
        }
        // Bounded by max_points_in_frame, checked before we get here.
        let points = h.frame.points_in_frame as usize;
        slot.points.clear();
        // Exact, so a buffer never grows past max_points_in_frame (resize
        // alone may double the capacity).
        slot.points.reserve_exact(points);
        slot.points.resize(points, WirePoint::default());
        slot.received.clear();
        slot.received
            .resize(usize::from(h.datagram_count).div_ceil(64), 0);
        slot.rebuilt.clear();
        slot.rebuilt
            .resize(usize::from(h.datagram_count).div_ceil(64), 0);
        // At most one range per point of the frame (decode checks that
        // every datagram of a frame with points carries one).
        slot.ranges.clear();
        slot.ranges.resize(usize::from(h.datagram_count), (0, 0));
        // Room for a version-2 frame's datagrams and parity: about 3 bytes a
        // point as sent (at worst 10), plus parity.
        slot.raw.clear();
        slot.raw_cap = if h.version == PROTOCOL_VERSION_2 {
            points * RAW_BYTES_PER_POINT + 2 * MAX_DATAGRAM_LEN
        } else {
            0
        };
        slot.raw_at.clear();
        slot.raw_at.resize(
            if slot.raw_cap > 0 {
                usize::from(h.datagram_count)
            } else {
                0
            },
            (0, 0),
        );
        slot.parities.clear();
        slot.state = Some(InProgress {
            frame: h.frame,
            version: h.version,
            datagram_count: h.datagram_count,
            received: 0,
            started: now,
        });
        Ok(i)
    }

    /// Stores the datagram's points; `Ok(true)` if the frame is now complete.
    fn store(
        &mut self,
        i: usize,
        h: &DatagramHeader,
        points: &[WirePoint],
        buf: &[u8],
    ) -> Result<bool, Reject> {
        let slot = self.slots.get_mut(i).ok_or(Reject::Inconsistent)?;
        let state = slot.state.as_mut().ok_or(Reject::Inconsistent)?;
        let (f, g) = (&state.frame, &h.frame);
        if f.capture_time_ns != g.capture_time_ns
            || f.sent_time_ns != g.sent_time_ns
            || f.points_in_frame != g.points_in_frame
            || state.datagram_count != h.datagram_count
            || state.version != h.version
        {
            return Err(Reject::Inconsistent);
        }
        let index = usize::from(h.datagram_index);
        let bit = 1u64 << (index % 64);
        let word = slot.received.get(index / 64).ok_or(Reject::Inconsistent)?;
        if *word & bit != 0 {
            if has(&slot.rebuilt, index) {
                // The original of a datagram rebuilt early: it was only late.
                self.stats.repaired_late += 1;
            }
            return Err(Reject::Duplicate);
        }
        // Datagrams tile the frame in index order: this one must begin
        // where the one before it ended and end where the next begins,
        // where those arrived (version 1's fixed split always does).
        let first = h.first_point;
        let end = first.saturating_add(u32::from(h.points_in_datagram));
        let before = index
            .checked_sub(1)
            .filter(|&k| has(&slot.received, k))
            .and_then(|k| slot.ranges.get(k));
        let after = Some(index + 1)
            .filter(|&k| has(&slot.received, k))
            .and_then(|k| slot.ranges.get(k));
        if before.is_some_and(|&(_, e)| e != first) || after.is_some_and(|&(f, _)| f != end) {
            return Err(Reject::Inconsistent);
        }
        // decode() guarantees first + n <= points_in_frame == slot length;
        // get_mut keeps that a checked fact rather than an assumption.
        let dst = slot
            .points
            .get_mut(first as usize..end as usize)
            .ok_or(Reject::Inconsistent)?;
        if dst.len() != points.len() {
            return Err(Reject::Inconsistent);
        }
        dst.copy_from_slice(points);
        if let Some(r) = slot.ranges.get_mut(index) {
            *r = (first, end);
        }
        if slot.raw.len() + buf.len() <= slot.raw_cap
            && let Some(r) = slot.raw_at.get_mut(index)
        {
            *r = (slot.raw.len() as u32, buf.len() as u16);
            // Exact, so the capacity never passes `raw_cap`.
            slot.raw.reserve_exact(buf.len());
            slot.raw.extend_from_slice(buf);
        }
        let word = slot
            .received
            .get_mut(index / 64)
            .ok_or(Reject::Inconsistent)?;
        *word |= bit;
        state.received = state.received.saturating_add(1);
        Ok(state.received >= state.datagram_count)
    }

    fn complete(&mut self, i: usize, now: Instant) -> Option<CompletedFrame> {
        let seq = self.slots.get(i)?.state?.frame.frame_seq;
        if self.config.deliver_partial {
            // Older frames go out (partially) before this one.
            self.deliver_partial_older_than(seq, now);
        }
        let replacement = self.spare.pop().unwrap_or_default();
        let slot = self.slots.get_mut(i)?;
        let state = slot.state.take()?;
        let points = std::mem::replace(&mut slot.points, replacement);
        self.emitted(&state.frame, now);
        self.stats.frames_completed += 1;
        self.stats.points_announced += u64::from(state.frame.points_in_frame);
        self.stats.points_delivered += points.len() as u64;
        for j in 0..self.slots.len() {
            let older = self
                .slots
                .get(j)
                .and_then(|s| s.state)
                .is_some_and(|p| seq_is_newer(seq, p.frame.frame_seq));
            if older {
                self.abandon(j, None);
            }
        }
        Some(CompletedFrame {
            header: state.frame,
            points,
            first_datagram_at: state.started,
        })
    }

    /// Records `frame` as the last emitted: later datagrams of it, or of
    /// anything older, are stale from now on.
    fn emitted(&mut self, frame: &FrameHeader, now: Instant) {
        if let Some(prev) = self.last_emitted {
            // 0 < distance <= restart_seq_gap here (older frames are stale,
            // larger jumps are restarts).
            let distance = frame.frame_seq.wrapping_sub(prev.seq);
            self.stats.missed_frames += u64::from(distance.saturating_sub(1));
        }
        self.last_emitted = Some(Emitted {
            seq: frame.frame_seq,
            capture_time_ns: frame.capture_time_ns,
            at: now,
        });
    }

    /// Delivers every frame in progress older than `seq`, oldest first.
    fn deliver_partial_older_than(&mut self, seq: u32, now: Instant) {
        while let Some(i) = self.oldest_in_progress_before(seq) {
            self.abandon(i, Some(now));
        }
    }

    /// Delivers every frame in progress up to and including `seq`, oldest first.
    fn deliver_partial_through(&mut self, seq: u32, now: Instant) {
        self.deliver_partial_older_than(seq.wrapping_add(1), now);
    }

    fn oldest_in_progress_before(&self, seq: u32) -> Option<usize> {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.state.map(|p| (i, p.frame.frame_seq)))
            .filter(|&(_, s)| seq_is_newer(seq, s))
            .max_by_key(|&(_, s)| seq.wrapping_sub(s))
            .map(|(i, _)| i)
    }

    /// Ends slot `i`'s frame as incomplete. With `deliver_at`, its received
    /// points are queued as a partial frame (a frame with none is not), which
    /// counts as emitted at that time.
    fn abandon(&mut self, i: usize, deliver_at: Option<Instant>) {
        let Some(slot) = self.slots.get_mut(i) else {
            return;
        };
        let Some(state) = slot.state.take() else {
            return;
        };
        self.stats.incomplete_frames += 1;
        self.stats.points_announced += u64::from(state.frame.points_in_frame);
        self.stats.lost_datagrams += u64::from(state.datagram_count.saturating_sub(state.received));
        if let Some(entry) = self.abandoned.get_mut(self.abandoned_next) {
            *entry = Some(state.frame.frame_seq);
        }
        self.abandoned_next = (self.abandoned_next + 1) % ABANDONED_MEMORY;
        let Some(now) = deliver_at.filter(|_| state.received > 0) else {
            return;
        };
        compact_received(&mut slot.points, &slot.received, &slot.ranges);
        let replacement = self.spare.pop().unwrap_or_default();
        let points = std::mem::replace(&mut slot.points, replacement);
        self.stats.partial_frames += 1;
        self.stats.points_delivered += points.len() as u64;
        // One buffer per slot between spares and waiting partial frames; a
        // caller that does not take them loses the oldest.
        while self.partial.len() >= self.slots.len() {
            if let Some(dropped) = self.partial.pop_front() {
                self.stats.partial_frames -= 1;
                self.stats.points_delivered -= dropped.points.len() as u64;
            }
        }
        while self.spare.len() + self.partial.len() >= self.slots.len()
            && self.spare.pop().is_some()
        {}
        self.emitted(&state.frame, now);
        self.partial.push_back(CompletedFrame {
            header: state.frame,
            points,
            first_datagram_at: state.started,
        });
    }
}

/// Moves the points of the received datagrams (bits in `received`, their
/// points at `ranges`) to the front of `points`, in frame order, and drops
/// the rest. A received range is kept only if it starts at least one point
/// per missing datagram after the last range kept (decode's and `store`'s
/// checks make that so for genuine datagrams), so the write position never
/// passes the read position and a frame missing a datagram always has
/// fewer points than it announced.
fn compact_received(points: &mut Vec<WirePoint>, received: &[u64], ranges: &[(u32, u32)]) {
    let mut kept = 0usize;
    let mut read_from = 0usize;
    let mut missing_since = 0usize;
    for (k, &(first, end)) in ranges.iter().enumerate() {
        let (start, end) = (first as usize, (end as usize).min(points.len()));
        if !has(received, k) || start < read_from.saturating_add(missing_since) || start > end {
            missing_since += 1;
            continue;
        }
        points.copy_within(start..end, kept);
        kept += end - start;
        read_from = end;
        missing_since = 0;
    }
    points.truncate(kept);
}
