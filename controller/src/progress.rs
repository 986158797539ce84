//! Progress of a long run on stderr: an indicatif bar on a terminal; anywhere else (a log file,
//! a CI job, a Slurm output file), where indicatif draws nothing, a plain line at the start,
//! every [`PLAIN_PERIOD`] and at the end.

use indicatif::{HumanDuration, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::mpsc::{channel, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often the plain progress line is printed when stderr is not a terminal.
pub const PLAIN_PERIOD: Duration = Duration::from_secs(10);

/// A progress counter (shareable between threads: [`Progress::inc`] takes `&self`).
pub struct Progress {
    bar: ProgressBar,
    printer: Option<(Sender<()>, JoinHandle<()>)>,
}

impl Progress {
    /// `len` steps of `unit` (e.g. "loops"), lines prefixed by `label`.
    pub fn new(len: u64, label: &str, unit: &str) -> Self {
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(len);
            let template =
                format!("{label}: {{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, eta {{eta}}");
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style.progress_chars("=> "));
            }
            return Self { bar, printer: None };
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden());
        let (stop, stopped) = channel::<()>();
        let (b, label, unit) = (bar.clone(), label.to_string(), unit.to_string());
        let printer = std::thread::spawn(move || {
            print_line(&b, &label, &unit);
            while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(PLAIN_PERIOD) {
                print_line(&b, &label, &unit);
            }
            print_line(&b, &label, &unit);
        });
        Self {
            bar,
            printer: Some((stop, printer)),
        }
    }

    /// One more step done.
    pub fn inc(&self) {
        self.bar.inc(1);
    }

    /// What is being done now (shown beside the count).
    pub fn set_message(&self, msg: impl Into<String>) {
        self.bar.set_message(msg.into());
    }

    /// Steps done so far.
    pub fn position(&self) -> u64 {
        self.bar.position()
    }

    /// Clears the bar (terminal) or prints the last line with the steps done (otherwise).
    pub fn finish(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        // The last plain line first: finishing the bar sets its position to its length, and
        // the line must count the steps done (fewer when a run was interrupted).
        if let Some((stop, printer)) = self.printer.take() {
            let _ = stop.send(());
            let _ = printer.join();
        }
        self.bar.finish_and_clear();
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.stop();
    }
}

fn print_line(bar: &ProgressBar, label: &str, unit: &str) {
    let (pos, len) = (bar.position(), bar.length().unwrap_or(0));
    let pct = if len > 0 {
        100.0 * pos as f64 / len as f64
    } else {
        100.0
    };
    let msg = bar.message();
    let at = if msg.is_empty() {
        String::new()
    } else {
        format!(" ({msg})")
    };
    let eta = if pos > 0 && pos < len {
        format!(", about {} left", HumanDuration(bar.eta()))
    } else {
        String::new()
    };
    eprintln!(
        "{label}: {pos}/{len} {unit} done ({pct:.0}%){at}, {} elapsed{eta}",
        HumanDuration(bar.elapsed())
    );
}
