//! The subcommands. Each module holds one command: its arguments (doc comments are the help
//! text) and its `run`.

pub(crate) mod bust;
mod case;
mod collection;
mod compare;
mod convert;
mod demo;
mod eval;
mod generate;
mod infer;
mod info;
mod inspect;
mod interpolate;
mod mesh;
mod render;
mod report;
mod synth;
mod train;

use clap::{Parser, Subcommand};

/// Strand-based hair modelling: dataset formats, procedural hair, rendering, and the HairLRM
/// pipeline (synthesis, DOAE training, inference).
///
/// Lengths are metres in the USC-HairSalon bust frame (y up, face towards +z).
#[derive(Debug, Parser)]
#[command(name = "hairtool", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Info(info::InfoCommand),
    Convert(convert::ConvertCommand),
    Generate(generate::GenerateCommand),
    Collection(collection::CollectionCommand),
    Render(render::RenderCommand),
    Mesh(mesh::MeshCommand),
    Synth(synth::SynthCommand),
    Manifest(synth::ManifestCommand),
    Inspect(inspect::InspectCommand),
    Train(train::TrainCommand),
    Eval(eval::EvalCommand),
    Infer(infer::InferCommand),
    Case(case::CaseCommand),
    Compare(compare::CompareCommand),
    Interpolate(interpolate::InterpolateCommand),
    Demo(demo::DemoCommand),
}

impl Command {
    pub fn run(&self) -> anyhow::Result<()> {
        match self {
            Command::Info(c) => c.run(),
            Command::Convert(c) => c.run(),
            Command::Generate(c) => c.run(),
            Command::Collection(c) => c.run(),
            Command::Render(c) => c.run(),
            Command::Mesh(c) => c.run(),
            Command::Synth(c) => c.run(),
            Command::Manifest(c) => c.run(),
            Command::Inspect(c) => c.run(),
            Command::Train(c) => c.run(),
            Command::Eval(c) => c.run(),
            Command::Infer(c) => c.run(),
            Command::Case(c) => c.run(),
            Command::Compare(c) => c.run(),
            Command::Interpolate(c) => c.run(),
            Command::Demo(c) => c.run(),
        }
    }
}
