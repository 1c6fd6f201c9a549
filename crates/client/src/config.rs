//! What to receive: camera endpoints, interface and timing.

use std::net::Ipv4Addr;
use std::time::Duration;

use pcs_wire::{
    AuthKey, DEFAULT_INCOMPLETE_TIMEOUT, DEFAULT_INTERFACE, DEFAULT_MAX_POINTS_IN_FRAME,
};

use crate::ClientError;

/// Where one camera's datagrams arrive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CameraEndpoint {
    pub camera_id: u16,
    pub group: Ipv4Addr,
    pub port: u16,
}

/// The project's default endpoint, `239.255.76.<id>:<47600 + id>`; `None`
/// for ids outside 1..=254, which have no default.
pub fn default_endpoint(camera_id: u16) -> Option<CameraEndpoint> {
    Some(CameraEndpoint {
        camera_id,
        group: pcs_wire::default_group(camera_id)?,
        port: pcs_wire::default_port(camera_id)?,
    })
}

pub const DEFAULT_MAX_AGE: Duration = Duration::from_millis(200);
/// Asked for, not guaranteed: the kernel caps it (net.core.rmem_max).
pub const DEFAULT_RECV_BUFFER_BYTES: usize = 4 << 20;
pub const DEFAULT_MERGE_TICK: Duration = Duration::from_millis(5);
pub const DEFAULT_MERGED_QUEUE_LEN: usize = 4;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClientConfig {
    pub cameras: Vec<CameraEndpoint>,
    /// Address of the local interface to join the groups on.
    pub interface: Ipv4Addr,
    /// A camera whose last complete frame is older than this is left out of
    /// merging (and reported offline) instead of stalling the others.
    pub max_age: Duration,
    /// A frame still missing datagrams this long after its first one is
    /// abandoned.
    pub incomplete_timeout: Duration,
    /// Frames announcing more points are rejected (bounds memory).
    pub max_points_in_frame: u32,
    pub recv_buffer_bytes: usize,
    /// How often the merger re-checks which cameras are live when no frame
    /// arrives, so a silent camera stops holding back the others.
    pub merge_tick: Duration,
    /// Merged clouds waiting for the user; when full the oldest is dropped.
    pub merged_queue_len: usize,
    /// Deliver (and merge) frames that lost datagrams, with the points that
    /// arrived, once the camera's next frame completes or
    /// `incomplete_timeout` passes ([`crate::CameraFrame::is_partial`] tells
    /// them apart). Off: only complete frames, as version-1 receivers do.
    pub accept_partial: bool,
    /// The field (installation) to receive: datagrams of other fields are
    /// dropped and counted (`foreign_field`). Version-1 streams are field 0.
    pub field_id: u16,
    /// The installation's shared key: with it, only version-2 datagrams
    /// with a valid tag are taken; the others are dropped and counted
    /// (`unauthenticated`).
    pub key: Option<AuthKey>,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            cameras: Vec::new(),
            interface: DEFAULT_INTERFACE,
            max_age: DEFAULT_MAX_AGE,
            incomplete_timeout: DEFAULT_INCOMPLETE_TIMEOUT,
            max_points_in_frame: DEFAULT_MAX_POINTS_IN_FRAME,
            recv_buffer_bytes: DEFAULT_RECV_BUFFER_BYTES,
            merge_tick: DEFAULT_MERGE_TICK,
            merged_queue_len: DEFAULT_MERGED_QUEUE_LEN,
            accept_partial: true,
            field_id: 0,
            key: None,
        }
    }
}

impl ClientConfig {
    /// Defaults for everything but the cameras.
    pub fn new(cameras: Vec<CameraEndpoint>) -> Self {
        Self {
            cameras,
            ..Self::default()
        }
    }

    /// The given cameras at their default endpoints.
    pub fn with_default_endpoints(camera_ids: &[u16]) -> Result<Self, ClientError> {
        let cameras = camera_ids
            .iter()
            .map(|&id| default_endpoint(id).ok_or(ClientError::NoDefaultEndpoint { camera_id: id }))
            .collect::<Result<_, _>>()?;
        Ok(Self::new(cameras))
    }

    /// Checks what can be checked without touching the network.
    pub fn validate(&self) -> Result<(), ClientError> {
        if self.cameras.is_empty() {
            return Err(ClientError::NoCameras);
        }
        for (i, cam) in self.cameras.iter().enumerate() {
            if !cam.group.is_multicast() {
                return Err(ClientError::NotMulticast {
                    camera_id: cam.camera_id,
                    group: cam.group,
                });
            }
            if self
                .cameras
                .iter()
                .take(i)
                .any(|c| c.camera_id == cam.camera_id)
            {
                return Err(ClientError::DuplicateCamera {
                    camera_id: cam.camera_id,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_endpoints() {
        let ep = default_endpoint(2).unwrap();
        assert_eq!(ep.group, Ipv4Addr::new(239, 255, 76, 2));
        assert_eq!(ep.port, 47602);
        assert!(default_endpoint(0).is_none());
        assert!(default_endpoint(255).is_none());
        let c = ClientConfig::with_default_endpoints(&[1, 3]).unwrap();
        assert_eq!(c.cameras.len(), 2);
        assert_eq!(c.interface, Ipv4Addr::LOCALHOST);
        assert_eq!(c.max_age, Duration::from_millis(200));
        assert_eq!(c.incomplete_timeout, Duration::from_millis(100));
        assert!(c.accept_partial);
        assert!(c.validate().is_ok());
        assert!(matches!(
            ClientConfig::with_default_endpoints(&[1, 300]),
            Err(ClientError::NoDefaultEndpoint { camera_id: 300 })
        ));
    }

    #[test]
    fn validation() {
        assert!(matches!(
            ClientConfig::default().validate(),
            Err(ClientError::NoCameras)
        ));
        let mut c = ClientConfig::with_default_endpoints(&[1, 1]).unwrap();
        assert!(matches!(
            c.validate(),
            Err(ClientError::DuplicateCamera { camera_id: 1 })
        ));
        c.cameras.truncate(1);
        c.cameras[0].group = Ipv4Addr::new(192, 168, 1, 1);
        let err = c.validate().unwrap_err();
        assert!(matches!(
            err,
            ClientError::NotMulticast { camera_id: 1, .. }
        ));
        assert_eq!(
            err.to_string(),
            "camera 1: 192.168.1.1 is not a multicast group (224.0.0.0/4)"
        );
    }
}
