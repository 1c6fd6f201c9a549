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
//! Its output is organized (one point per pixel, in pixel order); pixels
//! without a reading or outside the depth range become NaN points, which
//! the filter always drops. What it is not: cropping to the field and
//! compacting the cloud are the filter's job.

use std::path::PathBuf;

use nalgebra::Vector3;
use pcs_frame::channel::Shm;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::time::now_ns;
use pcs_frame::{
    CalibrationFile, CameraPose, DepthFrame, DepthRange, FieldCloud, Intrinsics, Rgb8, Stage,
    service,
};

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
    /// reading become NaN points, which no crop box contains, so they never
    /// leave the filter. Returns how many points are valid.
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
        let [tx, ty, tz] = self.origin_mm;
        let (min, max) = (self.range.min_mm, self.range.max_mm);
        let rows = depth_mm[..n]
            .chunks(w)
            .zip(out.x_mm[..n].chunks_mut(w))
            .zip(out.y_mm[..n].chunks_mut(w))
            .zip(out.z_mm[..n].chunks_mut(w))
            .zip(&self.row_mm);
        let mut valid = 0usize;
        for ((((depth, xs), ys), zs), row) in rows {
            valid += deproject_row(
                depth,
                &self.column_mm,
                row,
                [tx, ty, tz],
                (min, max),
                (xs, ys, zs),
            );
        }
        out.colour[..n].copy_from_slice(&colour[..n]);
        out.len = n as u32;
        valid
    }
}

/// One image row: `p = z · (column(u) + row) + origin`, missing where the
/// reading is missing or out of range; returns the valid count.
///
/// Compiled for AVX2 and SSE4.1 as well as the baseline, the best picked at
/// run time (the same binary runs on an old field PC), with results
/// identical in every version (no fused multiply-add).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn deproject_row(
    depth: &[u16],
    column_mm: &[Vec<f32>; 3],
    row_mm: &[f32; 3],
    origin_mm: [f32; 3],
    (min, max): (u16, u16),
    (xs, ys, zs): (&mut [i16], &mut [i16], &mut [f32]),
) -> usize {
    let [cx, cy, cz] = column_mm;
    let [rx, ry, rz] = *row_mm;
    let [tx, ty, tz] = origin_mm;
    let mut valid = 0usize;
    // Zipped slices of one length: no bounds checks, so it vectorises.
    let columns = cx.iter().zip(cy).zip(cz);
    let outs = xs.iter_mut().zip(ys.iter_mut()).zip(zs.iter_mut());
    for ((&raw, ((&cx, &cy), &cz)), ((x, y), z_out)) in depth.iter().zip(columns).zip(outs) {
        let ok = raw >= min && raw <= max;
        valid += usize::from(ok);
        let z = f32::from(raw);
        // Plain multiply-add: `mul_add` is a libm call on baseline x86-64.
        let (fx, fy) = (z * (cx + rx) + tx, z * (cy + ry) + ty);
        *x = if ok {
            round_mm(fx)
        } else {
            FieldCloud::MISSING_MM
        };
        *y = if ok {
            round_mm(fy)
        } else {
            FieldCloud::MISSING_MM
        };
        *z_out = if ok { z * (cz + rz) + tz } else { f32::NAN };
    }
    valid
}

/// Nearest millimetre (ties to even), saturating at ±32767 mm. Adding
/// 1.5·2²³ leaves the rounded integer in the low mantissa bits, which a bit
/// cast reads: plain float and integer adds that vectorise, where a
/// saturating `as i16` does not.
#[inline(always)]
fn round_mm(v: f32) -> i16 {
    const MAGIC: f32 = 12_582_912.0;
    ((v.clamp(-32767.0, 32767.0) + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32) as i16
}

/// Options of the transform stage.
#[derive(Debug, clap::Args)]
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
            assert!(out.z_mm[i].is_nan(), "pixel {i} has no reading");
            assert_eq!(
                (out.x_mm[i], out.y_mm[i]),
                (FieldCloud::MISSING_MM, FieldCloud::MISSING_MM)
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
        // x and y to the nearest millimetre, z exact to f32.
        for (k, tolerance) in [(0, 0.5), (1, 0.5), (2, 0.01)] {
            assert!(
                (f64::from(p[k]) - expected[k]).abs() <= tolerance,
                "{p:?} vs {expected}"
            );
        }
        assert_eq!(c, Rgb8::new(1, 2, 3));
    }
}
