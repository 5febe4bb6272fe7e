//! What a job's prompts and style references give the sampler besides the score: the action each
//! prompt names (for the manner gate), the manner term's targets, and the references' style codes and
//! posture statistics, encoded once per file and kept while the file is unchanged.

use super::*;

/// The trained action each token's prompt names, for the manner gate: the model's vocabulary
/// with its captions embedded once, on the first generation that needs it.
#[derive(Default)]
pub struct PromptActions {
    index: Option<Option<VocabularyIndex>>,
}

impl PromptActions {
    /// Per token, the nearest trained action of its prompt; `None` with no prompt, a prompt outside
    /// the model's actions, or a model without a vocabulary or a gate.
    pub(super) fn of_tokens(
        &mut self,
        model: &Model,
        text: &mut dyn TextEmbedder,
        score: &Score,
    ) -> Result<Vec<Option<String>>, WorkerError> {
        if self.index.is_none() {
            // A failure is not kept: the next generation tries again.
            let built = match model
                .vocabulary
                .clone()
                .filter(|_| model.manner_gate.is_some())
            {
                Some(v) => Some(
                    VocabularyIndex::build_with(v, &mut |t| {
                        text.embed(t).map_err(|e| e.to_string())
                    })
                    .map_err(|e| {
                        WorkerError::BadRequest(format!(
                            "placing the prompts among the model's actions: {e}"
                        ))
                    })?,
                ),
                None => None,
            };
            self.index = Some(built);
        }
        let index = self.index.as_ref().and_then(Option::as_ref);
        let d = score.text.len() / score.tokens.max(1);
        Ok((0..score.tokens)
            .map(|k| {
                let i = index.filter(|_| score.text_mask[k])?;
                i.known_action(&score.text[k * d..(k + 1) * d])
            })
            .collect())
    }
}

/// The manner term's targets: each styled slot of each token takes the posture statistics of the
/// reference clip in force there (the score's [`StyleSource`]), gated by the action the token's
/// prompt names ([`Model::manner_weights`]).
pub(super) fn set_manner_targets(
    cond: &mut Conditions,
    score: &Score,
    clips: &ClipScoreInput,
    coder: &mut ModelStyleCoder,
    model: &Model,
    actions: &[Option<String>],
) -> Result<(), WorkerError> {
    let source = |k: usize, slot: StyleSlot| score.style_source[k * NUM_STYLE_PARTS + slot.index()];
    for slot in crate::inference::manner::MANNER_SLOTS {
        // One target per run of tokens under the same interval and action, not one per token.
        let mut k = 0;
        while k < score.tokens {
            let run = (source(k, slot), &actions[k]);
            let end = (k..score.tokens)
                .find(|&e| (source(e, slot), &actions[e]) != run)
                .unwrap_or(score.tokens);
            let path = match run.0 {
                Some(StyleSource::Track(i)) => Some(&clips.style[i].code),
                Some(StyleSource::Lane(part, i)) => Some(&clips.parts[part][i].code),
                None => None,
            };
            if let Some(path) = path {
                let stats = coder.manner(path).map_err(|source| ScoreError::Style {
                    clip: path.clone(),
                    source,
                })?;
                let w = model.manner_weights(run.1.as_deref(), &stats);
                cond.manner.set_gated(k..end, slot, &stats, w[slot.index()]);
            }
            k = end;
        }
    }
    Ok(())
}

/// Style codes of reference BVH files through the model's style encoder: read → retarget onto the
/// model skeleton → features → mean code. Cached by path and modification time, so editing the
/// timeline does not re-encode, while re-saving a reference does.
pub struct ModelStyleCoder {
    model: Arc<Model>,
    cache: HashMap<PathBuf, (Option<SystemTime>, StyleCode, Arc<MannerStats>)>,
    /// Codes on disk, shared with other runs (`code_cache`).
    disk: Option<crate::inference::code_cache::CodeCache>,
}

impl ModelStyleCoder {
    pub fn new(model: Arc<Model>) -> Self {
        ModelStyleCoder {
            disk: crate::inference::code_cache::CodeCache::for_model(&model),
            model,
            cache: HashMap::new(),
        }
    }

    /// Codes encoded so far (for tests and diagnostics).
    pub fn cached(&self) -> usize {
        self.cache.len()
    }

    /// The posture statistics of a reference (for the manner term), cached with its code.
    pub fn manner(&mut self, clip: &Path) -> anyhow::Result<Arc<MannerStats>> {
        self.style_code(clip)?;
        Ok(self.cache[clip].2.clone())
    }

    fn encode(&self, path: &Path) -> anyhow::Result<(StyleCode, Arc<MannerStats>)> {
        // Only the window's frame lines are read from the file; `reference_window` then leaves a
        // clip already that short as it is.
        let clip = crate::io::bvh::read_file_window(path, REFERENCE_WINDOW_SECONDS)?;
        let source = reference_window(&clip.motion);
        let r = crate::io::retarget::retarget(path, &source)?;
        let f = features::encode(&r.motion)
            .map_err(|e| IoError::invalid(path, format!("feature encoding: {e}")))?;
        let code = self
            .model
            .encode_style(&f)
            .map_err(|e| IoError::invalid(path, format!("style encoder: {e}")))?;
        let w = self.model.config.style.part_width;
        if w > PART_DIM || code.len() != w * NUM_STYLE_PARTS {
            anyhow::bail!(
                "{}: the style encoder gave {} values, expected {} slots of at most {PART_DIM}",
                path.display(),
                code.len(),
                NUM_STYLE_PARTS
            );
        }
        let mut out = [0.0f32; STYLE_DIM];
        for s in 0..NUM_STYLE_PARTS {
            out[s * PART_DIM..s * PART_DIM + w].copy_from_slice(&code[s * w..(s + 1) * w]);
        }
        let manner = self
            .model
            .manner_of(&f)
            .map_err(|e| IoError::invalid(path, format!("posture statistics: {e}")))?;
        Ok((StyleCode(out), Arc::new(manner)))
    }
}

/// Longest stretch of a reference the style encoder reads, in seconds: longer than every clip of the
/// training data (the longest is 63 s), so no evaluation case changes, while a reference of any
/// length costs at most this much retargeting, feature and encoder memory.
pub const REFERENCE_WINDOW_SECONDS: f32 = 68.0;

/// The middle [`REFERENCE_WINDOW_SECONDS`] of a clip (all of a shorter one): a style is the same
/// throughout a reference, and the middle skips a T-pose at either end.
pub fn reference_window(m: &Motion) -> std::borrow::Cow<'_, Motion> {
    let n = m.num_frames();
    let keep = (REFERENCE_WINDOW_SECONDS * m.fps).ceil();
    if !(keep.is_finite() && keep >= 1.0) || (n as f32) <= keep {
        return std::borrow::Cow::Borrowed(m);
    }
    let keep = keep as usize;
    let start = (n - keep) / 2;
    std::borrow::Cow::Owned(m.slice(start, start + keep))
}

impl StyleCoder for ModelStyleCoder {
    fn style_code(&mut self, clip: &Path) -> anyhow::Result<StyleCode> {
        let mtime = std::fs::metadata(clip)
            .map_err(|e| IoError::io(clip, e))?
            .modified()
            .ok();
        if let Some((t, c, _)) = self.cache.get(clip) {
            if *t == mtime {
                return Ok(*c);
            }
        }
        let cached = self.disk.as_ref().and_then(|d| d.get(clip));
        let (c, m) = match cached {
            Some((c, m)) => (c, Arc::new(m)),
            None => {
                let (c, m) = self.encode(clip)?;
                if let Some(d) = &self.disk {
                    d.put(clip, &c, &m);
                }
                (c, m)
            }
        };
        self.cache.insert(clip.to_path_buf(), (mtime, c, m));
        Ok(c)
    }
}
