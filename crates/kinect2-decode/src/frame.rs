//! One Kinect v2 frame from raw to registered: its depth packet through
//! [`Decoder`], its colour JPEG through [`ColourDecoder`], then
//! [`Registration`] of the colour to the depth, with the buffers between
//! them kept from frame to frame ([`FrameDecoder`]).
//!
//! On one thread (the default) the three run in turn. On two
//! ([`DecodeThreads::Two`]), for a field PC with a second core free: the
//! JPEG is decoded on a thread of its own while the depth decodes, itself
//! split over two threads ([`Decoder::split_over_two_threads`]), and
//! registration follows when both are done. The output is the same bit for
//! bit either way; only the time differs. Each frame's parts are timed
//! ([`FrameTimings`]): each on the thread that ran it.
//!
//! What it is not: no pcs frames and no orientation change (the caller
//! converts), no pacing.

use std::time::Instant;

use crate::{
    ColourDecoder, ColourError, ColourImage, Config, DecodeError, Decoder, DepthIrFrame,
    DeviceTables, PIXELS, Registration, RegistrationError,
    registration::{ColourCameraParams, IrCameraParams},
};

/// How many threads a [`FrameDecoder`] decodes each frame on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum DecodeThreads {
    /// Depth, colour and registration in turn on the calling thread.
    #[default]
    One,
    /// The colour JPEG on a second thread while the depth decodes, the
    /// depth split over two.
    Two,
}

impl DecodeThreads {
    /// `1` or `2`; anything else is `None`.
    pub fn from_count(n: u32) -> Option<Self> {
        match n {
            1 => Some(Self::One),
            2 => Some(Self::Two),
            _ => None,
        }
    }

    /// 1 or 2.
    pub fn count(self) -> u32 {
        match self {
            Self::One => 1,
            Self::Two => 2,
        }
    }
}

/// How long each part of the last frame took (ns), each timed on the
/// thread that ran it; `frame_ns` is the whole of
/// [`FrameDecoder::decode`] as the caller waited for it (on two threads
/// less than the parts' sum).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameTimings {
    pub depth_ns: u64,
    /// 0 for a frame without a JPEG.
    pub colour_ns: u64,
    pub registration_ns: u64,
    pub frame_ns: u64,
}

/// A frame that did not decode, naming the part.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("{0}")]
    Depth(#[from] DecodeError),
    #[error("{0}")]
    Colour(#[from] ColourError),
    #[error("registration: {0}")]
    Registration(#[from] RegistrationError),
}

/// The decoders of one camera and the buffers between them.
pub struct FrameDecoder {
    depth: Decoder,
    colour: ColourDecoder,
    /// A black image for frames without a JPEG (made when first needed).
    no_colour: Option<ColourImage>,
    registration: Registration,
    threads: DecodeThreads,
    decoded: DepthIrFrame,
    undistorted_mm: Vec<f32>,
    registered_bgrx: Vec<[u8; 4]>,
    timings: FrameTimings,
}

impl FrameDecoder {
    /// The decoders for a camera's tables and parameters.
    pub fn new(
        tables: &DeviceTables,
        config: Config,
        ir: &IrCameraParams,
        colour: &ColourCameraParams,
        threads: DecodeThreads,
    ) -> Self {
        Self {
            depth: Decoder::new(tables, config)
                .split_over_two_threads(threads == DecodeThreads::Two),
            colour: ColourDecoder::new(),
            no_colour: None,
            registration: Registration::new(ir, colour),
            threads,
            decoded: DepthIrFrame::default(),
            undistorted_mm: vec![0.0; PIXELS],
            registered_bgrx: vec![[0; 4]; PIXELS],
            timings: FrameTimings::default(),
        }
    }

    /// One frame: `packet` (a raw depth packet) and `jpeg` (its colour
    /// JPEG; empty: no colour, every pixel black). The results are in
    /// [`undistorted_mm`](Self::undistorted_mm) and
    /// [`registered_bgrx`](Self::registered_bgrx) until the next call.
    pub fn decode(&mut self, packet: &[u8], jpeg: &[u8]) -> Result<(), FrameError> {
        let start = Instant::now();
        let Self {
            depth,
            colour,
            decoded,
            ..
        } = self;
        let mut decode_depth = || {
            let t = Instant::now();
            (depth.decode(packet, decoded), elapsed_ns(t))
        };
        let (depth_result, depth_ns, colour_done) = match self.threads {
            DecodeThreads::Two if !jpeg.is_empty() => std::thread::scope(|s| {
                let job = std::thread::Builder::new()
                    .name("kinect2-colour".into())
                    .spawn_scoped(s, || decode_colour(colour, jpeg));
                let (result, ns) = decode_depth();
                // A thread that cannot start leaves the colour to this one,
                // after the scope.
                let colour_done = job.ok().map(|job| {
                    job.join()
                        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                });
                (result, ns, colour_done)
            }),
            _ => {
                let (result, ns) = decode_depth();
                (result, ns, None)
            }
        };
        let (colour_result, colour_ns) = match colour_done {
            Some(done) => done,
            None if jpeg.is_empty() => (Ok(()), 0),
            None => decode_colour(&mut self.colour, jpeg),
        };
        depth_result?;
        colour_result?;
        let image = match (jpeg.is_empty(), self.colour.last_image()) {
            (false, Some(image)) => image,
            _ => &*self.no_colour.get_or_insert_with(ColourImage::default),
        };
        let t = Instant::now();
        self.registration.apply(
            image,
            &self.decoded.depth_mm,
            &mut self.undistorted_mm,
            &mut self.registered_bgrx,
        )?;
        self.timings = FrameTimings {
            depth_ns,
            colour_ns,
            registration_ns: elapsed_ns(t),
            frame_ns: elapsed_ns(start),
        };
        Ok(())
    }

    /// The last frame's depth in mm, undistorted onto the registered
    /// pixels (libfreenect2's `undistorted` frame: 0 where none).
    pub fn undistorted_mm(&self) -> &[f32] {
        &self.undistorted_mm
    }

    /// The last frame's colour per depth pixel (libfreenect2's
    /// `registered` frame: B, G, R, X; 0 where occluded or outside).
    pub fn registered_bgrx(&self) -> &[[u8; 4]] {
        &self.registered_bgrx
    }

    /// The depth decoder's output of the last frame, before registration.
    pub fn decoded(&self) -> &DepthIrFrame {
        &self.decoded
    }

    /// How long the last frame's parts took.
    pub fn timings(&self) -> FrameTimings {
        self.timings
    }

    /// The threads each frame is decoded on.
    pub fn threads(&self) -> DecodeThreads {
        self.threads
    }
}

/// Decodes `jpeg` into `colour`'s image; the result and the ns it took.
fn decode_colour(colour: &mut ColourDecoder, jpeg: &[u8]) -> (Result<(), ColourError>, u64) {
    let t = Instant::now();
    (colour.decode(jpeg).map(|_| ()), elapsed_ns(t))
}

fn elapsed_ns(since: Instant) -> u64 {
    u64::try_from(since.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{synthetic_camera_params, synthetic_packet, synthetic_tables};

    const JPEG: &[u8] = include_bytes!("../tests/fixtures/colour-scene.jpg");

    fn decoder(seed: u64, threads: DecodeThreads) -> (FrameDecoder, Vec<u8>) {
        let raw = synthetic_tables(seed);
        let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut)
            .expect("synthetic tables");
        let (ir, colour) = synthetic_camera_params(seed);
        let packet = synthetic_packet(&raw, seed);
        (
            FrameDecoder::new(&tables, Config::default(), &ir, &colour, threads),
            packet,
        )
    }

    #[test]
    fn two_threads_give_what_one_gives_bit_for_bit() {
        for seed in [1, 2] {
            let (mut one, packet) = decoder(seed, DecodeThreads::One);
            let (mut two, _) = decoder(seed, DecodeThreads::Two);
            for jpeg in [JPEG, &[][..]] {
                one.decode(&packet, jpeg).expect("one thread");
                two.decode(&packet, jpeg).expect("two threads");
                let bits = |d: &FrameDecoder| -> Vec<u32> {
                    d.undistorted_mm().iter().map(|v| v.to_bits()).collect()
                };
                assert_eq!(bits(&one), bits(&two), "seed {seed}, depth");
                assert!(
                    one.registered_bgrx() == two.registered_bgrx(),
                    "seed {seed}, colour"
                );
                // The frame has readings and colour, so the comparison
                // compared something.
                assert!(one.undistorted_mm().iter().filter(|&&z| z > 0.0).count() > PIXELS / 2);
                let coloured = one
                    .registered_bgrx()
                    .iter()
                    .filter(|p| p[..3] != [0; 3])
                    .count();
                assert_eq!(coloured > PIXELS / 4, !jpeg.is_empty(), "seed {seed}");
            }
        }
    }

    #[test]
    fn each_part_is_timed_and_a_frame_without_jpeg_has_no_colour_time() {
        for threads in [DecodeThreads::One, DecodeThreads::Two] {
            let (mut d, packet) = decoder(3, threads);
            d.decode(&packet, JPEG).expect("decodes");
            let t = d.timings();
            assert!(
                t.depth_ns > 0 && t.colour_ns > 0 && t.registration_ns > 0,
                "{t:?}"
            );
            assert!(
                t.frame_ns >= t.depth_ns.max(t.colour_ns) + t.registration_ns,
                "{t:?}"
            );
            d.decode(&packet, &[]).expect("decodes without colour");
            assert_eq!(d.timings().colour_ns, 0);
        }
    }

    #[test]
    fn a_bad_jpeg_is_a_colour_error_on_either_thread_count() {
        for threads in [DecodeThreads::One, DecodeThreads::Two] {
            let (mut d, packet) = decoder(1, threads);
            let e = d
                .decode(&packet, &JPEG[..1000])
                .expect_err("truncated JPEG");
            assert!(matches!(e, FrameError::Colour(_)), "{threads:?}: {e}");
            let e = d.decode(&packet[..100], JPEG).expect_err("short packet");
            assert!(matches!(e, FrameError::Depth(_)), "{threads:?}: {e}");
        }
    }

    #[test]
    fn thread_counts_are_one_and_two() {
        assert_eq!(DecodeThreads::from_count(1), Some(DecodeThreads::One));
        assert_eq!(
            DecodeThreads::from_count(2).map(DecodeThreads::count),
            Some(2)
        );
        assert_eq!(DecodeThreads::from_count(0), None);
        assert_eq!(DecodeThreads::from_count(3), None);
    }
}
