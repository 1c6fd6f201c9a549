//! The `filter` stage: keep the points of objects on the field.
//!
//! A point survives when it lies inside the [`CropBox`] (default the
//! paper's 5000 × 3600 mm rectangle centred on the field) and above the
//! floor (default z > 5 mm), optionally below a maximum height.
//!
//! What it is not: no clustering or recognition; clients do that.

use pcs_frame::channel::Shm;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::time::now_ns;
use pcs_frame::{CropBox, FieldCloud, Stage, service};

/// Copies the points of `input` inside `crop` to `output`, in order;
/// returns how many.
pub fn crop(input: &FieldCloud, crop: &CropBox, output: &mut FieldCloud) -> usize {
    let n = input.len();
    let (x0, x1, y0, y1) = (crop.x_min_mm, crop.x_max_mm, crop.y_min_mm, crop.y_max_mm);
    let (floor, top) = (crop.floor_mm, crop.z_max_mm());
    let mut k = 0;
    for i in 0..n {
        let (x, y, z) = (input.x_mm[i], input.y_mm[i], input.z_mm[i]);
        // Branch-free compaction, same rule as CropBox::contains.
        output.x_mm[k] = x;
        output.y_mm[k] = y;
        output.z_mm[k] = z;
        output.colour[k] = input.colour[i];
        let keep = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z > floor) & (z <= top);
        k += usize::from(keep);
    }
    output.len = k as u32;
    k
}

/// Options of the filter stage.
#[derive(Debug, clap::Args)]
pub struct FilterArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    /// Length of the kept box along x (goal to goal), centred (mm).
    #[arg(long, default_value_t = 5000.0)]
    pub crop_length_mm: f32,
    /// Width of the kept box along y, centred (mm).
    #[arg(long, default_value_t = 3600.0)]
    pub crop_width_mm: f32,
    /// Points at or below this height are floor and dropped (mm).
    #[arg(long, default_value_t = 5.0)]
    pub floor_mm: f32,
    /// Points above this height are dropped (mm); no limit when absent.
    #[arg(long)]
    pub max_height_mm: Option<f32>,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
}

impl FilterArgs {
    pub fn crop_box(&self) -> anyhow::Result<CropBox> {
        let b = CropBox::centred(
            self.crop_length_mm,
            self.crop_width_mm,
            self.floor_mm,
            self.max_height_mm,
        );
        b.validate().map_err(|m| {
            anyhow::anyhow!("--crop-length-mm/--crop-width-mm/--floor-mm/--max-height-mm: {m}")
        })?;
        Ok(b)
    }
}

/// Runs the stage until SIGINT/SIGTERM.
pub fn run(args: &FilterArgs) -> anyhow::Result<()> {
    let crop_box = args.crop_box()?;
    let shm = Shm::open(&args.instance, &format!("filter-{}", args.camera))?;
    let input_name = service::input_of(Stage::Filter, args.camera).expect("filter has an input");
    let output_name = service::output_of(Stage::Filter, args.camera).expect("filter has an output");
    let mut input = shm.receiver::<FieldCloud>(&input_name)?;
    let mut output = shm.sender::<FieldCloud>(&output_name)?;
    serve(
        &shm,
        args.camera,
        Stage::Filter,
        &mut input,
        |cloud: &FieldCloud, received_ns| -> anyhow::Result<Handled> {
            let mut times = cloud.header.times;
            times.filtered.received_ns = received_ns;
            let mut loan = output.loan()?;
            let out = loan.frame_mut();
            out.header = cloud.header;
            let points = crop(cloud, &crop_box, out);
            times.filtered.done_ns = now_ns();
            out.header.times = times;
            loan.send()?;
            Ok(Handled {
                times,
                points: points as u64,
                warning: None,
            })
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use pcs_frame::Rgb8;

    #[test]
    fn crop_keeps_exactly_what_the_box_contains() {
        let mut input = FieldCloud::boxed_zeroed();
        let samples = [
            (0.0, 0.0, 100.0),
            (0.0, 0.0, 5.0),
            (0.0, 0.0, 5.5),
            (2500.0, -1800.0, 10.0),
            (2500.5, 0.0, 10.0),
            (0.0, 1800.5, 10.0),
            (-100.0, 200.0, 2000.0),
        ];
        for (i, (x, y, z)) in samples.iter().enumerate() {
            input.x_mm[i] = *x;
            input.y_mm[i] = *y;
            input.z_mm[i] = *z;
            input.colour[i] = Rgb8::new(i as u8, 0, 0);
        }
        input.len = samples.len() as u32;
        let b = CropBox::centred(5000.0, 3600.0, 5.0, Some(1500.0));
        let mut out = FieldCloud::boxed_zeroed();
        let kept = crop(&input, &b, &mut out);
        let expected: Vec<u8> = samples
            .iter()
            .enumerate()
            .filter(|(_, (x, y, z))| b.contains(*x, *y, *z))
            .map(|(i, _)| i as u8)
            .collect();
        assert_eq!(expected, vec![0, 2, 3]);
        assert_eq!(kept, expected.len());
        let got: Vec<u8> = (0..kept).map(|i| out.colour[i].r).collect();
        assert_eq!(got, expected);
    }
}
