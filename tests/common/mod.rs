//! Helpers shared by the app's UI tests.

use egui_kittest::Harness;
use flexmogen::app::Studio;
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
