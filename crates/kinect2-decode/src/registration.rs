//! Registration of the colour image to the depth pixels: libfreenect2's
//! `Registration::apply(rgb, depth, undistorted, registered)` (with its
//! default occlusion filter), the same numbers, in Rust.
//!
//! What it does, per depth pixel of the undistorted 512 × 424 image: look
//! up the (distorted) depth pixel the IR camera's lens put there, which
//! gives the undistorted depth; map the pixel into the colour camera with
//! the device's polynomial (the colour row depends only on the pixel, the
//! column also on the depth, through the parallax `shift_m / z`); and take
//! that colour pixel unless a nearer depth pixel maps within 2 columns and
//! 1 row of it (1 % depth tolerance): then the colour belongs to the
//! occluding surface and the pixel gets none.
//!
//! The per-pixel maps (distortion, colour x and row) are computed once in
//! [`Registration::new`], in f32 with libfreenect2's operation order, so
//! every mapped colour pixel is the one libfreenect2 takes, and every
//! output pixel is bit-identical to libfreenect2's (`tests/registration.rs`,
//! on fixtures libfreenect2 made).
//!
//! Cost per frame: a division and a truncation per pixel (the colour
//! column, vectorised, the truncation done in f32), the occlusion test
//! (an exact f64 product instead of libfreenect2's division, done for
//! every pixel so that no branch depends on the data), the occlusion
//! filter's minimum over 15 colour pixels per pixel, and the BGR
//! conversion of each pixel (the row's Y and upsampled chroma packed one
//! `u32` a column over the columns the rows reach, once for the two
//! colour rows that share a plane row at half scale, then a loop that
//! gathers a sample with one load and converts it, vectorised, from a
//! packed row a power of two long, so without bounds checks; a pixel
//! whose colour is dropped is converted too and masked to 0, so that no
//! loop compacts). Where libfreenect2 keeps a filter map of the whole
//! colour image (8 MB cleared and scattered into every frame), this goes
//! colour row by colour row (the row of a depth pixel does not depend on
//! its depth): the window of a row reaches only its neighbours, so a few
//! rows, in L1, suffice. Each row's depths are scattered into a row of
//! nearest depth two rows ahead, its 5-column minimums computed one row
//! ahead (vectorised, over the row's span of columns; a row later than the
//! scatter, so that its wide loads never wait on narrow stores still in
//! flight), and a pixel's window is then the minimum of 3 values, one per
//! row (a vectorised gather). The depth image is undistorted 16 depth
//! rows at a time, just ahead of the colour rows whose pixels lie in them,
//! so that the rows' gathers from it find it in L2 (the whole 868 kB image
//! first, beside the depth image and the maps it reads, was mostly out of
//! the 1 MB L2 again when the rows read it: perf put the misses there).
//! Measured (callgrind, `examples/colour_profile`,
//! synthetic depth, the test JPEG at half size): 16.7 M instructions a
//! frame (18.7 M before the packing once per plane row and the fused
//! gather and conversion; 28.9 M for the version before that), of which
//! 3.2 M are the colour samples' packing, gathering and conversion (5.2 M
//! before), 4.0 M the rows' depths, colour columns and scatter, 2.7 M the
//! 5-column minimums and 2.2 M the occlusion test; best of 100 frames
//! (load 1–3 on 2 cores, the two binaries alternated, 8 runs each):
//! 1.32–1.64 ms beside 1.50–2.20 ms before, and with `EVICT_MB=32` (caches
//! as cold as in `pcs bench`) 1.48–1.67 ms beside 1.57–1.73 ms. With the
//! undistortion in blocks (the same 16.7 M instructions; 16 alternated
//! runs each): with `EVICT_MB=32` 1.27–1.65 ms beside 1.33–1.58 ms, lower
//! in 14 of 16 pairs (about 5 %), and with warm caches no change
//! (1.21–1.41 ms beside 1.23–1.40 ms, one pair of 1.9 ms left out). Where the
//! time went before the blocks (perf, cold caches): about a fifth each the undistortion
//! with the colours' scatter (its gather of the depth image misses), the
//! depths gathered in colour row order from the undistorted image
//! (misses) with the scatter of nearest depth, and the 5-column minimums;
//! a seventh the samples' packing and conversion, a tenth the occlusion
//! test, a thirteenth the colour columns. Tried
//! and not kept: AVX-512 copies of the loops (no measurable gain),
//! undistorting just before each row needs it (slower), a branch-free
//! clamped undistortion loop (no gain), reading the depth image in
//! colour row order through a by-row map of distorted pixels and writing
//! the undistorted depth from there, so that no separate gather remains
//! (slower: 1.55–1.91 ms beside 1.39–1.52, the scattered writes cost
//! more than the sequential pass), loads a colour row ahead of the
//! depths' gather, as a prefetch (no measurable gain, cold or warm), the
//! distortion map as `i16` offsets from each pixel (more instructions, no
//! gain), writing 0 only to the pixels without colour instead of
//! clearing the output first (no gain: the scattered writes miss), and
//! lowering each pixel's 5 columns of the window rows directly instead
//! of the 5-column minimums (a third slower: each store waits on the
//! one before it, the windows of neighbouring pixels overlapping).
//!
//! Camera parameters that map depth pixels to the colour image's outer 2
//! columns (never a real Kinect v2's: its colour camera sees wider) take
//! libfreenect2's whole-image way instead, whose window wraps from row to
//! row there.
//!
//! What it is not: no point cloud (pcs deprojects the undistorted depth
//! itself), no `bigdepth` or colour-to-depth map output.

use std::sync::Mutex;

use crate::colour::{COLOUR_HEIGHT, COLOUR_PIXELS, COLOUR_WIDTH, ColourImage, Samples};
use crate::{HEIGHT, PIXELS, WIDTH};

/// The IR (depth) camera's intrinsics, libfreenect2's
/// `Freenect2Device::IrCameraParams` (pixels; distortion as in OpenCV).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrCameraParams {
    /// Focal length x (pixels).
    pub fx: f32,
    /// Focal length y (pixels).
    pub fy: f32,
    /// Principal point x (pixels).
    pub cx: f32,
    /// Principal point y (pixels).
    pub cy: f32,
    /// Radial distortion, 1st order.
    pub k1: f32,
    /// Radial distortion, 2nd order.
    pub k2: f32,
    /// Radial distortion, 3rd order.
    pub k3: f32,
    /// Tangential distortion.
    pub p1: f32,
    /// Tangential distortion.
    pub p2: f32,
}

/// The colour camera's intrinsics and the depth-to-colour mapping,
/// libfreenect2's `Freenect2Device::ColorCameraParams`: `mx_xIyJ` and
/// `my_xIyJ` are the coefficients of xᴵyᴶ in the two cubic polynomials of
/// the (scaled) depth pixel that give the colour pixel; `shift_m /
/// shift_d` the parallax terms. Not a matrix transform.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(missing_docs)]
pub struct ColourCameraParams {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub shift_d: f32,
    pub shift_m: f32,
    pub mx_x3y0: f32,
    pub mx_x0y3: f32,
    pub mx_x2y1: f32,
    pub mx_x1y2: f32,
    pub mx_x2y0: f32,
    pub mx_x0y2: f32,
    pub mx_x1y1: f32,
    pub mx_x1y0: f32,
    pub mx_x0y1: f32,
    pub mx_x0y0: f32,
    pub my_x3y0: f32,
    pub my_x0y3: f32,
    pub my_x2y1: f32,
    pub my_x1y2: f32,
    pub my_x2y0: f32,
    pub my_x0y2: f32,
    pub my_x1y1: f32,
    pub my_x1y0: f32,
    pub my_x0y1: f32,
    pub my_x0y0: f32,
}

/// A buffer of the wrong size, naming it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RegistrationError {
    /// A depth-sized buffer that is not 512 × 424.
    #[error("{buffer}: {len} pixels, need {need} (512 × 424)")]
    BufferSize {
        buffer: &'static str,
        len: usize,
        need: usize,
    },
}

/// The SDK's fixed scale of depth pixel offsets in the polynomials.
const DEPTH_Q: f32 = 0.01;
/// The SDK's fixed scale of the polynomials' colour output.
const COLOUR_Q: f32 = 0.002199;
/// Half the occlusion filter's window: ±2 colour columns, ±1 row.
const FILTER_HALF_WIDTH: usize = 2;
const FILTER_HALF_HEIGHT: usize = 1;
/// Depth noise the occlusion filter allows (relative).
const FILTER_TOLERANCE: f32 = 0.01;
/// Margin of the filter map around the colour image, in pixels of the
/// linear index: the window reaches a row and 2 columns past either end.
const FILTER_MARGIN: usize = COLOUR_WIDTH * FILTER_HALF_HEIGHT + FILTER_HALF_WIDTH;

/// Columns of the row path's ring: the image's, and past them (never in
/// a kept pixel's window) [`NO_COLUMN`]; a power of two, so that a masked
/// column needs no bounds check.
const RING_COLUMNS: usize = 2048;
/// The row path's colour column of a pixel without one: its depth goes
/// to a ring column no window of a kept pixel reads.
const NO_COLUMN: u32 = COLOUR_WIDTH as u32 + 8;
/// The span (lowest and highest colour column) of a row without any.
const NO_SPAN: (u32, u32) = (u32::MAX, 0);

/// The maps of one camera pair, for registering its frames.
#[derive(Debug)]
pub struct Registration {
    /// Per undistorted pixel, the distorted depth pixel it reads, or -1.
    distort: Vec<i32>,
    /// Per pixel, the colour x before the parallax term (`rx` of the SDK's
    /// formula, in colour focal lengths).
    colour_x: Vec<f32>,
    /// Per pixel, the colour row (rounded).
    colour_row: Vec<i32>,
    /// The pixels that can have colour (a distorted pixel to read, a
    /// colour row inside the image), by colour row: those of row r are
    /// `by_row[row_start[r]..row_start[r + 1]]`.
    by_row: Vec<u32>,
    row_start: Vec<u32>,
    /// Per colour row, how many depth pixels (from the first) are
    /// undistorted before its depths are gathered: one past the last
    /// pixel of the row or of any row before it.
    undistorted_through: Vec<u32>,
    /// `colour_x` of the pixels of `by_row`, in its order.
    by_row_colour_x: Vec<f32>,
    shift_m: f32,
    colour_fx: f32,
    colour_cx: f32,
    /// Reused between frames; a concurrent call allocates its own.
    scratch: Mutex<Scratch>,
}

#[derive(Debug, Default)]
struct Scratch {
    /// Per pixel of 3 colour rows (row q in slot q % 3, each as long as
    /// the longest row; in `by_row` order), its colour column, or
    /// [`NO_COLUMN`] for no colour pixel.
    colour_column: Vec<u32>,
    /// Per pixel of the same 3 rows, its depth.
    z: Vec<f32>,
    /// The nearest depth mapped to each colour pixel of 2 colour rows
    /// (RING_COLUMNS each; row q in slot q % 2), as the pixels of row q
    /// are scattered in; INFINITY where none maps.
    nearest_z: Vec<f32>,
    /// The minimum of `nearest_z` over each 5-column window of 3 colour
    /// rows (RING_COLUMNS each; row q in slot q % 3), over the span of
    /// the columns rows q − 1 to q + 1 map to.
    row_window_z: Vec<f32>,
    /// Of one colour row's pixels, the column to sample, whether the
    /// colour is kept (a mask) and the colour.
    sample_column: Vec<u32>,
    keep_mask: Vec<u32>,
    row_bgrx: Vec<[u8; 4]>,
    samples: Samples,
    /// The general path's: per depth pixel, the colour pixel's linear
    /// index, or -1.
    colour_index: Vec<i32>,
    /// The general path's nearest depth around each colour pixel, with
    /// [`FILTER_MARGIN`] on either side.
    filter_z: Vec<f32>,
}

/// Truncation toward zero as x86's `cvttss2si` does it, which is what
/// libfreenect2's `(int)` casts compile to: out of range and NaN give
/// `i32::MIN` (Rust's `as` would saturate, and give 0 for NaN).
fn truncate_i32(v: f32) -> i32 {
    if !(-2_147_483_648.0..2_147_483_648.0).contains(&v) {
        i32::MIN
    } else {
        v as i32
    }
}

impl Registration {
    /// The maps for the camera pair (≈ 2 ms, once per device).
    pub fn new(ir: &IrCameraParams, colour: &ColourCameraParams) -> Self {
        let mut distort = vec![-1i32; PIXELS];
        let mut colour_x = vec![0f32; PIXELS];
        let mut colour_row = vec![0i32; PIXELS];
        for y in 0..HEIGHT {
            for x in 0..WIDTH {
                let i = y * WIDTH + x;
                let (mx, my) = distort_point(ir, x as f32, y as f32);
                let ix = truncate_i32(mx + 0.5);
                let iy = truncate_i32(my + 0.5);
                if (0..WIDTH as i32).contains(&ix) && (0..HEIGHT as i32).contains(&iy) {
                    distort[i] = iy * WIDTH as i32 + ix;
                }
                let (rx, ry) = depth_to_colour(ir, colour, x as f32, y as f32);
                colour_x[i] = rx;
                colour_row[i] = truncate_i32(ry + 0.5);
            }
        }
        // Counting sort of the pixels that can have colour by colour row.
        let in_image =
            |i: usize| distort[i] >= 0 && (0..COLOUR_HEIGHT as i32).contains(&colour_row[i]);
        let mut row_start = vec![0u32; COLOUR_HEIGHT + 1];
        for i in (0..PIXELS).filter(|&i| in_image(i)) {
            row_start[colour_row[i] as usize + 1] += 1;
        }
        for r in 0..COLOUR_HEIGHT {
            row_start[r + 1] += row_start[r];
        }
        let mut next = row_start.clone();
        let mut by_row = vec![0u32; row_start[COLOUR_HEIGHT] as usize];
        for i in (0..PIXELS).filter(|&i| in_image(i)) {
            let r = colour_row[i] as usize;
            by_row[next[r] as usize] = i as u32;
            next[r] += 1;
        }
        let by_row_colour_x = by_row.iter().map(|&i| colour_x[i as usize]).collect();
        let mut through = 0;
        let undistorted_through = (0..COLOUR_HEIGHT)
            .map(|r| {
                let pixels = &by_row[row_start[r] as usize..row_start[r + 1] as usize];
                through = pixels.iter().map(|&i| i + 1).fold(through, u32::max);
                through
            })
            .collect();
        Self {
            undistorted_through,
            distort,
            colour_x,
            colour_row,
            by_row,
            row_start,
            by_row_colour_x,
            shift_m: colour.shift_m,
            colour_fx: colour.fx,
            colour_cx: colour.cx,
            scratch: Mutex::new(Scratch::default()),
        }
    }

    /// Registers one frame: `depth_mm` is the depth decoder's 512 × 424
    /// output (libfreenect2's orientation, mm, 0 for none);
    /// `undistorted_mm` gets the depth at the undistorted pixels (0 where
    /// the lens maps outside the image or there is no reading), and
    /// `registered_bgrx` the colour of each (B, G, R, 255), 0 where the
    /// colour camera does not see it or sees a nearer surface there.
    pub fn apply(
        &self,
        colour: &ColourImage,
        depth_mm: &[f32],
        undistorted_mm: &mut [f32],
        registered_bgrx: &mut [[u8; 4]],
    ) -> Result<(), RegistrationError> {
        for (buffer, len) in [
            ("depth", depth_mm.len()),
            ("undistorted depth", undistorted_mm.len()),
            ("registered colour", registered_bgrx.len()),
        ] {
            if len != PIXELS {
                return Err(RegistrationError::BufferSize {
                    buffer,
                    len,
                    need: PIXELS,
                });
            }
        }
        let mut own = None;
        let mut guard = self.scratch.try_lock();
        let scratch = match guard.as_deref_mut() {
            Ok(s) => s,
            Err(_) => own.insert(Scratch::default()),
        };
        registered_bgrx.fill([0; 4]);
        let mut depths = Depths::Undistorting {
            distort: &self.distort,
            depth_mm,
            undistorted_mm,
            done: 0,
        };
        let by_rows = self.by_rows_from(colour, &mut depths, registered_bgrx, scratch);
        let undistorted_mm = depths.through(PIXELS);
        if !by_rows {
            self.general(colour, undistorted_mm, registered_bgrx, scratch);
        }
        Ok(())
    }

    /// The colour column of pixel `i` at depth `z`: libfreenect2's
    /// arithmetic, before any range check.
    #[inline]
    fn colour_column(&self, i: usize, z: f32) -> i32 {
        self.column_of(self.colour_x[i], z)
    }

    /// The colour column of a pixel whose colour x (before parallax) is
    /// `colour_x`, at depth `z`.
    #[inline]
    fn column_of(&self, colour_x: f32, z: f32) -> i32 {
        let rx = (colour_x + self.shift_m / z) * self.colour_fx + (self.colour_cx + 0.5);
        truncate_i32(rx)
    }

    /// [`Registration::by_rows_from`] an image undistorted beforehand
    /// (the tests' way in).
    #[cfg(test)]
    fn by_rows(
        &self,
        colour: &ColourImage,
        undistorted_mm: &[f32],
        registered_bgrx: &mut [[u8; 4]],
        s: &mut Scratch,
    ) -> bool {
        let mut depths = Depths::Undistorted(undistorted_mm);
        self.by_rows_from(colour, &mut depths, registered_bgrx, s)
    }

    /// The fast path, colour row by colour row: the occlusion filter's
    /// window of a pixel in row r spans rows r − 1 to r + 1, so when the
    /// pixels of rows up to r + 1 are in, row r is final; a few rows of
    /// depths, columns and nearest depth stay in L1 instead of 8 MB for
    /// the whole image. Gives up (false, with all colour it wrote cleared
    /// again) when a pixel maps within 2 columns of the colour image's
    /// sides or past them, where libfreenect2's window wraps into the
    /// neighbouring rows (not with a real Kinect v2: the colour camera sees
    /// wider than the depth camera). The depths are undistorted as the
    /// rows reach them.
    fn by_rows_from(
        &self,
        colour: &ColourImage,
        depths: &mut Depths,
        registered_bgrx: &mut [[u8; 4]],
        s: &mut Scratch,
    ) -> bool {
        let range = |r: usize| self.row_start[r] as usize..self.row_start[r + 1] as usize;
        let longest = (0..COLOUR_HEIGHT)
            .map(|r| range(r).len())
            .max()
            .unwrap_or(0);
        // Per row, in slot r % 3 (rows r to r + 2 are in), in `by_row`
        // order: depths, colour columns, and the span of the columns.
        s.z.clear();
        s.z.resize(3 * longest, 0.0);
        s.colour_column.clear();
        s.colour_column.resize(3 * longest, NO_COLUMN);
        let mut spans = [NO_SPAN; 3];
        for per_pixel in [&mut s.sample_column, &mut s.keep_mask] {
            per_pixel.resize(longest, 0);
        }
        s.row_bgrx.resize(longest, [0; 4]);
        s.samples.new_image();
        // Row by row, 2 rows ahead: row r + 2's colour columns are
        // computed and its pixels scattered into `nearest_z` (the slot row
        // r had), row r + 1's 5-column minimums computed from its slot
        // (scattered a row earlier, so that the wide loads never meet the
        // narrow stores still in flight), then each pixel of row r reads
        // 3 values, one per row of its window.
        for (buffer, rows) in [(&mut s.nearest_z, 2), (&mut s.row_window_z, 3)] {
            buffer.clear();
            buffer.resize(rows * RING_COLUMNS, f32::INFINITY);
        }
        let (nearest_even, nearest_odd) = s.nearest_z.split_at_mut(RING_COLUMNS);
        let nearest: [&mut [f32; RING_COLUMNS]; 2] =
            [nearest_even, nearest_odd].map(|slot| slot.try_into().expect("RING_COLUMNS columns"));
        let [window_0, window_1, window_2] = s
            .row_window_z
            .get_disjoint_mut([
                0..RING_COLUMNS,
                RING_COLUMNS..2 * RING_COLUMNS,
                2 * RING_COLUMNS..3 * RING_COLUMNS,
            ])
            .expect("3 disjoint rows");
        let window: [&mut [f32; RING_COLUMNS]; 3] = [window_0, window_1, window_2]
            .map(|slot| slot.try_into().expect("RING_COLUMNS columns"));
        // Row q's depths and colour columns into its slot, its pixels into
        // `nearest`; whether one maps at the colour image's sides.
        let mut prepare = |q: usize,
                           spans: &mut [(u32, u32); 3],
                           nearest: &mut [f32; RING_COLUMNS],
                           z: &mut [f32],
                           columns: &mut [u32]| {
            spans[q % 3] = NO_SPAN;
            if q >= COLOUR_HEIGHT {
                return false;
            }
            let undistorted_mm = depths.through(self.undistorted_through[q] as usize);
            let pixels = range(q);
            let slot = (q % 3) * longest..(q % 3) * longest + pixels.len();
            let z = &mut z[slot.clone()];
            for (z, &i) in z.iter_mut().zip(&self.by_row[pixels.clone()]) {
                *z = undistorted_mm[i as usize];
            }
            let columns = &mut columns[slot];
            let (at_side, lowest, highest) = colour_columns(
                &self.by_row_colour_x[pixels],
                z,
                columns,
                [self.shift_m, self.colour_fx, self.colour_cx + 0.5],
                q,
            );
            scatter_nearest(nearest, columns, z);
            spans[q % 3] = (lowest, highest);
            at_side
        };
        let (z, columns) = (&mut s.z, &mut s.colour_column);
        if prepare(0, &mut spans, nearest[0], z, columns)
            | prepare(1, &mut spans, nearest[1], z, columns)
        {
            return false;
        }
        let union = |spans: &[(u32, u32)]| {
            let lowest = spans.iter().map(|s| s.0).min().unwrap_or(u32::MAX);
            (lowest, spans.iter().map(|s| s.1).max().unwrap_or(0))
        };
        // Row 0's minimums, for rows 0 and 1 (row −1's are all INFINITY).
        let first = union(&spans[..2]);
        if first.0 <= first.1 {
            window_row(nearest[0], window[0], first);
        }
        for r in 0..COLOUR_HEIGHT {
            if prepare(
                r + 2,
                &mut spans,
                nearest[r % 2],
                &mut s.z,
                &mut s.colour_column,
            ) {
                // Rows before r have their colour written, and the
                // general path writes only the colour it keeps: clear it.
                registered_bgrx.fill([0; 4]);
                return false;
            }
            // Row r + 1's minimums, for rows r to r + 2 (outside their
            // span no pixel reads them, and `nearest` holds nothing).
            let reach = union(&spans);
            if reach.0 <= reach.1 {
                window_row(nearest[(r + 1) % 2], window[(r + 1) % 3], reach);
            }
            let span = spans[r % 3];
            if span.0 > span.1 {
                // No pixel of the row has a colour column.
                continue;
            }
            let pixels = range(r);
            let n = pixels.len();
            let slot = (r % 3) * longest..(r % 3) * longest + n;
            let [above, this, below] = [r + 2, r, r + 1].map(|q| &*window[q % 3]);
            keep_pixels(
                &s.colour_column[slot.clone()],
                &s.z[slot],
                [above, this, below],
                span.0,
                &mut s.sample_column[..n],
                &mut s.keep_mask[..n],
            );
            colour.row(r).bgrx_columns_within(
                &s.sample_column[..n],
                span,
                &mut s.samples,
                &mut s.row_bgrx[..n],
            );
            let colours = s.row_bgrx[..n].iter().zip(&s.keep_mask[..n]);
            for (&i, (&bgrx, &mask)) in self.by_row[pixels].iter().zip(colours) {
                registered_bgrx[i as usize] = (u32::from_ne_bytes(bgrx) & mask).to_ne_bytes();
            }
        }
        true
    }

    /// libfreenect2's own way, for any camera parameters: a filter map of
    /// the whole colour image, indexed linearly as it does.
    fn general(
        &self,
        colour: &ColourImage,
        undistorted_mm: &[f32],
        registered_bgrx: &mut [[u8; 4]],
        s: &mut Scratch,
    ) {
        s.colour_index.resize(PIXELS, -1);
        s.filter_z
            .resize(COLOUR_PIXELS + 2 * FILTER_MARGIN, f32::INFINITY);
        s.filter_z.fill(f32::INFINITY);
        for (i, &z) in undistorted_mm.iter().enumerate() {
            s.colour_index[i] = -1;
            if self.distort[i] < 0 || z <= 0.0 {
                continue;
            }
            let c = i64::from(self.colour_column(i, z))
                + i64::from(self.colour_row[i]) * COLOUR_WIDTH as i64;
            if !(0..COLOUR_PIXELS as i64).contains(&c) {
                continue;
            }
            s.colour_index[i] = c as i32;
            // The window is in the linear index: ±2 around c in rows c−1920,
            // c and c+1920 (at a row's end it wraps). In the padded map it
            // starts at c − FILTER_MARGIN + FILTER_MARGIN.
            for r in 0..=2 * FILTER_HALF_HEIGHT {
                let start = c as usize + r * COLOUR_WIDTH;
                min_into(&mut s.filter_z[start..start + 2 * FILTER_HALF_WIDTH + 1], z);
            }
        }
        for ((out, &c), &z) in registered_bgrx
            .iter_mut()
            .zip(&s.colour_index)
            .zip(undistorted_mm)
        {
            if c >= 0 {
                let c = c as usize;
                let min_z = s.filter_z[FILTER_MARGIN + c];
                if keeps_colour(z, min_z) {
                    *out = colour.bgrx(c % COLOUR_WIDTH, c / COLOUR_WIDTH);
                }
            }
        }
    }
}

/// The undistorted depth image the row path reads: whole, or undistorted
/// a block of depth rows at a time just ahead of the colour rows that
/// read it, so that its depths are gathered while still in cache.
enum Depths<'a> {
    /// The tests' way in, with the image undistorted beforehand.
    #[cfg(test)]
    Undistorted(&'a [f32]),
    Undistorting {
        distort: &'a [i32],
        depth_mm: &'a [f32],
        undistorted_mm: &'a mut [f32],
        /// The pixels before this one are undistorted.
        done: usize,
    },
}

/// Depth pixels undistorted at a time (16 rows: they and the depth image's
/// rows they read stay in L2 until the colour rows have gathered them;
/// 4 or 48 rows measured no different).
const UNDISTORT_BLOCK: usize = 16 * WIDTH;

impl Depths<'_> {
    /// The undistorted depth image, of which at least the first `pixels`
    /// pixels are final.
    fn through(&mut self, pixels: usize) -> &[f32] {
        match self {
            #[cfg(test)]
            Depths::Undistorted(undistorted_mm) => undistorted_mm,
            Depths::Undistorting {
                distort,
                depth_mm,
                undistorted_mm,
                done,
            } => {
                if pixels > *done {
                    let until = (*done + UNDISTORT_BLOCK).max(pixels).min(PIXELS);
                    let block = *done..until;
                    for (u, &d) in undistorted_mm[block.clone()]
                        .iter_mut()
                        .zip(&distort[block])
                    {
                        // -1 (no pixel) is out of range as usize.
                        *u = depth_mm.get(d as usize).copied().unwrap_or(0.0);
                    }
                    *done = until;
                }
                undistorted_mm
            }
        }
    }
}

/// The colour columns of the pixels of colour row `r` (`colour_x` and
/// depth `z` each, [`NO_COLUMN`] for none), as [`Registration::column_of`]
/// computes them (`shift_m`, `fx`, `cx + 0.5` in `camera`); whether one
/// maps within 2 columns of the image's sides (in the image's linear
/// index), and the lowest and highest column (lowest > highest for
/// none). Without branches, so that the compiler vectorises it.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn colour_columns(
    colour_x: &[f32],
    z: &[f32],
    out: &mut [u32],
    camera: [f32; 3],
    r: usize,
) -> (bool, u32, u32) {
    let [shift_m, fx, cx_half] = camera;
    // The linear index column + r · 1920 is in the image for these
    // columns (i32: the image has 2 073 600 pixels).
    let in_image = -((r * COLOUR_WIDTH) as i32)..(COLOUR_PIXELS - r * COLOUR_WIDTH) as i32;
    // In f32 (exact: these are integers below 2²⁴), so that it
    // vectorises: the truncated column (`truncate_i32` of it is the
    // same integer where it is in either range, and in neither where it
    // is out of i32's range or NaN).
    let in_image = in_image.start as f32..in_image.end as f32;
    let inside = FILTER_HALF_WIDTH as f32..(COLOUR_WIDTH - FILTER_HALF_WIDTH) as f32;
    let mut at_side = false;
    let (mut lowest, mut highest) = (u32::MAX, 0);
    for ((&colour_x, &z), column_out) in colour_x.iter().zip(z).zip(out) {
        let column = ((colour_x + shift_m / z) * fx + cx_half).trunc();
        let inside = inside.contains(&column);
        at_side |= (z > 0.0) & !inside & in_image.contains(&column);
        let has_column = (z > 0.0) & inside;
        // An integer 0..2²² plus 1.5 · 2²³ has it in its low mantissa bits.
        let column = (column + F32_INTEGER_BIAS).to_bits() - F32_INTEGER_BIAS.to_bits();
        *column_out = if has_column { column } else { NO_COLUMN };
        lowest = lowest.min(if has_column { column } else { u32::MAX });
        highest = highest.max(if has_column { column } else { 0 });
    }
    (at_side, lowest, highest)
}

/// 1.5 · 2²³: an integer 0..2²² added to it is exact, and the sum's bits
/// are this one's plus the integer.
const F32_INTEGER_BIAS: f32 = 12_582_912.0;

/// Scatters the depths `z` of a colour row's pixels into `nearest` at
/// their `columns`, keeping the nearest at each ([`NO_COLUMN`] goes past
/// every window).
fn scatter_nearest(nearest: &mut [f32; RING_COLUMNS], columns: &[u32], z: &[f32]) {
    for (&column, &z) in columns.iter().zip(z) {
        let v = &mut nearest[column as usize % RING_COLUMNS];
        *v = if z < *v { z } else { *v };
    }
}

/// The minimum of each 5-column window of one row's `nearest` into
/// `window`, for the columns of `span` (inclusive, 2..1918: the windows
/// stay inside the row); then clears `nearest` there for the row after
/// next (outside `span` nothing but [`NO_COLUMN`] is ever written).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn window_row(
    nearest: &mut [f32; RING_COLUMNS],
    window: &mut [f32; RING_COLUMNS],
    span: (u32, u32),
) {
    let min = |a: f32, b: f32| if a < b { a } else { b };
    let (lowest, highest) = (span.0 as usize, span.1 as usize);
    let n = highest + 1 - lowest;
    let start = lowest - FILTER_HALF_WIDTH;
    let out = &mut window[lowest..lowest + n];
    let [a, b, c, d, e] = [0, 1, 2, 3, 4].map(|k| &nearest[start + k..start + k + n]);
    for i in 0..n {
        out[i] = min(min(min(a[i], b[i]), min(c[i], d[i])), e[i]);
    }
    nearest[lowest..lowest + n].fill(f32::INFINITY);
}

/// Which pixels of one colour row keep their colour: those with a column
/// whose window (`window`: the 3 rows' 5-column minimums) holds no depth
/// nearer by more than 1 %. Per pixel, the column to sample
/// (`dropped_column` for none: a pixel whose colour is dropped is still
/// sampled, so that nothing depends on which are kept) and a mask of its colour (all ones if it
/// keeps it, else 0), without a branch: the compiler vectorises it.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn keep_pixels(
    columns: &[u32],
    z: &[f32],
    window: [&[f32; RING_COLUMNS]; 3],
    dropped_column: u32,
    sample_column: &mut [u32],
    keep_mask: &mut [u32],
) {
    let min = |a: f32, b: f32| if a < b { a } else { b };
    let [above, this, below] = window;
    let outputs = sample_column.iter_mut().zip(keep_mask);
    for ((&column, &z), (sample, mask)) in columns.iter().zip(z).zip(outputs) {
        let c = column as usize % RING_COLUMNS;
        let min_z = min(min(above[c], this[c]), below[c]);
        let keep = (column != NO_COLUMN) & keeps_colour(z, min_z);
        *sample = if keep { column } else { dropped_column };
        *mask = if keep { u32::MAX } else { 0 };
    }
}

/// The occlusion filter's test: the pixel at depth `z` keeps its colour
/// unless a pixel nearer by more than 1 % maps next to it. A NaN ratio
/// (`z` and `min_z` both infinite) keeps it, as libfreenect2's `>` test.
///
/// Without a division: libfreenect2's f32 `(z − min_z) / z ≤ 0.01` holds
/// exactly when the exact quotient is at most [`TOLERANCE_ROUNDING_UP`],
/// the largest value that rounds to 0.01f32 (a tie rounds to it: its
/// mantissa is even), and `z ·` that is exact in f64 (24 + 25 bits). Also
/// without branches: whether a pixel is its window's nearest is data.
#[inline(always)]
fn keeps_colour(z: f32, min_z: f32) -> bool {
    let nearer_by = z - min_z;
    (f64::from(nearer_by) <= f64::from(z) * TOLERANCE_ROUNDING_UP) | nearer_by.is_nan()
}

/// 0.01f32 plus half its unit in the last place (2⁻³⁰): quotients up to
/// it round to 0.01f32 or below.
const TOLERANCE_ROUNDING_UP: f64 = FILTER_TOLERANCE as f64 + 1.0 / (1u64 << 31) as f64;

/// Lowers each of the 5 values of `window` to `z` where `z` is smaller
/// (never NaN here: such pixels have no colour pixel).
#[inline(always)]
fn min_into(window: &mut [f32], z: f32) {
    if let Some(w) = window.first_chunk_mut::<{ 2 * FILTER_HALF_WIDTH + 1 }>() {
        for v in w {
            *v = if z < *v { z } else { *v };
        }
    }
}

/// The distorted position of undistorted depth pixel (x, y): the lens
/// model (radial k1–k3, tangential p1, p2), f32 in libfreenect2's order.
fn distort_point(ir: &IrCameraParams, x: f32, y: f32) -> (f32, f32) {
    let dx = (x - ir.cx) / ir.fx;
    let dy = (y - ir.cy) / ir.fy;
    let dx2 = dx * dx;
    let dy2 = dy * dy;
    let r2 = dx2 + dy2;
    let dxdy2 = 2.0 * dx * dy;
    let kr = 1.0 + ((ir.k3 * r2 + ir.k2) * r2 + ir.k1) * r2;
    let mx = ir.fx * (dx * kr + ir.p2 * (r2 + 2.0 * dx2) + ir.p1 * dxdy2) + ir.cx;
    let my = ir.fy * (dy * kr + ir.p1 * (r2 + 2.0 * dy2) + ir.p2 * dxdy2) + ir.cy;
    (mx, my)
}

/// The SDK's depth-to-colour polynomials at depth pixel (x, y): the colour
/// x before parallax (in colour focal lengths) and the colour row, f32 in
/// libfreenect2's order.
fn depth_to_colour(ir: &IrCameraParams, c: &ColourCameraParams, x: f32, y: f32) -> (f32, f32) {
    let mx = (x - ir.cx) * DEPTH_Q;
    let my = (y - ir.cy) * DEPTH_Q;
    let poly = |x3y0: f32,
                x0y3: f32,
                x2y1: f32,
                x1y2: f32,
                x2y0: f32,
                x0y2: f32,
                x1y1: f32,
                x1y0: f32,
                x0y1: f32,
                x0y0: f32| {
        mx * mx * mx * x3y0
            + my * my * my * x0y3
            + mx * mx * my * x2y1
            + my * my * mx * x1y2
            + mx * mx * x2y0
            + my * my * x0y2
            + mx * my * x1y1
            + mx * x1y0
            + my * x0y1
            + x0y0
    };
    let wx = poly(
        c.mx_x3y0, c.mx_x0y3, c.mx_x2y1, c.mx_x1y2, c.mx_x2y0, c.mx_x0y2, c.mx_x1y1, c.mx_x1y0,
        c.mx_x0y1, c.mx_x0y0,
    );
    let wy = poly(
        c.my_x3y0, c.my_x0y3, c.my_x2y1, c.my_x1y2, c.my_x2y0, c.my_x0y2, c.my_x1y1, c.my_x1y0,
        c.my_x0y1, c.my_x0y0,
    );
    let rx = wx / (c.fx * COLOUR_Q) - c.shift_m / c.shift_d;
    let ry = wy / COLOUR_Q + c.cy;
    (rx, ry)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{synthetic_camera_params, synthetic_colour_bgrx, synthetic_depth_mm};

    #[test]
    fn wrong_buffer_sizes_are_errors_naming_the_buffer() {
        let (ir, colour) = synthetic_camera_params(1);
        let registration = Registration::new(&ir, &colour);
        let image = ColourImage::default();
        let depth = vec![1000.0; PIXELS];
        let mut undistorted = vec![0.0; PIXELS];
        let mut registered = vec![[0u8; 4]; PIXELS];
        let message = registration
            .apply(&image, &depth[1..], &mut undistorted, &mut registered)
            .unwrap_err()
            .to_string();
        assert_eq!(
            message,
            format!("depth: {} pixels, need {PIXELS} (512 × 424)", PIXELS - 1)
        );
        let message = registration
            .apply(&image, &depth, &mut undistorted, &mut registered[..10])
            .unwrap_err()
            .to_string();
        assert_eq!(
            message,
            format!("registered colour: 10 pixels, need {PIXELS} (512 × 424)")
        );
    }

    #[test]
    fn colour_comes_from_the_mapped_pixel_and_occluded_pixels_get_none() {
        let (ir, colour) = synthetic_camera_params(2);
        let registration = Registration::new(&ir, &colour);
        let image = ColourImage::from_bgrx(synthetic_colour_bgrx(2)).unwrap();
        let depth = synthetic_depth_mm(2);
        let mut undistorted = vec![0.0; PIXELS];
        let mut registered = vec![[0u8; 4]; PIXELS];
        registration
            .apply(&image, &depth, &mut undistorted, &mut registered)
            .unwrap();
        let coloured = registered.iter().filter(|p| p[3] == 255).count();
        let with_depth = undistorted.iter().filter(|&&z| z > 0.0).count();
        // The colour camera sees the middle 80 % or so of the depth rows.
        assert!(
            coloured > with_depth / 2 && coloured < with_depth,
            "{coloured} of {with_depth}"
        );
        // Just right of the near box (x 150..230, 0.6 m) the wall (≈3 m) is
        // hidden from the colour camera, which sits to the side: a strip of
        // pixels with depth and without colour.
        let row = 200 * WIDTH;
        let hidden = (150..260)
            .filter(|&x| undistorted[row + x] > 2000.0 && registered[row + x] == [0; 4])
            .count();
        assert!(hidden >= 10, "{hidden} hidden wall pixels beside the box");
        // Undistortion moves pixels by at most a few (small distortion here).
        let centre = 212 * WIDTH + 256;
        assert!((undistorted[centre] - depth[centre]).abs() < 1e-3 || depth[centre] == 0.0);
    }
}

#[cfg(test)]
mod tolerance_tests {
    use super::*;

    /// libfreenect2's test, with its division.
    fn keeps_colour_dividing(z: f32, min_z: f32) -> bool {
        let ratio = (z - min_z) / z;
        ratio <= FILTER_TOLERANCE || ratio.is_nan()
    }

    /// The division-free test agrees with the division everywhere near
    /// the 1 % threshold (every f32 `min_z` within 300 ulps of it, for
    /// depths across the sensor's range) and at the special values.
    #[test]
    fn the_tolerance_test_without_division_agrees_with_the_division() {
        let (mut kept, mut dropped) = (0, 0);
        for z in (1..=8000).map(|mm| mm as f32 * 1.000_123) {
            let threshold = z * (1.0 - FILTER_TOLERANCE);
            for step in -300i32..=300 {
                let min_z = f32::from_bits(threshold.to_bits().wrapping_add_signed(step));
                let want = keeps_colour_dividing(z, min_z);
                assert_eq!(keeps_colour(z, min_z), want, "z {z}, min_z {min_z}");
                if want { kept += 1 } else { dropped += 1 }
            }
            assert!(keeps_colour(z, z) && !keeps_colour(z, z / 2.0));
        }
        // Both sides of the threshold were tested.
        assert!(
            kept > 100_000 && dropped > 100_000,
            "{kept} kept, {dropped} dropped"
        );
        assert!(keeps_colour(f32::INFINITY, f32::INFINITY));
        assert_eq!(
            keeps_colour(f32::INFINITY, 1000.0),
            keeps_colour_dividing(f32::INFINITY, 1000.0)
        );
    }
}

#[cfg(test)]
mod path_tests {
    use super::*;
    use crate::ColourScale;
    use crate::synthetic::{synthetic_camera_params, synthetic_colour_bgrx, synthetic_depth_mm};

    /// `depth_mm` undistorted through the distortion map directly (0 where
    /// a pixel maps outside the image), the rows' and the general path's
    /// common input.
    fn undistorted_by_map(registration: &Registration, depth_mm: &[f32]) -> Vec<f32> {
        registration
            .distort
            .iter()
            .map(|&d| if d < 0 { 0.0 } else { depth_mm[d as usize] })
            .collect()
    }

    /// The row-by-row path takes a real camera's frames and gives what the
    /// general path (libfreenect2's whole-image filter map) gives.
    #[test]
    fn the_row_path_matches_the_general_path() {
        for seed in [4, 5] {
            let (ir, params) = synthetic_camera_params(seed);
            let registration = Registration::new(&ir, &params);
            let image = ColourImage::from_bgrx(synthetic_colour_bgrx(seed)).unwrap();
            let undistorted = undistorted_by_map(&registration, &synthetic_depth_mm(seed));
            let mut rows = vec![[0u8; 4]; PIXELS];
            let mut general = vec![[0u8; 4]; PIXELS];
            let mut scratch = Scratch::default();
            assert!(registration.by_rows(&image, &undistorted, &mut rows, &mut scratch));
            registration.general(&image, &undistorted, &mut general, &mut scratch);
            assert!(rows == general, "seed {seed}");
            assert!(rows.iter().filter(|p| p[3] == 255).count() > PIXELS / 2);
        }
    }

    /// The same with a decoded JPEG's planes (at half scale two colour
    /// rows share a plane row, packed once), at every scale, and for a
    /// second frame decoded into the same planes.
    #[test]
    fn the_row_path_matches_the_general_path_on_decoded_planes() {
        let jpeg = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/colour-scene.jpg"
        ))
        .expect("fixture");
        let (ir, params) = synthetic_camera_params(4);
        let registration = Registration::new(&ir, &params);
        let undistorted = undistorted_by_map(&registration, &synthetic_depth_mm(4));
        let mut scratch = Scratch::default();
        for scale in [ColourScale::Full, ColourScale::Half, ColourScale::Quarter] {
            let mut decoder = crate::ColourDecoder::with_scale(scale);
            let mut previous = None;
            for frame in 0..2 {
                let image = decoder.decode(&jpeg).expect("decodes");
                let mut rows = vec![[0u8; 4]; PIXELS];
                let mut general = vec![[0u8; 4]; PIXELS];
                assert!(registration.by_rows(image, &undistorted, &mut rows, &mut scratch));
                registration.general(image, &undistorted, &mut general, &mut scratch);
                assert!(rows == general, "{scale:?}, frame {frame}");
                assert!(rows.iter().filter(|p| p[3] == 255).count() > PIXELS / 2);
                if let Some(previous) = previous.replace(rows.clone()) {
                    assert!(previous == rows, "{scale:?}: the same JPEG twice");
                }
            }
        }
    }

    /// Depth in small patches of a few layers (near patches in front of
    /// far ones, some without depth), so that occluders map at every
    /// offset of the window's edges: the row path gives what the general
    /// path gives, including where the nearer pixel that decides is
    /// exactly 2 columns or 1 row away (inside the window) and where the
    /// nearest one is 3 columns away (outside it).
    #[test]
    fn the_row_path_matches_the_general_path_at_the_windows_edges() {
        let (ir, params) = synthetic_camera_params(3);
        let registration = Registration::new(&ir, &params);
        let image = ColourImage::from_bgrx(synthetic_colour_bgrx(3)).unwrap();
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut random = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut at_column_edge, mut at_row_edge, mut just_outside) = (0, 0, 0);
        for frame in 0..4 {
            let patch = 2 + frame;
            let layers: Vec<f32> = (0..(WIDTH / patch + 1) * (HEIGHT / patch + 1))
                .map(|_| match random() % 8 {
                    0 => 0.0,
                    layer => 500.0 + 400.0 * layer as f32 + (random() % 64) as f32,
                })
                .collect();
            let undistorted: Vec<f32> = (0..PIXELS)
                .map(|i| {
                    let z = layers[(i / WIDTH / patch) * (WIDTH / patch + 1) + i % WIDTH / patch];
                    if registration.distort[i] < 0 { 0.0 } else { z }
                })
                .collect();
            let mut rows = vec![[0u8; 4]; PIXELS];
            let mut general = vec![[0u8; 4]; PIXELS];
            let mut scratch = Scratch::default();
            assert!(registration.by_rows(&image, &undistorted, &mut rows, &mut scratch));
            registration.general(&image, &undistorted, &mut general, &mut scratch);
            assert!(rows == general, "frame {frame}");
            // Where the occluders fall: the nearest depth mapped to each
            // colour pixel, then per pixel which offsets hold a nearer one.
            let mut nearest = vec![f32::INFINITY; COLOUR_PIXELS];
            for (&c, &z) in scratch.colour_index.iter().zip(&undistorted) {
                if c >= 0 {
                    let v = &mut nearest[c as usize];
                    *v = v.min(z);
                }
            }
            for (&c, &z) in scratch.colour_index.iter().zip(&undistorted) {
                let (row, column) = (c / COLOUR_WIDTH as i32, c % COLOUR_WIDTH as i32);
                if c < 0 || !(1..COLOUR_HEIGHT as i32 - 1).contains(&row) {
                    continue;
                }
                if !(3..COLOUR_WIDTH as i32 - 3).contains(&column) {
                    continue;
                }
                let occludes = |dr: i32, dc: i32| {
                    let z_near = nearest[((row + dr) * COLOUR_WIDTH as i32 + column + dc) as usize];
                    !keeps_colour(z, z_near)
                };
                let inner = (-1..=1).any(|dc| (-1..=1).any(|dr| occludes(dr, dc)));
                let column_edge = [-2, 2]
                    .iter()
                    .any(|&dc| (-1..=1).any(|dr| occludes(dr, dc)));
                let row_edge = [-1, 1]
                    .iter()
                    .any(|&dr| (-2..=2).any(|dc| occludes(dr, dc)));
                let middle_row = (-2..=2).any(|dc| occludes(0, dc));
                let outside = [-3, 3]
                    .iter()
                    .any(|&dc| (-1..=1).any(|dr| occludes(dr, dc)));
                at_column_edge += usize::from(!inner && column_edge);
                at_row_edge += usize::from(row_edge && !middle_row);
                just_outside += usize::from(outside && !inner && !column_edge);
            }
        }
        assert!(
            at_column_edge > 10_000 && at_row_edge > 10_000 && just_outside > 10_000,
            "{at_column_edge} decided 2 columns away, {at_row_edge} 1 row away, \
             {just_outside} with the nearer pixel 3 columns away"
        );
    }

    /// A pixel that maps to the colour image's side in a row far down
    /// (after the row path has written rows above) makes the row path give
    /// up, clearing what it wrote (the general path then writes only the
    /// colour it keeps).
    #[test]
    fn a_late_row_at_the_side_takes_the_general_path() {
        let (ir, params) = synthetic_camera_params(1);
        let registration = Registration::new(&ir, &params);
        let image = ColourImage::from_bgrx(synthetic_colour_bgrx(1)).unwrap();
        let mut undistorted = vec![3000.0; PIXELS];
        let row = 600;
        let i = registration.by_row[registration.row_start[row] as usize] as usize;
        let at_side = |z: f32| {
            let column = i64::from(registration.colour_column(i, z));
            let linear = column + (row * COLOUR_WIDTH) as i64;
            !(2..COLOUR_WIDTH as i64 - 2).contains(&column)
                && (0..COLOUR_PIXELS as i64).contains(&linear)
        };
        let z = (1..100_000)
            .map(|step| step as f32 * 0.05)
            .find(|&z| at_side(z))
            .expect("a depth that maps to the side");
        undistorted[i] = z;
        let mut rows = vec![[0u8; 4]; PIXELS];
        let mut scratch = Scratch::default();
        assert!(!registration.by_rows(&image, &undistorted, &mut rows, &mut scratch));
        assert!(rows.iter().all(|p| *p == [0; 4]));
        let mut general = vec![[0u8; 4]; PIXELS];
        registration.general(&image, &undistorted, &mut general, &mut scratch);
        assert!(general.iter().filter(|p| p[3] == 255).count() > PIXELS / 2);
    }

    /// A colour camera that sees the depth pixels at its image's edge makes
    /// the row path give up (libfreenect2's window wraps there).
    #[test]
    fn pixels_at_the_colour_images_side_take_the_general_path() {
        let (ir, mut params) = synthetic_camera_params(1);
        params.mx_x0y0 += 1.0; // shifts the mapping ~450 colour columns right
        let registration = Registration::new(&ir, &params);
        let image = ColourImage::from_bgrx(synthetic_colour_bgrx(1)).unwrap();
        let undistorted = vec![3000.0; PIXELS];
        let mut rows = vec![[0u8; 4]; PIXELS];
        let mut scratch = Scratch::default();
        assert!(!registration.by_rows(&image, &undistorted, &mut rows, &mut scratch));
        assert!(rows.iter().all(|p| *p == [0; 4]));
    }
}
