//! The evaluators train: a few steps on the fixture clips lower the loss, and a checkpoint reloads to the
//! same predictions.

use flexmogen::train::classifier::{self, Target};
use flexmogen::train::data_build::{build, FeatureStore};
use flexmogen::train::runner::{read_loss_log, RunOptions};

#[test]
fn classifier_loss_goes_down_and_reloads() {
    let data = tempfile::tempdir().unwrap();
    build(std::path::Path::new("tests/fixtures/bandai"), data.path()).unwrap();
    let store = FeatureStore::open(data.path()).unwrap();
    let run = tempfile::tempdir().unwrap();
    let o = RunOptions {
        out: run.path().to_path_buf(),
        max_steps: 40,
        warmup: 5,
        lr: 2e-3,
        log_every: 5,
        quiet: true,
        ..Default::default()
    };
    let trained = classifier::train(&store, Target::Style, 8, &o).unwrap();
    assert_eq!(trained.summary.steps, 40);
    let log = read_loss_log(run.path()).unwrap();
    assert_eq!(log.len(), 8);
    let after = classifier::eval_loss(&store, &trained.classifier, 8, 99).unwrap();
    // Chance for 7 styles is ln 7 ≈ 1.95; a few dozen steps on six clips fit them well below that.
    assert!(after < 1.5, "loss after training {after}");
    assert!(
        trained.summary.final_ema_loss < trained.summary.first_loss,
        "{:?}",
        trained.summary
    );
    let reloaded = classifier::load(&trained.summary.checkpoint, Target::Style).unwrap();
    let again = classifier::eval_loss(&store, &reloaded, 8, 99).unwrap();
    assert!((again - after).abs() < 1e-5, "{again} vs {after}");
}
