//! The `filter` stage: keep the points of objects on the field.
//!
//! A point survives when it lies inside the [`CropBox`] (default the
//! paper's 5000 × 3600 mm rectangle centred on the field) and above the
//! floor (default z > 5 mm), optionally below a maximum height, and is not
//! an outlier: a flying pixel or an isolated point ([`outliers`], on unless
//! `--no-outlier-filter`).
//!
//! What it is not: no clustering or recognition; clients do that.

use std::ffi::OsString;

use pcs_frame::channel::Shm;
use pcs_frame::command_line::CommandLine;
use pcs_frame::stage::{Handled, serve};
use pcs_frame::{FieldCloud, Stage, service};
use pcs_geometry::CropBox;
use pcs_metrics::now_ns;

pub mod background;
pub mod outliers;

pub use background::{Background, BackgroundError, BackgroundLearner};
pub use outliers::{OutlierRule, drop_outliers};

/// What the stage keeps of each organized cloud, with its scratch space.
#[derive(Debug)]
pub struct Filter {
    crop: CropBox,
    outliers: Option<OutlierRule>,
    background: Option<Background>,
    /// Per kept point, its pixel: the first `kept`.
    pixels: Vec<u32>,
    kept: usize,
}

impl Filter {
    pub fn new(crop: CropBox, outliers: Option<OutlierRule>) -> Filter {
        Filter {
            crop,
            outliers,
            background: None,
            pixels: Vec::new(),
            kept: 0,
        }
    }

    /// The same filter, also dropping what `background` says is the empty
    /// field's.
    pub fn with_background(self, background: Background) -> Filter {
        Filter {
            background: Some(background),
            ..self
        }
    }

    /// Copies the points of the organized cloud `input` (pixel `i` is
    /// point `i` of a `width`-wide image) that the crop, the outlier rule
    /// and the background keep to `output`, in order; returns how many.
    ///
    /// # Panics
    /// With a background, if `input` has more points than it has pixels.
    pub fn apply(&mut self, input: &FieldCloud, width: usize, output: &mut FieldCloud) -> usize {
        if self.outliers.is_none() && self.background.is_none() {
            self.kept = 0;
            return crop(input, &self.crop, output);
        }
        // Grown once: clearing 217,088 entries a frame would cost more
        // than the rule itself.
        if self.pixels.len() < input.len() {
            self.pixels.resize(input.len(), 0);
        }
        self.kept = crop_into(input, &self.crop, output, Some(&mut self.pixels));
        if let Some(rule) = self.outliers {
            self.kept = drop_outliers(input, width, &mut self.pixels, output, rule);
        }
        if let Some(background) = &self.background {
            self.kept = background.drop_background(&mut self.pixels, output);
        }
        self.kept
    }

    /// With the outlier rule or a background on: the pixel of each point
    /// the last [`Filter::apply`] kept.
    pub fn kept_pixels(&self) -> &[u32] {
        &self.pixels[..self.kept]
    }
}

/// Keeps, in place and in order, the points of `cloud` for which
/// `keep(pixel, [x_mm, y_mm, z_half_mm])` holds (point `k`'s pixel is
/// `pixels[k]`); returns how many, their pixels first in `pixels`.
pub(crate) fn retain(
    cloud: &mut FieldCloud,
    pixels: &mut [u32],
    mut keep: impl FnMut(usize, [i16; 3]) -> bool,
) -> usize {
    let n = cloud.len();
    let mut kept = 0;
    for k in 0..n {
        let point = [cloud.x_mm[k], cloud.y_mm[k], cloud.z_half_mm[k]];
        if keep(pixels[k] as usize, point) {
            cloud.x_mm[kept] = cloud.x_mm[k];
            cloud.y_mm[kept] = cloud.y_mm[k];
            cloud.z_half_mm[kept] = cloud.z_half_mm[k];
            cloud.rgb555[kept] = cloud.rgb555[k];
            pixels[kept] = pixels[k];
            kept += 1;
        }
    }
    cloud.len = kept as u32;
    kept
}

/// Copies the points of `input` inside `crop` to `output`, in order;
/// returns how many. Missing points (pixels without a reading) are never
/// kept.
pub fn crop(input: &FieldCloud, crop: &CropBox, output: &mut FieldCloud) -> usize {
    crop_into(input, crop, output, None)
}

/// [`crop`], and the index in `input` of each kept point into `pixels`
/// (at least `input.len()` long) when given.
fn crop_into(
    input: &FieldCloud,
    crop: &CropBox,
    output: &mut FieldCloud,
    pixels: Option<&mut [u32]>,
) -> usize {
    let n = input.len();
    // Whole millimetres: x ≥ x_min ⟺ x ≥ ⌈x_min⌉, x ≤ x_max ⟺ x ≤ ⌊x_max⌋,
    // so the integer bounds keep exactly what the box contains. Heights are
    // ⌈2z⌉ half millimetres: ⌈2z⌉ > ⌊2·floor⌋ ⟺ z > floor and
    // ⌈2z⌉ ≤ ⌊2·top⌋ ⟺ z ≤ top when 2·floor and 2·top are whole.
    // Clamped above i16::MIN, so missing points never pass, and below
    // i16::MAX for heights, so a saturated one does not either; a validated
    // box is inside these bounds anyway.
    let lower = |v: f32| v.ceil().clamp(-32767.0, 32767.0) as i16;
    let upper = |v: f32| v.floor().clamp(-32767.0, 32767.0) as i16;
    let (x0, x1) = (lower(crop.x_min_mm), upper(crop.x_max_mm));
    let (y0, y1) = (lower(crop.y_min_mm), upper(crop.y_max_mm));
    let floor = upper(2.0 * crop.floor_mm);
    let top = upper(2.0 * crop.z_max_mm()).min(i16::MAX - 1);
    let k = crop_kernel(
        (&input.x_mm[..n], &input.y_mm[..n], &input.z_half_mm[..n]),
        &input.rgb555[..n],
        [x0, x1, y0, y1, floor, top],
        (
            &mut output.x_mm[..],
            &mut output.y_mm[..],
            &mut output.z_half_mm[..],
        ),
        &mut output.rgb555[..],
        pixels,
    );
    output.len = k as u32;
    k
}

/// Most points are floor or off the field: build a keep-mask per block with
/// straight-line compares over zipped slices (no bounds checks, so it
/// vectorises), then copy only the kept points. Compiled for AVX2 and
/// SSE4.1 too, picked at run time.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn crop_kernel(
    (xs, ys, zs): (&[i16], &[i16], &[i16]),
    colour: &[u16],
    [x0, x1, y0, y1, floor, top]: [i16; 6],
    (xo, yo, zo): (&mut [i16], &mut [i16], &mut [i16]),
    colour_out: &mut [u16],
    mut pixels: Option<&mut [u32]>,
) -> usize {
    let mut k = 0;
    let blocks = xs
        .chunks(MASK_BLOCK)
        .zip(ys.chunks(MASK_BLOCK))
        .zip(zs.chunks(MASK_BLOCK));
    for (b, ((bx, by), bz)) in blocks.enumerate() {
        // Compares into bytes (vectorised), then eight bytes of 0/1 to eight
        // bits by one multiply each: every product term lands on its own
        // bit, so the top byte holds them in order.
        let mut keep = [0u8; MASK_BLOCK];
        for (k, ((&x, &y), &z)) in keep.iter_mut().zip(bx.iter().zip(by).zip(bz)) {
            // Same rule as CropBox::contains, on 16-bit lanes.
            *k = u8::from((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z > floor) & (z <= top));
        }
        let mut mask = 0u64;
        for (j, bytes) in keep.chunks_exact(8).enumerate() {
            let bytes = u64::from_le_bytes(bytes.try_into().expect("eight bytes"));
            mask |= (bytes.wrapping_mul(0x0102_0408_1020_4080) >> 56) << (8 * j);
        }
        let start = b * MASK_BLOCK;
        while mask != 0 {
            let i = start + mask.trailing_zeros() as usize;
            xo[k] = xs[i];
            yo[k] = ys[i];
            zo[k] = zs[i];
            colour_out[k] = colour[i];
            if let Some(p) = pixels.as_deref_mut() {
                p[k] = i as u32;
            }
            k += 1;
            mask &= mask - 1;
        }
    }
    k
}

/// Points per keep-mask (bits of a u64).
const MASK_BLOCK: usize = 64;

/// The crop box as command-line options (the filter stage's, and `pcs up`'s
/// for all its cameras).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct CropArgs {
    /// Length of the kept box along x (goal to goal), centred (mm).
    #[arg(long, default_value_t = CropBox::DEFAULT_LENGTH_MM)]
    pub crop_length_mm: f32,
    /// Width of the kept box along y, centred (mm).
    #[arg(long, default_value_t = CropBox::DEFAULT_WIDTH_MM)]
    pub crop_width_mm: f32,
    /// Points at or below this height are floor and dropped (mm).
    #[arg(long, default_value_t = CropBox::DEFAULT_FLOOR_MM)]
    pub floor_mm: f32,
    /// Points above this height are dropped (mm); no limit when absent.
    #[arg(long)]
    pub max_height_mm: Option<f32>,
}

impl Default for CropArgs {
    /// The options' defaults: the paper's box ([`CropBox::default`]).
    fn default() -> Self {
        CropArgs {
            crop_length_mm: 5000.0,
            crop_width_mm: 3600.0,
            floor_mm: 5.0,
            max_height_mm: None,
        }
    }
}

impl CropArgs {
    /// The validated box; the error names the option at fault.
    pub fn crop_box(&self) -> anyhow::Result<CropBox> {
        let b = CropBox::centred(
            self.crop_length_mm,
            self.crop_width_mm,
            self.floor_mm,
            self.max_height_mm,
        );
        b.validate().map_err(|e| {
            let option = match e.key {
                "x_min_mm" | "x_max_mm" => "--crop-length-mm",
                "y_min_mm" | "y_max_mm" => "--crop-width-mm",
                "floor_mm" => "--floor-mm",
                _ => "--max-height-mm",
            };
            anyhow::anyhow!("{option}: {e}")
        })?;
        Ok(b)
    }
}

/// The outlier rule as command-line options (the filter stage's, and
/// `pcs up`'s for all its cameras).
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct OutlierArgs {
    /// Keep flying pixels and isolated points (the outlier rule off).
    #[arg(long)]
    pub no_outlier_filter: bool,
    /// A point is kept when a neighbouring pixel's point is this close (mm).
    #[arg(long, default_value_t = OutlierRule::default().radius_mm)]
    pub outlier_radius_mm: u16,
    /// ...and at least this many of its eight neighbours are (1–8).
    #[arg(long, default_value_t = OutlierRule::default().min_neighbours,
          value_parser = clap::value_parser!(u8).range(1..=8))]
    pub outlier_min_neighbours: u8,
}

impl Default for OutlierArgs {
    fn default() -> OutlierArgs {
        let rule = OutlierRule::default();
        OutlierArgs {
            no_outlier_filter: false,
            outlier_radius_mm: rule.radius_mm,
            outlier_min_neighbours: rule.min_neighbours,
        }
    }
}

impl OutlierArgs {
    /// The rule, or none when off.
    pub fn rule(&self) -> Option<OutlierRule> {
        (!self.no_outlier_filter).then_some(OutlierRule {
            radius_mm: self.outlier_radius_mm,
            min_neighbours: self.outlier_min_neighbours,
        })
    }

    /// The options written out (after a subcommand).
    pub fn write(&self, line: &mut CommandLine) {
        let OutlierArgs {
            no_outlier_filter,
            outlier_radius_mm,
            outlier_min_neighbours,
        } = self;
        line.flag("--no-outlier-filter", *no_outlier_filter)
            .option("--outlier-radius-mm", outlier_radius_mm.to_string())
            .option(
                "--outlier-min-neighbours",
                outlier_min_neighbours.to_string(),
            );
    }
}

/// Options of the filter stage.
#[derive(Debug, PartialEq, clap::Args)]
pub struct FilterArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    #[command(flatten)]
    pub crop: CropArgs,
    #[command(flatten)]
    pub outliers: OutlierArgs,
    /// The camera's background (made by `pcs background`): points it sees
    /// as the empty field's are dropped.
    #[arg(long, value_name = "FILE")]
    pub background: Option<std::path::PathBuf>,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
}

impl FilterArgs {
    /// Camera `camera` of `instance` with the default crop box.
    pub fn new(camera: u16, instance: &str) -> FilterArgs {
        FilterArgs {
            camera,
            crop: CropArgs::default(),
            outliers: OutlierArgs::default(),
            background: None,
            instance: instance.to_owned(),
        }
    }

    /// The command line (after the subcommand) that parses back into these
    /// options, every option written out.
    pub fn to_args(&self) -> Vec<OsString> {
        let FilterArgs {
            camera,
            crop:
                CropArgs {
                    crop_length_mm,
                    crop_width_mm,
                    floor_mm,
                    max_height_mm,
                },
            outliers,
            background,
            instance,
        } = self;
        let mut line = CommandLine::new();
        line.option("--camera", camera.to_string())
            .option("--crop-length-mm", crop_length_mm.to_string())
            .option("--crop-width-mm", crop_width_mm.to_string())
            .option("--floor-mm", floor_mm.to_string())
            .optional("--max-height-mm", max_height_mm.map(|h| h.to_string()));
        outliers.write(&mut line);
        line.optional("--background", background.as_ref())
            .option("--instance", instance);
        line.into_args()
    }
}

/// Reads a background file; the error names it.
pub fn load_background(path: &std::path::Path) -> anyhow::Result<Background> {
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow::anyhow!("--background {}: cannot read: {e}", path.display()))?;
    Background::from_bytes(&bytes)
        .map_err(|e| anyhow::anyhow!("--background {}: {e}", path.display()))
}

/// Runs the stage until SIGINT/SIGTERM.
pub fn run(args: &FilterArgs) -> anyhow::Result<()> {
    let mut filter = Filter::new(args.crop.crop_box()?, args.outliers.rule());
    let background = args
        .background
        .as_deref()
        .map(load_background)
        .transpose()?;
    let image = background.as_ref().map(|b| (b.width, b.height));
    if let Some(b) = background {
        filter = filter.with_background(b);
    }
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
            // Transform's clouds are organized: a point per pixel.
            let width = usize::from(cloud.header.width);
            if width == 0 || cloud.header.pixels() != cloud.len() {
                anyhow::bail!(
                    "camera {}: frame {} is not organized ({} points for {}×{} pixels)",
                    args.camera,
                    cloud.header.seq,
                    cloud.len(),
                    cloud.header.width,
                    cloud.header.height
                );
            }
            if let Some((w, h)) = image
                && (w, h) != (cloud.header.width, cloud.header.height)
            {
                anyhow::bail!(
                    "camera {}: frames are {}×{} but the background is {w}×{h}: learned for another camera",
                    args.camera,
                    cloud.header.width,
                    cloud.header.height
                );
            }
            let points = filter.apply(cloud, width, out);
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

    #[derive(clap::Parser)]
    struct Options {
        #[command(flatten)]
        crop: CropArgs,
    }

    #[test]
    fn the_options_default_to_the_papers_box_and_errors_name_the_option() {
        use clap::Parser;
        let parse = |args: &[&str]| {
            Options::try_parse_from(std::iter::once("filter").chain(args.iter().copied()))
                .unwrap()
                .crop
                .crop_box()
        };
        assert_eq!(parse(&[]).unwrap(), CropBox::default());
        for (args, option) in [
            (&["--crop-length-mm=-5"][..], "--crop-length-mm: "),
            (&["--crop-width-mm", "70000"][..], "--crop-width-mm: "),
            (
                &["--floor-mm", "100", "--max-height-mm", "50"][..],
                "--max-height-mm: ",
            ),
            (&["--floor-mm", "inf"][..], "--floor-mm: "),
        ] {
            let e = parse(args).unwrap_err().to_string();
            assert!(e.starts_with(option), "{args:?}: {e}");
        }
    }

    #[test]
    fn crop_keeps_exactly_what_the_box_contains() {
        let mut input = FieldCloud::boxed_zeroed();
        let samples = [
            (0.0, 0.0, 100.0),
            (0.0, 0.0, 5.0),
            (0.0, 0.0, 5.5),
            (2500.0, -1800.0, 10.0),
            (2501.0, 0.0, 10.0),
            (0.0, 1801.0, 10.0),
            (-100.0, 200.0, 2000.0),
            (0.0, 0.0, 1500.0),
            (0.0, 0.0, 1500.5),
            (f32::NAN, f32::NAN, f32::NAN),
        ];
        for (i, &(x, y, z)) in samples.iter().enumerate() {
            let m = FieldCloud::MISSING;
            let (x, y, z) = if z.is_nan() {
                (m, m, m)
            } else {
                (x as i16, y as i16, (2.0 * z) as i16)
            };
            input.x_mm[i] = x;
            input.y_mm[i] = y;
            input.z_half_mm[i] = z;
            input.rgb555[i] = i as u16;
        }
        input.len = samples.len() as u32;
        let b = CropBox::centred(5000.0, 3600.0, 5.0, Some(1500.0));
        let mut out = FieldCloud::boxed_zeroed();
        let kept = crop(&input, &b, &mut out);
        let expected: Vec<u8> = samples
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                let ([x, y, z], _) = input.point(*i);
                b.contains(x, y, z)
            })
            .map(|(i, _)| i as u8)
            .collect();
        assert_eq!(expected, vec![0, 2, 3, 7]);
        assert_eq!(kept, expected.len());
        let got: Vec<u8> = (0..kept).map(|i| out.rgb555[i] as u8).collect();
        assert_eq!(got, expected);
    }

    #[test]
    fn crop_agrees_with_the_rule_across_mask_blocks() {
        let mut input = FieldCloud::boxed_zeroed();
        let n = 10_007; // not a multiple of the block
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 8000) as f32 - 4000.0
        };
        for i in 0..n {
            let m = FieldCloud::MISSING;
            input.x_mm[i] = if i % 3 == 0 { m } else { next() as i16 };
            input.y_mm[i] = if i % 3 == 0 { m } else { (next() * 0.6) as i16 };
            // Heights around the floor, every half millimetre.
            input.z_half_mm[i] = if i % 3 == 0 {
                m
            } else {
                (next() * 0.01) as i16
            };
            input.rgb555[i] = i as u16;
        }
        input.len = n as u32;
        let b = CropBox::default();
        let mut out = FieldCloud::boxed_zeroed();
        let kept = crop(&input, &b, &mut out);
        let expected: Vec<usize> = (0..n)
            .filter(|&i| {
                let ([x, y, z], _) = input.point(i);
                b.contains(x, y, z)
            })
            .collect();
        assert!(kept > 100 && kept < n / 2, "kept {kept}");
        assert_eq!(kept, expected.len());
        for (k, &i) in expected.iter().enumerate() {
            assert_eq!(out.point(k), input.point(i), "kept point {k} is input {i}");
        }
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: FilterArgs,
    }

    fn parse(args: &[OsString]) -> FilterArgs {
        use clap::Parser;
        let argv = std::iter::once(OsString::from("filter")).chain(args.iter().cloned());
        Cli::try_parse_from(argv)
            .unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"))
            .args
    }

    #[test]
    fn new_has_the_options_defaults() {
        let args = FilterArgs::new(7, "x");
        assert_eq!(
            parse(&[
                "--camera".into(),
                "7".into(),
                "--instance".into(),
                "x".into()
            ]),
            args
        );
        assert_eq!(args.crop.crop_box().unwrap(), CropBox::default());
    }

    #[test]
    fn the_command_line_parses_back_into_the_same_options() {
        let mut args = FilterArgs::new(12, "-odd");
        args.crop = CropArgs {
            crop_length_mm: 4321.5,
            crop_width_mm: 0.1,
            floor_mm: -2.5,
            max_height_mm: Some(1234.25),
        };
        args.outliers = OutlierArgs {
            no_outlier_filter: true,
            outlier_radius_mm: 35,
            outlier_min_neighbours: 3,
        };
        args.background = Some("cal/camera 12.pcsbg".into());
        assert_eq!(parse(&args.to_args()), args);
        // Without a height limit too.
        args.crop.max_height_mm = None;
        assert_eq!(parse(&args.to_args()), args);
        let defaults = FilterArgs::new(1, "default");
        assert_eq!(parse(&defaults.to_args()), defaults);
    }
}
