//! The sampler settings of one generation: what a project saves, an edit sets, the command line
//! overrides and a job runs. One type and one check for all of them.

use super::diffusion::Guidance;
pub use super::diffusion::DEFAULT_STEPS;

/// Most DDIM steps a generation may ask for (the schedule has 1000 training steps).
pub const MAX_STEPS: u32 = 1000;

/// The manner term's weight in new projects, the CLI and the app (docs/EVAL.md has its measurement).
pub const DEFAULT_MANNER_WEIGHT: f32 = 1.0;

/// DDIM steps, CFG weights w_c and w_s, seed and the foot cleanup (DESIGN.md's project fields).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplerSettings {
    pub steps: u32,
    pub w_content: f32,
    pub w_style: f32,
    pub seed: u64,
    /// Pin planted feet and correct the root path after sampling (`motion::foot_lock`).
    pub foot_lock: bool,
    /// Weight of the training-free manner term (`inference::manner`): each reference's posture
    /// statistics imposed on the parts it styles (0 = off, 1 = all the way).
    pub manner_weight: f32,
}

impl Default for SamplerSettings {
    fn default() -> Self {
        SamplerSettings {
            steps: DEFAULT_STEPS,
            w_content: Guidance::RECOMMENDED.w_content,
            w_style: Guidance::RECOMMENDED.w_style,
            seed: 0,
            foot_lock: true,
            manner_weight: DEFAULT_MANNER_WEIGHT,
        }
    }
}

impl SamplerSettings {
    /// Steps in `1..=MAX_STEPS` and finite guidance weights; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(format!("steps {} outside 1..={MAX_STEPS}", self.steps));
        }
        if !(self.w_content.is_finite() && self.w_style.is_finite()) {
            return Err(format!(
                "guidance weights must be finite numbers (w_c {}, w_s {})",
                self.w_content, self.w_style
            ));
        }
        if !(self.manner_weight.is_finite() && (0.0..=4.0).contains(&self.manner_weight)) {
            return Err(format!(
                "manner weight {} outside 0..=4",
                self.manner_weight
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_names_the_bad_field() {
        assert!(SamplerSettings::default().validate().is_ok());
        let steps = |steps| {
            SamplerSettings {
                steps,
                ..Default::default()
            }
            .validate()
        };
        assert!(steps(0).unwrap_err().contains("steps 0"));
        assert!(steps(MAX_STEPS + 1)
            .unwrap_err()
            .contains("outside 1..=1000"));
        assert!(steps(MAX_STEPS).is_ok());
        let w = SamplerSettings {
            w_style: f32::NAN,
            ..Default::default()
        };
        assert!(w.validate().unwrap_err().contains("w_s NaN"));
    }
}
