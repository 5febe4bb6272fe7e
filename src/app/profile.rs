//! `--profile-ui`: how long frames take while the app works, so "the UI never blocks" is a number.
//! Records each frame's build time (inside `Studio::ui`) and the interval between frames (build plus
//! the wgpu paint, the viewport included; while playing the window repaints continuously, so this is
//! what a frame costs; otherwise it includes waits for events), split by whether a generation is
//! running, and the gaps between denoising previews. With `FLEXMOGEN_INPUT_LOG=FILE` every frame that
//! handled a click or a key press appends the wall-clock time its build ended (Unix milliseconds) and
//! whether a generation was running, so a
//! script that logs when it sent each input gets the latency from input to the frame that answers it
//! (`scripts/profile_ui.sh` with `CLICK_EVERY`). Profiling changes nothing the app does.

use eframe::egui;
use std::time::Instant;

#[derive(Debug, Default)]
struct Series {
    ms: Vec<f32>,
}

impl Series {
    fn push(&mut self, ms: f32) {
        // Bounded: an hour at 60 fps is 216 k samples; keep the newest 100 k.
        if self.ms.len() >= 100_000 {
            self.ms.drain(..50_000);
        }
        self.ms.push(ms);
    }

    /// The `q` quantile (0..=1), nearest rank.
    fn quantile(&self, q: f64) -> Option<f32> {
        if self.ms.is_empty() {
            return None;
        }
        let mut v = self.ms.clone();
        v.sort_by(f32::total_cmp);
        let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        Some(v[i])
    }

    fn line(&self, what: &str) -> String {
        match (self.quantile(0.5), self.quantile(0.99), self.quantile(1.0)) {
            (Some(a), Some(b), Some(c)) => format!(
                "{what}: median {a:.1} ms, p99 {b:.1} ms, max {c:.1} ms ({} frames)",
                self.ms.len()
            ),
            _ => format!("{what}: no frames"),
        }
    }
}

/// Frame statistics of one app session.
#[derive(Debug, Default)]
pub struct UiProfile {
    build_busy: Series,
    interval_busy: Series,
    build_idle: Series,
    interval_idle: Series,
    preview_gaps: Series,
    last_frame: Option<Instant>,
    last_preview: Option<Instant>,
    /// The preview slot's version last seen, to notice a new preview.
    seen_version: u64,
}

impl UiProfile {
    /// One frame: its build time, whether a generation was running, and whether it handled a click
    /// or a key press (logged to `FLEXMOGEN_INPUT_LOG` when set).
    pub fn frame(&mut self, started: Instant, build_ms: f32, generating: bool, input: bool) {
        let interval = self
            .last_frame
            .map(|t| started.duration_since(t).as_secs_f32() * 1000.0);
        self.last_frame = Some(started);
        let (b, i) = if generating {
            (&mut self.build_busy, &mut self.interval_busy)
        } else {
            (&mut self.build_idle, &mut self.interval_idle)
        };
        b.push(build_ms);
        if let Some(ms) = interval {
            i.push(ms);
        }
        if !generating {
            self.last_preview = None;
        }
        if input {
            log_input(generating);
        }
    }

    /// The preview slot's version this frame; a change during a generation is a preview arriving.
    pub fn preview(&mut self, version: u64, generating: bool, now: Instant) {
        if version == self.seen_version {
            return;
        }
        self.seen_version = version;
        if generating {
            if let Some(t) = self.last_preview {
                self.preview_gaps
                    .push(now.duration_since(t).as_secs_f32() * 1000.0);
            }
            self.last_preview = Some(now);
        }
    }

    pub fn report(&self) -> String {
        [
            self.build_busy.line("frame build while generating"),
            self.interval_busy.line("frame interval while generating"),
            self.build_idle.line("frame build while idle"),
            self.interval_idle.line("frame interval while idle"),
            self.preview_gaps.line("gap between previews"),
        ]
        .join("\n")
    }
}

/// Whether this frame handled a click or a key press.
pub fn handled_input(ctx: &egui::Context) -> bool {
    ctx.input(|i| {
        i.events.iter().any(|e| {
            matches!(
                e,
                egui::Event::PointerButton { pressed: true, .. }
                    | egui::Event::Key { pressed: true, .. }
            )
        })
    })
}

/// Appends the time now (Unix milliseconds) and whether a generation is running (1 or 0), one line per
/// input frame, to `FLEXMOGEN_INPUT_LOG`, if set: profiling only, a few bytes per click.
fn log_input(generating: bool) {
    use std::io::Write;
    static PATH: std::sync::OnceLock<Option<std::path::PathBuf>> = std::sync::OnceLock::new();
    let Some(path) = PATH.get_or_init(|| std::env::var_os("FLEXMOGEN_INPUT_LOG").map(Into::into))
    else {
        return;
    };
    let ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
    {
        let _ = writeln!(f, "{ms} {}", u8::from(generating));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn quantiles_and_preview_gaps() {
        let mut s = Series::default();
        for i in 1..=100 {
            s.push(i as f32);
        }
        assert_eq!(s.quantile(0.5), Some(50.0));
        assert_eq!(s.quantile(0.99), Some(99.0));
        assert_eq!(s.quantile(1.0), Some(100.0));

        let mut p = UiProfile::default();
        let t0 = Instant::now();
        p.preview(1, true, t0);
        p.preview(1, true, t0 + Duration::from_millis(100)); // same version: nothing new
        p.preview(2, true, t0 + Duration::from_millis(200));
        assert_eq!(p.preview_gaps.ms, vec![200.0]);
    }
}

/// Ring buffer of UI frame times, allocated once.
#[derive(Debug)]
pub struct FrameTimes {
    ms: [f32; 120],
    n: usize,
}

impl Default for FrameTimes {
    fn default() -> Self {
        FrameTimes {
            ms: [0.0; 120],
            n: 0,
        }
    }
}

impl FrameTimes {
    pub fn push(&mut self, ms: f32) {
        self.ms[self.n % self.ms.len()] = ms;
        self.n += 1;
    }
    pub fn median(&self) -> Option<f32> {
        let k = self.n.min(self.ms.len());
        if k == 0 {
            return None;
        }
        let mut v = self.ms;
        let s = &mut v[..k];
        s.sort_by(f32::total_cmp);
        Some(s[k / 2])
    }
}
