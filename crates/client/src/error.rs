//! Start-up errors, each naming the camera, address and interface involved.

use std::io;
use std::net::Ipv4Addr;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum ClientError {
    #[error("no cameras configured")]
    NoCameras,
    #[error("camera {camera_id} is configured twice")]
    DuplicateCamera { camera_id: u16 },
    #[error("camera {camera_id} has no default group and port (defaults exist for ids 1..=254)")]
    NoDefaultEndpoint { camera_id: u16 },
    #[error("camera {camera_id}: {group} is not a multicast group (224.0.0.0/4)")]
    NotMulticast { camera_id: u16, group: Ipv4Addr },
    #[error(
        "camera {camera_id}: cannot bind {group}:{port}: port in use by another program ({source})"
    )]
    PortInUse {
        camera_id: u16,
        group: Ipv4Addr,
        port: u16,
        source: io::Error,
    },
    #[error("camera {camera_id}: cannot bind {group}:{port}: {source}")]
    Bind {
        camera_id: u16,
        group: Ipv4Addr,
        port: u16,
        source: io::Error,
    },
    #[error(
        "interface {interface} is not an address of this host: cannot join {group} for camera {camera_id} ({source})"
    )]
    InterfaceNotLocal {
        camera_id: u16,
        interface: Ipv4Addr,
        group: Ipv4Addr,
        source: io::Error,
    },
    #[error("camera {camera_id}: cannot join {group} on interface {interface}: {source}")]
    Join {
        camera_id: u16,
        interface: Ipv4Addr,
        group: Ipv4Addr,
        source: io::Error,
    },
    #[error("camera {camera_id}: cannot set up the socket for {group}:{port}: {what}: {source}")]
    Socket {
        camera_id: u16,
        group: Ipv4Addr,
        port: u16,
        what: &'static str,
        source: io::Error,
    },
    #[error("cannot start thread {name}: {source}")]
    Thread { name: String, source: io::Error },
}
