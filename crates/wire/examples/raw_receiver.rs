//! A receiver with nothing but std and `pcs-wire`: join one camera's group,
//! decode every datagram, print what arrives. Run beside `pcs up`:
//!
//! ```sh
//! cargo run -p pcs-wire --example raw_receiver -- 1
//! ```

use std::net::{Ipv4Addr, UdpSocket};

fn main() -> std::io::Result<()> {
    let camera: u16 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1);
    let (Some(group), Some(port)) = (
        pcs_wire::default_group(camera),
        pcs_wire::default_port(camera),
    ) else {
        eprintln!("camera id {camera}: no default endpoint (1–254)");
        std::process::exit(2);
    };
    let socket = UdpSocket::bind((group, port))?;
    socket.join_multicast_v4(&group, &Ipv4Addr::LOCALHOST)?;
    println!("camera {camera}: listening on {group}:{port} via 127.0.0.1");

    let mut buf = [0u8; pcs_wire::MAX_DATAGRAM_LEN];
    for _ in 0..200 {
        let n = socket.recv(&mut buf)?;
        match pcs_wire::decode(&buf[..n]) {
            Ok(d) => {
                let h = d.header();
                let first = d.point(0);
                println!(
                    "frame {} datagram {}/{}: {} of {} points, first {:?}",
                    h.frame.frame_seq,
                    h.datagram_index + 1,
                    h.datagram_count,
                    h.points_in_datagram,
                    h.frame.points_in_frame,
                    first
                );
            }
            Err(e) => println!("not a pcs datagram ({n} bytes): {e}"),
        }
    }
    Ok(())
}
