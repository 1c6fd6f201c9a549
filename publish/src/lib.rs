//! The `publish` stage: a camera's filtered cloud onto the network.
//!
//! Each point is packed at the wire's resolution (x, y, z as i16 mm;
//! RGB555), the frame is split into datagrams that never need IP
//! fragmentation on a 1500-byte MTU — 8 bytes a point in wire version 1,
//! about 3 in the compact version 2 (`--wire 2`, with a field id and an
//! optional authentication tag) — and the datagrams go by UDP multicast to
//! the camera's own group and port (format: `pcs-wire`, `docs/PROTOCOL.md`). The outgoing interface is
//! always set explicitly: `127.0.0.1` unless an option names another, so
//! nothing leaves the host by accident.
//!
//! What it is not: no reliability or retransmission; a lost datagram loses
//! its frame, and the next frame follows a thirtieth of a second later.

use std::ffi::OsString;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

use anyhow::Context;
use pcs_frame::channel::Shm;
use pcs_frame::command_line::CommandLine;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::{FieldCloud, MAX_PIXELS, PublishedRecord, Stage, service};
use pcs_metrics::now_ns;
use pcs_wire::{AuthKey, FrameEncoder, FrameHeader, V2Options, WirePoint};
use socket2::{Domain, Protocol, SockAddr, Socket, Type};

/// Packs the cloud's points for the wire into `out` (cleared first). The
/// field hop already holds them at the wire's resolution: only z goes from
/// half millimetres to the nearest millimetre.
pub fn pack_points(cloud: &FieldCloud, out: &mut Vec<WirePoint>) {
    let n = cloud.len();
    out.clear();
    let points = cloud.x_mm[..n]
        .iter()
        .zip(&cloud.y_mm[..n])
        .zip(&cloud.z_half_mm[..n])
        .zip(&cloud.rgb555[..n]);
    out.extend(
        points.map(|(((&x, &y), &z), &c)| WirePoint::new(x, y, FieldCloud::wire_z_mm(z), c)),
    );
}

/// A UDP socket that sends to one multicast group through one interface.
pub struct MulticastSender {
    socket: Socket,
    destination: SocketAddrV4,
}

impl MulticastSender {
    pub fn new(
        group: Ipv4Addr,
        port: u16,
        interface: Ipv4Addr,
        ttl: u32,
    ) -> anyhow::Result<MulticastSender> {
        if !group.is_multicast() {
            anyhow::bail!("--group {group}: not a multicast address (224.0.0.0/4)");
        }
        if port == 0 {
            anyhow::bail!("--port 0: a destination port is needed");
        }
        if ttl > 255 {
            anyhow::bail!("--ttl {ttl}: must be 0–255");
        }
        let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
            .context("creating the UDP socket")?;
        // Binding to the interface's address both checks that it is an
        // address of this host and makes it the source of every datagram.
        socket
            .bind(&SockAddr::from(SocketAddrV4::new(interface, 0)))
            .with_context(|| {
                format!("--interface {interface}: not an address of this host (cannot bind to it)")
            })?;
        socket.set_multicast_if_v4(&interface).with_context(|| {
            format!("--interface {interface}: cannot send multicast through it")
        })?;
        socket
            .set_multicast_ttl_v4(ttl)
            .with_context(|| format!("--ttl {ttl}"))?;
        socket
            .set_multicast_loop_v4(true)
            .context("enabling multicast loopback")?;
        // A frame leaves as a burst of up to ~1700 datagrams; best effort.
        let _ = socket.set_send_buffer_size(4 << 20);
        Ok(MulticastSender {
            socket,
            destination: SocketAddrV4::new(group, port),
        })
    }

    pub fn send(&self, datagram: &[u8]) -> std::io::Result<()> {
        self.socket
            .send_to(datagram, &SockAddr::from(self.destination))
            .map(|_| ())
    }

    pub fn destination(&self) -> SocketAddrV4 {
        self.destination
    }
}

/// Options of the publish stage.
#[derive(Debug, PartialEq, clap::Args)]
pub struct PublishArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    /// Multicast group (default 239.255.76.<camera>).
    #[arg(long)]
    pub group: Option<Ipv4Addr>,
    /// UDP port (default 47600 + camera).
    #[arg(long)]
    pub port: Option<u16>,
    /// Address of the interface to send through; 127.0.0.1 keeps everything on this host.
    #[arg(long, default_value_t = pcs_wire::DEFAULT_INTERFACE)]
    pub interface: Ipv4Addr,
    /// Multicast TTL (1 = stay on the local network).
    #[arg(long, default_value_t = pcs_wire::DEFAULT_TTL)]
    pub ttl: u32,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
    #[command(flatten)]
    pub wire: WireArgs,
}

/// Which wire version a sender writes, and version 2's field identity:
/// shared by `pcs publish` and `pcs up`.
#[derive(Clone, Debug, PartialEq, Eq, clap::Args)]
pub struct WireArgs {
    /// Wire format: 1 (8 bytes a point) or 2 (compact, with a field id and
    /// an optional tag; docs/PROTOCOL.md). Receivers take both.
    #[arg(long = "wire", value_name = "1|2", default_value_t = 1,
          value_parser = clap::value_parser!(u8).range(1..=2))]
    pub version: u8,
    /// This installation's field id (version 2): receivers of another field
    /// drop its datagrams.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub field_id: u16,
    /// Tag every datagram with the key in this file (version 2): its bytes
    /// exactly, at least 16. Receivers holding the key drop datagrams
    /// without a valid tag.
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<PathBuf>,
    /// Send one parity datagram per K data datagrams of a frame (version
    /// 2), so a receiver rebuilds one lost datagram per group; 0: none.
    #[arg(long, value_name = "K", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=i64::from(pcs_wire::MAX_PARITY_GROUP)))]
    pub parity: u16,
}

impl Default for WireArgs {
    fn default() -> Self {
        WireArgs {
            version: 1,
            field_id: 0,
            key_file: None,
            parity: 0,
        }
    }
}

impl WireArgs {
    /// The encoder these options ask for; a key file that cannot be read,
    /// or version-2 options with `--wire 1`, is an error naming the option.
    pub fn encoder(&self) -> anyhow::Result<FrameEncoder> {
        if self.version == 1 {
            if self.field_id != 0 {
                anyhow::bail!(
                    "--field-id {}: needs --wire 2 (version 1 has no field id)",
                    self.field_id
                );
            }
            if let Some(path) = &self.key_file {
                anyhow::bail!(
                    "--key-file {}: needs --wire 2 (version 1 has no tag)",
                    path.display()
                );
            }
            if self.parity != 0 {
                anyhow::bail!(
                    "--parity {}: needs --wire 2 (version 1 has no parity)",
                    self.parity
                );
            }
            return Ok(FrameEncoder::new());
        }
        Ok(FrameEncoder::v2(V2Options {
            field_id: self.field_id,
            key: self.key_file.as_deref().map(load_key).transpose()?,
            parity: self.parity,
        }))
    }

    /// The options written back out, for a child stage's command line.
    pub fn write_args(&self, line: &mut CommandLine) {
        line.option("--wire", self.version.to_string())
            .option("--field-id", self.field_id.to_string())
            .optional("--key-file", self.key_file.as_ref())
            .option("--parity", self.parity.to_string());
    }
}

/// Reads a key file, the error naming `--key-file` and the file.
pub fn load_key(path: &Path) -> anyhow::Result<AuthKey> {
    AuthKey::from_file(path).with_context(|| format!("--key-file {}", path.display()))
}

impl PublishArgs {
    /// Camera `camera` of `instance` with the default destination, interface
    /// and TTL.
    pub fn new(camera: u16, instance: &str) -> PublishArgs {
        PublishArgs {
            camera,
            group: None,
            port: None,
            interface: pcs_wire::DEFAULT_INTERFACE,
            ttl: pcs_wire::DEFAULT_TTL,
            instance: instance.to_owned(),
            wire: WireArgs::default(),
        }
    }

    /// The command line (after the subcommand) that parses back into these
    /// options, every option written out.
    pub fn to_args(&self) -> Vec<OsString> {
        let PublishArgs {
            camera,
            group,
            port,
            interface,
            ttl,
            instance,
            wire,
        } = self;
        let mut line = CommandLine::new();
        line.option("--camera", camera.to_string())
            .optional("--group", group.map(|g| g.to_string()))
            .optional("--port", port.map(|p| p.to_string()))
            .option("--interface", interface.to_string())
            .option("--ttl", ttl.to_string())
            .option("--instance", instance);
        wire.write_args(&mut line);
        line.into_args()
    }

    pub fn destination(&self) -> anyhow::Result<(Ipv4Addr, u16)> {
        let group = match self.group {
            Some(g) => g,
            None => pcs_wire::default_group(self.camera).with_context(|| {
                format!("--camera {}: no default group; give --group", self.camera)
            })?,
        };
        let port = match self.port {
            Some(p) => p,
            None => pcs_wire::default_port(self.camera).with_context(|| {
                format!("--camera {}: no default port; give --port", self.camera)
            })?,
        };
        Ok((group, port))
    }
}

/// Runs the stage until SIGINT/SIGTERM.
pub fn run(args: &PublishArgs) -> anyhow::Result<()> {
    let (group, port) = args.destination()?;
    let mut encoder = args.wire.encoder()?;
    let sender = MulticastSender::new(group, port, args.interface, args.ttl)?;
    let shm = Shm::open(&args.instance, &format!("publish-{}", args.camera))?;
    let input_name = service::input_of(Stage::Publish, args.camera).expect("publish has an input");
    let mut input = shm.receiver::<FieldCloud>(&input_name)?;
    let mut report = shm.sender::<PublishedRecord>(&service::published_of(args.camera))?;
    let mut points = Vec::with_capacity(MAX_PIXELS);
    let mut send_errors = 0u64;

    serve(
        &shm,
        args.camera,
        Stage::Publish,
        &mut input,
        |cloud: &FieldCloud, received_ns| -> anyhow::Result<Handled> {
            let mut times = cloud.header.times;
            times.published.received_ns = received_ns;
            pack_points(cloud, &mut points);
            let header = FrameHeader {
                camera_id: cloud.header.camera_id,
                // The wire sequence is 32 bits and wraps (PROTOCOL.md).
                frame_seq: cloud.header.seq as u32,
                capture_time_ns: cloud.header.capture_time_ns,
                sent_time_ns: now_ns(),
                points_in_frame: points.len() as u32,
            };
            // A send error (no route, buffer full) loses this frame only.
            let mut warning = None;
            let mut datagrams = 0;
            if let Err(e) = encoder
                .encode(&header, &points, |d| sender.send(d))
                .map(|n| datagrams = n)
            {
                send_errors += 1;
                warning = Some(format!(
                    "sending to {}: {e} ({send_errors} frames lost so far)",
                    sender.destination()
                ));
            }
            times.published.done_ns = now_ns();
            let mut loan = report.loan()?;
            let record = loan.frame_mut();
            record.header = cloud.header;
            record.header.times = times;
            record.points = points.len() as u32;
            record.datagrams = datagrams as u32;
            loan.send()?;
            Ok(Handled {
                times,
                points: points.len() as u64,
                warning,
            })
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use pcs_geometry::Rgb8;
    use std::net::UdpSocket;

    #[test]
    fn packing_rounds_z_to_millimetres_and_keeps_colour_bits() {
        let mut cloud = FieldCloud::boxed_zeroed();
        // ⌈2z⌉ of z = 1999.6, 1999.4, -3.2 and -3.7 mm.
        for (i, z_half) in [4000, 3999, -6, -7].into_iter().enumerate() {
            cloud.x_mm[i] = 12;
            cloud.y_mm[i] = -13;
            cloud.z_half_mm[i] = z_half;
            cloud.rgb555[i] = Rgb8::new(255, 120, 7).to_rgb555();
        }
        cloud.len = 4;
        let mut out = Vec::new();
        pack_points(&cloud, &mut out);
        let z: Vec<i16> = out.iter().map(|p| p.z_mm).collect();
        assert_eq!(z, [2000, 1999, -3, -4], "nearest millimetre");
        let p = out[0];
        assert_eq!((p.x_mm, p.y_mm), (12, -13));
        assert_eq!(p.rgb555, (31 << 10) | (15 << 5));
    }

    /// Sends one frame of `points` with `encoder` through a
    /// [`MulticastSender`] to a receiver joined on `group` (loopback), and
    /// returns what it sent (the datagram count) and the datagrams received.
    fn send_one_frame(
        group: Ipv4Addr,
        encoder: &mut FrameEncoder,
        points: &[WirePoint],
    ) -> (usize, Vec<Vec<u8>>) {
        let receiver =
            socket2::Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
        receiver.set_reuse_address(true).unwrap();
        receiver
            .bind(&SockAddr::from(SocketAddrV4::new(group, 0)))
            .unwrap();
        receiver
            .join_multicast_v4(&group, &Ipv4Addr::LOCALHOST)
            .unwrap();
        let receiver: UdpSocket = receiver.into();
        receiver
            .set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        let port = receiver.local_addr().unwrap().port();
        let sender = MulticastSender::new(group, port, Ipv4Addr::LOCALHOST, 1).unwrap();
        let header = FrameHeader {
            camera_id: 1,
            frame_seq: 7,
            capture_time_ns: 1,
            sent_time_ns: 2,
            points_in_frame: points.len() as u32,
        };
        let count = encoder.encode(&header, points, |d| sender.send(d)).unwrap();
        let mut buf = [0u8; 2048];
        let received = (0..count)
            .map(|_| {
                let (n, from) = receiver.recv_from(&mut buf).unwrap();
                assert!(n <= pcs_wire::MAX_DATAGRAM_LEN, "datagram of {n} bytes");
                assert_eq!(
                    from.ip(),
                    std::net::IpAddr::V4(Ipv4Addr::LOCALHOST),
                    "sent from loopback"
                );
                buf[..n].to_vec()
            })
            .collect();
        (count, received)
    }

    #[test]
    fn a_frame_arrives_on_its_group_in_unfragmented_datagrams() {
        let points: Vec<WirePoint> = (0..1000)
            .map(|i| WirePoint::new(i as i16, -(i as i16), 100, i as u16 & 0x7fff))
            .collect();
        let group = Ipv4Addr::new(239, 255, 204, 1);
        let (count, datagrams) = send_one_frame(group, &mut FrameEncoder::new(), &points);
        assert_eq!(count, 1000usize.div_ceil(pcs_wire::MAX_POINTS_PER_DATAGRAM));
        let received: Vec<WirePoint> = datagrams
            .iter()
            .flat_map(|d| pcs_wire::decode(d).unwrap().points().collect::<Vec<_>>())
            .collect();
        assert_eq!(received, points);
    }

    #[test]
    fn version_2_frames_arrive_compact_with_their_field_tag_and_parity() {
        let key_path = std::env::temp_dir().join(format!("pcs-publish-{}.key", std::process::id()));
        std::fs::write(&key_path, b"sixteen byte key").unwrap();
        let wire = WireArgs {
            version: 2,
            field_id: 5,
            key_file: Some(key_path.clone()),
            parity: 2,
        };
        let mut encoder = wire.encoder().unwrap();
        let key = load_key(&key_path).unwrap();
        std::fs::remove_file(&key_path).unwrap();
        let points: Vec<WirePoint> = (0..3000)
            .map(|i| WirePoint::new(i as i16, -(i as i16) / 2, 100, (i as u16 * 7) & 0x7fff))
            .collect();
        let group = Ipv4Addr::new(239, 255, 204, 3);
        let (count, datagrams) = send_one_frame(group, &mut encoder, &points);
        let (parity, data): (Vec<_>, Vec<_>) =
            datagrams.iter().partition(|d| pcs_wire::is_parity(d));
        assert!(data.len() < 3000usize.div_ceil(pcs_wire::MAX_POINTS_PER_DATAGRAM));
        assert_eq!(parity.len(), data.len().div_ceil(2), "{count} datagrams");
        let mut received = Vec::new();
        for d in data {
            let d = pcs_wire::decode_with(d, Some(&key)).unwrap();
            assert_eq!(d.header().field_id, 5);
            assert!(d.is_authenticated());
            received.extend(d.points());
        }
        assert_eq!(received, points);
        for p in parity {
            assert!(
                pcs_wire::decode_parity(p, Some(&key))
                    .unwrap()
                    .authenticated
            );
        }
    }

    #[test]
    fn version_2_options_need_version_2_and_a_readable_key() {
        let e = WireArgs {
            field_id: 3,
            ..WireArgs::default()
        }
        .encoder()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--field-id 3") && e.contains("--wire 2"), "{e}");
        let e = WireArgs {
            key_file: Some("k.key".into()),
            ..WireArgs::default()
        }
        .encoder()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("--key-file k.key") && e.contains("--wire 2"),
            "{e}"
        );
        let e = WireArgs {
            parity: 4,
            ..WireArgs::default()
        }
        .encoder()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--parity 4") && e.contains("--wire 2"), "{e}");
        let e = format!(
            "{:#}",
            WireArgs {
                version: 2,
                key_file: Some("/nonexistent/field.key".into()),
                ..WireArgs::default()
            }
            .encoder()
            .unwrap_err()
        );
        assert!(
            e.contains("/nonexistent/field.key") && e.contains("cannot read"),
            "{e}"
        );
    }

    #[test]
    fn bad_destinations_are_named() {
        let e = MulticastSender::new(Ipv4Addr::new(192, 168, 1, 1), 5000, Ipv4Addr::LOCALHOST, 1)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("--group 192.168.1.1") && e.contains("multicast"),
            "{e}"
        );
        let e = MulticastSender::new(
            Ipv4Addr::new(239, 255, 204, 2),
            5000,
            Ipv4Addr::LOCALHOST,
            300,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("--ttl 300"), "{e}");
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: PublishArgs,
    }

    fn parse(args: &[OsString]) -> PublishArgs {
        use clap::Parser;
        let argv = std::iter::once(OsString::from("publish")).chain(args.iter().cloned());
        Cli::try_parse_from(argv)
            .unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"))
            .args
    }

    #[test]
    fn new_has_the_options_defaults() {
        let args = PublishArgs::new(5, "x");
        let given = ["--camera", "5", "--instance", "x"];
        assert_eq!(parse(&given.map(OsString::from)), args);
        let defaults = PublishArgs::new(1, "default");
        assert_eq!(parse(&defaults.to_args()), defaults);
    }

    #[test]
    fn the_command_line_parses_back_into_the_same_options() {
        let args = PublishArgs {
            camera: 9,
            group: Some(Ipv4Addr::new(239, 1, 2, 3)),
            port: Some(40123),
            interface: Ipv4Addr::new(10, 0, 0, 7),
            ttl: 4,
            instance: "-dashed".into(),
            wire: WireArgs {
                version: 2,
                field_id: 7,
                key_file: Some("/keys/field a.key".into()),
                parity: 4,
            },
        };
        assert_eq!(parse(&args.to_args()), args);
    }
}
