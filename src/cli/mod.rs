//! Command logic behind `flexmogen inspect` and `flexmogen convert`; `main.rs` only parses
//! arguments. Every failure comes back as an `IoError`, which names the file.

pub mod eval;
mod generate;

pub use generate::{generate, GenerateArgs};

use flexmogen::io::bvh::{self, BvhClip};
use flexmogen::io::retarget::{self, RetargetReport};
use flexmogen::io::{IoError, MotionFormat};
use serde::Serialize;
use std::path::Path;

/// What `inspect` prints, as text or JSON.
#[derive(Serialize)]
pub struct Inspection {
    pub file: String,
    pub frames: usize,
    pub fps: f32,
    pub duration_s: f32,
    pub joints: Vec<JointInfo>,
    /// The mapping onto the model skeleton, when the skeleton can be mapped.
    pub retarget: Option<RetargetReport>,
    /// Why it cannot be mapped, otherwise.
    pub retarget_error: Option<String>,
}

#[derive(Serialize)]
pub struct JointInfo {
    pub name: String,
    pub parent: Option<String>,
    pub channels: usize,
    /// Rotation channel order as written in the file, e.g. `ZXY`.
    pub order: String,
    pub position: bool,
}

/// A BVH file, or a .gltf/.glb file's skeleton and first animation.
pub fn inspect(path: &Path) -> Result<Inspection, IoError> {
    let gltf = matches!(
        MotionFormat::from_path(path),
        Ok(MotionFormat::Glb | MotionFormat::Gltf)
    );
    let (motion, channels) = if gltf {
        let motion = flexmogen::io::gltf_read::read_file(path)?;
        // glTF animates rotations as quaternions; a joint "has position" when its translation moves.
        let moves: Vec<bool> = (0..motion.num_joints())
            .map(|j| {
                (0..motion.num_frames()).any(|f| {
                    (motion.translations(f)[j] - motion.skeleton.joints[j].offset).length() > 1e-4
                })
            })
            .collect();
        let c: Vec<(bool, String)> = moves
            .iter()
            .map(|&m| (m, "quaternion".to_string()))
            .collect();
        (motion, c)
    } else {
        let BvhClip { motion, channels } = bvh::read_file(path)?;
        let c = channels
            .iter()
            .map(|c| (c.has_position, format!("{:?}", c.order)))
            .collect();
        (motion, c)
    };
    let sk = &motion.skeleton;
    let joints = sk
        .joints
        .iter()
        .zip(channels)
        .map(
            |(j, (has_position, order)): (_, (bool, String))| JointInfo {
                name: j.name.clone(),
                parent: j.parent.map(|p| sk.joints[p].name.clone()),
                channels: 3 + if has_position { 3 } else { 0 },
                order,
                position: has_position,
            },
        )
        .collect();
    let (report, error) = match retarget::retarget(path, &motion) {
        Ok(r) => (Some(r.report), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Ok(Inspection {
        file: path.display().to_string(),
        frames: motion.num_frames(),
        fps: motion.fps,
        duration_s: motion.duration_seconds(),
        joints,
        retarget: report,
        retarget_error: error,
    })
}

/// Human-readable form of an inspection.
pub fn inspection_text(i: &Inspection) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "{}", i.file);
    let _ = writeln!(
        s,
        "  {} frames at {} fps ({:.3} s), {} joints",
        i.frames,
        i.fps,
        i.duration_s,
        i.joints.len()
    );
    let _ = writeln!(s, "joints (name, parent, channels):");
    for j in &i.joints {
        let _ = writeln!(
            s,
            "  {:<24} {:<24} {} {}{}",
            j.name,
            j.parent.as_deref().unwrap_or("-"),
            j.channels,
            if j.position { "XYZ pos + " } else { "" },
            j.order
        );
    }
    match (&i.retarget, &i.retarget_error) {
        (Some(r), _) => {
            let _ = writeln!(
                s,
                "mapping onto the model skeleton ({} frames at {} fps, scale {:.4} from leg length {:.3} → {:.2} cm, up {} from the {}, floor moved {:+.1} cm, reference: {}):",
                r.frames, r.fps, r.scale, r.source_leg_length, r.model_leg_length, r.up_axis, r.up_axis_from, r.floor_shift, r.reference
            );
            for m in &r.mapping {
                let _ = writeln!(
                    s,
                    "  {:<12} ← {}",
                    m.model,
                    m.source
                        .as_deref()
                        .unwrap_or("(filled: keeps its reference pose)")
                );
            }
            let list = |v: &[String]| {
                if v.is_empty() {
                    "none".to_string()
                } else {
                    v.join(", ")
                }
            };
            let _ = writeln!(s, "filled: {}", list(&r.filled));
            let _ = writeln!(
                s,
                "skipped (rotation folded into the mapped child): {}",
                list(&r.skipped)
            );
            let _ = writeln!(
                s,
                "above the root (applied to the hips): {}",
                list(&r.above_root)
            );
            let _ = writeln!(s, "unmapped: {}", list(&r.unmapped));
        }
        (None, Some(e)) => {
            let _ = writeln!(s, "cannot retarget: {e}");
        }
        (None, None) => {}
    }
    s
}

/// Retarget `input` onto the model skeleton and write `output` (format from its extension).
pub fn convert(input: &Path, output: &Path) -> Result<String, IoError> {
    // Check the format and the output path before doing the work.
    MotionFormat::from_path(output)?;
    flexmogen::io::check_writable(output)?;
    let clip = bvh::read_file(input)?;
    let r = retarget::retarget(input, &clip.motion)?;
    write_motion(output, &r.motion)?;
    Ok(format!(
        "wrote {}: {} frames at {} fps on the model skeleton (from {} frames at {} fps, scale {:.4})",
        output.display(),
        r.report.frames,
        r.report.fps,
        r.report.source_frames,
        r.report.source_fps,
        r.report.scale
    ))
}

/// `flexmogen quality FILE…`: each clip retargeted onto the model skeleton, then measured.
pub fn quality(files: &[std::path::PathBuf], json: bool) -> anyhow::Result<()> {
    use flexmogen::train::motion_quality::measure;
    if !json {
        println!("jerk\thf_share\tperiodicity\tslide\tfile");
    }
    let opt = |v: Option<f32>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
    for f in files {
        let clip = bvh::read_file(f)?;
        let r = retarget::retarget(f, &clip.motion)?;
        let q = measure(&r.motion);
        if json {
            println!(
                "{}",
                serde_json::json!({"file": f.display().to_string(), "quality": q})
            );
        } else {
            println!(
                "{:.3}\t{:.4}\t{}\t{}\t{}",
                q.jerk,
                q.high_frequency,
                opt(q.periodicity),
                opt(q.slide),
                f.display()
            );
        }
    }
    Ok(())
}

/// `flexmogen data check`: the feature round trip over the whole data set.
pub fn data_check(src: &Path, json: bool) -> anyhow::Result<()> {
    let r = flexmogen::train::data_check::check(src)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "{} clips, {} frames, {:.0} MB read and feature-encoded in {:.2} s on {} threads",
            r.clips,
            r.frames,
            r.bytes as f64 / 1e6,
            r.read_encode_seconds,
            r.threads
        );
        println!(
            "decode error (world joint positions, root drift included): mean over clips {:.6} cm",
            r.mean_of_means_cm
        );
        println!(
            "worst mean: {} ({} frames): mean {:.6} cm, max {:.6} cm",
            r.worst_mean.clip, r.worst_mean.frames, r.worst_mean.mean_cm, r.worst_mean.max_cm
        );
        println!(
            "worst max:  {} ({} frames): mean {:.6} cm, max {:.6} cm",
            r.worst_max.clip, r.worst_max.frames, r.worst_max.mean_cm, r.worst_max.max_cm
        );
    }
    Ok(())
}

/// `flexmogen data build`: the training feature store.
pub fn data_vocabulary(data: &Path, model: &Path, datasets: &[u8]) -> anyhow::Result<()> {
    let text = flexmogen::model::assets_dir().join("text_encoder");
    let v = flexmogen::train::vocabulary::write(data, datasets, &text, model)?;
    println!(
        "{}: {} actions, {} manners; outside below {}",
        model
            .join(flexmogen::model::vocabulary::VOCABULARY_FILE)
            .display(),
        v.actions.len(),
        v.manners.len(),
        v.calibration
    );
    Ok(())
}

pub fn data_manner_gate(data: &Path, model_dir: &Path, datasets: &[u8]) -> anyhow::Result<()> {
    let store = flexmogen::train::data_build::FeatureStore::open(data)?;
    let model = flexmogen::inference::Model::load(model_dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    let gate = flexmogen::train::manner_gate::fit(&store, &model, datasets)?;
    gate.save(model_dir).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "{}: {} actions",
        model_dir
            .join(flexmogen::inference::manner::GATE_FILE)
            .display(),
        gate.actions.len()
    );
    for line in &gate.calibration {
        println!("  {line}");
    }
    Ok(())
}

pub fn data_build(src: &Path, out: &Path, withhold_styles: &[String]) -> anyhow::Result<()> {
    let r = flexmogen::train::data_build::build_withholding(src, out, withhold_styles)?;
    println!("{}", serde_json::to_string_pretty(&r)?);
    Ok(())
}

#[derive(clap::Args)]
pub struct TrainArgs {
    pub stage: flexmogen::train::stages::Stage,
    /// The built training set (`flexmogen data build --out`).
    #[arg(long)]
    pub data: std::path::PathBuf,
    /// The run folder; each stage writes `OUT/<stage>/`, `sam` also `OUT/model/`.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Wall-time budget.
    #[arg(long)]
    pub minutes: Option<f64>,
    #[arg(long, default_value_t = 20000)]
    pub steps: usize,
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    #[arg(long, default_value_t = 160)]
    pub max_frames: usize,
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// Continue from OUT/<stage>/checkpoint.safetensors: the whole network as it was saved, frozen
    /// backbone included (to move SAM onto a retrained t2m, use --warm-start in a new folder).
    #[arg(long)]
    pub resume: bool,
    /// `default` (DESIGN.md's CPU sizes) or `tiny` (tests).
    #[arg(long, default_value = "default")]
    pub config: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A fresh run starts this stage's trained weights from another run's checkpoint (SAM on a
    /// retrained backbone).
    #[arg(long, value_name = "CHECKPOINT", conflicts_with = "resume")]
    pub warm_start: Option<std::path::PathBuf>,
    /// t2m, sam: share of training windows that join two clips (recipe default 0.3).
    #[arg(long)]
    pub pair_prob: Option<f32>,
    /// t2m, sam: share of those pairs whose clips perform the same content, so only the style
    /// switches (recipe default 0).
    #[arg(long)]
    pub pair_same_content: Option<f32>,
    /// vae: weight of the foot velocity and contact terms (recipe default 0.1; 0 turns them off).
    #[arg(long)]
    pub foot_loss: Option<f64>,
    /// vae: weights of the whole-body joint position, velocity and acceleration terms through forward
    /// kinematics, as P,V,A (recipe default 0.01,0.1,0.5; 0,0,0 turns them off).
    #[arg(long, value_name = "P,V,A")]
    pub kinematic_loss: Option<String>,
    /// style, sam: share of windows put in a made manner (`train::augment`); SAM puts the row's
    /// style references in the same manner (recipe default 0).
    #[arg(long)]
    pub manner_aug: Option<f32>,
    /// style: weight of the contrastive manner term (a window's code near its manner's performing
    /// another action, away from other manners' performing the same one; recipe default 0).
    #[arg(long)]
    pub contrastive: Option<f64>,
}

/// `--kinematic-loss P,V,A`.
fn parse_kinematic_weights(
    s: &str,
) -> anyhow::Result<flexmogen::train::foot_loss::KinematicWeights> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("--kinematic-loss '{s}': {e} (expected P,V,A)"))?;
    match v[..] {
        [position, velocity, acceleration] if v.iter().all(|w| w.is_finite() && *w >= 0.0) => {
            Ok(flexmogen::train::foot_loss::KinematicWeights {
                position,
                velocity,
                acceleration,
            })
        }
        _ => anyhow::bail!("--kinematic-loss '{s}': expected three weights ≥ 0 as P,V,A"),
    }
}

/// `flexmogen train STAGE`.
pub fn train(a: TrainArgs) -> anyhow::Result<()> {
    flexmogen::on_training_threads(|| train_on_this_thread(a))?
}

fn train_on_this_thread(a: TrainArgs) -> anyhow::Result<()> {
    use flexmogen::model::ModelConfig;
    use flexmogen::train::{runner::RunOptions, stages};
    let config = match a.config.as_str() {
        "default" => ModelConfig::default_cpu(),
        "tiny" => ModelConfig::tiny(),
        other => anyhow::bail!("unknown config '{other}' (default or tiny)"),
    };
    let o = stages::StageOptions {
        data: a.data,
        run: a.out,
        config,
        batch: a.batch,
        max_frames: a.max_frames,
        text_dir: flexmogen::model::text::TextEncoder::default_dir(),
        recipe: {
            let d = stages::Recipe::default();
            stages::Recipe {
                pair_prob: a.pair_prob.unwrap_or(d.pair_prob),
                pair_same_content: a.pair_same_content.unwrap_or(d.pair_same_content),
                vae_foot: a.foot_loss.unwrap_or(d.vae_foot),
                vae_kinematic: match &a.kinematic_loss {
                    Some(s) => parse_kinematic_weights(s)?,
                    None => d.vae_kinematic,
                },
                manner_aug: a.manner_aug.unwrap_or(d.manner_aug),
                style_contrastive: a.contrastive.unwrap_or(d.style_contrastive),
                ..d
            }
        },
        warm_start: a.warm_start,
        run_opts: RunOptions {
            max_steps: a.steps,
            minutes: a.minutes,
            lr: a.lr,
            resume: a.resume,
            seed: a.seed,
            warmup: 200.min(a.steps / 10 + 1),
            ..Default::default()
        },
    };
    let summary = stages::train_stage(a.stage, &o)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

/// Writes `motion` in the format of `out`'s extension (atomically, through the app's export path).
pub fn write_motion(out: &Path, motion: &flexmogen::motion::Motion) -> Result<(), IoError> {
    flexmogen::io::export_motion(out, MotionFormat::from_path(out)?, motion)
}

/// `flexmogen bench`: speed and memory of the default-size networks (random weights: the cost does
/// not depend on the values).
pub fn bench(json: bool) -> anyhow::Result<()> {
    use flexmogen::inference::{bench, Model};
    use flexmogen::model::ModelConfig;
    let model = Model::random(&ModelConfig::default_cpu(), 0, &candle_core::Device::Cpu)?;
    let r = bench::run(&model, &bench::BenchOptions::default())?;
    // The shipped text encoder: one new prompt (uncached), median of 20 after 3 warm-ups.
    let text = flexmogen::model::text::TextEncoder::load(
        flexmogen::model::text::TextEncoder::default_dir(),
    )?;
    let mut ms = Vec::new();
    for i in 0..23 {
        let prompt = format!("a person walks forward and turns left, take {i}");
        let t = std::time::Instant::now();
        text.encode_uncached(&[prompt.as_str()])?;
        if i >= 3 {
            ms.push(t.elapsed().as_secs_f64() * 1000.0);
        }
    }
    ms.sort_by(f64::total_cmp);
    let text_ms = ms[ms.len() / 2];
    if json {
        let mut v = serde_json::to_value(&r)?;
        v["text_prompt_ms"] = serde_json::json!(text_ms);
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("{r}");
        println!("text encoder, one prompt (uncached): {text_ms:.1} ms median");
    }
    Ok(())
}

pub struct TrainBenchArgs {
    pub json: bool,
    pub data: std::path::PathBuf,
    pub stages: Vec<flexmogen::train::stages::Stage>,
    pub steps: usize,
    pub warmup: usize,
    pub dump: Option<std::path::PathBuf>,
    pub model: Option<std::path::PathBuf>,
}

/// `flexmogen bench --train`: one training step per stage, forward / backward / AdamW.
pub fn bench_train(a: &TrainBenchArgs) -> anyhow::Result<()> {
    use flexmogen::train::bench::{self, StageShape, TrainBenchOptions};
    use flexmogen::train::stages::Stage;
    let mut o = TrainBenchOptions::new(a.data.clone());
    o.model = Some(a.model.clone().unwrap_or_else(|| {
        flexmogen::model::assets_dir()
            .join("models")
            .join("default")
    }));
    if !a.stages.is_empty() {
        anyhow::ensure!(
            !a.stages.contains(&Stage::Classifiers),
            "--stage: vae, style, t2m or sam"
        );
        o.stages = a.stages.iter().map(|&s| StageShape::recipe(s)).collect();
    }
    anyhow::ensure!(a.steps > 0, "--steps must be at least 1");
    o.repeats = a.steps;
    o.warmup = a.warmup.max(usize::from(a.dump.is_some()));
    o.dump = a.dump.clone();
    let r = flexmogen::on_training_threads(|| bench::run(&o))??;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!("{r}");
    }
    Ok(())
}

/// `flexmogen bench --viewport`: the renderer on a shipped reference clip (retargeted), offscreen.
pub fn bench_viewport(json: bool) -> anyhow::Result<()> {
    use flexmogen::viewport::bench;
    let path = flexmogen::model::assets_dir().join("styles/normal.bvh");
    let clip = bvh::read_file(&path)?;
    let motion = retarget::retarget(&path, &clip.motion)?.motion;
    let r =
        bench::run(&motion, &bench::ViewportBenchOptions::default()).map_err(anyhow::Error::msg)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print!("{r}");
    }
    Ok(())
}

/// `flexmogen bench --reference-dump DIR`: one denoiser forward of a trained model for the PyTorch
/// reference (`benches/torch_reference.py`). Prints the timing JSON it wrote.
pub fn reference_dump(
    dir: &Path,
    model: Option<std::path::PathBuf>,
    repeats: usize,
) -> anyhow::Result<()> {
    use flexmogen::inference::{reference, Model};
    use flexmogen::model::text::TextEncoder;
    let assets = flexmogen::model::assets_dir();
    let model_dir = model.unwrap_or_else(|| assets.join("models").join("default"));
    let m = Model::load(&model_dir)?;
    if m.is_random_init() {
        anyhow::bail!("{}: no trained weights", model_dir.display());
    }
    let mut text = TextEncoder::load(TextEncoder::default_dir())?;
    let mut opts = reference::DumpOptions::with_assets(&assets);
    opts.repeats = repeats;
    let t = reference::dump(&m, &mut text, &model_dir.display().to_string(), dir, &opts)?;
    println!("{}", serde_json::to_string_pretty(&t)?);
    Ok(())
}
