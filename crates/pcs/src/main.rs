//! `pcs`, the point cloud server: one binary for the stage processes of a
//! camera's pipeline, the supervisor that runs them (`pcs up`) and a client.
//!
//! The stage subcommands are what `pcs up` starts as child processes; a
//! field PC can also run any of them alone.

mod background;
mod bench;
mod bench_kinect2;
mod calibrate;
mod children;
mod client_cmd;
mod cpu_latency;
mod deployment;
mod devices;
mod export;
mod foxglove;
mod mcap_out;
mod record;
mod save;
mod snapshot;
mod supervisor;
#[cfg(test)]
mod test_support;
mod up;
mod view;
mod vision;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "pcs",
    version,
    about = "Point cloud server for RoboCup SSL Humanoid"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run every stage of every camera (default: four simulated Kinects) and a client.
    Up(up::UpArgs),
    /// Run the real stage processes of N cameras and time every stage.
    Bench(bench::BenchArgs),
    /// Receive, reassemble and merge the cameras' clouds; print their health.
    Client(client_cmd::ClientArgs),
    /// Receive the cameras and serve the live web viewer (3-D cloud, status per camera).
    View(view::ViewArgs),
    /// Find robots and ball in the merged cloud; send SSL-Vision and tracker packets.
    Vision(vision::VisionArgs),
    /// Write a top-down PNG of the current merged cloud over the field lines.
    Snapshot(snapshot::SnapshotArgs),
    /// A camera's pose from a view of the floor and the two calibration boards.
    Calibrate(calibrate::CalibrateArgs),
    /// How well calibrated cameras agree where their views overlap.
    Agreement(calibrate::AgreementArgs),
    /// Stage: frames from a source into shared memory.
    Acquire(pcs_acquire::AcquireArgs),
    /// Stage: depth → coloured points in field coordinates.
    Transform(pcs_transform::TransformArgs),
    /// Stage: keep the points inside the crop box and above the floor.
    Filter(pcs_filter::FilterArgs),
    /// Stage: pack the points and multicast them.
    Publish(pcs_publish::PublishArgs),
    /// Record one camera's depth frames (a tap on its depth hop) to a file.
    Record(record::RecordArgs),
    /// Learn a camera's background (goals, furniture) from the empty field.
    Background(background::BackgroundArgs),
    /// Write a depth image or a recorded frame as a PCD/PLY cloud (metres).
    Export(export::ExportArgs),
    /// The device libraries this build has and the cameras each sees.
    Devices,
    /// Write the true calibration of a simulated camera (1–4) as TOML.
    SimCalibration {
        /// Camera id.
        #[arg(long)]
        camera: u16,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Acquire(_) | Command::Transform(_) | Command::Filter(_) | Command::Publish(_)
    ) {
        pcs_frame::stage::defer_termination();
        if let Err(e) = children::follow_supervisor() {
            eprintln!("pcs: error: {}", error_chain(&e));
            return ExitCode::FAILURE;
        }
    }
    let result = match cli.command {
        Command::Up(args) => up::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Client(args) => client_cmd::run(args),
        Command::View(args) => view::run(args),
        Command::Vision(args) => vision::run(args),
        Command::Snapshot(args) => snapshot::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Agreement(args) => calibrate::run_agreement(args),
        Command::Acquire(args) => pcs_acquire::run(&args),
        Command::Transform(args) => pcs_transform::run(&args),
        Command::Filter(args) => pcs_filter::run(&args),
        Command::Publish(args) => pcs_publish::run(&args),
        Command::Record(args) => record::run(args),
        Command::Background(args) => background::run(args),
        Command::Export(args) => export::run(args),
        Command::Devices => devices::run(),
        Command::SimCalibration { camera } => {
            pcs_acquire::simulated_calibration(camera).map(|c| print!("{}", c.to_toml()))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pcs: error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes, each cause once: libraries often repeat their
/// source in their own message, so a cause already in the text is skipped.
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if !text.contains(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
    }
    text
}

/// A flag that SIGINT (Ctrl-C) or SIGTERM sets: long-running commands poll
/// it to stop cleanly.
fn stop_on_signals() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use anyhow::Context;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for (signal, name) in [
        (signal_hook::consts::SIGINT, "SIGINT"),
        (signal_hook::consts::SIGTERM, "SIGTERM"),
    ] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))
            .with_context(|| format!("installing the {name} handler"))?;
    }
    Ok(stop)
}
