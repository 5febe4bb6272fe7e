//! The judged cases of a split: a real clip, a style reference and a second style's reference each.

use crate::io::dataset::{Split, HELD_OUT_PAIRS, STYLES};
use crate::train::data_build::FeatureStore;

#[derive(Clone, Debug)]
pub(super) struct Case {
    pub(super) content: usize,
    pub(super) style: usize,
    /// A real clip of (content, style): the Real row.
    pub(super) real: usize,
    /// A clip of the same style performing another content: the style reference.
    pub(super) reference: usize,
    /// For two-style sequences: a reference of another style.
    pub(super) second: usize,
}

pub(super) fn cases(store: &FeatureStore, split: Split, count: usize) -> Vec<Case> {
    let clips = &store.index.clips;
    // References come from held-out takes, or from training clips when tuning on the training split.
    let ref_split = if split == Split::Train {
        Split::Train
    } else {
        Split::HeldOutTake
    };
    // Dataset 2's clips only: the table stays comparable across models and judges of its 7 styles.
    let ds2 = |i: usize| clips[i].dataset == 2;
    let takes: Vec<usize> = (0..clips.len())
        .filter(|&i| clips[i].split == ref_split && !clips[i].mirrored && ds2(i))
        .collect();
    let pool: Vec<usize> = (0..clips.len())
        .filter(|&i| {
            clips[i].split == split && !clips[i].mirrored && clips[i].frames >= 60 && ds2(i)
        })
        .collect();
    let mut out = Vec::new();
    let mut k = 0usize;
    while out.len() < count && k < pool.len() * 4 {
        // Spread the cases over the split's pairs by striding through the sorted pool.
        let real = pool[(k * 7919) % pool.len()];
        k += 1;
        let (c, s) = (clips[real].content, clips[real].style);
        if split == Split::HeldOutPair
            && !HELD_OUT_PAIRS.contains(&(crate::io::dataset::CONTENTS[c], STYLES[s]))
        {
            continue;
        }
        // Rotate through the style's other contents, so no single action stands for the style.
        let refs: Vec<usize> = takes
            .iter()
            .copied()
            .filter(|&i| clips[i].style == s && clips[i].content != c && clips[i].frames >= 60)
            .collect();
        let reference = (!refs.is_empty()).then(|| refs[(k * 31) % refs.len()]);
        let second = takes
            .iter()
            .copied()
            .find(|&i| {
                clips[i].style != s
                    && clips[i].content != c
                    && clips[i].frames >= 60
                    && (clips[i].style + k).is_multiple_of(3)
            })
            .or_else(|| {
                takes
                    .iter()
                    .copied()
                    .find(|&i| clips[i].style != s && clips[i].frames >= 60)
            });
        if let (Some(reference), Some(second)) = (reference, second) {
            if out.iter().any(|o: &Case| o.real == real) {
                continue;
            }
            out.push(Case {
                content: c,
                style: s,
                real,
                reference,
                second,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// Tuning cases (`--tune`) take everything from the training split: the judged clip, its style
    /// reference (same style, another action) and the second style's reference.
    #[test]
    fn tuning_cases_stay_in_the_training_split() {
        let data = tempfile::tempdir().unwrap();
        crate::train::data_build::build(Path::new("tests/fixtures/bandai"), data.path()).unwrap();
        let store = FeatureStore::open(data.path()).unwrap();
        let clips = &store.index.clips;
        let cs = cases(&store, Split::Train, 8);
        assert!(!cs.is_empty());
        for c in &cs {
            for i in [c.real, c.reference, c.second] {
                assert_eq!(clips[i].split, Split::Train);
                assert!(!clips[i].mirrored);
            }
            assert_eq!(clips[c.reference].style, c.style);
            assert_ne!(clips[c.reference].content, c.content);
            assert_ne!(clips[c.second].style, c.style);
        }
        // The fixtures hold no held-out take, so there is nothing to judge there.
        assert!(cases(&store, Split::HeldOutTake, 8).is_empty());
    }
}
