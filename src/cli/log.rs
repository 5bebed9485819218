//! Logging and progress: one `tracing` subscriber on stderr for the whole process, set from
//! `-v`/`-q` or `RUST_LOG`, and one set of progress bars that steps aside for its lines.
//!
//! burn and cubecl log through the `log` crate; tracing-subscriber's `tracing-log` bridge turns
//! their records into events of this subscriber, so `-v` or `RUST_LOG=burn=debug` shows them.
//!
//! Lines read like a command-line tool's, not a server's: an info line is its message alone,
//! a warning starts with `warning: `, an error with `error: `; events of other crates (and every
//! event at `-vv` and above) name their target.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields, MakeWriter};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::EnvFilter;

/// `-v` / `-q`, global: they may come before or after the subcommand.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct Verbosity {
    /// More log lines: -v shows the debug lines of hairtool and the info lines of the libraries
    /// (burn, cubecl), -vv every debug line, -vvv every trace line. RUST_LOG adds directives
    /// that win for what they name (e.g. RUST_LOG=burn=debug, or RUST_LOG=off,hairtool=off).
    #[arg(short, long, global = true, action = clap::ArgAction::Count, conflicts_with = "quiet")]
    pub verbose: u8,
    /// No progress bars and no info lines: only warnings, errors and the command's results.
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

impl Verbosity {
    /// The filter when RUST_LOG is not set.
    fn default_filter(&self) -> &'static str {
        match (self.quiet, self.verbose) {
            (true, _) => "warn",
            (false, 0) => "warn,hairtool=info",
            (false, 1) => "info,hairtool=debug",
            (false, 2) => "debug",
            (false, _) => "trace",
        }
    }
}

static QUIET: AtomicBool = AtomicBool::new(false);
static VERBOSE: AtomicBool = AtomicBool::new(false);
static BARS: OnceLock<MultiProgress> = OnceLock::new();

/// Whether `-q` was given: commands then draw no progress.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// The progress bars of this process: hidden under `-q` (indicatif also hides them when stderr
/// is not a terminal), and suspended while a log line is written.
fn bars() -> &'static MultiProgress {
    BARS.get_or_init(|| {
        if quiet() {
            MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
        } else {
            MultiProgress::new()
        }
    })
}

/// A progress bar of `len` steps that shares the terminal with the log lines.
pub fn progress_bar(len: u64) -> ProgressBar {
    bars().add(ProgressBar::new(len))
}

/// Installs the subscriber (and the `log` bridge). Call once, first thing in `main`.
pub fn init(v: Verbosity) {
    QUIET.store(v.quiet, Ordering::Relaxed);
    VERBOSE.store(v.verbose >= 2, Ordering::Relaxed);
    // RUST_LOG comes after the defaults: a later directive for the same target replaces the
    // earlier, so `RUST_LOG=burn=debug` adds burn's lines and keeps hairtool's (an EnvFilter of
    // RUST_LOG alone would drop every target it does not name, errors included).
    let directives = match std::env::var("RUST_LOG") {
        Ok(s) if !s.trim().is_empty() => format!("{},{s}", v.default_filter()),
        _ => v.default_filter().to_string(),
    };
    let filter = EnvFilter::builder().parse_lossy(directives);
    let subscriber =
        tracing_subscriber::fmt().with_env_filter(filter).event_format(CliFormat).with_writer(StderrLines).finish();
    // Fails only if a subscriber is already installed (a second call): keep that one.
    let _ = tracing_subscriber::util::SubscriberInitExt::try_init(subscriber);
}

/// The line layout described in the module docs.
struct CliFormat;

impl<S, N> FormatEvent<S, N> for CliFormat
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(&self, ctx: &FmtContext<'_, S, N>, mut w: Writer<'_>, event: &Event<'_>) -> std::fmt::Result {
        let meta = event.metadata();
        match *meta.level() {
            Level::ERROR => write!(w, "error: ")?,
            Level::WARN => write!(w, "warning: ")?,
            Level::INFO => {}
            Level::DEBUG => write!(w, "debug: ")?,
            Level::TRACE => write!(w, "trace: ")?,
        }
        let ours = meta.target().starts_with("hairtool");
        if !ours || VERBOSE.load(Ordering::Relaxed) {
            write!(w, "[{}] ", meta.target())?;
        }
        ctx.field_format().format_fields(w.by_ref(), event)?;
        writeln!(w)
    }
}

/// Writes each formatted event to stderr in one piece, with the progress bars suspended.
struct StderrLines;

impl<'a> MakeWriter<'a> for StderrLines {
    type Writer = LineBuffer;

    fn make_writer(&'a self) -> Self::Writer {
        LineBuffer(Vec::new())
    }
}

/// One event's text, written out when the formatter drops it.
struct LineBuffer(Vec<u8>);

impl Write for LineBuffer {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LineBuffer {
    fn drop(&mut self) {
        if self.0.is_empty() {
            return;
        }
        let text = std::mem::take(&mut self.0);
        // Nowhere to report a failed write to stderr.
        let write = || {
            let _ = std::io::stderr().lock().write_all(&text);
        };
        match BARS.get() {
            Some(bars) => bars.suspend(write),
            None => write(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quiet_shows_warnings_and_verbose_opens_the_libraries() {
        let q = Verbosity { verbose: 0, quiet: true };
        assert_eq!(q.default_filter(), "warn");
        assert_eq!(Verbosity::default().default_filter(), "warn,hairtool=info");
        assert_eq!(Verbosity { verbose: 1, quiet: false }.default_filter(), "info,hairtool=debug");
        assert_eq!(Verbosity { verbose: 5, quiet: false }.default_filter(), "trace");
    }
}
