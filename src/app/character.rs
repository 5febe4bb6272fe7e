//! The user's character in the viewport: when a character is chosen (File > Character…) and the
//! viewport's "on character" box is ticked, the finished take is put on it off the UI thread and
//! drawn in place of the model's bone figure, at the model's size.

use std::sync::Arc;

use super::tasks::TaskDone;
use super::Studio;
use crate::motion::Motion;

/// What the viewport shows of the character.
#[derive(Default)]
pub struct CharacterView {
    /// Draw takes on the character.
    pub show: bool,
    /// The take last put on the character, and the result.
    shown: Option<(Arc<Motion>, Arc<Motion>)>,
    /// The take being put on it now.
    pending: Option<Arc<Motion>>,
}

impl CharacterView {
    /// The take on the character, when `take` is the one it was made from.
    pub fn on_character(&self, take: &Arc<Motion>) -> Option<&Arc<Motion>> {
        self.shown
            .as_ref()
            .filter(|(from, _)| Arc::ptr_eq(from, take))
            .map(|(_, on)| on)
    }

    /// Forget what was made for another character.
    pub fn reset(&mut self) {
        self.shown = None;
        self.pending = None;
    }
}

impl Studio {
    /// Starts putting the finished take on the character when it is shown and not done yet.
    pub(super) fn update_character_view(&mut self) {
        let (Some(character), true) = (self.character.clone(), self.character_view.show) else {
            return;
        };
        let Some(take) = self
            .generation
            .preview
            .motion
            .clone()
            .filter(|_| self.generation.preview.is_final)
        else {
            return;
        };
        let v = &self.character_view;
        if v.on_character(&take).is_some()
            || v.pending.as_ref().is_some_and(|p| Arc::ptr_eq(p, &take))
        {
            return;
        }
        self.character_view.pending = Some(take.clone());
        self.spawn_task(move || TaskDone::OnCharacter {
            result: crate::io::retarget::onto_at_model_scale(&character, &take)
                .map(Arc::new)
                .map_err(|e| e.to_string()),
            take,
        });
    }

    pub(super) fn character_take_done(
        &mut self,
        take: Arc<Motion>,
        result: Result<Arc<Motion>, String>,
    ) {
        let v = &mut self.character_view;
        if !v.pending.as_ref().is_some_and(|p| Arc::ptr_eq(p, &take)) {
            return;
        }
        v.pending = None;
        match result {
            Ok(on) => v.shown = Some((take, on)),
            Err(e) => {
                v.show = false;
                self.status.error(e);
            }
        }
    }
}
