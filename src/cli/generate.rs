//! `flexmogen generate`: a project file or a prompt through the app's own generation path, written
//! on the model skeleton or on a character.

use super::write_motion;
use flexmogen::io::MotionFormat;

/// What `flexmogen generate` is asked for: a project file, or a prompt with an optional style.
pub struct GenerateArgs {
    pub project: Option<std::path::PathBuf>,
    pub text: Option<String>,
    pub style: Option<std::path::PathBuf>,
    pub frames: Option<usize>,
    pub out: std::path::PathBuf,
    pub seed: Option<u64>,
    pub steps: Option<usize>,
    pub w_content: Option<f32>,
    pub w_style: Option<f32>,
    pub manner_weight: Option<f32>,
    pub model: Option<std::path::PathBuf>,
    /// False turns the foot-contact cleanup off even where the project has it on.
    pub foot_lock: bool,
    /// Export on this character's skeleton (`io::retarget::onto`).
    pub character: Option<std::path::PathBuf>,
    /// Print the cold run's breakdown on stderr.
    pub timings: bool,
}

/// `flexmogen generate`: the app's code path (project → compile → worker → model), with a
/// progress bar on stderr. Returns the confirmation line.
pub fn generate(a: &GenerateArgs) -> anyhow::Result<String> {
    use anyhow::Context;
    use flexmogen::inference::score::{ClipScoreInput, StyleInterval, TextInterval};
    use flexmogen::inference::worker::{JobEvent, JobInput, JobRequest, PreviewEvery, Worker};
    let mut clock = Timings::new(a.timings);
    MotionFormat::from_path(&a.out)?;
    // A bad output path is reported now, not after the whole generation.
    flexmogen::io::check_writable(&a.out)?;
    // A character that cannot take the motion is refused before the generation, not after it.
    let character = a
        .character
        .as_deref()
        .map(flexmogen::io::retarget::Character::load)
        .transpose()?;
    let mut job = match (&a.project, &a.text) {
        (Some(p), None) => {
            if a.style.is_some() || a.frames.is_some() {
                anyhow::bail!("--style and --frames go with --text; a project sets its own");
            }
            let tl = flexmogen::timeline::project::load(p)?;
            tl.compile().job()
        }
        (None, Some(prompt)) => {
            let frames = a
                .frames
                .context("--text needs --frames N (30 frames = 1 s)")?;
            let max = flexmogen::motion::MAX_FRAMES as usize;
            if frames == 0 || frames > max {
                anyhow::bail!("--frames {frames} outside 1..={max} (one hour at 30 fps)");
            }
            let end = frames as i64;
            let input = ClipScoreInput {
                frames,
                text: vec![TextInterval {
                    start: 0,
                    end,
                    prompt: prompt.clone(),
                    blend_in: 0,
                }],
                style: a
                    .style
                    .iter()
                    .map(|s| StyleInterval {
                        start: 0,
                        end,
                        code: s.clone(),
                        strength: 1.0,
                        blend_in: 0,
                    })
                    .collect(),
                ..Default::default()
            };
            JobRequest {
                input: JobInput::Clips(input),
                sampler: Default::default(),
                preview_every: PreviewEvery::Never,
                regenerate: None,
            }
        }
        (Some(_), Some(_)) => anyhow::bail!("give either PROJECT.json or --text, not both"),
        (None, None) => anyhow::bail!("give PROJECT.json or --text \"...\" --frames N"),
    };
    job.preview_every = PreviewEvery::Never;
    let s = &mut job.sampler;
    s.seed = a.seed.unwrap_or(s.seed);
    s.steps = a
        .steps
        .map_or(s.steps, |n| u32::try_from(n).unwrap_or(u32::MAX));
    s.w_content = a.w_content.unwrap_or(s.w_content);
    s.w_style = a.w_style.unwrap_or(s.w_style);
    s.manner_weight = a.manner_weight.unwrap_or(s.manner_weight);
    s.foot_lock &= a.foot_lock;
    s.validate()
        .map_err(|e| anyhow::anyhow!("sampler settings: {e}"))?;

    if let Some(m) = &a.model {
        // An explicit model that is not there is a mistake, not a reason for random weights.
        if !m.join("config.json").is_file() {
            anyhow::bail!(
                "--model {}: no model there (config.json missing)",
                m.display()
            );
        }
    }
    let dir = a.model.clone().unwrap_or_else(|| {
        flexmogen::model::assets_dir()
            .join("models")
            .join("default")
    });
    clock.lap("arguments, character and project");
    let (m, line) = flexmogen::inference::load_model(&dir).map_err(anyhow::Error::msg)?;
    clock.lap("model loaded");
    if m.is_random_init() {
        eprintln!("warning: {line}");
    } else {
        eprintln!("using {line}");
    }
    let text = flexmogen::model::text::TextEncoder::load(
        flexmogen::model::text::TextEncoder::default_dir(),
    )?;
    clock.lap("text encoder loaded");
    let worker = Worker::spawn(std::sync::Arc::new(m), text);
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(job.sampler.steps as u64),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps  {elapsed}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message("denoising");
    let last = worker.start(job).wait(|e| {
        if let JobEvent::Progress { step, .. } = e {
            bar.set_position(*step as u64);
        }
    });
    bar.finish_and_clear();
    clock.lap("generated (references, prompts, sampling, decode, foot cleanup)");
    let result = match last {
        JobEvent::Done { motion, .. } => {
            let on = match &character {
                Some(c) => {
                    let format = MotionFormat::from_path(&a.out)?;
                    flexmogen::io::export_on_character(&a.out, format, &motion, c)?;
                    format!("on the character {}", c.path.display())
                }
                None => {
                    write_motion(&a.out, &motion)?;
                    "on the model skeleton".to_string()
                }
            };
            Ok(format!(
                "wrote {}: {} frames at {} fps {on}",
                a.out.display(),
                motion.num_frames(),
                motion.fps
            ))
        }
        JobEvent::Failed(e) => Err(e.into()),
        other => Err(anyhow::anyhow!("generation ended unexpectedly: {other:?}")),
    };
    clock.lap("written");
    clock.report();
    result
}

/// `--timings`: the wall time of each phase of one run, from the process start.
struct Timings {
    on: bool,
    last: std::time::Instant,
    laps: Vec<(&'static str, f64)>,
}

impl Timings {
    fn new(on: bool) -> Self {
        let mut t = Timings {
            on,
            last: std::time::Instant::now(),
            laps: Vec::new(),
        };
        // From the process start (Linux), so the dynamic loading and argument parsing count too;
        // read only when asked for.
        if let Some(s) = on.then(process_age_seconds).flatten() {
            t.laps.push(("process start to main", s));
        }
        t
    }

    fn lap(&mut self, what: &'static str) {
        let now = std::time::Instant::now();
        self.laps
            .push((what, now.duration_since(self.last).as_secs_f64()));
        self.last = now;
    }

    fn report(&self) {
        if !self.on {
            return;
        }
        let total: f64 = self.laps.iter().map(|(_, s)| s).sum();
        for (what, s) in &self.laps {
            eprintln!("{:>8.1} ms  {what}", s * 1000.0);
        }
        eprintln!("{:>8.1} ms  total", total * 1000.0);
    }
}

/// Seconds since this process started, from `/proc/self/stat` (field 22, in clock ticks) and the
/// system's uptime; `None` where either cannot be read.
fn process_age_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let start_ticks: f64 = after.split_whitespace().nth(19)?.parse().ok()?;
    let uptime: f64 = std::fs::read_to_string("/proc/uptime")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    // SAFETY: sysconf with a valid name has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (hz > 0.0).then(|| (uptime - start_ticks / hz).max(0.0))
}
