//! `hairtool`: strand-based hair modelling from the command line.

mod cli;

use std::process::ExitCode;

use clap::Parser;
use hairtool_dataset::alloc::keep_freed_memory;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    // The process's allocator policy, set before any thread allocates: freed memory stays in
    // the process (see hairtool_dataset::alloc); synthesis, whose stages allocate few large
    // buffers, shares one arena between its threads.
    keep_freed_memory(args.command.arenas());
    match args.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", cli::error_chain(&err));
            ExitCode::FAILURE
        }
    }
}
