//! `mouthpose`: mouth posture for meal-assisting robots, from RGB-D clouds and depth frames.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mouthpose::commands::{device_sim, eval, fit, ports, relay, stream, voxel};
use mouthpose::synth;

/// Mouth posture (centre + outward normal) from a segmented RealSense D405 depth frame or cloud.
#[derive(Debug, Parser)]
#[command(name = "mouthpose", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Estimate the mouth posture of each input (runs the kernel in-process).
    Fit(fit::FitArgs),
    /// Voxel down-sampling alone (a drop-in for Open3D's voxel_down_sample).
    Voxel(voxel::VoxelArgs),
    /// Generate synthetic D405-like mouth scenes with ground truth.
    Synth(synth::SynthArgs),
    /// Accuracy over a directory of scenes with ground truth.
    Eval(eval::EvalArgs),
    /// Estimate each input on the device, over a serial link (same inputs and output as fit).
    Stream(stream::StreamArgs),
    /// List the serial ports present.
    Ports(ports::PortsArgs),
    /// Simulate the device on a pseudo-terminal (the kernel's protocol service).
    DeviceSim(device_sim::DeviceSimArgs),
    /// Relay between the host and the device, injecting seeded faults (bit flips, lost and
    /// inserted bytes, truncation, garbage, delays, device resets).
    Relay(relay::RelayArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let result = match &cli.command {
        Command::Fit(a) => fit::run(a, &mut out).map(|o| {
            if o.failed == 0 {
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "mouthpose: {} of {} inputs failed",
                    o.failed,
                    o.failed + o.ok
                );
                ExitCode::from(3)
            }
        }),
        Command::Voxel(a) => voxel::run(a).map(|_| ExitCode::SUCCESS),
        Command::Synth(a) => synth::run(a).map(|_| ExitCode::SUCCESS),
        Command::Eval(a) => eval::run(a, &mut out).map(|_| ExitCode::SUCCESS),
        Command::Stream(a) => stream::run(a, &mut out).map(|o| {
            if o.failed == 0 {
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "mouthpose: {} of {} inputs failed",
                    o.failed,
                    o.failed + o.ok
                );
                ExitCode::from(3)
            }
        }),
        Command::Ports(a) => ports::run(a, &mut out).map(|_| ExitCode::SUCCESS),
        Command::DeviceSim(a) => device_sim::run(a, &mut out).map(|_| ExitCode::SUCCESS),
        Command::Relay(a) => relay::run(a, &mut out).map(|_| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("mouthpose: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
