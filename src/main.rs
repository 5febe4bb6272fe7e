//! `flexmogen`: the one binary. Subcommands stay thin; the work lives in the library and `cli`.

mod cli;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "flexmogen",
    version,
    about = "FlexMoGen Studio: text- and style-driven motion authoring"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// App only: open this project file instead of the demo.
    #[arg(value_name = "PROJECT.json")]
    project: Option<PathBuf>,
    /// App only: show the median UI frame time in the status bar.
    #[arg(long, global = true)]
    profile_ui: bool,
    /// App only: close after this many seconds (with --profile-ui, print the frame report first).
    #[arg(long, value_name = "SECONDS")]
    quit_after: Option<f64>,
    /// App only: start playing (looping) at once.
    #[arg(long)]
    play: bool,
    /// App only (profiling): press Generate at these seconds after start, e.g. 11,15.
    #[arg(long, value_name = "SECONDS,...", value_delimiter = ',')]
    generate_at: Vec<f64>,
    /// App only: a stand-in generator (rest poses, no model) to try the generation controls.
    #[arg(long)]
    simulate_generation: bool,
    /// App only: export on this character (a BVH rig or a skinned .glb/.gltf) and show takes on it.
    #[arg(long, value_name = "RIG")]
    character: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Joints, frames, fps and the mapping onto the model skeleton of a BVH file.
    Inspect {
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Retarget a BVH file onto the model skeleton (30 fps) and write .bvh, .glb or .gltf.
    Convert { input: PathBuf, output: PathBuf },
    /// How BVH clips move, on the model skeleton at 30 fps: jerk (cm/frame³), the share of joint-speed
    /// power above 6 Hz, gait periodicity and the flat-foot slide share (`train::motion_quality`).
    Quality {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Print JSON lines instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Train one stage of the model (vae → style → t2m → sam; classifiers for evaluation).
    Train(cli::TrainArgs),
    /// DESIGN.md's evaluation protocol: writes a Markdown report.
    Eval(cli::eval::EvalArgs),
    /// Generate motion from a project file, or from a prompt (and an optional style reference).
    ///
    /// Uses the weights in assets/models/default (random-initialized, with a warning, when missing).
    Generate {
        /// The project file (JSON); omit it with --text.
        project: Option<PathBuf>,
        /// Output file: .bvh, .glb or .gltf.
        #[arg(long)]
        out: PathBuf,
        /// The prompt, for a generation without a project file.
        #[arg(long)]
        text: Option<String>,
        /// A whole-body style reference (BVH), with --text.
        #[arg(long)]
        style: Option<PathBuf>,
        /// Length in frames at 30 fps, with --text.
        #[arg(long)]
        frames: Option<usize>,
        #[arg(long)]
        seed: Option<u64>,
        /// DDIM sampling steps (default: the project's, else 20).
        #[arg(long)]
        steps: Option<usize>,
        /// Content (text) guidance weight w_c.
        #[arg(long)]
        wc: Option<f32>,
        /// Style guidance weight w_s.
        #[arg(long)]
        ws: Option<f32>,
        /// Weight of the training-free manner term: each reference's posture statistics imposed
        /// on the parts it styles (0 = off, 1 = all the way).
        #[arg(long)]
        wm: Option<f32>,
        /// Model folder (config.json + model.safetensors) instead of assets/models/default.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Export the motion as sampled, without the foot-contact cleanup (pinned feet, corrected root path).
        #[arg(long)]
        no_foot_lock: bool,
        /// Export on this character instead of the model skeleton: a BVH rig or a skinned .glb/.gltf
        /// (its joint names, hierarchy and rest pose; the root path scaled by leg length).
        #[arg(long)]
        character: Option<PathBuf>,
        /// Print where the time went on stderr: startup, loading the model and the text encoder,
        /// the generation, writing the file.
        #[arg(long)]
        timings: bool,
    },
    /// Generation speed and memory of the default-size networks on the machine it runs on.
    ///
    /// With --reference-dump DIR: instead, one denoiser forward of a trained model (inputs, output
    /// and timing) for the PyTorch reference, benches/torch_reference.py.
    Bench {
        #[arg(long)]
        json: bool,
        /// The 3D viewport renderer instead (offscreen 1280×720, on the adapter wgpu picks).
        #[arg(long)]
        viewport: bool,
        /// Write DIR/inputs.safetensors, DIR/output.safetensors and DIR/candle_timing.json.
        #[arg(long, value_name = "DIR")]
        reference_dump: Option<PathBuf>,
        /// Model folder for --reference-dump and --train (default assets/models/default).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Timed forwards for --reference-dump (the median is reported).
        #[arg(long, default_value_t = 20, requires = "reference_dump")]
        repeats: usize,
        /// One training step of each stage (vae, style, t2m, sam) at the recipe's batch shapes, split
        /// into forward, backward and AdamW; benches/torch_train_reference.py compares it to PyTorch.
        #[arg(long, conflicts_with_all = ["viewport", "reference_dump"])]
        train: bool,
        /// --train: the feature store to draw the batches from.
        #[arg(
            long,
            value_name = "DIR",
            default_value = "data/built",
            requires = "train"
        )]
        data: PathBuf,
        /// --train: only these stages (repeatable; default all four).
        #[arg(long, value_enum, requires = "train")]
        stage: Vec<flexmogen::train::stages::Stage>,
        /// --train: timed steps per stage (median reported), after --warmup untimed ones.
        #[arg(long, default_value_t = 5, requires = "train")]
        steps: usize,
        /// --train: untimed warm-up steps per stage.
        #[arg(long, default_value_t = 2, requires = "train")]
        warmup: usize,
        /// --train: also write each stage's weights, batch, loss, gradients and post-AdamW weights to
        /// DIR/<stage>/ for benches/torch_train_reference.py.
        #[arg(long, value_name = "DIR", requires = "train")]
        train_dump: Option<PathBuf>,
    },
    /// The training data set: check it, or build the training features.
    Data {
        #[command(subcommand)]
        command: DataCommand,
    },
}

#[derive(Subcommand)]
enum DataCommand {
    /// Read, feature-encode and decode every clip; report the worst round-trip errors and the time.
    Check {
        /// The unpacked data set (the folder of .bvh files or one above it).
        #[arg(long)]
        src: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Features of every clip and its mirror, normalization statistics, splits and captions.
    Build {
        #[arg(long)]
        src: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Styles whose training clips no generator stage may see (comma-separated label names, e.g.
        /// youthful,elderly,old): the held-out-styles variant. Judges still learn them.
        #[arg(long, value_delimiter = ',')]
        withhold_styles: Vec<String>,
    },
    /// Write what a model was trained on (`vocabulary.json`: actions with their captions, manners,
    /// and the similarity below which a prompt is outside them) into its folder.
    Vocabulary(ModelDataArgs),
    /// Fit the manner term's gate (`manner_gate.json`: each trained action's mean posture
    /// statistics and a discriminant that names a reference's action) into a model's folder.
    MannerGate(ModelDataArgs),
}

/// A model folder and the built data it was trained on.
#[derive(clap::Args)]
struct ModelDataArgs {
    /// The built data the model was trained on.
    #[arg(long)]
    data: PathBuf,
    #[arg(long)]
    model: PathBuf,
    /// Only clips of these Bandai datasets (1, 2) count; default all in the build.
    #[arg(long, value_delimiter = ',')]
    datasets: Vec<u8>,
}

/// The authoring app on the demo project, offering to restore an autosave if the last session did
/// not close cleanly.
fn run_app(cli: &Cli) -> anyhow::Result<()> {
    let simulate = cli.simulate_generation;
    use flexmogen::app::generation::{GenerationBackend, SimulatedBackend};
    use flexmogen::app::worker_backend::{ModelPaths, WorkerBackend};
    use flexmogen::timeline::project;
    let assets = flexmogen::model::assets_dir();
    let backend: Box<dyn GenerationBackend> = if simulate {
        Box::new(SimulatedBackend {
            step_time: std::time::Duration::from_millis(20),
        })
    } else {
        // Loads on its own thread; the app shows "loading model…" until it is ready.
        Box::new(WorkerBackend::spawn_loading(
            ModelPaths::under(&assets),
            None,
        ))
    };
    let mut config = flexmogen::app::AppConfig::new(backend);
    config.assets_dir = assets;
    let recovery = project::recovery_path();
    config.recovered = match project::load_recovery_from(&recovery) {
        Ok(r) => r,
        Err(e) => {
            // A broken autosave must not stop the app: say so (it was moved aside, not lost) and
            // start fresh.
            let line = format!("The recovery file {e}");
            eprintln!("warning: {line}");
            config.startup_notice = Some(line);
            None
        }
    };
    config.recovery_path = Some(recovery);
    config.state_path = Some(flexmogen::app::persist::default_path());
    config.open = cli.project.clone();
    config.character = cli.character.clone();
    let paths = ModelPaths::under(&config.assets_dir);
    config.vocabulary = Some((paths.model_dir, paths.text_dir));
    config.builtin_file_browser =
        std::env::var("FLEXMOGEN_FILE_BROWSER").is_ok_and(|v| v == "builtin");
    config.profile_ui = cli.profile_ui;
    config.quit_after = cli.quit_after;
    config.play = cli.play;
    config.generate_at = cli.generate_at.clone();
    flexmogen::app::run(config)
}

fn main() -> ExitCode {
    let mut cli = Cli::parse();
    // Training: one element-wise thread, matrix products on all cores (large batches split well).
    if matches!(
        cli.command,
        Some(Command::Train(_)) | Some(Command::Bench { train: true, .. })
    ) {
        flexmogen::configure_cpu_threads();
        // Every product of the step on AMX tiles where the CPU has them (bf16 products, f32 weights).
        let p = flexmogen::model::amx::training_precision();
        flexmogen::model::amx::use_for_all_products(p);
    }
    // Sampling: one thread per matrix product (and, through RAYON_NUM_THREADS, per element-wise op);
    // the denoiser spreads its own units over the cores instead.
    if matches!(
        cli.command,
        None | Some(Command::Generate { .. })
            | Some(Command::Eval(_))
            | Some(Command::Bench { train: false, .. })
    ) {
        flexmogen::configure_inference_threads();
    }
    let result: anyhow::Result<()> = match cli.command.take() {
        None => run_app(&cli),
        Some(Command::Inspect { file, json }) => cli::inspect(&file).map_err(Into::into).map(|i| {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&i).expect("serializable")
                );
            } else {
                print!("{}", cli::inspection_text(&i));
            }
        }),
        Some(Command::Convert { input, output }) => cli::convert(&input, &output)
            .map_err(Into::into)
            .map(|msg| eprintln!("{msg}")),
        Some(Command::Quality { files, json }) => cli::quality(&files, json),
        Some(Command::Train(a)) => cli::train(a),
        Some(Command::Eval(a)) => cli::eval::eval(a),
        Some(Command::Generate {
            project,
            out,
            text,
            style,
            frames,
            seed,
            steps,
            wc,
            ws,
            wm,
            model,
            no_foot_lock,
            character,
            timings,
        }) => cli::generate(&cli::GenerateArgs {
            project,
            text,
            style,
            frames,
            out,
            seed,
            steps,
            w_content: wc,
            w_style: ws,
            manner_weight: wm,
            model,
            foot_lock: !no_foot_lock,
            character,
            timings,
        })
        .map(|msg| eprintln!("{msg}")),
        Some(Command::Bench {
            json,
            viewport: true,
            ..
        }) => cli::bench_viewport(json),
        Some(Command::Bench {
            reference_dump: Some(dir),
            model,
            repeats,
            ..
        }) => cli::reference_dump(&dir, model, repeats),
        Some(Command::Bench {
            json,
            train: true,
            data,
            stage,
            steps,
            warmup,
            train_dump,
            model,
            ..
        }) => cli::bench_train(&cli::TrainBenchArgs {
            json,
            data,
            stages: stage,
            steps,
            warmup,
            dump: train_dump,
            model,
        }),
        Some(Command::Bench { json, .. }) => cli::bench(json),
        Some(Command::Data { command }) => match command {
            DataCommand::Check { src, json } => cli::data_check(&src, json),
            DataCommand::Build {
                src,
                out,
                withhold_styles,
            } => cli::data_build(&src, &out, &withhold_styles),
            DataCommand::Vocabulary(a) => cli::data_vocabulary(&a.data, &a.model, &a.datasets),
            DataCommand::MannerGate(a) => cli::data_manner_gate(&a.data, &a.model, &a.datasets),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", flexmogen::io::said_once(&e));
            ExitCode::FAILURE
        }
    }
}
