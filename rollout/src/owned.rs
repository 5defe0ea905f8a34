//! [`OwnedRollout`]: a rollout in a host vector with exactly the wire layout.

use proxima_protocol::{RolloutLayout, RolloutSections, RolloutSectionsMut};

/// A rollout held in a host vector with exactly the wire layout (in-process training, the
/// tutorial's episodes, tests). Its episode sections are kept at their whole capacity; the
/// collector reports finished episodes separately.
pub struct OwnedRollout {
    layout: RolloutLayout,
    payload: Vec<f32>,
}

impl OwnedRollout {
    /// A zeroed rollout of `layout`.
    pub fn new(layout: RolloutLayout) -> Self {
        Self {
            layout,
            payload: vec![0.0; layout.payload_len()],
        }
    }

    pub fn layout(&self) -> &RolloutLayout {
        &self.layout
    }

    /// The sections, episode sections empty.
    pub fn sections(&self) -> RolloutSections<'_> {
        self.layout
            .split(&self.payload, 0)
            .expect("payload sized by its layout")
    }

    /// The sections to write, episode sections empty.
    pub fn sections_mut(&mut self) -> RolloutSectionsMut<'_> {
        self.layout
            .split_mut(&mut self.payload, 0)
            .expect("payload sized by its layout")
    }

    /// The rollout as the learner reads it.
    pub fn segment(&self) -> crate::Segment<'_> {
        crate::Segment {
            layout: self.layout,
            data: self.sections(),
        }
    }
}
