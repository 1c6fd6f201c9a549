//! The deployment file of `pcs up --config FIELD.toml`: what one field PC
//! runs, per camera its id, source, calibration, endpoint and crop, with
//! the interface, TTL and crop given once for all. `docs/DEPLOYMENT.md` is
//! the format.
//!
//! Everything here is checked when the file is loaded, before any process
//! starts; an error names the file, the camera and the key. Without
//! `--config`, [`Deployment::from_command_line`] builds the same value
//! from `pcs up`'s options. What it is not: no process handling (that is
//! `up.rs`), and no device code: a `kinect2` or `kinect1` camera is
//! started as acquire `--source kinect2 [--serial S]` / `--source kinect1
//! [--index N]`, and refused when pcs was built without that feature.

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use pcs_acquire::{AcquireArgs, PipelineArg, SourceKind, check_colour_exposure_ms};
use pcs_client::CameraEndpoint;
use pcs_filter::CropArgs;
use pcs_kinect2_decode::DecodeThreads;
use pcs_publish::WireArgs;
use serde::Deserialize;

/// What one field PC runs.
#[derive(Debug)]
pub struct Deployment {
    /// Address of the interface every camera multicasts through (and the
    /// built-in client receives on).
    pub interface: Ipv4Addr,
    pub ttl: u32,
    /// Wire version, field id, key file and parity of every camera's
    /// publish (and of the built-in client's receiving).
    pub wire: WireArgs,
    pub cameras: Vec<Camera>,
}

/// One camera of a [`Deployment`].
#[derive(Debug)]
pub struct Camera {
    pub id: u16,
    pub endpoint: CameraEndpoint,
    pub calibration: Calibration,
    pub crop: CropArgs,
    /// Its background (`pcs background`), checked against its calibration.
    pub background: Option<PathBuf>,
    pub source: Source,
    /// Frames per second of a paced source (simulator, replay, images);
    /// `None`: the source's own.
    pub fps: Option<f64>,
}

/// Where a camera's transform reads its pose from.
#[derive(Debug)]
pub enum Calibration {
    File(PathBuf),
    /// The simulator's true calibration of this position (1–4), written to
    /// the run folder at start.
    Simulated(u16),
}

/// Where a camera's frames come from.
#[derive(Debug)]
pub enum Source {
    Sim {
        /// The simulator's position (1–4) this camera renders.
        position: u16,
        seed: Option<u64>,
    },
    Replay {
        recording: PathBuf,
        looping: bool,
        /// `decode_threads`: acquire's `--decode-threads` (1 or 2; a raw
        /// Kinect v2 recording only).
        decode_threads: u32,
    },
    Images {
        depth_dir: PathBuf,
        colour_dir: Option<PathBuf>,
        depth_scale: Option<f64>,
        looping: bool,
    },
    /// A Kinect v2 (`serial`, default: the first libfreenect2 sees;
    /// `pipeline`, default: the fastest libfreenect2 was built with).
    Kinect2 {
        serial: Option<String>,
        pipeline: Option<PipelineArg>,
        /// `record_raw`: acquire's `--record-raw` (needs `pipeline = "pcs"`).
        record_raw: Option<PathBuf>,
        /// `colour_exposure_ms`: acquire's `--colour-exposure-ms`.
        colour_exposure_ms: Option<f32>,
        /// `decode_threads`: acquire's `--decode-threads` (1 or 2; needs
        /// `pipeline = "pcs"` for 2).
        decode_threads: u32,
    },
    /// A Kinect v1 (`index` in libfreenect's list, default 0).
    Kinect1 { index: Option<u32> },
}

impl Camera {
    /// Sets `acquire`'s source options to this camera's.
    pub fn apply_source(&self, acquire: &mut AcquireArgs) {
        acquire.fps = self.fps;
        match &self.source {
            Source::Sim { position, seed } => {
                acquire.source = SourceKind::Sim;
                if *position != self.id {
                    acquire.sim_camera = Some(*position);
                }
                if let Some(seed) = seed {
                    acquire.seed = *seed;
                }
            }
            Source::Replay {
                recording,
                looping,
                decode_threads,
            } => {
                acquire.source = SourceKind::Replay;
                acquire.recording = Some(recording.clone());
                acquire.looping = *looping;
                acquire.decode_threads = *decode_threads;
                // The camera's intrinsics, those its transform deprojects
                // with (a recording may carry none).
                if let Calibration::File(path) = &self.calibration {
                    acquire.calibration = Some(path.clone());
                }
            }
            Source::Images {
                depth_dir,
                colour_dir,
                depth_scale,
                looping,
            } => {
                acquire.source = SourceKind::Images;
                acquire.depth_dir = Some(depth_dir.clone());
                acquire.colour_dir = colour_dir.clone();
                if let Some(scale) = depth_scale {
                    acquire.depth_scale = *scale;
                }
                acquire.looping = *looping;
                // The images carry no intrinsics.
                if let Calibration::File(path) = &self.calibration {
                    acquire.calibration = Some(path.clone());
                }
            }
            // A device reports its own intrinsics.
            Source::Kinect2 {
                serial,
                pipeline,
                record_raw,
                colour_exposure_ms,
                decode_threads,
            } => {
                acquire.source = SourceKind::Kinect2;
                acquire.serial = serial.clone();
                acquire.pipeline = *pipeline;
                acquire.record_raw = record_raw.clone();
                acquire.colour_exposure_ms = *colour_exposure_ms;
                acquire.decode_threads = *decode_threads;
            }
            Source::Kinect1 { index } => {
                acquire.source = SourceKind::Kinect1;
                acquire.index = *index;
            }
        }
    }
}

impl Deployment {
    /// `pcs up` without `--config`: simulated cameras `cameras` (their
    /// true calibrations, or `DIR/camera<ID>.toml` from `calibration_dir`),
    /// all with one crop.
    pub fn from_command_line(
        cameras: &[u16],
        endpoints: &[CameraEndpoint],
        calibration_dir: Option<&Path>,
        crop: &CropArgs,
        interface: Ipv4Addr,
        ttl: u32,
        wire: &WireArgs,
    ) -> anyhow::Result<Deployment> {
        let endpoints = crate::client_cmd::endpoints(cameras, endpoints)?;
        let cameras = endpoints
            .into_iter()
            .map(|endpoint| Camera {
                id: endpoint.camera_id,
                endpoint,
                calibration: match calibration_dir {
                    Some(dir) => {
                        Calibration::File(dir.join(format!("camera{}.toml", endpoint.camera_id)))
                    }
                    None => Calibration::Simulated(endpoint.camera_id),
                },
                crop: crop.clone(),
                background: None,
                source: Source::Sim {
                    position: endpoint.camera_id,
                    seed: None,
                },
                fps: None,
            })
            .collect();
        Ok(Deployment {
            interface,
            ttl,
            wire: wire.clone(),
            cameras,
        })
    }

    /// Reads and checks a deployment file; relative paths in it are
    /// relative to the file's folder.
    pub fn load(path: &Path) -> anyhow::Result<Deployment> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--config {}: cannot read", path.display()))?;
        let folder = path.parent().unwrap_or(Path::new("."));
        parse(&text, folder).with_context(|| format!("--config {}", path.display()))
    }

    pub fn camera_ids(&self) -> Vec<u16> {
        self.cameras.iter().map(|c| c.id).collect()
    }

    pub fn endpoints(&self) -> Vec<CameraEndpoint> {
        self.cameras.iter().map(|c| c.endpoint).collect()
    }
}

/// The file's top level, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTop {
    interface: Option<String>,
    ttl: Option<u32>,
    crop: Option<CropTable>,
    wire: Option<i64>,
    field_id: Option<i64>,
    key_file: Option<PathBuf>,
    parity: Option<i64>,
}

/// The wire keys of the top level, each checked and named (the same rules
/// as `pcs publish`'s `--wire`, `--field-id`, `--key-file`, `--parity`).
fn wire_keys(top: &FileTop, folder: &Path) -> anyhow::Result<WireArgs> {
    let version = match top.wire {
        None => 1,
        Some(v @ (1 | 2)) => v as u8,
        Some(v) => bail!("wire = {v}: must be 1 or 2"),
    };
    let field_id = match top.field_id {
        None => 0,
        Some(v) => {
            u16::try_from(v).map_err(|_| anyhow::anyhow!("field_id = {v}: must be 0–65535"))?
        }
    };
    let max = i64::from(pcs_wire::MAX_PARITY_GROUP);
    let parity = match top.parity {
        None => 0,
        Some(v) if (0..=max).contains(&v) => v as u16,
        Some(v) => {
            bail!("parity = {v}: must be 0 (none) to {max} data datagrams a parity datagram")
        }
    };
    let key_file = top.key_file.as_deref().map(|p| folder.join(p));
    let needs_v2 = |given: bool, what: String| {
        if given && version == 1 {
            bail!("{what}: needs wire = 2 (version 1 has no field id, tag or parity)");
        }
        Ok(())
    };
    needs_v2(field_id != 0, format!("field_id = {field_id}"))?;
    needs_v2(parity != 0, format!("parity = {parity}"))?;
    if let Some(path) = &key_file {
        needs_v2(true, format!("key_file = {:?}", path.display()))?;
        pcs_wire::AuthKey::from_file(path)
            .with_context(|| format!("key_file = {:?}", path.display()))?;
    }
    Ok(WireArgs {
        version,
        field_id,
        key_file,
        parity,
    })
}

/// A `[crop]` table (global or per camera); absent keys keep the value of
/// the level above.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct CropTable {
    length_mm: Option<f32>,
    width_mm: Option<f32>,
    floor_mm: Option<f32>,
    max_height_mm: Option<f32>,
}

impl CropTable {
    fn over(&self, base: &CropArgs) -> CropArgs {
        CropArgs {
            crop_length_mm: self.length_mm.unwrap_or(base.crop_length_mm),
            crop_width_mm: self.width_mm.unwrap_or(base.crop_width_mm),
            floor_mm: self.floor_mm.unwrap_or(base.floor_mm),
            max_height_mm: self.max_height_mm.or(base.max_height_mm),
        }
    }
}

/// A `[[camera]]` table, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraTable {
    id: u16,
    source: String,
    calibration: Option<PathBuf>,
    endpoint: Option<String>,
    crop: Option<CropTable>,
    background: Option<PathBuf>,
    fps: Option<f64>,
    sim_camera: Option<u16>,
    seed: Option<u64>,
    recording: Option<PathBuf>,
    #[serde(rename = "loop")]
    looping: Option<bool>,
    depth_dir: Option<PathBuf>,
    colour_dir: Option<PathBuf>,
    depth_scale: Option<f64>,
    serial: Option<String>,
    pipeline: Option<String>,
    record_raw: Option<PathBuf>,
    colour_exposure_ms: Option<f32>,
    decode_threads: Option<u32>,
    index: Option<u32>,
}

/// The sources the format names, and the keys only some of them take.
const SOURCES: &str = "sim, replay, images, kinect2 or kinect1";

fn parse(text: &str, folder: &Path) -> anyhow::Result<Deployment> {
    let mut table: toml::Table = toml::from_str(text)?;
    let camera_tables = match table.remove("camera") {
        None => bail!("no [[camera]]: a deployment runs at least one camera"),
        Some(toml::Value::Array(a)) => a,
        Some(other) => bail!(
            "camera: expected [[camera]] tables, found a {}",
            other.type_str()
        ),
    };
    let top = FileTop::deserialize(toml::Value::Table(table))?;
    let interface = match &top.interface {
        None => pcs_wire::DEFAULT_INTERFACE,
        Some(s) => s
            .parse()
            .map_err(|_| anyhow::anyhow!("interface = {s:?}: not an IPv4 address"))?,
    };
    let ttl = top.ttl.unwrap_or(pcs_wire::DEFAULT_TTL);
    if ttl > 255 {
        bail!("ttl = {ttl}: must be 0–255");
    }
    let wire = wire_keys(&top, folder)?;
    let crop = top.crop.unwrap_or_default().over(&CropArgs::default());
    check_crop(&crop).context("[crop]")?;

    let mut cameras: Vec<Camera> = Vec::new();
    let mut endpoints: BTreeMap<(Ipv4Addr, u16), u16> = BTreeMap::new();
    for (n, value) in camera_tables.into_iter().enumerate() {
        // Named by id when it has one, else by its place in the file.
        let name = match value.get("id").and_then(toml::Value::as_integer) {
            Some(id) => format!("camera {id}"),
            None => format!("[[camera]] number {}", n + 1),
        };
        let table = CameraTable::deserialize(value).with_context(|| name.clone())?;
        let camera = camera(table, &crop, folder).with_context(|| name.clone())?;
        if cameras.iter().any(|c| c.id == camera.id) {
            bail!("{name}: id = {} given to two cameras", camera.id);
        }
        let ep = camera.endpoint;
        if let Some(other) = endpoints.insert((ep.group, ep.port), camera.id) {
            bail!(
                "{name}: endpoint {}:{} is camera {other}'s too (each camera needs its own)",
                ep.group,
                ep.port
            );
        }
        cameras.push(camera);
    }
    // Last: a file written for the field PC names its LAN address, and its
    // cameras' mistakes are worth seeing on any machine.
    std::net::UdpSocket::bind((interface, 0)).map_err(|_| {
        anyhow::anyhow!(
            "interface = \"{interface}\": not an address of this host (cannot bind to it)"
        )
    })?;
    Ok(Deployment {
        interface,
        ttl,
        wire,
        cameras,
    })
}

fn check_crop(crop: &CropArgs) -> anyhow::Result<()> {
    pcs_geometry::CropBox::centred(
        crop.crop_length_mm,
        crop.crop_width_mm,
        crop.floor_mm,
        crop.max_height_mm,
    )
    .validate()?;
    Ok(())
}

fn camera(t: CameraTable, global_crop: &CropArgs, folder: &Path) -> anyhow::Result<Camera> {
    if pcs_wire::default_group(t.id).is_none() {
        bail!("id = {}: out of range 1–254", t.id);
    }
    let source = t.source.as_str();
    // Each key a source does not take is an error, not silently ignored.
    let only = |given: bool, key: &str, sources: &[&str]| {
        if given && !sources.contains(&source) {
            bail!(
                "{key}: only with source = {} (this camera's source is {source:?})",
                sources
                    .iter()
                    .map(|s| format!("{s:?}"))
                    .collect::<Vec<_>>()
                    .join(" or ")
            );
        }
        Ok(())
    };
    let kind = match source {
        "sim" => SourceKind::Sim,
        "replay" => SourceKind::Replay,
        "images" => SourceKind::Images,
        "kinect2" => SourceKind::Kinect2,
        "kinect1" => SourceKind::Kinect1,
        other => bail!("source = {other:?}: unknown source; expected {SOURCES}"),
    };
    only(t.serial.is_some(), "serial", &["kinect2"])?;
    only(t.pipeline.is_some(), "pipeline", &["kinect2"])?;
    only(t.record_raw.is_some(), "record_raw", &["kinect2"])?;
    only(
        t.colour_exposure_ms.is_some(),
        "colour_exposure_ms",
        &["kinect2"],
    )?;
    if let Some(ms) = t.colour_exposure_ms {
        check_colour_exposure_ms(ms).map_err(|e| anyhow::anyhow!("colour_exposure_ms = {e}"))?;
    }
    only(
        t.decode_threads.is_some(),
        "decode_threads",
        &["kinect2", "replay"],
    )?;
    let decode_threads = t.decode_threads.unwrap_or(1);
    if DecodeThreads::from_count(decode_threads).is_none() {
        bail!("decode_threads = {decode_threads}: 1 or 2");
    }
    only(t.index.is_some(), "index", &["kinect1"])?;
    // Before the other keys: for a build without the device, how to get
    // one is the message that matters.
    kind.check_built(&format!("source = {source:?}"))?;
    only(t.sim_camera.is_some(), "sim_camera", &["sim"])?;
    only(t.seed.is_some(), "seed", &["sim"])?;
    only(t.recording.is_some(), "recording", &["replay"])?;
    only(t.looping.is_some(), "loop", &["replay", "images"])?;
    only(t.depth_dir.is_some(), "depth_dir", &["images"])?;
    only(t.colour_dir.is_some(), "colour_dir", &["images"])?;
    only(t.depth_scale.is_some(), "depth_scale", &["images"])?;

    let resolve = |p: &Path| folder.join(p);
    let calibration = match &t.calibration {
        Some(p) => {
            let path = resolve(p);
            pcs_geometry::CalibrationFile::load(&path).context("calibration")?;
            Calibration::File(path)
        }
        None if source == "sim" => Calibration::Simulated(t.sim_camera.unwrap_or(t.id)),
        None => bail!("calibration: missing (a {source} camera needs its calibration file)"),
    };
    let endpoint = match &t.endpoint {
        Some(s) => parse_endpoint(t.id, s)?,
        None => pcs_client::default_endpoint(t.id)
            .with_context(|| format!("id = {}: has no default endpoint", t.id))?,
    };
    let crop = t.crop.unwrap_or_default().over(global_crop);
    check_crop(&crop).context("crop")?;
    let background = match &t.background {
        Some(p) => {
            let path = resolve(p);
            let b = pcs_filter::load_background(&path).context("background")?;
            let (intrinsics, pose) = match &calibration {
                Calibration::File(c) => {
                    let c = pcs_geometry::CalibrationFile::load(c).context("calibration")?;
                    let pose = c.pose().map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
                    (c.intrinsics, pose)
                }
                Calibration::Simulated(position) => {
                    let c = pcs_acquire::simulated_calibration(*position)?;
                    let pose = c.pose().map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
                    (c.intrinsics, pose)
                }
            };
            b.check_calibration(&intrinsics, &pose)
                .map_err(|e| anyhow::anyhow!("background = {:?}: {e}", path.display()))?;
            Some(path)
        }
        None => None,
    };
    if let Some(fps) = t.fps
        && !(fps.is_finite() && fps >= 0.0)
    {
        bail!("fps = {fps}: frames per second, ≥ 0 (0 = as fast as the stages go)");
    }
    let looping = t.looping.unwrap_or(false);
    let source = match kind {
        SourceKind::Sim => {
            let position = t.sim_camera.unwrap_or(t.id);
            if pcs_sim::SimulatedKinect::paper_pose(position).is_none() {
                bail!(
                    "sim_camera = {position}: the simulator has positions 1–4 \
                     (give sim_camera for a camera id above 4)"
                );
            }
            Source::Sim {
                position,
                seed: t.seed,
            }
        }
        SourceKind::Replay => {
            let recording = resolve(
                t.recording
                    .as_deref()
                    .context("recording: missing (the file to replay, made by pcs record)")?,
            );
            Source::Replay {
                recording,
                looping,
                decode_threads,
            }
        }
        SourceKind::Kinect2 => {
            let pipeline = t.pipeline.as_deref().map(parse_pipeline).transpose()?;
            if let Some(path) = &t.record_raw
                && pipeline != Some(PipelineArg::Pcs)
            {
                bail!(
                    "record_raw = {:?}: needs pipeline = \"pcs\" (only it hands out the raw packets)",
                    path.display().to_string()
                );
            }
            if decode_threads != 1 && pipeline != Some(PipelineArg::Pcs) {
                bail!(
                    "decode_threads = {decode_threads}: needs pipeline = \"pcs\" (libfreenect2's \
                     own pipelines decode on their own threads)"
                );
            }
            Source::Kinect2 {
                serial: t.serial,
                pipeline,
                record_raw: t.record_raw.as_deref().map(resolve),
                colour_exposure_ms: t.colour_exposure_ms,
                decode_threads,
            }
        }
        SourceKind::Kinect1 => Source::Kinect1 { index: t.index },
        // Not a deployment source (yet): `pcs acquire --source mcap`.
        SourceKind::Mcap => {
            bail!("source = \"mcap\": not in deployment files; run pcs acquire --source mcap")
        }
        SourceKind::Images => {
            let depth_dir = resolve(
                t.depth_dir
                    .as_deref()
                    .context("depth_dir: missing (the folder of depth images)")?,
            );
            if !depth_dir.is_dir() {
                bail!("depth_dir = {:?}: not a folder", depth_dir.display());
            }
            let colour_dir = t.colour_dir.as_deref().map(resolve);
            if let Some(dir) = &colour_dir
                && !dir.is_dir()
            {
                bail!("colour_dir = {:?}: not a folder", dir.display());
            }
            if let Some(scale) = t.depth_scale
                && !(scale.is_finite() && scale > 0.0)
            {
                bail!("depth_scale = {scale}: depth units per metre, > 0 (1000 = mm, 5000 = TUM)");
            }
            Source::Images {
                depth_dir,
                colour_dir,
                depth_scale: t.depth_scale,
                looping,
            }
        }
    };
    let camera = Camera {
        id: t.id,
        endpoint,
        calibration,
        crop,
        background,
        source,
        fps: t.fps,
    };
    if matches!(camera.source, Source::Replay { .. } | Source::Images { .. }) {
        // Opened here as acquire will open it (its first open must
        // succeed), so a bad recording or image folder stops `pcs up`
        // before anything starts. A device is not: opening a camera takes
        // seconds and holds it, and acquire's own first open failing
        // stops `pcs up` naming the camera anyway.
        let mut acquire = AcquireArgs::new(camera.id, "deployment-check");
        camera.apply_source(&mut acquire);
        acquire.open_source(camera.id)?;
    }
    Ok(camera)
}

/// A `pipeline` value: acquire's `--pipeline` names.
fn parse_pipeline(s: &str) -> anyhow::Result<PipelineArg> {
    use clap::ValueEnum;
    PipelineArg::from_str(s, false).map_err(|_| {
        let names: Vec<String> = PipelineArg::value_variants()
            .iter()
            .filter_map(|p| p.to_possible_value())
            .map(|p| format!("{:?}", p.get_name()))
            .collect();
        anyhow::anyhow!(
            "pipeline = {s:?}: unknown; expected {} (\"pcs\": depth, colour and registration decoded by pcs)",
            names.join(", ")
        )
    })
}

fn parse_endpoint(camera_id: u16, s: &str) -> anyhow::Result<CameraEndpoint> {
    let addr: SocketAddrV4 = s.parse().map_err(|_| {
        anyhow::anyhow!("endpoint = {s:?}: expected \"GROUP:PORT\", e.g. \"239.255.76.1:47601\"")
    })?;
    if !addr.ip().is_multicast() {
        bail!(
            "endpoint = {s:?}: {} is not a multicast group (224.0.0.0/4)",
            addr.ip()
        );
    }
    if addr.port() == 0 {
        bail!("endpoint = {s:?}: port 0 (a destination port is needed)");
    }
    Ok(CameraEndpoint {
        camera_id,
        group: *addr.ip(),
        port: addr.port(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim_calibration_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim/calibration")
    }

    fn error(text: &str) -> String {
        format!("{:#}", parse(text, &sim_calibration_dir()).unwrap_err())
    }

    /// The arguments camera 1 of deployment `text` gives its acquire stage.
    fn acquire_args(text: &str) -> Vec<String> {
        let d = parse(text, &sim_calibration_dir()).unwrap();
        let mut acquire = AcquireArgs::new(1, "x");
        d.cameras[0].apply_source(&mut acquire);
        acquire
            .to_args()
            .into_iter()
            .map(|a| a.into_string().unwrap())
            .collect()
    }

    #[test]
    fn global_settings_apply_to_every_camera_and_a_camera_overrides_them() {
        let d = parse(
            r#"
            ttl = 0
            [crop]
            length_mm = 4000
            floor_mm = 10

            [[camera]]
            id = 1
            source = "sim"

            [[camera]]
            id = 7
            source = "sim"
            sim_camera = 3
            calibration = "camera3.toml"
            endpoint = "239.255.9.7:40007"
            crop = { floor_mm = 20, max_height_mm = 1500 }
            "#,
            &sim_calibration_dir(),
        )
        .unwrap();
        assert_eq!(d.ttl, 0);
        assert_eq!(d.interface, pcs_wire::DEFAULT_INTERFACE);
        assert_eq!(d.wire, WireArgs::default());
        let (one, seven) = (&d.cameras[0], &d.cameras[1]);
        assert_eq!(one.endpoint, pcs_client::default_endpoint(1).unwrap());
        assert!(matches!(one.calibration, Calibration::Simulated(1)));
        assert_eq!(
            (
                one.crop.crop_length_mm,
                one.crop.crop_width_mm,
                one.crop.floor_mm
            ),
            (4000.0, 3600.0, 10.0)
        );
        assert_eq!(
            (seven.endpoint.group, seven.endpoint.port),
            (Ipv4Addr::new(239, 255, 9, 7), 40007)
        );
        assert_eq!(
            (
                seven.crop.crop_length_mm,
                seven.crop.floor_mm,
                seven.crop.max_height_mm
            ),
            (4000.0, 20.0, Some(1500.0))
        );
        let Calibration::File(path) = &seven.calibration else {
            panic!("camera 7 names its calibration file");
        };
        assert_eq!(path, &sim_calibration_dir().join("camera3.toml"));
        let mut acquire = AcquireArgs::new(7, "x");
        seven.apply_source(&mut acquire);
        assert_eq!(
            (acquire.source, acquire.sim_camera),
            (SourceKind::Sim, Some(3))
        );
    }

    #[test]
    fn each_mistake_is_named_with_its_camera_and_key() {
        let cases = [
            (
                "[[camera]]\nid = 1\nsource = \"kinect3\"",
                &["camera 1", "\"kinect3\"", "unknown source"][..],
            ),
            (
                "[[camera]]\nid = 1\nsource = \"sim\"\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["camera 1", "id = 1 given to two cameras"],
            ),
            (
                "[[camera]]\nid = 2\nsource = \"sim\"\nserial = \"012345\"",
                &["camera 2", "serial: only with source = \"kinect2\""],
            ),
            (
                "[[camera]]\nid = 2\nsource = \"sim\"\nserail = \"012345\"",
                &["camera 2", "unknown field `serail`"],
            ),
            (
                "[[camera]]\nid = 1\nsource = \"sim\"\nendpoint = \"10.0.0.1:5000\"",
                &[
                    "camera 1",
                    "endpoint = \"10.0.0.1:5000\"",
                    "not a multicast group",
                ],
            ),
            (
                "[[camera]]\nid = 1\nsource = \"sim\"\ncalibration = \"nowhere.toml\"",
                &["camera 1", "calibration", "nowhere.toml", "cannot read"],
            ),
            (
                "[[camera]]\nid = 1\nsource = \"replay\"\ncalibration = \"camera1.toml\"",
                &["camera 1", "recording: missing"],
            ),
            (
                "[[camera]]\nid = 5\nsource = \"sim\"",
                &["camera 5", "sim_camera = 5", "1–4"],
            ),
            (
                "[[camera]]\nid = 1\nsource = \"sim\"\n[[camera]]\nid = 2\nsource = \"sim\"\n\
                 endpoint = \"239.255.76.1:47601\"",
                &["camera 2", "camera 1's too"],
            ),
            ("ttl = 1", &["no [[camera]]"]),
            (
                "[crop]\nlength_mm = -5\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["[crop]", "min 2.5 ≥ max -2.5"],
            ),
            (
                "wire = 3\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["wire = 3", "1 or 2"],
            ),
            (
                "wire = 2\nfield_id = 70000\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["field_id = 70000", "0–65535"],
            ),
            (
                "field_id = 4\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["field_id = 4", "needs wire = 2"],
            ),
            (
                "wire = 2\nparity = 33\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["parity = 33", "0 (none) to 32"],
            ),
            (
                "parity = 4\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["parity = 4", "needs wire = 2"],
            ),
            (
                "wire = 2\nkey_file = \"no.key\"\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["key_file", "no.key", "cannot read"],
            ),
            (
                "key_file = \"camera1.toml\"\n[[camera]]\nid = 1\nsource = \"sim\"",
                &["key_file", "camera1.toml", "needs wire = 2"],
            ),
        ];
        for (text, fragments) in cases {
            let e = error(text);
            for f in fragments {
                assert!(e.contains(f), "{f:?} not in {e:?} (file: {text})");
            }
        }
    }

    #[test]
    fn a_kinect_source_names_the_missing_feature_or_starts_acquire_with_its_device() {
        for (kind, key, option) in [
            (SourceKind::Kinect2, "serial = \"003\"", ["--serial", "003"]),
            (SourceKind::Kinect1, "index = 2", ["--index", "2"]),
        ] {
            let name = kind.name();
            let text = format!(
                "[[camera]]\nid = 1\nsource = \"{name}\"\n{key}\ncalibration = \"camera1.toml\""
            );
            if kind.is_built() {
                let args = acquire_args(&text);
                let source = ["--source".to_string(), name.to_string()];
                assert!(args.windows(2).any(|w| w == source), "{args:?}");
                assert!(args.windows(2).any(|w| w == option), "{args:?}");
                let e = error(&format!("[[camera]]\nid = 1\nsource = \"{name}\""));
                assert!(e.contains("calibration: missing"), "{e}");
            } else {
                let e = error(&text);
                assert!(e.contains(&format!("source = \"{name}\"")), "{e}");
                assert!(e.contains(&format!("without the `{name}` feature")), "{e}");
                assert!(
                    e.contains(&format!("cargo build --release --features {name}")),
                    "{e}"
                );
            }
        }
        let e = error("[[camera]]\nid = 1\nsource = \"kinect1\"\nserial = \"003\"");
        assert!(e.contains("serial: only with source = \"kinect2\""), "{e}");
        let e = error("[[camera]]\nid = 1\nsource = \"kinect2\"\nindex = 0");
        assert!(e.contains("index: only with source = \"kinect1\""), "{e}");
        let e = error("[[camera]]\nid = 1\nsource = \"sim\"\npipeline = \"pcs\"");
        assert!(
            e.contains("pipeline: only with source = \"kinect2\""),
            "{e}"
        );
    }

    #[test]
    fn a_kinect2_pipeline_reaches_acquire_and_an_unknown_one_is_named() {
        assert_eq!(parse_pipeline("pcs").unwrap(), PipelineArg::Pcs);
        assert_eq!(parse_pipeline("cl").unwrap(), PipelineArg::Cl);
        let e = parse_pipeline("opencl").unwrap_err().to_string();
        assert!(e.contains("pipeline = \"opencl\": unknown"), "{e}");
        assert!(
            e.contains("\"cpu\", \"gl\", \"cl\", \"cuda\", \"pcs\""),
            "{e}"
        );
        if SourceKind::Kinect2.is_built() {
            let text = "[[camera]]\nid = 1\nsource = \"kinect2\"\npipeline = \"pcs\"\n\
                        calibration = \"camera1.toml\"";
            let args = acquire_args(text);
            assert!(
                args.windows(2).any(|w| w == ["--pipeline", "pcs"]),
                "{args:?}"
            );
            let text = "[[camera]]\nid = 1\nsource = \"kinect2\"\npipeline = \"pcs\"\n\
                        record_raw = \"match.pcsraw\"\ncolour_exposure_ms = 16.7\n\
                        calibration = \"camera1.toml\"";
            let d = parse(text, &sim_calibration_dir()).unwrap();
            let mut acquire = AcquireArgs::new(1, "x");
            d.cameras[0].apply_source(&mut acquire);
            // Resolved against the deployment file's folder.
            assert_eq!(
                acquire.record_raw,
                Some(sim_calibration_dir().join("match.pcsraw"))
            );
            assert_eq!(acquire.colour_exposure_ms, Some(16.7));
            let e = error(
                "[[camera]]\nid = 1\nsource = \"kinect2\"\nrecord_raw = \"m.pcsraw\"\n\
                 calibration = \"camera1.toml\"",
            );
            assert!(
                e.contains("record_raw = \"m.pcsraw\": needs pipeline = \"pcs\""),
                "{e}"
            );
        }
        let e = error("[[camera]]\nid = 1\nsource = \"sim\"\nrecord_raw = \"m.pcsraw\"");
        assert!(
            e.contains("record_raw: only with source = \"kinect2\""),
            "{e}"
        );
        let e = error("[[camera]]\nid = 1\nsource = \"sim\"\ncolour_exposure_ms = 16");
        assert!(
            e.contains("colour_exposure_ms: only with source = \"kinect2\""),
            "{e}"
        );
        // Checked before whether the build has the device source.
        for bad in ["0", "-4.5", "70"] {
            let e = error(&format!(
                "[[camera]]\nid = 1\nsource = \"kinect2\"\ncolour_exposure_ms = {bad}"
            ));
            assert!(
                e.contains(&format!(
                    "colour_exposure_ms = {bad}: must be over 0 and at most 66"
                )),
                "{e}"
            );
        }
    }

    /// `decode_threads` reaches acquire for a raw recording's replay (and
    /// a Kinect v2 on pcs's pipeline); elsewhere, or out of range, it is
    /// named.
    #[test]
    fn decode_threads_reach_acquire_and_where_they_cannot_apply_are_named() {
        let dir = crate::test_support::temp_dir("deploy_threads");
        let raw = dir.join("camera1.pcsraw");
        // Loading the deployment reads the header only: no JPEG needed.
        crate::test_support::write_raw_recording(&raw, 2, 1, &[]);
        let not_raw = dir.join("camera1.pcsrec");
        std::fs::write(&not_raw, b"PCSREC01 and more").unwrap();
        let text = |path: &Path, threads: u32| {
            format!(
                "[[camera]]\nid = 1\nsource = \"replay\"\nrecording = {:?}\n\
                 decode_threads = {threads}\ncalibration = \"camera1.toml\"",
                path.display().to_string()
            )
        };
        let args = acquire_args(&text(&raw, 2));
        assert!(
            args.windows(2).any(|w| w == ["--decode-threads", "2"]),
            "{args:?}"
        );
        // Refused by acquire's replay source, which the load opens.
        let e = error(&text(&not_raw, 2));
        assert!(
            e.contains("--decode-threads 2: only for a raw Kinect v2 recording")
                && e.contains("camera1.pcsrec"),
            "{e}"
        );
        let e = error(&text(&raw, 3));
        assert!(e.contains("decode_threads = 3: 1 or 2"), "{e}");
        let e = error("[[camera]]\nid = 1\nsource = \"sim\"\ndecode_threads = 2");
        assert!(
            e.contains("decode_threads: only with source = \"kinect2\" or \"replay\""),
            "{e}"
        );
        if SourceKind::Kinect2.is_built() {
            let e = error(
                "[[camera]]\nid = 1\nsource = \"kinect2\"\ndecode_threads = 2\n\
                 calibration = \"camera1.toml\"",
            );
            assert!(
                e.contains("decode_threads = 2: needs pipeline = \"pcs\""),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A `replay` camera plays a raw Kinect v2 recording (`pcs record
    /// --raw`) as it plays a `pcs record` one: acquire's replay source
    /// tells them apart by their magic; a cut raw file stops `pcs up`
    /// naming the file and what is wrong, once.
    #[test]
    fn a_replay_camera_takes_a_raw_kinect2_recording_and_a_cut_one_is_named() {
        let dir = crate::test_support::temp_dir("deploy_raw");
        let file = dir.join("camera1.pcsraw");
        let jpeg = std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../acquire/tests/fixtures/colour-1920x1080.jpg"),
        )
        .unwrap();
        crate::test_support::write_raw_recording(&file, 4, 1, &jpeg);
        let text = |path: &Path| {
            format!(
                "[[camera]]\nid = 1\nsource = \"replay\"\nrecording = {:?}\n\
                 calibration = \"camera1.toml\"",
                path.display().to_string()
            )
        };
        let d = parse(&text(&file), &sim_calibration_dir()).unwrap();
        let mut acquire = AcquireArgs::new(1, "x");
        d.cameras[0].apply_source(&mut acquire);
        assert_eq!(acquire.recording.as_deref(), Some(file.as_path()));

        let bytes = std::fs::read(&file).unwrap();
        let cut = dir.join("cut.pcsraw");
        std::fs::write(&cut, &bytes[..100]).unwrap();
        let e = format!(
            "{:#}",
            parse(&text(&cut), &sim_calibration_dir()).unwrap_err()
        );
        assert!(e.contains("camera 1") && e.contains("cut.pcsraw"), "{e}");
        assert_eq!(e.matches("header truncated").count(), 1, "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
