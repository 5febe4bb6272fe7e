//! `flexmogen eval` end to end on the fixture clips: the shipped model and judges, training-split cases
//! (`--tune`, the fixtures hold no held-out take), a few DDIM steps. Checks the report's tables and the
//! per-sequence details, not the numbers (the fixtures are too few to judge a model by).

use flexmogen::inference::diffusion::Guidance;
use flexmogen::io::dataset::Split;
use flexmogen::train::eval::{run, EvalOptions, Sections};
use std::path::Path;

#[test]
fn eval_writes_its_tables_and_one_details_line_per_two_style_sequence() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = tempfile::tempdir().unwrap();
    flexmogen::train::data_build::build(&root.join("tests/fixtures/bandai"), data.path()).unwrap();
    let out = tempfile::tempdir().unwrap();
    let model = root.join("assets/models/default");
    let o = EvalOptions {
        classifiers: model.join("classifiers.safetensors"),
        classifiers_all: None,
        model,
        data: data.path().to_path_buf(),
        out: out.path().join("EVAL.md"),
        cases: 2,
        seeds: vec![0],
        steps: 2,
        single_lengths: vec![64],
        switch_lengths: vec![80],
        guidance: Guidance::default(),
        // The manner term runs in every row with a reference (its own effect is measured by the
        // full evaluation, not here).
        manner_weight: 0.5,
        foot_lock: true,
        details: Some(out.path().join("details.csv")),
        splits: vec![Split::Train],
        sections: Sections::All,
        withheld_styles: Vec::new(),
    };
    let md = run(&o).unwrap();
    assert_eq!(std::fs::read_to_string(&o.out).unwrap(), md);
    assert!(md.contains("style term G(c,s) − G(c,∅)"), "{md}");
    assert!(
        md.contains("manner term (`inference::manner`) at weight 0.5"),
        "{md}"
    );
    assert!(md.contains("## Train (2 cases)"), "{md}");
    assert!(md.contains("No held-out takes in the data set"), "{md}");
    assert!(!md.contains("NaN"), "{md}");
    assert!(md.contains("### Single style, 64 frames"), "{md}");
    assert!(md.contains("### Motion quality, 64 frames"), "{md}");
    assert!(md.contains("| Ours raw (no foot cleanup) |"), "{md}");
    // The fixtures' walks are all training takes: no unseen reference to rank.
    assert!(md.contains("## Manner retrieval"), "{md}");
    assert!(
        md.contains("### Two styles switching at frame 40 of 80"),
        "{md}"
    );
    for row in [
        "| Real |",
        "| Ours |",
        "| No style (w_s = 0) |",
        "| Real (two clips cut at b) |",
    ] {
        assert!(md.contains(row), "missing {row}: {md}");
    }
    let csv = std::fs::read_to_string(o.details.as_ref().unwrap()).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("split,frames,seed,case,style_a,style_b,row,"));
    // 2 cases × 1 seed × 3 rows (Real, Ours, one global style).
    assert_eq!(lines.len(), 1 + 2 * 3, "{csv}");
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), 12, "{l}");
        assert_eq!((f[0], f[1], f[2]), ("Train", "80", "0"));
        // 41-frame windows at stride 4 over 80 frames: starts 0, 4, …, 36.
        assert_eq!(f[11].split(';').count(), 10, "{l}");
        let leak: f32 = f[9].parse().unwrap();
        assert!((0.0..=1.0).contains(&leak), "{l}");
        if f[6] == "0" {
            // Two real clips cut at b: the judge sees the switch somewhere.
            assert!(!f[10].is_empty(), "{l}");
        }
    }
}
