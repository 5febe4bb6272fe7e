//! Helpers shared by the integration tests: a deterministic text embedder, and stepping the app's UI.

use egui_kittest::Harness;
use flexmogen::app::Studio;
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
