//! The subcommands. Each module holds one command: its arguments (doc comments are the help
//! text) and its `run`.

mod case;
mod collection;
mod compare;
mod convert;
mod demo;
mod edit;
mod eval;
mod export;
mod generate;
mod infer;
mod info;
mod inspect;
mod interpolate;
pub mod log;
mod mesh;
mod render;
mod report;
mod synth;
mod train;

use std::path::Path;

use clap::{CommandFactory, Parser, Subcommand};
use hairtool_strands::formats::{read_strands, FormatError, ReadOptions, ReadReport};
use hairtool_strands::Hairstyle;

/// Strand-based hair modelling: dataset formats, procedural hair, rendering, and the HairLRM
/// pipeline (synthesis, DOAE training, inference).
///
/// Lengths are metres in the USC-HairSalon bust frame (y up, face towards +z).
///
/// Exit status: 0 success, 1 error, 2 usage error, 3 partial failure (some hairstyles of
/// `synth` failed, `manifest --check` found bad tuples).
#[derive(Debug, Parser)]
#[command(name = "hairtool", version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    pub verbosity: log::Verbosity,
    #[command(subcommand)]
    pub command: Command,
}

/// The exit status of a run that did its work but not all of it (see [`PartialFailure`]).
pub const EXIT_PARTIAL: u8 = 3;

/// The error of a command that did what it could and wrote its results, but some items failed
/// (listed before it on stderr): `main` exits with [`EXIT_PARTIAL`] instead of 1, so that a
/// script can tell "3 of 50 000 hairstyles failed" from "you called me wrong" (2) or "nothing
/// was done" (1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PartialFailure(pub String);

/// The exit status for an error: [`EXIT_PARTIAL`] for a [`PartialFailure`] anywhere in the chain,
/// else 1.
pub fn exit_status(err: &anyhow::Error) -> u8 {
    if err.chain().any(|c| c.is::<PartialFailure>()) {
        EXIT_PARTIAL
    } else {
        1
    }
}

/// Reads a strand file for a command with `--drop-non-finite`: a strand with a non-finite
/// coordinate gets that flag as the hint.
pub fn read_strands_or_hint(path: &Path, opts: &ReadOptions) -> anyhow::Result<(Hairstyle, ReadReport)> {
    read_strands(path, opts).map_err(|e| match e {
        FormatError::NonFinite { .. } => anyhow::anyhow!("{e}; pass --drop-non-finite to drop such strands"),
        e => anyhow::Error::new(e),
    })
}

/// Print a shell completion script on stdout, e.g. `hairtool completions bash >
/// ~/.local/share/bash-completion/completions/hairtool` (see the README for zsh and fish).
#[derive(Debug, Clone, clap::Args)]
pub struct CompletionsCommand {
    /// bash, zsh, fish, elvish or powershell.
    pub shell: clap_complete::Shell,
}

impl CompletionsCommand {
    pub fn run(&self) -> anyhow::Result<()> {
        clap_complete::generate(self.shell, &mut Cli::command(), "hairtool", &mut std::io::stdout());
        Ok(())
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Info(info::InfoCommand),
    Convert(convert::ConvertCommand),
    Resample(edit::ResampleCommand),
    Subsample(edit::SubsampleCommand),
    Filter(edit::FilterCommand),
    Clean(edit::CleanCommand),
    Generate(generate::GenerateCommand),
    Collection(collection::CollectionCommand),
    Render(render::RenderCommand),
    Mesh(mesh::MeshCommand),
    Synth(synth::SynthCommand),
    Manifest(synth::ManifestCommand),
    Inspect(inspect::InspectCommand),
    Train(train::TrainCommand),
    Eval(eval::EvalCommand),
    Export(export::ExportCommand),
    Infer(infer::InferCommand),
    Case(case::CaseCommand),
    Compare(compare::CompareCommand),
    Interpolate(interpolate::InterpolateCommand),
    Demo(demo::DemoCommand),
    Completions(CompletionsCommand),
}

impl Command {
    /// The glibc arenas this command's work wants (see [`hairtool_dataset::alloc::Arenas`]).
    pub fn arenas(&self) -> hairtool_dataset::alloc::Arenas {
        use hairtool_dataset::alloc::Arenas;
        match self {
            // The demo synthesises first; its later stages keep what synthesis chose.
            Command::Synth(_) | Command::Manifest(_) | Command::Demo(_) => Arenas::One,
            _ => Arenas::PerThread,
        }
    }

    pub fn run(&self) -> anyhow::Result<()> {
        match self {
            Command::Info(c) => c.run(),
            Command::Convert(c) => c.run(),
            Command::Resample(c) => c.run(),
            Command::Subsample(c) => c.run(),
            Command::Filter(c) => c.run(),
            Command::Clean(c) => c.run(),
            Command::Generate(c) => c.run(),
            Command::Collection(c) => c.run(),
            Command::Render(c) => c.run(),
            Command::Mesh(c) => c.run(),
            Command::Synth(c) => c.run(),
            Command::Manifest(c) => c.run(),
            Command::Inspect(c) => c.run(),
            Command::Train(c) => c.run(),
            Command::Eval(c) => c.run(),
            Command::Export(c) => c.run(),
            Command::Infer(c) => c.run(),
            Command::Case(c) => c.run(),
            Command::Compare(c) => c.run(),
            Command::Interpolate(c) => c.run(),
            Command::Demo(c) => c.run(),
            Command::Completions(c) => c.run(),
        }
    }
}

/// `--backend` / `--devices` of the commands that run the model on one device.
#[derive(Debug, Clone, clap::Args)]
pub struct BackendArgs {
    /// flex (CPU, default), wgpu, cuda, tch (LibTorch on CUDA) or tch-cpu (LibTorch on the
    /// CPU); all but flex need a build with --features wgpu|cuda|tch.
    #[arg(long, default_value = "flex")]
    pub backend: hairtool_doae::BackendKind,
    /// The device to run on: one index (GPU backends; flex has device 0 only).
    #[arg(long, default_value = "0", alias = "device")]
    pub devices: hairtool_doae::backend::DeviceList,
}

impl BackendArgs {
    /// The one device index these flags name.
    pub fn index(&self) -> anyhow::Result<usize> {
        match self.devices.0.as_slice() {
            [] => Ok(0),
            [i] => Ok(*i),
            many => anyhow::bail!(
                "this command runs on one device, but --devices names {}; pick one, e.g. --devices {}",
                many.len(),
                many[0]
            ),
        }
    }

    /// The one plain device these flags name.
    pub fn device(&self) -> anyhow::Result<hairtool_doae::burn::tensor::Device> {
        let mut devices = hairtool_doae::backend::devices(self.backend, &[self.index()?])?;
        Ok(devices.remove(0))
    }
}

/// An error and its causes on one line, each message once: a cause whose text the message
/// before it already holds (library errors often print their source inline) is left out.
pub fn error_chain(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_consistent() {
        // clap checks these only in debug builds; the tests run optimised.
        Cli::command().debug_assert();
    }

    #[test]
    fn a_partial_failure_exits_3_through_context() {
        let e = anyhow::Error::new(PartialFailure("2 of 5 failed".into())).context("`hairtool synth`");
        assert_eq!(exit_status(&e), EXIT_PARTIAL);
        assert_eq!(exit_status(&anyhow::anyhow!("no such file")), 1);
    }
}
