//! Model files: `config.json` + `model.safetensors` in one directory, seeded random initialization,
//! and strict loading. Every expected tensor (name and shape) comes from building the networks with a
//! recording backend, so the check can never drift from the code; each failure is a typed
//! [`WeightsError`] naming the file and, where there is one, the tensor.

use super::config::ModelConfig;
use super::rng::SeededRng;
use super::Networks;
use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

pub const CONFIG_FILE: &str = "config.json";
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// Safetensors metadata key recording a random initialization's seed (absent for trained weights).
const META_RANDOM_SEED: &str = "flexmogen.random_init_seed";

/// Where a model's parameters came from.
#[derive(Clone, Debug, PartialEq)]
pub enum WeightsSource {
    /// Loaded from a model directory (`random_seed` is set if those files hold an untrained init).
    Files {
        dir: PathBuf,
        random_seed: Option<u64>,
    },
    /// Seeded random initialization: no trained weights. Output is motion-shaped noise.
    Random { seed: u64 },
}

impl WeightsSource {
    /// True when the parameters are an untrained random initialization.
    pub fn is_random_init(&self) -> bool {
        matches!(
            self,
            WeightsSource::Random { .. }
                | WeightsSource::Files {
                    random_seed: Some(_),
                    ..
                }
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("model directory {0} does not exist")]
    MissingDir(PathBuf),
    #[error("model file {0} is missing")]
    MissingFile(PathBuf),
    #[error("cannot read or write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: invalid model config: {reason}")]
    BadConfig { path: PathBuf, reason: String },
    #[error("{path}: config mismatch: {reason}")]
    ConfigMismatch { path: PathBuf, reason: String },
    #[error("{path}: not a valid safetensors file (truncated or corrupt): {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("{path}: tensor `{tensor}` is missing")]
    MissingTensor { path: PathBuf, tensor: String },
    #[error("{path}: tensor `{tensor}` has shape {found:?}, expected {expected:?}")]
    WrongShape {
        path: PathBuf,
        tensor: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("{path}: tensor `{tensor}` has dtype {dtype}; only F32, F16 and BF16 are accepted")]
    WrongDtype {
        path: PathBuf,
        tensor: String,
        dtype: String,
    },
    #[error(
        "{path}: tensor `{tensor}` has a non-finite value (NaN or infinity) at element {index}"
    )]
    NotFinite {
        path: PathBuf,
        tensor: String,
        index: usize,
    },
    #[error("{path}: unexpected tensor `{tensor}` (weights of another model configuration?)")]
    UnexpectedTensor { path: PathBuf, tensor: String },
    #[error(
        "{path}: tensor `{tensor}`: normalization std must be positive, element {index} is {value}"
    )]
    BadNormalization {
        path: PathBuf,
        tensor: String,
        index: usize,
        value: f32,
    },
    #[error("building the networks: {0}")]
    Build(#[from] candle_core::Error),
}

/// Records every requested (name, shape) and hands out zeros.
struct Recorder(Mutex<Vec<(String, Vec<usize>)>>);

/// Most parameters a model may have (4 GB of f32; the shipped one has about ten million). A config
/// asking for more is refused before anything that size is allocated.
pub const MAX_PARAMETERS: u64 = 1 << 30;

impl SimpleBackend for Recorder {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut rec = self.0.lock().unwrap();
        let elements = |d: &[usize]| {
            d.iter()
                .try_fold(1u64, |a, &x| a.checked_mul(x as u64))
                .unwrap_or(u64::MAX)
        };
        let total = rec
            .iter()
            .map(|(_, d)| elements(d))
            .fold(elements(s.dims()), u64::saturating_add);
        if total > MAX_PARAMETERS {
            candle_core::bail!(
                "the config asks for more than {MAX_PARAMETERS} parameters (at {name}, shape {:?}): \
                 its sizes are not those of any model",
                s.dims()
            );
        }
        rec.push((name.to_string(), s.dims().to_vec()));
        drop(rec);
        Tensor::zeros(s, dtype, dev)
    }
    fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("unchecked access to {name} is not supported")
    }
    fn contains_tensor(&self, _: &str) -> bool {
        true
    }
}

/// Every tensor the networks of `cfg` need, in construction order.
pub fn expected_tensors(cfg: &ModelConfig) -> Result<Vec<(String, Vec<usize>)>, WeightsError> {
    let rec = Recorder(Mutex::new(Vec::new()));
    let names = {
        let vb = VarBuilder::from_backend(Box::new(&rec), DType::F32, Device::Cpu);
        Networks::new(cfg, vb)?;
        rec.0.lock().unwrap().clone()
    };
    Ok(names)
}

impl SimpleBackend for &Recorder {
    fn get(
        &self,
        s: Shape,
        n: &str,
        h: Init,
        d: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        (*self).get(s, n, h, d, dev)
    }
    fn get_unchecked(&self, n: &str, d: DType, dev: &Device) -> candle_core::Result<Tensor> {
        (*self).get_unchecked(n, d, dev)
    }
    fn contains_tensor(&self, n: &str) -> bool {
        (*self).contains_tensor(n)
    }
}

fn fnv1a(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Random values for one tensor following candle's init hint; seeded per (seed, name), so the result
/// does not depend on construction order.
fn init_values(seed: u64, name: &str, shape: &Shape, init: Init) -> Vec<f32> {
    let n = shape.elem_count();
    let mut rng = SeededRng::new(seed ^ fnv1a(name));
    let normal = |rng: &mut SeededRng, m: f64, s: f64| (m + s * rng.normal()) as f32;
    match init {
        Init::Const(v) => vec![v as f32; n],
        Init::Randn { mean, stdev } => (0..n).map(|_| normal(&mut rng, mean, stdev)).collect(),
        Init::Uniform { lo, up } => (0..n)
            .map(|_| (lo + (up - lo) * rng.uniform()) as f32)
            .collect(),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
            match dist {
                candle_nn::init::NormalOrUniform::Normal => {
                    (0..n).map(|_| normal(&mut rng, 0.0, std)).collect()
                }
                candle_nn::init::NormalOrUniform::Uniform => {
                    let b = 3f64.sqrt() * std;
                    (0..n)
                        .map(|_| (-b + 2.0 * b * rng.uniform()) as f32)
                        .collect()
                }
            }
        }
    }
}

/// Seeded random initialization of every tensor (SAM gates zero, as in the paper).
pub fn random_tensors(
    cfg: &ModelConfig,
    seed: u64,
    dev: &Device,
) -> Result<HashMap<String, Tensor>, WeightsError> {
    struct Seeded {
        seed: u64,
        out: Mutex<HashMap<String, Tensor>>,
    }
    impl SimpleBackend for &Seeded {
        fn get(
            &self,
            s: Shape,
            name: &str,
            h: Init,
            dtype: DType,
            dev: &Device,
        ) -> candle_core::Result<Tensor> {
            let t =
                Tensor::from_vec(init_values(self.seed, name, &s, h), s, dev)?.to_dtype(dtype)?;
            self.out.lock().unwrap().insert(name.to_string(), t.clone());
            Ok(t)
        }
        fn get_unchecked(&self, name: &str, _: DType, _: &Device) -> candle_core::Result<Tensor> {
            candle_core::bail!("unchecked access to {name} is not supported")
        }
        fn contains_tensor(&self, _: &str) -> bool {
            true
        }
    }
    let b = Seeded {
        seed,
        out: Mutex::new(HashMap::new()),
    };
    {
        let vb = VarBuilder::from_backend(Box::new(&b), DType::F32, dev.clone());
        Networks::new(cfg, vb)?;
    }
    Ok(b.out.into_inner().unwrap())
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> WeightsError + '_ {
    move |source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            WeightsError::MissingFile(path.to_path_buf())
        } else {
            WeightsError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    }
}

/// Reads and validates `dir/config.json`.
pub fn load_config(dir: &Path) -> Result<ModelConfig, WeightsError> {
    if !dir.is_dir() {
        return Err(WeightsError::MissingDir(dir.to_path_buf()));
    }
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
    let cfg: ModelConfig = serde_json::from_str(&text).map_err(|e| WeightsError::BadConfig {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    cfg.validate()
        .map_err(|reason| WeightsError::ConfigMismatch { path, reason })?;
    Ok(cfg)
}

/// Loaded parameters of one model directory.
pub struct LoadedWeights {
    pub config: ModelConfig,
    pub tensors: HashMap<String, Tensor>,
    pub source: WeightsSource,
}

fn to_f32(
    path: &Path,
    name: &str,
    v: &safetensors::tensor::TensorView,
) -> Result<Vec<f32>, WeightsError> {
    use safetensors::Dtype;
    let b = v.data();
    let vals: Vec<f32> = match v.dtype() {
        Dtype::F32 => crate::io::f32s_from_le(b),
        Dtype::F16 => b
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        Dtype::BF16 => b
            .chunks_exact(2)
            .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        other => {
            return Err(WeightsError::WrongDtype {
                path: path.to_path_buf(),
                tensor: name.to_string(),
                dtype: format!("{other:?}"),
            })
        }
    };
    if let Some(index) = vals.iter().position(|x| !x.is_finite()) {
        return Err(WeightsError::NotFinite {
            path: path.to_path_buf(),
            tensor: name.to_string(),
            index,
        });
    }
    Ok(vals)
}

/// Tensors added after models were first shipped, whose zero value keeps an older file's behaviour
/// (the style code's eraser: zero is the identity).
pub fn defaults_to_zero(name: &str) -> bool {
    name.starts_with(super::style::ERASER_PREFIX)
}

/// Loads and checks a model directory. With `expect`, the directory's config must equal it.
pub fn load_dir(
    dir: &Path,
    expect: Option<&ModelConfig>,
    dev: &Device,
) -> Result<LoadedWeights, WeightsError> {
    let config = load_config(dir)?;
    if let Some(e) = expect {
        if e != &config {
            return Err(WeightsError::ConfigMismatch {
                path: dir.join(CONFIG_FILE),
                reason: format!(
                    "the directory's config differs from the expected one (expected {}, found {})",
                    serde_json::to_string(e).unwrap_or_default(),
                    serde_json::to_string(&config).unwrap_or_default()
                ),
            });
        }
    }
    let path = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&path).map_err(io_err(&path))?;
    let corrupt = |e: safetensors::SafeTensorError| WeightsError::Corrupt {
        path: path.clone(),
        reason: e.to_string(),
    };
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(corrupt)?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(corrupt)?;
    let expected = expected_tensors(&config)?;
    let mut tensors = HashMap::new();
    for (name, shape) in &expected {
        let Ok(view) = st.tensor(name) else {
            if defaults_to_zero(name) {
                tensors.insert(
                    name.clone(),
                    Tensor::zeros(shape.as_slice(), DType::F32, dev)?,
                );
                continue;
            }
            return Err(WeightsError::MissingTensor {
                path: path.clone(),
                tensor: name.clone(),
            });
        };
        if view.shape() != shape.as_slice() {
            return Err(WeightsError::WrongShape {
                path: path.clone(),
                tensor: name.clone(),
                expected: shape.clone(),
                found: view.shape().to_vec(),
            });
        }
        let vals = to_f32(&path, name, &view)?;
        if name == super::NORM_STD {
            if let Some((index, &value)) = vals
                .iter()
                .enumerate()
                .find(|(_, &v)| v.is_nan() || v <= 0.0)
            {
                return Err(WeightsError::BadNormalization {
                    path: path.clone(),
                    tensor: name.clone(),
                    index,
                    value,
                });
            }
        }
        tensors.insert(name.clone(), Tensor::from_vec(vals, shape.as_slice(), dev)?);
    }
    if let Some(extra) = st.names().into_iter().find(|n| !tensors.contains_key(*n)) {
        return Err(WeightsError::UnexpectedTensor {
            path,
            tensor: extra.to_string(),
        });
    }
    let random_seed = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_RANDOM_SEED))
        .and_then(|s| s.parse().ok());
    Ok(LoadedWeights {
        config,
        tensors,
        source: WeightsSource::Files {
            dir: dir.to_path_buf(),
            random_seed,
        },
    })
}

struct F32View {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for &F32View {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Writes `config.json` and `model.safetensors` (f32) into `dir`, creating it.
pub fn save_dir(
    dir: &Path,
    cfg: &ModelConfig,
    tensors: &HashMap<String, Tensor>,
    random_seed: Option<u64>,
) -> Result<(), WeightsError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let cpath = dir.join(CONFIG_FILE);
    let json = serde_json::to_string_pretty(cfg).expect("config serializes");
    crate::io::write_atomic(&cpath, json.as_bytes()).map_err(|e| atomic_err(&cpath, e))?;
    let mut views = Vec::with_capacity(tensors.len());
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        let t = &tensors[name];
        let vals = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        let bytes = crate::io::f32s_to_le(vals);
        views.push((
            name.clone(),
            F32View {
                shape: t.dims().to_vec(),
                bytes,
            },
        ));
    }
    let meta = random_seed.map(|s| HashMap::from([(META_RANDOM_SEED.to_string(), s.to_string())]));
    let wpath = dir.join(WEIGHTS_FILE);
    let bytes =
        safetensors::serialize(views.iter().map(|(n, v)| (n.as_str(), v)), meta).map_err(|e| {
            WeightsError::Io {
                path: wpath.clone(),
                source: std::io::Error::other(e.to_string()),
            }
        })?;
    crate::io::write_atomic(&wpath, &bytes).map_err(|e| atomic_err(&wpath, e))
}

/// A failed atomic write as the weights' own error, naming the file.
fn atomic_err(path: &Path, e: crate::io::IoError) -> WeightsError {
    WeightsError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}
