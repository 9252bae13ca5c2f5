//! The crate's log: one global sink with a level, set by the host (C ABI) or the CLI.
//!
//! Without a sink nothing is printed: a library inside a game must not write to stderr on its own.

use parking_lot::RwLock;

/// Severity of a log message (values match `STDGEN_LOG_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u32)]
pub enum Level {
    /// Failures the caller will also see as an error.
    Error = 1,
    /// Something is off but the call goes on (e.g. a validation message, a clamped setting).
    Warn = 2,
    /// Progress and summaries.
    Info = 3,
    /// Details for debugging.
    Debug = 4,
}

type Sink = Box<dyn Fn(Level, &str) + Send + Sync>;

static SINK: RwLock<Option<(Level, Sink)>> = RwLock::new(None);

/// Installs `sink` for messages at `max_level` or more severe; `None` removes it.
pub fn set_sink(max_level: Level, sink: Option<Sink>) {
    *SINK.write() = sink.map(|s| (max_level, s));
}

/// Sends `msg` to the sink if one is installed and `level` passes its filter.
pub fn log(level: Level, msg: &str) {
    if let Some((max, sink)) = SINK.read().as_ref() {
        if level <= *max {
            sink(level, msg);
        }
    }
}

/// Whether a message at `level` would be delivered (to skip formatting otherwise).
pub fn enabled(level: Level) -> bool {
    SINK.read().as_ref().is_some_and(|(max, _)| level <= *max)
}

/// Logs a formatted message at a level: `log!(Warn, "x = {}", x)`.
#[macro_export]
macro_rules! log {
    ($lvl:ident, $($arg:tt)*) => {
        if $crate::log::enabled($crate::log::Level::$lvl) {
            $crate::log::log($crate::log::Level::$lvl, &format!($($arg)*));
        }
    };
}
