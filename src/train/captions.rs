//! Captions for the data sets' content labels. They describe the action only, never the manner:
//! the style must come from the reference clip, which is the point of the method. A test checks that no
//! caption names a style word.

use crate::io::dataset::CONTENTS;

/// At least five paraphrases per content label, in `CONTENTS` order.
pub const CAPTIONS: [&[&str]; 25] = [
    // walk
    &[
        "a person walks forward",
        "someone walks straight ahead",
        "a person is walking",
        "walking forward in a straight line",
        "a person takes steps forward",
        "the character walks ahead",
    ],
    // walk-turn-left
    &[
        "a person walks and turns to the left",
        "someone walks forward and then turns left",
        "walking while turning left",
        "a person makes a left turn while walking",
        "the character walks and curves to the left",
        "a person walks in a turn towards the left",
    ],
    // walk-turn-right
    &[
        "a person walks and turns to the right",
        "someone walks forward and then turns right",
        "walking while turning right",
        "a person makes a right turn while walking",
        "the character walks and curves to the right",
        "a person walks in a turn towards the right",
    ],
    // run
    &[
        "a person runs forward",
        "someone is running ahead",
        "a person jogs forward",
        "running straight ahead",
        "the character runs",
        "a person runs in a straight line",
    ],
    // wave-both-hands
    &[
        "a person waves with both hands",
        "someone waves both arms",
        "waving both hands in greeting",
        "a person raises both hands and waves",
        "the character waves with two hands",
        "a person waves hello with both hands",
    ],
    // wave-left-hand
    &[
        "a person waves with the left hand",
        "someone waves their left hand",
        "waving the left hand in greeting",
        "a person raises the left hand and waves",
        "the character waves with its left arm",
        "a person waves hello with the left hand",
    ],
    // wave-right-hand
    &[
        "a person waves with the right hand",
        "someone waves their right hand",
        "waving the right hand in greeting",
        "a person raises the right hand and waves",
        "the character waves with its right arm",
        "a person waves hello with the right hand",
    ],
    // raise-up-both-hands
    &[
        "a person raises both hands",
        "someone lifts both arms up",
        "raising both hands above the head",
        "a person puts both hands up in the air",
        "the character lifts both arms overhead",
        "a person raises both arms up",
    ],
    // raise-up-left-hand
    &[
        "a person raises the left hand",
        "someone lifts the left arm up",
        "raising the left hand above the head",
        "a person puts the left hand up in the air",
        "the character lifts its left arm overhead",
        "a person raises the left arm up",
    ],
    // raise-up-right-hand
    &[
        "a person raises the right hand",
        "someone lifts the right arm up",
        "raising the right hand above the head",
        "a person puts the right hand up in the air",
        "the character lifts its right arm overhead",
        "a person raises the right arm up",
    ],
    // walk-back
    &[
        "a person walks backwards",
        "someone steps backwards",
        "walking backwards",
        "a person backs away step by step",
        "the character walks in reverse",
        "a person takes steps backwards",
    ],
    // walk-left
    &[
        "a person walks sideways to the left",
        "someone steps sideways to the left",
        "side stepping to the left",
        "a person moves to the left with side steps",
        "the character walks sideways towards the left",
        "a person shuffles to the left",
    ],
    // walk-right
    &[
        "a person walks sideways to the right",
        "someone steps sideways to the right",
        "side stepping to the right",
        "a person moves to the right with side steps",
        "the character walks sideways towards the right",
        "a person shuffles to the right",
    ],
    // dash
    &[
        "a person sprints forward",
        "someone dashes ahead at full speed",
        "sprinting as fast as possible",
        "a person makes a fast dash forward",
        "the character sprints",
        "a person dashes forward",
    ],
    // bow
    &[
        "a person bows",
        "someone bows forward from the waist",
        "bowing politely",
        "a person makes a bow",
        "the character bends forward in a bow",
        "a person bows in greeting",
    ],
    // bye
    &[
        "a person waves goodbye with one hand",
        "someone waves goodbye",
        "waving one hand to say goodbye",
        "a person says bye with a wave",
        "the character waves farewell",
        "a person raises a hand and waves goodbye",
    ],
    // byebye
    &[
        "a person waves goodbye with both hands",
        "someone waves both arms to say goodbye",
        "waving both hands farewell",
        "a person says bye bye with both arms",
        "the character waves farewell with two hands",
        "a person raises both hands and waves goodbye",
    ],
    // guide
    &[
        "a person gestures to show the way",
        "someone points the way with an open hand",
        "guiding someone with a hand gesture",
        "a person shows the direction with the arm",
        "the character invites someone to go ahead",
        "a person guides with a sweep of the hand",
    ],
    // call
    &[
        "a person calls someone over",
        "someone beckons with the hand",
        "calling out to someone",
        "a person calls for attention",
        "the character calls someone to come",
        "a person waves someone over",
    ],
    // respond
    &[
        "a person answers a call",
        "someone responds by raising a hand",
        "responding to someone",
        "a person replies with a gesture",
        "the character answers when called",
        "a person acknowledges a call",
    ],
    // punch
    &[
        "a person throws a punch",
        "someone punches forward",
        "punching with the fist",
        "a person strikes with a punch",
        "the character punches",
        "a person throws punches",
    ],
    // kick
    &[
        "a person kicks",
        "someone kicks forward with a leg",
        "kicking with one leg",
        "a person does a kick",
        "the character kicks",
        "a person throws a kick",
    ],
    // slash
    &[
        "a person swings a sword",
        "someone slashes with a blade",
        "slashing with a sword",
        "a person makes a sword slash",
        "the character swings a blade",
        "a person cuts with a sword",
    ],
    // dance-short
    &[
        "a person dances",
        "someone does a short dance",
        "dancing",
        "a person dances in place",
        "the character dances",
        "a person performs a dance",
    ],
    // dance-long
    &[
        "a person dances for a while",
        "someone performs a long dance",
        "dancing a full routine",
        "a person dances a long routine",
        "the character dances on and on",
        "a person performs a long dance",
    ],
];

/// The captions of a content label index.
pub fn captions(content: usize) -> &'static [&'static str] {
    CAPTIONS[content]
}

/// The first caption: the canonical prompt for evaluation and demos.
pub fn canonical(content: usize) -> &'static str {
    CAPTIONS[content][0]
}

pub fn content_names() -> &'static [&'static str] {
    &CONTENTS
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::dataset::STYLES;

    #[test]
    fn five_or_more_per_content_and_no_style_words() {
        let style_words = [
            "active",
            "elderly",
            "old",
            "exhausted",
            "tired",
            "feminine",
            "masculine",
            "normal",
            "youthful",
            "young",
            "energetic",
            "slow",
            "happy",
            "sad",
        ];
        for (c, caps) in CAPTIONS.iter().enumerate() {
            assert!(caps.len() >= 5, "{}", CONTENTS[c]);
            for cap in caps.iter() {
                for w in cap.split_whitespace() {
                    assert!(!style_words.contains(&w), "{cap:?} names a style");
                    assert!(!STYLES.contains(&w), "{cap:?} names a style");
                }
            }
        }
    }

    #[test]
    fn sided_captions_name_their_side() {
        for (c, caps) in CAPTIONS.iter().enumerate() {
            let name = CONTENTS[c];
            for cap in caps.iter() {
                if name.contains("left") {
                    assert!(cap.contains("left") && !cap.contains("right"), "{cap}");
                }
                if name.contains("right") {
                    assert!(cap.contains("right") && !cap.contains("left"), "{cap}");
                }
            }
        }
    }
}
