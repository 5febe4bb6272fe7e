//! DESIGN.md's end-to-end regression of the shipped model: short generations (few DDIM steps) from the
//! shipped style references (`assets/styles`), judged by the shipped classifiers. The thresholds sit a
//! little below what this test measured when the model was shipped (see MODEL_CARD.md), so a change
//! that breaks the model, its loading or the sampler fails here.

use candle_core::{Device, Tensor, D};
use flexmogen::inference::{Model, SampleOptions};
use flexmogen::io::dataset::{CONTENTS, DS2_STYLES, STYLES};
use flexmogen::model::text::TextEncoder;
use flexmogen::motion::features::{self, FEATURE_DIM};
use flexmogen::motion::foot_lock;
use flexmogen::train::classifier::{self, Target};
use flexmogen::train::metrics::foot_skating_ratio;
use std::path::Path;

const FRAMES: usize = 160;

fn argmax(logits: &Tensor) -> usize {
    logits.argmax(D::Minus1).unwrap().to_vec1::<u32>().unwrap()[0] as usize
}

#[test]
fn shipped_model_follows_its_style_references_and_the_prompt() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("assets/models/default");
    let model = Model::load(&dir).expect("shipped model loads");
    assert!(!model.is_random_init(), "the shipped model is trained");
    let clf = dir.join("classifiers.safetensors");
    let style_clf = classifier::load(&clf, Target::Style).unwrap();
    let content_clf = classifier::load(&clf, Target::Content).unwrap();
    let mut text = TextEncoder::load(TextEncoder::default_dir()).unwrap();
    let prompts = [
        ("a person walks forward", "walk"),
        ("a person raises both hands", "raise-up-both-hands"),
    ];
    let (mut style_hits, mut content_hits, mut n, mut skate, mut clean) = (0, 0, 0, 0.0, 0.0);
    // The shipped references and judges are dataset 2's seven manners.
    for (s, name) in STYLES[..DS2_STYLES].iter().enumerate() {
        let path = root.join(format!("assets/styles/{name}.bvh"));
        let clip = flexmogen::io::bvh::read_file(&path).unwrap();
        let r = flexmogen::io::retarget::retarget(&path, &clip.motion).unwrap();
        let code = model
            .encode_style(&features::encode(&r.motion).unwrap())
            .unwrap();
        for (prompt, content) in prompts {
            let emb = text.encode(&[prompt]).unwrap()[0];
            let mut cond = model.conditions(FRAMES);
            cond.set_text(0..cond.tokens, &emb);
            cond.set_style(0..cond.tokens, &code);
            let mut opts = SampleOptions::default();
            opts.ddim.steps = 10;
            opts.ddim.seed = s as u64;
            let f = model
                .generate(&cond, FRAMES, &opts, &mut |_| {}, &|| false)
                .unwrap();
            assert!(f.data.iter().all(|v| v.is_finite()));
            let x = Tensor::from_slice(&f.data, (1, FRAMES, FEATURE_DIM), &Device::Cpu).unwrap();
            let x = model.nets.normalize(&x).unwrap();
            style_hits += (argmax(&style_clf.forward(&x).unwrap()) == s) as usize;
            let c = argmax(&content_clf.forward(&x).unwrap());
            content_hits += (CONTENTS[c] == content) as usize;
            let mut motion = features::decode(&f, 30.0, Default::default()).unwrap();
            skate += foot_skating_ratio(&motion) as f64;
            foot_lock::clean_up(&mut motion, &f);
            clean += foot_skating_ratio(&motion) as f64;
            n += 1;
        }
    }
    let (sra, acc, skate, clean) = (
        style_hits as f64 / n as f64,
        content_hits as f64 / n as f64,
        skate / n as f64,
        clean / n as f64,
    );
    eprintln!(
        "shipped model, {n} generations: SRA {sra:.3}, content {acc:.3}, skating {skate:.3} \
         ({clean:.3} after the foot-contact cleanup)"
    );
    assert!(sra >= SRA_MIN, "style accuracy {sra:.3} < {SRA_MIN}");
    assert!(
        acc >= CONTENT_MIN,
        "content accuracy {acc:.3} < {CONTENT_MIN}"
    );
    assert!(skate <= SKATE_MAX, "foot skating {skate:.3} > {SKATE_MAX}");
    assert!(
        clean <= CLEAN_SKATE_MAX && clean < skate,
        "foot skating after the cleanup {clean:.3} (before {skate:.3}, limit {CLEAN_SKATE_MAX})"
    );
}

// Measured when the model was shipped (v1.6 of the model card: t2m 20,000 steps and SAM with
// style-only switches, judged by the classifiers retrained after the conv1d gradient fix), at the default style
// guidance (style term given the prompt, w_s = 1.75): SRA 12/14 = 0.857, content 9/14 = 0.643,
// skating 0.388 raw and 0.074 after the cleanup (the paper's term at w_s = 1.75: 12/14, 9/14, 0.363,
// 0.074; at w_s = 1: 11/14, 9/14, 0.387, 0.057). Two generations of margin each way, since other CPUs
// take other matrix kernels.
const SRA_MIN: f64 = 0.71;
const CONTENT_MIN: f64 = 0.49;
const SKATE_MAX: f64 = 0.5;
const CLEAN_SKATE_MAX: f64 = 0.12;
