//! Offline subcommands of the `stickslip` binary: the same computations as
//! the HTTP API, on local files, for a lab's scripts and a first look at a
//! rig's data. Each subcommand is a clap `Args` struct plus a `run` that
//! writes to any `Write` (so it is testable in-process); [`Command`] collects
//! them for the binary, which flattens it into its own subcommands.

pub(crate) mod decimal;
pub mod fit;
pub mod offline;
pub mod static_friction;

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;

/// The offline subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Static friction levels Fs+ and Fs- from a sticking-limits CSV
    /// (header kp,x_low,x_high; N/m, m, m): mean, spread, bound, outliers, trend.
    StaticFriction(static_friction::StaticFrictionArgs),
    /// Analyze a PID limit-cycle trace: sticks, breakaway forces, dwell, period, motion class.
    Analyze(offline::AnalyzeArgs),
    /// Fit the slipping force to a trace and design + verify the compensator.
    Fit(fit::FitArgs),
    /// Simulate a friction model under the metadata's controller; CSV t,x,v,u,friction on stdout.
    Simulate(offline::SimulateArgs),
    /// Iteration map, fixed point and slope of the PID limit cycle (§4.3).
    LimitCycle(offline::LimitCycleArgs),
    /// The fit's cost of a given model on a trace: chi-square, degrees of
    /// freedom, and what the misfit consists of (per slip and reading).
    Evaluate(offline::EvaluateArgs),
}

/// Runs one offline subcommand, writing its result to stdout and any error
/// (one line, naming the file and the place in it) to stderr.
pub fn run(cmd: Command) -> ExitCode {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let result = match &cmd {
        Command::StaticFriction(args) => static_friction::run(args, &mut out),
        Command::Analyze(args) => offline::run_analyze(args, &mut out),
        Command::Fit(args) => fit::run_fit(args, &mut out),
        Command::Simulate(args) => offline::run_simulate(args, &mut out),
        Command::LimitCycle(args) => offline::run_limit_cycle(args, &mut out),
        Command::Evaluate(args) => offline::run_evaluate(args, &mut out),
    };
    let flushed = out.flush();
    match result.and_then(|()| flushed.map_err(anyhow::Error::from)) {
        Ok(()) => ExitCode::SUCCESS,
        // `stickslip simulate | head`: the reader has all it wanted.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Whether an error is a write to a pipe whose reader has gone.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            || c.downcast_ref::<csv::Error>().is_some_and(|c| {
                matches!(c.kind(), csv::ErrorKind::Io(io) if io.kind() == std::io::ErrorKind::BrokenPipe)
            })
            || c.downcast_ref::<serde_json::Error>()
                .and_then(|j| j.io_error_kind())
                == Some(std::io::ErrorKind::BrokenPipe)
    })
}

/// Writes each `(name, svg)` to `dir/name.svg`, creating `dir`; says on
/// stderr what it wrote (stdout stays the command's own output).
pub fn write_plots<'a>(
    dir: &Path,
    plots: impl IntoIterator<Item = (&'a str, Result<String, crate::plot::PlotError>)>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (name, svg) in plots {
        let svg = svg.with_context(|| format!("figure {name}"))?;
        let path = dir.join(format!("{name}.svg"));
        std::fs::write(&path, svg).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// Reads a UTF-8 text file; the error names the file and says what failed.
pub fn read_file(path: impl AsRef<Path>) -> anyhow::Result<String> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).with_context(|| match std::fs::metadata(path) {
        Err(_) => format!("cannot read {}: no such file", path.display()),
        Ok(m) if m.is_dir() => format!("cannot read {}: it is a directory", path.display()),
        Ok(_) => format!("cannot read {}", path.display()),
    })?;
    String::from_utf8(bytes).map_err(|e| {
        anyhow::anyhow!(
            "cannot read {}: not UTF-8 text (invalid byte at offset {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A file under the system temp dir with a name unique to this process
    /// and `tag`; removed on drop.
    pub(crate) struct TempFile(pub PathBuf);

    impl TempFile {
        pub(crate) fn new(tag: &str, contents: &[u8]) -> Self {
            let p =
                std::env::temp_dir().join(format!("stickslip-cli-{}-{tag}", std::process::id()));
            std::fs::write(&p, contents).unwrap();
            TempFile(p)
        }
    }

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    #[test]
    fn read_file_names_the_file() {
        let e = read_file("/nonexistent/limits.csv").unwrap_err();
        assert_eq!(
            format!("{e:#}").split(':').next().unwrap(),
            "cannot read /nonexistent/limits.csv"
        );
        assert!(format!("{e}").contains("no such file"), "{e}");
        let e = read_file(std::env::temp_dir()).unwrap_err();
        assert!(format!("{e}").contains("directory"), "{e}");
        let f = TempFile::new("latin1.csv", b"kp,x_low,x_high\n\xe9\n");
        let e = read_file(&f.0).unwrap_err();
        assert!(format!("{e}").contains("not UTF-8"), "{e}");
        let f = TempFile::new("ok.csv", b"hello");
        assert_eq!(read_file(&f.0).unwrap(), "hello");
    }
}
