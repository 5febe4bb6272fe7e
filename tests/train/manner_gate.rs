//! The manner gate fitted on the fixture clips: a reference passes its posture to a prompt of its
//! own action, in a made manner too, and keeps the body parts that carry its action from a prompt of
//! another; a prompt outside the model's actions takes the reference whole.

use flexmogen::inference::manner::{MannerGate, MANNER_SLOTS};
use flexmogen::inference::Model;
use flexmogen::model::StyleSlot;
use flexmogen::motion::features::Features;
use flexmogen::train::augment::{Manner, Range};
use flexmogen::train::batch::Rng;
use flexmogen::train::data_build::{build, FeatureStore};
use std::path::Path;

fn clip(store: &FeatureStore, name: &str) -> Features {
    let i = store
        .index
        .clips
        .iter()
        .position(|c| c.name == name && !c.mirrored)
        .unwrap_or_else(|| panic!("{name} in the fixtures"));
    Features {
        data: store.clip(i).to_vec(),
        frames: store.index.clips[i].frames,
    }
}

/// A walk the fixtures train on (their straight walk is of a held-out content × style pair).
const WALK: &str = "walk-turn-left";

#[test]
fn the_gate_passes_a_references_manner_and_keeps_its_action_out() {
    let data = tempfile::tempdir().unwrap();
    build(Path::new("tests/fixtures/bandai"), data.path()).unwrap();
    let store = FeatureStore::open(data.path()).unwrap();
    let model = Model::load(Path::new("assets/models/default")).unwrap();
    let gate = flexmogen::train::manner_gate::fit(&store, &model, &[]).unwrap();
    for line in &gate.calibration {
        println!("{line}");
    }
    // Saved and read back as the model folder holds it.
    let dir = tempfile::tempdir().unwrap();
    gate.save(dir.path()).unwrap();
    assert_eq!(MannerGate::load(dir.path()).unwrap().as_ref(), Some(&gate));

    let stats = |f: &Features| model.manner_of(f).unwrap();
    let walk = clip(&store, "dataset-2_walk-turn-left_normal_001");
    let wave = clip(&store, "dataset-2_wave-left-hand_feminine_001");
    let all = |w: [f32; 6]| MANNER_SLOTS.map(|s| w[s.index()]);
    // Its own action: every part whole.
    let own = gate.weights(Some(WALK), &stats(&walk));
    assert!(
        all(own).iter().all(|&w| w > 0.9),
        "walk under walk: {own:?}"
    );
    // A made manner of the training range is still a walk.
    let mut rng = Rng(5);
    let m = Manner::sample(&mut rng, Range::Train);
    let motion = flexmogen::motion::features::decode(&walk, 30.0, Default::default()).unwrap();
    let made = flexmogen::motion::features::encode(&m.apply(&motion)).unwrap();
    let w = gate.weights(Some(WALK), &stats(&made));
    assert!(
        all(w).iter().all(|&w| w > 0.5),
        "made walk under walk: {w:?}"
    );
    // A wave under a walk prompt: the waving arm and the standing legs stay out.
    let w = gate.weights(Some(WALK), &stats(&wave));
    for s in [StyleSlot::LeftArm, StyleSlot::LeftLeg, StyleSlot::RightLeg] {
        assert!(w[s.index()] < 0.1, "wave under walk, {s:?}: {w:?}");
    }
    // No prompt, or one the model does not know: the reference is all there is.
    assert_eq!(gate.weights(None, &stats(&wave)), [1.0; 6]);
    assert_eq!(gate.weights(Some("cartwheel"), &stats(&wave)), [1.0; 6]);
}

#[test]
fn a_broken_gate_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(flexmogen::inference::manner::GATE_FILE);
    std::fs::write(&p, r#"{"actions": [], "same_below": [1e999]}"#).unwrap();
    let e = MannerGate::load(dir.path()).unwrap_err();
    assert!(e.contains("manner_gate.json"), "{e}");
    std::fs::write(
        &p,
        r#"{"actions": [], "same_below": [0,0,0,0,0,0], "center": [1], "scale": [], "coef": [], "bias": [], "calibration": []}"#,
    )
    .unwrap();
    let e = MannerGate::load(dir.path()).unwrap_err();
    assert!(e.contains("do not fit"), "{e}");
}
