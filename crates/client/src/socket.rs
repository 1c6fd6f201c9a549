//! Opening one camera's multicast receive socket.

use std::io;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::time::Duration;

use socket2::{Domain, Protocol, Socket, Type};

use crate::{CameraEndpoint, ClientError};

/// Binds `group:port` with SO_REUSEADDR (several clients on one host can
/// listen; binding the group address makes Linux deliver only that group's
/// datagrams) and joins the group on `interface`.
pub(crate) fn open_camera_socket(
    ep: &CameraEndpoint,
    interface: Ipv4Addr,
    recv_buffer_bytes: usize,
    read_timeout: Duration,
) -> Result<UdpSocket, ClientError> {
    let CameraEndpoint {
        camera_id,
        group,
        port,
    } = *ep;
    if !group.is_multicast() {
        return Err(ClientError::NotMulticast { camera_id, group });
    }
    let setup = |what: &'static str| {
        move |source| ClientError::Socket {
            camera_id,
            group,
            port,
            what,
            source,
        }
    };
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(setup("creating the socket"))?;
    socket
        .set_reuse_address(true)
        .map_err(setup("setting SO_REUSEADDR"))?;
    // Best effort: a small buffer only costs datagrams under load, which the
    // stats then show as lost packets.
    let _ = socket.set_recv_buffer_size(recv_buffer_bytes);

    socket
        .bind(&SocketAddrV4::new(group, port).into())
        .map_err(|source| {
            if source.kind() == io::ErrorKind::AddrInUse {
                ClientError::PortInUse {
                    camera_id,
                    group,
                    port,
                    source,
                }
            } else {
                ClientError::Bind {
                    camera_id,
                    group,
                    port,
                    source,
                }
            }
        })?;

    let join_error = |source: io::Error| {
        // Linux says ENODEV or EADDRNOTAVAIL; confirm rather than guess from
        // the errno, so the message is right on other systems too.
        if source.kind() == io::ErrorKind::AddrNotAvailable || !is_local_address(interface) {
            ClientError::InterfaceNotLocal {
                camera_id,
                interface,
                group,
                source,
            }
        } else {
            ClientError::Join {
                camera_id,
                interface,
                group,
                source,
            }
        }
    };
    socket
        .join_multicast_v4(&group, &interface)
        .map_err(join_error)?;
    // Receivers never send, but the rule is that every socket names its
    // multicast interface, so nothing can ever leave by the default route.
    socket.set_multicast_if_v4(&interface).map_err(join_error)?;
    socket
        .set_read_timeout(Some(read_timeout))
        .map_err(setup("setting the read timeout"))?;
    Ok(socket.into())
}

/// Whether `addr` belongs to this host: binding a UDP socket to it succeeds
/// only then. Sends nothing.
fn is_local_address(addr: Ipv4Addr) -> bool {
    Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).is_ok_and(|probe| {
        // Like every socket here it names its multicast interface, although
        // it never sends.
        probe.set_multicast_if_v4(&Ipv4Addr::LOCALHOST).is_ok()
            && probe.bind(&SocketAddrV4::new(addr, 0).into()).is_ok()
    })
}
