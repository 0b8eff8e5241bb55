//! A job's own log: the warnings of its scene (RIB warnings, unsupported features), frame
//! starts and ends, failed buckets, blocklisted workers and the error that ended it, so that a
//! client sees them (`GetJob`, `WatchJob`, `reyes job`, `reyes logs ID --follow`) and not only
//! the master's operator.
//!
//! Bounded per job: past [`MAX_LINES`] the oldest lines are dropped (their numbers stay used, so
//! a follower can tell a gap), and each line is cut at [`MAX_LINE_BYTES`].

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Most lines kept per job.
pub const MAX_LINES: usize = 500;
/// Longest line kept (bytes; a worker's failure text is not trusted to be short).
pub const MAX_LINE_BYTES: usize = 2000;
/// Warnings and errors `GetJob` shows (the most recent).
pub const MAX_SHOWN_WARNINGS: usize = 50;

/// How bad a line is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Level {
    /// Progress worth telling (a frame started or ended).
    Info,
    /// Something the user should look at; the job goes on.
    Warning,
    /// What ended the job.
    Error,
}

/// One line.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Line {
    /// Number in the job's log, from 1.
    pub seq: u64,
    /// When (ms since the Unix epoch).
    pub time_ms: u64,
    /// Level.
    pub level: Level,
    /// Text.
    pub text: String,
}

/// A job's bounded log, as stored.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct JobLog {
    lines: VecDeque<Line>,
    /// Lines ever added (the last seq).
    written: u64,
}

impl JobLog {
    /// Adds a line and returns it (for the job's watchers).
    pub fn push(&mut self, level: Level, text: &str, time_ms: u64) -> Line {
        self.written += 1;
        let line = Line { seq: self.written, time_ms, level, text: crate::manager::truncate(text, MAX_LINE_BYTES) };
        if self.lines.len() == MAX_LINES {
            self.lines.pop_front();
        }
        self.lines.push_back(line.clone());
        line
    }

    /// Puts back a line kept elsewhere (the journal's, after a restart): only the next one in
    /// order, so a line is never kept twice.
    pub fn restore(&mut self, line: Line) {
        if line.seq != self.written + 1 {
            return;
        }
        self.written = line.seq;
        if self.lines.len() == MAX_LINES {
            self.lines.pop_front();
        }
        self.lines.push_back(line);
    }

    /// Lines kept, oldest first.
    pub fn lines(&self) -> impl Iterator<Item = &Line> {
        self.lines.iter()
    }

    /// Lines ever added.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// The most recent warnings and errors, oldest first, as `warning: …` / `error: …`.
    pub fn warnings(&self) -> Vec<String> {
        let mut shown: Vec<String> =
            self.lines.iter().rev().filter(|l| l.level != Level::Info).take(MAX_SHOWN_WARNINGS).map(|l| format!("{}: {}", level_name(l.level), l.text)).collect();
        shown.reverse();
        shown
    }
}

/// Lower-case name of a level.
pub fn level_name(l: Level) -> &'static str {
    match l {
        Level::Info => "info",
        Level::Warning => "warning",
        Level::Error => "error",
    }
}

/// A line on the wire.
pub fn to_proto(job: &str, l: &Line) -> reyes_proto::v1::JobLogLine {
    use reyes_proto::v1::LogLevel;
    let level = match l.level {
        Level::Info => LogLevel::Info,
        Level::Warning => LogLevel::Warning,
        Level::Error => LogLevel::Error,
    };
    reyes_proto::v1::JobLogLine { seq: l.seq, time_ms: l.time_ms, level: level as i32, text: l.text.clone(), job_id: job.to_string() }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn the_log_keeps_its_last_lines_and_counts_the_dropped_ones() {
        let mut log = JobLog::default();
        for k in 0..(MAX_LINES + 10) {
            log.push(if k % 2 == 0 { Level::Info } else { Level::Warning }, &format!("line {k}"), 0);
        }
        assert_eq!(log.lines().count(), MAX_LINES);
        assert_eq!(log.written(), (MAX_LINES + 10) as u64);
        assert_eq!(log.lines().next().unwrap().seq, 11, "the first 10 were dropped");
        let w = log.warnings();
        assert_eq!(w.len(), MAX_SHOWN_WARNINGS);
        assert_eq!(w.last().unwrap(), &format!("warning: line {}", MAX_LINES + 9));
    }

    #[test]
    fn a_long_line_is_cut() {
        let mut log = JobLog::default();
        let l = log.push(Level::Error, &"é".repeat(MAX_LINE_BYTES), 0);
        assert!(l.text.len() <= MAX_LINE_BYTES);
    }
}
