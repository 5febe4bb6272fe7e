//! The model says what it knows: Help → About this model lists its trained actions and manners from
//! its own `vocabulary.json`, and a text clip whose prompt is outside them is marked.

use crate::common;

use std::time::Duration;

use egui_kittest::kittest::Queryable;

use flexmogen::app::commands::{AppCommand, UICommand};
use flexmogen::timeline::Edit;

#[test]
fn about_lists_the_trained_actions_and_an_unknown_prompt_is_marked() {
    let mut c = common::app_config();
    let assets = c.assets_dir.clone();
    c.vocabulary = Some((assets.join("models/default"), assets.join("text_encoder")));
    let mut h = common::app_window(c);
    common::wait_until(&mut h, "the vocabulary", Duration::from_secs(60), |s| {
        s.prompts.vocabulary.is_some()
    });
    let v = h.state().prompts.vocabulary.clone().unwrap();
    assert_eq!(v.actions.len(), 10);
    assert_eq!(v.manners.len(), 7);

    h.state()
        .sender()
        .send(AppCommand::Ui(UICommand::AboutModel))
        .unwrap();
    // A new modal sizes itself on its first frame and shows on the next.
    for _ in 0..3 {
        h.step();
    }
    h.get_by_label("About this model");
    h.get_by_label_contains("raise-up-left-hand");
    h.get_by_label("Close").click();
    h.step();
    h.step();
    assert!(h.state().modal.is_none());

    // The demo's first prompt is a trained action; a cartwheel is not.
    let id = h.state().timeline().text_tracks()[0].clips[0].id;
    let mut known = h
        .state_mut()
        .prompts
        .place("a person walks forward")
        .cloned();
    for _ in 0..500 {
        if known.is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
        h.step();
        known = h
            .state_mut()
            .prompts
            .place("a person walks forward")
            .cloned();
    }
    let known = known.expect("placed");
    assert_eq!(known.action, "walk");
    assert!(!known.outside, "{known:?}");
    let prompt = "a person does a cartwheel";
    h.state()
        .sender()
        .send(AppCommand::Edit(Edit::SetPrompt {
            id,
            prompt: prompt.into(),
        }))
        .unwrap();
    common::wait_until(&mut h, "the marked clip", Duration::from_secs(30), |s| {
        s.prompts.placed(prompt).is_some_and(|n| n.outside)
    });
    h.step();
    h.get_by_label_contains("(outside the trained actions)");
}
