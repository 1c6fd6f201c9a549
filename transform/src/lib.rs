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
//! What it is not: it drops only pixels without a usable reading; cropping
//! to the field is the filter's job.

use std::path::PathBuf;

use nalgebra::Vector3;
use pcs_frame::channel::Shm;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::time::now_ns;
use pcs_frame::{
    CalibrationFile, CameraPose, DepthFrame, DepthRange, FieldCloud, Intrinsics, Rgb8, Stage,
    service,
};

/// Per-pixel field-frame directions of one calibrated camera.
pub struct Deprojector {
    width: u32,
    height: u32,
    dx: Vec<f32>,
    dy: Vec<f32>,
    dz: Vec<f32>,
    origin_mm: [f32; 3],
    range: DepthRange,
}

impl Deprojector {
    pub fn new(intrinsics: &Intrinsics, pose: &CameraPose, range: DepthRange) -> Deprojector {
        let n = intrinsics.pixels();
        let (mut dx, mut dy, mut dz) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        let rotation = pose.rotation();
        for v in 0..intrinsics.height {
            for u in 0..intrinsics.width {
                let ray = Vector3::new(
                    (f64::from(u) - intrinsics.cx) / intrinsics.fx,
                    (f64::from(v) - intrinsics.cy) / intrinsics.fy,
                    1.0,
                );
                let d = rotation * ray;
                dx.push(d.x as f32);
                dy.push(d.y as f32);
                dz.push(d.z as f32);
            }
        }
        let t = pose.field_from_camera.translation.vector;
        Deprojector {
            width: intrinsics.width,
            height: intrinsics.height,
            dx,
            dy,
            dz,
            origin_mm: [t.x as f32, t.y as f32, t.z as f32],
            range,
        }
    }

    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Writes the valid pixels of `depth_mm` as field points into `out`,
    /// in pixel order; returns how many. `depth_mm` and `colour` hold
    /// exactly `width × height` pixels.
    pub fn deproject(&self, depth_mm: &[u16], colour: &[Rgb8], out: &mut FieldCloud) -> usize {
        let n = self.dx.len().min(depth_mm.len()).min(colour.len());
        let [tx, ty, tz] = self.origin_mm;
        let (min, max) = (self.range.min_mm, self.range.max_mm);
        let mut k = 0;
        for i in 0..n {
            let raw = depth_mm[i];
            let z = f32::from(raw);
            // Branch-free compaction: always write, advance only when valid.
            // (Plain multiply-add: `mul_add` is a libm call on baseline x86-64.)
            out.x_mm[k] = z * self.dx[i] + tx;
            out.y_mm[k] = z * self.dy[i] + ty;
            out.z_mm[k] = z * self.dz[i] + tz;
            out.colour[k] = colour[i];
            k += usize::from(raw >= min && raw <= max);
        }
        out.len = k as u32;
        k
    }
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
        let zf = f64::from(z);
        let camera = Point3::new(
            (f64::from(u) - intr.cx) * zf / intr.fx,
            (f64::from(v) - intr.cy) * zf / intr.fy,
            zf,
        );
        let expected = pose.field_from_camera * camera;
        let (p, c) = out.point(0);
        for k in 0..3 {
            assert!(
                (f64::from(p[k]) - expected[k]).abs() < 0.01,
                "{p:?} vs {expected}"
            );
        }
        assert_eq!(c, Rgb8::new(1, 2, 3));
    }
}
