//! Playback runs on wall time: the frame shown depends only on elapsed time × speed at the clip's
//! 30 fps, however the UI frames are spaced.

use flexmogen::viewport::playback::{Playback, MAX_SPEED, MIN_SPEED};

/// Speeds as exact fractions (numerator, denominator) so the expected frame is integer maths.
const SPEEDS: [(u64, u64); 5] = [(1, 4), (1, 2), (1, 1), (3, 2), (2, 1)];

#[test]
fn advancing_at_60hz_accumulates_frames_at_every_speed() {
    for (num, den) in SPEEDS {
        let frames = 1000;
        let mut p = Playback::new(frames, 30.0);
        p.set_speed(num as f32 / den as f32);
        for step in 1..=600u64 {
            let f = p.advance(1.0 / 60.0);
            // step/60 s × speed × 30 fps = step × speed / 2 frames.
            let expected = (step * num / (2 * den)) as usize;
            assert_eq!(f, expected, "speed {num}/{den} after {step} steps");
        }
    }
}

#[test]
fn uneven_ui_frames_give_the_same_clip_time() {
    // A stuttering UI (7 ms, 33 ms, 16 ms, …) must not speed up or slow down the clip.
    let dts = [0.007, 0.033, 0.016, 0.05, 0.0011, 0.02];
    for (num, den) in SPEEDS {
        let speed = num as f64 / den as f64;
        let mut p = Playback::new(10_000, 30.0);
        p.set_speed(speed as f32);
        let mut t = 0.0;
        for i in 0..900 {
            let dt = dts[i % dts.len()];
            t += dt;
            let f = p.advance(dt);
            let expected = (t * speed * 30.0 + 1e-6).floor() as usize;
            assert_eq!(f, expected, "speed {speed} at t = {t}");
        }
    }
}

#[test]
fn frame_rate_of_the_ui_does_not_matter() {
    for hz in [24.0, 30.0, 60.0, 144.0] {
        let mut p = Playback::new(10_000, 30.0);
        for _ in 0..(hz as usize * 4) {
            p.advance(1.0 / hz);
        }
        assert_eq!(p.frame(), 120, "{hz} Hz UI for 4 s shows frame 120");
    }
}

#[test]
fn loops_wrap_and_one_shots_stop() {
    let mut p = Playback::new(90, 30.0); // 3 s
    p.advance(3.5);
    assert_eq!(p.frame(), 15);
    assert!(p.playing);
    for _ in 0..(30 * 60) {
        p.advance(1.0 / 60.0);
    }
    // 3.5 s + 30 s = 33.5 s ≡ 0.5 s in a 3 s loop.
    assert_eq!(p.frame(), 15);

    let mut once = Playback::new(90, 30.0);
    once.looping = false;
    once.advance(10.0);
    assert_eq!(once.frame(), 89);
    assert!(!once.playing);
    once.toggle();
    assert!(once.playing);
    assert_eq!(once.frame(), 0, "play after the end restarts");
}

#[test]
fn paused_does_not_advance_and_speed_is_clamped() {
    let mut p = Playback::new(100, 30.0);
    p.playing = false;
    assert_eq!(p.advance(1.0), 0);
    p.set_speed(10.0);
    assert_eq!(p.speed, MAX_SPEED);
    p.set_speed(0.0);
    assert_eq!(p.speed, MIN_SPEED);
    p.seek(500);
    assert_eq!(p.frame(), 99);
}
