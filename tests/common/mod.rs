//! Helpers shared by the integration tests: a deterministic text embedder, and stepping the app's UI.

use egui_kittest::Harness;
use flexmogen::app::generation::SimulatedBackend;
use flexmogen::app::{AppConfig, Studio};
use flexmogen::inference::score::TextEmbedder;
use flexmogen::model::text::{TextEmbedding, TEXT_DIM};
use std::time::{Duration, Instant};

/// Step `h` until `done` holds (background threads: library checks, saves, loads, generation);
/// panics naming `what` after `limit`.
pub fn wait_until(
    h: &mut Harness<'static, Studio>,
    what: &str,
    limit: Duration,
    done: impl Fn(&Studio) -> bool,
) {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        h.step();
        if done(h.state()) {
            h.step();
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("timed out waiting for {what}");
}

/// Deterministic stand-in for MiniLM: a one-hot-ish vector from the prompt's bytes ([`fake_embedding`]).
/// Records every call, so tests can see what was embedded and when.
#[derive(Default)]
pub struct FakeText {
    pub calls: Vec<Vec<String>>,
}

pub fn fake_embedding(prompt: &str) -> TextEmbedding {
    let mut e = [0.0; TEXT_DIM];
    let h = prompt
        .bytes()
        .fold(17usize, |h, b| h.wrapping_mul(31).wrapping_add(b as usize));
    e[h % TEXT_DIM] = 1.0;
    e[(h / 7) % TEXT_DIM] += 0.5;
    e
}

impl TextEmbedder for FakeText {
    fn embed(&mut self, prompts: &[&str]) -> anyhow::Result<Vec<TextEmbedding>> {
        self.calls
            .push(prompts.iter().map(|p| p.to_string()).collect());
        Ok(prompts.iter().map(|p| fake_embedding(p)).collect())
    }
}

/// The app with the stand-in generator and the shipped assets; nothing kept between starts.
pub fn app_config() -> AppConfig {
    let mut c = AppConfig::new(Box::new(SimulatedBackend {
        step_time: Duration::from_millis(1),
    }));
    c.assets_dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets");
    c
}

/// A 1280 × 800 window on `s`.
pub fn window(s: Studio) -> Harness<'static, Studio> {
    Harness::builder()
        .with_size([1280.0, 800.0])
        .with_step_dt(1.0 / 60.0)
        .build_ui_state(|ui, s: &mut Studio| s.ui(ui), s)
}

/// A window on the app of `c`, generating only when asked.
pub fn app_window(c: AppConfig) -> Harness<'static, Studio> {
    let mut s = Studio::new(c);
    s.generation.auto = false;
    window(s)
}
