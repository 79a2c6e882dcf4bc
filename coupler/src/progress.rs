//! Run progress: a bar with simulated time, steps/s and ETA on a terminal, plain periodic lines
//! otherwise. Stages (bed generation, the coupled run, …) report through [`ProgressSink`].

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Where a running stage reports its progress. The bed generation, the coupling driver and any
/// later stage take `&mut dyn ProgressSink`.
pub trait ProgressSink: Send {
    /// A stage starts and will run until simulated time `end_time_s` (s).
    fn begin(&mut self, stage: &str, end_time_s: f64);
    /// The stage has reached simulated time `time_s` (s) after `steps` steps. Cheap: call it
    /// every step; the sink decides when to draw.
    fn update(&mut self, time_s: f64, steps: u64);
    /// A line of information for the user (printed above the bar).
    fn note(&mut self, text: &str);
    /// The stage ended at simulated time `time_s` after `steps` steps.
    fn end(&mut self, time_s: f64, steps: u64);
    /// The stage starts at `time_s` after `steps` steps (a resumed run): speeds and the ETA
    /// count from there. Default: ignored.
    fn resume_from(&mut self, _time_s: f64, _steps: u64) {}
}

/// How progress is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    /// An indicatif bar on stderr.
    Bar,
    /// A plain line on stderr every so often (wall time).
    Lines(Duration),
    /// Nothing (tests, tools).
    Silent,
}

impl ProgressMode {
    /// A bar when stderr is a terminal, lines every 5 s otherwise.
    pub fn auto() -> Self {
        if std::io::stderr().is_terminal() {
            ProgressMode::Bar
        } else {
            ProgressMode::Lines(Duration::from_secs(5))
        }
    }
}

/// The standard [`ProgressSink`]: a bar or plain lines on stderr.
pub struct Progress {
    mode: ProgressMode,
    bar: Option<ProgressBar>,
    stage: String,
    end_time_s: f64,
    started: Instant,
    last_line: Instant,
    /// Where a resumed stage started (simulated time, steps, when): rates and the ETA count
    /// from there, so a resumed run reports its own speed. `None`: from zero at `begin`.
    base: Option<(f64, u64, Instant)>,
}

/// Resolution of the bar: the simulated time is mapped to this many ticks.
const TICKS: u64 = 10_000;

fn eta_text(secs: f64) -> String {
    if !secs.is_finite() || secs < 0.0 {
        return "?".to_string();
    }
    let s = secs.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

impl Progress {
    /// A sink in the given mode.
    pub fn new(mode: ProgressMode) -> Self {
        let now = Instant::now();
        Self {
            mode,
            bar: None,
            stage: String::new(),
            end_time_s: 0.0,
            started: now,
            last_line: now,
            base: None,
        }
    }

    fn status(&self, time_s: f64, steps: u64) -> (String, f64) {
        let (t0, n0, since) = self.base.unwrap_or((0.0, 0, self.started));
        let wall = since.elapsed().as_secs_f64();
        let rate = if wall > 0.0 { (steps - n0.min(steps)) as f64 / wall } else { 0.0 };
        let fraction = |t: f64| {
            if self.end_time_s > 0.0 { (t / self.end_time_s).clamp(0.0, 1.0) } else { 0.0 }
        };
        let (frac, done) = (fraction(time_s), fraction(time_s) - fraction(t0));
        let eta = if done > 0.0 { wall * (1.0 - frac) / done } else { f64::NAN };
        (
            format!(
                "t = {time_s:.4}/{:.4} s, {steps} steps, {rate:.1} steps/s, ETA {}",
                self.end_time_s,
                eta_text(eta)
            ),
            frac,
        )
    }
}

impl ProgressSink for Progress {
    fn begin(&mut self, stage: &str, end_time_s: f64) {
        self.stage = stage.to_string();
        self.end_time_s = end_time_s;
        self.started = Instant::now();
        self.last_line = self.started;
        self.base = None;
        match self.mode {
            ProgressMode::Bar => {
                let bar = ProgressBar::with_draw_target(Some(TICKS), ProgressDrawTarget::stderr());
                let style = ProgressStyle::with_template("{prefix:>14} [{bar:30}] {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("=> ");
                bar.set_style(style);
                bar.set_prefix(stage.to_string());
                bar.enable_steady_tick(Duration::from_millis(250));
                self.bar = Some(bar);
            }
            ProgressMode::Lines(_) => {
                eprintln!("[{stage}] started: simulating {end_time_s} s");
            }
            ProgressMode::Silent => {}
        }
    }

    fn update(&mut self, time_s: f64, steps: u64) {
        match self.mode {
            ProgressMode::Bar => {
                if let Some(bar) = &self.bar {
                    let (msg, frac) = self.status(time_s, steps);
                    bar.set_position((frac * TICKS as f64) as u64);
                    bar.set_message(msg);
                }
            }
            ProgressMode::Lines(every) => {
                if self.last_line.elapsed() >= every {
                    self.last_line = Instant::now();
                    let (msg, _) = self.status(time_s, steps);
                    eprintln!("[{}] {msg}", self.stage);
                }
            }
            ProgressMode::Silent => {}
        }
    }

    fn resume_from(&mut self, time_s: f64, steps: u64) {
        self.base = Some((time_s, steps, Instant::now()));
    }

    fn note(&mut self, text: &str) {
        match (&self.bar, self.mode) {
            (Some(bar), ProgressMode::Bar) => bar.println(text),
            (_, ProgressMode::Silent) => {}
            _ => {
                eprintln!("{text}");
                let _ = std::io::stderr().flush();
            }
        }
    }

    fn end(&mut self, time_s: f64, steps: u64) {
        let wall = self.started.elapsed().as_secs_f64();
        // A resumed stage started at its saved step: its speed counts its own steps.
        let own = steps.saturating_sub(self.base.map_or(0, |(_, n, _)| n));
        let resumed =
            if own == steps { String::new() } else { format!(", {own} of them in this run") };
        let line = format!(
            "[{}] done: t = {time_s:.4} s, {steps} steps{resumed} in {wall:.1} s wall ({:.1} steps/s)",
            self.stage,
            if wall > 0.0 { own as f64 / wall } else { 0.0 }
        );
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        if self.mode != ProgressMode::Silent {
            eprintln!("{line}");
        }
    }
}
