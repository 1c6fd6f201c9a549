//! The project's default multicast groups and ports, shared by publisher and
//! clients so both ends agree without configuration.

use std::net::Ipv4Addr;

/// Camera `id` sends to `239.255.76.<id>` (administratively scoped, RFC 2365).
pub const DEFAULT_GROUP_PREFIX: [u8; 3] = [239, 255, 76];
/// Camera `id` sends to port `47600 + id`.
pub const DEFAULT_PORT_BASE: u16 = 47600;
/// Multicast TTL a publisher uses unless told otherwise: stays on the local link.
pub const DEFAULT_TTL: u32 = 1;
/// Interface address used unless an option names another: loopback, so that
/// nothing leaves the host by accident.
pub const DEFAULT_INTERFACE: Ipv4Addr = Ipv4Addr::LOCALHOST;
/// Camera ids that have a default group and port.
pub const DEFAULT_CAMERA_IDS: std::ops::RangeInclusive<u16> = 1..=254;

/// `239.255.76.<camera_id>` for camera ids 1..=254, else `None`.
pub fn default_group(camera_id: u16) -> Option<Ipv4Addr> {
    if !DEFAULT_CAMERA_IDS.contains(&camera_id) {
        return None;
    }
    let [a, b, c] = DEFAULT_GROUP_PREFIX;
    Some(Ipv4Addr::new(a, b, c, u8::try_from(camera_id).ok()?))
}

/// `47600 + camera_id` for camera ids 1..=254, else `None`.
pub fn default_port(camera_id: u16) -> Option<u16> {
    if !DEFAULT_CAMERA_IDS.contains(&camera_id) {
        return None;
    }
    DEFAULT_PORT_BASE.checked_add(camera_id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults() {
        assert_eq!(default_group(1), Some(Ipv4Addr::new(239, 255, 76, 1)));
        assert_eq!(default_group(254), Some(Ipv4Addr::new(239, 255, 76, 254)));
        assert_eq!(default_group(0), None);
        assert_eq!(default_group(255), None);
        assert_eq!(default_port(2), Some(47602));
        assert_eq!(default_port(254), Some(47854));
        assert_eq!(default_port(0), None);
        assert_eq!(default_port(1000), None);
        assert!(default_group(7).unwrap().is_multicast());
    }
}
