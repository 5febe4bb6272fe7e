//! What a model was trained on, written beside its weights (`vocabulary.json`): its actions with their
//! training captions, its manners, and the similarity below which a prompt is taken to be outside
//! them. The app lists it (Help → About this model) and marks text clips it does not cover, since a
//! prompt the model never saw silently becomes the nearest action it knows.

use std::path::Path;

use super::text::{TextEmbedding, TextEncoder};

pub const VOCABULARY_FILE: &str = "vocabulary.json";

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KnownAction {
    pub name: String,
    pub captions: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Vocabulary {
    pub actions: Vec<KnownAction>,
    pub manners: Vec<String>,
    /// A prompt whose best cosine similarity to a training caption is below this is outside.
    pub outside_below: f32,
    /// How `outside_below` was chosen, and how well it separates (shown in the About box).
    pub calibration: String,
}

/// Reads `dir/vocabulary.json`; `Ok(None)` for a model without one (older exports).
pub fn load(dir: &Path) -> Result<Option<Vocabulary>, String> {
    let p = dir.join(VOCABULARY_FILE);
    match std::fs::read_to_string(&p) {
        Ok(t) => serde_json::from_str(&t)
            .map(Some)
            .map_err(|e| format!("{}: {e}", p.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(format!("{}: {e}", p.display())),
    }
}

pub fn save(dir: &Path, v: &Vocabulary) -> Result<(), String> {
    let p = dir.join(VOCABULARY_FILE);
    let text = serde_json::to_string_pretty(v).expect("vocabulary serializes");
    crate::io::write_atomic(&p, text.as_bytes()).map_err(|e| e.to_string())
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let (mut ab, mut aa, mut bb) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    ab / (aa.sqrt() * bb.sqrt()).max(1e-12)
}

/// The nearest trained action of a prompt.
#[derive(Clone, Debug, PartialEq)]
pub struct Nearest {
    pub action: String,
    /// The training caption it is closest to.
    pub caption: String,
    pub similarity: f32,
    pub outside: bool,
}

/// Embeds captions: one unit-norm embedding per text, in order.
pub type CaptionEmbedder<'a> = dyn FnMut(&[&str]) -> Result<Vec<TextEmbedding>, String> + 'a;

/// A vocabulary with its captions embedded, ready to place prompts.
pub struct VocabularyIndex {
    pub vocabulary: Vocabulary,
    captions: Vec<(usize, usize, TextEmbedding)>,
}

impl VocabularyIndex {
    pub fn build(vocabulary: Vocabulary, enc: &mut TextEncoder) -> Result<Self, String> {
        Self::build_with(vocabulary, &mut |texts| {
            enc.encode(texts).map_err(|e| e.to_string())
        })
    }

    /// [`Self::build`] with any embedder of captions (one unit-norm embedding per text, in order).
    pub fn build_with(vocabulary: Vocabulary, embed: &mut CaptionEmbedder) -> Result<Self, String> {
        let mut captions = Vec::new();
        for (a, act) in vocabulary.actions.iter().enumerate() {
            let texts: Vec<&str> = act.captions.iter().map(String::as_str).collect();
            let embs = embed(&texts)?;
            for (c, e) in embs.into_iter().enumerate() {
                captions.push((a, c, e));
            }
        }
        Ok(VocabularyIndex {
            vocabulary,
            captions,
        })
    }

    /// The trained action a prompt's `embedding` names; `None` where it is outside them all.
    pub fn known_action(&self, embedding: &[f32]) -> Option<String> {
        self.nearest(embedding)
            .filter(|n| !n.outside)
            .map(|n| n.action)
    }

    /// The nearest training caption to `embedding` (of a prompt), and whether it is outside.
    pub fn nearest(&self, embedding: &[f32]) -> Option<Nearest> {
        let (a, c, s) = self
            .captions
            .iter()
            .map(|(a, c, e)| (*a, *c, cosine(embedding, e)))
            .max_by(|x, y| x.2.total_cmp(&y.2))?;
        let act = &self.vocabulary.actions[a];
        Some(Nearest {
            action: act.name.clone(),
            caption: act.captions[c].clone(),
            similarity: s,
            outside: s < self.vocabulary.outside_below,
        })
    }
}

/// Chooses the threshold on captions: each trained caption against the other trained captions
/// (leave one out: what a paraphrase of a known action scores) and each caption of an action the
/// model was not trained on against the trained ones (what an unknown action scores). The threshold
/// maximizes balanced accuracy; returned with a line saying how well it separates.
pub fn calibrate(trained: &[(usize, TextEmbedding)], untrained: &[TextEmbedding]) -> (f32, String) {
    let best_of = |e: &TextEmbedding, skip: Option<usize>| {
        trained
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != skip)
            .map(|(_, (_, t))| cosine(e, t))
            .fold(f32::MIN, f32::max)
    };
    let pos: Vec<f32> = trained
        .iter()
        .enumerate()
        .map(|(i, (_, e))| best_of(e, Some(i)))
        .collect();
    let neg: Vec<f32> = untrained.iter().map(|e| best_of(e, None)).collect();
    if pos.is_empty() || neg.is_empty() {
        return (
            0.0,
            "no captions of untrained actions to calibrate on".into(),
        );
    }
    let mut candidates: Vec<f32> = pos.iter().chain(&neg).copied().collect();
    candidates.sort_by(f32::total_cmp);
    let score = |t: f32| {
        let tpr = pos.iter().filter(|&&s| s >= t).count() as f32 / pos.len() as f32;
        let tnr = neg.iter().filter(|&&s| s < t).count() as f32 / neg.len() as f32;
        (tpr, tnr)
    };
    let (mut best_t, mut best) = (candidates[0], -1.0f32);
    for w in candidates.windows(2) {
        let t = 0.5 * (w[0] + w[1]);
        let (tpr, tnr) = score(t);
        if tpr + tnr > best {
            best = tpr + tnr;
            best_t = t;
        }
    }
    let (tpr, tnr) = score(best_t);
    (
        best_t,
        format!(
            "cosine similarity {best_t:.3} (MiniLM) to the nearest training caption: {:.0} % of \
             {} training captions, each held out, count as known; {:.0} % of {} captions of actions \
             the model was not trained on count as outside",
            tpr * 100.0,
            pos.len(),
            tnr * 100.0,
            neg.len()
        ),
    )
}
