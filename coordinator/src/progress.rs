//! Progress on stderr for long work, terminal or not.
//!
//! On a terminal it is an `indicatif` bar redrawn in place. Anywhere else (a script, CI, a
//! file) indicatif draws nothing, so a long run would be silent: there a plain line
//! `PREFIX: POS/LEN UNIT, MSG [elapsed S s]` is printed when the work starts, at most every
//! [`PLAIN_INTERVAL`] while it goes on, and when it ends.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Time between two plain progress lines.
pub const PLAIN_INTERVAL: Duration = Duration::from_secs(5);

/// A progress display: hidden, a terminal bar, or periodic plain lines.
#[derive(Debug)]
pub enum Progress {
    /// Nothing is shown (`--quiet`).
    Hidden,
    /// An indicatif bar on a terminal.
    Bar(ProgressBar),
    /// Plain lines on a non-terminal stderr.
    Plain(Mutex<Plain>),
}

/// State of the plain-line display.
#[derive(Debug)]
pub struct Plain {
    prefix: String,
    unit: &'static str,
    len: u64,
    pos: u64,
    msg: String,
    started: Instant,
    last: Option<Instant>,
}

impl Plain {
    fn line(&mut self, force: bool) {
        let now = Instant::now();
        if !force
            && self
                .last
                .is_some_and(|t| now.duration_since(t) < PLAIN_INTERVAL)
        {
            return;
        }
        self.last = Some(now);
        let msg = if self.msg.is_empty() {
            String::new()
        } else {
            format!(", {}", self.msg)
        };
        // Progress is best effort: a closed stderr must not stop the work.
        let _ = writeln!(
            std::io::stderr(),
            "{}: {}/{} {}{msg} [elapsed {:.1} s]",
            self.prefix,
            self.pos,
            self.len,
            self.unit,
            now.duration_since(self.started).as_secs_f64()
        );
    }
}

impl Progress {
    /// A display for `len` steps of `unit` ("ticks", "runs"); `template` is the terminal
    /// bar's indicatif template.
    pub fn new(quiet: bool, len: u64, unit: &'static str, prefix: String, template: &str) -> Self {
        if quiet {
            return Progress::Hidden;
        }
        if !std::io::stderr().is_terminal() {
            return Progress::Plain(Mutex::new(Plain {
                prefix,
                unit,
                len,
                pos: 0,
                msg: String::new(),
                started: Instant::now(),
                last: None,
            }));
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template(template) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(prefix);
        Progress::Bar(bar)
    }

    fn plain(&self, f: impl FnOnce(&mut Plain)) {
        if let Progress::Plain(p) = self
            && let Ok(mut p) = p.lock()
        {
            f(&mut p);
        }
    }

    /// Sets the position and the message together (one plain line at most).
    pub fn update(&self, pos: u64, msg: impl Into<String>) {
        let msg = msg.into();
        match self {
            Progress::Hidden => {}
            Progress::Bar(b) => {
                b.set_position(pos);
                b.set_message(msg);
            }
            Progress::Plain(_) => self.plain(|p| {
                p.pos = pos;
                p.msg = msg;
                p.line(false);
            }),
        }
    }

    /// Sets the message only (printed with the next line).
    pub fn set_message(&self, msg: impl Into<String>) {
        let msg = msg.into();
        match self {
            Progress::Hidden => {}
            Progress::Bar(b) => b.set_message(msg),
            Progress::Plain(_) => self.plain(|p| p.msg = msg),
        }
    }

    /// One step done.
    pub fn inc(&self, msg: impl Into<String>) {
        let msg = msg.into();
        match self {
            Progress::Hidden => {}
            Progress::Bar(b) => {
                b.inc(1);
                b.set_message(msg);
            }
            Progress::Plain(_) => self.plain(|p| {
                p.pos += 1;
                p.msg = msg;
                p.line(false);
            }),
        }
    }

    /// Prints a line above the bar (or as its own line).
    pub fn println(&self, line: impl AsRef<str>) {
        match self {
            Progress::Hidden => {}
            Progress::Bar(b) => b.println(line),
            Progress::Plain(_) => {
                let _ = writeln!(std::io::stderr(), "{}", line.as_ref());
            }
        }
    }

    /// The work is over: the bar is cleared, the plain display prints its last line.
    pub fn finish(&self) {
        match self {
            Progress::Hidden => {}
            Progress::Bar(b) => b.finish_and_clear(),
            Progress::Plain(_) => self.plain(|p| p.line(true)),
        }
    }
}
