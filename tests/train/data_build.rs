//! `data build` on the fixture clips: mirrors with swapped labels, splits kept, stats from training only.

use flexmogen::io::dataset::{Split, CONTENTS};
use flexmogen::motion::features::FEATURE_DIM;
use flexmogen::train::data_build::{build, mean_std, FeatureStore};

#[test]
fn builds_features_mirrors_splits_and_stats() {
    let out = tempfile::tempdir().unwrap();
    let report = build(std::path::Path::new("tests/fixtures/bandai"), out.path()).unwrap();
    assert_eq!(report.clips, 12, "six clips and their mirrors");
    let store = FeatureStore::open(out.path()).unwrap();
    let by_name = |n: &str| store.index.clips.iter().position(|e| e.name == n).unwrap();
    let left = by_name("dataset-2_walk-turn-left_normal_001");
    let left_m = by_name("dataset-2_walk-turn-left_normal_001_mirror");
    assert_eq!(CONTENTS[store.index.clips[left].content], "walk-turn-left");
    assert_eq!(
        CONTENTS[store.index.clips[left_m].content],
        "walk-turn-right"
    );
    assert!(store.index.clips[left_m].mirrored);
    let wave_m = by_name("dataset-2_wave-left-hand_feminine_001_mirror");
    assert_eq!(
        CONTENTS[store.index.clips[wave_m].content],
        "wave-right-hand"
    );
    // walk × elderly is a held-out pair, and so is its mirror (walk is its own mirror content).
    assert_eq!(
        store.index.clips[by_name("dataset-2_walk_elderly_002_mirror")].split,
        Split::HeldOutPair
    );
    assert_eq!(
        store.index.clips[by_name("dataset-2_run_active_001")].split,
        Split::Train
    );
    // The mirror turns the other way: the summed angular velocity changes sign.
    let turn = |i: usize| store.clip(i).chunks(FEATURE_DIM).map(|r| r[0]).sum::<f32>();
    assert!(turn(left) > 1.0 && (turn(left) + turn(left_m)).abs() < 1e-2);
    // Statistics come from the training split alone.
    let train_rows = store
        .index
        .clips
        .iter()
        .enumerate()
        .filter(|(_, e)| e.split == Split::Train)
        .flat_map(|(i, _)| store.clip(i).chunks(FEATURE_DIM).collect::<Vec<_>>());
    let (mean, std) = mean_std(train_rows);
    assert_eq!(mean, store.mean);
    assert_eq!(std, store.std);
    assert!(store
        .std
        .iter()
        .all(|s| *s >= flexmogen::train::data_build::STD_FLOOR));
    let captions: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.path().join("captions.json")).unwrap()).unwrap();
    assert!(captions["wave-left-hand"].as_array().unwrap().len() >= 5);
}

#[test]
fn missing_or_corrupt_store_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let e = FeatureStore::open(dir.path()).err().unwrap();
    assert!(format!("{e:#}").contains("index.json"), "{e:#}");
    build(std::path::Path::new("tests/fixtures/bandai"), dir.path()).unwrap();
    std::fs::write(
        dir.path().join("features.safetensors"),
        b"not a tensor file",
    )
    .unwrap();
    let e = FeatureStore::open(dir.path()).err().unwrap();
    assert!(format!("{e:#}").contains("features.safetensors"), "{e:#}");
}

#[test]
fn sampler_draws_token_aligned_windows_and_pairs() {
    use flexmogen::model::FRAMES_PER_TOKEN;
    use flexmogen::train::batch::{caption_table, Rng, Sampler, SamplerConfig};
    let out = tempfile::tempdir().unwrap();
    build(std::path::Path::new("tests/fixtures/bandai"), out.path()).unwrap();
    let store = FeatureStore::open(out.path()).unwrap();
    let sampler = Sampler::new(
        &store,
        SamplerConfig {
            pair_prob: 1.0,
            ..Default::default()
        },
    );
    assert!(sampler
        .clips
        .iter()
        .all(|&c| store.index.clips[c].split == Split::Train));
    let table = caption_table();
    let mut rng = Rng(3);
    let mut switches = 0;
    for _ in 0..20 {
        let batch = sampler.batch(4, &mut rng);
        let n = batch[0].frames;
        assert!(n.is_multiple_of(FRAMES_PER_TOKEN) && (32..=200).contains(&n));
        for w in &batch {
            assert_eq!(w.x.len(), n * FEATURE_DIM);
            assert!(w.x.iter().all(|v| v.is_finite()));
            for f in 0..n {
                assert_eq!(
                    table[w.caption[f]].0, w.content[f],
                    "caption matches content"
                );
            }
            if let Some(f) = (1..n).find(|&f| w.clip[f] != w.clip[f - 1]) {
                assert!(
                    f.is_multiple_of(FRAMES_PER_TOKEN),
                    "switch on a token boundary"
                );
                switches += 1;
            }
        }
    }
    assert!(switches > 20, "pairs join two clips: {switches}");
}

#[test]
fn sam_references_share_the_style_and_never_the_content() {
    use flexmogen::io::dataset::STYLES;
    use flexmogen::train::batch::{Rng, Sampler};
    let out = tempfile::tempdir().unwrap();
    build(std::path::Path::new("tests/fixtures/bandai"), out.path()).unwrap();
    let store = FeatureStore::open(out.path()).unwrap();
    let sampler = Sampler::new(&store, Default::default());
    let idx = |list: &[&str], name: &str| list.iter().position(|s| *s == name).unwrap();
    let (normal, active) = (idx(&STYLES, "normal"), idx(&STYLES, "active"));
    let (turn_left, run) = (idx(&CONTENTS, "walk-turn-left"), idx(&CONTENTS, "run"));
    let mut rng = Rng(5);
    for _ in 0..20 {
        // The fixtures' "normal" clips turn left and right: a left turn's reference is a right turn.
        let (clip, x) = sampler.reference(normal, turn_left, 64, &mut rng).unwrap();
        let e = &store.index.clips[clip];
        assert_eq!((e.style, e.split), (normal, Split::Train));
        assert_ne!(e.content, turn_left);
        assert_eq!(x.len(), 64 * FEATURE_DIM);
        assert!(x.iter().all(|v| v.is_finite()));
    }
    // "active" only runs (and its mirror runs too): no reference of another content exists.
    assert!(sampler.reference(active, run, 64, &mut rng).is_none());
}

#[test]
fn same_content_pairs_switch_only_the_style() {
    use flexmogen::io::dataset::STYLES;
    use flexmogen::train::batch::{Rng, Sampler, SamplerConfig};
    // The fixtures hold no content in two styles: add the normal left turn again, labelled elderly
    // (its mirror is then an elderly right turn).
    let src = tempfile::tempdir().unwrap();
    let fixtures = std::path::Path::new("tests/fixtures/bandai");
    for e in std::fs::read_dir(fixtures).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "bvh") {
            std::fs::copy(&p, src.path().join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::copy(
        fixtures.join("dataset-2_walk-turn-left_normal_001.bvh"),
        src.path().join("dataset-2_walk-turn-left_elderly_001.bvh"),
    )
    .unwrap();
    let out = tempfile::tempdir().unwrap();
    build(src.path(), out.path()).unwrap();
    let store = FeatureStore::open(out.path()).unwrap();
    let sampler = Sampler::new(
        &store,
        SamplerConfig {
            pair_prob: 1.0,
            same_content_prob: 1.0,
            ..Default::default()
        },
    );
    let content = |name: &str| CONTENTS.iter().position(|c| *c == name).unwrap();
    let turns = [content("walk-turn-left"), content("walk-turn-right")];
    let styles = |name: &str| STYLES.iter().position(|s| *s == name).unwrap();
    let (elderly, normal) = (styles("elderly"), styles("normal"));
    let mut rng = Rng(11);
    let (mut turned, mut others) = (0, 0);
    for _ in 0..200 {
        let w = sampler.window(96, &mut rng);
        let Some(f) = (1..96).find(|&f| w.clip[f] != w.clip[f - 1]) else {
            continue;
        };
        if turns.contains(&w.content[0]) {
            // A turn is joined to the same turn in its other style, never to another action.
            assert_eq!(w.content[f], w.content[0]);
            assert_ne!(w.style[f], w.style[0]);
            assert!([elderly, normal].contains(&w.style[f]));
            turned += 1;
        } else {
            // No other content has a second style here: any clip is joined instead.
            others += 1;
        }
    }
    assert!(
        turned > 10 && others > 10,
        "turns {turned}, others {others}"
    );
}

/// Both data sets in one build: dataset 1's clips keep their own labels and split, and the
/// normalization still comes from dataset 2's training clips (the judges' and the networks' inputs
/// do not move when dataset 1 joins).
#[test]
fn builds_both_data_sets_with_dataset_two_normalization() {
    use flexmogen::io::dataset::STYLES;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let src = tempfile::tempdir().unwrap();
    for (n, fixture) in [(2, "bandai"), (1, "bandai-ds1")] {
        let d = src
            .path()
            .join(format!("Bandai-Namco-Research-Motiondataset-{n}"));
        std::fs::create_dir_all(&d).unwrap();
        std::os::unix::fs::symlink(root.join(fixture), d.join("data")).unwrap();
    }
    let (both, ds2) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let report = build(src.path(), both.path()).unwrap();
    assert_eq!(report.clips, 18, "six and three clips, with their mirrors");
    build(&root.join("bandai"), ds2.path()).unwrap();
    let (store, only2) = (
        FeatureStore::open(both.path()).unwrap(),
        FeatureStore::open(ds2.path()).unwrap(),
    );
    assert_eq!((&store.mean, &store.std), (&only2.mean, &only2.std));
    let get = |n: &str| {
        store
            .index
            .clips
            .iter()
            .find(|e| e.name == n)
            .unwrap_or_else(|| panic!("{n}"))
    };
    let dash = get("dataset-1_dash_normal_001");
    assert_eq!(
        (dash.dataset, CONTENTS[dash.content], STYLES[dash.style]),
        (1, "dash", "normal")
    );
    assert_eq!(dash.split, Split::Train);
    assert_eq!(get("dataset-1_walk_normal_002").split, Split::HeldOutTake);
    assert_eq!(
        get("dataset-1_walk_normal_002_mirror").split,
        Split::HeldOutTake
    );
    assert_eq!(get("dataset-2_run_active_001").dataset, 2);
    // Every content has captions, dataset 1's new actions included.
    let caps: serde_json::Value =
        serde_json::from_slice(&std::fs::read(both.path().join("captions.json")).unwrap()).unwrap();
    assert!(caps["walk-back"].as_array().unwrap().len() >= 5);
}

/// `--withhold-styles`: the withheld style's training clips leave the training split (no generator
/// stage sees them), held-out clips keep their split, and the normalization does not move.
#[test]
fn withheld_styles_leave_the_training_split_only() {
    use flexmogen::train::data_build::build_withholding;
    let src = std::path::Path::new("tests/fixtures/bandai");
    let (plain, held) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    build(src, plain.path()).unwrap();
    let report = build_withholding(src, held.path(), &["active".to_string()]).unwrap();
    assert_eq!(
        report.withheld_style_clips, 2,
        "run × active and its mirror"
    );
    let (a, b) = (
        FeatureStore::open(plain.path()).unwrap(),
        FeatureStore::open(held.path()).unwrap(),
    );
    assert_eq!((&a.mean, &a.std), (&b.mean, &b.std));
    for (x, y) in a.index.clips.iter().zip(&b.index.clips) {
        let expect = if x.name.starts_with("dataset-2_run_active") {
            Split::WithheldStyle
        } else {
            x.split
        };
        assert_eq!(y.split, expect, "{}", x.name);
    }
    assert!(build_withholding(src, held.path(), &["grumpy".to_string()]).is_err());
}
