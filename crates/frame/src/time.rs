//! The one clock every timestamp in pcs uses.

use std::time::{SystemTime, UNIX_EPOCH};

/// Realtime clock, ns since the Unix epoch (field PCs are assumed to be
/// synchronised by NTP/PTP, so these compare across hosts).
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
