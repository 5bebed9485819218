//! `hairtool`: strand-based hair modelling from the command line.

mod cli;

use std::process::ExitCode;

use clap::Parser;
use hairtool_dataset::alloc::keep_freed_memory;

fn main() -> ExitCode {
    restore_default_sigpipe();
    let args = cli::Cli::parse();
    cli::log::init(args.verbosity);
    // The process's allocator policy, set before any thread allocates: freed memory stays in
    // the process (see hairtool_dataset::alloc); synthesis, whose stages allocate few large
    // buffers, shares one arena between its threads.
    keep_freed_memory(args.command.arenas());
    match args.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            tracing::error!("{}", cli::error_chain(&err));
            ExitCode::from(cli::exit_status(&err))
        }
    }
}

/// Ends the process quietly when the reader of stdout goes away (`hairtool info --json F |
/// head`), as C tools do. Rust ignores SIGPIPE, so such a write fails with `BrokenPipe` and
/// `println!` panics; restoring the default disposition once here covers every command's
/// output, where handling `BrokenPipe` would have to be done at each of their writes. The
/// signal only concerns pipes and sockets: writes to files fail as errors as before.
#[cfg(unix)]
fn restore_default_sigpipe() {
    // SAFETY: sets the disposition of one signal before any other thread exists; no Rust code
    // relies on SIGPIPE being ignored besides the standard library's stdout writes.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_default_sigpipe() {}
