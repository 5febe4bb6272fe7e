//! The status bar's message log and the toasts that show its errors.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Severity {
    Info,
    Error,
}

/// The status bar's message log (errors red, confirmations plain).
#[derive(Debug, Default)]
pub struct StatusLog {
    pub messages: Vec<(Severity, String)>,
    /// Messages before this index are from before the user's last successful edit: an old error is
    /// then no longer shown in red, since the work went on.
    acknowledged: usize,
    /// Errors not yet shown as toasts.
    unseen_errors: Vec<String>,
    /// When each message came, so the status line lets old news go ([`STATUS_SECONDS`]).
    times: Vec<std::time::Instant>,
}

/// How long the status line shows a message: an error stays until the user's next successful edit
/// and this long after it came.
pub const STATUS_SECONDS: f64 = 10.0;

/// An error shown in a box over the viewport's corner until it expires or is dismissed, so it is
/// seen even when later messages take the status line.
#[derive(Clone, Debug)]
pub struct Toast {
    pub text: String,
    /// UI time it appeared (it expires [`TOAST_SECONDS`] later, unless hovered).
    pub since: f64,
}

pub const TOAST_SECONDS: f64 = 8.0;
pub(super) const MAX_TOASTS: usize = 3;

impl StatusLog {
    pub fn info(&mut self, m: impl Into<String>) {
        self.push(Severity::Info, m.into());
    }
    pub fn error(&mut self, m: impl Into<String>) {
        let m = m.into();
        self.unseen_errors.push(m.clone());
        self.push(Severity::Error, m);
    }

    /// Errors since the last call (each becomes a toast once).
    pub fn take_unseen_errors(&mut self) -> Vec<String> {
        std::mem::take(&mut self.unseen_errors)
    }
    fn push(&mut self, s: Severity, m: String) {
        self.messages.push((s, m));
        self.times.push(std::time::Instant::now());
        if self.messages.len() > 50 {
            self.messages.remove(0);
            self.times.remove(0);
            self.acknowledged = self.acknowledged.saturating_sub(1);
        }
    }

    /// What the status line shows at `now`: the last message while it is news (younger than
    /// [`STATUS_SECONDS`], or an error not yet acknowledged), and how long until that changes.
    pub fn shown_at(
        &self,
        now: std::time::Instant,
    ) -> (Option<&(Severity, String)>, Option<std::time::Duration>) {
        let (Some(last), Some(&at)) = (self.messages.last(), self.times.last()) else {
            return (None, None);
        };
        let ttl = std::time::Duration::from_secs_f64(STATUS_SECONDS);
        let age = now.saturating_duration_since(at);
        if last.0 == Severity::Error && !self.last_is_acknowledged() {
            return (Some(last), None);
        }
        match ttl.checked_sub(age) {
            Some(left) if !left.is_zero() => (Some(last), Some(left)),
            _ => (None, None),
        }
    }

    /// The user went on working: every message so far is acknowledged.
    pub fn acknowledge(&mut self) {
        self.acknowledged = self.messages.len();
    }

    /// The last message is from before the last successful edit.
    pub fn last_is_acknowledged(&self) -> bool {
        !self.messages.is_empty() && self.acknowledged >= self.messages.len()
    }
    pub fn last(&self) -> Option<&(Severity, String)> {
        self.messages.last()
    }
}
