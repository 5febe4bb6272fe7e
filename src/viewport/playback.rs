//! Time control for previewing a clip: plain state advanced by real elapsed time, so playback runs
//! at the clip's rate whatever the UI frame rate is. No egui here; widgets only mutate it.

/// Slowest and fastest playback rates offered.
pub const MIN_SPEED: f32 = 0.25;
pub const MAX_SPEED: f32 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct Playback {
    pub playing: bool,
    /// Rate multiplier, kept within [`MIN_SPEED`, `MAX_SPEED`] by [`Playback::set_speed`].
    pub speed: f32,
    pub looping: bool,
    /// Seconds from the first frame. f64 so hours of looping do not drift.
    pub time: f64,
    /// Clip frame rate (the model's data is 30 fps).
    pub fps: f32,
    pub frames: usize,
}

impl Playback {
    pub fn new(frames: usize, fps: f32) -> Playback {
        Playback {
            playing: true,
            speed: 1.0,
            looping: true,
            time: 0.0,
            fps: if fps > 0.0 {
                fps
            } else {
                crate::motion::FPS as f32
            },
            frames,
        }
    }

    pub fn set_speed(&mut self, speed: f32) {
        self.speed = speed.clamp(MIN_SPEED, MAX_SPEED);
    }

    /// Length of the clip in seconds (the last frame is shown for one frame period).
    pub fn duration(&self) -> f64 {
        self.frames as f64 / self.fps as f64
    }

    /// Frame shown at the current time.
    pub fn frame(&self) -> usize {
        if self.frames == 0 {
            return 0;
        }
        // Small epsilon: 1/30 s added 30 times must land exactly on frame 30, not 29.
        let f = (self.time * self.fps as f64 + 1e-6).floor() as usize;
        f.min(self.frames - 1)
    }

    pub fn seek(&mut self, frame: usize) {
        self.time = frame.min(self.frames.saturating_sub(1)) as f64 / self.fps as f64;
    }

    pub fn toggle(&mut self) {
        if !self.playing && !self.looping && self.frame() + 1 >= self.frames {
            self.time = 0.0; // play again from the start after a one-shot finished
        }
        self.playing = !self.playing;
    }

    /// Advance by `dt` seconds of wall time and return the frame to show. Wraps when looping;
    /// otherwise stops on the last frame.
    pub fn advance(&mut self, dt: f64) -> usize {
        if self.playing && self.frames > 0 && dt > 0.0 {
            self.time += dt * self.speed.clamp(MIN_SPEED, MAX_SPEED) as f64;
            let dur = self.duration();
            if self.time >= dur {
                if self.looping {
                    self.time = self.time.rem_euclid(dur);
                } else {
                    self.time = (self.frames - 1) as f64 / self.fps as f64;
                    self.playing = false;
                }
            }
        }
        self.frame()
    }
}

/// Onion skin: which neighbouring frames to draw as ghosts.
#[derive(Clone, Debug, PartialEq)]
pub struct Ghosts {
    pub enabled: bool,
    pub past: usize,
    pub future: usize,
    /// Frames between ghosts (10 frames = a third of a second at 30 fps).
    pub stride: usize,
}

impl Default for Ghosts {
    fn default() -> Self {
        Ghosts {
            enabled: true,
            past: 3,
            future: 3,
            stride: 10,
        }
    }
}

/// One ghost to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GhostFrame {
    pub frame: usize,
    /// 1 for the ghost nearest the current frame, falling towards 0 for the farthest.
    pub weight: f32,
    pub past: bool,
}

impl Ghosts {
    /// Ghost frames around `current` in a clip of `frames` frames; ghosts outside the clip are
    /// dropped (not wrapped: a ghost from the other end of a loop would be misleading).
    pub fn select(&self, current: usize, frames: usize) -> Vec<GhostFrame> {
        if !self.enabled || self.stride == 0 || frames == 0 {
            return Vec::new();
        }
        let weight = |k: usize, n: usize| 1.0 - (k - 1) as f32 / n.max(1) as f32;
        let mut out = Vec::new();
        for k in 1..=self.past {
            let Some(f) = current.checked_sub(k * self.stride) else {
                break;
            };
            out.push(GhostFrame {
                frame: f,
                weight: weight(k, self.past),
                past: true,
            });
        }
        for k in 1..=self.future {
            let f = current + k * self.stride;
            if f >= frames {
                break;
            }
            out.push(GhostFrame {
                frame: f,
                weight: weight(k, self.future),
                past: false,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ghosts_stay_inside_the_clip() {
        let g = Ghosts::default();
        let sel = g.select(5, 100);
        assert!(sel.iter().all(|s| !s.past && s.frame < 100));
        assert_eq!(sel.len(), 3);
        assert!(Ghosts {
            enabled: false,
            ..g.clone()
        }
        .select(50, 100)
        .is_empty());
        let mid = g.select(50, 100);
        let frames: Vec<usize> = mid.iter().map(|s| s.frame).collect();
        assert_eq!(frames, vec![40, 30, 20, 60, 70, 80]);
        assert_eq!(mid[0].weight, 1.0);
    }
}
