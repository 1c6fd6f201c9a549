//! The `transform` stage: depth pixels → coloured points in field
//! coordinates.
//!
//! Pinhole deprojection as PCL and Open3D do it (column u, row v from 0:
//! x = (u − cx)·z/fx, y = (v − cy)·z/fy, camera x right, y down, z forward),
//! then the camera's calibration takes the point onto the field. Both steps
//! fold into one per-pixel table: `p_field = z · d(u, v) + t` with
//! `d = R · ((u − cx)/fx, (v − cy)/fy, 1)`, so a frame costs one
//! multiply-add per coordinate per pixel.
//!
//! Its output is organized (one point per pixel, in pixel order) and
//! already at the wire's resolution (see [`FieldCloud`]); pixels without a
//! reading or outside the depth range become missing points, which the
//! filter always drops. What it is not: cropping to the field and
//! compacting the cloud are the filter's job.

use std::ffi::OsString;
use std::path::PathBuf;

use nalgebra::Vector3;
use pcs_frame::channel::Shm;
use pcs_frame::command_line::CommandLine;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::{DepthFrame, FieldCloud, Stage, service};
use pcs_geometry::{CalibrationFile, CameraPose, DepthRange, Intrinsics, Rgb8};
use pcs_metrics::now_ns;

/// The per-pixel rays of one calibrated camera, in field coordinates.
///
/// A pinhole ray is separable: `R·((u − cx)/fx, (v − cy)/fy, 1)` is a
/// per-column term `R·(xₙ(u), 0, 0)` plus a per-row term `R·(0, yₙ(v), 1)`.
/// Keeping the two small tables (a few kB, in L1) instead of one 2.6 MB
/// table of every pixel's ray is what makes the stage memory-light.
pub struct Deprojector {
    width: u32,
    height: u32,
    column_mm: [Vec<f32>; 3],
    row_mm: Vec<[f32; 3]>,
    origin_mm: [f32; 3],
    range: DepthRange,
}

impl Deprojector {
    pub fn new(intrinsics: &Intrinsics, pose: &CameraPose, range: DepthRange) -> Deprojector {
        let rotation = pose.rotation();
        let mut column_mm: [Vec<f32>; 3] = Default::default();
        for u in 0..intrinsics.width {
            let d =
                rotation * Vector3::new((f64::from(u) - intrinsics.cx) / intrinsics.fx, 0.0, 0.0);
            for (k, c) in column_mm.iter_mut().enumerate() {
                c.push(d[k] as f32);
            }
        }
        let row_mm = (0..intrinsics.height)
            .map(|v| {
                let d = rotation
                    * Vector3::new(0.0, (f64::from(v) - intrinsics.cy) / intrinsics.fy, 1.0);
                [d.x as f32, d.y as f32, d.z as f32]
            })
            .collect();
        let t = pose.field_from_camera.translation.vector;
        Deprojector {
            width: intrinsics.width,
            height: intrinsics.height,
            column_mm,
            row_mm,
            origin_mm: [t.x as f32, t.y as f32, t.z as f32],
            range,
        }
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Writes every pixel of `depth_mm` as a field point into `out`, in
    /// pixel order (an organized cloud, as PCL's): pixels without a usable
    /// reading become [`FieldCloud::MISSING`] points, which no crop box
    /// contains, so they never leave the filter. Returns how many points are
    /// valid.
    ///
    /// One pass over contiguous rows with no data-dependent branch or
    /// index, so the compiler vectorises it; compaction is left to the
    /// filter, which keeps only a few thousand points. `depth_mm` and
    /// `colour` hold `width × height` pixels.
    pub fn deproject(&self, depth_mm: &[u16], colour: &[Rgb8], out: &mut FieldCloud) -> usize {
        let w = self.width as usize;
        let n = (w * self.height as usize)
            .min(depth_mm.len())
            .min(colour.len());
        let rows = depth_mm[..n]
            .chunks(w)
            .zip(colour[..n].chunks(w))
            .zip(out.x_mm[..n].chunks_mut(w))
            .zip(out.y_mm[..n].chunks_mut(w))
            .zip(out.z_half_mm[..n].chunks_mut(w))
            .zip(out.rgb555[..n].chunks_mut(w))
            .zip(&self.row_mm);
        let range = (self.range.min_mm, self.range.max_mm);
        let mut valid = 0usize;
        for ((((((depth, colour), xs), ys), zs), cs), row) in rows {
            valid += deproject_row(
                (depth, colour),
                &self.column_mm,
                *row,
                self.origin_mm,
                range,
                (xs, ys, zs, cs),
            );
        }
        out.len = n as u32;
        valid
    }
}

/// Pixels per step of the row kernel: fixed-size blocks let the compiler
/// use the full vector width for every array at once.
const BLOCK: usize = 16;

/// One image row: `p = z · (column(u) + row) + origin`, missing where the
/// reading is missing or out of range, and the row's colour as RGB555;
/// returns the valid count.
///
/// Compiled for AVX2 and SSE4.1 as well as the baseline, the best picked at
/// run time (the same binary runs on an old field PC), with results
/// identical in every version (no fused multiply-add).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn deproject_row(
    (depth, colour): (&[u16], &[Rgb8]),
    [cx, cy, cz]: &[Vec<f32>; 3],
    row: [f32; 3],
    origin: [f32; 3],
    range: (u16, u16),
    (xs, ys, zs, cs): (&mut [i16], &mut [i16], &mut [i16], &mut [u16]),
) -> usize {
    let n = depth
        .len()
        .min(cx.len())
        .min(xs.len())
        .min(ys.len())
        .min(zs.len());
    let whole = n / BLOCK * BLOCK;
    let mut valid = 0u32;
    for i in (0..whole).step_by(BLOCK) {
        let b = i..i + BLOCK;
        // Fixed-size views: one length check per block, none per pixel.
        valid += block(
            depth[b.clone()].try_into().expect("a whole block"),
            [&cx[b.clone()], &cy[b.clone()], &cz[b.clone()]]
                .map(|c| c.try_into().expect("a whole block")),
            row,
            origin,
            range,
            [&mut xs[b.clone()], &mut ys[b.clone()], &mut zs[b]]
                .map(|o| o.try_into().expect("a whole block")),
        );
    }
    if whole < n {
        // The last partial block, through a padded copy (zero depth is
        // never valid).
        let tail = whole..n;
        let mut depth_pad = [0u16; BLOCK];
        depth_pad[..tail.len()].copy_from_slice(&depth[tail.clone()]);
        let mut columns = [[0f32; BLOCK]; 3];
        for (pad, c) in columns.iter_mut().zip([cx, cy, cz]) {
            pad[..tail.len()].copy_from_slice(&c[tail.clone()]);
        }
        let mut outs = [[0i16; BLOCK]; 3];
        let [ox, oy, oz] = &mut outs;
        valid += block(
            &depth_pad,
            [&columns[0], &columns[1], &columns[2]],
            row,
            origin,
            range,
            [ox, oy, oz],
        );
        for (o, pad) in [
            &mut xs[tail.clone()],
            &mut ys[tail.clone()],
            &mut zs[tail.clone()],
        ]
        .into_iter()
        .zip(&outs)
        {
            o.copy_from_slice(&pad[..o.len()]);
        }
    }
    for (c, rgb) in cs.iter_mut().zip(colour) {
        *c = rgb.to_rgb555();
    }
    valid as usize
}

/// One block of pixels: (x mm, y mm, ⌈2z⌉ half mm), missing where the
/// reading is missing or out of range; returns the valid count.
/// Straight-line arithmetic and bit selects only, so that it vectorises (a
/// branch here makes the compiler mask every load).
#[inline(always)]
fn block(
    depth: &[u16; BLOCK],
    [cx, cy, cz]: [&[f32; BLOCK]; 3],
    [rx, ry, rz]: [f32; 3],
    [tx, ty, tz]: [f32; 3],
    (min, max): (u16, u16),
    [xs, ys, zs]: [&mut [i16; BLOCK]; 3],
) -> u32 {
    let mut valid = 0;
    for j in 0..BLOCK {
        let raw = depth[j];
        let ok = (raw >= min) & (raw <= max);
        valid += u32::from(ok);
        let keep = -i32::from(ok);
        let missing = i32::from(FieldCloud::MISSING) & !keep;
        let z = f32::from(raw);
        // Plain multiply-add: `mul_add` is a libm call on baseline x86-64.
        let x = nearest(z * (cx[j] + rx) + tx);
        let y = nearest(z * (cy[j] + ry) + ty);
        let z2 = ceiling(2.0 * (z * (cz[j] + rz) + tz));
        xs[j] = ((x & keep) | missing) as i16;
        ys[j] = ((y & keep) | missing) as i16;
        zs[j] = ((z2 & keep) | missing) as i16;
    }
    valid
}

/// Bound of a coordinate in the field hop: i16 without its minimum, which
/// marks a missing point.
const LIMIT: f32 = 32767.0;

/// Nearest integer (ties to even), saturating at ±32767. Adding 1.5·2²³
/// leaves the rounded integer in the low mantissa bits, which a bit cast
/// reads: plain float and integer adds that vectorise, where a saturating
/// `as i16` or `f32::round` (a libm call on baseline x86-64) do not.
#[inline(always)]
fn nearest(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (v.clamp(-LIMIT, LIMIT) + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32
}

/// Smallest integer ≥ `v`, saturating at ±32767: the nearest one, plus one
/// when that is below.
#[inline(always)]
fn ceiling(v: f32) -> i32 {
    let v = v.clamp(-LIMIT, LIMIT);
    let r = nearest(v);
    r + i32::from((r as f32) < v)
}

/// Options of the transform stage.
#[derive(Debug, PartialEq, clap::Args)]
pub struct TransformArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    /// The camera's calibration TOML (intrinsics and field_from_camera).
    #[arg(long)]
    pub calibration: PathBuf,
    /// Readings nearer than this are dropped (mm).
    #[arg(long, default_value_t = DepthRange::default().min_mm)]
    pub min_depth_mm: u16,
    /// Readings farther than this are dropped (mm).
    #[arg(long, default_value_t = DepthRange::default().max_mm)]
    pub max_depth_mm: u16,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
}

impl TransformArgs {
    /// Camera `camera` of `instance`, calibrated by `calibration`, with the
    /// default depth range.
    pub fn new(camera: u16, instance: &str, calibration: PathBuf) -> TransformArgs {
        let range = DepthRange::default();
        TransformArgs {
            camera,
            calibration,
            min_depth_mm: range.min_mm,
            max_depth_mm: range.max_mm,
            instance: instance.to_owned(),
        }
    }

    /// The command line (after the subcommand) that parses back into these
    /// options, every option written out.
    pub fn to_args(&self) -> Vec<OsString> {
        let TransformArgs {
            camera,
            calibration,
            min_depth_mm,
            max_depth_mm,
            instance,
        } = self;
        let mut line = CommandLine::new();
        line.option("--camera", camera.to_string())
            .option("--calibration", calibration)
            .option("--min-depth-mm", min_depth_mm.to_string())
            .option("--max-depth-mm", max_depth_mm.to_string())
            .option("--instance", instance);
        line.into_args()
    }
}

/// Runs the stage until SIGINT/SIGTERM.
pub fn run(args: &TransformArgs) -> anyhow::Result<()> {
    let calibration = CalibrationFile::load(&args.calibration)?;
    let pose = calibration
        .pose()
        .map_err(|m| anyhow::anyhow!("calibration {}: {m}", args.calibration.display()))?;
    let range = DepthRange {
        min_mm: args.min_depth_mm,
        max_mm: args.max_depth_mm,
    };
    range
        .validate()
        .map_err(|m| anyhow::anyhow!("--min-depth-mm/--max-depth-mm: {m}"))?;
    let deprojector = Deprojector::new(&calibration.intrinsics, &pose, range);

    let shm = Shm::open(&args.instance, &format!("transform-{}", args.camera))?;
    let input_name =
        service::input_of(Stage::Transform, args.camera).expect("transform has an input");
    let output_name =
        service::output_of(Stage::Transform, args.camera).expect("transform has an output");
    let mut input = shm.receiver::<DepthFrame>(&input_name)?;
    let mut output = shm.sender::<FieldCloud>(&output_name)?;

    serve(
        &shm,
        args.camera,
        Stage::Transform,
        &mut input,
        |frame: &DepthFrame, received_ns| -> anyhow::Result<Handled> {
            let mut times = frame.header.times;
            times.transformed.received_ns = received_ns;
            let mut loan = output.loan()?;
            let cloud = loan.frame_mut();
            cloud.header = frame.header;
            let (w, h) = deprojector.size();
            let mut warning = None;
            let points = if (
                u32::from(frame.header.width),
                u32::from(frame.header.height),
            ) == (w, h)
            {
                let (depth, colour) = frame.pixels();
                deprojector.deproject(depth, colour, cloud)
            } else {
                // A frame the calibration does not describe: pass it on empty
                // (downstream still sees the camera alive) and say why.
                warning = Some(format!(
                    "frame is {}×{} but calibration {} is {w}×{h}",
                    frame.header.width,
                    frame.header.height,
                    args.calibration.display()
                ));
                cloud.len = 0;
                0
            };
            times.transformed.done_ns = now_ns();
            cloud.header.times = times;
            loan.send()?;
            Ok(Handled {
                times,
                points: points as u64,
                warning,
            })
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn pixel_deprojects_like_the_pinhole_model() {
        let intr = Intrinsics::KINECT_V2;
        let pose = CameraPose::looking_at(Point3::new(2800.0, 2000.0, 1000.0), Point3::origin());
        let d = Deprojector::new(&intr, &pose, DepthRange::default());
        let mut depth = vec![0u16; intr.pixels()];
        let colour = vec![Rgb8::new(1, 2, 3); intr.pixels()];
        let (u, v, z) = (100u32, 300u32, 2345u16);
        depth[(v * intr.width + u) as usize] = z;
        depth[0] = 499; // below range
        depth[1] = 8001; // beyond range
        let mut out = FieldCloud::boxed_zeroed();
        assert_eq!(d.deproject(&depth, &colour, &mut out), 1);
        assert_eq!(out.len(), intr.pixels(), "organized: one point per pixel");
        for i in [0usize, 1, 2] {
            let m = FieldCloud::MISSING;
            assert_eq!(
                (out.x_mm[i], out.y_mm[i], out.z_half_mm[i]),
                (m, m, m),
                "pixel {i} has no reading"
            );
        }
        let zf = f64::from(z);
        let camera = Point3::new(
            (f64::from(u) - intr.cx) * zf / intr.fx,
            (f64::from(v) - intr.cy) * zf / intr.fy,
            zf,
        );
        let expected = pose.field_from_camera * camera;
        let (p, c) = out.point((v * intr.width + u) as usize);
        // x and y to the nearest millimetre, z rounded up to half a one.
        for k in [0, 1] {
            assert!(
                (f64::from(p[k]) - expected[k]).abs() <= 0.5,
                "{p:?} vs {expected}"
            );
        }
        let dz = f64::from(p[2]) - expected.z;
        assert!((-0.001..0.501).contains(&dz), "{p:?} vs {expected}");
        assert_eq!(c, Rgb8::new(1, 2, 3).to_rgb555());
    }

    #[test]
    fn every_pixel_is_at_the_field_hops_resolution() {
        // A whole frame of readings across and beyond the range, through
        // whichever kernel this CPU runs: x, y the nearest millimetre, z the
        // half millimetre at or just above the point. A row width that is
        // not a whole number of blocks takes the padded tail too.
        let odd = Intrinsics {
            width: 509,
            height: 7,
            ..Intrinsics::KINECT_V2
        };
        for intr in [Intrinsics::KINECT_V2, odd] {
            assert_every_pixel_at_the_field_hops_resolution(intr);
        }
    }

    fn assert_every_pixel_at_the_field_hops_resolution(intr: Intrinsics) {
        let pose = CameraPose::looking_at(Point3::new(-3100.0, 2400.0, 1800.0), Point3::origin());
        let d = Deprojector::new(&intr, &pose, DepthRange::default());
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let depth: Vec<u16> = (0..intr.pixels())
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state % 9000) as u16
            })
            .collect();
        let colour: Vec<Rgb8> = (0..intr.pixels())
            .map(|i| Rgb8::new(i as u8, (i >> 8) as u8, (i >> 16) as u8))
            .collect();
        let mut out = FieldCloud::boxed_zeroed();
        let valid = d.deproject(&depth, &colour, &mut out);
        let range = DepthRange::default();
        let mut expected_valid = 0;
        for (i, &raw) in depth.iter().enumerate() {
            assert_eq!(out.rgb555[i], colour[i].to_rgb555());
            if raw < range.min_mm || raw > range.max_mm {
                let m = FieldCloud::MISSING;
                assert_eq!((out.x_mm[i], out.y_mm[i], out.z_half_mm[i]), (m, m, m));
                continue;
            }
            expected_valid += 1;
            let w = intr.width as usize;
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let z = f64::from(raw);
            let camera = Point3::new((u - intr.cx) * z / intr.fx, (v - intr.cy) * z / intr.fy, z);
            let e = pose.field_from_camera * camera;
            // f32 arithmetic: a few hundredths of a millimetre at 8 m.
            let tol = 0.02;
            assert!((f64::from(out.x_mm[i]) - e.x).abs() <= 0.5 + tol, "x {i}");
            assert!((f64::from(out.y_mm[i]) - e.y).abs() <= 0.5 + tol, "y {i}");
            let dz = f64::from(out.z_half_mm[i]) * 0.5 - e.z;
            assert!(
                (-tol..0.5 + tol).contains(&dz),
                "z {i}: {} vs {}",
                out.z_half_mm[i],
                e.z
            );
        }
        assert_eq!(valid, expected_valid);
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: TransformArgs,
    }

    fn parse(args: &[OsString]) -> TransformArgs {
        use clap::Parser;
        let argv = std::iter::once(OsString::from("transform")).chain(args.iter().cloned());
        Cli::try_parse_from(argv)
            .unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"))
            .args
    }

    #[test]
    fn new_has_the_options_defaults() {
        let args = TransformArgs::new(3, "x", PathBuf::from("c.toml"));
        let given = [
            "--camera",
            "3",
            "--instance",
            "x",
            "--calibration",
            "c.toml",
        ];
        assert_eq!(parse(&given.map(OsString::from)), args);
    }

    #[test]
    fn the_command_line_parses_back_into_the_same_options() {
        use std::os::unix::ffi::OsStringExt;
        // A path that is not UTF-8, and one clap would take for an option.
        for calibration in [
            PathBuf::from(OsString::from_vec(b"/tmp/cam\xff era.toml".to_vec())),
            PathBuf::from("-calibration.toml"),
        ] {
            let args = TransformArgs {
                camera: 254,
                calibration,
                min_depth_mm: 301,
                max_depth_mm: 6543,
                instance: "run_2".into(),
            };
            assert_eq!(parse(&args.to_args()), args);
        }
    }
}
