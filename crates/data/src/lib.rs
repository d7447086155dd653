//! Grasp data for UG-Net V3: the paper's labels from object masks (`labels`), grasp rectangles
//! and the rectangle metric (`rect`), datasets read through one interface (`Dataset`: our own
//! folder format, Cornell, Jacquard), overlays for people (`overlay`), and the training loader
//! with perception's preprocessing, augmentation, the seeded split and prefetch (`training`).
//!
//! Conventions: pixel centres at integer coordinates, x right, y down; grasp angles
//! anticlockwise as seen in [−π/2, π/2), the closing line along (cos φ, −sin φ).

pub mod codec;
pub mod cornell;
pub mod folder;
pub mod jacquard;
pub mod labels;
pub mod overlay;
pub mod rect;
mod sample;
pub mod training;

pub use folder::{DatasetIndex, FolderDataset, SampleInfo};
pub use labels::{
    finger_reach_m, grasp_maps, label_object, label_objects, label_objects_with_fields, label_objects_within_reach,
    label_objects_within_reach_with_fields, within_reach, GraspMaps, ObjectField, ObjectLabel, Window,
};
pub use rect::{angle_difference, wrap_angle, GraspRect, RectMetric};
pub use sample::{open, Dataset, DatasetError, Joined, LoadSummary, ObjectInfo, Sample, SampleError};
pub use training::{Augment, Batch, LabelRule, LoaderConfig, Split, SplitBy, Targets, TrainingSample};
