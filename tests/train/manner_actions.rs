//! The manner term's action means, fitted on the fixture clips with the shipped model: one mean per
//! action present, nearest means that mostly name a clip's own action, and a file that loads back
//! into the model the sampler uses.

use flexmogen::inference::manner::{ActionMeans, ACTIONS_FILE, STATS_DIM};
use flexmogen::inference::Model;
use flexmogen::io::dataset::Split;
use flexmogen::train::data_build::{build, FeatureStore};
use flexmogen::train::manner_actions::fit;
use std::collections::BTreeSet;
use std::path::Path;

#[test]
fn action_means_fit_save_and_reach_the_sampler() {
    let data = tempfile::tempdir().unwrap();
    build(Path::new("tests/fixtures/bandai"), data.path()).unwrap();
    let store = FeatureStore::open(data.path()).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = Model::load(&root.join("assets/models/default")).unwrap();
    let (means, report) = fit(&store, &model).unwrap();
    let actions: BTreeSet<usize> = store
        .index
        .clips
        .iter()
        .filter(|c| c.split == Split::Train && c.frames >= 32)
        .map(|c| c.content)
        .collect();
    assert_eq!(report.actions, actions.len());
    assert_eq!(means.actions(), actions.len());
    assert_eq!(means.means.len(), actions.len() * STATS_DIM);
    assert!(means.means.iter().all(|v| v.is_finite()));
    // Clips and their mirrors of a handful of actions: the nearest mean is nearly always their own.
    assert!(
        report.nearest_accuracy >= 0.75,
        "{}",
        report.nearest_accuracy
    );

    let dir = tempfile::tempdir().unwrap();
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(
            root.join("assets/models/default").join(f),
            dir.path().join(f),
        )
        .unwrap();
    }
    means.save(dir.path()).unwrap();
    assert_eq!(
        ActionMeans::load(dir.path()).unwrap().as_ref(),
        Some(&means)
    );
    let m = Model::load(dir.path()).unwrap();
    assert_eq!(m.conditions(40).manner.actions.as_deref(), Some(&means));
    // A broken file is an error naming it, not a model without its means.
    std::fs::write(dir.path().join(ACTIONS_FILE), b"not safetensors").unwrap();
    let e = Model::load(dir.path()).err().unwrap().to_string();
    assert!(e.contains(ACTIONS_FILE), "{e}");
}
