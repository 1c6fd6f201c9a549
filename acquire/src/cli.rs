//! The acquire stage's command line written back out from its options
//! ([`AcquireArgs`]), for a supervisor to start it with exactly the settings
//! it holds. What it is not: the options themselves (beside the stage in
//! `lib.rs`) or their checks (`check_source_options`, at start).

use std::ffi::OsString;

use pcs_frame::command_line::CommandLine;

use crate::{AcquireArgs, NoiseArg, SceneArg, SourceKind, sim};

impl AcquireArgs {
    /// Camera `camera` of `instance` with every other option at its default:
    /// the simulator at the camera's position, the match scene, noise on.
    pub fn new(camera: u16, instance: &str) -> AcquireArgs {
        AcquireArgs {
            camera,
            source: SourceKind::Sim,
            scene: SceneArg::Match,
            clutter: false,
            empty_field: false,
            seed: sim::SimConfig::DEFAULT_SEED,
            noise: NoiseArg::On,
            sim_camera: None,
            fps: None,
            start_at_ns: None,
            frames: None,
            recording: None,
            file: None,
            depth_topic: None,
            colour_topic: None,
            looping: false,
            depth_dir: None,
            colour_dir: None,
            depth_scale: pcs_formats::image::MILLIMETRES_PER_M,
            calibration: None,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            serial: None,
            pipeline: None,
            record_raw: None,
            colour_exposure_ms: None,
            decode_threads: 1,
            index: None,
            instance: instance.to_owned(),
            reconnect: false,
            fail_after_frames: None,
            fail_for_ms: None,
        }
    }

    /// The command line (after the subcommand) that parses back into these
    /// options: every option with a value, options that may be absent when
    /// present, flags when set.
    pub fn to_args(&self) -> Vec<OsString> {
        // Destructured, so a new option does not compile until it is written.
        let AcquireArgs {
            camera,
            source,
            scene,
            clutter,
            empty_field,
            seed,
            noise,
            sim_camera,
            fps,
            start_at_ns,
            frames,
            recording,
            file,
            depth_topic,
            colour_topic,
            looping,
            depth_dir,
            colour_dir,
            depth_scale,
            calibration,
            fx,
            fy,
            cx,
            cy,
            serial,
            pipeline,
            record_raw,
            colour_exposure_ms,
            decode_threads,
            index,
            instance,
            reconnect,
            fail_after_frames,
            fail_for_ms,
        } = self;
        let mut line = CommandLine::new();
        line.option("--camera", camera.to_string())
            .option("--source", value_name(source))
            .option("--scene", value_name(scene))
            .flag("--clutter", *clutter)
            .flag("--empty-field", *empty_field)
            .option("--seed", seed.to_string())
            .option("--noise", value_name(noise))
            .optional("--sim-camera", shown(sim_camera))
            .optional("--fps", shown(fps))
            .optional("--start-at-ns", shown(start_at_ns))
            .optional("--frames", shown(frames))
            .optional("--recording", recording.as_ref())
            .optional("--file", file.as_ref())
            .optional("--depth-topic", depth_topic.as_ref())
            .optional("--colour-topic", colour_topic.as_ref())
            .flag("--loop", *looping)
            .optional("--depth-dir", depth_dir.as_ref())
            .optional("--colour-dir", colour_dir.as_ref())
            .option("--depth-scale", depth_scale.to_string())
            .optional("--calibration", calibration.as_ref())
            .optional("--fx", shown(fx))
            .optional("--fy", shown(fy))
            .optional("--cx", shown(cx))
            .optional("--cy", shown(cy))
            .optional("--serial", serial.as_ref())
            .optional("--pipeline", pipeline.as_ref().map(value_name))
            .optional("--record-raw", record_raw.as_ref())
            .optional("--colour-exposure-ms", shown(colour_exposure_ms))
            .optional(
                "--decode-threads",
                (*decode_threads != 1).then(|| decode_threads.to_string()),
            )
            .optional("--index", shown(index))
            .option("--instance", instance)
            .flag("--reconnect", *reconnect)
            .optional("--fail-after-frames", shown(fail_after_frames))
            .optional("--fail-for-ms", shown(fail_for_ms));
        line.into_args()
    }
}

fn shown(value: &Option<impl ToString>) -> Option<String> {
    value.as_ref().map(ToString::to_string)
}

/// The name clap reads the value by.
fn value_name(value: &impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .expect("no value of the stage's options is skipped")
        .get_name()
        .to_owned()
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use crate::PipelineArg;

    use super::*;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: AcquireArgs,
    }

    fn parse(args: &[OsString]) -> AcquireArgs {
        use clap::Parser;
        let argv = std::iter::once(OsString::from("acquire")).chain(args.iter().cloned());
        Cli::try_parse_from(argv)
            .unwrap_or_else(|e| panic!("{args:?} does not parse: {e}"))
            .args
    }

    #[test]
    fn new_has_the_options_defaults() {
        let given = ["--camera", "4", "--instance", "x"];
        assert_eq!(parse(&given.map(OsString::from)), AcquireArgs::new(4, "x"));
    }

    #[test]
    fn the_command_line_parses_back_into_the_same_options() {
        let defaults = AcquireArgs::new(1, "default");
        assert_eq!(parse(&defaults.to_args()), defaults);
        // Every option away from its default (not a combination the stage
        // accepts at start: parsing is all this is about).
        let every = AcquireArgs {
            camera: 17,
            source: SourceKind::Images,
            scene: SceneArg::Calibration,
            clutter: true,
            empty_field: true,
            seed: 987_654_321_012,
            noise: NoiseArg::Off,
            sim_camera: Some(3),
            fps: Some(29.97),
            start_at_ns: Some(1_797_000_000_123_456_789),
            frames: Some(1800),
            recording: Some(PathBuf::from("/data/match one.pcsrec")),
            file: Some(PathBuf::from("bag one.mcap")),
            depth_topic: Some("/kinect2/sd/image_depth_rect".into()),
            colour_topic: Some("-colour".into()),
            looping: true,
            depth_dir: Some(PathBuf::from("-depth")),
            colour_dir: Some(PathBuf::from("colour")),
            depth_scale: 5000.0,
            calibration: Some(PathBuf::from("camera17.toml")),
            fx: Some(365.456),
            fy: Some(365.5),
            cx: Some(-0.25),
            cy: Some(212.0),
            serial: Some("-011054343347".into()),
            pipeline: Some(PipelineArg::Pcs),
            record_raw: Some(PathBuf::from("match 1.pcsraw")),
            colour_exposure_ms: Some(16.667),
            decode_threads: 2,
            index: Some(3),
            instance: "run-2".into(),
            reconnect: true,
            fail_after_frames: Some(90),
            fail_for_ms: Some(2000),
        };
        assert_eq!(parse(&every.to_args()), every);
        for source in [
            SourceKind::Sim,
            SourceKind::Replay,
            SourceKind::Mcap,
            SourceKind::Kinect2,
            SourceKind::Kinect1,
        ] {
            let args = AcquireArgs {
                source,
                ..AcquireArgs::new(2, "x")
            };
            assert_eq!(parse(&args.to_args()), args);
        }
    }
}
